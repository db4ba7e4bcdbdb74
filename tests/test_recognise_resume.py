"""`gesture-prims recognise` resumes per fold: a run into an OUT that already holds
finished folds (``OUT/.checkpoints/recognition/``) computes only the folds it lacks or
whose data or settings changed. Real runs, no mocks: a second identical run, a run killed
with SIGKILL after its first fold and resumed, and inputs broken (corrupt, cut short,
emptied, deleted) and fixed between runs.

One tiny config throughout (tests/_cli_runs.py's `TINY_RECOGNISE`: greedy/none, k <= 2,
N = 20, the DTW baseline on; the trajectory baselines, open set, streaming and figure
off), shared with tests/test_interrupt.py, on a simulated set of 3 subjects (s1-s3) x 8
gestures x 3 repetitions, so the folds are s1, s2, s3 and little compiles: the first run
of the module compiles, the later runs in this process reuse its programs (the
subprocesses compile their own: the persistent cache is off in the tests)."""

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _cli_runs import main_captured, read_until_fold, recognise_args, recognise_process

FOLDS = ("s1", "s2", "s3")
RAW = Path("recordings") / "s2" / "raw.bin"


def _tree(folder: Path, skip: str = "\0") -> dict[str, str]:
    """Every file under `folder` (but those under `skip`) -> SHA-256 of its bytes."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not str(p.relative_to(folder)).startswith(skip)
    }


def _numbers(res: dict) -> dict:
    """recognition.json without what differs between equal runs: wall times, seconds,
    provenance and where the run read and wrote (the skipped inputs by name)."""

    def strip(o):
        if isinstance(o, dict):
            return {
                k: strip(v)
                for k, v in o.items()
                if k
                not in ("seconds", "wall_seconds", "provenance", "command", "dataset", "config")
            }
        if isinstance(o, list):
            return [strip(v) for v in o]
        return o

    out = strip(res)
    out["skipped"] = [Path(s["input"]).name for s in res["skipped"]]
    out["notes"] = [Path(s["input"]).name for s in res["notes"]]
    return out


def _fold_lines(stdout: str) -> dict[str, str]:
    """fold name -> what its progress line says after the name."""
    lines = [line.strip() for line in stdout.splitlines() if line.strip().startswith("fold ")]
    return {
        line.split(":")[0].removeprefix("fold "): line.split(":", 1)[1].strip() for line in lines
    }


def _computed(stdout: str) -> list[str]:
    """The folds a run computed (not taken from the store)."""
    return [f for f, text in _fold_lines(stdout).items() if not text.startswith("up to date")]


def _result(out: Path) -> dict:
    return json.loads((out / "recognition.json").read_text())


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """The simulated set and a complete first run on it (in this process)."""
    from gesture_prims.simulate import simulate_dataset

    root = tmp_path_factory.mktemp("resume")
    data = root / "set"
    simulate_dataset(data, subjects=3, reps=3, seed=1)
    out = root / "out"
    rc, stdout, stderr = main_captured(recognise_args(data, out))
    assert rc == 0, stderr
    assert _computed(stdout) == list(FOLDS)
    assert "DTW, 72 x 72 distances: " in stdout and "up to date" not in stdout
    return {"data": data, "out": out, "res": _result(out), "stdout": stdout}


@pytest.mark.slow
def test_a_second_identical_run_recomputes_no_fold(base, tmp_path):
    """Every fold from the store; then one fold's unit damaged: only that one computed."""
    out = tmp_path / "out"
    shutil.copytree(base["out"], out)
    rc, stdout, stderr = main_captured(recognise_args(base["data"], out))
    assert rc == 0, stderr
    assert sorted(_fold_lines(stdout)) == list(FOLDS) and _computed(stdout) == []
    assert "DTW" not in stdout  # every fold found: the distances are not needed
    res = _result(out)
    assert _numbers(res) == _numbers(base["res"])
    # a fold from the store brings its stored seconds, so even those are the first run's
    assert res["seconds"] == base["res"]["seconds"]
    assert [v["seconds"] for v in res["variants"].values()] == [
        v["seconds"] for v in base["res"]["variants"].values()
    ]

    # a damaged unit (bytes flipped on the disk) is no unit: that fold alone is computed
    from gesture_prims._files import Checkpoints

    unit = Checkpoints(out / ".checkpoints" / "recognition")._path("recognition fold s2")
    unit.write_bytes(unit.read_bytes()[:-100])
    rc, stdout, stderr = main_captured(recognise_args(base["data"], out))
    assert rc == 0, stderr
    assert _computed(stdout) == ["s2"]
    assert "DTW, 72 x 72 distances: up to date" in stdout
    assert _numbers(_result(out)) == _numbers(base["res"])


@pytest.mark.slow
def test_sigkill_after_a_fold_then_resume(base, tmp_path):
    """A run with a changed setting (every fold's key changes) into an OUT holding a
    finished run, killed after its first fold: the old outputs are untouched; the resume
    computes only the folds not finished, and gives a fresh run's numbers."""
    data, out = base["data"], tmp_path / "out"
    shutil.copytree(base["out"], out)
    outputs = _tree(out, skip=".checkpoints")
    inputs = _tree(data)
    changed = ["recognition.reject_scale=2.0"]
    proc = recognise_process(data, out, *changed, cwd=tmp_path)
    seen = read_until_fold(proc, "s1")
    if proc.poll() is not None:  # two folds and the outputs in the moment after the line
        proc.communicate(timeout=60)
        pytest.skip("the run finished before the kill could land (a starved test process)")
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert _computed("".join(seen))[:1] == ["s1"]
    assert _tree(out, skip=".checkpoints") == outputs  # nothing lost, nothing half-written
    assert not list(out.rglob("*.tmp"))

    resumed = subprocess.run(
        [sys.executable, "-m", "gesture_prims", *recognise_args(data, out, *changed)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert resumed.returncode == 0, resumed.stderr
    assert "Traceback" not in resumed.stderr
    assert sorted(_fold_lines(resumed.stdout)) == list(FOLDS)
    # the folds the kill interrupted or did not reach: s2 (unless it was saved in the
    # moment between its line and the kill) and s3, never s1
    computed = _computed(resumed.stdout)
    assert computed in (["s2", "s3"], ["s3"]), resumed.stdout
    assert "DTW, 72 x 72 distances: up to date" in resumed.stdout  # the band did not change

    fresh = tmp_path / "fresh"
    rc, stdout, stderr = main_captured(recognise_args(data, fresh, *changed))
    assert rc == 0, stderr
    assert _computed(stdout) == list(FOLDS)
    res = _result(out)
    assert _numbers(res) == _numbers(_result(fresh))
    assert res["settings"]["reject_scale"] == 2.0
    assert _numbers(res) != _numbers(base["res"])  # the setting reached the folds
    assert not list(tmp_path.rglob("*.tmp"))
    assert _tree(data) == inputs and sorted(p.name for p in tmp_path.iterdir()) == [
        "fresh",
        "out",
    ]  # nothing written outside --out


def _break(data: Path, how: str, good: bytes) -> None:
    raw = data / RAW
    if how == "corrupt":
        raw.write_bytes(
            np.random.default_rng(0).integers(0, 256, len(good), dtype=np.uint8).tobytes()
        )
    elif how == "truncate":
        raw.write_bytes(good[: len(good) * 2 // 5])
    elif how == "empty":
        raw.write_bytes(b"")
    elif how == "delete":
        shutil.rmtree(raw.parent)
    else:
        raise ValueError(how)


@pytest.mark.slow
def test_inputs_broken_and_fixed_between_runs(base, tmp_path):
    """Every fold whose data changed is computed again (every fold, when a subject is
    lost or changed: it is in the others' training sets), a fold whose data is as it
    was is taken from the store, and the numbers are those of the data used."""
    data, out = tmp_path / "set", tmp_path / "out"
    shutil.copytree(base["data"], data)
    shutil.copytree(base["out"], out)
    good = (data / RAW).read_bytes()
    member = str(data / RAW.parent)

    def run(how: str | None) -> tuple[int, str, list[str], dict]:
        if how == "restore":
            (data / RAW.parent).mkdir(exist_ok=True)
            if not (data / RAW.parent / "meta.json").exists():
                shutil.copy(base["data"] / RAW.parent / "meta.json", data / RAW.parent)
            (data / RAW).write_bytes(good)
        elif how is not None:
            _break(data, how, good)
        rc, stdout, stderr = main_captured(recognise_args(data, out))
        assert "Traceback" not in stderr
        return rc, stdout, stderr.strip().splitlines(), _result(out)

    # a corrupt recording: named, the others used, every remaining fold computed again
    rc, stdout, lines, corrupt = run("corrupt")
    assert rc == 1
    assert lines[0].startswith(f"skipped {member}: ") and len(lines) == 2
    assert lines[1].endswith(": 2 of 3 recordings used")
    assert sorted(_fold_lines(stdout)) == ["s1", "s3"] and _computed(stdout) == ["s1", "s3"]
    assert corrupt["subjects"] == ["s1", "s3"] and sum(corrupt["counts"].values()) == 48
    assert [Path(s["input"]).name for s in corrupt["skipped"]] == ["s2"]

    # emptied instead: another reason, the same data used, so the same folds: from the store
    rc, stdout, lines, empty = run("empty")
    assert rc == 1 and lines[0].startswith(f"skipped {member}: ") and len(lines) == 2
    assert sorted(_fold_lines(stdout)) == ["s1", "s3"] and _computed(stdout) == []
    assert _numbers(empty) == _numbers(corrupt)

    # fixed: s2's fold is as it was in the first run (its unit was never overwritten),
    # s1 and s3 are computed again (their training sets have s2 back)
    rc, stdout, lines, fixed = run("restore")
    assert rc == 0 and lines == []
    assert sorted(_fold_lines(stdout)) == list(FOLDS) and _computed(stdout) == ["s1", "s3"]
    assert _numbers(fixed) == _numbers(base["res"])

    # cut short: its frames are used (noted on stderr, exit 0 as for `run`): s2's
    # repetitions change, so every fold is computed again
    rc, stdout, lines, cut = run("truncate")
    assert rc == 0 and len(lines) == 1, lines
    assert lines[0].startswith(f"note {member}: raw.bin holds ") and "cut short" in lines[0]
    assert [Path(n["input"]).name for n in cut["notes"]] == ["s2"]
    assert _computed(stdout) == list(FOLDS)
    assert cut["subjects"] == list(FOLDS) and 48 < sum(cut["counts"].values()) < 72

    # deleted: named, the same numbers as the corrupt and the empty recording
    rc, stdout, lines, deleted = run("delete")
    assert rc == 1 and lines[0].startswith(f"skipped {member}: ") and len(lines) == 2
    assert _computed(stdout) == ["s1", "s3"]  # the store held the cut-short run's folds
    assert _numbers(deleted) == _numbers(corrupt)
    assert not list(out.rglob("*.tmp"))
