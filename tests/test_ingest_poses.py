"""Attitude matrices, pose conversion, and the emulator's default arm motion."""

import numpy as np
import pytest

from gesture_prims import InputError
from gesture_prims.ingest import (
    FOREARM_CM,
    UPPER_ARM_CM,
    arm_motion,
    attitude_angles,
    attitude_matrix,
    records_to_poses,
)


def _rz(d):
    c, s = np.cos(np.deg2rad(d)), np.sin(np.deg2rad(d))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _ry(d):
    c, s = np.cos(np.deg2rad(d)), np.sin(np.deg2rad(d))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rx(d):
    c, s = np.cos(np.deg2rad(d)), np.sin(np.deg2rad(d))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def test_attitude_matrix_is_rz_ry_rx():
    rng = np.random.default_rng(0)
    for az, el, roll in rng.uniform(-180, 180, (20, 3)):
        np.testing.assert_allclose(
            attitude_matrix(az, el, roll), _rz(az) @ _ry(el) @ _rx(roll), atol=1e-12
        )
    # azimuth 90 turns the receiver's x axis onto the transmitter's y axis
    np.testing.assert_allclose(attitude_matrix(90, 0, 0)[:, 0], [0, 1, 0], atol=1e-12)


def test_attitude_matrix_vectorised_orthonormal():
    rng = np.random.default_rng(1)
    az = rng.uniform(-180, 180, (5, 1))
    el = rng.uniform(-90, 90, (4,))
    rot = attitude_matrix(az, el, 30.0)
    assert rot.shape == (5, 4, 3, 3)
    np.testing.assert_allclose(
        rot @ np.swapaxes(rot, -1, -2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-12)
    np.testing.assert_allclose(rot[2, 3], attitude_matrix(az[2, 0], el[3], 30.0), atol=1e-15)


def test_attitude_angles_inverts():
    rng = np.random.default_rng(2)
    ang = rng.uniform([-179, -89, -179], [179, 89, 179], (50, 3))
    back = attitude_angles(attitude_matrix(ang[:, 0], ang[:, 1], ang[:, 2]))
    np.testing.assert_allclose(back, ang, atol=1e-9)
    locked = attitude_matrix(30.0, 90.0, 0.0)
    np.testing.assert_allclose(attitude_matrix(*attitude_angles(locked)), locked, atol=1e-9)


def test_records_to_poses_units_and_nan():
    pos = np.array([[[1.0, 2.0, 3.0], [np.nan, np.nan, np.nan]]])  # (T=1, S=2, 3)
    ang = np.array([[[90.0, 0.0, 0.0], [np.nan, np.nan, np.nan]]])
    p_cm, rot = records_to_poses(pos, ang, units="inches")
    np.testing.assert_allclose(p_cm[0, 0], [2.54, 5.08, 7.62])
    assert rot.shape == (1, 2, 3, 3)
    np.testing.assert_allclose(rot[0, 0], _rz(90), atol=1e-12)
    assert np.isnan(p_cm[0, 1]).all() and np.isnan(rot[0, 1]).all()
    p_cm, _ = records_to_poses(pos, ang)
    np.testing.assert_array_equal(p_cm[0, 0], pos[0, 0])
    with pytest.raises(InputError, match="units"):
        records_to_poses(pos, ang, units="mm")
    with pytest.raises(InputError, match="angles"):
        records_to_poses(pos, ang[..., :2])


def test_arm_motion_is_a_plausible_arm():
    """Torso still; segments 30 and 28 cm along the reported sensors' x axes; smooth."""
    ts = np.linspace(0, 20, 2001)
    pos, ang = zip(*(arm_motion(t) for t in ts), strict=True)
    pos, ang = np.array(pos), np.array(ang)
    assert pos.shape == ang.shape == (len(ts), 4, 3)
    np.testing.assert_array_equal(pos[:, 0], pos[:1, 0].repeat(len(ts), 0))
    rot = attitude_matrix(ang[..., 0], ang[..., 1], ang[..., 2])
    np.testing.assert_allclose(pos[:, 2] - pos[:, 1], UPPER_ARM_CM * rot[:, 1, :, 0], atol=1e-9)
    np.testing.assert_allclose(pos[:, 3] - pos[:, 2], FOREARM_CM * rot[:, 2, :, 0], atol=1e-9)
    assert np.linalg.norm(pos[:, 1] - pos[:, 0], axis=1).max() < 40  # shoulder near torso
    assert np.abs(ang[..., 1]).max() < 80  # clear of gimbal lock
    step = np.abs(np.diff(pos, axis=0)).max()  # 10 ms apart
    assert step < 1.0
    assert np.ptp(pos[:, 3], axis=0).max() > 20  # the wrist really moves
