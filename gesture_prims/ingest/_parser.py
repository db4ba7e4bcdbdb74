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
