"""Arm kinematics: swing-twist angles from four sensors, and back."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gesture_prims import InputError
from gesture_prims.kinematics import (
    arm_angles,
    arm_positions,
    segment_lengths,
    swing_matrix,
    torso_frame_from_joints,
)

T = 400


def _paths(rng):
    """Random smooth angle paths through the hard directions: hanging, forward, right,
    overhead, across the body; flexion 2..150 degrees."""
    t = np.linspace(0, 1, T)
    c = rng.uniform(0.5, 3, size=4)
    elevation = -90 + 170 * np.sin(np.pi * t * c[0] / 2) ** 2
    azimuth = 90 * np.sin(2 * np.pi * c[1] * t + rng.uniform(0, 6))
    twist = 60 * np.sin(2 * np.pi * c[2] * t) + rng.uniform(-30, 30)
    flexion = 2 + 148 * np.sin(np.pi * c[3] * t) ** 2
    return np.stack([elevation, azimuth, twist, flexion], -1)


@pytest.mark.parametrize("seed", range(5))
def test_round_trip_in_a_rotated_shifted_frame(seed):
    rng = np.random.default_rng(seed)
    angles = _paths(rng)
    frame = Rotation.random(random_state=seed).as_matrix()
    torso = Rotation.from_rotvec(rng.normal(scale=0.1, size=(T, 3))).as_matrix()
    torso_rot = frame @ torso  # the body sways inside a rotated tracker frame
    shoulder = rng.normal(scale=50, size=3) + rng.normal(scale=0.5, size=(T, 3))
    elbow, wrist = arm_positions(angles, torso_rot, shoulder, 31.0, 27.5)
    back = arm_angles(torso_rot, shoulder, elbow, wrist)
    np.testing.assert_allclose(back[:, 3], angles[:, 3], atol=1e-9)  # flexion exact
    np.testing.assert_allclose(back[:, :2], angles[:, :2], atol=1e-9)
    e2, w2 = arm_positions(back, torso_rot, shoulder, 31.0, 27.5)
    assert np.abs(e2 - elbow).max() < 0.1 and np.abs(w2 - wrist).max() < 0.1  # cm: 1 mm
    bent = angles[:, 3] > 20
    np.testing.assert_allclose(back[bent, 2], angles[bent, 2], atol=1e-7)
    assert np.abs(np.diff(back[bent, 2])).max() < 30


def test_key_directions_have_no_gimbal_lock():
    # hanging, forward, right, overhead, left across the body
    u = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0], [0, 0, -1], [0.3, -0.95, 0.0]], float)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    shoulder = np.zeros((5, 3))
    elbow = 30 * u
    wrist = elbow + 25 * np.array([1.0, 0.0, -1.0]) / np.sqrt(2)
    ang = arm_angles(np.eye(3), shoulder, elbow, wrist)
    np.testing.assert_allclose(ang[:4, :2], [[-90, 0], [0, 0], [0, 90], [90, 0]], atol=1e-9)
    # the swing's first column is the arm direction
    np.testing.assert_allclose(swing_matrix(ang[:, 0], ang[:, 1])[:, :, 0], u, atol=1e-12)


def test_twist_from_the_upper_arm_sensor_with_a_straight_elbow(rng):
    angles = _paths(rng)
    angles[:, 3] = 0.0  # straight elbow: the forearm says nothing about the twist
    shoulder = np.zeros((T, 3))
    elbow, wrist = arm_positions(angles, np.eye(3), shoulder, 30.0, 28.0)
    swing = swing_matrix(angles[:, 0], angles[:, 1])
    tw = np.deg2rad(angles[:, 2])
    # a sensor on the upper arm whose z axis is the twisted b1 = R_s(-z) direction
    axis = np.cos(tw)[:, None] * -swing[:, :, 2] + np.sin(tw)[:, None] * swing[:, :, 1]
    sensor = np.stack([swing[:, :, 0], np.cross(axis, swing[:, :, 0]), axis], -1)
    got = arm_angles(np.eye(3), shoulder, elbow, wrist, upper_arm_rot=sensor)
    np.testing.assert_allclose(got[:, 2], angles[:, 2], atol=1e-9)
    no_sensor = arm_angles(np.eye(3), shoulder, elbow, wrist)
    assert np.all(no_sensor[:, 2] == 0)  # documented: defined nowhere -> 0


def test_mirror_makes_a_left_arm_read_like_a_right_arm(rng):
    angles = _paths(rng)
    shoulder = np.zeros((T, 3))
    elbow, wrist = arm_positions(angles, np.eye(3), shoulder, 30.0, 28.0)
    flip = np.array([1.0, -1.0, 1.0])
    left = arm_angles(np.eye(3), shoulder, elbow * flip, wrist * flip, mirror=True)
    np.testing.assert_allclose(left, arm_angles(np.eye(3), shoulder, elbow, wrist), atol=1e-9)


def test_torso_frame_from_joints_matches_a_known_frame():
    rot = Rotation.from_euler("zyx", [40, 10, -5], degrees=True).as_matrix()
    local = {"spine": [0, 0, 0], "neck": [0, 0, -40], "left": [0, -18, -38], "right": [0, 18, -38]}
    pts = {k: (rot @ np.array(v, float))[None] + [[1.0, 2.0, 3.0]] for k, v in local.items()}
    frame = torso_frame_from_joints(pts["spine"], pts["neck"], pts["left"], pts["right"])
    np.testing.assert_allclose(frame[0], rot, atol=1e-12)


def test_segment_lengths_are_robust_to_glitches(rng):
    shoulder = np.zeros((100, 3))
    elbow = np.tile([0.0, 0.0, 30.0], (100, 1))
    wrist = elbow + [0.0, 0.0, 25.0]
    elbow[::10] += 20.0  # 10 % glitches
    up, fore = segment_lengths(shoulder, elbow, wrist)
    assert up == pytest.approx(30.0) and fore == pytest.approx(25.0)


@pytest.mark.unchecked
def test_bad_input_is_named():
    with pytest.raises(InputError, match="elbow: expected positions of shape"):
        arm_angles(np.eye(3), np.zeros((5, 3)), np.zeros((5, 2)), np.zeros((5, 3)))
    with pytest.raises(InputError, match="wrist: NaN"):
        arm_angles(np.eye(3), np.zeros((2, 3)), np.ones((2, 3)), np.array([[1, 2, np.nan]] * 2))
    with pytest.raises(InputError, match="torso_rot: not rotation"):
        arm_angles(2 * np.eye(3), np.zeros((2, 3)), np.ones((2, 3)), np.ones((2, 3)) * 2)
    with pytest.raises(InputError, match="zero-length"):
        arm_angles(np.eye(3), np.zeros((2, 3)), np.zeros((2, 3)), np.ones((2, 3)))
