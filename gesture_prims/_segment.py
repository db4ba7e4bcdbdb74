"""Cutting a continuous recording into gestures (paper section 3, made robust).

The paper finds a gesture's endpoints with a velocity threshold: every gesture
starts and stops with the arm hanging relaxed, and the small movements made
between gestures belong to neither. Real tracker data needs more than one
threshold: the angles jitter, the elbow glitches, a gesture may stop at a key
pose, and some subjects never quite return to hanging. And a recording may hold
several limbs, `angles` `(T, 4 x L)` (e.g. both arms and both legs of an
MSRC-12 skeleton), of which a gesture moves some: a push moves one arm, a bow
raises both thighs relative to the trunk, a kick moves one leg. The segmenter
uses the limbs that move and ignores the others, and their noise. A gap of
more than `max_gap_s` seconds between frames (a tracker that lost the body)
splits the recording first: each piece goes through the steps on its own, so no
gesture spans the gap. The steps, each tuned by a field of `SegmentParams`:

1. **Smoothing.** A running median over `despike_s` seconds removes glitches
   of a few frames; a local quadratic fit with Gaussian weights of width
   `smooth_s` seconds, on the real (jittering) frame times, gives smoothed
   angles and their time derivatives, every column alike.
2. **Limb speed**, degrees/second, per limb: `sqrt(de^2 + da^2 + (sin(f) dtw)^2 +
   df^2)` over elevation `e`, azimuth `a`, twist `tw` and flexion `f`. The twist
   term is scaled by `sin(flexion)`, which is how far the twist moves the lower
   segment, so the twist, which position-only trackers cannot see while the limb is
   straight, does not turn noise into speed (`twist_by_flexion`).
3. **Rest pose** per limb, estimated from the recording itself: the limb's still
   frames (slower than `stop_speed`) whose elevation lies within `rest_band`
   degrees of its lowest still elevation (its 5th percentile) are its rest
   frames; the rest pose is their mean upper-segment direction and median
   flexion. A subject who keeps the elbow bent between repetitions (MSRC-12
   "change weapon") gets that as the rest pose; a standing leg's rest is straight.
4. **Limb rest distance** of every frame, degrees: `sqrt(d_u^2 + (w d_f)^2)`, with
   `d_u` the angle between the upper segment and its rest direction, `d_f` the
   flexion difference and `w = flexion_weight`. The twist is left out: it is
   unseen with a straight limb, and free while the arm hangs.
5. **Limbs that move.** A limb's noise level is the `noise_quantile` quantile of
   its speed over the recording; its activity and its reach are the
   `activity_quantile` quantiles of its sustained speed (the speed of its angles
   median-filtered over `sustain_s`, median-filtered again) and of its sustained
   rest distance, so that glitches of a few frames leave no trace in them. It
   counts when its activity exceeds `start_speed` and `min_activity_ratio` times
   its noise, and its reach exceeds `limb_excursion`: a limb that only jitters or
   glitches (a noisy or occluded Kinect leg) or shifts a little (weight on the
   other foot) does not. A single limb (D = 4) always counts; of several, when
   none passes, none counts and no gesture is found.
6. **Combined speed and rest distance**: the largest over the limbs that count,
   frame by frame, so the thresholds below read as for one limb: a frame is
   still when every moving limb is, near rest when every moving limb is.
7. **Velocity threshold with hysteresis.** A motion run is a maximal run of
   frames faster than `stop_speed` (dips shorter than `min_rest_s` bridged)
   that is faster than `start_speed` somewhere and takes the limbs at least
   `min_excursion` degrees from rest. Starting where the speed first exceeds
   `stop_speed` keeps a gesture's slow onset.
8. **Near rest** means within `rest_distance` degrees of the rest pose, and within
   `rest_fraction` times the runs' median excursion: a subject whose gestures reach
   only 45 degrees from rest pauses at 30 degrees mid-gesture, not at rest.
9. **Rest-aware merging.** Consecutive runs belong to one gesture unless the
   still gap between them lasts `min_rest_s` or more and comes near rest: a stop
   at a key pose away from rest never ends a gesture, however long it lasts.
10. **Valley splitting.** A merged segment is split where its rest distance
    has a clear valley: a local minimum that is near rest, or below
    `valley_fraction` times the lower of the highest rest distances on either
    side, with the rest distance rising `valley_prominence` degrees or more on
    both sides (the limbs swing back towards rest between repetitions without
    stopping). The cut goes in the middle of the valley's slow part; deepest
    valleys first, no piece shorter than `min_gesture_s`.
11. **Local rest.** A piece longer than `max_gesture_s` seconds, which no rest
    gap or valley split, is segmented again (steps 4 and 6-10) with a rest pose taken
    from its own slowest fifth of the frames away from rest, if those are still
    (median speed at most `local_rest_speed`): the subject has taken up another
    rest pose there, e.g. keeps the arms raised and shoots from there. Motions
    from a held pose are smaller: `min_excursion` and `rest_distance` are scaled
    by `local_scale` there.
12. **Clean-up.** Still, near-rest frames are trimmed from both ends; pieces
    shorter than `min_gesture_s` are dropped, and so is one that the end of
    the recording cuts away from rest (`drop_cut_end`). With three or more
    segments, one that stays nearer rest than `clear_excursion` degrees and
    than `min_relative_excursion` times the median excursion is a half-hearted
    movement between repetitions and is dropped. Finally every segment is
    widened by `pad_s` seconds each side, into the gaps.

The defaults work at 25-30 Hz for FASTRAK-grade noise (a degree or less) and
for Kinect v1 joints (2 cm jitter, elbow glitches, occluded legs): see
`SegmentParams`, the tests on simulated streams and on MSRC-12, and
`experiments/segmentation_msrc12.py` for the whole published MSRC-12 (all four
limbs: 93 % of the tags in their own segment, 9 % extra segments; the tags of
"Bow" lie after the subject is upright again, and those of continuous "Wind it
up" circles at the lowest point, where the cuts go).
"""

import dataclasses
import typing

import numpy as np
from jaxtyping import Array

from ._errors import InputError
from ._resample import Spacing, resample_many
from ._validate import Boundary, float_array
from .kinematics import swing_matrix


@dataclasses.dataclass(frozen=True)
class SegmentParams:
    """Tunables of `segment_gestures`; every field a plain number, settable by name.

    Speeds are degrees/second of a limb's (or the combined) angle-space speed,
    distances degrees from the rest pose, durations seconds. The step numbers refer to
    the module docstring.
    """

    despike_s: float = 0.2
    """Running-median window, seconds (7 frames at 30 Hz, 5 at 25 Hz): removes tracker
    glitches up to 3 (2) frames long before any derivative is taken. 0 turns it off."""

    smooth_s: float = 0.06
    """Gaussian width (sigma), seconds, of the local quadratic fit that smooths the angles
    and gives their derivatives (about 2 frames at 30 Hz; the support is 3 sigma each
    side). Wider is quieter but blurs the ends of fast gestures."""

    start_speed: float = 45.0
    """Upper hysteresis threshold, degrees/second: a motion run must exceed it somewhere.
    Arm gestures peak at 100-400 deg/s; a hanging arm's smoothed tracker noise stays
    below about 20. Also the least activity of a limb that counts (step 5)."""

    stop_speed: float = 20.0
    """Lower hysteresis threshold, degrees/second: a motion run ends where the speed falls
    below it. Also the speed below which frames are still, for the rest-pose estimate."""

    rest_band: float = 20.0
    """Degrees of elevation above a limb's lowest still level (5th percentile of its still
    frames' elevation) within which its still frames count as rest (step 3)."""

    flexion_weight: float = 0.5
    """Weight of the elbow (knee) angle against the upper segment's direction in the rest
    distance: the upper segment decides whether the limb hangs, a bend counts half."""

    noise_quantile: float = 0.1
    """A limb's noise level is this quantile of its speed over the recording (step 5): a
    tenth of the frames are still even where the repetitions follow closely."""

    sustain_s: float = 0.5
    """Seconds: a limb's activity and reach (step 5) are taken from its sustained speed
    (the speed of its angles median-filtered over this window, median-filtered again)
    and its rest distance median-filtered over this window, so that a tracker glitch
    shorter than half of it (a Kinect leg jumping for a few frames) leaves no trace in
    them. 0 turns it off."""

    activity_quantile: float = 0.95
    """A limb's activity is this quantile of its sustained speed over the recording, its
    reach this quantile of its sustained rest distance (step 5, `sustain_s`): gestures
    that fill a tenth of the recording show."""

    min_activity_ratio: float = 4.0
    """A limb counts only if its activity is this many times its noise level (step 5): a
    jittering limb (an occluded Kinect leg) is fast all the time, a moving one only
    while it gestures."""

    limb_excursion: float = 20.0
    """Degrees: a limb counts only if its reach is this far from its rest pose (step 5).
    Kinect legs of subjects making arm gestures reach 5-20 degrees (weight shifts,
    jitter); a kick, a bow or a crouch 40-130."""

    rest_distance: float = 35.0
    """Degrees: a pose within this rest distance of the rest pose is near rest (step 8).
    Only a still gap, or a valley, that near rest separates two gestures."""

    rest_fraction: float = 0.5
    """Near rest also means within this fraction of the median excursion of the
    recording's motion runs (step 8), for subjects whose gestures stay near rest. 0
    turns it off."""

    min_excursion: float = 30.0
    """Degrees: a motion run, or a segment, that never takes the limbs this far from rest
    is not a gesture (a fidget, a shrug, a tracking glitch)."""

    clear_excursion: float = 50.0
    """Degrees: a segment that takes the limbs this far from rest is always a gesture. One
    that stays nearer must pass `min_relative_excursion`."""

    min_relative_excursion: float = 0.5
    """A segment whose farthest pose from rest is below `clear_excursion` and below this
    fraction of the median over the recording's segments (3 or more) is dropped: a
    half-hearted movement between repetitions, not one of them. 0 turns it off."""

    valley_prominence: float = 25.0
    """Degrees: a valley of the rest distance must lie this far below the segment's
    maximum on each side of it to split the segment (step 10)."""

    valley_fraction: float = 0.6
    """A valley that is not near rest splits a segment too if it lies below this fraction
    of the lower of the two maxima on its sides (step 10): a subject who swings the arms
    from 100 degrees back to 50 between repetitions, never quite to rest. 0 turns it
    off."""

    min_rest_s: float = 0.15
    """Seconds: a still gap near rest shorter than this does not end a gesture, and a dip
    of the speed below `stop_speed` shorter than this does not end a motion run."""

    min_gesture_s: float = 0.3
    """Seconds: shorter segments are dropped, and a valley split never leaves a shorter
    piece. Kept short so that a gesture cut by the recording's start or end survives."""

    max_gap_s: float = 0.5
    """Seconds: a longer gap between frame times (a tracker that lost the body, e.g.
    Kinect frames without a skeleton, dropped) splits the recording; each piece is
    segmented on its own and no gesture spans the gap."""

    max_gesture_s: float = 10.0
    """Seconds: a segment longer than this that no rest gap or valley splits is segmented
    again with a rest pose estimated from its own frames (step 11: the subject has taken
    up another rest pose, e.g. keeps the arms raised between repetitions)."""

    local_rest_speed: float = 30.0
    """Degrees/second: the local rest of step 11 is used only if the frames it is taken
    from (the slowest fifth of the segment's frames away from rest) have a median speed
    at most this: a subject who holds a pose, not one who keeps moving (a long dance of
    the raised arms stays one segment)."""

    local_scale: float = 0.5
    """Factor on `min_excursion` and `rest_distance` while segmenting from a local rest
    (step 11): motions from a held pose (a shot from raised arms) are smaller than those
    from hanging arms."""

    pad_s: float = 0.08
    """Seconds added at each end of every segment (never past the middle of the gap to the
    next one): the thresholds cut a gesture's slow onset and settling, which belong to it."""

    drop_cut_end: bool = True
    """Drop a segment that the end of the recording cuts while the limbs are away from rest
    (its return is missing). One cut by the recording's start is kept."""

    twist_by_flexion: bool = True
    """Scale the twist velocity by sin(flexion) in the speed (see step 2)."""

    def __post_init__(self):
        for field in dataclasses.fields(self):
            name, value = field.name, getattr(self, field.name)
            if field.type in (bool, "bool"):
                if not isinstance(value, bool | np.bool_):
                    raise InputError(f"{name}: expected True or False, got {value!r}")
                continue
            if isinstance(value, bool | np.bool_) or not isinstance(
                value, int | float | np.integer | np.floating
            ):
                raise InputError(f"{name}: expected a number, got {value!r}")
            if not np.isfinite(value) or value < 0:
                raise InputError(f"{name}: expected a finite number >= 0, got {value!r}")
        if self.stop_speed > self.start_speed:
            raise InputError(
                f"stop_speed: expected at most start_speed = {self.start_speed} (hysteresis), "
                f"got {self.stop_speed}"
            )
        if self.smooth_s <= 0:
            raise InputError(f"smooth_s: expected a width > 0 seconds, got {self.smooth_s}")
        for name in ("noise_quantile", "activity_quantile"):
            if getattr(self, name) > 1:
                raise InputError(
                    f"{name}: expected a quantile in [0, 1], got {getattr(self, name)}"
                )


@dataclasses.dataclass(frozen=True)
class SegmentSignals:
    """The intermediate signals of `segment_gestures`, for plots and diagnostics.

    `L = D / 4` limbs, in the column order of the angles; step numbers refer to the
    module docstring. For one limb (D = 4) the per-limb arrays have L = 1 and the
    combined `speed` and `rest_distance` are that limb's.

    - `smoothed`: `(T, D)` degrees, the despiked and smoothed angles (step 1).
    - `velocity`: `(T, D)` degrees/second, their time derivatives.
    - `limb_speed`: `(T, L)` degrees/second, each limb's speed (step 2).
    - `upper`: `(T, L, 3)` unit direction of each limb's upper segment, torso frame.
    - `rest_frames`: `(T, L)` bool, the frames each limb's rest pose was estimated from.
    - `rest_pose`: `(L, 3)` degrees: elevation, azimuth and flexion of each limb's rest
      pose (step 3).
    - `upper_distance`: `(T, L)` degrees, the angle between each limb's upper segment and
      its rest direction.
    - `limb_distance`: `(T, L)` degrees, each limb's rest distance (step 4).
    - `noise`, `activity`: `(L,)` degrees/second, each limb's noise level and activity;
      `reach`: `(L,)` degrees, how far from rest it goes (step 5).
    - `moving`: `(L,)` bool, the limbs that count (step 5); a single limb always does.
    - `speed`: `(T,)` degrees/second, the combined speed of the moving limbs (step 6).
    - `rest_distance`: `(T,)` degrees, their combined rest distance (step 6).
    """

    smoothed: np.ndarray
    velocity: np.ndarray
    limb_speed: np.ndarray
    upper: np.ndarray
    rest_frames: np.ndarray
    rest_pose: np.ndarray
    upper_distance: np.ndarray
    limb_distance: np.ndarray
    noise: np.ndarray
    activity: np.ndarray
    reach: np.ndarray
    moving: np.ndarray
    speed: np.ndarray
    rest_distance: np.ndarray


_FIELDS = tuple(f.name for f in dataclasses.fields(SegmentParams))


def _params(params: SegmentParams | None, overrides: dict) -> SegmentParams:
    """`params` (None: the defaults) with `overrides` applied; unknown names raise."""
    if params is None:
        params = SegmentParams()
    elif not isinstance(params, SegmentParams):
        raise InputError(f"params: expected a SegmentParams or None, got {type(params).__name__}")
    unknown = sorted(set(overrides) - set(_FIELDS))
    if unknown:
        raise InputError(
            f"segment_gestures: unknown parameter(s) {unknown}; expected fields of "
            f"SegmentParams: {list(_FIELDS)}"
        )
    return dataclasses.replace(params, **overrides) if overrides else params


def segment_params(params: SegmentParams | None = None, **overrides) -> SegmentParams:
    """The `SegmentParams` that `segment_gestures(times, angles, params, **overrides)`
    cuts by: `params` (None: the defaults) with the fields named in `overrides`
    replaced. Raises `InputError` for a `params` that is not a `SegmentParams` or an
    override that is not one of its fields (the dataset builders resolve theirs here,
    once, and record them in the dataset's metadata)."""
    return _params(params, overrides)


def _check_stream(times, angles) -> tuple[np.ndarray, np.ndarray]:
    times = float_array("times", times, 1, "(T,)")
    angles = float_array("angles", angles, 2, "(T, 4 x L)")
    if times.ndim != 1:
        raise InputError(f"times: expected shape (T,), got shape {times.shape}")
    if angles.ndim != 2 or angles.shape[1] == 0 or angles.shape[1] % 4:
        raise InputError(
            f"angles: expected shape (T, 4 x L) (elevation, azimuth, twist, flexion in degrees "
            f"of each of L limbs), got shape {angles.shape}"
        )
    if angles.shape[0] != times.shape[0]:
        raise InputError(
            f"angles: expected one row per frame time, ({times.shape[0]}, {angles.shape[1]}), "
            f"got shape {angles.shape}"
        )
    bad = np.flatnonzero(~(np.diff(times) > 0))
    if bad.size:
        i = int(bad[0]) + 1
        raise InputError(
            f"times: expected strictly increasing seconds, but times[{i}] = {times[i]!r} <= "
            f"times[{i - 1}] = {times[i - 1]!r}"
        )
    # float_array keeps a JAX array as JAX (then so does astype); the segmentation's
    # NumPy operations take it alike, so it is typed as the NumPy it is used as
    return (
        typing.cast(np.ndarray, times.astype(np.float64)),
        typing.cast(np.ndarray, angles.astype(np.float64)),
    )


def _running_median(x: np.ndarray, width: int) -> np.ndarray:
    """Median over `width` (odd) frames centred on each frame, edges padded by repetition."""
    if width < 3 or x.shape[0] < width:
        return x
    half = width // 2
    padded = np.concatenate([np.repeat(x[:1], half, 0), x, np.repeat(x[-1:], half, 0)])
    windows = np.lib.stride_tricks.sliding_window_view(padded, width, axis=0)
    return np.median(windows, axis=-1)


def smooth_derivative(
    times: np.ndarray, values: np.ndarray, sigma: float
) -> tuple[np.ndarray, np.ndarray]:
    """Local quadratic fit with Gaussian weights on non-uniform times.

    **Arguments:**

    - `times`: `(T,)` seconds, strictly increasing.
    - `values`: `(T, D)`, any unit.
    - `sigma`: the Gaussian weight's width, seconds.

    **Returns:** `(smoothed (T, D), derivative (T, D) per second)`: the fit's value and
    slope at each frame. At the ends the window is one-sided, which the fit handles.
    """
    t = times.shape[0]
    dt = float(np.median(np.diff(times)))
    half = max(2, int(np.ceil(3.0 * sigma / dt)))
    offsets = np.arange(-half, half + 1)
    idx = np.arange(t)[:, None] + offsets[None, :]
    valid = (idx >= 0) & (idx < t)
    idx = np.clip(idx, 0, t - 1)
    h = np.where(valid, times[idx] - times[:, None], 0.0) / sigma  # (T, W), in sigmas
    w = np.where(valid, np.exp(-0.5 * h**2), 0.0)
    basis = np.stack([np.ones_like(h), h, h * h], -1)  # (T, W, 3)
    normal = np.einsum("tw,twi,twj->tij", w, basis, basis) + 1e-9 * np.eye(3)
    rhs = np.einsum("tw,twi,twd->tid", w, basis, values[idx])
    coef = np.linalg.solve(normal, rhs)  # (T, 3, D)
    return coef[:, 0], coef[:, 1] / sigma


def _runs(mask: np.ndarray) -> np.ndarray:
    """`(K, 2)` [start, stop) of the runs of True in a boolean `(T,)` mask."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return np.stack([np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)], -1)


def segment_signals(
    times, angles, params: SegmentParams | None = None, **overrides
) -> SegmentSignals:
    """The smoothed angles, speeds and rest distances that `segment_gestures` thresholds.

    Arguments as for `segment_gestures`; see `SegmentSignals` for what it holds.
    """
    p = _params(params, overrides)
    times, angles = _check_stream(times, angles)
    return _signals(times, angles, p)


def _signals(times: np.ndarray, angles: np.ndarray, p: SegmentParams) -> SegmentSignals:
    """Steps 1-6 on the whole recording."""
    t = times.shape[0]
    if t < 3:
        raise InputError(f"times: expected at least 3 frames to segment, got T = {t}")
    n_limbs = angles.shape[1] // 4
    dt = float(np.median(np.diff(times)))
    smoothed, velocity = smooth_derivative(
        times, _running_median(angles, _odd_frames(p.despike_s, dt)), p.smooth_s
    )
    limb_speed = _limb_speed(smoothed, velocity, p)
    sm = smoothed.reshape(t, n_limbs, 4)
    upper = swing_matrix(sm[:, :, 0], sm[:, :, 1])[..., 0]  # (T, L, 3) unit, torso frame
    rest = np.stack([_rest_frames(sm[:, k], limb_speed[:, k], p) for k in range(n_limbs)], -1)
    # step 5 looks at the sustained motion: angles and speed median-filtered over sustain_s
    sustain = _odd_frames(p.sustain_s, dt)
    steady, steady_velocity = smooth_derivative(times, _running_median(angles, sustain), p.smooth_s)
    sustained = _running_median(_limb_speed(steady, steady_velocity, p), sustain)
    return _rest_signals(
        smoothed, velocity, limb_speed, upper, rest, p, sustained=sustained, sustain=sustain
    )


def _odd_frames(seconds: float, dt: float) -> int:
    """The odd number of frames nearest `seconds` at frame spacing `dt` (at least 1)."""
    n = int(round(seconds / dt)) if seconds > 0 else 1
    return max(1, n + 1 - n % 2)


def _limb_speed(smoothed: np.ndarray, velocity: np.ndarray, p: SegmentParams) -> np.ndarray:
    """Step 2: `(T, L)` degrees/second, each limb's speed from `(T, 4 x L)` smoothed angles
    and their velocities."""
    t, d = smoothed.shape
    sm = smoothed.reshape(t, d // 4, 4)
    vel = velocity.reshape(t, d // 4, 4).copy()
    if p.twist_by_flexion:
        vel[:, :, 2] *= np.sin(np.deg2rad(np.clip(sm[:, :, 3], 0.0, 180.0)))
    return np.sqrt(np.sum(vel**2, axis=-1))


def _rest_frames(sm: np.ndarray, speed: np.ndarray, p: SegmentParams) -> np.ndarray:
    """`(T,)` bool, one limb's rest frames (step 3) from its smoothed angles `sm` `(T, 4)`
    and speed `(T,)`: still frames (slower than `stop_speed`; the slowest fifth if fewer
    than 3 are) within `rest_band` of the lowest still elevation (5th percentile)."""
    still = speed < p.stop_speed
    if np.count_nonzero(still) < 3:
        still = speed <= np.quantile(speed, 0.2)
    lowest = np.percentile(sm[still, 0], 5)
    return still & (sm[:, 0] <= lowest + p.rest_band)


def _rest_signals(
    smoothed,
    velocity,
    limb_speed,
    upper,
    rest,
    p: SegmentParams,
    moving=None,
    sustained=None,
    sustain: int = 1,
) -> SegmentSignals:
    """Steps 3-6 from the limbs' rest frames `rest` `(T, L)`: each limb's rest pose and
    rest distance, the limbs that move (unless `moving` gives them), the combination.
    `sustained`: `(T, L)` the limbs' sustained speeds for the activity (None: their
    speeds); `sustain`: the running-median window, frames (odd), for the reach."""
    t, n_limbs = limb_speed.shape
    sm = smoothed.reshape(t, n_limbs, 4)
    rest_pose = np.zeros((n_limbs, 3))
    d_u = np.zeros((t, n_limbs))
    dist = np.zeros((t, n_limbs))
    for k in range(n_limbs):
        r = rest[:, k]
        rest_dir = upper[r, k].mean(0)
        rest_dir /= np.linalg.norm(rest_dir)
        rest_flex = float(np.median(sm[r, k, 3]))
        d_u[:, k] = np.rad2deg(np.arccos(np.clip(upper[:, k] @ rest_dir, -1.0, 1.0)))
        dist[:, k] = np.hypot(d_u[:, k], p.flexion_weight * (sm[:, k, 3] - rest_flex))
        rest_pose[k] = (np.median(sm[r, k, 0]), np.median(sm[r, k, 1]), rest_flex)
    noise = np.quantile(limb_speed, p.noise_quantile, axis=0)
    activity = np.quantile(
        limb_speed if sustained is None else sustained, p.activity_quantile, axis=0
    )
    reach = np.quantile(_running_median(dist, sustain), p.activity_quantile, axis=0)
    if moving is None:
        moving = (
            (activity >= p.start_speed)
            & (activity >= p.min_activity_ratio * noise)
            & (reach >= p.limb_excursion)
        ) | (n_limbs == 1)
    return SegmentSignals(
        smoothed=smoothed,
        velocity=velocity,
        limb_speed=limb_speed,
        upper=upper,
        rest_frames=rest,
        rest_pose=rest_pose,
        upper_distance=d_u,
        limb_distance=dist,
        noise=noise,
        activity=activity,
        reach=reach,
        moving=moving,
        speed=limb_speed[:, moving].max(axis=1, initial=0.0),
        rest_distance=dist[:, moving].max(axis=1, initial=0.0),
    )


def _local_signals(sig: SegmentSignals, s: int, e: int, p: SegmentParams):
    """The signals of frames `[s, e)` against a local rest pose (step 11), or None when
    those frames hold no still pose away from rest."""
    speed = sig.speed[s:e]
    away = sig.rest_distance[s:e] > p.rest_distance
    if np.count_nonzero(away) < 10:
        return None
    rest = away & (speed <= np.quantile(speed[away], 0.2))
    if np.median(speed[rest]) > p.local_rest_speed:
        return None
    return _rest_signals(
        sig.smoothed[s:e],
        sig.velocity[s:e],
        sig.limb_speed[s:e],
        sig.upper[s:e],
        np.repeat(rest[:, None], sig.moving.size, 1),
        p,
        moving=sig.moving,
    )


def _motion_runs(times, speed, dist, p: SegmentParams) -> list[tuple[int, int]]:
    """Step 7: the motion runs `[start, stop)`, hysteresis on the combined speed."""
    t = times.shape[0]
    fast = speed > p.stop_speed
    for a, b in _runs(~fast):  # dips shorter than min_rest_s do not stop a run
        if 0 < a and b < t and times[b] - times[a - 1] < p.min_rest_s:
            fast[a:b] = True
    return [
        (int(a), int(b))
        for a, b in _runs(fast)
        if np.any(speed[a:b] > p.start_speed) and dist[a:b].max() >= p.min_excursion
    ]


def _near_rest(runs, dist, p: SegmentParams) -> float:
    """Step 8: the rest distance, degrees, within which a pose is near rest."""
    if not runs or p.rest_fraction <= 0:
        return p.rest_distance
    typical = float(np.median([dist[a:b].max() for a, b in runs]))
    return min(p.rest_distance, p.rest_fraction * typical)


def _merge(runs, times, dist, p: SegmentParams, near: float) -> list[tuple[int, int]]:
    """Step 9: consecutive runs joined unless a still gap near rest separates them."""
    merged: list[tuple[int, int]] = []
    for a, b in runs:
        if merged:
            pa, pb = merged[-1]
            if times[a] - times[pb - 1] < p.min_rest_s or dist[pb:a].min() > near:
                merged[-1] = (pa, b)
                continue
        merged.append((a, b))
    return merged


def _split_valleys(
    seg: tuple[int, int],
    dist: np.ndarray,
    speed: np.ndarray,
    times: np.ndarray,
    p: SegmentParams,
    near: float,
) -> list[tuple[int, int]]:
    """Step 10: split `[s, e)` at the deepest clear valley of `dist`, recursively.

    The cut goes in the middle of the valley's slow part (the frames around its slowest
    frame slower than `start_speed`, among those within half a prominence of its
    minimum)."""
    s, e = seg
    if e - s < 5:
        return [seg]
    d = dist[s:e]
    inner = np.arange(1, e - s - 1)
    cand = inner[(d[inner] <= d[inner - 1]) & (d[inner] <= d[inner + 1])]
    if cand.size == 0:
        return [seg]
    left_peak = np.maximum.accumulate(d)[cand]
    right_peak = np.maximum.accumulate(d[::-1])[::-1][cand]
    tt = times[s:e]
    deep = (d[cand] <= near) | (d[cand] <= p.valley_fraction * np.minimum(left_peak, right_peak))
    ok = (
        deep
        & (left_peak - d[cand] >= p.valley_prominence)
        & (right_peak - d[cand] >= p.valley_prominence)
        & (tt[cand] - tt[0] >= p.min_gesture_s)
        & (tt[-1] - tt[cand] >= p.min_gesture_s)
    )
    cand = cand[ok]
    if cand.size == 0:
        return [seg]
    m = int(cand[np.argmin(d[cand])])
    level = d[m] + 0.5 * p.valley_prominence
    lo, hi = m, m + 1
    while lo > 0 and d[lo - 1] <= level:
        lo -= 1
    while hi < d.size and d[hi] <= level:
        hi += 1
    slowest = s + lo + int(np.argmin(speed[s + lo : s + hi]))
    a, b = slowest, slowest + 1  # the slow part of the valley around its slowest frame
    while a > s + lo and speed[a - 1] < p.start_speed:
        a -= 1
    while b < s + hi and speed[b] < p.start_speed:
        b += 1
    k = min(max((a + b) // 2, s + 2), e - 2)
    return _split_valleys((s, k), dist, speed, times, p, near) + _split_valleys(
        (k, e), dist, speed, times, p, near
    )


def _find(times: np.ndarray, sig: SegmentSignals, p: SegmentParams, top: bool):
    """Steps 7-12 (but the padding): the segments `[start, stop)` of one stretch, with
    that stretch's rest estimate in `sig`.

    `top` is True for the whole recording; a stretch re-segmented with its own rest
    pose (step 11) is not re-segmented again."""
    speed, dist = sig.speed, sig.rest_distance
    t = times.shape[0]
    runs = _motion_runs(times, speed, dist, p)
    near = _near_rest(runs, dist, p)
    pieces = [
        piece
        for seg in _merge(runs, times, dist, p, near)
        for piece in _split_valleys(seg, dist, speed, times, p, near)
    ]
    out: list[tuple[int, int]] = []
    for s, e in pieces:
        if top and times[e - 1] - times[s] > p.max_gesture_s:
            local = _local_signals(sig, s, e, p)
            inner = (
                []
                if local is None
                else _find(
                    times[s:e],
                    local,
                    dataclasses.replace(
                        p,
                        min_excursion=p.local_scale * p.min_excursion,
                        rest_distance=p.local_scale * p.rest_distance,
                    ),
                    top=False,
                )
            )
            if len(inner) > 1:
                out.extend((a + s, b + s) for a, b in inner)
                continue
        s, e = _trim(s, e, speed, dist, p, near)
        if e - s < 2 or times[e - 1] - times[s] < p.min_gesture_s:
            continue
        if dist[s:e].max() < p.min_excursion:
            continue
        if p.drop_cut_end and e == t and dist[e - 1] > near:
            continue
        out.append((s, e))
    if top and len(out) >= 3 and p.min_relative_excursion > 0:
        peaks = np.array([dist[s:e].max() for s, e in out])
        keep = (peaks >= p.clear_excursion) | (peaks >= p.min_relative_excursion * np.median(peaks))
        out = [seg for seg, k in zip(out, keep, strict=True) if k]
    return out


def _pad(segs: list[tuple[int, int]], times: np.ndarray, pad_s: float):
    """Widen each segment by `pad_s` seconds each side, never past the middle of a gap."""
    t = times.shape[0]
    out = []
    for i, (s, e) in enumerate(segs):
        lo_lim = 0 if i == 0 else (segs[i - 1][1] + s + 1) // 2
        hi_lim = t if i == len(segs) - 1 else (e + segs[i + 1][0] + 1) // 2
        s2 = int(np.searchsorted(times, times[s] - pad_s, side="left"))
        e2 = int(np.searchsorted(times, times[e - 1] + pad_s, side="right"))
        out.append((max(s2, lo_lim, 0), min(e2, hi_lim, t)))
    return out


def segment_gestures(times, angles, params: SegmentParams | None = None, **overrides) -> np.ndarray:
    """Find the gestures in a continuous recording of one limb or several.

    **Arguments:**

    - `times`: `(T,)` frame times, seconds, strictly increasing (they may jitter).
    - `angles`: `(T, 4 x L)` degrees, elevation, azimuth, twist, flexion of each of `L`
      limbs in any order (`gesture_prims.kinematics.arm_angles`, `leg_angles`,
      `limb_set_angles`; elevation -90 is a hanging arm or a standing leg, flexion 0 a
      straight one). The limbs that move count, the others are ignored (module
      docstring, step 5); `(T, 4)` is one arm, as in the paper.
    - `params`: a `SegmentParams`, None for the defaults.
    - `**overrides`: fields of `SegmentParams` to change, e.g. `start_speed=60.0`.

    **Returns:** `(M, 2)` int64, `[start, stop)` frame indices of the `M` gestures in
    time order, not overlapping; `(0, 2)` if there is none.

    See the module docstring for the method.
    """
    p = _params(params, overrides)
    times, angles = _check_stream(times, angles)
    cuts = np.flatnonzero(np.diff(times) > p.max_gap_s) + 1
    segs = []
    for a, b in zip([0, *cuts], [*cuts, times.shape[0]], strict=True):
        if b - a >= 3:
            sig = _signals(times[a:b], angles[a:b], p)
            piece = _pad(_find(times[a:b], sig, p, top=True), times[a:b], p.pad_s)
            segs.extend((s + a, e + a) for s, e in piece)
    return np.asarray(segs, dtype=np.int64).reshape(-1, 2)


def _trim(s: int, e: int, speed: np.ndarray, dist: np.ndarray, p: SegmentParams, near: float):
    """Drop the still, near-rest frames (within `near` degrees) at both ends of `[s, e)`."""
    quiet = (speed <= p.stop_speed) & (dist <= near)
    while s < e and quiet[s]:
        s += 1
    while e > s and quiet[e - 1]:
        e -= 1
    return s, e


def split_repetitions(
    times,
    angles,
    segments=None,
    n: int = 100,
    spacing: str = "time",
    boundary: str = "not-a-knot",
    params: SegmentParams | None = None,
    **overrides,
) -> tuple[np.ndarray, np.ndarray]:
    """Cut a continuous recording into repetitions and resample each onto `n` samples.

    **Arguments:**

    - `times`, `angles`: `(T,)` seconds and `(T, D)` degrees, the whole recording.
    - `segments`: `(M, 2)` `[start, stop)` frame indices, or None to find them with
      `segment_gestures(times, angles, params, **overrides)` (then `D` is `4 x L`).
    - `n`, `spacing`, `boundary`: as for `gesture_prims.resample_many`.

    **Returns:** `(X (M, n, D) degrees, segments (M, 2))`. Raises `InputError` when no
    segment is found or a segment has fewer than 2 frames.
    """
    if segments is None:
        segments = segment_gestures(times, angles, params, **overrides)
    times = float_array("times", times, 1, "(T,)")
    angles = float_array("angles", angles, 2, "(T, D)")
    segments = _check_segments(segments, times.shape[0])
    if segments.shape[0] == 0:
        raise InputError("segments: no gesture found in the recording; expected at least one")
    # NumPy pieces, as the core accepts; `spacing` and `boundary` are checked there
    x = resample_many(
        [typing.cast(Array, times[a:b]) for a, b in segments],
        [typing.cast(Array, angles[a:b]) for a, b in segments],
        n=n,
        spacing=typing.cast(Spacing, spacing),
        boundary=typing.cast(Boundary, boundary),
    )
    return np.asarray(x), segments


def _check_segments(segments, t: int) -> np.ndarray:
    """`segments` as an `(M, 2)` int64 array of valid `[start, stop)` indices into `T = t`."""
    seg = np.asarray(segments)
    if seg.size == 0:
        return np.zeros((0, 2), np.int64)
    if seg.ndim != 2 or seg.shape[1] != 2:
        raise InputError(f"segments: expected shape (M, 2) [start, stop), got shape {seg.shape}")
    if not np.issubdtype(seg.dtype, np.integer):
        if not (np.issubdtype(seg.dtype, np.floating) and np.all(np.mod(seg, 1) == 0)):
            raise InputError(f"segments: expected integer frame indices, got {seg.dtype} values")
    seg = seg.astype(np.int64)
    for i, (a, b) in enumerate(seg):
        if not (0 <= a and a + 2 <= b <= t):
            raise InputError(
                f"segments[{i}]: expected 0 <= start, stop <= {t} and at least 2 frames, "
                f"got [{a}, {b})"
            )
    return seg


def segment_overlap(found, truth) -> np.ndarray:
    """How well found segments match true ones: intersection over union.

    **Arguments:** `found` `(M, 2)` and `truth` `(K, 2)`, `[start, stop)` frame indices.

    **Returns:** `(K,)`: for each true interval, its intersection over union (in frames)
    with the found segment that overlaps it most; 0 where none does.
    """
    found = np.asarray(found, dtype=float).reshape(-1, 2)
    truth = np.asarray(truth, dtype=float).reshape(-1, 2)
    if found.shape[0] == 0:
        return np.zeros(truth.shape[0])
    lo = np.maximum(truth[:, None, 0], found[None, :, 0])
    hi = np.minimum(truth[:, None, 1], found[None, :, 1])
    inter = np.clip(hi - lo, 0, None)
    size_t = truth[:, 1] - truth[:, 0]
    size_f = found[:, 1] - found[:, 0]
    union = size_t[:, None] + size_f[None, :] - inter
    iou = np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)
    return iou.max(axis=1)
