"""The subset of the Polhemus FASTRAK serial protocol that the driver and the emulator use.

Host to device (single bytes unless noted; ``<>`` is a carriage return ``\\r``):

========================  ==========================================================
``c`` / ``C``             continuous output off / on
``P``                     one data record per active station, now
``F`` / ``f``             ASCII / binary (IEEE 754 single, little-endian) output
``U`` / ``u``             inches / centimetres
``O{s},{i1},{i2},...<>``  output list of station ``s`` (items below); ``O{s}<>`` reads it
``l{s},{0|1}<>``          station ``s`` off / on; ``l{s}<>`` reads the four stations' state
``S``                     system status record
``^Y`` (0x19)             re-initialise (factory defaults)
========================  ==========================================================

Device to host. A *data record* is a 3-byte header, record type ``'0'``, the station
number ``'1'``..``'4'`` and the system error code (a space when there is none), followed
by the output-list items in order:

=====  ==========================  ===============  =============
item   meaning                     ASCII            binary
=====  ==========================  ===============  =============
0      space                       1 byte ``' '``   the same
1      carriage return, line feed  2 bytes          the same
2      x, y, z position            3 x ``Sxxx.xx``  3 x float32
4      azimuth, elevation, roll    3 x ``Sxxx.xx``  3 x float32
=====  ==========================  ===============  =============

``Sxxx.xx`` is 7 characters, right-aligned: a sign (``-``, ``+`` or space), up to three
digits, a point, two digits. The default output list ``2,4,1`` gives 47-byte ASCII and
29-byte binary records. Other records (status ``2{s}S...``, station state ``2{s}l...``,
output list ``2{s}O...``, command errors ``2 E*ERROR*...``) start with ``'2'`` and end
with CR LF; a data-record parser skips them as it skips line noise.
"""

from __future__ import annotations

from .._errors import InputError

ITEM_SPACE = 0
ITEM_CRLF = 1
ITEM_POSITION = 2
ITEM_ANGLES = 4
SUPPORTED_ITEMS = (ITEM_SPACE, ITEM_CRLF, ITEM_POSITION, ITEM_ANGLES)
DEFAULT_ITEMS = (ITEM_POSITION, ITEM_ANGLES, ITEM_CRLF)
ALL_STATIONS = (1, 2, 3, 4)

FORMATS = ("ascii", "binary")
UNITS = ("cm", "inches")
CM_PER_INCH = 2.54

CONTINUOUS_ON = b"C"
CONTINUOUS_OFF = b"c"
SINGLE_RECORD = b"P"
ASCII_FORMAT = b"F"
BINARY_FORMAT = b"f"
INCHES = b"U"
CENTIMETRES = b"u"
STATUS = b"S"
REINIT = b"\x19"

#: Bytes a data record's error-code byte may hold: a space (no error) or an ASCII letter.
STATUS_CHARS = b" ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz"


def item_size(item: int, format: str) -> int:
    """Bytes that output-list `item` takes in a record of `format` ("ascii" | "binary")."""
    if item == ITEM_SPACE:
        return 1
    if item == ITEM_CRLF:
        return 2
    return 21 if format == "ascii" else 12


def record_length(format: str = "ascii", items=DEFAULT_ITEMS) -> int:
    """Bytes in one data record: the 3-byte header plus the items of the output list."""
    format = check_format(format)
    return 3 + sum(item_size(i, format) for i in check_items(items))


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


def check_items(items) -> tuple[int, ...]:
    """The output list as a tuple of ints, checked.

    Items must come from 0 (space), 1 (CR LF), 2 (position) and 4 (angles); 2 and 4 may
    appear at most once each and at least one of them must be present.
    """
    try:
        out = tuple(int(i) for i in items)
    except (TypeError, ValueError):
        raise InputError(f"items: expected a sequence of output-list items, got {items!r}") \
            from None
    bad = [i for i in out if i not in SUPPORTED_ITEMS]
    if bad:
        raise InputError(
            f"items: unsupported output-list item(s) {bad}; expected items from "
            f"{list(SUPPORTED_ITEMS)} (0 space, 1 CR LF, 2 position, 4 angles)"
        )
    if out.count(ITEM_POSITION) > 1 or out.count(ITEM_ANGLES) > 1:
        raise InputError(f"items: position (2) and angles (4) may appear once each, got {out}")
    if ITEM_POSITION not in out and ITEM_ANGLES not in out:
        raise InputError(f"items: expected position (2) and/or angles (4) in the list, got {out}")
    return out


def check_stations(stations) -> tuple[int, ...]:
    """Station numbers as a sorted tuple of distinct ints in 1..4, at least one."""
    if isinstance(stations, str):
        stations = parse_int_list(stations, "stations")
    try:
        out = tuple(sorted({int(s) for s in stations}))
    except (TypeError, ValueError):
        raise InputError(f"stations: expected station numbers 1..4, got {stations!r}") from None
    if not out or any(s not in ALL_STATIONS for s in out):
        raise InputError(
            f"stations: expected one or more station numbers in 1..4, got {stations!r}"
        )
    return out


def parse_int_list(text: str, name: str) -> list[int]:
    """Comma-separated integers, e.g. ``"1,2,3,4"``; `InputError` naming `name` otherwise."""
    try:
        return [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise InputError(f"{name}: expected comma-separated integers like 1,2,3,4, got {text!r}") \
            from None


def output_list_command(station: int, items=DEFAULT_ITEMS) -> bytes:
    """``O{station},{items}\\r``: set the output list of `station`."""
    listing = ",".join(str(i) for i in check_items(items))
    return f"O{station},{listing}\r".encode()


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
