"""Four sensors to four arm angles and back (paper section 2).

Frames. Every vector is expressed in the torso frame: +x forward, +y right,
+z down (the FASTRAK convention), so the body's position and orientation
drop out. `torso_rot` `(T, 3, 3)` holds the torso axes as columns in tracker
coordinates (a vector `v_torso` is `torso_rot.T @ v_tracker`). It is the torso
sensor's attitude, or, for position-only data, `torso_frame_from_joints`.

Parametrisation (swing-twist from pointing forward). Let `u` be the unit
upper-arm direction (shoulder to elbow) and `v` the unit forearm direction
(elbow to wrist). The *swing* is the smallest rotation taking forward `x` to
`u`; its rotation vector `(0, s_y, s_z)` lies in the body's y-z plane:

- `elevation = s_y`: -90 hanging down, 0 pointing forward, +90 overhead;
- `azimuth = s_z`: +90 pointing right, -90 pointing left (across the body);

both degrees, with `|(s_y, s_z)|` the angle between `u` and forward. The map
is smooth everywhere except pointing straight backwards (180 degrees from
forward), a direction none of the gestures takes: hanging, forward, right and
overhead are all 90 degrees or less from it, so there is no gimbal lock.

- `twist`: the humeral rotation, the angle of the forearm about `u`, measured
  in the frame `b1 = R_s(-z)`, `b2 = R_s(y)` transported by the swing `R_s`:
  `twist = atan2(v . b2, v . b1)`. 0 means the forearm bends "up" in the
  transported frame: for the hanging arm, the forearm points forward.
- `flexion`: the elbow angle between `u` and `v`, 0 = straight, degrees.

Humeral rotation is undefined with a straight elbow (the forearm lies on the
upper-arm axis). With `upper_arm_rot` (the elbow sensor's attitude, which
turns with the humerus) the twist is always defined: it is the angle about
`u` of that sensor's `twist_axis` projected into the transported frame.
Without it, the twist is measured only on frames whose flexion is at least
`min_flexion`; on the others it is interpolated linearly in time between the
nearest measured frames (held at the ends, 0 if it is measured nowhere).

The twist is periodic (360 degrees) and never accumulates turns over a
recording (`twist_without_drift`): it is unwrapped (each frame on the branch
nearest the previous one) only inside a run of consecutive measured frames,
and each run is then shifted by whole turns so that its mean lies within 180
degrees of the circular mean of every measured frame. A human shoulder or hip
turns its segment through less than a full turn, so one branch holds every
pose; what is undefined (the straight limb) cannot add turns. Elevation,
azimuth and flexion are not periodic and need no unwrapping.

Position-only trackers choose `min_flexion` from their noise: with Kinect v1
joints (2 cm jitter) the frame-to-frame twist change on MSRC-12 has a median
of 38 degrees below 2 degrees of flexion, 6 at 5-10, 3 at 10-15 and 1.7-3 at
every flexion above 15 (motion included), so the MSRC-12 loader measures the
twist from 15 degrees of flexion on (`gesture_prims.io.KINECT_MIN_FLEXION`).
The default 1 degree suits noise-free or sensor-attitude data; positions
barely depend on the twist below it, so the round trip to positions stays exact.
"""

import numpy as np
from jaxtyping import Bool, Float

from .._checks import check_bool, check_int, check_number, real_array
from .._errors import InputError

ANGLE_NAMES = ("elevation", "azimuth", "twist", "flexion")
MIN_FLEXION = 1.0  # degrees: below this the forearm does not define the twist


def _unit(v: np.ndarray, name: str) -> np.ndarray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(norm < 1e-9):
        i = int(np.argmax(norm[..., 0] < 1e-9))
        raise InputError(f"{name}: zero-length segment at frame {i}; the joints coincide")
    return v / norm


def _skew(s: np.ndarray) -> np.ndarray:
    z = np.zeros(s.shape[:-1])
    return np.stack(
        [
            np.stack([z, -s[..., 2], s[..., 1]], -1),
            np.stack([s[..., 2], z, -s[..., 0]], -1),
            np.stack([-s[..., 1], s[..., 0], z], -1),
        ],
        -2,
    )


def rotvec_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrices `(..., 3, 3)` from rotation vectors `(..., 3)` (axis times angle,
    radians), by Rodrigues' formula `I + sin(t)/t K + (1 - cos(t))/t^2 K^2`."""
    rotvec = real_array("rotvec", rotvec, "(..., 3)", min_ndim=1)
    if rotvec.shape[-1] != 3:
        raise InputError(
            f"rotvec: expected rotation vectors of shape (..., 3), got shape {rotvec.shape}"
        )
    theta = np.linalg.norm(rotvec, axis=-1)[..., None, None]
    k = _skew(rotvec)
    # sinc keeps both coefficients exact as t -> 0
    a = np.sinc(theta / np.pi)
    b = 0.5 * np.sinc(theta / (2 * np.pi)) ** 2
    return np.eye(3) + a * k + b * (k @ k)


def swing_matrix(elevation: np.ndarray, azimuth: np.ndarray) -> np.ndarray:
    """The swing rotation `R_s` `(..., 3, 3)` for rotation vector `(0, s_y, s_z)`, degrees."""
    elevation = real_array("elevation", elevation, "(...) degrees")
    azimuth = real_array("azimuth", azimuth, "(...) degrees")
    if elevation.shape != azimuth.shape:
        raise InputError(
            f"azimuth: expected the shape of elevation {elevation.shape}, got {azimuth.shape}"
        )
    return rotvec_matrix(np.deg2rad(np.stack([np.zeros_like(elevation), elevation, azimuth], -1)))


def _check_points(name: str, x, shape_t: int | None = None) -> np.ndarray:
    x = real_array(name, x, "(T, 3) positions", allow_nan=True)
    if x.ndim != 2 or x.shape[1] != 3:
        raise InputError(f"{name}: expected positions of shape (T, 3), got {x.shape}")
    if x.shape[0] < 1:
        raise InputError(f"{name}: expected at least one frame, got shape {x.shape}")
    if shape_t is not None and x.shape[0] != shape_t:
        raise InputError(
            f"{name}: expected {shape_t} frames like the other joints, got {x.shape[0]}"
        )
    if not np.all(np.isfinite(x)):
        i = int(np.argwhere(~np.isfinite(x))[0, 0])
        raise InputError(f"{name}: NaN or infinite values (first at frame {i}); fill gaps first")
    return x


def _check_rot(name: str, r, t: int) -> np.ndarray:
    r = real_array(name, r, f"({t}, 3, 3) or (3, 3) rotation matrices", allow_nan=True)
    if r.shape == (3, 3):
        r = np.broadcast_to(r, (t, 3, 3))
    if r.shape != (t, 3, 3):
        raise InputError(
            f"{name}: expected rotation matrices of shape ({t}, 3, 3) or (3, 3), got {r.shape}"
        )
    if not np.all(np.isfinite(r)):
        raise InputError(f"{name}: NaN or infinite values")
    err = np.abs(np.swapaxes(r, -1, -2) @ r - np.eye(3)).max()
    if err > 1e-3:
        raise InputError(f"{name}: not rotation matrices (|R^T R - I| = {err:.2g})")
    return r


MAX_TWIST_STEP = 90.0
"""Degrees: a twist change this large from one frame to the next is a glitch, not motion."""


def twist_without_drift(
    twist: Float[np.ndarray, " T"],
    measured: Bool[np.ndarray, " T"],
    max_step: float = MAX_TWIST_STEP,
) -> Float[np.ndarray, " T"]:
    """A periodic twist over time that never accumulates turns (module docstring).

    **Arguments:**

    - `twist`: `(T,)` degrees, any branch per frame (e.g. `atan2` output); NaN only where
      not measured.
    - `measured`: `(T,)` bool, the frames where the twist is defined.
    - `max_step`: degrees; a frame-to-frame change this large (on the nearest branch)
      starts a new run.

    **Returns:** `(T,)` degrees: unwrapped inside each run of measured frames, each run
    shifted by whole turns to lie within 180 degrees of the circular mean of all
    measured frames, unmeasured frames interpolated linearly in time (held at the
    ends, 0 where nothing is measured). Shifting any frame by whole turns changes
    nothing.
    """
    twist = real_array("twist", twist, "(T,) degrees", ndim=1, allow_nan=True)
    measured = np.asarray(measured)
    if measured.dtype != bool or measured.shape != twist.shape:
        raise InputError(
            f"measured: expected a bool array of shape {twist.shape} like twist, "
            f"got {measured.dtype} of shape {measured.shape}"
        )
    if np.any(np.isnan(twist[measured])):
        i = int(np.flatnonzero(measured & np.isnan(twist))[0])
        raise InputError(
            f"twist: NaN at measured frame {i}; expected a number wherever measured is True"
        )
    max_step = check_number("max_step", max_step, lo=0.0, lo_open=True)
    if not measured.any():
        return np.zeros_like(twist)
    rad = np.deg2rad(twist)
    centre = np.rad2deg(np.arctan2(np.sin(rad[measured]).mean(), np.cos(rad[measured]).mean()))
    out = np.empty_like(twist)
    # a run breaks where the twist is not measured or jumps by max_step or more in a frame
    # (a tracker glitch: its direction is ambiguous, so following it could add a turn)
    step = np.abs((np.diff(twist) + 180.0) % 360.0 - 180.0)
    new_run = np.concatenate([[True], ~measured[:-1] | (step >= max_step)])
    starts = np.flatnonzero(measured & new_run)
    stops = np.append(starts[1:], twist.shape[0])
    for a, b in zip(starts, stops, strict=True):
        b = a + int(np.argmin(measured[a:b])) if not measured[a:b].all() else b
        run = np.rad2deg(np.unwrap(rad[a:b]))
        out[a:b] = run + 360.0 * np.round((centre - run.mean()) / 360.0)
    if measured.all():
        return out
    frames = np.arange(twist.shape[0])
    return np.interp(frames, frames[measured], out[measured])


def arm_angles(
    torso_rot: Float[np.ndarray, "T 3 3"] | Float[np.ndarray, "3 3"],
    shoulder: Float[np.ndarray, "T 3"],
    elbow: Float[np.ndarray, "T 3"],
    wrist: Float[np.ndarray, "T 3"],
    upper_arm_rot: Float[np.ndarray, "T 3 3"] | None = None,
    twist_axis: int = 2,
    mirror: bool = False,
    min_flexion: float = MIN_FLEXION,
) -> Float[np.ndarray, "T 4"]:
    """The four arm angles (elevation, azimuth, twist, flexion) per frame, degrees.

    **Arguments:**

    - `torso_rot`: torso axes (forward, right, down) as columns in tracker
      coordinates, `(T, 3, 3)` or one `(3, 3)`.
    - `shoulder`, `elbow`, `wrist`: joint positions, `(T, 3)`, any length unit.
    - `upper_arm_rot`: optional attitude of the elbow (upper-arm) sensor,
      `(T, 3, 3)`; its column `twist_axis` defines the humeral twist.
    - `mirror`: True for a left arm: the lateral axis is flipped so that a left
      arm's angles read like a right arm's.
    - `min_flexion`: degrees of elbow flexion below which the forearm does not
      define the twist (see the module docstring).

    **Returns:** `(T, 4)`: elevation, azimuth, twist, flexion, degrees; the twist
    continuous inside runs of measured frames and without accumulated turns.
    """
    shoulder = _check_points("shoulder", shoulder)
    t = shoulder.shape[0]
    twist_axis = check_int("twist_axis", twist_axis, lo=0, hi=2)
    mirror = check_bool("mirror", mirror)
    min_flexion = check_number("min_flexion", min_flexion, lo=0.0)
    elbow = _check_points("elbow", elbow, t)
    wrist = _check_points("wrist", wrist, t)
    rot = _check_rot("torso_rot", torso_rot, t)
    to_torso = np.swapaxes(rot, -1, -2)
    flip = np.array([1.0, -1.0, 1.0]) if mirror else np.ones(3)
    u = _unit(np.einsum("tij,tj->ti", to_torso, elbow - shoulder) * flip, "shoulder->elbow")
    v = _unit(np.einsum("tij,tj->ti", to_torso, wrist - elbow) * flip, "elbow->wrist")

    lateral = np.hypot(u[:, 1], u[:, 2])
    theta = np.arctan2(lateral, u[:, 0])
    ratio = np.where(lateral > 1e-12, theta / np.maximum(lateral, 1e-300), 1.0)
    elevation = np.rad2deg(-ratio * u[:, 2])
    azimuth = np.rad2deg(ratio * u[:, 1])
    swing = swing_matrix(elevation, azimuth)
    b1 = -swing[:, :, 2]
    b2 = swing[:, :, 1]
    flexion = np.rad2deg(np.arccos(np.clip(np.sum(u * v, -1), -1.0, 1.0)))
    if upper_arm_rot is not None:
        arm = _check_rot("upper_arm_rot", upper_arm_rot, t)
        ref = np.einsum("tij,tj->ti", to_torso, arm[:, :, twist_axis]) * flip
        defined = np.ones(t, bool)
    else:
        ref = v
        defined = flexion >= min_flexion
    twist = np.rad2deg(np.arctan2(np.sum(ref * b2, -1), np.sum(ref * b1, -1)))
    twist = twist_without_drift(twist, defined)
    out = np.stack([elevation, azimuth, twist, flexion], -1)
    return out


def arm_positions(
    angles: Float[np.ndarray, "T 4"],
    torso_rot: Float[np.ndarray, "T 3 3"] | Float[np.ndarray, "3 3"],
    shoulder: Float[np.ndarray, "T 3"],
    upper_len: float,
    fore_len: float,
    mirror: bool = False,
) -> tuple[Float[np.ndarray, "T 3"], Float[np.ndarray, "T 3"]]:
    """Elbow and wrist positions from the four angles: the inverse of `arm_angles`.

    **Arguments:**

    - `angles`: `(T, 4)` elevation, azimuth, twist, flexion, degrees.
    - `torso_rot`: `(T, 3, 3)` or `(3, 3)` torso axes in tracker coordinates.
    - `shoulder`: `(T, 3)` shoulder positions in tracker coordinates.
    - `upper_len`, `fore_len`: segment lengths, in the unit of `shoulder`.
    - `mirror`: the left-arm convention of `arm_angles`.

    **Returns:** `(elbow (T, 3), wrist (T, 3))` in tracker coordinates.
    """
    angles = real_array("angles", angles, "(T, 4) degrees")
    if angles.ndim != 2 or angles.shape[1] != 4:
        raise InputError(f"angles: expected shape (T, 4), got {angles.shape}")
    upper_len = check_number("upper_len", upper_len, lo=0.0, lo_open=True)
    fore_len = check_number("fore_len", fore_len, lo=0.0, lo_open=True)
    mirror = check_bool("mirror", mirror)
    shoulder = _check_points("shoulder", shoulder, angles.shape[0])
    rot = _check_rot("torso_rot", torso_rot, angles.shape[0])
    elevation, azimuth, twist, flexion = np.deg2rad(angles).T
    swing = swing_matrix(angles[:, 0], angles[:, 1])
    u = swing[:, :, 0]
    b1, b2 = -swing[:, :, 2], swing[:, :, 1]
    perp = np.cos(twist)[:, None] * b1 + np.sin(twist)[:, None] * b2
    v = np.cos(flexion)[:, None] * u + np.sin(flexion)[:, None] * perp
    flip = np.array([1.0, -1.0, 1.0]) if mirror else np.ones(3)
    elbow = shoulder + upper_len * np.einsum("tij,tj->ti", rot, u * flip)
    wrist = elbow + fore_len * np.einsum("tij,tj->ti", rot, v * flip)
    return elbow, wrist


def torso_frame_from_joints(
    spine: Float[np.ndarray, "T 3"],
    shoulder_center: Float[np.ndarray, "T 3"],
    shoulder_left: Float[np.ndarray, "T 3"],
    shoulder_right: Float[np.ndarray, "T 3"],
) -> Float[np.ndarray, "T 3 3"]:
    """Torso axes (forward, right, down) as columns, from position-only joints.

    "Up" is spine to shoulder centre, "right" is left to right shoulder made
    orthogonal to it, and forward completes the right-handed frame
    (`forward = right x down`).
    """
    spine = _check_points("spine", spine)
    t = spine.shape[0]
    up = _unit(_check_points("shoulder_center", shoulder_center, t) - spine, "spine->neck")
    right = _check_points("shoulder_right", shoulder_right, t) - _check_points(
        "shoulder_left", shoulder_left, t
    )
    down = -up
    right = _unit(right - np.sum(right * down, -1, keepdims=True) * down, "shoulders")
    forward = np.cross(right, down)
    return np.stack([forward, right, down], -1)


def segment_lengths(
    shoulder: Float[np.ndarray, "T 3"],
    elbow: Float[np.ndarray, "T 3"],
    wrist: Float[np.ndarray, "T 3"],
) -> tuple[float, float]:
    """Upper-arm and forearm lengths estimated from data: the median joint distances
    (robust to tracking glitches), in the unit of the positions."""
    shoulder = _check_points("shoulder", shoulder)
    elbow = _check_points("elbow", elbow, shoulder.shape[0])
    wrist = _check_points("wrist", wrist, shoulder.shape[0])
    return (
        float(np.median(np.linalg.norm(elbow - shoulder, axis=-1))),
        float(np.median(np.linalg.norm(wrist - elbow, axis=-1))),
    )
