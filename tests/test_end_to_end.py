"""The whole chain from tracker bytes: emulator (pty, pyserial) -> recording -> poses ->
angles -> segments -> resampled repetitions -> primitives.

The recorder stops once the emulator has sent its last frame and every complete record is
in, not after a fixed wall time: a loaded machine that starves the emulator's thread
slows the stream down but cannot cut it short (the 20x time scale and the faults stay)."""

import threading
import time

import numpy as np

import gesture_prims as gp
from gesture_prims.ingest import FastrakEmulator, Recorder, attitude_angles, load_recording
from gesture_prims.kinematics import arm_angles
from gesture_prims.simulate import make_subjects, perform, sensor_stream

RATE = 25.0
SCALE = 20.0  # the emulator streams 20x faster than real time
N = 30  # samples per repetition (the canonical test size, tests/conftest.py)


def _record_all(emu: FastrakEmulator, out, limit: float = 120.0):
    """A `Recorder` on `emu` until the emulator is idle (its last frame written) and every
    complete record it sent has been parsed, or `limit` wall seconds: the summary. The
    watchdog waits 10 s and gives up after 30 s (a starved emulator thread is late, not
    lost; the watchdog's own tests are in test_ingest_device.py)."""
    recorder = Recorder(out, emu.port, watchdog=10.0, give_up=30.0)
    stop, result = threading.Event(), {}
    thread = threading.Thread(target=lambda: result.update(summary=recorder.run(stop=stop)))
    start = time.monotonic()
    thread.start()
    while time.monotonic() - start < limit and thread.is_alive():
        if emu.idle() and recorder.n_records >= len(emu.complete_records()):
            break
        time.sleep(0.02)
    stop.set()
    thread.join()
    return result["summary"]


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
        # the default list (position, quaternion)
        summary = _record_all(emu, tmp_path / "rec")
        assert emu.idle(), "the emulator was still sending when the recorder stopped"
        sent = emu.complete_records()
        frames = np.array(sorted({r.frame for r in emu.sent}))  # every frame, cut or not
    assert summary.stop_reason == "stopped"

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
    x, segments = gp.split_repetitions(times, angles, segments, n=N)
    x = x.reshape(2, 5, N, 4)  # in order: five of each
    st = gp.trajectory_stats(x)
    beta = gp.density_weights(st.cov)
    # greedy: the chain's end, not the local search (tested on its own elsewhere), whose
    # compile would cost more than the rest of this test
    res = gp.find_primitives(st.mean, beta, n_primitives=4, method="greedy")
    curve = np.asarray(res.error_curve)
    assert curve.shape == (2, 5) and np.all(curve[:, 4] < curve[:, 0])
    # raise hand goes overhead, point forward stays near horizontal
    assert st.mean[1, :, 0].max() > 60 and abs(float(st.mean[0, :, 0].max())) < 20
