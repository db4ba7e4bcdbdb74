"""The `gesture-prims` command line. Parsing and files only: the numerics live in the
package's functions. Bad input prints one line on stderr and exits with status 2. Ctrl-C
(SIGINT) prints one line, what the long commands finished ("interrupted; 2 of 4 variants
done (kept in OUT/.checkpoints/run/), rerun to resume": variants for `run`, inputs for
`reprocess`, folds for `recognise`, from the `Progress` they update), and exits with
status 130; the outputs are written atomically, so nothing is left half written, and the
command rerun resumes. (`record` and `emulate` stop cleanly on it instead, status 0.)"""

import argparse
import os
import re
import sys
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import density_weights, find_primitives, reconstruct, trajectory_stats
from ._config import Config, apply_overrides, load_config, variant_plan
from ._errors import InputError
from ._exhaustive import MAX_SUBSETS
from ._files import write_json_atomic
from ._methods import METHODS, SOLVERS, Gradient, as_method
from ._parallel import enable_compilation_cache, use_host_devices
from ._progress import Progress
from ._stats import DENSITIES, repetition_counts
from ._validate import BOUNDARIES
from ._version import __version__
from .kinematics import limb_periods

EXPECTED_INPUT = (
    "expected a dataset folder (holding dataset.npz), its dataset.npz, or an "
    ".npz holding an array X (G, R, N, D) or (R, N, D), degrees"
)


@dataclass
class _Input:
    """What `gesture-prims primitives` read: `x` `(G, R, N, D)` degrees, NaN-padded
    repetitions for gestures with fewer than R; `names` (G gesture names, or None); the
    limb set (None where unknown: a plain .npz)."""

    x: np.ndarray
    names: list[str] | None
    limbs: tuple[str, ...] | None


def _what_file(path: Path) -> str:
    """What a file that is not a zip archive looks like, in words, for the message."""
    with open(path, "rb") as f:
        head = f.read(4096)
    text = head.lstrip(b"\xef\xbb\xbf").lstrip()
    if text.upper().startswith(b"HIERARCHY"):
        return "a BVH file (motion capture), not an .npz archive"
    try:
        first = text.decode("utf-8").splitlines()[0] if text else ""
    except UnicodeDecodeError:
        first = ""
    if (
        path.suffix.lower() in (".csv", ".tsv")
        or first.count(",") >= 2
        or first.count(" ") >= 2
        and all(c in "0123456789.-+eE \r" for c in first)
    ):
        return "a CSV file (text), not an .npz archive"
    if not head:
        return "an empty file, not an .npz archive"
    return "not an .npz archive (a zip of arrays)"


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    """Every array of the .npz `path`, read with `allow_pickle=False`."""
    if not zipfile.is_zipfile(path):
        what = _what_file(path)
        hint = " (build a dataset from it first)" if "CSV" in what or "BVH" in what else ""
        raise InputError(f"{path}: {what}{hint}; {EXPECTED_INPUT}")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: np.asarray(data[k]) for k in data.files}
    except ValueError as err:
        if "pickle" in str(err).lower() or "object" in str(err).lower():
            raise InputError(
                f"{path}: holds object arrays, which are never unpickled; "
                "expected plain numeric arrays (X (G, R, N, D), degrees, and "
                "gesture names as strings)"
            ) from None
        raise InputError(f"{path}: not a readable .npz archive ({err}); {EXPECTED_INPUT}") from None
    except (OSError, EOFError, zipfile.BadZipFile) as err:
        raise InputError(f"{path}: not a readable .npz archive ({err}); {EXPECTED_INPUT}") from None


def _input_npz(path: Path, data_file: str) -> Path:
    """The .npz of `gesture-prims primitives`' input `path`: the dataset file
    `data_file` of a folder, or the file itself; an `InputError` naming what a folder
    without it holds, or a path that does not exist."""
    if not path.is_dir():
        if not path.exists():
            raise InputError(f"{path}: no such file or folder; {EXPECTED_INPUT}")
        return path
    npz = path / data_file
    if not npz.is_file():
        found = sorted(p.name + ("/" if p.is_dir() else "") for p in path.iterdir())
        listing = (
            ", ".join(found[:8]) + (f", ... ({len(found)} in all)" if len(found) > 8 else "")
            or "nothing"
        )
        raise InputError(
            f"{path}: a folder without {data_file} (found: {listing}); {EXPECTED_INPUT}"
        )
    return npz


def _npz_x(npz: Path, arrays: dict[str, np.ndarray]) -> np.ndarray:
    """The repetitions `(G, R, N, D)` of a plain .npz: its array X (else its one
    array), real numbers; `(R, N, D)` is one gesture."""
    if "X" in arrays:
        x = arrays["X"]
    elif len(arrays) == 1:
        x = next(iter(arrays.values()))
    else:
        raise InputError(f"{npz}: no array named 'X' among {sorted(arrays)}; {EXPECTED_INPUT}")
    if x.dtype.kind not in "fiu":
        raise InputError(f"{npz}: X has dtype {x.dtype}; expected real numbers (degrees)")
    if x.ndim == 3:
        x = x[None]
    if x.ndim != 4:
        raise InputError(f"{npz}: X must have shape (G, R, N, D) or (R, N, D), got {x.shape}")
    return x


def _npz_names(npz: Path, arrays: dict[str, np.ndarray], g: int) -> list[str] | None:
    """The `g` gesture names of a plain .npz (its `names` array, beside X), or None."""
    if "names" not in arrays or "X" not in arrays:
        return None
    raw = arrays["names"]
    if raw.dtype.kind not in "US" or raw.shape != (g,):
        raise InputError(
            f"{npz}: names has shape {raw.shape} and dtype {raw.dtype}; "
            f"expected {g} gesture names (strings)"
        )
    return [str(v) for v in raw.tolist()]


def _load_repetitions(path: Path) -> _Input:
    """The repetitions of `gesture-prims primitives`' input `path`: a dataset folder
    (`gesture_prims.io.load_dataset`, with its checks, names and limbs), a folder holding
    only dataset.npz, or an .npz with an array X (else its one array); names from its
    `names` array where it has one. X `(R, N, D)` is one gesture."""
    from .io._dataset import DATA_FILE, META_FILE, load_dataset  # io: a lazy subpackage

    npz = _input_npz(path, DATA_FILE)
    arrays = _read_npz(npz)  # what the file is, before the dataset's own checks
    if npz.name == DATA_FILE and (npz.parent / META_FILE).is_file():
        ds = load_dataset(npz.parent)
        return _Input(np.asarray(ds.X), list(ds.names), ds.limbs)
    x = _npz_x(npz, arrays)
    return _Input(x.astype(np.float64), _npz_names(npz, arrays, x.shape[0]), None)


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
    if args.host_devices < 1:
        raise InputError(f"--host-devices: expected a positive count, got {args.host_devices}")
    use_host_devices(args.host_devices)


def _cmd_primitives(args: argparse.Namespace) -> int:
    given = {k: getattr(args, k) for k in ("solver", "n_starts", "seed")}
    given = {k: v for k, v in given.items() if v is not None}
    if given and args.method != "gradient":
        raise InputError(
            f"{', '.join(given)}: options of method 'gradient', got method={args.method!r}"
        )
    method = args.method
    options = Gradient(**given) if method == "gradient" else as_method(method)
    data = _load_repetitions(Path(args.input))
    x = data.x
    period = limb_periods(data.limbs) if data.limbs is not None else None
    try:
        counts = repetition_counts(x)
        stats = trajectory_stats(x, period=period, allow_singular=args.allow_singular)
    except InputError as err:  # name the gesture where the input has names
        msg = _named(err, data.names).replace("pass allow_singular=True", "pass --allow-singular")
        raise InputError(f"{args.input}: {msg}") from None
    beta = density_weights(stats.cov, args.density)
    res = find_primitives(
        stats.mean,
        beta,
        n_primitives=args.k,
        method=options,
        boundary=args.boundary,
        threshold=args.threshold,
    )
    recon = reconstruct(stats.mean, res.times, boundary=args.boundary)
    rms = np.sqrt(np.mean((np.asarray(stats.mean) - np.asarray(recon)) ** 2, axis=(-2, -1)))
    out = {
        "input": str(args.input),
        "method": method,
        "density": args.density,
        "boundary": args.boundary,
        "k": args.k,
        "threshold": args.threshold,
        "period": [p or 0.0 for p in period] if period is not None else None,
        "limbs": list(data.limbs) if data.limbs is not None else None,
        "shape": list(x.shape),
        "gestures": [
            {
                **({"name": data.names[g]} if data.names is not None else {}),
                "repetitions": int(np.asarray(counts)[g]),
                "indices": np.asarray(res.indices[g]).tolist(),
                "times": _json_floats(res.times[g]),
                "error_curve": _json_floats(res.error_curve[g]),
                "rms_degrees": float(rms[g]),
            }
            for g in range(x.shape[0])
        ],
    }
    if isinstance(options, Gradient):
        out["gradient"] = {
            "solver": options.solver,
            "n_starts": options.n_starts,
            "seed": options.seed,
        }
    path = write_json_atomic(Path(args.out) / "primitives.json", out)
    print(path)
    return 0


def _json_floats(a) -> list:
    """`a` as a list of floats, None for NaN (past `n_used` with a threshold)."""
    return [None if np.isnan(v) else float(v) for v in np.asarray(a, dtype=float).tolist()]


def _named(err: InputError, names: list[str] | None) -> str:
    """`err`'s message with "gesture 3" followed by the gesture's name where known."""
    text = str(err)
    if names is None:
        return text
    return re.sub(
        r"gesture (\d+)\b",
        lambda m: (
            f"gesture {m.group(1)} ({names[int(m.group(1))]!r})"
            if int(m.group(1)) < len(names)
            else m.group(0)
        ),
        text,
    )


def _cmd_run(args: argparse.Namespace) -> int:
    from ._run import run_experiment  # the pipeline and its readers: loaded for `run` only

    cfg = load_config(args.config, args.overrides)
    _use_devices(args)
    enable_compilation_cache(args.cache_dir)
    out = Path(args.out) if args.out else Path("runs") / Path(args.config).stem
    start = time.perf_counter()
    launched = start - _process_age()
    variants = {f"{m}/{d}" for m, d, _ in variant_plan(cfg)}
    # what a Ctrl-C line counts: the variants placed (each kept in OUT/.checkpoints/run)
    args.progress = Progress("variants", len(variants), kept=f"{out}/.checkpoints/run/")

    def progress(step: str, seconds: float) -> None:
        args.progress.done += step.split(" ")[0] in variants
        print(
            f"  {step}: {seconds:.2f} s ({time.perf_counter() - launched:.1f} s after "
            "the process started)",
            flush=True,
        )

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
    print(
        f"{len(results['gestures'])} gestures{skipped}, {len(results['variants'])} variants "
        f"in {time.perf_counter() - start:.1f} s{used}; outputs in {out}/ "
        "(report.md, results.json, figures/)"
    )
    return 1 if results["skipped"] else 0


def _name_skipped(skipped) -> None:
    """One line on stderr per input that could not be used."""
    for path, why in skipped:
        print(f"skipped {path}: {why}", file=sys.stderr, flush=True)


def _cmd_reprocess(args: argparse.Namespace) -> int:
    from ._reprocess import reprocess  # the pipeline and its readers: for `reprocess` only

    cfg = (
        load_config(args.config, args.overrides)
        if args.config
        else apply_overrides(Config(), args.overrides)
    )
    _use_devices(args)
    enable_compilation_cache(args.cache_dir)
    args.progress = Progress("inputs", kept=f"{args.out}/", bar=True)
    summary = reprocess(Path(args.input), Path(args.out), cfg, progress=args.progress)
    files = f", {len(summary['bad_files'])} file(s) skipped" if summary["bad_files"] else ""
    print(
        f"{len(summary['done'])} processed, {len(summary['skipped'])} up to date, "
        f"{len(summary['failed'])} failed{files}; outputs in {args.out}/"
    )
    return 1 if summary["failed"] or summary["bad_files"] else 0


def _add_devices_and_overrides(p: argparse.ArgumentParser, overrides_help: str) -> None:
    """`--host-devices N` and the `key=value` config overrides of `run` and `reprocess`."""
    p.add_argument(
        "--host-devices",
        type=int,
        default=None,
        metavar="N",
        help="split the CPU into N XLA devices and shard the gestures over them "
        "(accelerators: all local devices are used anyway)",
    )
    # default=[]: optional (argparse counts a "*" positional without one as required)
    p.add_argument("overrides", nargs="*", default=[], metavar="key=value", help=overrides_help)


def build_parser() -> argparse.ArgumentParser:
    # the subpackages' commands, imported as the parser is built: `import gesture_prims`
    # leaves the subpackages unloaded (a warm start), and so does importing this module
    from ._dataset_cli import add_commands as add_dataset_commands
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
        help="primitives of resampled repetitions: a dataset or an .npz (X, (G, R, N, D))",
        description="Primitives of every gesture of a dataset (a folder holding dataset.npz, "
        "or the file) or of an .npz holding X (G, R, N, D) or (R, N, D), degrees. "
        "Gestures with fewer repetitions than R are padded with NaN repetitions "
        "(as datasets are); weights are 1/D per angle. Writes OUT/primitives.json.",
    )
    p.add_argument("input", help="dataset folder, its dataset.npz, or an .npz holding X")
    p.add_argument("--out", required=True, help="output folder (primitives.json is written there)")
    p.add_argument(
        "-k",
        "--k",
        type=int,
        default=10,
        help="number of primitives K, default %(default)s (E is reported for 0..K); "
        "exhaustive: at most "
        f"{MAX_SUBSETS:,} subsets over k = 1..K (K <= 3 at N = 100)",
    )
    p.add_argument(
        "--method",
        choices=list(METHODS),
        default="local",
        help="greedy (paper section 6), local (greedy + one-step local moves, "
        "section 6.1), gradient (local refined over continuous times), "
        "exhaustive (the optimum at every k, small K only); default %(default)s",
    )
    p.add_argument(
        "--density",
        choices=list(DENSITIES),
        default="det",
        help="density beta: det |C + eps I|^(-1/2), diag 1/C_ii, none 1; default %(default)s",
    )
    p.add_argument(
        "--boundary",
        choices=list(BOUNDARIES),
        default="natural",
        help="reconstruction spline boundary (default %(default)s)",
    )
    p.add_argument(
        "--threshold",
        type=float,
        default=None,
        help="stop at the first k whose E is below this (default: all K)",
    )
    p.add_argument(
        "--allow-singular",
        action="store_true",
        help="accept gestures with fewer than D + 1 repetitions (singular "
        "covariance; only eps makes the det density finite)",
    )
    g = p.add_argument_group("gradient options (--method gradient only)")
    g.add_argument(
        "--n-starts",
        type=int,
        default=None,
        metavar="S",
        help="starts per k, the local solution first (default 8)",
    )
    g.add_argument(
        "--solver",
        choices=list(SOLVERS),
        default=None,
        help="optimistix solver (default levenberg-marquardt)",
    )
    g.add_argument("--seed", type=int, default=None, help="seed of the random starts (default 0)")
    p.set_defaults(func=_cmd_primitives)
    p = sub.add_parser("run", help="run an experiment config through the whole chain")
    p.add_argument("config", help="TOML config (see configs/)")
    p.add_argument("--out", help="output folder (default runs/<config name>)")
    p.add_argument(
        "--cache-dir",
        default=None,
        help="JAX compilation cache folder (default ~/.cache/gesture-prims/jax "
        "or $GESTURE_PRIMS_CACHE)",
    )
    _add_devices_and_overrides(
        p,
        "config overrides, TOML values, e.g. primitives.k_max=6 "
        '\'primitives.methods=["greedy","local"]\'',
    )
    p.set_defaults(func=_cmd_run)
    p = sub.add_parser("reprocess", help="every recording set or dataset under a folder")
    p.add_argument("input", help="folder searched for recordings, recording sets, datasets")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--config", help="TOML config (default: the built-in defaults)")
    p.add_argument("--cache-dir", default=None, help="JAX compilation cache folder")
    _add_devices_and_overrides(p, "config overrides, TOML values, as for run")
    p.set_defaults(func=_cmd_reprocess)
    add_ingest_commands(sub)
    add_simulate_commands(sub)
    add_recognition_commands(sub)
    add_dataset_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    # key=value overrides may come before or after the options
    if (
        extra
        and hasattr(args, "overrides")
        and all("=" in e and not e.startswith("-") for e in extra)
    ):
        args.overrides = [*args.overrides, *extra]
    elif extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    args.progress = None  # a long command's count of what it finished, for a Ctrl-C
    try:
        return args.func(args)
    except KeyboardInterrupt:
        # Ctrl-C: one line, no traceback; what was finished is kept (atomic writes,
        # checkpoints), so the command rerun resumes
        p = args.progress
        done = f"; {p.summary()}, rerun to resume" if p else ""
        # on a terminal "^C" (or a status bar) is on the line: write over it
        start = "\r" if (p and p.bar) or sys.stderr.isatty() else ""
        print(f"{start}gesture-prims {args.command}: interrupted{done}", file=sys.stderr)
        return 130
    except (InputError, OSError) as err:
        print(f"gesture-prims {args.command}: error: {err}", file=sys.stderr)
        return 2
    except MemoryError as err:  # also XLA's RESOURCE_EXHAUSTED, below
        print(
            f"gesture-prims {args.command}: error: out of memory ({err}); what was "
            "finished is kept in --out (runs resume)",
            file=sys.stderr,
        )
        return 3
    except RuntimeError as err:
        if "RESOURCE_EXHAUSTED" not in str(err):
            raise
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        print(
            f"gesture-prims {args.command}: error: out of memory ({first}); what was "
            "finished is kept in --out (runs resume)",
            file=sys.stderr,
        )
        return 3


if __name__ == "__main__":
    sys.exit(main())
