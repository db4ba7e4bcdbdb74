"""The simulator, and the kinematics acceptance on all eight simulated gestures."""

import numpy as np
import pytest

from gesture_prims._cli import main
from gesture_prims.ingest import attitude_matrix, load_recording
from gesture_prims.kinematics import arm_angles, arm_positions
from gesture_prims.simulate import (
    GESTURE_NAMES,
    make_subjects,
    perform,
    sensor_stream,
    simulate_dataset,
)


@pytest.fixture(scope="module")
def sessions():
    rng = np.random.default_rng(7)
    subjects = make_subjects(3, rng)
    return [(perform(s, list(range(8)), 2, rng), rng) for s in subjects]


def test_round_trip_on_every_gesture_from_a_rotated_shifted_frame(sessions):
    for session, rng in sessions:
        stream = sensor_stream(session, rng, position_noise=0.0, angle_noise=0.0)
        # see it all from a further rotated and shifted tracker frame
        frame = attitude_matrix(123.0, 31.0, -47.0)
        pos = stream.positions @ frame.T + np.array([55.0, -30.0, 12.0])
        rot = frame @ stream.rotations
        angles = arm_angles(rot[:, 0], pos[:, 1], pos[:, 2], pos[:, 3])
        np.testing.assert_allclose(angles[:, 3], session.angles[:, 3], atol=1e-9)  # flexion
        sub = session.subject
        elbow, wrist = arm_positions(angles, rot[:, 0], pos[:, 1], sub.upper_len, sub.fore_len)
        assert np.abs(elbow - pos[:, 2]).max() < 0.1  # cm: within 1 mm
        assert np.abs(wrist - pos[:, 3]).max() < 0.1
        for g in range(8):
            rows = session.segments[session.segments[:, 0] == g]
            for _, start, stop in rows:
                seg = angles[start:stop]
                bent = seg[1:, 3] > 20.0
                steps = np.abs(np.diff(seg, axis=0))[bent]
                assert steps.size == 0 or steps.max() < 30.0, GESTURE_NAMES[g]


def test_upper_arm_sensor_gives_the_twist_everywhere(sessions):
    session, rng = sessions[0]
    stream = sensor_stream(session, rng, position_noise=0.0, angle_noise=0.0)
    pos, rot = stream.positions, stream.rotations
    angles = arm_angles(rot[:, 0], pos[:, 1], pos[:, 2], pos[:, 3], upper_arm_rot=rot[:, 2])
    np.testing.assert_allclose(angles, session.angles, atol=1e-8)


def test_gestures_start_and_end_at_rest_and_differ(sessions):
    session, _ = sessions[0]
    means = []
    for g in range(8):
        _, start, stop = session.segments[session.segments[:, 0] == g][0]
        seg = session.angles[start:stop]
        assert seg[0, 0] < -70 and seg[-1, 0] < -70  # hanging at both ends
        assert seg[:, 0].max() > -60  # and raised in between
        means.append(seg.mean(0))
    dist = np.linalg.norm(np.array(means)[:, None] - np.array(means)[None], axis=-1)
    assert np.all(dist[~np.eye(8, dtype=bool)] > 5)


def test_recordings_load_and_match_the_truth(tmp_path):
    ds = simulate_dataset(tmp_path / "sim", subjects=1, reps=1, seed=3)
    session = ds.sessions[0]
    rec = load_recording(ds.recordings[0])
    assert rec.positions.shape == (len(session.times), 4, 3)
    assert not np.isnan(rec.positions).any() and rec.meta["complete"]
    assert np.all(np.diff(rec.times) > 0)
    assert np.abs(rec.times - session.times).max() < 0.02  # receive times, a few ms late
    pos, rot = rec.poses()
    angles = arm_angles(rot[:, 0], pos[:, 1], pos[:, 2], pos[:, 3], upper_arm_rot=rot[:, 2])
    assert np.abs(angles - session.angles).max() < 3.0  # sensor noise only
    assert np.median(np.abs(angles - session.angles)) < 0.3
    with np.load(tmp_path / "sim" / "truth" / "s1.npz", allow_pickle=False) as truth:
        np.testing.assert_array_equal(truth["segments"], session.segments)
        assert list(truth["gesture_names"]) == list(GESTURE_NAMES)
    lines = (tmp_path / "sim" / "manifest.csv").read_text().splitlines()
    assert lines[0] == "subject,gesture,repetition,source,start,stop" and len(lines) == 9


def test_same_seed_same_bytes(tmp_path):
    a = simulate_dataset(tmp_path / "a", subjects=1, reps=1, seed=5)
    b = simulate_dataset(tmp_path / "b", subjects=1, reps=1, seed=5)
    assert (a.recordings[0] / "raw.bin").read_bytes() == (b.recordings[0] / "raw.bin").read_bytes()


def test_simulate_command(tmp_path, capsys):
    # through the console script's own function, in this process (tests/test_cli.py runs
    # the command-line process itself)
    args = ["simulate", "--out", str(tmp_path / "d"), "--subjects", "1", "--reps", "1"]
    assert main(args) == 0
    assert "1 subjects" in capsys.readouterr().out
    assert (tmp_path / "d" / "recordings" / "s1" / "raw.bin").stat().st_size > 0
    # again into the same folder: refused
    assert main(args) == 2
    assert "already holds" in capsys.readouterr().err


def test_segmentation_finds_every_simulated_gesture(sessions):
    """Acceptance: on the simulator's continuous streams (angles from noisy receivers)
    every gesture is found with IoU >= 0.8 and there are no extra segments."""
    import gesture_prims as gp

    for session, rng in sessions:
        stream = sensor_stream(session, rng)
        pos, rot = stream.positions, stream.rotations
        angles = arm_angles(rot[:, 0], pos[:, 1], pos[:, 2], pos[:, 3], upper_arm_rot=rot[:, 2])
        found = gp.segment_gestures(session.times, angles)
        assert len(found) == len(session.segments)  # no extra, none missing
        iou = gp._segment.segment_overlap(found, session.segments[:, 1:])
        assert iou.min() >= 0.8, iou.min()
