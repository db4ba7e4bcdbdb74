"""Faults in the middle of batch runs: corrupt, truncated, empty and deleted inputs, and a
SIGKILL, for `reprocess`, `recognise` and `run` over a folder. A run that is killed, or
that faults land in while it runs, is a real subprocess; the others go through the console
script's own function (`main`) in this process, which reuses its compiled programs.

Each bad unit (a recording of a set) is named on stderr with the reason, everything else is
processed and written, a set that lost a member says how many it used, the exit status is
1, nothing written before is lost or half-written, and a resumed run redoes only what
failed or changed. Tiny configs (greedy, k <= 3, N = 20, no figures) with the same shapes
in every run, so little compiles."""

import hashlib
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
from conftest import MSRC12

from gesture_prims._cli import main

TINY = [
    "primitives.k_max=2",
    'primitives.methods=["greedy"]',
    'primitives.densities=["none", "det"]',
    "primitives.exhaustive_k=0",
    "resampling.n=20",
    "output.figures=false",
]


def _cli(capsys, *args) -> types.SimpleNamespace:
    """`gesture-prims ARGS` in this process: its exit status, stdout and stderr
    (`returncode`, `stdout`, `stderr`)."""
    capsys.readouterr()  # what came before is not this command's
    code = main(list(args))
    captured = capsys.readouterr()
    return types.SimpleNamespace(returncode=code, stdout=captured.out, stderr=captured.err)


def _start_until(args: list[str], marker: str, ended: str) -> tuple[subprocess.Popen, str]:
    """`args` started as a subprocess, its stderr read a character at a time until
    `marker` appears: the process (still running, the rest of stderr unread) and the
    stderr read so far. Fails with `ended` and that stderr if it ends first."""
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = ""
    while marker not in seen:
        char = proc.stderr.read(1)
        assert char, f"{ended}: {seen}"
        seen += char
    return proc, seen


def _tree(folder: Path) -> dict[str, str]:
    """Every file under `folder` -> SHA-256 of its bytes."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _lines(stderr: str) -> list[str]:
    """The stderr lines, the progress bar's carriage returns taken out."""
    return [
        part.strip()
        for line in stderr.splitlines()
        for part in line.split("\r")
        if part.strip() and not part.startswith("[")
    ]


@pytest.fixture(scope="module")
def recording_set(tmp_path_factory) -> Path:
    """A simulated recording set: 3 subjects (s1-s3) x 8 gestures x 3 repetitions."""
    from gesture_prims.simulate import simulate_dataset

    out = tmp_path_factory.mktemp("sim") / "set"
    simulate_dataset(out, subjects=3, reps=3, seed=1)
    return out


def _corrupt(path: Path, seed: int = 0) -> None:
    path.write_bytes(
        np.random.default_rng(seed).integers(0, 256, path.stat().st_size, dtype=np.uint8).tobytes()
    )


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 5])


def _faults(inputs: Path) -> None:
    """The faults, one per recording set, each on subject s2's recording; in the MSRC-12
    folder (where there is one) one per file: a corrupt csv, a csv cut short mid-line, an
    empty tagstream, a deleted csv (its tagstream left alone)."""
    _corrupt(inputs / "c_corrupt" / "recordings" / "s2" / "raw.bin")
    _truncate(inputs / "d_truncated" / "recordings" / "s2" / "raw.bin")
    (inputs / "e_empty" / "recordings" / "s2" / "raw.bin").write_bytes(b"")
    shutil.rmtree(inputs / "f_deleted" / "recordings" / "s2")
    msrc = inputs / "h_msrc"
    if msrc.is_dir():
        _corrupt(msrc / "P2_2_1_p09.csv", 1)
        _truncate(msrc / "P2_2_3_p05.csv")
        (msrc / "P2_2_8_p25.tagstream").write_bytes(b"")
        (msrc / "P2_2_10_p09.csv").unlink()


@pytest.mark.slow
def test_reprocess_faults_mid_run_sigkill_and_resume(recording_set, tmp_path, capsys):
    from gesture_prims.io import save_dataset

    inputs = tmp_path / "inputs"
    for name in ("a_good", "c_corrupt", "d_truncated", "e_empty", "f_deleted"):
        shutil.copytree(recording_set, inputs / name)
    x = np.random.default_rng(0).normal(size=(2, 6, 20, 4)).cumsum(axis=2)
    save_dataset(inputs / "b_saved", x, ["a", "b"])
    save_dataset(inputs / "g_broken", x, ["a", "b"])
    npz = inputs / "g_broken" / "dataset.npz"
    npz.write_bytes(npz.read_bytes()[: npz.stat().st_size // 2])  # a dataset cut short
    msrc = MSRC12.is_dir()  # the shared MSRC-12 files, where this clone has them
    if msrc:
        (inputs / "h_msrc").mkdir()
        for f in MSRC12.iterdir():
            if f.suffix in (".csv", ".tagstream"):
                shutil.copy(f, inputs / "h_msrc" / f.name)
    n_in, n_bad = 6 + msrc, 3 + 4 * msrc
    out = tmp_path / "out"
    args = [
        sys.executable,
        "-m",
        "gesture_prims",
        "reprocess",
        str(inputs),
        "--out",
        str(out),
        *TINY,
    ]

    # 1. the faults land while the run is loading its first input
    proc, seen = _start_until(args, "loading a_good", "reprocess ended before loading")
    _faults(inputs)
    before = _tree(inputs)
    stdout, stderr = proc.communicate(timeout=300)
    stderr = seen + stderr
    assert proc.returncode == 1, stderr
    assert "Traceback" not in stderr
    assert f"{n_in} processed, 0 up to date, 1 failed, {n_bad} file(s) skipped" in stdout
    lines = _lines(stderr)
    for name in ("c_corrupt", "e_empty", "f_deleted"):
        member = str(inputs / name / "recordings" / "s2")
        assert sum(line.startswith(f"skipped {member}: ") for line in lines) == 1, lines
        assert f"{name}: 2 of 3 recordings used" in lines
    assert any(
        line.startswith(f"skipped {inputs / 'g_broken'}: ") and "npz" in line for line in lines
    )
    # the truncated recording's frames are used, and it is noted (no failure)
    cut = inputs / "d_truncated" / "recordings" / "s2"
    assert [line for line in lines if "d_truncated" in line] == [
        f"note {cut}: raw.bin holds {(cut / 'raw.bin').stat().st_size} of the "
        f"{json.loads((cut / 'meta.json').read_text())['n_bytes']} bytes meta.json records "
        "(cut short); the frames it holds are used"
    ]
    first = _tree(out)
    assert not [p for p in first if p.endswith(".tmp")]
    assert _tree(inputs) == before  # nothing written outside --out
    res = {p.name: json.loads((p / "results.json").read_text()) for p in out.iterdir()}
    assert (
        sorted(res)
        == ["a_good", "b_saved", "c_corrupt", "d_truncated", "e_empty", "f_deleted"]
        + ["h_msrc"] * msrc
    )
    if msrc:  # a file of a dataset is the unit
        reasons = {
            Path(line.split(":")[0].removeprefix("skipped ")).name: line
            for line in lines
            if line.startswith(f"skipped {inputs / 'h_msrc'}/")
        }
        assert sorted(reasons) == [
            "P2_2_10_p09.tagstream",
            "P2_2_1_p09.csv",
            "P2_2_3_p05.csv",
            "P2_2_8_p25.csv",
        ], lines
        assert "ASCII" in reasons["P2_2_1_p09.csv"] and "values" in reasons["P2_2_3_p05.csv"]
        assert "no csv" in reasons["P2_2_10_p09.tagstream"]
        assert "h_msrc: 8 of 12 files used" in lines
        r = res.pop("h_msrc")
        assert r["members"] == {"used": 8, "total": 12, "what": "files"}
        assert len(r["gestures"]) == 4 and all(len(g["subjects"]) == 2 for g in r["gestures"])
    reps = {name: sum(g["repetitions"] for g in r["gestures"]) for name, r in res.items()}
    assert reps["a_good"] == 72  # 3 subjects x 8 gestures x 3
    for name in ("c_corrupt", "e_empty", "f_deleted"):
        r = res[name]
        assert r["members"] == {"used": 2, "total": 3, "what": "recordings"}
        assert [Path(s["input"]).name for s in r["skipped"]] == ["s2"]
        assert all(g["subjects"] == ["s1", "s3"] for g in r["gestures"])
        assert reps[name] == 48
        assert "2 of 3 recordings used" in (out / name / "report.md").read_text()
    assert res["d_truncated"]["members"]["used"] == 3 and 48 < reps["d_truncated"] < 72
    # however s2 was lost, the set gives the same numbers without it
    assert (
        res["c_corrupt"]["gestures"] == res["e_empty"]["gestures"] == res["f_deleted"]["gestures"]
    )
    assert all(
        len(g["variants"]["greedy/det"]["error_curve"]) == 3 for g in res["a_good"]["gestures"]
    )

    # 2. the corrupt recording fixed, and the run that redoes its set killed (SIGKILL)
    # in the middle: after loading it, before writing anything
    shutil.copy(
        recording_set / "recordings" / "s2" / "raw.bin",
        inputs / "c_corrupt" / "recordings" / "s2" / "raw.bin",
    )
    proc, _ = _start_until(args, "loading d_truncated", "reprocess ended before it was killed")
    assert proc.poll() is None
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert _tree(out) == first  # nothing lost, nothing half-written

    # 3. the resume redoes only the set that changed, and retries the input that failed
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    fixed = _cli(capsys, *args[3:])
    assert fixed.returncode == 1, fixed.stderr
    assert (
        f"1 processed, {n_in - 1} up to date, 1 failed, {n_bad - 1} file(s) skipped" in fixed.stdout
    )
    lines = _lines(fixed.stderr)
    assert "e_empty: 2 of 3 recordings used" in lines  # named again on the resume
    assert any(line.startswith(f"skipped {inputs / 'g_broken'}: ") for line in lines)
    changed = {p.parent.name for p, t in stamps.items() if p.stat().st_mtime_ns != t}
    assert changed == {"c_corrupt"}
    r = json.loads((out / "c_corrupt" / "results.json").read_text())
    assert r["members"]["used"] == 3 and not r["skipped"]
    assert json.loads((out / "a_good" / "results.json").read_text())["gestures"] == r["gestures"]
    assert not list(out.rglob("*.tmp"))


def test_recognise_names_a_bad_recording_and_uses_the_others(recording_set, tmp_path, capsys):
    data = tmp_path / "set"
    shutil.copytree(recording_set, data)
    raw = data / "recordings" / "s2" / "raw.bin"
    raw.write_bytes(b"\xff\x00garbage" * 1000)
    out = tmp_path / "out"
    # k_max and table_k are only valid together (the default table_k is 6)
    args = [
        "recognise",
        str(data),
        "--out",
        str(out),
        "recognition.k_max=2",
        "recognition.table_k=2",
        'recognition.methods=["greedy"]',
        'recognition.densities=["none"]',
        "recognition.uniform=false",
        "recognition.trajectory=false",
        "--no-dtw",
        "--no-stream",
        "--no-open-set",
        "--no-figure",
        "--quiet",
        "resampling.n=20",
    ]
    proc = _cli(capsys, *args)
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines[0].startswith(f"skipped {data / 'recordings' / 's2'}: ")
    assert lines[1].endswith("2 of 3 recordings used") and len(lines) == 2
    res = json.loads((out / "recognition.json").read_text())
    assert res["subjects"] == ["s1", "s3"] and sum(res["counts"].values()) == 48
    assert [Path(s["input"]).name for s in res["skipped"]] == ["s2"]
    assert res["settings"]["k_max"] == res["settings"]["table_k"] == 2
    assert "## Inputs skipped (1)" in (out / "recognition.md").read_text()
    written = _tree(out)
    # every recording bad: one line, status 2, the outputs of the run before untouched
    for s in ("s1", "s3"):
        (data / "recordings" / s / "meta.json").write_text("")
    assert main(args) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "none of the 3 recording(s)" in lines[0], lines
    assert lines[0].startswith("gesture-prims recognise: error: ")
    assert _tree(out) == written


def test_run_over_a_folder_isolates_recordings_and_the_repetition_rule(
    recording_set, tmp_path, capsys
):
    """`run` on a recording set with two bad recordings of three: one subject's 3
    repetitions are too few for the "det" density (D + 1 = 5): an error naming a gesture
    and its count, unless primitives.allow_singular = true."""
    data = tmp_path / "set"
    shutil.copytree(recording_set, data)
    (data / "recordings" / "s1" / "raw.bin").write_bytes(b"")
    shutil.rmtree(data / "recordings" / "s3")
    config = tmp_path / "c.toml"
    config.write_text(f'[dataset]\nsource = "recordings"\npath = "{data}"\n')
    out = tmp_path / "out"
    proc = _cli(capsys, "run", str(config), "--out", str(out), *TINY)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no gesture has 5 or more repetitions (of 8)" in lines[0]
    assert "3 repetition(s) of 4 angles" in lines[0] and "allow_singular" in lines[0]
    assert not out.exists() or not (out / "results.json").exists()
    proc = _cli(
        capsys, "run", str(config), "--out", str(out), *TINY, "primitives.allow_singular=true"
    )
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert sorted(line.split(":")[0] for line in lines[:2]) == [
        f"skipped {data / 'recordings' / 's1'}",
        f"skipped {data / 'recordings' / 's3'}",
    ]
    assert lines[2] == f"{data}: 1 of 3 recordings used" and len(lines) == 3
    res = json.loads((out / "results.json").read_text())
    assert [g["repetitions"] for g in res["gestures"]] == [3] * 8
    assert res["members"] == {"used": 1, "total": 3, "what": "recordings"}
    assert "1 of 3 recordings used" in proc.stdout


def test_the_repetition_rule_in_the_pipeline():
    """Too few repetitions for the density is an `InputError` naming the gesture and the
    count (before any JAX call), or the gesture is named and left out."""
    import dataclasses

    from gesture_prims._config import Config, PrimitivesConfig
    from gesture_prims._errors import InputError
    from gesture_prims._pipeline import Repetitions, analyse, drop_unusable, min_repetitions
    from gesture_prims._stages import stage_params

    rng = np.random.default_rng(0)
    reps = Repetitions(
        ["a", "b"],
        [rng.normal(size=(r, 20, 4)) for r in (5, 4)],
        [["p"] * 5, ["p"] * 4],
        [[""] * 5, [""] * 4],
    )
    cfg = Config()
    with pytest.raises(
        InputError,
        match=r"gesture 'b': 4 repetition\(s\) of 4 angles; the "
        r"\"det\" density needs at least 5",
    ):
        analyse(reps, stage_params(cfg).stats, stage_params(cfg).placement)
    kept = drop_unusable(reps, stage_params(cfg).stats)
    assert kept.names == ["a"] and kept.skipped[0][0] == "gesture 'b'"
    singular = dataclasses.replace(cfg, primitives=PrimitivesConfig(allow_singular=True))
    diag = dataclasses.replace(cfg, primitives=PrimitivesConfig(densities=("none", "diag")))
    assert [min_repetitions(stage_params(c).stats, 4) for c in (cfg, singular, diag)] == [5, 2, 2]
    assert drop_unusable(reps, stage_params(singular).stats).names == ["a", "b"]


@pytest.mark.slow
def test_reprocess_killed_while_writing_and_an_output_that_cannot_be_written(tmp_path, capsys):
    """SIGKILL as soon as the first results.json lands (the write loop), with one input's
    output folder blocked by a file: every output is whole or absent, the blocked input
    is named and the others written, and each resume writes only what is missing."""
    import time

    from gesture_prims.io import save_dataset

    inputs, out = tmp_path / "inputs", tmp_path / "out"
    rng = np.random.default_rng(3)
    names = [f"set{i}" for i in range(8)]
    for name in names:
        save_dataset(inputs / name, rng.normal(size=(2, 6, 20, 4)).cumsum(axis=2), ["a", "b"])
    out.mkdir()
    (out / "set5").write_text("not a folder")  # the output folder's name is taken
    args = [
        sys.executable,
        "-m",
        "gesture_prims",
        "reprocess",
        str(inputs),
        "--out",
        str(out),
        *TINY,
    ]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    while proc.poll() is None and not list(out.glob("*/results.json")):
        time.sleep(0.0005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    whole = [p.parent.name for p in out.glob("*/results.json")]
    assert whole, "killed before the first output was written"
    print(f"\nkilled with {len(whole)} of 7 outputs written")
    for name in whole:  # a results.json there is whole, and its report.md is there too
        res = json.loads((out / name / "results.json").read_text())
        assert res["input"] == name and len(res["gestures"]) == 2
        assert (out / name / "report.md").is_file()
    assert not [
        p
        for p in out.glob("*/*")
        if p.name not in ("results.json", "report.md") and not p.name.endswith(".tmp")
    ]

    resumed = _cli(capsys, *args[3:])
    assert resumed.returncode == 1 and "Traceback" not in resumed.stderr, resumed.stderr
    blocked = [line for line in _lines(resumed.stderr) if line.startswith("failed ")]
    assert blocked == [f"failed {out / 'set5'}: " + blocked[0].split(": ", 1)[1]]
    assert "cannot write the outputs" in blocked[0]
    assert f"{7 - len(whole)} processed, {len(whole)} up to date, 1 failed" in resumed.stdout, (
        resumed.stdout
    )
    assert sorted(p.parent.name for p in out.glob("*/results.json")) == [
        n for n in names if n != "set5"
    ]
    assert not list(out.rglob("*.tmp"))

    (out / "set5").unlink()
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    last = _cli(capsys, *args[3:])
    assert last.returncode == 0, last.stderr
    assert "1 processed, 7 up to date, 0 failed" in last.stdout, last.stdout
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())  # nothing rewritten
    assert json.loads((out / "set5" / "results.json").read_text())["input"] == "set5"
