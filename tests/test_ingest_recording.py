"""The recorder and `load_recording`: a minute of four stations, cut files, SIGKILL."""

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from gesture_prims import InputError
from gesture_prims.ingest import (
    CM_PER_INCH,
    DEFAULT_ITEMS,
    FastrakEmulator,
    Recorder,
    arm_motion,
    attitude_matrix,
    encode_record,
    load_recording,
    parse_records,
    quaternion_matrix,
)

CLI = "import sys; from gesture_prims._cli import main; sys.exit(main())"


def _record(emu: FastrakEmulator, out, limit: float = 60.0, **kwargs):
    """Run a Recorder on `emu` until the emulator is done and every record is in. The
    watchdog waits 10 s and gives up after 30 s: these tests are about what is recorded,
    and a loaded machine can starve the emulator's thread for longer than the default 2 s
    (the watchdog's own tests are in test_ingest_device.py)."""
    kwargs.setdefault("watchdog", 10.0)
    kwargs.setdefault("give_up", 30.0)
    recorder = Recorder(out, emu.port, **kwargs)
    stop = threading.Event()
    result = {}
    thread = threading.Thread(target=lambda: result.update(summary=recorder.run(stop=stop)))
    start = time.monotonic()
    thread.start()
    while time.monotonic() - start < limit and thread.is_alive():
        if emu.idle() and recorder.n_records >= len(emu.complete_records()):
            break
        time.sleep(0.02)
    time.sleep(0.1)
    stop.set()
    thread.join()
    return result["summary"], time.monotonic() - start


def _frames_sent(emu: FastrakEmulator, stations):
    """Expected (frames, positions, rotations) per frame, decoded from the bytes of the
    emulator's own log (its output lists and units)."""
    frames = sorted({r.frame for r in emu.sent})
    row = {f: i for i, f in enumerate(frames)}
    col = {s: i for i, s in enumerate(stations)}
    pos = np.full((len(frames), len(stations), 3), np.nan)
    rot = np.full((len(frames), len(stations), 3, 3), np.nan)
    for r in emu.sent:
        if r.complete:
            (rec,) = parse_records(
                r.data, emu.format, emu.items[r.station], stations=stations, units=emu.units
            )
            pos[row[r.frame], col[r.station]] = rec.position
            rot[row[r.frame], col[r.station]] = (
                quaternion_matrix(rec.quaternion)
                if rec.quaternion is not None
                else attitude_matrix(*rec.angles)
            )
    return np.array(frames), pos, rot


@pytest.mark.unchecked
def test_sixty_seconds_four_stations_nothing_dropped(tmp_path):
    emu = FastrakEmulator(rate=30, time_scale=20, duration=60.0)
    with emu:
        # 3 s of wall time when the emulator's thread gets the CPU it asks for; a machine
        # at load 15 once starved it past the helper's limits. Starved, it is late, never
        # lossy (frames are due by the stream clock): wait for it, and keep the watchdog
        # from asking a late unit for its status in the middle of the stream
        summary, wall = _record(emu, tmp_path / "rec", limit=180.0, watchdog=30.0, give_up=90.0)
    rec = load_recording(tmp_path / "rec")
    print(
        f"\n60 s at 30 Hz x 4 stations: sent {len(emu.complete_records())} records, "
        f"recorded {summary.n_records}, frames {len(rec.times)}, wall {wall:.2f} s"
    )
    assert summary.stop_reason == "stopped"
    assert len(emu.complete_records()) == 7200 and rec.n_records == 7200
    assert rec.positions.shape == (1800, 4, 3) and rec.angles.shape == (1800, 4, 3)
    assert not np.isnan(rec.positions).any() and not np.isnan(rec.angles).any()
    assert (rec.status == " ").all() and rec.skipped_bytes == 0 and rec.index_ok
    frames, pos, rot = _frames_sent(emu, (1, 2, 3, 4))
    np.testing.assert_array_equal(frames, np.arange(1800))
    np.testing.assert_array_equal(rec.positions, pos)
    np.testing.assert_allclose(rec.rotations, rot, atol=1e-12)
    # the quaternions (four decimals) give the motion's attitude to about 1e-4
    truth = np.array([attitude_matrix(*arm_motion(k / 30)[1].T) for k in range(0, 1800, 97)])
    np.testing.assert_allclose(rec.rotations[::97], truth, atol=3e-4)
    motion = np.array([arm_motion(k / 30)[0] for k in range(0, 1800, 97)])
    np.testing.assert_allclose(rec.positions[::97], motion, atol=0.005 + 1e-9)
    assert np.all(np.diff(rec.times) >= 0) and 0 <= rec.times[0] <= rec.times[-1] <= wall
    raw = (tmp_path / "rec" / "raw.bin").read_bytes()
    assert raw == b"".join(r.data for r in emu.sent)  # verbatim
    assert emu.sent_bytes.endswith(raw)  # after the configuration answers
    meta = json.loads((tmp_path / "rec" / "meta.json").read_text())
    assert meta["complete"] and meta["n_records"] == 7200 and meta["units"] == "cm"
    assert meta["stations"] == [1, 2, 3, 4] and meta["output_items"] == [2, 11, 1]
    assert meta["status_record"].startswith("21S")


@pytest.mark.unchecked
def test_missing_records_are_nan_and_inches_are_converted(tmp_path):
    emu = FastrakEmulator(
        rate=30, time_scale=20, duration=10.0, truncate_every=5, garbage_every=3, stations=(1, 2, 4)
    )
    with emu:
        _record(emu, tmp_path / "rec", stations=(1, 2, 4), units="inches", format="binary")
    rec = load_recording(tmp_path / "rec")
    frames, pos, rot = _frames_sent(emu, (1, 2, 4))
    assert len(rec.times) == len(frames) == 300
    np.testing.assert_array_equal(np.isnan(rec.positions), np.isnan(pos))
    np.testing.assert_allclose(rec.positions, pos * CM_PER_INCH, rtol=1e-12)
    np.testing.assert_allclose(rec.rotations, rot, atol=1e-12)
    np.testing.assert_array_equal(np.isnan(rec.rotations), np.isnan(rot))
    assert ((rec.status == "") == np.isnan(rec.positions[..., 0])).all()
    assert np.isnan(rec.positions).any(axis=2).sum() == 3 * 300 // 5
    p_cm, rot = rec.poses()
    assert rot.shape == (300, 3, 3, 3)
    np.testing.assert_allclose(p_cm[0, 2], arm_motion(0.0)[0][3], atol=1e-4)
    chunk = load_recording(tmp_path / "rec", timing="chunk")
    assert np.all(chunk.times >= rec.times) and np.all(np.diff(chunk.times) >= 0)


@pytest.mark.unchecked
def test_cut_files_still_load(tmp_path):
    # 3 s of stream (360 records, 0.2 s of wall time); with duration=5.0 the recording ran
    # into the 30-s give-up of `_record` (stop_reason "device_lost", all 600 records in)
    emu = FastrakEmulator(rate=30, time_scale=20, duration=3.0)
    with emu:
        _record(emu, tmp_path / "full")
    full = load_recording(tmp_path / "full")
    raw = (tmp_path / "full" / "raw.bin").read_bytes()
    index = (tmp_path / "full" / "chunks.txt").read_bytes()
    rng = np.random.default_rng(0)
    length = 54  # ASCII, position, quaternion, CR LF
    for cut_raw in [*rng.integers(1, len(raw), 6), length * 10 + 13]:
        cut_index = int(rng.integers(1, len(index)))
        folder = tmp_path / f"cut{cut_raw}"
        shutil.copytree(tmp_path / "full", folder)
        (folder / "raw.bin").write_bytes(raw[:cut_raw])
        (folder / "chunks.txt").write_bytes(index[:cut_index] + b"\x00garbage")
        rec = load_recording(folder)
        n = len(rec.times)
        assert not rec.index_ok
        assert rec.n_records == int(cut_raw) // length  # ASCII records back to back
        np.testing.assert_array_equal(rec.positions[: n - 1], full.positions[: n - 1])
        assert np.all(np.diff(rec.times) >= 0)


def test_frames_and_times_of_a_hand_made_recording(tmp_path):
    """Frames split where the station order restarts; missing stations are NaN; frame
    times follow the documented arrival estimate, or the completing read's time."""

    def r(station, v):
        return encode_record(station, (v, v, v), (v, v, v))

    meta = {
        "format": "ascii",
        "output_items": [2, 4, 1],
        "stations": [1, 2],
        "units": "cm",
        "baud": 9600,
    }
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    raw = r(1, 1) + r(2, 2) + b"noise!" + r(2, 3) + r(1, 4)  # 194 bytes
    (tmp_path / "raw.bin").write_bytes(raw)
    (tmp_path / "chunks.txt").write_text("# header\n1.0 0 100\n1.01 100 60\n5.0 160 34\n")
    rec = load_recording(tmp_path)
    nan = [np.nan] * 3
    np.testing.assert_array_equal(
        rec.positions, [[[1] * 3, [2] * 3], [nan, [3] * 3], [[4] * 3, nan]]
    )
    np.testing.assert_array_equal(rec.status, [[" ", " "], ["", " "], [" ", ""]])
    byte_s = 10 / 9600
    np.testing.assert_allclose(rec.times, [1.0 - 6 * byte_s, 1.01 - 13 * 0.01 / 60, 5.0])
    np.testing.assert_allclose(load_recording(tmp_path, timing="chunk").times, [1.0, 1.01, 5.0])
    assert rec.index_ok and rec.skipped_bytes == 6 and rec.n_records == 4
    # a killed recorder: raw bytes past the index, a cut index line
    (tmp_path / "raw.bin").write_bytes(raw + r(2, 5) + r(1, 6)[:30])
    with open(tmp_path / "chunks.txt", "a") as f:
        f.write("5.5 194 4")
    rec = load_recording(tmp_path)
    assert not rec.index_ok and rec.n_records == 5
    np.testing.assert_array_equal(rec.positions[2], [[4] * 3, [5] * 3])
    np.testing.assert_allclose(rec.times[2], 5.0)


def test_existing_recording_is_refused(tmp_path):
    (tmp_path / "raw.bin").write_bytes(b"")
    with pytest.raises(InputError, match="already holds a recording"):
        Recorder(tmp_path, "/dev/null").run(duration=1.0)
    with pytest.raises(InputError, match="not a recording"):
        load_recording(tmp_path / "nothing-here")


@pytest.mark.unchecked
def test_sigkill_loses_at_most_the_last_second(tmp_path):
    """A recorder killed with SIGKILL mid-stream leaves a loadable recording that holds
    everything the emulator sent up to within a second of the kill."""
    out = tmp_path / "rec"
    with FastrakEmulator(rate=30, time_scale=1.0) as emu:
        proc = subprocess.Popen(
            [sys.executable, "-c", CLI, "record", "--port", emu.port, "--out", str(out)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        deadline = time.monotonic() + 60
        raw = out / "raw.bin"
        while time.monotonic() < deadline and proc.poll() is None:
            if raw.exists() and raw.stat().st_size >= 2 * 30 * 4 * 54:  # about 2 s
                break
            time.sleep(0.02)
        t_kill = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
        _, stderr = proc.communicate(timeout=60)  # waits, and closes the stderr pipe
        time.sleep(0.3)
    assert proc.returncode == -signal.SIGKILL, stderr.decode()
    rec = load_recording(out)
    sent = emu.complete_records()
    kept = parse_records(raw.read_bytes(), items=DEFAULT_ITEMS)
    assert [r.raw for r in kept] == [s.data for s in sent[: len(kept)]]  # a clean prefix
    lost = [s for s in sent[len(kept) :] if s.wall < t_kill]
    loss_s = t_kill - lost[0].wall if lost else 0.0
    print(
        f"\nSIGKILL: kept {len(kept)} of {sum(s.wall < t_kill for s in sent)} records sent "
        f"before the kill; lost the last {loss_s:.3f} s"
    )
    assert len(kept) >= 200
    assert loss_s <= 1.0
    assert rec.n_records == len(kept) and rec.meta["complete"] is False
    assert len(rec.times) == -(-len(kept) // 4)
