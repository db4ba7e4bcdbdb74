"""The pyserial driver against the pty emulator: configuration, faults, a lost device.

No mocks: `Fastrak` opens the emulator's pty slave with `serial.Serial` like a real port.
"""

import time
from collections import Counter

import numpy as np
import pytest
import serial

from gesture_prims import InputError
from gesture_prims.ingest import (
    CM_PER_INCH,
    DeviceLost,
    Fastrak,
    FastrakEmulator,
    arm_motion,
    attitude_matrix,
    matrix_quaternion,
    parse_records,
    status_flags,
)

# the emulator streams in real time here (tests/conftest.py: unchecked)
pytestmark = pytest.mark.unchecked


def _read_until_idle(dev: Fastrak, emu: FastrakEmulator, limit: float = 30.0, quiet=0.3):
    """Records until the emulator has nothing more to send and the line is quiet."""
    got = []
    deadline = time.monotonic() + limit
    last = time.monotonic()
    while time.monotonic() < deadline:
        records = dev.read_records()
        got += records
        if records:
            last = time.monotonic()
        if emu.idle() and time.monotonic() - last > quiet:
            break
    return got + dev.parser.flush()


def test_configure_sets_the_unit_and_polls():
    with (
        FastrakEmulator() as emu,
        Fastrak(emu.port, stations=(1, 3), format="binary", units="inches") as dev,
    ):
        status = dev.configure()
        flags = status_flags(status)
        assert flags["binary"] and not flags["cm"] and not flags["continuous"]
        assert emu.active == {1: True, 2: False, 3: True, 4: False}
        assert emu.format == "binary" and emu.units == "inches"
        assert emu.items[1] == emu.items[3] == (2, 11, 1)  # the driver's default list
        records = dev.poll()
        assert [r.station for r in records] == [1, 3]
        pos, ang = arm_motion(0.0)
        for r in records:
            np.testing.assert_allclose(r.position, pos[r.station - 1] / CM_PER_INCH, atol=1e-4)
            assert r.angles is None
            expected = matrix_quaternion(attitude_matrix(*ang[r.station - 1]))
            np.testing.assert_allclose(r.quaternion, expected, atol=1e-6)


def test_missing_station_is_input_error():
    with FastrakEmulator(stations=(1, 2)) as emu, Fastrak(emu.port, stations=(1, 2, 3)) as dev:
        with pytest.raises(InputError, match=r"station\(s\) \[3\]"):
            dev.configure()


def test_unopenable_port_is_input_error(tmp_path):
    with pytest.raises(InputError, match="cannot open"):
        Fastrak(str(tmp_path / "no-such-tty")).open()


@pytest.mark.parametrize("fmt", ["ascii", "binary"])
def test_faults_lose_nothing_and_invent_nothing(fmt):
    """Garbage, truncated records and a 3 s silence (real time): every complete record
    the emulator sent arrives, in order, and nothing else; the silence fires the
    watchdog and the records after it all arrive."""
    emu = FastrakEmulator(
        rate=30,
        time_scale=1.0,
        garbage_every=7,
        truncate_every=11,
        silences=[(1.0, 3.0)],
        duration=4.6,
        seed=3,
    )
    with emu, Fastrak(emu.port, format=fmt, watchdog=1.0, give_up=5.0) as dev:
        dev.configure()
        dev.start()
        got = _read_until_idle(dev, emu)
        sent = emu.complete_records()
        cut = [r for r in emu.sent if not r.complete]
    received = Counter(r.raw for r in got)
    expected = Counter(r.data for r in sent)
    lost = sum((expected - received).values())
    invented = sum((received - expected).values())
    after = sum(1 for r in sent if r.t >= 4.0)
    print(
        f"\n[{fmt}] sent {len(sent)} complete (+{len(cut)} truncated), received "
        f"{len(got)}, lost {lost}, invented {invented}, after the silence {after}, "
        f"watchdog fires {dev.watchdog_fires}, skipped bytes {dev.parser.skipped}"
    )
    assert len(cut) >= 10 and dev.parser.skipped > 0
    assert after >= 60
    assert lost == 0 and invented == 0
    assert [r.raw for r in got] == [r.data for r in sent]
    assert dev.watchdog_fires >= 1
    assert emu.commands.count(b"C") >= 2  # the watchdog's restart reached the unit


def test_vanishing_device_raises_device_lost():
    with FastrakEmulator(time_scale=5, vanish_at=2.0) as emu, Fastrak(emu.port) as dev:
        dev.configure()
        dev.start()
        got = []
        with pytest.raises(DeviceLost, match="read failed"):
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                got += dev.read_records()
        sent = emu.complete_records()
    assert len(sent) == 4 * 60 and [r.raw for r in got] == [r.data for r in sent]


def test_mute_device_gives_up_after_watchdog():
    with (
        FastrakEmulator(time_scale=5, vanish_at=1.0, vanish_mode="mute") as emu,
        Fastrak(emu.port, watchdog=0.2, give_up=0.9) as dev,
    ):
        dev.configure()
        dev.start()
        start = time.monotonic()
        with pytest.raises(DeviceLost, match="no data for"):
            while time.monotonic() - start < 10:
                dev.read_records()
        assert dev.watchdog_fires >= 1
        # the recovery stopped the stream, asked for the status, got no answer and
        # escalated to a reinitialisation (Ctrl-Y) before reconfiguring
        assert dev.reinitialisations >= 1


def test_silence_recovery_checks_status_and_resumes():
    with (
        FastrakEmulator(time_scale=5, silences=[(1.0, 2.0)]) as emu,
        Fastrak(emu.port, watchdog=0.2, give_up=5.0) as dev,
    ):
        dev.configure()
        n_before = emu.commands.count(b"S")
        dev.start()
        got = []
        start = time.monotonic()
        while time.monotonic() - start < 1.5:
            got += dev.read_records()
        assert dev.watchdog_fires >= 1
        assert dev.reinitialisations == 0  # the unit answered S: no Ctrl-Y
        assert emu.commands.count(b"S") > n_before and b"\x19" not in emu.commands
        assert emu.commands.count(b"c") >= 2  # configure's stop and the watchdog's stop
        sent = [r.data for r in emu.complete_records()]
        assert got and [r.raw for r in got] == sent[: len(got)]  # nothing lost or invented


def test_emulator_answers_queries_over_pyserial():
    with FastrakEmulator(stations=(1, 2, 4)) as emu, serial.Serial(emu.port, timeout=0.5) as port:

        def ask(command: bytes) -> bytes:
            port.write(command)
            return port.read_until(b"\r\n")

        assert ask(b"O1\r") == b"21O 2 4 1\r\n"
        assert ask(b"l1\r") == b"21l1101\r\n"
        port.write(b"l2,0\rO4,4,1\r")
        assert ask(b"l1\r") == b"21l1001\r\n"
        assert ask(b"O4\r") == b"24O 4 1\r\n"
        assert ask(b"j") == b"2 E*ERROR*j*ERROR* EC -99\r\n"
        assert ask(b"O2,2,8\r") == b"2 E*ERROR*O2,2,8*ERROR* EC -99\r\n"  # no item 8
        assert ask(b"O2\r") == b"22O 2 4 1\r\n"  # unchanged by the refused command
        status = ask(b"S")
        assert len(status) == 55 and status_flags(status.decode()) == {
            "binary": False,
            "cm": False,
            "compensation": True,
            "continuous": False,
        }
        port.write(b"P")
        assert [r.station for r in parse_records(port.read(2 * 47), items=(2, 4, 1))] == [1]
        assert emu.commands[:3] == [b"O1\r", b"l1\r", b"l2,0\r"]


def _stream(emu: FastrakEmulator, fmt: str = "ascii") -> list:
    with emu, Fastrak(emu.port, format=fmt, items=(2, 4, 1)) as dev:
        dev.configure()
        dev.start()
        got = _read_until_idle(dev, emu, quiet=0.1)
    return got


def test_custom_motion_and_deterministic_stream():
    def motion(t):
        return np.full((4, 3), 10.0 * t) + np.arange(4)[:, None], np.full((4, 3), -t)

    kwargs = dict(
        rate=30, time_scale=50, duration=2.0, garbage_every=3, truncate_every=4, motion=motion
    )
    first = FastrakEmulator(seed=7, **kwargs)
    got = _stream(first, "binary")
    assert len(got) == len(first.complete_records()) == 60 * 4 - 60
    for rec, sent in zip(got, first.complete_records(), strict=True):
        np.testing.assert_allclose(rec.position, 10.0 * sent.t + rec.station - 1, atol=1e-4)
        np.testing.assert_allclose(rec.angles, -sent.t, atol=1e-6)
    again = FastrakEmulator(seed=7, **kwargs)
    _stream(again, "binary")
    other = FastrakEmulator(seed=8, **kwargs)
    _stream(other, "binary")
    data = [e.sent_bytes for e in (first, again, other)]  # garbage and answers included
    assert data[0] == data[1] and data[0] != data[2]
