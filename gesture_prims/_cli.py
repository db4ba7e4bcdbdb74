"""The `gesture-prims` command line. Parsing and files only: the numerics live in the
package's functions. Bad input prints one line on stderr and exits with status 2."""

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from ._errors import InputError


def _load_repetitions(path: Path) -> np.ndarray:
    if not path.is_file():
        raise InputError(f"{path}: no such file; expected an .npz with an array 'X'")
    try:
        with np.load(path, allow_pickle=False) as data:
            names = list(data.keys())
            if "X" in names:
                return np.asarray(data["X"])
            if len(names) == 1:
                return np.asarray(data[names[0]])
    except (OSError, ValueError) as err:
        raise InputError(f"{path}: not a readable .npz file ({err})") from None
    raise InputError(f"{path}: expected an array named 'X' of shape (G, R, N, D), found {names}")


def _process_age() -> float:
    """Seconds since this process started (Linux: from /proc; elsewhere 0, the time
    from here on)."""
    try:
        with open("/proc/self/stat") as f:
            started = int(f.read().rsplit(")", 1)[1].split()[19])  # field 22, clock ticks
        with open("/proc/uptime") as f:
            uptime = float(f.read().split()[0])
        return max(uptime - started / os.sysconf("SC_CLK_TCK"), 0.0)
    except (OSError, ValueError, IndexError):
        return 0.0


def _use_devices(args: argparse.Namespace) -> None:
    """`--host-devices N`: split the CPU into N XLA devices (before JAX starts)."""
    if args.host_devices is None:
        return
    from ._parallel import use_host_devices

    if args.host_devices < 1:
        raise InputError(f"--host-devices: expected a positive count, got {args.host_devices}")
    use_host_devices(args.host_devices)


def _cmd_primitives(args: argparse.Namespace) -> int:
    from . import density_weights, find_primitives, reconstruct, trajectory_stats
    from ._files import write_json_atomic

    x = _load_repetitions(Path(args.input))
    if x.ndim == 3:
        x = x[None]
    if x.ndim != 4:
        raise InputError(
            f"{args.input}: X must have shape (G, R, N, D) or (R, N, D), got {x.shape}"
        )
    stats = trajectory_stats(x)
    beta = density_weights(stats.cov, args.density)
    res = find_primitives(stats.mean, beta, args.k, method=args.method, boundary=args.boundary)
    recon = reconstruct(stats.mean, res.times, boundary=args.boundary)
    rms = np.sqrt(np.mean((np.asarray(stats.mean) - np.asarray(recon)) ** 2, axis=(-2, -1)))
    out = {
        "input": str(args.input),
        "method": args.method,
        "density": args.density,
        "boundary": args.boundary,
        "gestures": [
            {
                "indices": np.asarray(res.indices[g]).tolist(),
                "times": np.asarray(res.times[g]).tolist(),
                "error_curve": np.asarray(res.error_curve[g]).tolist(),
                "rms_degrees": float(rms[g]),
            }
            for g in range(x.shape[0])
        ],
    }
    path = write_json_atomic(Path(args.out) / "primitives.json", out)
    print(path)
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from ._config import load_config
    from ._parallel import enable_compilation_cache
    from ._run import run_experiment

    cfg = load_config(args.config, args.overrides)
    _use_devices(args)
    enable_compilation_cache(args.cache_dir)
    out = Path(args.out) if args.out else Path("runs") / Path(args.config).stem
    start = time.perf_counter()
    launched = start - _process_age()

    def progress(step: str, seconds: float) -> None:
        print(f"  {step}: {seconds:.2f} s ({time.perf_counter() - launched:.1f} s after "
              "the process started)", flush=True)

    results = run_experiment(cfg, out, progress=progress)
    _name_skipped([(s["input"], s["reason"]) for s in results["skipped"]])
    for item in results.get("notes", []):
        print(f"note {item['input']}: {item['note']}", file=sys.stderr)
    members = results.get("members")
    used = ""
    if members and members["used"] < members["total"]:
        used = f"{members['used']} of {members['total']} {members['what']} used"
        print(f"{cfg.dataset.path or cfg.dataset.source}: {used}", file=sys.stderr)
        used = f"; {used}"
    skipped = f", {len(results['skipped'])} skipped" if results["skipped"] else ""
    print(f"{len(results['gestures'])} gestures{skipped}, {len(results['variants'])} variants "
          f"in {time.perf_counter() - start:.1f} s{used}; outputs in {out}/ "
          "(report.md, results.json, figures/)")
    return 1 if results["skipped"] else 0


def _name_skipped(skipped) -> None:
    """One line on stderr per input that could not be used."""
    for path, why in skipped:
        print(f"skipped {path}: {why}", file=sys.stderr, flush=True)


def _cmd_reprocess(args: argparse.Namespace) -> int:
    from ._config import Config, apply_overrides, load_config
    from ._parallel import enable_compilation_cache
    from ._reprocess import reprocess

    cfg = load_config(args.config, args.overrides) if args.config else apply_overrides(
        Config(), args.overrides)
    _use_devices(args)
    enable_compilation_cache(args.cache_dir)
    summary = reprocess(Path(args.input), Path(args.out), cfg)
    files = f", {len(summary['bad_files'])} file(s) skipped" if summary["bad_files"] else ""
    print(f"{len(summary['done'])} processed, {len(summary['skipped'])} up to date, "
          f"{len(summary['failed'])} failed{files}; outputs in {args.out}/")
    return 1 if summary["failed"] or summary["bad_files"] else 0


def build_parser() -> argparse.ArgumentParser:
    from . import __version__
    from .ingest._cli import add_commands as add_ingest_commands
    from .recognition._cli import add_commands as add_recognition_commands
    from .simulate._cli import add_commands as add_simulate_commands

    parser = argparse.ArgumentParser(
        prog="gesture-prims", description="Find motion primitives in human body gestures."
    )
    parser.add_argument("--version", action="version", version=f"gesture-prims {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser(
        "primitives",
        help="primitives of resampled repetitions in an .npz (array X, shape (G, R, N, D))",
    )
    p.add_argument("input", help=".npz file holding X (G, R, N, D) or (R, N, D), degrees")
    p.add_argument("--out", required=True, help="output folder (primitives.json is written there)")
    p.add_argument("-k", "--k", type=int, default=10, help="number of primitives (default 10)")
    p.add_argument("--method", choices=["greedy", "local"], default="local")
    p.add_argument("--density", choices=["det", "diag", "none"], default="det")
    p.add_argument("--boundary", choices=["natural", "not-a-knot"], default="natural")
    p.set_defaults(func=_cmd_primitives)
    p = sub.add_parser("run", help="run an experiment config through the whole chain")
    p.add_argument("config", help="TOML config (see configs/)")
    p.add_argument("--out", help="output folder (default runs/<config name>)")
    p.add_argument("--cache-dir", default=None,
                   help="JAX compilation cache folder (default ~/.cache/gesture-prims/jax "
                        "or $GESTURE_PRIMS_CACHE)")
    p.add_argument("--host-devices", type=int, default=None, metavar="N",
                   help="split the CPU into N XLA devices and shard the gestures over them "
                        "(accelerators: all local devices are used anyway)")
    p.add_argument("overrides", nargs="*", metavar="key=value",
                   help="config overrides, e.g. primitives.k_max=6")
    p.set_defaults(func=_cmd_run)
    p = sub.add_parser("reprocess", help="every recording set or dataset under a folder")
    p.add_argument("input", help="folder searched for recordings, recording sets, datasets")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--config", help="TOML config (default: the built-in defaults)")
    p.add_argument("--cache-dir", default=None, help="JAX compilation cache folder")
    p.add_argument("--host-devices", type=int, default=None, metavar="N",
                   help="split the CPU into N XLA devices and shard the gestures over them "
                        "(accelerators: all local devices are used anyway)")
    p.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides")
    p.set_defaults(func=_cmd_reprocess)
    add_ingest_commands(sub)
    add_simulate_commands(sub)
    add_recognition_commands(sub)
    __import__("gesture_prims.io._cli", fromlist=["_"]).add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    # key=value overrides may come before or after the options
    if extra and hasattr(args, "overrides") and all("=" in e and not e.startswith("-")
                                                    for e in extra):
        args.overrides = [*args.overrides, *extra]
    elif extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return args.func(args)
    except (InputError, OSError) as err:
        print(f"gesture-prims {args.command}: error: {err}", file=sys.stderr)
        return 2
    except MemoryError as err:  # also XLA's RESOURCE_EXHAUSTED, below
        print(f"gesture-prims {args.command}: error: out of memory ({err}); what was "
              "finished is kept in --out (runs resume)", file=sys.stderr)
        return 3
    except RuntimeError as err:
        if "RESOURCE_EXHAUSTED" not in str(err):
            raise
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        print(f"gesture-prims {args.command}: error: out of memory ({first}); what was "
              "finished is kept in --out (runs resume)", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
