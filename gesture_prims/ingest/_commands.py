"""The Polhemus FASTRAK serial protocol: the output-list item table and the commands.

One table, `ITEMS`, describes every output-list item the driver, the parser, the encoder
and the emulator know; nothing else in the package lists item sizes or formats.

Host to device (single bytes unless noted; ``<>`` is a carriage return ``\\r``):

==============================  ======================================================
``c`` / ``C``                   continuous output off / on
``P``                           one data record per active station, now
``F`` / ``f``                   ASCII / binary (IEEE 754 single, little-endian) output
``U`` / ``u``                   inches / centimetres
``S``                           system status record (55 bytes, ``2`` ... CR LF)
``^Y`` (0x19)                   re-initialise (power-up settings)
``O{s},{i1},{i2},...<>``        output list of station ``s`` (items below); ``O{s}<>``
                                reads it back as ``2{s}O`` and two characters per item
``l{s},{0|1}<>``                station ``s`` off / on; ``l{s}<>`` reads the four states
``H{s},{x},{y},{z}<>``          hemisphere of operation (0,0,0: hemisphere tracking)
``A{s},{O},{X},{Y}<>``          alignment frame from three points (9 numbers,
                                incremental); ``R{s}<>`` resets it
``B{s}<>`` / ``b{s}<>``         boresight / unboresight; ``G{s},{az},{el},{rl}<>`` sets
                                the boresight reference angles
``x{F},{FLOW},{FHIGH},{FACT}<>``  position filter (``v``: attitude filter); ``x<>`` reads
``e{s},{f}<>``                  stylus button function (0 mouse, 1 point/track)
``I{s},{d}<>``                  increment: output only after moving ``d`` (0: always)
``N{s},{x},{y},{z}<>``          tip offsets in the receiver's frame
==============================  ======================================================

Device to host. A *data record* is a 3-byte header, record type ``'0'``, the station
number ``'1'``..``'4'`` and the system error code (a space when there is none), then the
items of the station's output list in order:

=====  ====================  ==========================  ===================  ========
item   meaning               ASCII (``F``)               binary (``f``)       values
=====  ====================  ==========================  ===================  ========
0, 50  space                 ``' '``                     the same             -
1, 51  CR LF                 ``'\\r\\n'``                  the same             -
2      position x, y, z      3 x ``Sxxx.xx``             3 x float32          device
3      relative position     3 x ``Sxxx.xx``             3 x float32          units
4      azimuth, elev., roll  3 x ``Sxxx.xx``             3 x float32          degrees
5-7    x / y / z direction   3 x ``Sx.xxxx``             3 x float32          -
       cosines of the
       receiver's x, y, z
       axes (rows of R)
11     quaternion q0..q3     4 x ``Sx.xxxx``             4 x float32          -
16     stylus switch         ``' 0'`` / ``' 1'``         the same             0 / 1
18     position, 16-bit      3 x 2 bytes                 the same             +-300 cm
19     angles, 16-bit        3 x 2 bytes                 the same             +-180 deg
20     quaternion, 16-bit    4 x 2 bytes                 the same             +-1
52-57  extended 2-7          ``Sx.xxxxxESxx`` + blank    the same (text)      as 2-7
61     extended 11           4 x 13 characters           the same (text)      as 11
=====  ====================  ==========================  ===================  ========

``Sxxx.xx`` is 7 characters, right-aligned: a sign (``-``, ``+`` or space), up to three
digits, a point, two digits; ``Sx.xxxx`` is a sign, a digit, a point and four digits.
A 16-bit value is a 14-bit two's-complement number ``n`` sent as two 7-bit bytes, low
then high (``n = (lo & 0x7F) << 2 | (hi & 0x7F) << 9`` read as a signed 16-bit word,
value ``n / 32768`` of full scale); the first byte of a record's first 16-bit item has
bit 7 set (the phase bit), every other 16-bit byte has it clear. A valid output list
has 1 to 32 items from the table, totalling at most 254 bytes in the format in use;
an item may repeat (a record then holds it twice; decoders use the first).

The default list ``2,4,1`` gives 47-byte ASCII and 29-byte binary records; the driver's
default ``2,11,1`` (position and quaternion) 54 and 33. Other records (status
``2{s}S...``, station state ``2{s}l...``, output list ``2{s}O...``, command errors
``2 E*ERROR*...``) start with ``'2'`` and end with CR LF; a data-record parser skips
them as it skips line noise.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .._errors import InputError

ALL_STATIONS = (1, 2, 3, 4)
FORMATS = ("ascii", "binary")
UNITS = ("cm", "inches")
CM_PER_INCH = 2.54

#: Bytes a data record's error-code byte may hold: a space (no error) or an ASCII letter.
STATUS_CHARS = b" ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz"

MAX_ITEMS = 32
MAX_RECORD_DATA = 254

CONTINUOUS_ON = b"C"
CONTINUOUS_OFF = b"c"
SINGLE_RECORD = b"P"
ASCII_FORMAT = b"F"
BINARY_FORMAT = b"f"
INCHES = b"U"
CENTIMETRES = b"u"
STATUS = b"S"
REINIT = b"\x19"

#: Commands that end with a carriage return (all others are one byte).
CR_COMMANDS = b"OlXHARBbGeIxvNrQVyo"


@dataclass(frozen=True, slots=True)
class Item:
    """One output-list item.

    Attributes:
        code: the item number in the ``O`` command.
        quantity: what it carries: "position", "relative", "angles", "xdircos",
            "ydircos", "zdircos", "quaternion", "stylus", or None (space, CR LF).
        n: number of values (3 or 4; 1 for the stylus; 0 for separators).
        kind: "space", "crlf", "fixed" (ASCII fixed point, binary float32), "extended"
            (13-character scientific text in both formats), "b16" (16-bit in both
            formats), "stylus" (``' 0'`` / ``' 1'``).
        decimals: decimals of a "fixed" ASCII field (2 or 4).
        limit: largest plausible magnitude per value (device units for positions).
        full_scale: the value of the 16-bit full scale ("b16" only; positions in cm).
    """

    code: int
    quantity: str | None
    n: int
    kind: str
    decimals: int = 0
    limit: tuple[float, ...] = ()
    full_scale: float = 0.0

    def size(self, format: str) -> int:
        """Bytes this item takes in a record of `format` ("ascii" | "binary")."""
        if self.kind == "space":
            return 1
        if self.kind in ("crlf", "stylus"):
            return 2
        if self.kind == "b16":
            return 2 * self.n
        if self.kind == "extended":
            return 13 * self.n
        return (7 if format == "ascii" else 4) * self.n


_POS = (1000.0,) * 3
_ANG = (180.01, 90.01, 180.01)
_UNIT3 = (1.0001,) * 3
_UNIT4 = (1.0001,) * 4


def _table() -> dict[int, Item]:
    items = [
        Item(0, None, 0, "space"),
        Item(1, None, 0, "crlf"),
        Item(2, "position", 3, "fixed", 2, _POS),
        Item(3, "relative", 3, "fixed", 2, _POS),
        Item(4, "angles", 3, "fixed", 2, _ANG),
        Item(5, "xdircos", 3, "fixed", 4, _UNIT3),
        Item(6, "ydircos", 3, "fixed", 4, _UNIT3),
        Item(7, "zdircos", 3, "fixed", 4, _UNIT3),
        Item(11, "quaternion", 4, "fixed", 4, _UNIT4),
        Item(16, "stylus", 1, "stylus"),
        Item(18, "position", 3, "b16", 0, _POS, 300.0),
        Item(19, "angles", 3, "b16", 0, _ANG, 180.0),
        Item(20, "quaternion", 4, "b16", 0, _UNIT4, 1.0),
        Item(50, None, 0, "space"),
        Item(51, None, 0, "crlf"),
        Item(52, "position", 3, "extended", 0, _POS),
        Item(53, "relative", 3, "extended", 0, _POS),
        Item(54, "angles", 3, "extended", 0, _ANG),
        Item(55, "xdircos", 3, "extended", 0, _UNIT3),
        Item(56, "ydircos", 3, "extended", 0, _UNIT3),
        Item(57, "zdircos", 3, "extended", 0, _UNIT3),
        Item(61, "quaternion", 4, "extended", 0, _UNIT4),
    ]
    return {item.code: item for item in items}


#: Every output-list item the package speaks, by item number.
ITEMS: dict[int, Item] = _table()
QUANTITIES = (
    "position",
    "relative",
    "angles",
    "xdircos",
    "ydircos",
    "zdircos",
    "quaternion",
    "stylus",
)

ITEM_SPACE, ITEM_CRLF, ITEM_POSITION, ITEM_ANGLES, ITEM_QUATERNION = 0, 1, 2, 4, 11
SUPPORTED_ITEMS = tuple(ITEMS)
#: The unit's power-up list (and that of recordings made before quaternions).
UNIT_DEFAULT_ITEMS = (ITEM_POSITION, ITEM_ANGLES, ITEM_CRLF)
#: The driver's default: position and quaternion (no gimbal lock), CR LF.
DEFAULT_ITEMS = (ITEM_POSITION, ITEM_QUATERNION, ITEM_CRLF)


def item_size(item: int, format: str) -> int:
    """Bytes that output-list `item` takes in a record of `format` ("ascii" | "binary")."""
    return ITEMS[item].size(check_format(format))


def record_length(format: str = "ascii", items=UNIT_DEFAULT_ITEMS) -> int:
    """Bytes in one data record of `format` and output list `items` (default the unit's
    power-up list 2, 4, 1): the 3-byte header plus the items."""
    format = check_format(format)
    return 3 + sum(ITEMS[i].size(format) for i in check_items(items, format))


def check_format(format: str) -> str:
    """`format` if it is "ascii" or "binary"; `InputError` otherwise."""
    if format not in FORMATS:
        raise InputError(f"format: expected 'ascii' or 'binary', got {format!r}")
    return format


def check_units(units: str) -> str:
    """`units` if it is "cm" or "inches"; `InputError` otherwise."""
    if units not in UNITS:
        raise InputError(f"units: expected 'cm' or 'inches', got {units!r}")
    return units


def list_error(items, format: str | None = None) -> str | None:
    """Why `items` is not an output list the unit accepts, or None if it is one.

    Args:
        items: the output list, item numbers.
        format: "ascii" or "binary", the format whose record size must fit in 254 bytes
            (None: the smaller of the two).
    """
    if format is not None:
        check_format(format)
    try:
        if any(isinstance(i, bool | np.bool_) for i in items):
            raise TypeError("bool")
        out = tuple(int(i) for i in items)
    except (TypeError, ValueError):
        return f"expected a sequence of output-list item numbers, got {items!r}"
    if not out:
        return "expected at least one output-list item, got none"
    if len(out) > MAX_ITEMS:
        return f"expected at most {MAX_ITEMS} items, got {len(out)}"
    bad = [i for i in out if i not in ITEMS]
    if bad:
        return f"unsupported output-list item(s) {bad}; expected items from {list(SUPPORTED_ITEMS)}"
    formats = (format,) if format is not None else FORMATS
    size = min(sum(ITEMS[i].size(f) for i in out) for f in formats)
    if size > MAX_RECORD_DATA:
        return f"expected at most {MAX_RECORD_DATA} bytes of items, got {size}"
    return None


def check_items(items, format: str | None = None) -> tuple[int, ...]:
    """The output list as a tuple of ints, checked (`list_error`); `InputError` naming
    what is wrong otherwise."""
    error = list_error(items, format)
    if error is not None:
        raise InputError(f"items: {error}")
    return tuple(int(i) for i in items)


def check_station_items(items, stations, format: str | None = None) -> dict[int, tuple]:
    """Output lists per station: `items` is one list for every station in `stations`,
    or a mapping station -> list (every station in `stations` needs one)."""
    stations = check_stations(stations)
    if isinstance(items, Mapping):
        try:
            table = {int(s): v for s, v in items.items()}
        except (TypeError, ValueError):
            raise InputError(f"items: expected station numbers as keys, got {items!r}") from None
        missing = [s for s in stations if s not in table]
        if missing:
            raise InputError(f"items: no output list for station(s) {missing}")
        return {s: check_items(table[s], format) for s in stations}
    checked = check_items(items, format)
    return {s: checked for s in stations}


def check_stations(stations) -> tuple[int, ...]:
    """Station numbers as a sorted tuple of distinct ints in 1..4, at least one; a
    station given twice is an `InputError` (a typing mistake, not a request)."""
    if isinstance(stations, str):
        stations = parse_int_list(stations, "stations")
    try:
        given = list(stations)
        if any(isinstance(s, bool | np.bool_) for s in given):
            raise TypeError("bool")
        numbers = [int(s) for s in given]
    except (TypeError, ValueError):
        raise InputError(f"stations: expected station numbers 1..4, got {stations!r}") from None
    out = tuple(sorted(set(numbers)))
    if not out or any(s not in ALL_STATIONS for s in out):
        raise InputError(
            f"stations: expected one or more station numbers in 1..4, got {stations!r}"
        )
    if len(out) < len(numbers):
        twice = [s for s in out if numbers.count(s) > 1]
        which = (
            f"station {twice[0]}" if len(twice) == 1 else f"stations {', '.join(map(str, twice))}"
        )
        raise InputError(
            f"stations: expected distinct station numbers in 1..4, got "
            f"{stations!r} ({which} more than once)"
        )
    return out


def parse_int_list(text: str, name: str) -> list[int]:
    """Comma-separated integers, e.g. ``"1,2,3,4"``; `InputError` naming `name` otherwise."""
    try:
        return [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise InputError(
            f"{name}: expected comma-separated integers like 1,2,3,4, got {text!r}"
        ) from None


def output_list_command(station: int, items) -> bytes:
    """``O{station},{items}\\r``: set the output list of `station`; ``O{station}\\r``
    (read it back) when `items` is None."""
    if items is None:
        return f"O{station}\r".encode()
    listing = ",".join(str(i) for i in check_items(items))
    return f"O{station},{listing}\r".encode()


def output_list_record(station: int, items) -> bytes:
    """The unit's answer to ``O{station}\\r``: ``2{station}O``, each item right-aligned in
    two characters, CR LF."""
    return f"2{station}O{''.join(f'{i:2d}' for i in items)}\r\n".encode()


def hemisphere_command(station: int, vector) -> bytes:
    """``H{station},{x},{y},{z}\\r``: the hemisphere of operation (0,0,0: tracking)."""
    x, y, z = (float(v) for v in vector)
    return f"H{station},{x:g},{y:g},{z:g}\r".encode()


def station_command(station: int, on: bool | None) -> bytes:
    """``l{station},{1|0}\\r`` (turn `station` on or off), or ``l{station}\\r`` when `on` is
    None (ask for the four stations' state)."""
    if on is None:
        return f"l{station}\r".encode()
    return f"l{station},{1 if on else 0}\r".encode()


def status_flags(text: str) -> dict:
    """Decode the system flags of a status record (``2{s}S{fff}...``).

    Returns ``{"binary", "cm", "compensation", "continuous"}`` booleans, or ``{}`` when the
    text is not a status record.
    """
    if not isinstance(text, str):
        raise InputError(f"text: expected a str (a status record), got {type(text).__name__}")
    if len(text) < 6 or text[0] != "2" or text[2] != "S":
        return {}
    try:
        flags = int(text[3:6], 16)
    except ValueError:
        return {}
    return {
        "binary": bool(flags & 1),
        "cm": bool(flags & 2),
        "compensation": bool(flags & 4),
        "continuous": bool(flags & 8),
    }
