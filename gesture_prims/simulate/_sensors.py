"""From true arm angles to the four FASTRAK receivers' poses in a tracker frame.

Stations: 1 torso, 2 shoulder, 3 elbow (on the upper arm), 4 wrist (on the
forearm). The body stands somewhere in front of the transmitter, turned and
tilted at random and swaying slowly, so the tracker frame is rotated and
shifted with respect to the body; positions are cm, attitudes rotation
matrices (columns: the receiver's axes in tracker coordinates).

Receiver attitudes: the torso receiver's axes are the torso's (forward,
right, down). The elbow receiver turns with the humerus: x along the upper
arm, z the twisted bend direction `cos(twist) b1 + sin(twist) b2` (see
`gesture_prims.kinematics`), so `arm_angles(..., upper_arm_rot=R3)` (its
default `twist_axis=2`) recovers the twist even with a straight elbow. The
wrist receiver: x along the forearm, z perpendicular to it in the bend plane.
"""

from dataclasses import dataclass

import numpy as np

from ..ingest import attitude_matrix
from ..kinematics import arm_positions, rotvec_matrix, swing_matrix
from ._performer import Session

STATIONS = (1, 2, 3, 4)
STATION_NAMES = ("torso", "shoulder", "elbow", "wrist")


@dataclass(frozen=True)
class SensorStream:
    """Receiver poses per frame: `positions` `(T, 4, 3)` cm and `rotations`
    `(T, 4, 3, 3)`, stations 1..4, in the tracker frame; `times` `(T,)` s."""

    times: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray


def _frame(x_axis: np.ndarray, z_hint: np.ndarray) -> np.ndarray:
    """Right-handed frame with x = `x_axis` and z the part of `z_hint` orthogonal to it."""
    z = z_hint - np.sum(z_hint * x_axis, -1, keepdims=True) * x_axis
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    y = np.cross(z, x_axis)
    return np.stack([x_axis, y, z], -1)


def sensor_stream(
    session: Session,
    rng: np.random.Generator,
    position_noise: float = 0.05,
    angle_noise: float = 0.1,
) -> SensorStream:
    """The receivers' poses for a session, with noise.

    - `position_noise`: standard deviation of the position noise, cm.
    - `angle_noise`: standard deviation of the attitude noise, degrees.
    """
    t = session.times
    n = len(t)
    sub = session.subject
    # body placement: somewhere in front of the transmitter, turned and tilted
    place = attitude_matrix(rng.uniform(-180, 180), rng.normal(0, 4), rng.normal(0, 4))
    sway = rotvec_matrix(
        np.deg2rad(1.5)
        * np.sin(2 * np.pi * np.outer(t, rng.uniform(0.05, 0.2, 3)) + rng.uniform(0, 6, 3))
    )
    torso_rot = place @ sway  # (T, 3, 3)
    torso_pos = rng.uniform([-60, -60, -20], [60, 60, 20]) + 2.0 * np.sin(
        2 * np.pi * np.outer(t, rng.uniform(0.05, 0.15, 3))
    )
    shoulder = torso_pos + np.einsum("tij,j->ti", torso_rot, np.asarray(sub.shoulder_offset))
    elbow, wrist = arm_positions(session.angles, torso_rot, shoulder, sub.upper_len, sub.fore_len)
    swing = swing_matrix(session.angles[:, 0], session.angles[:, 1])
    tw = np.deg2rad(session.angles[:, 2])[:, None]
    bend = np.cos(tw) * -swing[:, :, 2] + np.sin(tw) * swing[:, :, 1]  # torso frame
    upper_local = _frame(swing[:, :, 0], bend)
    fore_dir = (wrist - elbow) / sub.fore_len
    upper_rot = torso_rot @ upper_local
    wrist_rot = _frame(fore_dir, upper_rot[:, :, 2] - fore_dir)
    positions = np.stack([torso_pos, shoulder, elbow, wrist], 1)
    rotations = np.stack([torso_rot, torso_rot, upper_rot, wrist_rot], 1)
    positions = positions + rng.normal(scale=position_noise, size=positions.shape)
    noise = rotvec_matrix(np.deg2rad(angle_noise) * rng.normal(size=(n, 4, 3)))
    rotations = rotations @ noise
    return SensorStream(t, positions, rotations)
