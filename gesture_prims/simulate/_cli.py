"""The ``simulate`` command."""

import argparse
from pathlib import Path

from .._errors import InputError


def cmd_simulate(args: argparse.Namespace) -> int:
    from ._write import simulate_dataset

    out = Path(args.out)
    if (out / "manifest.csv").exists() or (out / "recordings").exists():
        raise InputError(f"--out: {out} already holds a simulated dataset; choose a new folder")
    ds = simulate_dataset(
        out, subjects=args.subjects, reps=args.reps, seed=args.seed, rate=args.rate
    )
    frames = sum(len(s.times) for s in ds.sessions)
    print(
        f"{out}: {len(ds.sessions)} subjects x 8 gestures x {args.reps} repetitions, "
        f"{frames} frames at {args.rate:g} Hz (recordings/, truth/, manifest.csv)"
    )
    return 0


def add_commands(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="simulate subjects performing the paper's eight gestures, recorded by a FASTRAK",
    )
    p.add_argument("--out", required=True, help="output folder (new)")
    p.add_argument("--subjects", type=int, default=3, help="number of subjects (default 3)")
    p.add_argument("--reps", type=int, default=10, help="repetitions per gesture (default 10)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--rate", type=float, default=25.0, help="frame rate, Hz (default 25)")
    p.set_defaults(func=cmd_simulate)
