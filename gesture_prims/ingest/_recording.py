"""Raw FASTRAK recordings: the recorder that writes them and `load_recording`.

Recording format (a folder, ``PATH``)
-------------------------------------
``raw.bin``
    Every byte received from the tracker after continuous output was switched on,
    verbatim and in order, appended with unbuffered writes as each read returns (a
    killed process loses nothing it had read) and ``os.fsync``-ed at least every 0.5 s
    while data arrives (a power cut loses at most about half a second). Configuration
    answers are not in it; the status record is in ``meta.json``.
``chunks.txt``
    The receive index, one text line per read: ``TIME OFFSET LENGTH\\n``, where TIME is
    the host receive time in seconds since ``start_time_unix`` (``time.monotonic``
    differences, 6 decimals), OFFSET the position of the read's first byte in
    ``raw.bin`` and LENGTH its byte count. The first line is a ``#`` comment. Appended
    and synced like ``raw.bin`` (each line after its bytes). A reader keeps the lines up
    to the first that is cut short, malformed, or inconsistent (OFFSET not the sum of
    the previous LENGTHs, TIME going back), so a truncated tail cannot break it; bytes of
    ``raw.bin`` past the last kept line get the last kept TIME.
``meta.json``
    Written atomically (temporary file + rename) before streaming starts and again when
    the recorder stops: ``format_version`` (1), ``package_version``, ``port``, ``baud``,
    ``stations``, ``output_items`` (the output list: one list for every station, or an
    object station -> list when they differ), ``units`` ("cm" | "inches", the device's),
    ``format`` ("ascii" | "binary"), ``record_length`` (bytes, or an object station ->
    bytes), ``hemisphere`` (the vector sent, or null), ``status_record`` (the unit's
    answer to ``S``), ``start_time_utc`` and ``start_time_unix``; at the end also ``complete``
    (true), ``stop_reason`` ("duration" | "stopped" | "device_lost"), ``error``,
    ``end_time_utc``, ``duration_s``, ``n_bytes``, ``n_chunks``, ``n_records``,
    ``watchdog_fires``. A recording cut short by SIGKILL has ``complete: false``.

Nothing is pickled; everything is plain bytes, text or JSON.

Frames
------
`load_recording` parses ``raw.bin`` (`record_arrays`: the records of `RecordParser`, found
with array operations for fixed-point ASCII) and groups records into frames:
the unit sends one record per active station per cycle in increasing station order, so
a record whose station is not above the previous record's starts a new frame. A station
whose record is missing (cut short, corrupted) is NaN in that frame. (If every record
from one station's record in frame k up to the same station in frame k+1 were lost, the
two frames' halves would merge; that takes a dropout of a whole cycle inside a stream,
which a device silence, between cycles, does not cause.)

Orientation. Whichever item carried it, `Recording.rotations` holds attitude matrices:
from the quaternion (item 11, 20 or 61; normalised) when the list has one, else from
the three direction-cosine items (5-7 or 55-57; nearest rotation), else from the Euler
angles (item 4, 19 or 54). `Recording.angles` holds the recorded Euler angles, or those
of `rotations` when none were recorded. Recordings made before quaternions (items 2, 4,
1) load as they always did.

Frame times (seconds since ``start_time_unix``). ``timing="arrival"`` (default)
estimates when the frame's last byte reached the host: a read returning n bytes at time
t_i, the previous read at t_{i-1} (0, when continuous output was requested, for the
first read), spreads its bytes back from t_i at ``rate = min(10 / baud, (t_i - t_{i-1})
/ n)`` seconds per byte, so byte m of the read (0-based) gets ``t_i - (n - 1 - m) *
rate``: evenly over the gap when the line was busy, packed at line speed against t_i
after a silence. Times never decrease and are never below 0. ``timing="chunk"`` gives
the raw receive time t_i of the read that completed the frame.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from jaxtyping import Float

from .._checks import check_path
from .._errors import InputError
from .._files import write_json_atomic
from .._version import __version__
from ._commands import (
    ALL_STATIONS,
    CM_PER_INCH,
    DEFAULT_ITEMS,
    check_format,
    check_station_items,
    check_stations,
    check_units,
    record_length,
)
from ._device import DeviceLost, Fastrak
from ._parser import RecordParser, record_arrays
from ._poses import attitude_angles, attitude_matrix, dircos_matrix, quaternion_matrix

RAW_NAME = "raw.bin"
INDEX_NAME = "chunks.txt"
META_NAME = "meta.json"
FORMAT_VERSION = 1
SYNC_EVERY_S = 0.5
_INDEX_HEADER = "# gesture-prims FASTRAK chunks v1: receive_time_s byte_offset length\n"


def _utc(unix: float) -> str:
    return datetime.fromtimestamp(unix, UTC).isoformat(timespec="milliseconds")


# -- recorder ---------------------------------------------------------------------------


@dataclass
class Progress:
    """What the recorder has seen so far (passed to the progress callback).

    Attributes:
        elapsed: seconds since streaming started.
        n_bytes: bytes written to raw.bin.
        n_records: records parsed.
        rate: records per second over the last progress interval.
        status: last error-code character per station ('' if none seen yet).
        last_seen: seconds since each station's last record (inf if never).
        watchdog_fires: times the watchdog acted.
    """

    elapsed: float
    n_bytes: int
    n_records: int
    rate: float
    status: dict[int, str]
    last_seen: dict[int, float]
    watchdog_fires: int


@dataclass
class RecordingSummary:
    """How a recording ended: the folder, ``stop_reason`` ("duration" | "stopped" |
    "device_lost"), ``error`` (the device-lost message or None), and its totals."""

    path: Path
    stop_reason: str
    error: str | None
    elapsed: float
    n_bytes: int
    n_chunks: int
    n_records: int
    watchdog_fires: int


class RecordingWriter:
    """Appends to a recording folder (format in the module docstring): raw bytes and
    their receive index, unbuffered, fsync-ed at least every `SYNC_EVERY_S` of receive
    time; `meta.json` atomically at the start and at `close`. Used by `Recorder` and by
    the simulator, which writes recordings with simulated receive times.

    Args:
        out: the recording folder; created if needed, refused if it already holds one.
        meta: the metadata written at the start (see `Recorder` for the keys).
    """

    def __init__(self, out: str | os.PathLike, meta: dict):
        self.out = Path(out)
        check_new_recording(self.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.meta = dict(meta)
        write_json_atomic(self.out / META_NAME, self.meta)
        self._raw = open(self.out / RAW_NAME, "ab", buffering=0)
        self._index = open(self.out / INDEX_NAME, "ab", buffering=0)
        _write_all(self._index, _INDEX_HEADER.encode())
        self.n_bytes = self.n_chunks = 0
        self._last_sync = 0.0
        self._dirty = False

    def append(self, t: float, data: bytes) -> None:
        """Append one read: `data` received at `t` seconds since the recording's start."""
        _write_all(self._raw, data)
        _write_all(self._index, f"{t:.6f} {self.n_bytes} {len(data)}\n".encode())
        self.n_bytes += len(data)
        self.n_chunks += 1
        self._dirty = True
        self.tick(t)

    def append_many(self, times, lengths, data: bytes) -> None:
        """Append many reads at once (simulated recordings): their receive times `times`
        (n,) seconds, byte counts `lengths` (n,), and their bytes back to back `data`.
        One write per file, then both are synced."""
        times = np.asarray(times, float)
        lengths = np.asarray(lengths, np.int64)
        if times.shape != lengths.shape or times.ndim != 1 or int(lengths.sum()) != len(data):
            raise InputError(
                f"append_many: expected times and lengths of one shape (n,) "
                f"with lengths summing to len(data) = {len(data)}"
            )
        offsets = self.n_bytes + np.cumsum(lengths) - lengths
        lines = "".join(
            f"{t:.6f} {o} {n}\n"
            for t, o, n in zip(times.tolist(), offsets.tolist(), lengths.tolist(), strict=True)
        )
        _write_all(self._raw, data)
        _write_all(self._index, lines.encode())
        self.n_bytes += len(data)
        self.n_chunks += int(lengths.shape[0])
        for f in (self._raw, self._index):
            os.fsync(f.fileno())
        if times.size:
            self._last_sync, self._dirty = float(times[-1]), False

    def tick(self, t: float) -> None:
        """fsync both files if `SYNC_EVERY_S` has passed since the last sync at time `t`."""
        if t - self._last_sync >= SYNC_EVERY_S:
            if self._dirty:
                os.fsync(self._raw.fileno())
                os.fsync(self._index.fileno())
            self._last_sync, self._dirty = t, False

    def close(self, final: dict | None = None) -> None:
        """Flush, sync and close (again: a no-op); then rewrite `meta.json` with `final`
        merged in."""
        for f in (self._raw, self._index):
            if f.closed:
                continue
            try:
                f.flush()
                os.fsync(f.fileno())
            finally:
                f.close()
        if final is not None:
            self.meta.update(final)
            write_json_atomic(self.out / META_NAME, self.meta)


def check_new_recording(out: Path) -> None:
    """Refuse a path that is a file or already holds a recording."""
    if out.exists() and not out.is_dir():
        raise InputError(
            f"out: {out} exists and is not a folder; expected a new "
            "or empty folder for the recording"
        )
    for name in (RAW_NAME, INDEX_NAME, META_NAME):
        if (out / name).exists():
            raise InputError(f"out: {out} already holds a recording ({name}); choose a new folder")


def recording_meta(
    *,
    port: str,
    baud: int,
    stations,
    items,
    units: str,
    format: str,
    status_record: str,
    start_unix: float,
    hemisphere=None,
) -> dict:
    """The metadata a recording starts with (see the module docstring); `items` is one
    output list for every station or a mapping station -> list."""
    stations = check_stations(stations)
    per_station = check_station_items(items, stations, format)
    lists = set(per_station.values())
    if len(lists) == 1:
        output_items: object = list(lists.pop())
        length: object = record_length(format, output_items)
    else:
        output_items = {str(s): list(v) for s, v in per_station.items()}
        length = {str(s): record_length(format, v) for s, v in per_station.items()}
    return {
        "format_version": FORMAT_VERSION,
        "kind": "gesture-prims FASTRAK raw recording",
        "package_version": __version__,
        "port": port,
        "baud": baud,
        "stations": list(stations),
        "output_items": output_items,
        "units": units,
        "format": format,
        "record_length": length,
        "hemisphere": None if hemisphere is None else list(hemisphere),
        "status_record": status_record,
        "start_time_utc": _utc(start_unix),
        "start_time_unix": start_unix,
        "clock": "chunks.txt times: seconds since start_time_unix, host monotonic clock",
        "complete": False,
    }


class Recorder:
    """Record a FASTRAK's raw byte stream to a folder (format in the module docstring).

    Args:
        out: the recording folder; created if needed, refused if it already holds one.
            Nothing is written outside it.
        port, baud, stations, format, units, items, hemisphere, timeout, watchdog,
            give_up: as for `Fastrak` (default output list 2, 11, 1: position,
            quaternion, CR LF).

    Attributes while `run` runs (readable from another thread): ``n_bytes``,
    ``n_records``, ``n_chunks``.
    """

    def __init__(
        self,
        out: str | os.PathLike,
        port: str,
        *,
        baud: int = 115200,
        stations=ALL_STATIONS,
        format: str = "ascii",
        units: str = "cm",
        items=DEFAULT_ITEMS,
        hemisphere=None,
        timeout: float = 0.05,
        watchdog: float = 2.0,
        give_up: float = 5.0,
    ):
        self.out = Path(check_path("out", out))
        self.session = Fastrak(
            port,
            baud=baud,
            stations=stations,
            format=format,
            units=units,
            items=items,
            hemisphere=hemisphere,
            timeout=timeout,
            watchdog=watchdog,
            give_up=give_up,
        )
        self.n_bytes = self.n_chunks = self.n_records = 0

    def _meta(self, start_unix: float) -> dict:
        s = self.session
        return recording_meta(
            port=s.port,
            baud=s.baud,
            stations=s.stations,
            items=s.items,
            units=s.units,
            format=s.format,
            status_record=s.status_record,
            start_unix=start_unix,
            hemisphere=s.hemisphere,
        )

    def run(
        self,
        duration: float | None = None,
        stop: threading.Event | None = None,
        progress: Callable[[Progress], None] | None = None,
        progress_every: float = 0.5,
    ) -> RecordingSummary:
        """Configure the unit, stream to the folder until `duration` seconds have passed,
        `stop` is set, or the device is lost; returns the summary.

        Args:
            duration: seconds of streaming (wall clock); None: until `stop`.
            stop: an event another thread (or a signal handler) sets to end the recording.
            progress: called about every `progress_every` seconds with a `Progress`.
            progress_every: seconds between progress calls.

        Raises `InputError` for a bad folder, port or station set, and `DeviceLost` if the
        unit does not answer during configuration. Losing the device while streaming is
        not an error: everything received is kept and the summary says "device_lost".
        """
        if duration is not None and not (math.isfinite(duration) and duration > 0):
            raise InputError(f"duration: expected a positive number of seconds, got {duration}")
        check_new_recording(self.out)
        stop = stop if stop is not None else threading.Event()
        session = self.session
        session.open()
        try:
            session.configure()
            return self._stream(duration, stop, progress, progress_every)
        finally:
            session.close()

    def _read_until_done(
        self, parser, writer, t0, duration, stop, progress, progress_every, status, seen
    ) -> tuple[str, str | None]:
        """Read and record chunks until the `duration` has passed, `stop` is set, Ctrl-C
        or the device is lost: the stop reason and the error. `status` and `seen` (each
        station's last status character and arrival time) are updated as records come."""
        session = self.session
        last_progress = t0
        records_at_progress = 0
        while not stop.is_set():
            now = time.monotonic()
            if duration is not None and now - t0 >= duration:
                return "duration", None
            try:
                t, data = session.read_chunk()
            except DeviceLost as err:
                return "device_lost", str(err)
            except KeyboardInterrupt:
                break
            self._take_chunk(parser, writer, t, t - t0, data, status, seen)
            if progress is not None and t - last_progress >= progress_every:
                rate = (parser.n_records - records_at_progress) / (t - last_progress)
                progress(
                    Progress(
                        t - t0,
                        self.n_bytes,
                        parser.n_records,
                        rate,
                        dict(status),
                        {s: t - v for s, v in seen.items()},
                        session.watchdog_fires,
                    )
                )
                last_progress, records_at_progress = t, parser.n_records
        return "stopped", None

    def _take_chunk(self, parser, writer, t, since, data, status, seen) -> None:
        """One chunk read at `t` (`since` seconds into the recording): written to raw.bin
        and the index and parsed for the records' stations (an empty read only ticks the
        index)."""
        if data:
            writer.append(since, data)
            self.n_bytes, self.n_chunks = writer.n_bytes, writer.n_chunks
            for rec in parser.feed(data):
                status[rec.station] = rec.status
                seen[rec.station] = t
            self.n_records = parser.n_records
        else:
            writer.tick(since)

    def _stream(self, duration, stop, progress, progress_every) -> RecordingSummary:
        session = self.session
        parser = RecordParser(session.format, session.items, session.stations, session.units)
        t0, start_unix = time.monotonic(), time.time()  # the recording's time origin
        writer = RecordingWriter(self.out, self._meta(start_unix))
        reason, error = "stopped", None
        status = {s: "" for s in session.stations}
        seen = {s: -math.inf for s in session.stations}
        elapsed = 0.0
        try:
            try:
                session.start()
            except DeviceLost as err:
                reason, error = "device_lost", str(err)
            if reason != "device_lost":
                reason, error = self._read_until_done(
                    parser, writer, t0, duration, stop, progress, progress_every, status, seen
                )
            elapsed = time.monotonic() - t0
            if reason != "device_lost":
                try:
                    session.stop()
                except DeviceLost as err:
                    reason, error = "device_lost", str(err)
            parser.flush()
            self.n_records = parser.n_records
        finally:
            writer.close()
        writer.close(
            {
                "complete": True,
                "stop_reason": reason,
                "error": error,
                "end_time_utc": _utc(time.time()),
                "duration_s": elapsed,
                "n_bytes": self.n_bytes,
                "n_chunks": self.n_chunks,
                "n_records": self.n_records,
                "watchdog_fires": session.watchdog_fires,
            }
        )
        return RecordingSummary(
            self.out,
            reason,
            error,
            elapsed,
            self.n_bytes,
            self.n_chunks,
            self.n_records,
            session.watchdog_fires,
        )


def _write_all(f, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = f.write(view)
        view = view[n:]


# -- loading ----------------------------------------------------------------------------


@dataclass
class Recording:
    """A loaded recording, one row per frame.

    Attributes:
        times: (T,) frame times in seconds since the recording started (see `timing`).
        stations: (S,) station numbers, the columns below.
        positions: (T, S, 3) x, y, z in cm (converted when the unit sent inches); NaN
            where a station's record is missing.
        angles: (T, S, 3) azimuth, elevation, roll in degrees (recorded, or those of
            `rotations`); NaN where missing.
        status: (T, S) the records' error-code characters (' ': no error; '' missing).
        rotations: (T, S, 3, 3) attitude matrices (columns: the receiver's axes in
            transmitter coordinates) from whichever item carried the orientation (see
            the module docstring); NaN where missing.
        values: every recorded quantity (`RecordArrays.values`) per frame and station,
            ``{quantity: (T, S, k)}`` in the device's units, NaN where missing.
        meta: the recording's meta.json.
        n_records: records found.
        n_bytes: bytes in raw.bin.
        skipped_bytes: bytes of raw.bin that were not part of a record.
        index_ok: False if the index had a cut or inconsistent tail that was ignored.
        timing: "arrival" or "chunk", how `times` were computed.
    """

    times: Float[np.ndarray, " T"]
    stations: np.ndarray
    positions: Float[np.ndarray, "T S 3"]
    angles: Float[np.ndarray, "T S 3"]
    status: np.ndarray
    meta: dict = field(repr=False)
    n_records: int = 0
    n_bytes: int = 0
    skipped_bytes: int = 0
    index_ok: bool = True
    timing: str = "arrival"
    rotations: Float[np.ndarray, "T S 3 3"] | None = None
    values: dict = field(default_factory=dict, repr=False)

    def poses(self) -> tuple[Float[np.ndarray, "T S 3"], Float[np.ndarray, "T S 3 3"] | None]:
        """(positions in cm (T, S, 3), rotation matrices (T, S, 3, 3)), whichever item
        carried the orientation."""
        return self.positions, self.rotations


def _read_index(path: Path, n_raw: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    times, offsets, lengths = [], [], []
    ok = True
    expected = 0
    last_t = -math.inf
    try:
        text = path.read_bytes()
    except FileNotFoundError:
        text = b""
        ok = False
    lines = text.split(b"\n")
    complete = lines[:-1]  # the piece after the last newline is cut short (or empty)
    if lines[-1]:
        ok = False
    for line in complete:
        if line.startswith(b"#"):
            continue
        parts = line.split()
        try:
            t, off, n = float(parts[0]), int(parts[1]), int(parts[2])
        except (ValueError, IndexError):
            ok = False
            break
        if len(parts) != 3 or off != expected or n <= 0 or not math.isfinite(t) or t < last_t:
            ok = False
            break
        if off + n > n_raw:  # the index got ahead of raw.bin (a power cut between fsyncs)
            ok = False
            break
        times.append(t)
        offsets.append(off)
        lengths.append(n)
        expected, last_t = off + n, t
    if expected < n_raw:  # raw bytes without an index line: give them the last time
        ok = False
        times.append(times[-1] if times else 0.0)
        offsets.append(expected)
        lengths.append(n_raw - expected)
    return np.array(times, float), np.array(offsets, np.int64), np.array(lengths, np.int64), ok


def _byte_times(
    ends: np.ndarray,
    times: np.ndarray,
    offsets: np.ndarray,
    lengths: np.ndarray,
    baud: int,
    timing: str,
) -> np.ndarray:
    """Receive-time estimates of the bytes at offsets `ends` (see the module docstring)."""
    if len(ends) == 0:
        return np.zeros(0)
    chunk = np.searchsorted(offsets, ends, side="right") - 1
    t = times[chunk]
    if timing == "chunk":
        return t
    byte_s = 10.0 / baud
    gaps = np.diff(times, prepend=0.0)  # time 0: continuous output was requested
    per_byte = np.minimum(byte_s, gaps / lengths)
    after = offsets[chunk] + lengths[chunk] - 1 - ends
    return t - after * per_byte[chunk]


def load_recording(path: str | os.PathLike, *, timing: str = "arrival") -> Recording:
    """Load a recording folder written by `Recorder` (or the ``record`` command).

    Works on recordings cut short (SIGKILL, power loss): a truncated last record, a cut
    index line or a missing end-of-recording meta update are tolerated.

    Args:
        path: the recording folder (holding raw.bin, chunks.txt, meta.json).
        timing: "arrival" (estimated arrival time of each frame's last byte) or "chunk"
            (receive time of the read that completed the frame); see the module docstring.

    Returns:
        a `Recording`: times (T,), stations (S,), positions (T, S, 3) cm, angles
        (T, S, 3) degrees, status (T, S).
    """
    if timing not in ("arrival", "chunk"):
        raise InputError(f"timing: expected 'arrival' or 'chunk', got {timing!r}")
    folder = Path(check_path("path", path))
    meta_path = folder / META_NAME
    if not meta_path.is_file():
        # the caller names the path (e.g. "skipped PATH: ..."): only its last part here
        raise InputError(
            f"path: not a recording ({folder.name!r} has no {META_NAME}); "
            "expected a folder written by 'gesture-prims record'"
        )
    try:
        meta = json.loads(meta_path.read_text())
        fmt = check_format(meta["format"])
        stations = check_stations(meta["stations"])
        items = check_station_items(meta["output_items"], stations, fmt)
        units = check_units(meta["units"])
        baud = int(meta.get("baud", 115200))
    except (ValueError, KeyError, TypeError, AttributeError) as err:
        raise InputError(
            f"path: its {META_NAME} is not a valid recording meta file ({err})"
        ) from None
    raw_path = folder / RAW_NAME
    raw = raw_path.read_bytes() if raw_path.is_file() else b""
    times, offsets, lengths, index_ok = _read_index(folder / INDEX_NAME, len(raw))
    found = record_arrays(raw, fmt, items, stations, units)
    n_records, n_stations = found.offset.shape[0], len(stations)
    if raw and not n_records:  # bytes, none of them a record (an empty raw.bin: no frames)
        raise InputError(
            f"path: the {len(raw)} bytes of its {RAW_NAME} hold no complete "
            f"record; expected FASTRAK data records ({fmt}) of the output lists "
            f"in {META_NAME} ({_lists_words(items)})"
        )
    # a record whose station is not above the previous one's starts a frame
    frame = np.cumsum(np.diff(found.station, prepend=np.iinfo(np.int64).max) <= 0) - 1
    n_frames = int(frame[-1]) + 1 if n_records else 0
    column = np.searchsorted(np.array(stations), found.station)
    values = {}
    for q, v in found.values.items():
        grid = np.full((n_frames, n_stations, v.shape[1]), np.nan)
        grid[frame, column] = v
        if q in ("position", "relative") and units == "inches":
            grid *= CM_PER_INCH
        values[q] = grid
    status = np.full((n_frames, n_stations), "", dtype="<U1")
    status[frame, column] = found.status
    nan3 = np.full((n_frames, n_stations, 3), np.nan)
    rotations = _rotations(values, n_frames, n_stations)
    angles = values.get("angles", nan3)
    gaps = np.isnan(angles).any(axis=-1) & ~np.isnan(rotations).any(axis=(-2, -1))
    if gaps.any():  # stations whose lists carry the orientation in another item
        angles = np.where(gaps[..., None], attitude_angles(rotations), angles)
    last = np.flatnonzero(np.diff(frame, append=n_frames))  # each frame's last record
    ends = found.offset[last] + found.lengths[last] - 1
    return Recording(
        times=_byte_times(ends, times, offsets, lengths, baud, timing),
        stations=np.array(stations),
        positions=values.get("position", nan3),
        angles=angles,
        status=status,
        meta=meta,
        n_records=n_records,
        n_bytes=len(raw),
        skipped_bytes=len(raw) - int(found.lengths.sum()),
        index_ok=index_ok,
        timing=timing,
        rotations=rotations,
        values=values,
    )


def _lists_words(items: dict) -> str:
    """``"2,11,1 on stations 1, 2, 3, 4"``, or one list per station."""
    lists = {s: ",".join(str(i) for i in v) for s, v in items.items()}
    if len(set(lists.values())) == 1:
        return f"{next(iter(lists.values()))} on stations {', '.join(map(str, lists))}"
    return "; ".join(f"station {s}: {v}" for s, v in lists.items())


def _rotations(values: dict, n_frames: int, n_stations: int) -> np.ndarray:
    """Attitude matrices (T, S, 3, 3) from the quaternion, else the direction cosines,
    else the Euler angles; each station from the first of them its records hold."""
    out = np.full((n_frames, n_stations, 3, 3), np.nan)
    sources = []
    if "quaternion" in values:
        sources.append(lambda: quaternion_matrix(values["quaternion"]))
    if all(q in values for q in ("xdircos", "ydircos", "zdircos")):
        sources.append(
            lambda: dircos_matrix(values["xdircos"], values["ydircos"], values["zdircos"])
        )
    if "angles" in values:
        a = values["angles"]
        sources.append(lambda: attitude_matrix(a[..., 0], a[..., 1], a[..., 2]))
    for source in sources:
        missing = np.any(np.isnan(out), axis=(-2, -1))
        if not missing.any():
            break
        out = np.where(missing[..., None, None], source(), out)
    return out
