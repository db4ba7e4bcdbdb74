"""Command-line runs shared by several test files, so that each is written once:

- `TINY_RECOGNISE`, `recognise_args` and `recognise_process`: the tiny `recognise`
  (greedy/none, k <= 2, N = 20, three folds of subjects) that tests/test_recognise_resume.py
  and tests/test_interrupt.py kill (a real process) and resume (in this process, by
  `main_captured`), and `read_until_fold`, which reads the progress lines of such a
  process until its first fold is done;
- `small_msrc12_recognise`: the small real `recognise` run on the shared MSRC-12 subset
  (3 folds of people, greedy/det, k <= 3, N = 40, neighbours 0 and 1) whose outputs
  tests/test_recognition_protocols.py and tests/test_reports.py check, run once per
  pytest process (about 1.5 minutes, most of it compiling) and shared by both files.
"""

import contextlib
import io
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from gesture_prims._cli import main

# the tiny recognition: one placement variant, no baselines but DTW, nothing streamed
TINY_RECOGNISE = [
    "recognition.k_max=2",
    "recognition.table_k=2",
    'recognition.methods=["greedy"]',
    'recognition.densities=["none"]',
    "recognition.uniform=false",
    "recognition.trajectory=false",
    "recognition.n_starts=1",
    "--no-stream",
    "--no-open-set",
    "--no-figure",
    "resampling.n=20",
]


def recognise_args(data: Path, out: Path, *extra: str) -> list[str]:
    """The tiny `recognise` of the data folder `data` into `out`, then `extra` (overrides
    or options), as the arguments of `gesture_prims._cli.main`."""
    return ["recognise", str(data), "--out", str(out), *TINY_RECOGNISE, *extra]


def recognise_process(data: Path, out: Path, *extra: str, cwd: Path | None = None):
    """The tiny `recognise` started as a real process (``python -m gesture_prims``), its
    stdout and stderr piped as text."""
    return subprocess.Popen(
        [sys.executable, "-m", "gesture_prims", *recognise_args(data, out, *extra)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=cwd,
    )


def fold_done(lines: list[str], fold: str = "s1") -> bool:
    """Whether the progress lines read so far report the fold `fold` done."""
    return any(line.strip().startswith(f"fold {fold}:") for line in lines)


def read_until_fold(proc: subprocess.Popen, fold: str = "s1") -> list[str]:
    """The lines `proc` (a `recognise_process`) prints up to and including the one that
    reports the fold `fold` done; fails, with what it printed, if it ends before."""
    seen: list[str] = []
    while not fold_done(seen, fold):
        line = proc.stdout.readline()
        assert line, f"recognise ended before fold {fold}: {seen} {proc.stderr.read()}"
        seen.append(line)
    return seen


def main_captured(args: list[str]) -> tuple[int, str, str]:
    """`gesture_prims._cli.main(args)` in this process: exit status, stdout, stderr."""
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        rc = main(args)
    return rc, stdout.getvalue(), stderr.getvalue()


@dataclass(frozen=True)
class CliRun:
    """One in-process run of the command line: exit status, what it printed, its --out."""

    rc: int
    stdout: str
    stderr: str
    out: Path


_SMALL_MSRC12: dict[str, CliRun] = {}


def small_msrc12_recognise(tmp_path_factory: pytest.TempPathFactory, msrc12: Path) -> CliRun:
    """configs/msrc12_iconic.toml on the shared subset `msrc12` (3 people; its iconic
    gestures G8 and G10): 3 folds of people, one placement variant (greedy/det), k <= 3,
    table_k = 2, N = 40, no trajectory baseline, neighbours 0 and 1, no figure. Run once
    per pytest process, into a session temporary folder, and shared by every test that
    asks for it."""
    if "run" not in _SMALL_MSRC12:
        out = tmp_path_factory.mktemp("small_msrc12") / "out"
        args = [
            "recognise",
            "configs/msrc12_iconic.toml",
            "--data",
            str(msrc12),
            "recognition.n_person_folds=3",
            "recognition.k_max=3",
            "recognition.table_k=2",
            'recognition.methods=["greedy"]',
            'recognition.densities=["det"]',
            "recognition.n_starts=1",
            "recognition.trajectory=false",
            "resampling.n=40",
            "recognition.neighbours=[0,1]",
            "--no-figure",
            "--out",
            str(out),
        ]
        _SMALL_MSRC12["run"] = CliRun(*main_captured(args), out)
    return _SMALL_MSRC12["run"]
