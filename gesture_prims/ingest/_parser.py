"""FASTRAK data records: encoding, and a streaming parser that resynchronises on line noise.

What counts as a record
-----------------------
For a given format, output list and set of active stations, a *valid window* is a run of
`record_length` bytes that

* starts with the header ``'0'``, an active station digit, and an error-code byte from
  `STATUS_CHARS` (space or an ASCII letter);
* has every item where the output list puts it: ``' '`` for item 0, ``'\\r\\n'`` for item
  1, and for items 2 and 4 three numbers that are well formed (ASCII: 7 characters
  matching ``' *[-+]?[0-9]{1,3}\\.[0-9]{2}'``; binary: finite float32) and plausible
  (positions within +-1000; azimuth and roll within +-180 degrees, elevation within
  +-90, with 0.01 degrees of slack).

The parser emits a valid window as a record unless another valid window starts inside
it: two windows that overlap cannot both be records, and the later one is the complete
record that follows a truncated one (a truncated record plus the start of the next can,
in binary, pass every check by chance). Bytes outside emitted records are skipped and
counted. ASCII windows never overlap in practice: the fixed places of the decimal points
and of CR LF rule out every window that starts inside a real record or inside a
truncated one followed by a real one.

So, precisely: feed it records separated by line noise that never contains ``'0'``
followed by an active station digit, with any record possibly preceded by a truncated
record (a proper prefix of a record), and it returns exactly the records, in order,
provided no record holds a header pattern inside it whose window validates (impossible
in ASCII, and in binary a chance of order 1e-10 per record). A record is emitted once the
bytes that could overlap it have arrived; `RecordParser.flush` ends the stream.
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass

import numpy as np

from .._errors import InputError
from ._commands import (
    DEFAULT_ITEMS,
    ITEM_ANGLES,
    ITEM_CRLF,
    ITEM_POSITION,
    ITEM_SPACE,
    STATUS_CHARS,
    check_format,
    check_items,
    check_stations,
    item_size,
)

_ASCII_NUMBER = re.compile(rb" *[-+]?[0-9]{1,3}\.[0-9]{2}")
_FLOAT3 = struct.Struct("<3f")
_POSITION_LIMIT = 1000.0
_ANGLE_LIMITS = (180.01, 90.01, 180.01)
_ASCII_MAX = 999.99

_VALID, _INVALID, _INCOMPLETE = 0, 1, 2


@dataclass(frozen=True, slots=True)
class Record:
    """One FASTRAK data record.

    Attributes:
        station: station number, 1..4.
        status: the header's system error code, one character (``' '``: no error).
        position: (x, y, z) in the device's units (cm or inches), or None when the output
            list has no item 2.
        angles: (azimuth, elevation, roll) in degrees, or None without item 4.
        offset: byte offset of the record's first byte in the stream fed to the parser.
        raw: the record's bytes, exactly as received.
    """

    station: int
    status: str
    position: tuple[float, float, float] | None
    angles: tuple[float, float, float] | None
    offset: int
    raw: bytes


def _ascii_number(value: float) -> bytes:
    v = min(max(round(float(value), 2), -_ASCII_MAX), _ASCII_MAX)
    return f"{v:7.2f}".encode()


def encode_record(
    station: int,
    position=None,
    angles=None,
    *,
    format: str = "ascii",
    items=DEFAULT_ITEMS,
    status: str = " ",
) -> bytes:
    """The bytes of one data record, as a FASTRAK sends it.

    Args:
        station: station number, 1..4.
        position: (3,) x, y, z in the device's units; needed when `items` holds 2. ASCII
            rounds to 0.01 and clips to +-999.99; binary stores float32.
        angles: (3,) azimuth, elevation, roll in degrees; needed when `items` holds 4.
        format: "ascii" or "binary".
        items: the output list, e.g. (2, 4, 1).
        status: the one-character system error code (space: none).
    """
    format = check_format(format)
    items = check_items(items)
    (station,) = check_stations([station])
    if len(status) != 1 or ord(status) > 127 or ord(status) not in STATUS_CHARS:
        raise InputError(f"status: expected a space or an ASCII letter, got {status!r}")
    out = bytearray(b"0" + str(station).encode() + status.encode("latin-1"))
    for item in items:
        if item == ITEM_SPACE:
            out += b" "
        elif item == ITEM_CRLF:
            out += b"\r\n"
        else:
            values = position if item == ITEM_POSITION else angles
            if values is None or len(values) != 3:
                name = "position" if item == ITEM_POSITION else "angles"
                raise InputError(f"{name}: expected 3 values for output-list item {item}")
            if format == "ascii":
                for v in values:
                    out += _ascii_number(v)
            else:
                out += _FLOAT3.pack(*(float(v) for v in values))
    return bytes(out)


class RecordParser:
    """Streaming parser of FASTRAK data records.

    Feed it bytes as they arrive, in chunks of any size; it returns the complete records
    found so far and keeps what may still be the start of one. Line noise, truncated
    records and non-data records are skipped (see the module docstring for exactly what
    is accepted).

    Args:
        format: "ascii" or "binary", as set on the device with ``F`` / ``f``.
        items: the output list set with ``O``, e.g. (2, 4, 1).
        stations: active station numbers; records of other stations are skipped.

    Attributes:
        length: bytes per record.
        n_records: records emitted so far.
        skipped: bytes discarded so far that were not part of an emitted record.
        offset: total bytes fed so far.
    """

    def __init__(self, format: str = "ascii", items=DEFAULT_ITEMS, stations=(1, 2, 3, 4)):
        self.format = check_format(format)
        self.items = check_items(items)
        self.stations = check_stations(stations)
        digits = b"".join(str(s).encode() for s in self.stations)
        status = re.escape(STATUS_CHARS)
        self._header = re.compile(b"0[" + digits + b"][" + status + b"]")
        self._digits = frozenset(digits)
        self._layout: list[tuple[int, int, int]] = []  # (item, offset, size)
        pos = 3
        for item in self.items:
            size = item_size(item, self.format)
            self._layout.append((item, pos, size))
            pos += size
        self.length = pos
        self._buf = bytearray()
        self._base = 0
        self.n_records = 0

    @property
    def offset(self) -> int:
        return self._base + len(self._buf)

    @property
    def skipped(self) -> int:
        return self._base - self.n_records * self.length

    def feed(self, data: bytes) -> list[Record]:
        """Add `data` (the next bytes of the stream); return the records it completes."""
        self._buf += data
        return self._scan(final=False)

    def flush(self) -> list[Record]:
        """End of stream: decide on what is still held back; return the records left."""
        return self._scan(final=True)

    # -- internals -------------------------------------------------------------------

    def _numbers(self, chunk: bytes) -> tuple[float, float, float] | None:
        if self.format == "ascii":
            out = []
            for k in range(0, 21, 7):
                field = chunk[k : k + 7]
                if _ASCII_NUMBER.fullmatch(field) is None:
                    return None
                out.append(float(field))
            return (out[0], out[1], out[2])
        values = _FLOAT3.unpack(chunk)
        if not all(math.isfinite(v) for v in values):
            return None
        return values

    def _item_ok(self, item: int, chunk: bytes):
        """The decoded value of one item (True for 0 and 1), or None if it is invalid."""
        if item == ITEM_SPACE:
            return True if chunk == b" " else None
        if item == ITEM_CRLF:
            return True if chunk == b"\r\n" else None
        values = self._numbers(chunk)
        if values is None:
            return None
        if item == ITEM_POSITION:
            if any(abs(v) > _POSITION_LIMIT for v in values):
                return None
        elif any(abs(v) > lim for v, lim in zip(values, _ANGLE_LIMITS, strict=True)):
            return None
        return values

    def _check(self, buf: bytearray, start: int, final: bool) -> int:
        """Is the window at `start` valid, invalid, or not yet decidable (incomplete)?"""
        available = len(buf) - start
        for item, off, size in self._layout:
            if off + size > available:
                return _INVALID if final else _INCOMPLETE
            if self._item_ok(item, bytes(buf[start + off : start + off + size])) is None:
                return _INVALID
        return _VALID

    def _decode(self, buf: bytearray, start: int) -> Record | None:
        raw = bytes(buf[start : start + self.length])
        position = angles = None
        for item, off, size in self._layout:
            value = self._item_ok(item, raw[off : off + size])
            if value is None:
                return None
            if item == ITEM_POSITION:
                position = value
            elif item == ITEM_ANGLES:
                angles = value
        return Record(
            station=raw[1] - ord("0"),
            status=chr(raw[2]),
            position=position,
            angles=angles,
            offset=self._base + start,
            raw=raw,
        )

    def _overlap(self, buf: bytearray, start: int, final: bool) -> int:
        """_VALID if a valid window starts inside the one at `start`, _INCOMPLETE if that
        cannot be decided yet, else _INVALID."""
        end = start + self.length
        n = len(buf)
        wait = False
        for m in self._header.finditer(buf, start + 1, min(n, end + 2)):
            k = m.start()
            if k >= end:
                break
            state = self._check(buf, k, final)
            if state == _VALID:
                return _VALID
            if state == _INCOMPLETE:
                wait = True
        if not final:
            # A header cut off by the end of the buffer, starting inside this window.
            for k in range(max(start + 1, n - 2), min(end, n)):
                if buf[k] == 0x30 and (k + 1 == n or buf[k + 1] in self._digits):
                    wait = True
        return _INCOMPLETE if wait else _INVALID

    def _scan(self, final: bool) -> list[Record]:
        buf = self._buf
        n = len(buf)
        length = self.length
        out: list[Record] = []
        i = 0
        keep = n
        while True:
            m = self._header.search(buf, i)
            if m is None:
                keep = n if final else max(i, n - 2)
                break
            j = m.start()
            if j + length > n:
                if final:
                    i = j + 1
                    continue
                keep = j
                break
            record = self._decode(buf, j)
            if record is None:
                i = j + 1
                continue
            state = self._overlap(buf, j, final)
            if state == _VALID:
                i = j + 1
                continue
            if state == _INCOMPLETE:
                keep = j
                break
            out.append(record)
            self.n_records += 1
            i = j + length
        keep = min(keep, n)
        del buf[:keep]
        self._base += keep
        return out


def parse_records(data: bytes, format: str = "ascii", items=DEFAULT_ITEMS,
                  stations=(1, 2, 3, 4)) -> list[Record]:
    """All records in the complete byte stream `data` (see `RecordParser`)."""
    parser = RecordParser(format, items, stations)
    return parser.feed(data) + parser.flush()


# -- whole streams as arrays -------------------------------------------------------------

@dataclass(frozen=True)
class RecordArrays:
    """The records of a whole stream as arrays (n records, in stream order).

    Attributes:
        offset: (n,) byte offset of each record's first byte.
        station: (n,) station numbers.
        status: (n,) one-character error codes.
        position: (n, 3) or None without item 2.
        angles: (n, 3) degrees, or None without item 4.
        length: bytes per record.
    """

    offset: np.ndarray
    station: np.ndarray
    status: np.ndarray
    position: np.ndarray | None
    angles: np.ndarray | None
    length: int

    @classmethod
    def from_records(cls, records: list[Record], length: int, items) -> RecordArrays:
        def values(attr):
            return np.array([getattr(r, attr) for r in records], float).reshape(-1, 3)

        return cls(
            offset=np.array([r.offset for r in records], np.int64),
            station=np.array([r.station for r in records], np.int64),
            status=np.array([r.status for r in records], "<U1"),
            position=values("position") if ITEM_POSITION in items else None,
            angles=values("angles") if ITEM_ANGLES in items else None,
            length=length,
        )


def _ascii_fields(chars: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which 7-byte fields `chars` `(..., 7)` are well-formed ASCII numbers (`' *[-+]?
    [0-9]{1,3}\\.[0-9]{2}'`), and their values (where well formed, else garbage)."""
    digit = (chars >= 48) & (chars <= 57)
    space = chars == 32
    sign = (chars == 43) | (chars == 45)
    d, s, g = (lambda i: digit[..., i]), (lambda i: space[..., i]), (lambda i: sign[..., i])
    # the four bytes before the point: spaces, an optional sign, then 1-3 digits
    head = (d(3) & ((g(0) | s(0)) & d(1) & d(2)
                    | s(0) & (g(1) | s(1)) & d(2)
                    | s(0) & s(1) & (g(2) | s(2))))
    ok = head & (chars[..., 4] == 46) & d(5) & d(6)
    n = np.where(digit, chars.astype(np.int32) - 48, 0)
    # the digits as an integer count of hundredths: n / 100 is the double nearest the
    # decimal, which is what float() of the field gives
    value = (n[..., 1] * 10_000 + n[..., 2] * 1_000 + n[..., 3] * 100 + n[..., 5] * 10
             + n[..., 6]) / 100.0
    return ok, np.where(np.any(chars == 45, axis=-1), -value, value)


def _ascii_arrays(parser: RecordParser, data: bytes) -> RecordArrays | None:
    """The records of the complete ASCII stream `data` without a Python loop per record,
    or None where they are not simply its valid windows.

    Every valid window starts with a header. Where no two valid windows overlap, the
    streaming parser emits every one of them and nothing else (module docstring), so
    the records are the valid windows, found here for all headers at once."""
    buf = np.frombuffer(data, np.uint8)
    length = parser.length
    station_ok = np.zeros(256, bool)
    station_ok[list(parser._digits)] = True
    status_ok = np.zeros(256, bool)
    status_ok[list(STATUS_CHARS)] = True
    k = np.arange(max(buf.shape[0] - length + 1, 0))
    head = (buf[k] == 48) & station_ok[buf[k + 1]] & status_ok[buf[k + 2]]
    starts = np.flatnonzero(head)
    # the fixed bytes first (decimal points, CR LF), then whole windows of what is left
    for item, off, _ in parser._layout:
        fixed = {ITEM_SPACE: [(0, 32)], ITEM_CRLF: [(0, 13), (1, 10)]}.get(
            item, [(4, 46), (11, 46), (18, 46)])
        for at, byte in fixed:
            starts = starts[buf[starts + off + at] == byte]
    windows = buf[starts[:, None] + np.arange(length)]
    ok = np.ones(starts.shape[0], bool)
    values = {}
    for item, off, _ in parser._layout:
        if item == ITEM_SPACE:
            ok &= windows[:, off] == 32
        elif item == ITEM_CRLF:
            ok &= (windows[:, off] == 13) & (windows[:, off + 1] == 10)
        else:
            good, values[item] = _ascii_fields(windows[:, off : off + 21].reshape(-1, 3, 7))
            ok &= np.all(good, axis=1)
    if ITEM_POSITION in values:
        ok &= np.all(np.abs(values[ITEM_POSITION]) <= _POSITION_LIMIT, axis=1)
    if ITEM_ANGLES in values:
        ok &= np.all(np.abs(values[ITEM_ANGLES]) <= np.array(_ANGLE_LIMITS), axis=1)
    if np.any(np.diff(starts[ok]) < length):
        return None  # overlapping valid windows: the streaming parser decides
    return RecordArrays(
        offset=starts[ok],
        station=windows[ok, 1].astype(np.int64) - 48,
        status=windows[ok, 2].view("S1").astype("<U1"),
        position=values[ITEM_POSITION][ok] if ITEM_POSITION in values else None,
        angles=values[ITEM_ANGLES][ok] if ITEM_ANGLES in values else None,
        length=length,
    )


def record_arrays(data: bytes, format: str = "ascii", items=DEFAULT_ITEMS,
                  stations=(1, 2, 3, 4)) -> RecordArrays:
    """The records of the complete byte stream `data`, as arrays: exactly the records of
    `parse_records`, found without a Python loop per record for ASCII streams."""
    parser = RecordParser(format, items, stations)
    if parser.format == "ascii":
        found = _ascii_arrays(parser, bytes(data))
        if found is not None:
            return found
    return RecordArrays.from_records(parser.feed(data) + parser.flush(), parser.length,
                                     parser.items)


def encode_frames(stations, positions, angles, items=DEFAULT_ITEMS) -> list[bytes]:
    """ASCII records of whole frames at once: per frame, one record per station in the
    order given, byte for byte what `encode_record` gives (status ``' '``).

    Args:
        stations: (S,) station numbers.
        positions: (T, S, 3) in the device's units (needed when `items` holds 2).
        angles: (T, S, 3) degrees (needed when `items` holds 4).
        items: the output list.

    Returns:
        T bytes objects, one per frame.
    """
    items = check_items(items)
    stations = check_stations(stations)
    parts, values = [], []
    for i, s in enumerate(stations):
        parts.append(b"0" + str(s).encode() + b" ")
        for item in items:
            if item == ITEM_SPACE:
                parts.append(b" ")
            elif item == ITEM_CRLF:
                parts.append(b"\r\n")
            else:
                source = positions if item == ITEM_POSITION else angles
                if source is None:
                    raise InputError(f"{'position' if item == ITEM_POSITION else 'angles'}: "
                                     f"expected (T, S, 3) values for output-list item {item}")
                parts.append(b"%7.2f%7.2f%7.2f")
                values.append(np.asarray(source, float)[:, i, :])
    table = np.clip(np.concatenate(values, axis=1), -_ASCII_MAX, _ASCII_MAX)
    fmt = b"".join(parts)
    return [fmt % tuple(row) for row in table.tolist()]
