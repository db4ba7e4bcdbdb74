"""The ``dataset build`` command: one's own data (CSV, BVH, MSRC-12) into a dataset folder.

`add_commands` adds it to the `gesture-prims` parser (``gesture-prims dataset build SRC
--out DS``); it sets ``func(args) -> int``. The data are read by `gesture_prims.io`,
cut, resampled and stacked by `gesture_prims.own_dataset`. The dataset (`save_dataset`)
is what ``gesture-prims run`` reads with ``dataset.source = "dataset"``,
``dataset.path = DS``, and what ``reprocess`` finds.

Exit status: 0 done, 1 done with files left out (``--skip-bad``; each named on stderr),
2 bad input (one line on stderr naming the file, the line and what was expected).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

from ._datasets import own_dataset
from ._errors import InputError
from ._files import describe_input
from .io import save_dataset
from .io._dataset import DATA_FILE, META_FILE
from .kinematics import check_limbs

EPILOG = """\
SRC is one of:
  a folder of CSV files and a manifest.csv: each CSV file a header time,<angles>
    (seconds, then degrees: elevation,azimuth,twist,flexion for the right arm, or
    <limb>.<angle> for right_arm, left_arm, right_leg, left_leg), one line per frame;
    manifest.csv the columns file,gesture[,subject][,repetition][,start,stop]: a row
    with a repetition number is a file of one repetition, a row without a recording
    cut into repetitions;
  a folder of .bvh files (with the same manifest.csv, or one gesture per file or
    sub-folder), or one .bvh file;
  a folder of MSRC-12 .csv/.tagstream files.
DS is written whole or not at all (built in .<DS name>.tmp-<pid> beside it, then
renamed); an existing DS must be a dataset folder, which is replaced.
"""


def _limbs(text: str) -> tuple[str, ...]:
    return check_limbs([x.strip() for x in text.split(",") if x.strip()], "--limbs")


def _is_dataset(folder: Path) -> bool:
    return (folder / META_FILE).is_file() and (folder / DATA_FILE).is_file()


def save_dataset_folder(out: Path, ds, extra: dict) -> Path:
    """Write `ds` as the dataset folder `out`, whole or not at all: built in a temporary
    folder beside it and renamed into place; an existing `out` (a dataset folder, or
    empty) is replaced. Returns `out`."""
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise InputError(f"--out: {out} is not a folder; expected a dataset folder to write")
    if out.is_dir() and any(out.iterdir()) and not _is_dataset(out):
        raise InputError(
            f"--out: {out} holds files but no dataset; expected a new or empty "
            "folder, or a dataset folder to replace"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    old = out.parent / f".{out.name}.old-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        save_dataset(
            tmp,
            ds.X,
            ds.names,
            ds.manifest,
            ds.counts,
            ds.meta["spacing"],
            {**ds.meta.get("extra", {}), **extra},
            ds.limbs,
        )
        if out.exists():
            out.rename(old)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old.exists() and not out.exists():
            old.rename(out)
        raise
    shutil.rmtree(old, ignore_errors=True)
    return out


def cmd_dataset_build(args: argparse.Namespace) -> int:
    src, out = Path(args.src), Path(args.out)
    if out.resolve() == src.resolve() or src.resolve() in out.resolve().parents:
        raise InputError(f"--out: {out} lies inside SRC {src}; expected a folder outside it")
    overrides = {}
    for item in args.segment or ():
        key, eq, value = item.partition("=")
        try:
            overrides[key.strip()] = float(value)
        except ValueError:
            eq = ""
        if not eq:
            raise InputError(
                f"--segment: {item!r}; expected NAME=NUMBER, a SegmentParams "
                "field, e.g. start_speed=30"
            )
    limbs = None if args.limbs is None else _limbs(args.limbs)
    kind, ds = own_dataset(
        src, n=args.n, limbs=limbs, spacing=args.spacing, skip_bad=args.skip_bad, **overrides
    )
    for s in ds.skipped:
        print(f"skipped {s.path}: {s.reason}", file=sys.stderr)
    save_dataset_folder(out, ds, {"input": describe_input(kind, src)})
    counts = ", ".join(f"{name} {int(c)}" for name, c in zip(ds.names, ds.counts, strict=True))
    left = f"; {len(ds.skipped)} file(s) left out" if ds.skipped else ""
    print(
        f"{out}: {len(ds.names)} gestures, {int(ds.counts.sum())} repetitions ({counts}) "
        f"from {kind} {src}, N = {ds.X.shape[2]}, limbs {','.join(ds.limbs)}{left}"
    )
    return 1 if ds.skipped else 0


def add_commands(subparsers) -> None:
    """Add ``dataset build`` to `subparsers` (from ``add_subparsers``)."""
    p = subparsers.add_parser("dataset", help="make a dataset from your own recordings")
    sub = p.add_subparsers(dest="dataset_command", required=True)
    b = sub.add_parser(
        "build",
        help="a dataset folder from CSV, BVH or MSRC-12 files",
        description="Read one's own recordings, cut recordings into repetitions, resample "
        "each repetition and write the dataset folder DS (dataset.npz, manifest.csv, "
        'meta.json) that `run` (dataset.source = "dataset", dataset.path = DS), '
        "`reprocess` and `primitives` (DS/dataset.npz) read.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    b.add_argument(
        "src",
        metavar="SRC",
        help="CSV folder with manifest.csv, BVH folder or file, or MSRC-12 folder (see below)",
    )
    b.add_argument("--out", required=True, metavar="DS", help="the dataset folder to write")
    b.add_argument(
        "--n", type=int, default=100, help="samples per repetition after resampling (default 100)"
    )
    b.add_argument(
        "--spacing",
        choices=["time", "arclength"],
        default="time",
        help="resample evenly in time or in arc length (default time)",
    )
    b.add_argument(
        "--limbs",
        default=None,
        metavar="LIMB[,LIMB]",
        help="limbs the dataset holds, from right_arm, left_arm, right_leg, "
        "left_leg (default: CSV the files' own, BVH and MSRC-12 right_arm)",
    )
    b.add_argument(
        "--segment",
        action="append",
        metavar="NAME=NUMBER",
        help="a segmentation setting (gesture_prims.SegmentParams), e.g. "
        "start_speed=30; repeatable (default: the package's)",
    )
    b.add_argument(
        "--skip-bad",
        action="store_true",
        help="leave unusable files out, naming each on stderr, exit status 1 "
        "(default: the first one is an error, exit status 2)",
    )
    b.set_defaults(func=cmd_dataset_build)
