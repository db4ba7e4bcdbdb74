"""Limb kinematics: joint positions (or sensors) to four angles per limb and back.

See `_angles.py` for the frames and the swing-twist parametrisation, `_limbs.py`
for the limbs (arms and legs) and limb sets.
"""

from ._angles import (
    ANGLE_NAMES,
    MIN_FLEXION,
    arm_angles,
    arm_positions,
    rotvec_matrix,
    segment_lengths,
    swing_matrix,
    torso_frame_from_joints,
    twist_without_drift,
)
from ._limbs import (
    AZIMUTH_PERIOD,
    DEFAULT_LIMBS,
    LIMBS,
    TWIST_PERIOD,
    check_limbs,
    leg_angles,
    limb_angle_names,
    limb_columns,
    limb_periods,
    limb_set_angles,
    limbs_from_angle_names,
)

__all__ = [
    "ANGLE_NAMES",
    "DEFAULT_LIMBS",
    "LIMBS",
    "MIN_FLEXION",
    "AZIMUTH_PERIOD",
    "TWIST_PERIOD",
    "arm_angles",
    "arm_positions",
    "check_limbs",
    "leg_angles",
    "limb_angle_names",
    "limb_columns",
    "limb_periods",
    "limb_set_angles",
    "limbs_from_angle_names",
    "rotvec_matrix",
    "segment_lengths",
    "swing_matrix",
    "torso_frame_from_joints",
    "twist_without_drift",
]
