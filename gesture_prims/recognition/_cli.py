"""The ``recognise`` command: the recognition experiment, or streaming recognition of a
recording. Parsing and files only; bad input raises `InputError` (one line, exit 2)."""

import argparse
import dataclasses
import json
import shlex
import sys
import time
from pathlib import Path

from .._errors import InputError


def _csv(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _flag_overrides(args: argparse.Namespace, rcfg) -> list[str]:
    """The option flags as ``key=value`` overrides (`--data`, `--k-max`, `--methods`,
    `--densities`, the `--no-*` switches); `--k-max` below the config's `table_k` lowers
    it too, unless an override sets it."""
    flags = []
    if args.data is not None:  # a folder named on the command line: relative to the cwd
        data = Path(args.data)
        if not data.is_dir():
            raise InputError(
                f"--data {data}: no such folder; expected the folder of the "
                "config's dataset (e.g. MSRC-12's data folder)"
            )
        flags.append(f"dataset.path={json.dumps(str(data.resolve()))}")
    if args.k_max is not None:
        table_k_given = any(o.strip().startswith("recognition.table_k") for o in args.overrides)
        if rcfg.table_k > args.k_max and not table_k_given:
            flags.append(f"recognition.table_k={args.k_max}")
        flags.append(f"recognition.k_max={args.k_max}")
    if args.methods is not None:
        flags.append(f"recognition.methods={json.dumps(_csv(args.methods))}")
    if args.densities is not None:
        flags.append(f"recognition.densities={json.dumps(_csv(args.densities))}")
    for name in ("dtw", "stream", "open_set", "figure"):
        if getattr(args, f"no_{name}"):
            flags.append(f"recognition.{name}=false")
    return flags


def _configs(args: argparse.Namespace):
    """The experiment and recognition configs: the file (or a data folder's defaults), the
    ``key=value`` overrides and the option flags applied together, then checked as a
    whole (errors name the file and every override)."""
    from .._config import override_origin
    from ._rconfig import (
        RecognitionConfig,
        apply_recognition_overrides,
        check_recognition_configs,
        config_for_data,
        load_recognition_config,
    )

    path = Path(args.input)
    if not path.exists():
        raise InputError(
            f"{path}: no such file or folder; expected a TOML config or a data "
            "folder (recordings with manifest.csv, MSRC-12 files, a dataset)"
        )
    if path.is_dir():
        cfg, rcfg = apply_recognition_overrides(
            config_for_data(path), RecognitionConfig(), args.overrides, check=False
        )
        where = ""
    else:
        cfg, rcfg = load_recognition_config(path, args.overrides, check=False)
        where = str(path)
    flags = _flag_overrides(args, rcfg)
    cfg, rcfg = apply_recognition_overrides(cfg, rcfg, flags, check=False)
    return check_recognition_configs(cfg, rcfg, override_origin([*args.overrides, *flags], where))


def _command_line(args: argparse.Namespace) -> str:
    """The command that reproduces this run (canonical option order)."""
    parts = ["gesture-prims", "recognise", args.input, *args.overrides, "--out", args.out]
    for flag in ("data", "k_max", "methods", "densities"):
        if getattr(args, flag) is not None:
            parts += [f"--{flag.replace('_', '-')}", str(getattr(args, flag))]
    for name in ("dtw", "stream", "open_set", "figure"):
        if getattr(args, f"no_{name}"):
            parts.append(f"--no-{name.replace('_', '-')}")
    return " ".join(shlex.quote(str(p)) for p in parts)


def cmd_recognise(args: argparse.Namespace) -> int:
    from .._files import write_json_atomic
    from .._parallel import enable_compilation_cache

    cfg, rcfg = _configs(args)
    enable_compilation_cache(args.cache_dir)
    out = Path(args.out)
    command = _command_line(args)
    if args.stream:
        return _stream(args, cfg, rcfg, out, write_json_atomic)
    from .._progress import Progress
    from ._experiment import run_recognition
    from ._report import summary_lines

    # what a Ctrl-C line counts: the folds finished (each kept in OUT/.checkpoints)
    args.progress = Progress("folds", kept=f"{out}/.checkpoints/recognition/")
    start = time.perf_counter()
    # progress lines flushed as they come: a fold's line says it is kept for a resume
    res = run_recognition(
        cfg,
        rcfg,
        out,
        command=command,
        log=(lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True)),
        progress=args.progress,
    )
    # the summary as recognition.md states it (same variant, k, measure, rounding)
    summary = [
        f"{len(res['classes'])} classes, {sum(res['counts'].values())} repetitions, "
        f"{res['protocol']}"
    ] + summary_lines(res)
    for item in res.get("skipped", []):
        print(f"skipped {item['input']}: {item['reason']}", file=sys.stderr, flush=True)
    for item in res.get("notes", []):
        print(f"note {item['input']}: {item['note']}", file=sys.stderr, flush=True)
    if res.get("usage"):
        print(f"{res['dataset']}: {res['usage']}", file=sys.stderr)
        summary.append(res["usage"])
    print(
        "; ".join(summary) + f"; {time.perf_counter() - start:.1f} s; outputs in {out}/ "
        "(recognition.md, recognition.json, recognition.png)"
    )
    return 1 if res.get("skipped") else 0


def _stream(args, cfg, rcfg, out: Path, write_json_atomic) -> int:
    import numpy as np

    from ._data import load_labelled
    from ._model import fit
    from ._protocol import _fit_kwargs
    from ._stream import StreamRecogniser, recognise_recording

    out.mkdir(parents=True, exist_ok=True)
    data = load_labelled(cfg, out)
    for path, why in data.skipped:
        print(f"skipped {path}: {why}", file=sys.stderr, flush=True)
    for path, note in data.notes:
        print(f"note {path}: {note}", file=sys.stderr, flush=True)
    model = fit(
        data.x,
        data.labels,
        n_primitives=rcfg.table_k,
        method=rcfg.stream_method,
        density=rcfg.stream_density,
        groups=data.subjects,
        n_starts=rcfg.n_starts,
        **_fit_kwargs(rcfg),  # the fit settings of the experiment's models
    )
    rec = StreamRecogniser(
        model, spacing=cfg.resampling.spacing, boundary=cfg.resampling.boundary, **cfg.segmentation
    )

    def show(ev):
        print(
            f"{ev.start:9.2f} - {ev.end:9.2f} s  {ev.label:<28} confidence "
            f"{ev.confidence:.2f}  (nearest {ev.best}, distance {float(np.min(ev.scores)):.1f})",
            flush=True,
        )

    events = recognise_recording(
        args.stream, model, follow=args.follow, on_event=show, recogniser=rec
    )
    write_json_atomic(
        out / "events.json",
        {
            "recording": str(args.stream),
            "model": {
                "classes": list(model.classes),
                "k": rcfg.table_k,
                "method": rcfg.stream_method,
                "density": rcfg.stream_density,
                "threshold": np.asarray(model.threshold).tolist(),
            },
            "events": [
                {
                    **{
                        k: v
                        for k, v in dataclasses.asdict(ev).items()
                        if k not in ("scores", "classes")
                    },
                    "scores": np.asarray(ev.scores).tolist(),
                }
                for ev in events
            ],
        },
    )
    print(f"{len(events)} gestures; {out / 'events.json'}")
    return 1 if data.skipped else 0


def add_commands(subparsers) -> None:
    """Add ``recognise`` to the `gesture-prims` sub-commands."""
    p = subparsers.add_parser(
        "recognise",
        help="recognition from primitives: leave-one-subject-out accuracy against k, "
        "baselines, figure and table; or --stream a recording",
        description="Leave-one-subject-out (or, with recognition.protocol=person_folds, "
        "folds of people) recognition accuracy per repetition and per sequence "
        "against the number of primitives (every placement variant, with and "
        "without density) against the full-trajectory Mahalanobis and 1-NN DTW "
        "baselines. Writes recognition.json, recognition.md, recognition.png to "
        "--out.",
    )
    p.add_argument(
        "input",
        metavar="CONFIG_OR_DATA",
        help="TOML config (the experiment tables plus an optional [recognition] "
        "table, see configs/recognition.toml) or a data folder",
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--cache-dir",
        default=None,
        help="JAX compilation cache folder (default ~/.cache/gesture-prims/jax "
        "or $GESTURE_PRIMS_CACHE)",
    )
    p.add_argument(
        "--data",
        default=None,
        metavar="DIR",
        help="the dataset's folder (replaces the config's dataset.path; relative "
        "to the current folder, where dataset.path is relative to the config)",
    )
    p.add_argument("--k-max", type=int, default=None, help="largest k (default 10)")
    p.add_argument("--methods", default=None, help="comma-separated, e.g. greedy,local,gradient")
    p.add_argument("--densities", default=None, help="comma-separated, e.g. none,det")
    p.add_argument("--no-dtw", action="store_true", help="skip the DTW baseline")
    p.add_argument("--no-stream", action="store_true", help="skip the streaming check")
    p.add_argument("--no-open-set", action="store_true", help="skip the open-set check")
    p.add_argument("--no-figure", action="store_true", help="do not draw recognition.png")
    p.add_argument(
        "--stream",
        metavar="RECORDING",
        default=None,
        help="instead: train on all of the data and recognise the gestures of this "
        "FASTRAK recording folder as a stream (events.json)",
    )
    p.add_argument(
        "--follow",
        action="store_true",
        help="with --stream: keep reading while the recorder appends (live)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument(
        "overrides",
        nargs="*",
        default=[],
        metavar="key=value",  # optional
        help="config overrides, e.g. recognition.tolerance=0.1 dataset.seed=1",
    )
    p.set_defaults(func=cmd_recognise)
