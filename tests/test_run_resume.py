"""`gesture-prims run` resumes: each (variant, gesture)'s primitives are kept as soon as
placed, so a rerun places only what it lacks (a SIGKILL of a real subprocess, a fixed
file). Every run that is not killed goes through the console script's own function
(`main`) in this process, so the runs after the first reuse its compiled programs.

The unit is a gesture of a variant: an MSRC-12 file holds one gesture of one person, so a
bad file changes one gesture's mean and a fixed one is placed again alone. A resumed run's
results.json has the numbers of a fresh run's."""

import json
import os
import shutil
import signal
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from conftest import MSRC12, needs_msrc12

from gesture_prims._cli import main

SMALL = [
    "primitives.k_max=2",
    'primitives.methods=["greedy", "local"]',
    'primitives.densities=["none", "det"]',
    "primitives.exhaustive_k=0",
    "resampling.n=20",
    "output.figures=false",
]
VARIANTS = ["greedy/none", "local/none", "greedy/det", "local/det"]


def _run(capsys, config: Path, out: Path, *extra) -> types.SimpleNamespace:
    """`gesture-prims run CONFIG --out OUT` with `SMALL` and `extra` in this process:
    its exit status, stdout and stderr (`returncode`, `stdout`, `stderr`)."""
    capsys.readouterr()  # what came before is not this run's
    code = main(["run", str(config), "--out", str(out), *SMALL, *extra])
    captured = capsys.readouterr()
    return types.SimpleNamespace(returncode=code, stdout=captured.out, stderr=captured.err)


def _steps(stdout: str) -> dict[str, str]:
    """Each variant's progress line: variant -> what follows the name up to the colon."""
    steps = {}
    for line in stdout.splitlines():
        head = line.strip().split(":")[0]
        name = head.split(" ")[0]
        if name in VARIANTS:
            steps[name] = head[len(name) :].strip()
    return steps


def _numbers(out: Path) -> dict:
    """results.json without what depends on the clock or the run: every placed number."""
    res = json.loads((out / "results.json").read_text())
    return {
        "gestures": res["gestures"],
        "skipped": [s["input"] for s in res["skipped"]],
        "members": res["members"],
        "N": res["N"],
    }


pytestmark = needs_msrc12  # every test copies the shared recordings (`msrc12`)


@pytest.fixture
def msrc12(tmp_path) -> Path:
    data = tmp_path / "msrc12"
    shutil.copytree(MSRC12, data)
    return data


def _config(tmp_path: Path, data: Path) -> Path:
    config = tmp_path / "c.toml"
    config.write_text(f'[dataset]\nsource = "msrc12"\npath = "{data}"\n')
    return config


@pytest.mark.slow
def test_a_fixed_file_places_its_gesture_again_and_nothing_else(msrc12, tmp_path, capsys):
    config = _config(tmp_path, msrc12)
    bad = msrc12 / "P2_2_1_p09.csv"
    good = bad.read_bytes()
    bad.write_bytes(np.random.default_rng(0).integers(0, 256, len(good), np.uint8).tobytes())
    # and one fault in each other gesture: cut short mid-line, an empty tagstream, a csv
    # deleted (its tagstream left alone)
    cut = msrc12 / "P2_2_3_p05.csv"
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size * 2 // 5])
    (msrc12 / "P2_2_8_p25.tagstream").write_bytes(b"")
    (msrc12 / "P2_2_10_p09.csv").unlink()
    out = tmp_path / "out"
    first = _run(capsys, config, out)
    assert first.returncode == 1, first.stderr
    assert "Traceback" not in first.stderr
    named = {
        line.split(": ")[0].removeprefix("skipped ")
        for line in first.stderr.splitlines()
        if line.startswith("skipped ")
    }
    assert named == {
        str(msrc12 / f)
        for f in ("P2_2_1_p09.csv", "P2_2_3_p05.csv", "P2_2_8_p25.csv", "P2_2_10_p09.tagstream")
    }, first.stderr
    assert "P2_2_8_p25.tagstream: expected the header" in first.stderr
    assert f"{msrc12}: 8 of 12 files used" in first.stderr
    assert _steps(first.stdout) == dict.fromkeys(VARIANTS, "")  # everything placed
    checkpoints = sorted((out / ".checkpoints" / "run").iterdir())
    assert len(checkpoints) == 4 * 4  # 4 gestures x 4 variants
    before = _numbers(out)

    # the same inputs again: nothing placed, the same numbers
    again = _run(capsys, config, out)
    assert again.returncode == 1, again.stderr
    assert _steps(again.stdout) == dict.fromkeys(VARIANTS, "(up to date)")
    assert _numbers(out) == before
    res = json.loads((out / "results.json").read_text())
    assert all(v["seconds"] == 0.0 for v in res["variants"].values())

    # the file fixed: its gesture (one of four) is placed again, the others are kept
    bad.write_bytes(good)
    fixed = _run(capsys, config, out)
    assert fixed.returncode == 1, fixed.stderr  # the other three faults stay
    assert _steps(fixed.stdout) == dict.fromkeys(
        VARIANTS, "(1 of 4 gestures placed, the others kept)"
    )
    resumed = _numbers(out)
    assert len(resumed["skipped"]) == 3 and resumed != before
    # one gesture changed (it has the fixed file's repetitions back), three are as before
    changed = [g for g in resumed["gestures"] if g not in before["gestures"]]
    assert len(changed) == 1 and len(resumed["gestures"]) == len(before["gestures"]) == 4
    old = [g for g in before["gestures"] if g["name"] == changed[0]["name"]]
    assert changed[0]["repetitions"] > old[0]["repetitions"]
    fresh = tmp_path / "fresh"
    assert _run(capsys, config, fresh).returncode == 1
    assert _numbers(fresh) == resumed
    assert not [p for p in out.rglob("*.tmp")]


@pytest.mark.slow
def test_a_run_killed_mid_way_resumes_with_the_variants_it_lacks(msrc12, tmp_path, capsys):
    config = _config(tmp_path, msrc12)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "gesture_prims", "run", str(config), "--out", str(out), *SMALL],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    seen = []
    while not any(line.strip().startswith("local/none:") for line in seen):
        line = proc.stdout.readline()
        assert line, f"run ended before it was killed: {seen} {proc.stderr.read()}"
        seen.append(line)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "results.json").exists()  # killed before its commit point
    # what the kill interrupted: at most the variant after local/none half-kept
    done = _steps("".join(seen))
    assert list(done)[:2] == ["greedy/none", "local/none"]

    resumed = _run(capsys, config, out)
    assert resumed.returncode == 0, resumed.stderr
    steps = _steps(resumed.stdout)
    assert steps["greedy/none"] == steps["local/none"] == "(up to date)"
    assert steps["local/det"] == ""  # not reached before the kill: placed whole
    assert not [p for p in out.rglob("*.tmp")]
    fresh = tmp_path / "fresh"
    assert _run(capsys, config, fresh).returncode == 0
    assert _numbers(out) == _numbers(fresh)


def test_a_changed_setting_is_placed_again(msrc12, tmp_path, capsys):
    """The key holds every setting the placement reads: another boundary (not-a-knot, not
    the default natural) is not served from the store."""
    config = _config(tmp_path, msrc12)
    out = tmp_path / "out"
    assert _run(capsys, config, out, 'primitives.methods=["greedy"]').returncode == 0
    other = _run(
        capsys, config, out, 'primitives.methods=["greedy"]', 'primitives.boundary="not-a-knot"'
    )
    assert other.returncode == 0, other.stderr
    steps = _steps(other.stdout)
    assert steps == {"greedy/none": "", "greedy/det": ""}
    fresh = tmp_path / "fresh"
    assert (
        _run(
            capsys,
            config,
            fresh,
            'primitives.methods=["greedy"]',
            'primitives.boundary="not-a-knot"',
        ).returncode
        == 0
    )
    assert _numbers(out) == _numbers(fresh)
