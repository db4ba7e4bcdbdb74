"""Sensor poses from FASTRAK records: attitude matrices and unit conversion (NumPy).

FASTRAK orientation is the Euler triple azimuth, elevation, roll (degrees) of the
receiver relative to the transmitter, applied in that order about z, then the new y,
then the new x:

    R = Rz(azimuth) @ Ry(elevation) @ Rx(roll)

The columns of R are the receiver's x, y, z axes written in transmitter coordinates, so
``R @ v`` maps a vector from the receiver's frame to the transmitter's. Output items 5, 6
and 7 (the x, y and z direction cosines of the receiver's x, y, z axes) are the rows of
R; item 11, the quaternion (q0, q1, q2, q3), is the same rotation (`quaternion_matrix`).
`load_recording` turns whichever of them a recording holds into R.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from .._checks import real_array
from .._errors import InputError
from ._commands import CM_PER_INCH, check_units


def attitude_matrix(azimuth, elevation, roll) -> Float[np.ndarray, "... 3 3"]:
    """Rotation matrices ``Rz(azimuth) Ry(elevation) Rx(roll)``.

    Args:
        azimuth, elevation, roll: angles in degrees, arrays of any broadcastable shapes
            (...). NaN gives a NaN matrix.

    Returns:
        (..., 3, 3) float64 rotation matrices; columns are the receiver's axes in
        transmitter coordinates.
    """
    angles = [
        real_array(name, x, "(...) degrees", allow_nan=True)
        for name, x in (("azimuth", azimuth), ("elevation", elevation), ("roll", roll))
    ]
    try:
        a, e, r = np.broadcast_arrays(*(np.deg2rad(x) for x in angles))
    except ValueError:
        raise InputError(
            f"azimuth, elevation, roll: expected broadcastable shapes, got "
            f"{[x.shape for x in angles]}"
        ) from None
    ca, sa = np.cos(a), np.sin(a)
    ce, se = np.cos(e), np.sin(e)
    cr, sr = np.cos(r), np.sin(r)
    rows = [
        [ca * ce, ca * se * sr - sa * cr, ca * se * cr + sa * sr],
        [sa * ce, sa * se * sr + ca * cr, sa * se * cr - ca * sr],
        [-se, ce * sr, ce * cr],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def attitude_angles(rotation) -> Float[np.ndarray, "... 3"]:
    """The inverse of `attitude_matrix`: (azimuth, elevation, roll) in degrees.

    Args:
        rotation: (..., 3, 3) rotation matrices.

    Returns:
        (..., 3) degrees, azimuth and roll in [-180, 180], elevation in [-90, 90]. At
        elevation +-90 (gimbal lock) roll is returned as 0 and azimuth absorbs the rest.
    """
    rot = real_array("rotation", rotation, "(..., 3, 3)", allow_nan=True)
    if rot.shape[-2:] != (3, 3):
        raise InputError(f"rotation: expected shape (..., 3, 3), got {rot.shape}")
    el = np.arcsin(np.clip(-rot[..., 2, 0], -1.0, 1.0))
    az = np.arctan2(rot[..., 1, 0], rot[..., 0, 0])
    roll = np.arctan2(rot[..., 2, 1], rot[..., 2, 2])
    lock = np.hypot(rot[..., 0, 0], rot[..., 1, 0]) < 1e-9
    if np.any(lock):
        az = np.where(lock, np.arctan2(-rot[..., 0, 1], rot[..., 1, 1]), az)
        roll = np.where(lock, 0.0, roll)
    return np.rad2deg(np.stack([az, el, roll], axis=-1))


def records_to_poses(
    positions, angles, units: str = "cm"
) -> tuple[Float[np.ndarray, "... 3"], Float[np.ndarray, "... 3 3"]]:
    """Positions in centimetres and rotation matrices from FASTRAK position/angle values.

    Args:
        positions: (..., 3) x, y, z in `units` (e.g. a recording's (T, S, 3)).
        angles: (..., 3) azimuth, elevation, roll in degrees, same leading shape.
        units: "cm" or "inches", the units of `positions` (inches are multiplied by 2.54).

    Returns:
        (positions_cm (..., 3), rotations (..., 3, 3)); NaN entries stay NaN.
    """
    units = check_units(units)
    pos = real_array("positions", positions, "(..., 3)", allow_nan=True)
    ang = real_array("angles", angles, "(..., 3) degrees", allow_nan=True)
    if pos.shape[-1:] != (3,):
        raise InputError(f"positions: expected shape (..., 3), got {pos.shape}")
    if ang.shape != pos.shape:
        raise InputError(f"angles: expected the shape of positions {pos.shape}, got {ang.shape}")
    if units == "inches":
        pos = pos * CM_PER_INCH
    return pos, attitude_matrix(ang[..., 0], ang[..., 1], ang[..., 2])


def quaternion_matrix(quaternion) -> Float[np.ndarray, "... 3 3"]:
    """Rotation matrices of quaternions (q0, q1, q2, q3) = (w, x, y, z), as the FASTRAK's
    output item 11 gives them: the same attitude matrix as `attitude_matrix` (columns are
    the receiver's axes in transmitter coordinates).

    Args:
        quaternion: (..., 4) quaternions, scalar first; normalised here (the unit's ASCII
            output keeps four decimals, so its quaternions are unit only to about 1e-4).
            A zero or NaN quaternion gives a NaN matrix.

    Returns:
        (..., 3, 3) float64 rotation matrices.
    """
    q = real_array("quaternion", quaternion, "(..., 4)", allow_nan=True)
    if q.shape[-1:] != (4,):
        raise InputError(f"quaternion: expected shape (..., 4), got {q.shape}")
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        q = q / np.where(norm > 0, norm, np.nan)
    w, x, y, z = (q[..., i] for i in range(4))
    rows = [
        [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def matrix_quaternion(rotation) -> Float[np.ndarray, "... 4"]:
    """The inverse of `quaternion_matrix`: unit quaternions (w, x, y, z) with w >= 0.

    Args:
        rotation: (..., 3, 3) rotation matrices.

    Returns:
        (..., 4) float64 quaternions, scalar first (Shepperd's method: the largest of
        w, x, y, z is found first, so it is accurate for every rotation).
    """
    r = real_array("rotation", rotation, "(..., 3, 3)", allow_nan=True)
    if r.shape[-2:] != (3, 3):
        raise InputError(f"rotation: expected shape (..., 3, 3), got {r.shape}")
    m = r.reshape(-1, 3, 3)
    trace = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack([trace, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    k = np.argmax(np.nan_to_num(cand, nan=-np.inf), axis=1)
    q = np.empty((m.shape[0], 4))
    with np.errstate(invalid="ignore", divide="ignore"):
        for case in range(4):
            sel = k == case
            if not np.any(sel):
                continue
            a = m[sel]
            if case == 0:
                s = 2.0 * np.sqrt(1.0 + a[:, 0, 0] + a[:, 1, 1] + a[:, 2, 2])
                part = [
                    0.25 * s,
                    (a[:, 2, 1] - a[:, 1, 2]) / s,
                    (a[:, 0, 2] - a[:, 2, 0]) / s,
                    (a[:, 1, 0] - a[:, 0, 1]) / s,
                ]
            elif case == 1:
                s = 2.0 * np.sqrt(1.0 + a[:, 0, 0] - a[:, 1, 1] - a[:, 2, 2])
                part = [
                    (a[:, 2, 1] - a[:, 1, 2]) / s,
                    0.25 * s,
                    (a[:, 0, 1] + a[:, 1, 0]) / s,
                    (a[:, 0, 2] + a[:, 2, 0]) / s,
                ]
            elif case == 2:
                s = 2.0 * np.sqrt(1.0 - a[:, 0, 0] + a[:, 1, 1] - a[:, 2, 2])
                part = [
                    (a[:, 0, 2] - a[:, 2, 0]) / s,
                    (a[:, 0, 1] + a[:, 1, 0]) / s,
                    0.25 * s,
                    (a[:, 1, 2] + a[:, 2, 1]) / s,
                ]
            else:
                s = 2.0 * np.sqrt(1.0 - a[:, 0, 0] - a[:, 1, 1] + a[:, 2, 2])
                part = [
                    (a[:, 1, 0] - a[:, 0, 1]) / s,
                    (a[:, 0, 2] + a[:, 2, 0]) / s,
                    (a[:, 1, 2] + a[:, 2, 1]) / s,
                    0.25 * s,
                ]
            q[sel] = np.stack(part, axis=1)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(r.shape[:-2] + (4,))


def dircos_matrix(xdircos, ydircos, zdircos) -> Float[np.ndarray, "... 3 3"]:
    """Rotation matrices from the FASTRAK's direction-cosine items 5, 6 and 7.

    Args:
        xdircos, ydircos, zdircos: (..., 3) each, the x, y and z direction cosines of
            the receiver's x, y, z axes (rows 0, 1, 2 of the attitude matrix).

    Returns:
        (..., 3, 3) the nearest rotation matrices (polar decomposition: the unit's four
        decimals leave the rows orthonormal only to about 1e-4); NaN rows give NaN.
    """
    rows = [
        real_array(name, v, "(..., 3)", allow_nan=True)
        for name, v in (("xdircos", xdircos), ("ydircos", ydircos), ("zdircos", zdircos))
    ]
    if len({v.shape for v in rows}) != 1:
        raise InputError(
            f"direction cosines: expected three (..., 3) arrays of one shape, got "
            f"{[v.shape for v in rows]}"
        )
    m = np.stack(rows, axis=-2)
    if m.shape[-2:] != (3, 3):
        raise InputError(f"direction cosines: expected three (..., 3) arrays, got {m.shape}")
    bad = np.any(np.isnan(m), axis=(-2, -1))
    u, _, vt = np.linalg.svd(np.where(bad[..., None, None], np.eye(3), m))
    out = u @ vt
    return np.where(bad[..., None, None], np.nan, out)


def angles_quaternion(azimuth, elevation, roll) -> Float[np.ndarray, "... 4"]:
    """The quaternion (w, x, y, z), w >= 0, of ``attitude_matrix(azimuth, elevation,
    roll)`` in closed form: ``qz(azimuth) qy(elevation) qx(roll)``.

    Args:
        azimuth, elevation, roll: angles in degrees, broadcastable arrays (...).

    Returns:
        (..., 4) float64 unit quaternions.
    """
    a, e, r = np.broadcast_arrays(
        *(np.deg2rad(np.asarray(x, dtype=float)) / 2 for x in (azimuth, elevation, roll))
    )
    ca, sa, ce, se, cr, sr = np.cos(a), np.sin(a), np.cos(e), np.sin(e), np.cos(r), np.sin(r)
    q = np.stack(
        [
            ca * ce * cr + sa * se * sr,
            ca * ce * sr - sa * se * cr,
            ca * se * cr + sa * ce * sr,
            sa * ce * cr - ca * se * sr,
        ],
        axis=-1,
    )
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)
