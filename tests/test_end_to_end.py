"""The whole chain from tracker bytes: emulator (pty, pyserial) -> recording -> poses ->
angles -> segments -> resampled repetitions -> primitives."""

import numpy as np
import pytest

import gesture_prims as gp
from gesture_prims.ingest import FastrakEmulator, Recorder, attitude_angles, load_recording
from gesture_prims.kinematics import arm_angles
from gesture_prims.simulate import make_subjects, perform, sensor_stream

RATE = 25.0
SCALE = 20.0  # the emulator streams 20x faster than real time


@pytest.mark.slow
def test_emulator_bytes_to_primitives(tmp_path):
    rng = np.random.default_rng(11)
    subject = make_subjects(1, rng)[0]
    session = perform(subject, [1, 7], 5, rng, rate=RATE)  # point forward, raise hand
    stream = sensor_stream(session, rng)
    euler = attitude_angles(stream.rotations)  # (T, 4, 3) azimuth, elevation, roll

    def motion(t):
        k = min(int(round(t * RATE)), len(session.times) - 1)
        return stream.positions[k], euler[k]

    duration = float(session.times[-1]) + 0.5 / RATE
    with FastrakEmulator(
        rate=RATE,
        motion=motion,
        time_scale=SCALE,
        duration=duration,
        garbage_every=53,
        truncate_every=97,
    ) as emu:
        # the default list (position, quaternion); margin for a loaded machine
        summary = Recorder(tmp_path / "rec", emu.port).run(duration=duration / SCALE + 3.0)
        sent = emu.complete_records()
        frames = np.array(sorted({r.frame for r in emu.sent}))  # every frame, cut or not
    assert summary.stop_reason == "duration"

    rec = load_recording(tmp_path / "rec")
    assert rec.n_records == len(sent)  # nothing lost, nothing invented
    pos, rot = rec.poses()
    whole = ~np.isnan(pos).any(axis=(1, 2))
    # the host clock runs 20x fast here; the unit's frame clock is frame / rate
    times = frames / RATE
    assert len(times) == len(pos)
    pos, rot, times = pos[whole], rot[whole], times[whole]
    angles = arm_angles(rot[:, 0], pos[:, 1], pos[:, 2], pos[:, 3], upper_arm_rot=rot[:, 2])
    truth = session.angles[frames[whole]]
    assert np.median(np.abs(angles - truth)) < 0.5

    segments = gp.segment_gestures(times, angles)
    assert len(segments) == 10  # 2 gestures x 5 repetitions
    x, segments = gp.split_repetitions(times, angles, segments, n=60)
    x = x.reshape(2, 5, 60, 4)  # in order: five of each
    st = gp.trajectory_stats(x)
    beta = gp.density_weights(st.cov)
    res = gp.find_primitives(st.mean, beta, n_primitives=4, method="local")
    curve = np.asarray(res.error_curve)
    assert curve.shape == (2, 5) and np.all(curve[:, 4] < curve[:, 0])
    # raise hand goes overhead, point forward stays near horizontal
    assert st.mean[1, :, 0].max() > 60 and abs(float(st.mean[0, :, 0].max())) < 20
