"""A third-party FASTRAK client against the emulator, through a real pseudo-terminal.

The client below configures the unit the way VRPN's ``vrpn_Tracker_Fastrak`` does (the
widely used tracker server): ``c``, ``S`` (it wants the 55-byte status record that
starts with ``2`` and ends with a line feed), ``O<n>,2,11,0`` for stations 1..4, ``e1,0``,
the position and attitude filters ``x0.2,0.2,0.8,0.8`` and ``v0.2,0.2,0.8,0.8``, ``f``
(binary) and ``C``; then it reads records as VRPN does: wait for ``'0'``, take the station
character, read the rest of that station's report, check the error/status character
and the trailing space, decode 3 position floats and the quaternion (w, x, y, z). It
never uses the package's parser. No mocks: pyserial on the client side, the package's
emulator on the other.
"""

import struct
import time

import numpy as np
import pytest
import serial

from gesture_prims.ingest import FastrakEmulator

STREAM_S = 5.0


def _read_exactly(port: serial.Serial, n: int, timeout: float = 2.0) -> bytes:
    got = b""
    deadline = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        got += port.read(n - len(got))
    return got


def _configure_like_vrpn(port: serial.Serial, binary: bool) -> bytes:
    port.write(b"c")
    time.sleep(0.05)
    port.reset_input_buffer()
    port.write(b"S")
    status = _read_exactly(port, 55)
    for n in (1, 2, 3, 4):
        port.write(f"O{n},2,11,0\r".encode())
    port.write(b"e1,0\r")
    port.write(b"x0.2,0.2,0.8,0.8\r")
    port.write(b"v0.2,0.2,0.8,0.8\r")
    port.write(b"f" if binary else b"F")
    port.write(b"C")
    return status


def _decode(report: bytes, binary: bool) -> tuple[np.ndarray, np.ndarray]:
    if binary:
        values = struct.unpack("<7f", report[3:31])
    else:
        values = [float(report[k : k + 7]) for k in range(3, 52, 7)]
    return np.array(values[:3]), np.array(values[3:])


def _stream_like_vrpn(port: serial.Serial, binary: bool, seconds: float):
    """VRPN's reading loop: sync on '0', station, the rest of the report, checks."""
    length = 3 + (12 + 16 if binary else 21 + 28) + 1  # header, pos, quat, space
    records, resyncs = [], 0
    buf = bytearray()
    state, report = "sync", bytearray()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        buf += port.read(max(1, port.in_waiting))
        while buf:
            if state == "sync":
                byte = buf.pop(0)
                if byte != ord("0"):
                    resyncs += 1
                    continue
                report = bytearray(b"0")
                state = "station"
            elif state == "station":
                report.append(buf.pop(0))
                if not ord("1") <= report[1] <= ord("4"):
                    resyncs += 1
                    state = "sync"
                    continue
                state = "partial"
            else:
                take = min(length - len(report), len(buf))
                report += buf[:take]
                del buf[:take]
                if len(report) < length:
                    break
                state = "sync"
                if not (report[2] == 32 or chr(report[2]).isalpha()) or report[-1] != 32:
                    resyncs += 1
                    continue
                position, quaternion = _decode(bytes(report), binary)
                records.append((report[1] - 48, position, quaternion))
    return records, resyncs


@pytest.mark.parametrize("binary", [True, False], ids=["binary", "ascii"])
@pytest.mark.unchecked
def test_vrpn_style_client_streams_four_stations(binary):
    with (
        FastrakEmulator(rate=30, time_scale=1.0) as emu,
        serial.Serial(emu.port, baudrate=115200, timeout=0.02) as port,
    ):
        status = _configure_like_vrpn(port, binary)
        records, resyncs = _stream_like_vrpn(port, binary, STREAM_S)
        port.write(b"c")
        time.sleep(0.1)
        sent = emu.complete_records()
        answers = emu.sent_bytes
    assert len(status) == 55 and status[:1] == b"2" and status[-1:] == b"\n"
    assert b"*ERROR*" not in answers  # every command was accepted
    assert emu.items == {s: (2, 11, 0) for s in (1, 2, 3, 4)}
    assert emu.format == ("binary" if binary else "ascii") and emu.units == "inches"
    assert resyncs == 0  # never lost sync
    n = len(records)
    assert n >= 0.9 * STREAM_S * 30 * 4 and len(sent) - n <= 8  # only the last in flight
    assert [r[0] for r in records] == [1, 2, 3, 4] * (n // 4) + [1, 2, 3, 4][: n % 4]
    assert [s.station for s in sent[:n]] == [r[0] for r in records]
    got_pos = np.array([r[1] for r in records])
    got_quat = np.array([r[2] for r in records])
    want_pos = np.array([s.position for s in sent[:n]])
    want_quat = np.array([s.quaternion for s in sent[:n]])
    pos_err = np.abs(got_pos - want_pos).max()
    quat_err = np.abs(got_quat - want_quat).max()
    print(
        f"\n[{'binary' if binary else 'ascii'}] {n} records decoded in {STREAM_S:g} s, "
        f"{len(sent)} sent, resyncs {resyncs}, max position error {pos_err:.3g} in, "
        f"max quaternion error {quat_err:.3g}"
    )
    if binary:  # to the float's precision
        np.testing.assert_array_equal(got_pos, want_pos.astype(np.float32))
        assert quat_err <= 1e-6
    else:  # two and four decimals
        assert pos_err <= 0.005 + 1e-9 and quat_err <= 0.00005 + 1e-9
    np.testing.assert_allclose(np.linalg.norm(got_quat, axis=1), 1.0, atol=1e-4)
    assert len({tuple(q) for q in got_quat[:, :]}) > n // 2  # the arm really moves


def test_vrpn_reset_retries_are_accepted():
    """After a failed reset VRPN sends CR, 'Y', 't', Ctrl-Y and 'c' (a character at a
    time), then 'S': the emulator must answer with the status record and nothing else."""
    with FastrakEmulator() as emu, serial.Serial(emu.port, timeout=0.05) as port:
        port.write(b"u")
        for byte in (b"\r", b"Y", b"t", b"\x19", b"c"):
            port.write(byte)
        time.sleep(0.1)
        port.write(b"S")
        status = _read_exactly(port, 55)
        rest = port.read(100)
        assert emu.units == "inches"  # Ctrl-Y restored the power-up settings
    assert status[:3] == b"21S" and status[-2:] == b"\r\n" and rest == b""
