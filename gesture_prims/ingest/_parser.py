"""FASTRAK data records: encoding, and a streaming parser that resynchronises on line noise.

Every item's size and format comes from the item table `_commands.ITEMS`; each station
has its own output list, so records of different stations may differ in length.

What counts as a record
-----------------------
For a given format, output lists per station and set of active stations, a *valid
window* is a run of bytes as long as its station's record that

* starts with the header ``'0'``, an active station digit, and an error-code byte from
  `STATUS_CHARS` (space or an ASCII letter);
* has every item of that station's list where the list puts it: ``' '`` for a space,
  ``'\\r\\n'`` for CR LF, ``' 0'`` or ``' 1'`` for the stylus switch, numbers that are
  well formed (ASCII ``Sxxx.xx``: 7 characters matching ``' *[-+]?[0-9]{1,3}\\.[0-9]{2}'``;
  ``Sx.xxxx``: ``'[-+ ][0-9]\\.[0-9]{4}'``; extended: ``'[-+ ][0-9]\\.[0-9]{5}E[-+][0-9]{2} '``;
  binary: finite float32; 16-bit: the phase bit set on the first byte of the record's
  first 16-bit item and clear on every other 16-bit byte) and plausible (positions
  within +-1000; azimuth and roll within +-180 degrees, elevation within +-90, with 0.01
  degrees of slack; direction cosines and quaternion components within +-1.0001, and
  each direction-cosine triple and quaternion of unit length within 0.01).

The parser emits a valid window as a record unless another valid window starts inside
it: two windows that overlap cannot both be records, and the later one is the complete
record that follows a truncated one (a truncated record plus the start of the next can,
in binary, pass every check by chance). Bytes outside emitted records are skipped and
counted. For lists of fixed-point ASCII items (0-7, 11) windows never overlap in
practice: the fixed places of the decimal points and of CR LF rule out every window
that starts inside a real record or inside a truncated one followed by a real one.

So, precisely: feed it records separated by line noise that never contains ``'0'``
followed by an active station digit, with any record possibly preceded by a truncated
record (a proper prefix of a record), and it returns exactly the records, in order,
provided no record holds a header pattern inside it whose window validates (impossible
for fixed-point ASCII lists; for binary a chance of order 1e-10 per record). A record
is emitted once the bytes that could overlap it have arrived; `RecordParser.flush` ends
the stream.
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._checks import check_bytes, real_array
from .._errors import InputError
from ._commands import (
    CM_PER_INCH,
    ITEMS,
    QUANTITIES,
    STATUS_CHARS,
    UNIT_DEFAULT_ITEMS,
    Item,
    check_format,
    check_station_items,
    check_stations,
    check_units,
)
from ._poses import attitude_angles, attitude_matrix, matrix_quaternion, quaternion_matrix

_FIXED = {2: re.compile(rb" *[-+]?[0-9]{1,3}\.[0-9]{2}"), 4: re.compile(rb"[-+ ][0-9]\.[0-9]{4}")}
_EXTENDED = re.compile(rb"[-+ ][0-9]\.[0-9]{5}E[-+][0-9]{2} ")
_ASCII_MAX = {2: 999.99, 4: 9.9999}
_UNIT_TOL = 0.01
_NORMED = ("xdircos", "ydircos", "zdircos", "quaternion")
_FLOATS = {n: struct.Struct(f"<{n}f") for n in (3, 4)}
_FIXED_FORMATS = {(d, n): f"%7.{d}f".encode() * n for d in (2, 4) for n in (3, 4)}

_VALID, _INVALID, _INCOMPLETE = 0, 1, 2


@dataclass(frozen=True, slots=True)
class Record:
    """One FASTRAK data record.

    Attributes:
        station: station number, 1..4.
        status: the header's system error code, one character (``' '``: no error).
        position: (x, y, z) in the device's units (cm or inches), or None when the
            station's output list has no position item (2, 18, 52).
        angles: (azimuth, elevation, roll) in degrees, or None without item 4, 19, 54.
        offset: byte offset of the record's first byte in the stream fed to the parser.
        raw: the record's bytes, exactly as received.
        relative: (dx, dy, dz) position change since the station's previous record
            (item 3, 53), device units, or None.
        quaternion: (q0, q1, q2, q3) (item 11, 20, 61), or None.
        xdircos, ydircos, zdircos: the rows of the attitude matrix (items 5-7, 55-57),
            or None.
        stylus: the stylus switch, 0 or 1 (item 16), or None.

    A quantity that appears twice in a list holds its first occurrence.
    """

    station: int
    status: str
    position: tuple[float, ...] | None
    angles: tuple[float, ...] | None
    offset: int
    raw: bytes
    relative: tuple[float, ...] | None = None
    quaternion: tuple[float, ...] | None = None
    xdircos: tuple[float, ...] | None = None
    ydircos: tuple[float, ...] | None = None
    zdircos: tuple[float, ...] | None = None
    stylus: int | None = None


# -- fields ------------------------------------------------------------------------------


def _full_scale(item: Item, units: str) -> float:
    if item.quantity in ("position", "relative") and units == "inches":
        return item.full_scale / CM_PER_INCH
    return item.full_scale


def _encode_b16(values, full: float) -> bytearray:
    out = bytearray()
    for v in values:
        v = float(v)
        if not math.isfinite(v):
            raise InputError(f"values: expected finite numbers for a 16-bit item, got {v}")
        n = min(max(round(v / full * 8192), -8192), 8191)
        word = (n * 4) & 0xFFFF
        out += bytes([(word >> 2) & 0x7F, (word >> 9) & 0x7F])
    return out


def _decode_b16(chunk: bytes, full: float, phase: bool):
    for k, byte in enumerate(chunk):
        if bool(byte & 0x80) != (phase and k == 0):
            return None
    out = []
    for k in range(0, len(chunk), 2):
        word = (chunk[k] & 0x7F) << 2 | (chunk[k + 1] & 0x7F) << 9
        out.append((word - 65536 if word & 0x8000 else word) * full / 32768.0)
    return tuple(out)


def _ascii_fixed(value: float, decimals: int) -> bytes:
    limit = _ASCII_MAX[decimals]
    v = min(max(round(float(value), decimals), -limit), limit)
    return f"{v:7.{decimals}f}".encode()


def _ascii_extended(value: float) -> bytes:
    v = float(value)
    if math.isfinite(v):
        v = min(max(v, -9.99999e98), 9.99999e98)
        if abs(v) < 1e-99:
            v = 0.0
    text = f"{v: .5E}"
    return (text[:12].rjust(12) + " ").encode()


def encode_item(item: Item, values, format: str, units: str = "cm", phase: bool = False) -> bytes:
    """The bytes of one output-list item.

    Args:
        item: the item (`_commands.ITEMS[code]`).
        values: its `item.n` values (ignored for separators; the stylus switch: (0,) or
            (1,)); positions in the device's `units`, angles in degrees.
        format: "ascii" or "binary".
        units: "cm" or "inches", the device's units (16-bit positions depend on them).
        phase: set the phase bit (the record's first 16-bit item).
    """
    if item.kind == "space":
        return b" "
    if item.kind == "crlf":
        return b"\r\n"
    if values is None or isinstance(values, str | bytes) or len(values) != item.n:
        raise InputError(
            f"{item.quantity}: expected {item.n} value(s) for output-list "
            f"item {item.code}, got {values!r}"
        )
    try:
        return _encode_values(item, values, format, units, phase)
    except InputError:
        raise
    except (TypeError, ValueError):
        raise InputError(
            f"{item.quantity}: expected {item.n} numbers for output-list item "
            f"{item.code}, got {values!r}"
        ) from None


def _encode_values(item: Item, values, format: str, units: str, phase: bool) -> bytes:
    if item.kind == "stylus":
        return b" 1" if int(values[0]) else b" 0"
    if item.kind == "b16":
        out = _encode_b16(values, _full_scale(item, units))
        if phase:
            out[0] |= 0x80
        return bytes(out)
    if item.kind == "extended":
        return b"".join(_ascii_extended(v) for v in values)
    if format == "ascii":
        # clipping before formatting is what `_ascii_fixed` (round, then clip) gives
        limit = _ASCII_MAX[item.decimals]
        return _FIXED_FORMATS[item.decimals, item.n] % tuple(
            min(max(float(v), -limit), limit) for v in values
        )
    return _FLOATS[item.n].pack(*(float(v) for v in values))


def _plausible(item: Item, values) -> bool:
    if any(abs(v) > lim for v, lim in zip(values, item.limit, strict=True)):
        return False
    if item.quantity in _NORMED:
        total = 0.0
        for v in values:
            total = total + v * v
        if abs(total - 1.0) > _UNIT_TOL:
            return False
    return True


def _ascii_fields(chunk: bytes, n: int, width: int, pattern: re.Pattern):
    """The `n` floats of `chunk`'s fields `width` bytes wide, or None if any field
    does not match `pattern` in full."""
    values = []
    for k in range(0, width * n, width):
        field = chunk[k : k + width]
        if pattern.fullmatch(field) is None:
            return None
        values.append(float(field))
    return tuple(values)


def decode_item(item: Item, chunk: bytes, format: str, units: str = "cm", phase: bool = False):
    """The value of one item from its bytes `chunk`: True for separators, a tuple of
    floats (the stylus: an int), or None if the bytes are not a valid item."""
    kind = item.kind
    if kind == "space":
        return True if chunk == b" " else None
    if kind == "crlf":
        return True if chunk == b"\r\n" else None
    if kind == "stylus":
        return {b" 0": 0, b" 1": 1}.get(bytes(chunk))
    if kind == "b16":
        values = _decode_b16(chunk, _full_scale(item, units), phase)
    elif kind == "extended":
        values = _ascii_fields(chunk, item.n, 13, _EXTENDED)
    elif format == "ascii":
        values = _ascii_fields(chunk, item.n, 7, _FIXED[item.decimals])
    else:
        values = _FLOATS[item.n].unpack(chunk)
        if not all(math.isfinite(v) for v in values):
            return None
    if values is None or not _plausible(item, values):
        return None
    return values


# -- encoding -----------------------------------------------------------------------------


class _Orientation:
    """Angles, quaternion and attitude matrix of one pose, each derived on demand from
    whichever was given (rotation first, then quaternion, then angles)."""

    def __init__(self, angles, rotation, quaternion):
        self._angles = None if angles is None else np.asarray(angles, float)
        self._rot = None if rotation is None else np.asarray(rotation, float)
        self._quat = None if quaternion is None else np.asarray(quaternion, float)

    def rotation(self):
        if self._rot is None:
            if self._quat is not None:
                self._rot = quaternion_matrix(self._quat)
            elif self._angles is not None:
                self._rot = attitude_matrix(*self._angles)
        return self._rot

    def get(self, quantity: str):
        if quantity == "angles":
            if self._angles is None and self.rotation() is not None:
                self._angles = attitude_angles(self.rotation())
            return self._angles
        if quantity == "quaternion":
            if self._quat is None and self.rotation() is not None:
                self._quat = matrix_quaternion(self.rotation())
            return self._quat
        rot = self.rotation()
        return None if rot is None else rot["xyz".index(quantity[0])]


def encode_record(
    station: int,
    position=None,
    angles=None,
    *,
    format: str = "ascii",
    items=UNIT_DEFAULT_ITEMS,
    status: str = " ",
    units: str = "cm",
    rotation=None,
    quaternion=None,
    relative=None,
    stylus: int = 0,
) -> bytes:
    """The bytes of one data record, as a FASTRAK sends it.

    Args:
        station: station number, 1..4.
        position: (3,) x, y, z in the device's `units`; needed for items 2, 18, 52.
            ASCII rounds to 0.01 and clips to +-999.99; binary stores float32.
        angles: (3,) azimuth, elevation, roll in degrees.
        format: "ascii" or "binary".
        items: the output list, e.g. (2, 4, 1).
        status: the one-character system error code (space: none).
        units: "cm" or "inches", the device's units (16-bit positions depend on them).
        rotation: (3, 3) attitude matrix (columns: the receiver's axes).
        quaternion: (4,) q0..q3.
        relative: (3,) position change since the station's previous record (item 3).
        stylus: the stylus switch, 0 or 1 (item 16).

    The orientation items (angles, direction cosines, quaternion) take the value given
    for them, else derive it from `rotation`, `quaternion` or `angles` (in that order).
    """
    format = check_format(format)
    units = check_units(units)
    (station,) = check_stations([station])
    (items,) = check_station_items(items, [station], format).values()
    if len(status) != 1 or ord(status) > 127 or ord(status) not in STATUS_CHARS:
        raise InputError(f"status: expected a space or an ASCII letter, got {status!r}")
    return _encode(
        station,
        items,
        format,
        units,
        status,
        position,
        _Orientation(angles, rotation, quaternion),
        relative,
        stylus,
    )


def _encode(
    station: int,
    items: tuple,
    format: str,
    units: str,
    status: str,
    position,
    orientation: _Orientation,
    relative,
    stylus: int,
) -> bytes:
    """`encode_record` on checked arguments (the emulator's path, once per record)."""
    out = bytearray(b"0" + str(station).encode() + status.encode("latin-1"))
    phase = True
    for code in items:
        item = ITEMS[code]
        q = item.quantity
        if q is None:
            values = None
        elif q == "position":
            values = position
        elif q == "relative":
            values = relative
        elif q == "stylus":
            values = (stylus,)
        else:
            values = orientation.get(q)
        out += encode_item(item, values, format, units, phase and item.kind == "b16")
        phase = phase and item.kind != "b16"
    return bytes(out)


# -- streaming parser -------------------------------------------------------------------


class RecordParser:
    """Streaming parser of FASTRAK data records.

    Feed it bytes as they arrive, in chunks of any size; it returns the complete records
    found so far and keeps what may still be the start of one. Line noise, truncated
    records and non-data records are skipped (see the module docstring for exactly what
    is accepted).

    Args:
        format: "ascii" or "binary", as set on the device with ``F`` / ``f``.
        items: the output list set with ``O``, e.g. (2, 4, 1), for every station; or a
            mapping station -> list, one per active station.
        stations: active station numbers; records of other stations are skipped.
        units: "cm" or "inches", the device's units (16-bit positions depend on them).

    Attributes:
        items: the output list per station, ``{station: (item, ...)}``.
        lengths: bytes per record, per station.
        length: bytes per record when every station has the same, else None.
        n_records: records emitted so far.
        skipped: bytes discarded so far that were not part of an emitted record.
        offset: total bytes fed so far.
    """

    def __init__(
        self,
        format: str = "ascii",
        items=UNIT_DEFAULT_ITEMS,
        stations=(1, 2, 3, 4),
        units: str = "cm",
    ):
        self.format = check_format(format)
        self.units = check_units(units)
        self.stations = check_stations(stations)
        self.items = check_station_items(items, self.stations, self.format)
        digits = b"".join(str(s).encode() for s in self.stations)
        status = re.escape(STATUS_CHARS)
        self._header = re.compile(b"0[" + digits + b"][" + status + b"]")
        self._digits = frozenset(digits)
        # per station digit: [(item, offset, size, phase)], record length
        self._layout: dict[int, list[tuple[Item, int, int, bool]]] = {}
        self.lengths: dict[int, int] = {}
        for s in self.stations:
            layout, pos, phase = [], 3, True
            for code in self.items[s]:
                item = ITEMS[code]
                size = item.size(self.format)
                layout.append((item, pos, size, phase and item.kind == "b16"))
                phase = phase and item.kind != "b16"
                pos += size
            self._layout[0x30 + s] = layout
            self.lengths[s] = pos
        lengths = set(self.lengths.values())
        self.length = lengths.pop() if len(lengths) == 1 else None
        self._max_length = max(self.lengths.values())
        self._buf = bytearray()
        self._base = 0
        self._emitted = 0
        self.n_records = 0

    @property
    def offset(self) -> int:
        return self._base + len(self._buf)

    @property
    def skipped(self) -> int:
        return self._base - self._emitted

    def feed(self, data: bytes) -> list[Record]:
        """Add `data` (the next bytes of the stream); return the records it completes."""
        if not isinstance(data, bytes | bytearray | memoryview):
            check_bytes("data", data)
        self._buf += data
        return self._scan(final=False)

    def flush(self) -> list[Record]:
        """End of stream: decide on what is still held back; return the records left."""
        return self._scan(final=True)

    # -- internals -------------------------------------------------------------------

    def _length_at(self, buf: bytearray, start: int) -> int:
        return self.lengths[buf[start + 1] - 0x30]

    def _check(self, buf: bytearray, start: int, final: bool) -> int:
        """Is the window at `start` valid, invalid, or not yet decidable (incomplete)?"""
        available = len(buf) - start
        if available < 2:
            return _INVALID if final else _INCOMPLETE
        for item, off, size, phase in self._layout[buf[start + 1]]:
            if off + size > available:
                return _INVALID if final else _INCOMPLETE
            chunk = bytes(buf[start + off : start + off + size])
            if decode_item(item, chunk, self.format, self.units, phase) is None:
                return _INVALID
        return _VALID

    def _decode(self, buf: bytearray, start: int) -> Record | None:
        length = self._length_at(buf, start)
        raw = bytes(buf[start : start + length])
        found: dict[str, Any] = {}
        for item, off, size, phase in self._layout[raw[1]]:
            value = decode_item(item, raw[off : off + size], self.format, self.units, phase)
            if value is None:
                return None
            if item.quantity is not None and item.quantity not in found:
                found[item.quantity] = value
        return Record(
            station=raw[1] - 0x30,
            status=chr(raw[2]),
            position=found.get("position"),
            angles=found.get("angles"),
            offset=self._base + start,
            raw=raw,
            relative=found.get("relative"),
            quaternion=found.get("quaternion"),
            xdircos=found.get("xdircos"),
            ydircos=found.get("ydircos"),
            zdircos=found.get("zdircos"),
            stylus=found.get("stylus"),
        )

    def _overlap(self, buf: bytearray, start: int, final: bool) -> int:
        """_VALID if a valid window starts inside the one at `start`, _INCOMPLETE if that
        cannot be decided yet, else _INVALID."""
        end = start + self._length_at(buf, start)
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
        out: list[Record] = []
        i = 0
        keep = n
        while True:
            m = self._header.search(buf, i)
            if m is None:
                keep = n if final else max(i, n - 2)
                break
            j = m.start()
            length = self._length_at(buf, j)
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
            self._emitted += length
            i = j + length
        keep = min(keep, n)
        del buf[:keep]
        self._base += keep
        return out


def parse_records(
    data: bytes,
    format: str = "ascii",
    items=UNIT_DEFAULT_ITEMS,
    stations=(1, 2, 3, 4),
    units: str = "cm",
) -> list[Record]:
    """All records in the complete byte stream `data` (see `RecordParser`)."""
    check_bytes("data", data)
    parser = RecordParser(format, items, stations, units)
    return parser.feed(data) + parser.flush()


# -- whole streams as arrays -------------------------------------------------------------

_SIZES = {
    "position": 3,
    "relative": 3,
    "angles": 3,
    "xdircos": 3,
    "ydircos": 3,
    "zdircos": 3,
    "quaternion": 4,
    "stylus": 1,
}


@dataclass(frozen=True)
class RecordArrays:
    """The records of a whole stream as arrays (n records, in stream order).

    Attributes:
        offset: (n,) byte offset of each record's first byte.
        station: (n,) station numbers.
        status: (n,) one-character error codes.
        lengths: (n,) bytes of each record.
        values: per quantity that some station's list holds ("position", "angles",
            "quaternion", ...; see `Record`), an (n, k) float array, NaN for records
            whose station's list lacks it (the stylus: (n, 1)).
    """

    offset: np.ndarray
    station: np.ndarray
    status: np.ndarray
    lengths: np.ndarray
    values: dict

    @property
    def position(self) -> np.ndarray | None:
        """(n, 3) positions in device units, or None when no list has one."""
        return self.values.get("position")

    @property
    def angles(self) -> np.ndarray | None:
        """(n, 3) azimuth, elevation, roll in degrees, or None."""
        return self.values.get("angles")

    @classmethod
    def from_records(cls, records: list[Record], quantities) -> RecordArrays:
        values = {}
        for q in quantities:
            col = np.full((len(records), _SIZES[q]), np.nan)
            for i, r in enumerate(records):
                v = getattr(r, q)
                if v is not None:
                    col[i] = v
            values[q] = col
        return cls(
            offset=np.array([r.offset for r in records], np.int64),
            station=np.array([r.station for r in records], np.int64),
            status=np.array([r.status for r in records], "<U1"),
            lengths=np.array([len(r.raw) for r in records], np.int64),
            values=values,
        )


def _quantities(parser: RecordParser) -> list[str]:
    held = {ITEMS[i].quantity for items in parser.items.values() for i in items}
    return [q for q in QUANTITIES if q in held]


def _digits(chars: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    digit = (chars >= 48) & (chars <= 57)
    return digit, np.where(digit, chars.astype(np.int32) - 48, 0)


def _ascii_fields2(chars: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which 7-byte fields `chars` `(..., 7)` are well-formed ``Sxxx.xx`` numbers (`' *[-+]?
    [0-9]{1,3}\\.[0-9]{2}'`), and their values (where well formed, else garbage)."""
    digit, n = _digits(chars)
    space = chars == 32
    sign = (chars == 43) | (chars == 45)
    d, s, g = (lambda i: digit[..., i]), (lambda i: space[..., i]), (lambda i: sign[..., i])
    # the four bytes before the point: spaces, an optional sign, then 1-3 digits
    head = d(3) & (
        (g(0) | s(0)) & d(1) & d(2) | s(0) & (g(1) | s(1)) & d(2) | s(0) & s(1) & (g(2) | s(2))
    )
    ok = head & (chars[..., 4] == 46) & d(5) & d(6)
    # the digits as an integer count of hundredths: n / 100 is the double nearest the
    # decimal, which is what float() of the field gives
    value = (
        n[..., 1] * 10_000 + n[..., 2] * 1_000 + n[..., 3] * 100 + n[..., 5] * 10 + n[..., 6]
    ) / 100.0
    return ok, np.where(np.any(chars == 45, axis=-1), -value, value)


def _ascii_fields4(chars: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The same for ``Sx.xxxx`` fields (`'[-+ ][0-9]\\.[0-9]{4}'`)."""
    digit, n = _digits(chars)
    ok = (
        ((chars[..., 0] == 32) | (chars[..., 0] == 43) | (chars[..., 0] == 45))
        & digit[..., 1]
        & (chars[..., 2] == 46)
        & np.all(digit[..., 3:7], axis=-1)
    )
    value = (
        n[..., 1] * 10_000 + n[..., 3] * 1_000 + n[..., 4] * 100 + n[..., 5] * 10 + n[..., 6]
    ) / 10_000.0
    return ok, np.where(chars[..., 0] == 45, -value, value)


def _plausible_rows(item: Item, values: np.ndarray) -> np.ndarray:
    """`_plausible` for every row of `values` (m, item.n) at once, the same arithmetic."""
    ok = np.all(np.abs(values) <= np.array(item.limit), axis=1)
    if item.quantity in _NORMED:
        total = np.zeros(values.shape[0])
        for k in range(item.n):
            total = total + values[:, k] * values[:, k]
        ok &= np.abs(total - 1.0) <= _UNIT_TOL
    return ok


def _header_starts(buf: np.ndarray) -> np.ndarray:
    """The offsets in the bytes `buf` of every ``0`` that two bytes later has a status
    character: where a record's header may start."""
    status_ok = np.zeros(256, bool)
    status_ok[list(STATUS_CHARS)] = True
    k = np.arange(max(buf.shape[0] - 2, 0))
    return np.flatnonzero((buf[k] == 48) & status_ok[buf[k + 2]])


def _fixed_bytes(item: Item) -> list[tuple[int, int]]:
    """`(offset, byte)` of the bytes every ASCII encoding of `item` holds: its space, its
    CR LF, or the decimal point of each fixed-point field."""
    if item.kind == "space":
        return [(0, 32)]
    if item.kind == "crlf":
        return [(0, 13), (1, 10)]
    point = 4 if item.decimals == 2 else 2
    return [(point + 7 * j, 46) for j in range(item.n)]


def _window_values(windows: np.ndarray, layout) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Which of the `(W, length)` record windows are valid records of `layout`, and the
    values of each quantity in every window."""
    ok = np.ones(windows.shape[0], bool)
    values: dict[str, np.ndarray] = {}
    for item, off, size, _ in layout:
        if item.kind == "space":
            ok &= windows[:, off] == 32
        elif item.kind == "crlf":
            ok &= (windows[:, off] == 13) & (windows[:, off + 1] == 10)
        else:
            fields = windows[:, off : off + size].reshape(-1, item.n, 7)
            good, v = (_ascii_fields2 if item.decimals == 2 else _ascii_fields4)(fields)
            ok &= np.all(good, axis=1) & _plausible_rows(item, v)
            assert item.quantity is not None  # a data item, not a separator
            values.setdefault(item.quantity, v)
    return ok, values


def _station_windows(
    buf: np.ndarray, heads: np.ndarray, digit: int, layout, length: int
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The starts of the valid windows of one station (`digit` its ASCII digit, `layout`
    its items, `length` its record's bytes) among the header starts `heads`, and their
    values by quantity."""
    starts = heads[buf[heads + 1] == digit]
    starts = starts[starts + length <= buf.shape[0]]
    # the fixed bytes first (decimal points, CR LF), then whole windows of what is left
    for item, off, _, _ in layout:
        for at, byte in _fixed_bytes(item):
            starts = starts[buf[starts + off + at] == byte]
    windows = buf[starts[:, None] + np.arange(length)]
    ok, values = _window_values(windows, layout)
    return starts[ok], {q: v[ok] for q, v in values.items()}


def _ascii_arrays(parser: RecordParser, data: bytes) -> RecordArrays | None:
    """The records of the complete ASCII stream `data` without a Python loop per record,
    or None where they are not simply its valid windows (or a list holds other than
    spaces, CR LF and fixed-point items).

    Every valid window starts with a header. Where no two valid windows overlap, the
    streaming parser emits every one of them and nothing else (module docstring), so
    the records are the valid windows, found here for all headers at once."""
    kinds = {item.kind for layout in parser._layout.values() for item, *_ in layout}
    if not kinds <= {"space", "crlf", "fixed"}:
        return None
    buf = np.frombuffer(data, np.uint8)
    heads = _header_starts(buf)
    quantities = _quantities(parser)
    parts = []
    for digit, layout in parser._layout.items():
        length = parser.lengths[digit - 48]
        starts, values = _station_windows(buf, heads, digit, layout, length)
        parts.append((starts, digit - 48, length, values))
    starts = np.concatenate([p[0] for p in parts])
    order = np.argsort(starts, kind="stable")
    station = np.concatenate([np.full(p[0].shape, p[1], np.int64) for p in parts])[order]
    lengths = np.concatenate([np.full(p[0].shape, p[2], np.int64) for p in parts])[order]
    starts = starts[order]
    if np.any(starts[1:] < starts[:-1] + lengths[:-1]):
        return None  # overlapping valid windows: the streaming parser decides
    out = {}
    for q in quantities:
        col = np.concatenate(
            [p[3][q] if q in p[3] else np.full((p[0].shape[0], _SIZES[q]), np.nan) for p in parts]
        )
        out[q] = col[order]
    return RecordArrays(
        offset=starts,
        station=station,
        status=buf[starts + 2].view("S1").astype("<U1"),
        lengths=lengths,
        values=out,
    )


def record_arrays(
    data: bytes,
    format: str = "ascii",
    items=UNIT_DEFAULT_ITEMS,
    stations=(1, 2, 3, 4),
    units: str = "cm",
) -> RecordArrays:
    """The records of the complete byte stream `data`, as arrays: exactly the records of
    `parse_records`, found without a Python loop per record for ASCII streams of
    fixed-point items."""
    check_bytes("data", data)
    parser = RecordParser(format, items, stations, units)
    if parser.format == "ascii":
        found = _ascii_arrays(parser, bytes(data))
        if found is not None:
            return found
    return RecordArrays.from_records(parser.feed(data) + parser.flush(), _quantities(parser))


def encode_frames(
    stations, positions, angles, items=UNIT_DEFAULT_ITEMS, *, rotations=None
) -> list[bytes]:
    """ASCII records of whole frames at once: per frame, one record per station in the
    order given, byte for byte what `encode_record` gives (status ``' '``).

    Args:
        stations: (S,) station numbers.
        positions: (T, S, 3) in the device's units (needed for item 2 or 3).
        angles: (T, S, 3) degrees (needed for item 4; orientation items come from
            `rotations` when given, else from `angles`).
        items: the output list: spaces, CR LF and fixed-point items (0-7, 11).
        rotations: (T, S, 3, 3) attitude matrices, or None.

    Returns:
        T bytes objects, one per frame.
    """
    stations = check_stations(stations)
    items = check_station_items(items, stations, "ascii")[stations[0]]
    arrays = _frame_arrays(stations, positions, angles, rotations)
    cache: dict[str, dict] = {}  # the orientation quantities, computed once if needed
    parts, values = [], []
    for i, s in enumerate(stations):
        parts.append(b"0" + str(s).encode() + b" ")
        for code in items:
            item = ITEMS[code]
            if item.kind in ("space", "crlf"):
                parts.append(b" " if item.kind == "space" else b"\r\n")
                continue
            if item.kind != "fixed":
                raise InputError(
                    f"items: encode_frames writes fixed-point ASCII items "
                    f"(0-7, 11), got item {code}"
                )
            source = _item_source(item, code, arrays, cache)
            fmt = b"%7.2f" if item.decimals == 2 else b"%7.4f"
            parts.append(fmt * item.n)
            values.append(
                np.clip(
                    np.asarray(source, float)[:, i, :],
                    -_ASCII_MAX[item.decimals],
                    _ASCII_MAX[item.decimals],
                )
            )
    table = np.concatenate(values, axis=1)
    fmt = b"".join(parts)
    return [fmt % tuple(row) for row in table.tolist()]


def _frame_arrays(stations: tuple[int, ...], positions, angles, rotations) -> dict:
    """The given ones of `positions` `(T, S, 3)`, `angles` `(T, S, 3)`, `rotations`
    `(T, S, 3, 3)` as float arrays by name, checked: `S` the stations, one `T`."""
    arrays = {}
    for name, value, tail in (
        ("positions", positions, (3,)),
        ("angles", angles, (3,)),
        ("rotations", rotations, (3, 3)),
    ):
        if value is None:
            continue
        arr = real_array(name, value, f"(T, S, {', '.join(map(str, tail))})", allow_nan=True)
        if arr.shape[1:] != (len(stations), *tail):
            raise InputError(
                f"{name}: expected shape (T, {len(stations)}, "
                f"{', '.join(map(str, tail))}) for stations {list(stations)}, got "
                f"{arr.shape}"
            )
        arrays[name] = arr
    shapes = {a.shape[0] for a in arrays.values()}
    if len(shapes) > 1:
        raise InputError(
            f"positions, angles, rotations: expected one number of frames T, got "
            f"{ {k: a.shape for k, a in arrays.items()} }"
        )
    return arrays


def _item_source(item: Item, code: int, arrays: dict, cache: dict[str, dict]):
    """The `(T, S, n)` values of a fixed-point item's quantity: the positions, the
    angles (without rotations), or the orientation from the rotations or angles
    (`_frame_orientation`, kept in `cache`)."""
    q = item.quantity
    rotations = arrays.get("rotations")
    if q in ("position", "relative"):
        source = arrays.get("positions")
    elif q == "angles" and rotations is None:
        source = arrays.get("angles")
    else:
        if "orient" not in cache:
            cache["orient"] = _frame_orientation(arrays.get("angles"), rotations)
        source = cache["orient"][q]
    if source is None:
        raise InputError(f"{q}: expected (T, S, {item.n}) values for output-list item {code}")
    return source


def _frame_orientation(angles, rotations) -> dict:
    if rotations is None:
        if angles is None:
            return {q: None for q in _NORMED + ("angles",)}
        a = np.asarray(angles, float)
        rotations = attitude_matrix(a[..., 0], a[..., 1], a[..., 2])
    rot = np.asarray(rotations, float)
    return {
        "angles": attitude_angles(rot),
        "quaternion": matrix_quaternion(rot),
        "xdircos": rot[..., 0, :],
        "ydircos": rot[..., 1, :],
        "zdircos": rot[..., 2, :],
    }
