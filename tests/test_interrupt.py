"""Ctrl-C (SIGINT) in the long commands, real subprocesses: one line on stderr ("interrupted;
N of M <units> done, rerun to resume"), exit status 130, no traceback, nothing half
written in the output folder, and a rerun that finishes and takes what was done as up to
date."""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _cli_runs import fold_done, main_captured, recognise_args, recognise_process
from conftest import random_gestures

from gesture_prims.io import save_dataset

SMALL = [
    "primitives.k_max=2",
    'primitives.methods=["greedy", "local"]',
    'primitives.densities=["none"]',
    "primitives.exhaustive_k=0",
    "output.figures=false",
]


def _dataset(folder: Path, n: int, seed: int) -> Path:
    """A saved dataset of 2 gestures x 8 repetitions of `n` samples (right arm)."""
    x = random_gestures(np.random.default_rng(seed), 2, 8, n)
    return save_dataset(folder, x, ["one", "two"])


def _command(*args) -> list[str]:
    return [sys.executable, "-m", "gesture_prims", *args]


def _interrupt(proc: subprocess.Popen, ready, what: str) -> tuple[str, str]:
    """SIGINT to `proc` once `ready()` holds; its stdout and stderr (bytes as text, no
    newline translation: a "\\r" stays one; or the text of a process piped as text)."""
    deadline = time.monotonic() + 240
    while not ready():
        assert proc.poll() is None, f"{what} ended before it was interrupted: " + _text(
            proc.communicate()[1]
        )
        assert time.monotonic() < deadline, f"{what}: not ready in 240 s"
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    return _text(out), _text(err)


def _text(piped: bytes | str) -> str:
    return piped if isinstance(piped, str) else piped.decode()


def _no_temporaries(out: Path) -> list[Path]:
    return [p for p in out.rglob("*") if p.name.endswith(".tmp")]


@pytest.mark.slow  # 45-100 s on 2 shared cores (two processes, each compiling)
def test_ctrl_c_in_run_keeps_the_variants_done_and_the_rerun_resumes(tmp_path):
    data = _dataset(tmp_path / "data", 20, 0)
    config = tmp_path / "c.toml"
    config.write_text(f'[dataset]\nsource = "dataset"\npath = "{data}"\n')
    out = tmp_path / "out"
    proc = subprocess.Popen(
        _command("run", str(config), "--out", str(out), *SMALL),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    seen: list[str] = []

    def first_variant_placed() -> bool:  # the progress lines, read as they come
        seen.append(proc.stdout.readline().decode())
        return any(line.strip().startswith("greedy/none:") for line in seen)

    stdout, stderr = _interrupt(proc, first_variant_placed, "run")
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    # exactly one line; local/none (a compile and a search) is not finished in the time
    # a signal takes
    assert stderr == (
        f"gesture-prims run: interrupted; 1 of 2 variants done (kept in {out}/"
        ".checkpoints/run/), rerun to resume\n"
    ), stderr
    assert not (out / "results.json").exists() and not (out / "report.md").exists()
    assert not _no_temporaries(out)
    kept = list((out / ".checkpoints" / "run").iterdir())
    assert len(kept) == 2  # greedy/none's two gestures, each whole
    for path in kept:
        with np.load(path, allow_pickle=False) as z:
            assert z["error_curve"].shape == (3,)

    again = subprocess.run(
        _command("run", str(config), "--out", str(out), *SMALL),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert again.returncode == 0, again.stderr
    steps = [line.strip().split(":")[0] for line in again.stdout.splitlines()]
    assert "greedy/none (up to date)" in steps and "local/none" in steps
    assert (out / "results.json").is_file() and not _no_temporaries(out)


@pytest.mark.slow
def test_ctrl_c_in_reprocess_keeps_the_inputs_done_and_the_rerun_resumes(tmp_path):
    root = tmp_path / "inputs"
    _dataset(root / "a", 20, 1)
    _dataset(root / "b", 24, 2)  # another N: its own batch, after a's outputs are written
    out = tmp_path / "out"
    proc = subprocess.Popen(
        _command("reprocess", str(root), "--out", str(out), *SMALL),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    stdout, stderr = _interrupt(proc, (out / "a" / "results.json").is_file, "reprocess")
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    # the status bar's updates ("\r[###...] 1/2 ..."), then the one line over it
    lines = [s for s in re.split(r"[\r\n]", stderr) if s.strip()]
    assert [s for s in lines if not s.startswith("[")] == [
        f"gesture-prims reprocess: interrupted; 1 of 2 inputs done (kept in {out}/), rerun "
        "to resume"
    ], stderr
    assert stderr.endswith("\n") and stderr.count("\n") == 1
    assert not (out / "b" / "results.json").exists()
    assert not _no_temporaries(out)

    again = subprocess.run(
        _command("reprocess", str(root), "--out", str(out), *SMALL),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert again.returncode == 0, again.stderr
    assert again.stdout.startswith("1 processed, 1 up to date, 0 failed"), again.stdout
    assert (out / "b" / "results.json").is_file() and not _no_temporaries(out)
    assert sorted(os.listdir(out)) == ["a", "b"]


def test_a_simulation_interrupted_leaves_no_half_dataset(tmp_path):
    """`run` on the simulated source makes OUT/data whole or not at all: a Ctrl-C while
    simulating removes what it made, and a half dataset left by a kill (recordings/ and
    no manifest.csv) is made again, not refused."""
    from gesture_prims._pipeline import _simulate_whole

    data = tmp_path / "out" / "data"
    data.parent.mkdir()

    def interrupted(folder: Path) -> None:
        (folder / "recordings" / "s1").mkdir(parents=True)
        (folder / "recordings" / "s1" / "raw.bin").write_bytes(b"12")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _simulate_whole(data, interrupted)
    assert list(data.parent.iterdir()) == []

    (data / "recordings" / "s1").mkdir(parents=True)  # as a SIGKILL would leave it
    (data / "recordings" / "s1" / "raw.bin").write_bytes(b"12")
    (data.parent / ".data.partial" / "truth").mkdir(parents=True)

    def whole(folder: Path) -> None:
        folder.mkdir()
        (folder / "manifest.csv").write_text("subject,gesture,source\n")

    _simulate_whole(data, whole)
    assert [p.name for p in data.parent.iterdir()] == ["data"]
    assert sorted(p.name for p in data.iterdir()) == ["manifest.csv"]


@pytest.mark.slow  # 50-60 s on 2 shared cores
def test_ctrl_c_in_recognise_keeps_the_folds_done_and_the_rerun_resumes(tmp_path):
    """tests/_cli_runs.py's tiny `recognise` (as tests/test_recognise_resume.py's), a real
    process, interrupted after its first fold; the rerun in this process."""
    from gesture_prims.simulate import simulate_dataset

    data = tmp_path / "sim"
    simulate_dataset(data, subjects=3, reps=5, seed=0)  # `gesture-prims simulate --reps 5`
    out = tmp_path / "out"
    proc = recognise_process(data, out)
    seen: list[str] = []

    def first_fold_done() -> bool:
        seen.append(proc.stdout.readline())
        return fold_done(seen, "s1")

    _, stderr = _interrupt(proc, first_fold_done, "recognise")
    assert proc.returncode == 130, stderr
    assert stderr == (
        f"gesture-prims recognise: interrupted; 1 of 3 folds done (kept in "
        f"{out}/.checkpoints/recognition/), rerun to resume\n"
    ), stderr
    assert not (out / "recognition.json").exists() and not _no_temporaries(out)

    rc, stdout, stderr = main_captured(recognise_args(data, out))
    assert rc == 0, stderr
    assert "fold s1: up to date" in stdout and "fold s3:" in stdout
    assert (out / "recognition.json").is_file() and not _no_temporaries(out)
