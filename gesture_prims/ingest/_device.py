"""A FASTRAK session over pyserial: configure the unit, stream records, watch for silence.

The watchdog follows the long-standing practice for this unit: while continuous output
is on, a silence of `watchdog` seconds (default 2) means the link is bad, so the session
stops continuous output (``c``), collects whatever is still in flight (kept and handed
to the caller like any other bytes, so nothing the unit sent is lost), re-checks the
unit with ``S``, escalates to a reinitialisation (Ctrl-Y, which takes seconds) when the
unit does not answer, sends the configuration again (format, units, stations, output
lists) and resumes (``C``). It repeats every `watchdog` seconds and gives up with
`DeviceLost` after `give_up` seconds without a byte. A failing read or write (the port
vanished: a USB adapter unplugged, a pty closed) raises `DeviceLost` at once.
"""

from __future__ import annotations

import math
import re
import time

import serial

from .._checks import check_int, check_number
from .._errors import InputError
from ._commands import (
    ALL_STATIONS,
    ASCII_FORMAT,
    BINARY_FORMAT,
    CENTIMETRES,
    CONTINUOUS_OFF,
    CONTINUOUS_ON,
    DEFAULT_ITEMS,
    INCHES,
    REINIT,
    SINGLE_RECORD,
    STATUS,
    check_format,
    check_station_items,
    check_stations,
    check_units,
    hemisphere_command,
    output_list_command,
    station_command,
)
from ._parser import Record, RecordParser

_STATUS_RECORD = re.compile(rb"2[1-4]S[0-9A-Fa-f]{3}[^\r\n]{0,80}\r\n")
_STATION_RECORD = re.compile(rb"2[1-4]l([01]{4})\r\n")


REINIT_SECONDS = 2.0  # the unit needs seconds to reinitialise after Ctrl-Y


class DeviceLost(ConnectionError):
    """The tracker stopped answering or its port went away."""


class Fastrak:
    """One session with a FASTRAK on a serial port.

    Args:
        port: serial device path (e.g. /dev/ttyUSB0, or `FastrakEmulator.port`).
        baud: baud rate; it must match the unit's switches (115200 is typical).
        stations: stations to stream, subset of 1..4; the others are switched off.
        format: "ascii" or "binary" record format.
        units: "cm" or "inches".
        items: output list for every streamed station, default (2, 11, 1): position,
            quaternion, CR LF; or a mapping station -> list. Any list the unit accepts
            (`_commands.ITEMS`); `configure` reads each back and refuses a unit that
            did not take it.
        hemisphere: (3,) the hemisphere of operation sent to every streamed station
            (``H``; (0, 0, 0) turns hemisphere tracking on), or None to leave the
            unit's own.
        timeout: seconds one read waits for the first byte.
        watchdog: seconds of silence in continuous mode before the recovery (stop,
            status check, Ctrl-Y if mute, reconfigure, resume); about 2 s by practice.
        give_up: seconds of silence after which reads raise `DeviceLost`.

    Use as a context manager, or call `open` and `close`. Attributes after use:
    ``status_record`` (the unit's answer to ``S``), ``watchdog_fires`` (times the watchdog
    acted), ``parser`` (the `RecordParser` fed by `read_records`).
    """

    def __init__(
        self,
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
        if not isinstance(port, str) or not port:
            raise InputError(f"port: expected a serial device path, got {port!r}")
        baud = check_int("baud", baud, lo=1)
        for name, value in (("timeout", timeout), ("watchdog", watchdog), ("give_up", give_up)):
            check_number(name, value, lo=0.0, lo_open=True)
        if give_up <= watchdog:
            raise InputError(
                f"give_up: expected more seconds than watchdog ({watchdog}), got {give_up}"
            )
        self.port = port
        self.baud = baud
        self.stations = check_stations(stations)
        self.format = check_format(format)
        self.units = check_units(units)
        self.items = check_station_items(items, self.stations, self.format)
        self.hemisphere = None
        if hemisphere is not None:
            try:
                vector = tuple(float(v) for v in hemisphere)
            except (TypeError, ValueError):
                vector = ()
            if len(vector) != 3 or not all(math.isfinite(v) for v in vector):
                raise InputError(
                    f"hemisphere: expected three numbers (x, y, z), got {hemisphere!r}"
                )
            self.hemisphere = vector
        self.timeout = float(timeout)
        self.watchdog = float(watchdog)
        self.give_up = float(give_up)
        self.parser = self._new_parser()
        self.status_record = ""
        self.watchdog_fires = 0
        self.reinitialisations = 0
        self.streaming = False
        self._serial: serial.Serial | None = None
        self._last_data = self._last_poke = 0.0

    # -- connection ---------------------------------------------------------------------

    def open(self) -> Fastrak:
        """Open the port (8N1, no flow control); `InputError` if it cannot be opened."""
        try:
            self._serial = serial.Serial(
                self.port, baudrate=self.baud, timeout=self.timeout, write_timeout=2.0
            )
        except (serial.SerialException, OSError, ValueError) as err:
            raise InputError(f"port: cannot open {self.port!r} ({err})") from None
        return self

    def close(self) -> None:
        """Stop continuous output if the unit is still there, and close the port."""
        if self._serial is None:
            return
        if self.streaming:
            try:
                self.stop()
            except DeviceLost:
                pass
        try:
            self._serial.close()
        except (serial.SerialException, OSError):
            pass
        self._serial = None

    def __enter__(self) -> Fastrak:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def serial(self) -> serial.Serial:
        if self._serial is None:
            raise RuntimeError("the session is not open; call open() first")
        return self._serial

    def write(self, data: bytes) -> None:
        """Send raw command bytes; `DeviceLost` if the port fails."""
        try:
            self.serial.write(data)
            self.serial.flush()
        except (serial.SerialException, OSError) as err:
            raise DeviceLost(f"write failed ({err})") from None

    def _read_raw(self) -> bytes:
        try:
            data = self.serial.read(1)
            if data:
                waiting = self.serial.in_waiting
                if waiting:
                    data += self.serial.read(waiting)
            return data
        except (serial.SerialException, OSError) as err:
            raise DeviceLost(f"read failed ({err})") from None

    def _expect(
        self, command: bytes, pattern: re.Pattern, what: str, timeout: float = 1.0
    ) -> re.Match:
        self.write(command)
        got = bytearray()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            got += self._read_raw()
            m = pattern.search(got)
            if m:
                return m
        raise DeviceLost(
            f"no answer to {what} within {timeout:g} s (is the baud rate {self.baud} right?)"
        )

    def _drain(self, quiet: float = 0.1, limit: float = 2.0) -> int:
        """Read and drop input until `quiet` seconds pass without a byte."""
        n = 0
        start = last = time.monotonic()
        while True:
            data = self._read_raw()
            now = time.monotonic()
            if data:
                n += len(data)
                last = now
            elif now - last >= quiet or now - start >= limit:
                return n

    def _new_parser(self) -> RecordParser:
        return RecordParser(self.format, self.items, self.stations, self.units)

    def _send_configuration(self) -> None:
        self.write(BINARY_FORMAT if self.format == "binary" else ASCII_FORMAT)
        self.write(CENTIMETRES if self.units == "cm" else INCHES)
        for s in self.stations:  # on first: the unit refuses to turn its last station off
            self.write(station_command(s, True))
        for s in ALL_STATIONS:
            if s not in self.stations:
                self.write(station_command(s, False))
        for s in self.stations:
            self.write(output_list_command(s, self.items[s]))
            if self.hemisphere is not None:
                self.write(hemisphere_command(s, self.hemisphere))

    def configure(self) -> str:
        """Stop continuous output, drop pending input, set format, units, stations and
        output lists, and check them.

        Returns the unit's status record (its answer to ``S``). Raises `DeviceLost` if the
        unit does not answer, `InputError` if a requested station is not available.
        """
        self.write(CONTINUOUS_OFF)
        self.streaming = False
        self._drain()
        self._send_configuration()
        m = self._expect(station_command(1, None), _STATION_RECORD, "the station query 'l1'")
        states = m.group(1).decode()
        missing = [s for s in self.stations if states[s - 1] != "1"]
        if missing:
            raise InputError(
                f"stations: station(s) {missing} are not available on the unit "
                f"(station states {states}); plug the receivers in or drop them"
            )
        for s in self.stations:
            self._check_output_list(s)
        m = self._expect(STATUS, _STATUS_RECORD, "the status request 'S'")
        self.status_record = m.group(0).decode("latin-1").rstrip("\r\n")
        self._drain(quiet=0.05)
        self.parser = self._new_parser()
        return self.status_record

    def _check_output_list(self, station: int) -> None:
        """Read station `station`'s output list back (``O{s}``); `InputError` if the unit
        holds another list than the one sent (it answered the ``O`` command with an
        error: it does not speak one of the items)."""
        pattern = re.compile(rb"2" + str(station).encode() + rb"O([ 0-9]*)\r\n")
        m = self._expect(
            output_list_command(station, None), pattern, f"the output-list query 'O{station}'"
        )
        text = m.group(1).decode()
        got = tuple(int(text[k : k + 2]) for k in range(0, len(text) - 1, 2))
        if got != self.items[station]:
            raise InputError(
                f"items: the unit did not accept output list "
                f"{list(self.items[station])} for station {station} (it holds "
                f"{list(got)}); choose items it supports"
            )

    # -- streaming ----------------------------------------------------------------------

    def start(self) -> None:
        """Switch continuous output on (``C``); the watchdog starts watching."""
        self.write(CONTINUOUS_ON)
        self.streaming = True
        self._last_data = self._last_poke = time.monotonic()

    def stop(self) -> None:
        """Switch continuous output off (``c``)."""
        self.streaming = False
        self.write(CONTINUOUS_OFF)

    def read_chunk(self) -> tuple[float, bytes]:
        """One read: (host receive time from `time.monotonic`, the bytes; b"" if none came
        within `timeout`). Runs the watchdog; raises `DeviceLost`."""
        data = self._read_raw()
        now = time.monotonic()
        if data:
            self._last_data = now
            return now, data
        if self.streaming:
            silent = now - self._last_data
            if silent >= self.give_up:
                raise DeviceLost(
                    f"no data for {silent:.1f} s (watchdog re-sent the "
                    f"configuration {self.watchdog_fires} times)"
                )
            if silent >= self.watchdog and now - self._last_poke >= self.watchdog:
                self.watchdog_fires += 1
                kept = self._recover()
                self._last_poke = time.monotonic()
                if kept:
                    self._last_data = self._last_poke
                    return self._last_poke, kept
        return now, data

    def _recover(self) -> bytes:
        """The watchdog's recovery: stop, collect in-flight bytes, check ``S``, escalate
        to Ctrl-Y if the unit is mute, reconfigure, resume. Returns the bytes collected
        before the status check (records sent before ``c`` took effect)."""
        self.write(CONTINUOUS_OFF)
        kept = bytearray()
        start = last = time.monotonic()
        while time.monotonic() - last < 0.1 and time.monotonic() - start < 1.0:
            data = self._read_raw()
            if data:
                kept += data
                last = time.monotonic()
        try:
            m = self._expect(STATUS, _STATUS_RECORD, "the status request 'S'", timeout=0.5)
            self.status_record = m.group(0).decode("latin-1").rstrip("\r\n")
        except DeviceLost:
            if self._serial is None or not self._serial.is_open:
                raise
            self.reinitialisations += 1
            self.write(REINIT)
            time.sleep(REINIT_SECONDS)
            self._drain(quiet=0.05, limit=1.0)
        self._send_configuration()
        self.write(CONTINUOUS_ON)
        return bytes(kept)

    def read_records(self) -> list[Record]:
        """`read_chunk`, parsed: the records its bytes complete."""
        _, data = self.read_chunk()
        return self.parser.feed(data) if data else []

    def poll(self, timeout: float = 1.0) -> list[Record]:
        """One frame on request (``P``, continuous output off): a record per station."""
        parser = self._new_parser()
        self.write(SINGLE_RECORD)
        out: list[Record] = []
        deadline = time.monotonic() + timeout
        while len(out) < len(self.stations) and time.monotonic() < deadline:
            out += parser.feed(self._read_raw())
        if len(out) < len(self.stations):
            out += parser.flush()
        return out
