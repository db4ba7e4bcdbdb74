"""A FASTRAK emulator on a pseudo-terminal, for tests and for trying the recorder without
a tracker.

`FastrakEmulator` opens a pty with `os.openpty`, puts it in raw mode and serves the
device side from a background thread; any serial client (pyserial included) opens
`FastrakEmulator.port`, the pty's slave path, as it would a real port. It speaks the
protocol in `gesture_prims.ingest._commands`, starts like a real unit (ASCII, inches,
output list 2,4,1 on every station, forward hemisphere, continuous output off, every
emulated station on) and sends records only once the host asks for them.

Commands: ``c C P F f U u S ^Y`` as the unit; ``W`` (factory defaults) as ``^Y``; ``t``,
``Y`` and ``^K`` are accepted and change nothing (clients send them while resetting).
``O`` takes any list the manual allows per station (`_commands.list_error`) and answers
a refused one with an error record, keeping the old list; every record follows its
station's own list. Acted on in the data: ``U``/``u`` (units), ``H`` (a position whose
dot product with the hemisphere vector is negative is reported mirrored, the magnetic
ambiguity; 0,0,0 tracks), ``A``/``R`` (alignment frame: positions and orientations in
the frame of the three points, incremental), ``B``/``b``/``G`` (boresight to the
reference angles), ``I`` (a station that moved less than the increment since its last
record is left out), ``N`` (tip offsets in the receiver's frame), ``l``. Accepted,
checked against the manual's ranges and read back but not applied: the filters ``x`` and
``v`` (the emulated poses are noise-free, so there is nothing to smooth), ``e`` (the
emulated stylus is never pressed: item 16 is always 0); ``X r Q V y o`` are accepted
and ignored. Readbacks (``O{s} H{s} A{s} G{s} I{s} N{s} x v l{s}``) answer with ``2``
records. Anything else gets ``2 E*ERROR*{command}*ERROR* EC -99`` CR LF.

Clocks. The *stream clock* starts at 0 when continuous output is first switched on
(``C``) and runs `time_scale` times faster than the wall clock. Frame k belongs to
stream time ``k / rate`` and carries ``motion(k / rate)``: one record per active station,
in station order. Frames are never skipped or duplicated because the host was slow: the
byte stream is a pure function of the settings, the seed and the commands received
(deterministic for an int `seed`, the default 0; ``seed=None`` draws fresh randomness);
wall-clock timing only decides when bytes go out. Every fault time below is stream time.

Faults (all off by default):

* ``garbage_every=N``: after every N-th record (or, if that one was cut short, after the
  next complete one), 1..40 random bytes. They never contain ``'0'`` followed by a
  station digit, so they cannot start a record.
* ``truncate_every=N`` (N >= 2): every N-th record is cut short at a random length and the
  next record follows it directly.
* ``silences=[(T, S), ...]``: no frames for stream times in [T, T + S) (the unit stalls;
  its clock keeps running, it resumes by itself).
* ``vanish_at=T``: at stream time T the device disappears: ``vanish_mode="close"`` closes
  the pty once the host has read what was already sent (the client's reads then fail),
  ``"mute"`` keeps it open but never answers again.
* ``duration=T``: no frames at or after stream time T (the port stays open).

Everything written is logged: `FastrakEmulator.sent` lists each record with its frame,
station, stream time, bytes, whether it went out complete, and the wall time
(`time.monotonic`) when its last byte was written; `FastrakEmulator.commands` lists the
commands received.
"""

from __future__ import annotations

import math
import os
import re
import select
import struct
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._checks import check_int, check_number
from .._errors import InputError
from ._commands import (
    ALL_STATIONS,
    CM_PER_INCH,
    CR_COMMANDS,
    ITEMS,
    STATUS_CHARS,
    UNIT_DEFAULT_ITEMS,
    check_stations,
    list_error,
    output_list_record,
)
from ._parser import _ascii_fixed, _encode, _Orientation
from ._poses import angles_quaternion, attitude_angles, attitude_matrix, matrix_quaternion

_STATION_COMMANDS = b"OlHARBbGeIN"  # {head}{station}[,values]<>
_CR_COMMANDS = CR_COMMANDS

Motion = Callable[[float], tuple[np.ndarray, np.ndarray]]

UPPER_ARM_CM = 30.0
FOREARM_CM = 28.0
_TORSO = np.array([45.0, -20.0, 10.0])
_SHOULDER_OFFSET = np.array([0.0, 18.0, -22.0])


def arm_motion(t: float, period: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """The emulator's default motion: a right arm swinging smoothly, torso still.

    Transmitter frame: x forward, y right, z down (Polhemus' convention). Station 1 is
    on the torso (fixed at (45, -20, 10) cm, angles 0), station 2 on the upper arm at the
    shoulder (18 cm right of and 22 cm above the torso sensor), station 3 on the forearm
    at the elbow (30 cm from the shoulder along the upper arm's x axis), station 4 at the
    wrist (28 cm further along the forearm's x axis). Shoulder azimuth, elevation and
    roll, elbow flexion and wrist roll are sinusoids with incommensurate phases, so the
    motion repeats every `period` seconds only roughly.

    Args:
        t: time in seconds.
        period: seconds per swing.

    Returns:
        positions (4, 3) in cm and angles (4, 3) (azimuth, elevation, roll) in degrees,
        row s - 1 for station s.
    """
    t = check_number("t", t)
    period = check_number("period", period, lo=0.0, lo_open=True)
    w = 2.0 * np.pi * t / period
    shoulder = _TORSO + _SHOULDER_OFFSET
    r_upper = attitude_matrix(
        25.0 * np.sin(w), -40.0 + 25.0 * np.sin(w + 0.7), 30.0 * np.sin(0.5 * w)
    )
    flex = 45.0 + 25.0 * np.sin(w + 1.3)
    r_fore = r_upper @ attitude_matrix(0.0, flex, 0.0)
    elbow = shoulder + UPPER_ARM_CM * r_upper[:, 0]
    wrist = elbow + FOREARM_CM * r_fore[:, 0]
    r_wrist = r_fore @ attitude_matrix(0.0, 0.0, 40.0 * np.sin(1.3 * w))
    positions = np.stack([_TORSO, shoulder, elbow, wrist])
    angles = np.stack(
        [np.zeros(3), attitude_angles(r_upper), attitude_angles(r_fore), attitude_angles(r_wrist)]
    )
    return positions, angles


@dataclass(frozen=True, slots=True)
class SentRecord:
    """One record the emulator wrote.

    Attributes:
        frame: frame index k (stream time k / rate).
        station: station number.
        t: stream time of the frame, seconds.
        data: the bytes written (a prefix of the record when truncated).
        complete: False for a record cut short on purpose.
        wall: `time.monotonic()` when its last byte was written.
        position: (3,) the position it carries, in the device's units at the time
            (tip offset, hemisphere and alignment applied), before ASCII rounding or
            float32 storage.
        angles: (3,) azimuth, elevation, roll in degrees, the same way.
        rotation: (3, 3) the attitude matrix it carries (boresight applied).
    """

    frame: int
    station: int
    t: float
    data: bytes
    complete: bool
    wall: float
    position: np.ndarray
    angles: np.ndarray
    rotation: np.ndarray

    @property
    def quaternion(self) -> np.ndarray:
        """(4,) the quaternion (q0 >= 0) of `rotation`, as items 11, 20 and 61 carry it."""
        return matrix_quaternion(self.rotation)


def _check_faults(garbage_every: int, truncate_every: int, status, vanish_mode: str) -> None:
    """The fault settings of `FastrakEmulator` (the counts already integers)."""
    if not isinstance(status, str):
        raise InputError(f"status: expected a space or an ASCII letter, got {status!r}")
    if garbage_every < 0:
        raise InputError(f"garbage_every: expected 0 (off) or N >= 1, got {garbage_every}")
    if truncate_every < 0 or truncate_every == 1:
        raise InputError(f"truncate_every: expected 0 (off) or N >= 2, got {truncate_every}")
    if len(status) != 1 or ord(status) > 127 or ord(status) not in STATUS_CHARS:
        raise InputError(f"status: expected a space or an ASCII letter, got {status!r}")
    if vanish_mode not in ("close", "mute"):
        raise InputError(f"vanish_mode: expected 'close' or 'mute', got {vanish_mode!r}")


def _check_silences(silences) -> list[tuple[float, float]]:
    """`(start, seconds)` of each silence, stream seconds: start >= 0, seconds > 0."""
    out = []
    for spec in silences:
        try:
            start, length = (float(x) for x in spec)
        except (TypeError, ValueError):
            raise InputError(f"silences: expected (start, seconds) pairs, got {spec!r}") from None
        if not (start >= 0 and length > 0):
            raise InputError(f"silences: expected start >= 0 and seconds > 0, got {spec!r}")
        out.append((start, length))
    return out


def _sanitise_garbage(data: bytes) -> bytes:
    return re.sub(rb"0(?=[1-4])", b"o", data)


class FastrakEmulator:
    """An emulated FASTRAK serving a pseudo-terminal.

    Args:
        rate: frames per second of stream time (a real unit gives 120 / number of active
            stations).
        stations: receivers plugged in, subset of 1..4 (all on at start).
        motion: ``motion(t) -> (positions (4, 3) cm, angles (4, 3) degrees)`` for stations
            1..4 at stream time t seconds; rows of stations not plugged in are ignored.
            Default `arm_motion`.
        time_scale: stream seconds per wall second (20 streams 20 times faster than real
            time).
        baud: the nominal baud rate (a pty does not pace bytes; reported only).
        seed: seed of the faults' random bytes and cut lengths (None: fresh randomness).
        garbage_every, truncate_every, silences, vanish_at, vanish_mode, duration: faults,
            see the module docstring; times in stream seconds.
        status: the error-code character put in every record's header.
        log: keep `sent` and `sent_bytes` (they grow by about 30 MB an hour at 120
            records/s; the ``emulate`` command turns them off).
    """

    def __init__(
        self,
        *,
        rate: float = 30.0,
        stations=ALL_STATIONS,
        motion: Motion | None = None,
        time_scale: float = 1.0,
        baud: int = 115200,
        seed: int | None = 0,
        garbage_every: int = 0,
        truncate_every: int = 0,
        silences=(),
        vanish_at: float | None = None,
        vanish_mode: str = "close",
        duration: float | None = None,
        status: str = " ",
        log: bool = True,
    ):
        rate = check_number("rate", rate, lo=0.0, lo_open=True)
        time_scale = check_number("time_scale", time_scale, lo=0.0, lo_open=True)
        garbage_every = check_int("garbage_every", garbage_every)
        truncate_every = check_int("truncate_every", truncate_every)
        baud = check_int("baud", baud, lo=1)
        if seed is not None:
            check_int("seed", seed)
        if vanish_at is not None:
            vanish_at = check_number("vanish_at", vanish_at, lo=0.0)
        if duration is not None:
            duration = check_number("duration", duration, lo=0.0, lo_open=True)
        _check_faults(garbage_every, truncate_every, status, vanish_mode)
        self.silences = _check_silences(silences)
        self.rate = float(rate)
        self.plugged = check_stations(stations)
        self.motion = motion if motion is not None else arm_motion
        self.time_scale = float(time_scale)
        self.baud = int(baud)
        self.garbage_every = int(garbage_every)
        self.truncate_every = int(truncate_every)
        self.vanish_at = vanish_at
        self.vanish_mode = vanish_mode
        self.duration = duration
        self.status = status
        self.log = bool(log)
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()
        self._sent: list[SentRecord] = []
        self._sent_bytes = bytearray()
        self.commands: list[bytes] = []
        self._master = self._slave = -1
        self.port = ""
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.vanished = False
        self.error: BaseException | None = None
        self._reset_state()

    # -- public -----------------------------------------------------------------------

    def start(self) -> FastrakEmulator:
        """Open the pty and start serving it; returns self."""
        if self._thread is not None:
            raise RuntimeError("the emulator is already started")
        import tty  # POSIX only, like os.openpty: imported here so the package imports anywhere

        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self._thread = threading.Thread(target=self._serve, name="fastrak-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the pty (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._close_fds()

    def __enter__(self) -> FastrakEmulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        """True while the serving thread runs."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def sent(self) -> list[SentRecord]:
        """A snapshot of the records written so far, in order."""
        with self._lock:
            return list(self._sent)

    @property
    def sent_bytes(self) -> bytes:
        """A snapshot of every byte written so far."""
        with self._lock:
            return bytes(self._sent_bytes)

    def complete_records(self) -> list[SentRecord]:
        """The records written whole (the ones a parser must find)."""
        return [r for r in self.sent if r.complete]

    def stream_time(self) -> float:
        """The stream clock now, seconds (0 before continuous output first started)."""
        if self._stream0 is None:
            return 0.0
        return (time.monotonic() - self._stream0) * self.time_scale

    def frames_done(self) -> bool:
        """True once `duration` has passed on the stream clock (never without one)."""
        return (
            self.duration is not None
            and self._stream0 is not None
            and self._next_frame / self.rate >= self.duration
        )

    def idle(self) -> bool:
        """True once `duration` has passed and every queued byte has been written (or the
        device vanished): nothing more will come."""
        return self.vanished or (self.frames_done() and not self._out)

    # -- device state -------------------------------------------------------------------

    def _reset_state(self) -> None:
        self.format = "ascii"
        self.units = "inches"
        self.continuous = False
        self.items: dict[int, tuple[int, ...]] = {s: UNIT_DEFAULT_ITEMS for s in ALL_STATIONS}
        self.active = {s: s in self.plugged for s in ALL_STATIONS}
        self.hemisphere = {s: np.array([1.0, 0.0, 0.0]) for s in ALL_STATIONS}
        # origin cm, axes
        self.alignment: dict[int, tuple[np.ndarray, np.ndarray]] = {
            s: (np.zeros(3), np.eye(3)) for s in ALL_STATIONS
        }
        self.boresight = {s: np.eye(3) for s in ALL_STATIONS}
        self.boresight_angles = {s: np.zeros(3) for s in ALL_STATIONS}
        self.increment = {s: 0.0 for s in ALL_STATIONS}  # cm
        self.tip = {s: np.zeros(3) for s in ALL_STATIONS}  # cm, receiver frame
        self.stylus_function = {s: 1 for s in ALL_STATIONS}
        self.filters = {"x": (0.2, 0.2, 0.8, 0.95), "v": (0.2, 0.2, 0.8, 0.95)}
        self._last_out: dict[int, np.ndarray] = {}  # cm, last position sent per station
        self._altered: set[int] = set()  # stations with a tip, alignment or boresight
        self._stream0: float | None = getattr(self, "_stream0", None)
        self._next_frame = getattr(self, "_next_frame", 0)
        self._cmd = bytearray()
        self._out: deque[list] = deque()
        self._n_made = 0
        self._garbage_due = False

    def _status_record(self) -> bytes:
        flags = (
            0x3F0
            | (self.format == "binary")
            | (self.units == "cm") << 1
            | 1 << 2
            | self.continuous << 3
        )
        sensors = sum(1 << (s - 1) for s in self.plugged)
        text = f"21S{flags:03X}    {'F3'}{sensors:X}    4.05{'gesture-prims FASTRAK emulator':<32}"
        return text.encode() + b"\r\n"

    def _error_record(self, command: bytes) -> bytes:
        return b"2 E*ERROR*" + command.replace(b"\r", b"") + b"*ERROR* EC -99\r\n"

    def _handle(self, command: bytes) -> None:
        """One command from the host: the output commands here, the settings in
        `_handle_setting`."""
        self.commands.append(command)
        head = command[:1]
        if head == b"c":
            self.continuous = False
        elif head == b"C":
            self._start_continuous()
        elif head == b"P":
            k = round(self.stream_time() * self.rate)
            self._queue_frame(k, k / self.rate, faults=False)
        elif head in (b"F", b"f"):
            self.format = "ascii" if head == b"F" else "binary"
        elif head in (b"U", b"u"):
            self.units = "inches" if head == b"U" else "cm"
        elif head == b"S":
            self._queue(self._status_record())
        else:
            self._handle_setting(command, head)

    def _start_continuous(self) -> None:
        """``C``: continuous output from the next frame due (the stream clock starts at
        the first); while streaming it changes nothing."""
        if self.continuous:
            return
        if self._stream0 is None:
            self._stream0 = time.monotonic()
            now = 0.0
        else:
            now = self.stream_time()
        self._next_frame = max(self._next_frame, math.ceil(now * self.rate))
        self.continuous = True

    def _handle_setting(self, command: bytes, head: bytes) -> None:
        """The commands that change a setting (or nothing); an unknown one is an error
        record."""
        if head in (b"\x19", b"W"):  # re-initialise / factory defaults
            self._reset_state()
        elif head in (b"t", b"Y", b"\x0b"):
            pass  # extended-mode toggle, tracking mode, save configuration: nothing to do
        elif head in _STATION_COMMANDS:
            self._station_setting(command)
        elif head in (b"x", b"v"):
            self._filter_command(command)
        elif head in _CR_COMMANDS:
            pass  # accepted, no effect on the emulated data (X, r, Q, V, y, o)
        else:
            self._queue(self._error_record(command))

    def _scale(self) -> float:
        """Centimetres per device unit."""
        return CM_PER_INCH if self.units == "inches" else 1.0

    def _station_setting(self, command: bytes) -> None:
        """The commands ``{head}{station}[,{values}]<>``: O l H A R B b G e I N."""
        head = command[:1]
        parts = command[1:].rstrip(b"\r").split(b",")
        try:
            station = int(parts[0])
            values = [None if not p.strip() else float(p) for p in parts[1:]]
        except ValueError:
            self._queue(self._error_record(command))
            return
        if station not in ALL_STATIONS or any(
            v is not None and not math.isfinite(v) for v in values
        ):
            self._queue(self._error_record(command))
            return
        handler = getattr(self, "_cmd_" + {b"b": "unboresight"}.get(head, head.decode()))
        if handler(station, values) is False:
            self._queue(self._error_record(command))
        self._refresh_altered()

    @staticmethod
    def _fill(values, current, n: int) -> np.ndarray | None:
        """`n` numbers: `values` with omitted ones from `current`; None if too many."""
        if len(values) > n:
            return None
        out = np.array(current, float)
        for i, v in enumerate(values):
            if v is not None:
                out[i] = v
        return out

    def _numbers_record(self, station: int, head: str, values) -> None:
        """A read-back record: ``2{station}{head}``, each value as ``Sxxx.xx``, CR LF."""
        body = b"".join(_ascii_fixed(v, 2) for v in values)
        self._queue(f"2{station}{head}".encode() + body + b"\r\n")

    def _cmd_O(self, station: int, values):
        if not values:
            self._queue(output_list_record(station, self.items[station]))
            return None
        if (
            any(v is None or v != int(v) for v in values)
            or list_error([int(v) for v in values], self.format) is not None
        ):
            return False
        self.items[station] = tuple(int(v) for v in values)
        return None

    def _cmd_l(self, station: int, values):
        state = values[0] if values else None
        if len(values) > 1 or state not in (None, 0, 1):
            return False
        if state is None:
            states = "".join("1" if self.active[s] else "0" for s in ALL_STATIONS)
            self._queue(f"2{station}l{states}\r\n".encode())
        elif state == 1 and station in self.plugged:
            self.active[station] = True
        elif state == 0 and sum(self.active.values()) > 1:
            self.active[station] = False
        return None

    def _vector_setting(self, station: int, values, head: str, setting: dict, scale: float = 1.0):
        """A three-number setting per station (``H``, ``G``, ``N``): no values reads it
        back, else the given ones replace those in `setting`, the rest kept. `scale`:
        the stored unit per device unit (x 1.0 and / 1.0 are exact)."""
        if not values:
            self._numbers_record(station, head, setting[station] / scale)
            return None
        vector = self._fill(values, setting[station] / scale, 3)
        if vector is None:
            return False
        setting[station] = vector * scale
        return None

    def _cmd_H(self, station: int, values):
        return self._vector_setting(station, values, "H", self.hemisphere)

    def _cmd_A(self, station: int, values):
        origin, axes = self.alignment[station]
        scale = self._scale()
        if not values:
            points = (
                np.concatenate([origin, origin + 200 * axes[:, 0], origin + 200 * axes[:, 1]])
                / scale
            )
            self._numbers_record(station, "A", points)
            return None
        given = self._fill(values, np.array([0, 0, 0, 200, 0, 0, 0, 200, 0.0]) / scale, 9)
        if given is None:
            return False
        o, x, y = (given[3 * i : 3 * i + 3] * scale for i in range(3))
        ex = x - o
        ey = (y - o) - ex * np.dot(y - o, ex) / max(np.dot(ex, ex), 1e-300)
        if np.linalg.norm(ex) < 1e-9 or np.linalg.norm(ey) < 1e-9:
            return False  # the three points do not define a frame
        ex, ey = ex / np.linalg.norm(ex), ey / np.linalg.norm(ey)
        m = np.stack([ex, ey, np.cross(ex, ey)], axis=1)
        # incremental: the points are in the current aligned frame
        self.alignment[station] = (origin + axes @ o, axes @ m)
        return None

    def _cmd_R(self, station: int, values):
        if values:
            return False
        self.alignment[station] = (np.zeros(3), np.eye(3))
        return None

    def _cmd_B(self, station: int, values):
        if values:
            return False
        _, r_now = self._pose(station, self.stream_time(), boresight=False)
        ref = attitude_matrix(*self.boresight_angles[station])
        self.boresight[station] = ref @ r_now.T
        return None

    def _cmd_unboresight(self, station: int, values):
        if values:
            return False
        self.boresight[station] = np.eye(3)
        return None

    def _cmd_G(self, station: int, values):
        return self._vector_setting(station, values, "G", self.boresight_angles)

    def _cmd_e(self, station: int, values):
        if len(values) != 1 or values[0] not in (0, 1):
            return False
        self.stylus_function[station] = int(values[0])
        return None

    def _cmd_I(self, station: int, values):
        if not values:
            self._numbers_record(station, "I", [self.increment[station] / self._scale()])
            return None
        if len(values) != 1 or values[0] is None or values[0] < 0:
            return False
        self.increment[station] = values[0] * self._scale()
        return None

    def _cmd_N(self, station: int, values):
        return self._vector_setting(station, values, "N", self.tip, self._scale())

    def _filter_command(self, command: bytes) -> None:
        """``x`` / ``v``: F, FLOW, FHIGH, FACTOR (ranges as in the manual), ``{x|v}{n}<>``
        (macro n = 2..5), ``{x|v},1<>`` (off), ``{x|v}<>`` (read back)."""
        head = command[:1].decode()
        text = command[1:].rstrip(b"\r")
        macros = {
            2: (0.0, 1.0, 1.0, 0.0),
            3: (0.2, 0.2, 0.8, 0.95),
            4: (0.2, 0.2, 0.8, 0.95),
            5: (0.2, 0.05, 0.8, 0.95),
        }
        if not text:
            body = "".join(f" {v: .3f}" for v in self.filters[head])
            self._queue(f"2 {head}{body}\r\n".encode())
            return
        try:
            values = [None if not p.strip() else float(p) for p in text.split(b",")]
        except ValueError:
            values = None
        if values is not None and len(values) == 1 and values[0] in macros:
            self.filters[head] = macros[int(values[0])]
            return
        if values is not None and values == [None, 1.0]:
            self.filters[head] = macros[2]
            return
        ok = values is not None and len(values) <= 4
        if values is not None and ok:
            f, low, high, factor = (
                v if v is not None else c
                for v, c in zip(
                    values + [None] * (4 - len(values)), self.filters[head], strict=True
                )
            )
            ok = 0 < f < 1 and (0 < low < high or low == 1.0) and low < high < 1 and 0 < factor < 1
        if not ok:
            self._queue(self._error_record(command))
            return
        self.filters[head] = (f, low, high, factor)

    # -- output ------------------------------------------------------------------------

    def _queue(self, data: bytes, entry: dict | None = None) -> None:
        self._out.append([memoryview(data), entry])

    def _silenced(self, t: float) -> bool:
        return any(start <= t < start + length for start, length in self.silences)

    def _pose(
        self, station: int, t: float, boresight: bool = True, motion=None, rotations=None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Position (cm) and attitude matrix station `station` reports at stream time
        `t`: tip offset, hemisphere, alignment and (unless `boresight` is False)
        boresight applied. `motion`: ``self.motion(t)`` if already known; `rotations`:
        (4, 3, 3) its attitude matrices if already known."""
        positions, angles = motion if motion is not None else self.motion(t)
        p = np.asarray(positions, dtype=float)[station - 1]
        if rotations is None:
            r = attitude_matrix(*np.asarray(angles, dtype=float)[station - 1])
        else:
            r = rotations[station - 1]
        plain = station not in self._altered
        if not plain:
            p = p + r @ self.tip[station]
        h = self.hemisphere[station]
        if (h[0] or h[1] or h[2]) and p[0] * h[0] + p[1] * h[1] + p[2] * h[2] < 0:
            p = -p  # the mirror solution (hemisphere 0,0,0: tracking, never mirrored)
        if plain:
            return p, r
        origin, axes = self.alignment[station]
        p = axes.T @ (p - origin)
        r = axes.T @ r
        if boresight:
            r = self.boresight[station] @ r
        return p, r

    def _refresh_altered(self) -> None:
        """Which stations have a tip offset, an alignment or a boresight set."""
        self._altered = {
            s
            for s in ALL_STATIONS
            if np.any(self.tip[s] != 0)
            or np.any(self.alignment[s][0] != 0)
            or np.any(self.alignment[s][1] != np.eye(3))
            or np.any(self.boresight[s] != np.eye(3))
        }

    def _queue_frame(self, k: int, t: float, faults: bool = True) -> None:
        motion = self.motion(t)
        angles_all = np.asarray(motion[1], dtype=float)
        rotations = attitude_matrix(angles_all[:, 0], angles_all[:, 1], angles_all[:, 2])
        scale = self._scale()
        active = [s for s in ALL_STATIONS if self.active[s]]
        poses = {s: self._pose(s, t, motion=motion, rotations=rotations) for s in active}
        quaternions = {}
        if any(ITEMS[i].quantity == "quaternion" for s in active for i in self.items[s]):
            # closed form from the motion's angles where nothing turned the receiver
            q = angles_quaternion(angles_all[:, 0], angles_all[:, 1], angles_all[:, 2])
            quaternions = {s: q[s - 1] for s in active}
            altered = [s for s in active if s in self._altered]
            if altered:
                q = matrix_quaternion(np.stack([poses[s][1] for s in altered]))
                quaternions.update(zip(altered, q, strict=True))
        for s in active:
            p_cm, rot = poses[s]
            angles = attitude_angles(rot) if s in self._altered else angles_all[s - 1]
            last = self._last_out.get(s)
            if (
                last is not None
                and self.increment[s] > 0
                and np.linalg.norm(p_cm - last) < self.increment[s]
            ):
                continue  # the increment: not moved far enough since its last record
            relative = (p_cm - last) / scale if last is not None else (0.0, 0.0, 0.0)
            self._last_out[s] = p_cm
            position = p_cm / scale
            data = _encode(
                s,
                self.items[s],
                self.format,
                self.units,
                self.status,
                position,
                _Orientation(angles, rot, quaternions.get(s)),
                relative,
                0,
            )
            self._n_made += 1
            complete = True
            if faults and self.truncate_every and self._n_made % self.truncate_every == 0:
                data = data[: int(self._rng.integers(1, len(data)))]
                complete = False
            self._queue(
                data,
                {
                    "frame": k,
                    "station": s,
                    "t": t,
                    "complete": complete,
                    "pose": (position, angles, rot),
                },
            )
            if faults and self.garbage_every and self._n_made % self.garbage_every == 0:
                self._garbage_due = True
            if complete and self._garbage_due:
                n = int(self._rng.integers(1, 41))
                self._queue(
                    _sanitise_garbage(self._rng.integers(0, 256, n, dtype=np.uint8).tobytes())
                )
                self._garbage_due = False

    def _make_frames(self) -> None:
        if not self.continuous or self._stream0 is None:
            return
        now = self.stream_time()
        while self._next_frame / self.rate <= now:
            k = self._next_frame
            t = k / self.rate
            if self.duration is not None and t >= self.duration:
                return
            if self.vanish_at is not None and t >= self.vanish_at:
                return
            if not self._silenced(t):
                self._queue_frame(k, t)
            self._next_frame = k + 1  # after queueing: idle() must not see a gap

    def _write(self) -> None:
        while self._out:
            view, entry = self._out[0]
            # the lock is held from the write until the log has it: a reader that got the
            # bytes and then asks for `sent` waits for the lock, so it never sees a record
            # it has received missing from the log
            with self._lock:
                try:
                    n = os.write(self._master, view)
                except BlockingIOError:
                    return
                if self.log:
                    self._sent_bytes += view[:n]
                if n < len(view):
                    self._out[0][0] = view[n:]
                    return
                self._out.popleft()
                if entry is not None and self.log:
                    data = view.obj if isinstance(view.obj, bytes) else bytes(view)
                    position, angles, rotation = entry["pose"]
                    self._sent.append(
                        SentRecord(
                            entry["frame"],
                            entry["station"],
                            entry["t"],
                            bytes(data),
                            entry["complete"],
                            time.monotonic(),
                            position,
                            angles,
                            rotation,
                        )
                    )

    def _read_commands(self) -> None:
        try:
            data = os.read(self._master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:  # EIO: no process holds the slave open right now
            return
        self._cmd += data
        while self._cmd:
            head = self._cmd[:1]
            if head in CR_COMMANDS:  # terminated by a carriage return
                end = self._cmd.find(b"\r")
                if end < 0:
                    return
                command = bytes(self._cmd[: end + 1])
                del self._cmd[: end + 1]
            else:
                command = bytes(head)
                del self._cmd[:1]
                if command in (b"\r", b"\n"):
                    continue
            self._handle(command)

    def _serve(self) -> None:
        try:
            while not self._stop.is_set():
                if self._vanishing():
                    if not self._vanished_turn():
                        return
                    continue
                self._serving_turn()
        except BaseException as err:  # surfaced through .error; the thread must not hang
            self.error = err

    def _vanishing(self) -> bool:
        """True once the stream clock has reached `vanish_at`."""
        return (
            self.vanish_at is not None
            and self._stream0 is not None
            and self.stream_time() >= self.vanish_at
        )

    def _vanished_turn(self) -> bool:
        """One turn of the serving loop after `vanish_at`; False once the pty is closed."""
        if not self.vanished:
            # every frame due before the vanishing goes out, however late
            # this loop got here (a loaded machine): the count is the rate's
            self._make_frames()
            if self.vanish_mode == "mute":
                self._write_all()
        self.vanished = True
        if self.vanish_mode == "close":
            self._drain_then_close()
            return False
        # mute: hold the port, swallow what the host writes, answer nothing
        self._out.clear()
        readable, _, _ = select.select([self._master], [], [], 0.05)
        if readable:
            try:
                os.read(self._master, 4096)
            except OSError:
                pass
        return True

    def _serving_turn(self) -> None:
        """One turn of the serving loop: wait for a command, the next frame due or room to
        write (at most 50 ms), then read, make the frames due and write."""
        wait = 0.05
        if self.continuous and self._stream0 is not None:
            due = self._next_frame / self.rate - self.stream_time()
            wait = min(wait, max(0.0, due / self.time_scale))
        writers = [self._master] if self._out else []
        readable, _, _ = select.select([self._master], writers, [], wait)
        if readable:
            self._read_commands()
        self._make_frames()
        if self._out:
            self._write()

    def _write_all(self, stall: float = 5.0) -> None:
        """Write everything queued, waiting while the host reads (up to `stall` wall
        seconds without progress)."""
        last = time.monotonic()
        while self._out and time.monotonic() - last < stall:
            before = (len(self._out), len(self._out[0][0]))
            select.select([], [self._master], [], 0.01)
            self._write()
            if not self._out or (len(self._out), len(self._out[0][0])) != before:
                last = time.monotonic()

    def _drain_then_close(
        self, stall: float = 5.0, limit: float = 60.0, settle: float = 0.5
    ) -> None:
        """Vanish after the last byte sent has been read, so what counts as sent is what
        the host could receive; then close the pty. It waits as long as the host keeps
        reading (a loaded machine may starve the reader for a second or more) and gives
        up after `stall` wall seconds without progress or `limit` in all. The slave's
        queue must stay empty for `settle` seconds: bytes written to the master reach it
        through the kernel's flip buffer, later on a loaded machine, so one empty look
        can come before the last records do (CI lost a frame that way)."""
        import fcntl
        import termios

        start = last = time.monotonic()
        before = None
        empty_since = None
        while time.monotonic() - last < stall and time.monotonic() - start < limit:
            if self._out:
                select.select([], [self._master], [], 0.01)
                self._write()
                waiting = (len(self._out), len(self._out[0][0]) if self._out else 0)
            else:
                try:
                    waiting = struct.unpack(
                        "i", fcntl.ioctl(self._slave, termios.FIONREAD, b"\0\0\0\0")
                    )[0]
                except OSError:
                    break
                if waiting:
                    empty_since = None
                else:
                    empty_since = empty_since or time.monotonic()
                    if time.monotonic() - empty_since >= settle:
                        break
                time.sleep(0.005)
            if waiting != before:
                before, last = waiting, time.monotonic()
        self._close_fds()

    def _close_fds(self) -> None:
        for name in ("_master", "_slave"):
            fd = getattr(self, name)
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
                setattr(self, name, -1)
