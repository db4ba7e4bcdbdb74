"""Arm kinematics: four sensors (torso, shoulder, elbow, wrist) to four angles and back.

See `_angles.py` for the frames and the swing-twist parametrisation.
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
)

__all__ = [
    "ANGLE_NAMES",
    "MIN_FLEXION",
    "arm_angles",
    "arm_positions",
    "rotvec_matrix",
    "segment_lengths",
    "swing_matrix",
    "torso_frame_from_joints",
]
