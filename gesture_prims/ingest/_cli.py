"""The ``record`` and ``emulate`` commands.

`add_commands` adds them to the `gesture-prims` parser (``gesture-prims record`` and
``gesture-prims emulate``); each sets ``func(args) -> int``.

Exit status: 0 done (a Ctrl-C or SIGTERM stop included), 2 bad input (one line on
stderr), 3 the device was lost (``record``: everything received is kept; one line on
stderr says so).
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading

from .._errors import InputError
from ._commands import DEFAULT_ITEMS, check_items, check_stations, parse_int_list

EXIT_DEVICE_LOST = 3


@contextlib.contextmanager
def _stop_on_signals(event: threading.Event):
    """Set `event` on SIGINT / SIGTERM instead of raising (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, lambda *_: event.set())
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _stations(text: str) -> tuple[int, ...]:
    return check_stations(parse_int_list(text, "--stations"))


def _positive(value: float | None, name: str) -> None:
    if value is not None and not value > 0:
        raise InputError(f"{name}: expected a positive number, got {value}")


def _hemisphere(text: str | None):
    if text is None:
        return None
    try:
        vector = [float(x) for x in text.split(",")]
    except ValueError:
        vector = []
    if len(vector) != 3:
        raise InputError(
            f"--hemisphere: expected X,Y,Z (e.g. 1,0,0 forward, 0,0,1 lower, "
            f"0,0,0 tracking), got {text!r}"
        )
    return vector


def _silence(text: str) -> tuple[float, float]:
    try:
        start, length = (float(x) for x in text.split(":"))
    except ValueError:
        raise InputError(
            f"--silence-at: expected T:S (start and length in seconds, e.g. 2:3), got {text!r}"
        ) from None
    if not (start >= 0 and length > 0):
        raise InputError(f"--silence-at: expected T >= 0 and S > 0, got {text!r}")
    return start, length


class _ProgressLine:
    """One updating status line on stderr: elapsed time, records per second, stations."""

    def __init__(self, stream=None):
        self.stream = stream if stream is not None else sys.stderr
        self.shown = False

    def __call__(self, p) -> None:
        parts = []
        for s, st in p.status.items():
            if p.last_seen[s] > 1.0:
                parts.append(f"{s}:--")
            else:
                parts.append(f"{s}:{'ok' if st == ' ' else st}")
        line = (
            f"recording {p.elapsed:7.1f} s  {p.rate:6.1f} records/s  {p.n_records} records"
            f"  {p.n_bytes} bytes  stations {' '.join(parts)}"
        )
        if p.watchdog_fires:
            line += f"  watchdog {p.watchdog_fires}"
        self.stream.write("\r" + line.ljust(100))
        self.stream.flush()
        self.shown = True

    def end(self) -> None:
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()


def cmd_record(args: argparse.Namespace) -> int:
    """``record``: stream a FASTRAK to a recording folder (see `Recorder`)."""
    from ._device import DeviceLost
    from ._recording import Recorder

    _positive(args.duration, "--duration")
    _positive(args.baud, "--baud")
    fmt = "binary" if args.binary else "ascii"
    recorder = Recorder(
        args.out,
        args.port,
        baud=args.baud,
        stations=_stations(args.stations),
        format=fmt,
        units="inches" if args.inches else "cm",
        items=check_items(parse_int_list(args.items, "--items"), fmt),
        hemisphere=_hemisphere(args.hemisphere),
        watchdog=args.watchdog,
        give_up=args.give_up,
    )
    stop = threading.Event()
    line = _ProgressLine()
    try:
        with _stop_on_signals(stop):
            summary = recorder.run(duration=args.duration, stop=stop, progress=line)
    except DeviceLost as err:
        line.end()
        print(f"gesture-prims record: device lost: {err}", file=sys.stderr)
        return EXIT_DEVICE_LOST
    line.end()
    if summary.stop_reason == "device_lost":
        print(
            f"gesture-prims record: device lost after {summary.elapsed:.1f} s "
            f"({summary.error}); kept {summary.n_bytes} bytes, {summary.n_records} records "
            f"in {summary.path}",
            file=sys.stderr,
        )
        return EXIT_DEVICE_LOST
    print(
        f"recorded {summary.n_records} records ({summary.n_bytes} bytes) in "
        f"{summary.elapsed:.1f} s",
        file=sys.stderr,
    )
    print(summary.path, flush=True)
    return 0


def cmd_emulate(args: argparse.Namespace) -> int:
    """``emulate``: serve an emulated FASTRAK on a pty until Ctrl-C / SIGTERM."""
    from ._emulator import FastrakEmulator

    for name in ("rate", "time_scale", "baud"):
        _positive(getattr(args, name), "--" + name.replace("_", "-"))
    emulator = FastrakEmulator(
        rate=args.rate,
        stations=_stations(args.stations),
        time_scale=args.time_scale,
        baud=args.baud,
        seed=args.seed,
        garbage_every=args.garbage_every,
        truncate_every=args.truncate_every,
        silences=[_silence(s) for s in args.silence_at],
        vanish_at=args.vanish_at,
        vanish_mode=args.vanish_mode,
        duration=args.duration,
        log=False,
    )
    stop = threading.Event()
    with _stop_on_signals(stop):
        emulator.start()
        try:
            print(emulator.port, flush=True)
            print(
                f"FASTRAK emulator on {emulator.port}: stations "
                f"{','.join(map(str, emulator.plugged))}, {args.rate:g} Hz, time scale "
                f"{args.time_scale:g}; Ctrl-C to stop",
                file=sys.stderr,
                flush=True,
            )
            while not stop.wait(0.1):
                if not emulator.running:
                    break
        finally:
            emulator.stop()
    if emulator.error is not None:
        print(f"gesture-prims emulate: error: {emulator.error}", file=sys.stderr)
        return 1
    if emulator.vanished:
        print("gesture-prims emulate: the device vanished as asked (--vanish-at)", file=sys.stderr)
    return 0


def add_commands(subparsers) -> None:
    """Add ``record`` and ``emulate`` to `subparsers` (from ``add_subparsers``)."""
    p = subparsers.add_parser(
        "record",
        help="record a FASTRAK's raw stream over a serial port to a folder",
        description="Configure a FASTRAK, stream it and append the bytes, verbatim, to "
        "OUT/raw.bin (index OUT/chunks.txt, settings OUT/meta.json). Stops after "
        "--duration, on Ctrl-C (exit 0), or when the device is lost (exit 3, data kept).",
    )
    p.add_argument("--port", required=True, help="serial device, e.g. /dev/ttyUSB0")
    p.add_argument("--baud", type=int, default=115200, help="baud rate (default 115200)")
    p.add_argument("--stations", default="1,2,3,4", help="stations to record (default 1,2,3,4)")
    p.add_argument("--binary", action="store_true", help="binary records (default ASCII)")
    p.add_argument("--inches", action="store_true", help="positions in inches (default cm)")
    p.add_argument(
        "--items",
        default=",".join(map(str, DEFAULT_ITEMS)),
        help="output list of every station (default 2,11,1: position, "
        "quaternion, CR LF; e.g. 2,4,1 for Euler angles)",
    )
    p.add_argument(
        "--hemisphere",
        default=None,
        metavar="X,Y,Z",
        help="hemisphere of operation sent to every station (default: the "
        "unit's own; 0,0,0 turns hemisphere tracking on)",
    )
    p.add_argument(
        "--duration", type=float, default=None, help="seconds to record (default: until Ctrl-C)"
    )
    p.add_argument("--out", required=True, help="recording folder (new or empty)")
    p.add_argument(
        "--watchdog",
        type=float,
        default=2.0,
        help="seconds of silence before the watchdog recovery (default 2)",
    )
    p.add_argument(
        "--give-up",
        type=float,
        default=5.0,
        help="seconds of silence before the device counts as lost (default 5)",
    )
    p.set_defaults(func=cmd_record)

    p = subparsers.add_parser(
        "emulate",
        help="serve an emulated FASTRAK on a pseudo-terminal",
        description="Start a FASTRAK emulator on a pty. The first line of stdout is the "
        "device path to give 'record --port'. Serves until Ctrl-C or SIGTERM. Fault times "
        "are seconds of stream time, counted from the first continuous-output command.",
    )
    p.add_argument("--rate", type=float, default=30.0, help="frames per second (default 30)")
    p.add_argument("--stations", default="1,2,3,4", help="receivers plugged in (default 1,2,3,4)")
    p.add_argument("--baud", type=int, default=115200, help="nominal baud rate (default 115200)")
    p.add_argument(
        "--time-scale",
        type=float,
        default=1.0,
        help="stream seconds per wall second (default 1: real time)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the faults (default 0)")
    p.add_argument(
        "--garbage-every",
        type=int,
        default=0,
        metavar="N",
        help="random bytes after every N-th record",
    )
    p.add_argument(
        "--truncate-every",
        type=int,
        default=0,
        metavar="N",
        help="cut every N-th record short (N >= 2)",
    )
    p.add_argument(
        "--silence-at",
        action="append",
        default=[],
        metavar="T:S",
        help="send nothing for S seconds from stream time T (repeatable)",
    )
    p.add_argument(
        "--vanish-at",
        type=float,
        default=None,
        metavar="T",
        help="vanish at stream time T (see --vanish-mode)",
    )
    p.add_argument(
        "--vanish-mode",
        choices=["close", "mute"],
        default="close",
        help="close the pty (default) or keep it open and stop answering",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="T",
        help="stop sending frames at stream time T (the port stays open)",
    )
    p.set_defaults(func=cmd_emulate)
