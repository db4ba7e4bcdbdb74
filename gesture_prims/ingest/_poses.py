"""Sensor poses from FASTRAK records: attitude matrices and unit conversion (NumPy).

FASTRAK orientation is the Euler triple azimuth, elevation, roll (degrees) of the
receiver relative to the transmitter, applied in that order about z, then the new y,
then the new x:

    R = Rz(azimuth) @ Ry(elevation) @ Rx(roll)

The columns of R are the receiver's x, y, z axes written in transmitter coordinates (the
"direction cosines" of output items 5-7), so ``R @ v`` maps a vector from the receiver's
frame to the transmitter's.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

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
    a, e, r = np.broadcast_arrays(*(np.deg2rad(np.asarray(x, dtype=float))
                                    for x in (azimuth, elevation, roll)))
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
    rot = np.asarray(rotation, dtype=float)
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
    pos = np.asarray(positions, dtype=float)
    ang = np.asarray(angles, dtype=float)
    if pos.shape[-1:] != (3,):
        raise InputError(f"positions: expected shape (..., 3), got {pos.shape}")
    if ang.shape != pos.shape:
        raise InputError(f"angles: expected the shape of positions {pos.shape}, got {ang.shape}")
    if units == "inches":
        pos = pos * CM_PER_INCH
    return pos, attitude_matrix(ang[..., 0], ang[..., 1], ang[..., 2])
