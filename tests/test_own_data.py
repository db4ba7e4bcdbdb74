"""One's own data: CSV angle files with a manifest, BVH folders, `gesture-prims dataset
build`, `reprocess` on such folders, and the provenance every report names.

The README section "Your own recordings" is run as written: its fenced blocks are read
from README.md; the test writes files of the layout the section shows and runs its
`gesture-prims` command lines.
"""

import hashlib
import json
import re
import shlex
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from test_bvh import RATE, _gesture_frames, write_bvh

from gesture_prims import csv_dataset
from gesture_prims._cli import main
from gesture_prims._errors import InputError
from gesture_prims._reprocess import find_inputs
from gesture_prims.io import load_dataset, own_data_kind, read_angle_csv

README = Path(__file__).resolve().parent.parent / "README.md"
SECTION = "## Your own recordings"
HEADER = "time,elevation,azimuth,twist,flexion"
FAST = [
    "primitives.k_max=3",
    "primitives.methods=['greedy']",
    "primitives.exhaustive_k=0",
    "primitives.densities=['none']",
    "output.figures=false",
    "resampling.n=30",  # the canonical test size (tests/conftest.py)
]


def _cycle(rng, amp=70.0, dur=1.2, rate=50.0):
    """One repetition from the hanging arm and back: `(times (T,), angles (T, 4))`."""
    t = np.arange(int(dur * rate) + 1) / rate
    b = 0.5 * (1 - np.cos(2 * np.pi * t / dur))
    s = rng.uniform(0.85, 1.15, 4)
    return t, np.stack(
        [-90 + amp * s[0] * b, 5 + 10 * s[1] * b, 10 + 20 * s[2] * b, 40 * s[3] * b], axis=1
    )


def _recording(rng, reps, amp=70.0, rest=1.0, rate=50.0):
    """Rest, then `reps` repetitions each followed by rest: `(times, angles)`."""
    still = np.arange(int(rest * rate)) / rate
    rest_pose = np.array([-90.0, 5.0, 10.0, 0.0])
    ts, xs, t0 = [still], [np.tile(rest_pose, (still.size, 1))], rest
    for _ in range(reps):
        t, x = _cycle(rng, amp, rate=rate)
        ts += [t0 + t[:-1], t0 + t[-1] + 1 / rate + still]
        xs += [x[:-1], np.tile(rest_pose, (still.size, 1))]
        t0 += t[-1] + 1 / rate + rest
    return np.concatenate(ts), np.concatenate(xs)


def _write_csv(path, times, angles, header=HEADER):
    lines = [header] + [
        ",".join(f"{v:.5f}" for v in (t, *a)) for t, a in zip(times, angles, strict=True)
    ]
    Path(path).write_text("\n".join(lines) + "\n")
    return path


def _folder(tmp_path, seed=0):
    """wave: 3 files of one repetition (alice) and a recording of 3 (bob); raise: 2 files."""
    rng = np.random.default_rng(seed)
    d = tmp_path / "mine"
    d.mkdir()
    rows = ["file,gesture,subject,repetition"]
    for r in (1, 2, 3):
        _write_csv(d / f"a{r}.csv", *_cycle(rng))
        rows.append(f"a{r}.csv,wave,alice,{r}")
    _write_csv(d / "bob.csv", *_recording(rng, 3))
    rows.append("bob.csv,wave,bob,")
    for r in (1, 2):
        _write_csv(d / f"r{r}.csv", *_cycle(rng, amp=85.0))
        rows.append(f"r{r}.csv,raise,carol,{r}")
    (d / "manifest.csv").write_text("\n".join(rows) + "\n")
    return d


def _sha256_folder(folder: Path) -> str:
    """The documented folder hash, with hashlib: the sha256sum lines of its files."""
    lines = []
    for f in sorted(
        (p for p in folder.rglob("*") if p.is_file()),
        key=lambda p: p.relative_to(folder).as_posix().encode(),
    ):
        lines.append(
            f"{hashlib.sha256(f.read_bytes()).hexdigest()}  {f.relative_to(folder).as_posix()}\n"
        )
    return hashlib.sha256("".join(lines).encode()).hexdigest()


# --- the format -----------------------------------------------------------------------


def test_csv_folder_of_repetitions_and_a_recording(tmp_path):
    d = _folder(tmp_path)
    ds = csv_dataset(d, n=30)
    assert ds.names == ("wave", "raise")
    assert ds.counts.tolist() == [6, 2]
    assert ds.X.shape == (2, 6, 30, 4) and ds.limbs == ("right_arm",)
    assert ds.meta["extra"]["source"] == "CSV"
    rows = [r for r in ds.manifest if r.gesture == "wave"]
    assert [(r.source, r.subject, r.repetition) for r in rows] == [
        ("a1.csv", "alice", 1),
        ("a2.csv", "alice", 2),
        ("a3.csv", "alice", 3),
        ("bob.csv", "bob", 1),
        ("bob.csv", "bob", 2),
        ("bob.csv", "bob", 3),
    ]
    # a file of one repetition is taken whole: its first and last frame, and in between
    # the resampled curve follows the file (linear interpolation of 50 Hz frames)
    table = read_angle_csv(d / "a2.csv")
    assert rows[1].start == 0 and rows[1].stop == table.times.size
    x = ds.repetitions("wave")[1]
    u = np.linspace(table.times[0], table.times[-1], 30)
    ref = np.stack([np.interp(u, table.times, table.angles[:, j]) for j in range(4)], 1)
    np.testing.assert_allclose(x[[0, -1]], table.angles[[0, -1]], atol=1e-6)
    np.testing.assert_allclose(x, ref, atol=0.5)
    # the recording's three repetitions are found around the true ones (50 rest frames,
    # 60 moving, 50 rest, ...), each a raise of 50-80 degrees
    bob = [(r.start, r.stop) for r in rows[3:]]
    for k, (a, b) in enumerate(bob):
        true_a = 50 + k * 110
        assert abs(a - true_a) <= 10 and abs(b - (true_a + 60)) <= 10
    assert np.all(np.ptp(ds.repetitions("wave")[3:, :, 0], axis=1) > 50)


def test_limbs_come_from_the_header_in_any_column_order(tmp_path):
    rng = np.random.default_rng(1)
    d = tmp_path / "legs"
    d.mkdir()
    names = [
        "left_leg.flexion",
        "left_leg.elevation",
        "left_leg.azimuth",
        "left_leg.twist",
        "right_arm.elevation",
        "right_arm.azimuth",
        "right_arm.twist",
        "right_arm.flexion",
    ]
    rows = ["file,gesture,subject,repetition"]
    for r in (1, 2):
        t, arm = _cycle(rng)
        leg = arm[:, [3, 0, 1, 2]] * 0.5  # flexion, elevation, azimuth, twist
        _write_csv(d / f"k{r}.csv", t, np.concatenate([leg, arm], 1), "time," + ",".join(names))
        rows.append(f"k{r}.csv,kick,s,{r}")
    (d / "manifest.csv").write_text("\n".join(rows) + "\n")
    table = read_angle_csv(d / "k1.csv")
    assert table.limbs == ("right_arm", "left_leg")
    raw = np.loadtxt(d / "k1.csv", delimiter=",", skiprows=1)
    # the package's order: right_arm's four, then left_leg's elevation, azimuth, twist, flexion
    np.testing.assert_array_equal(table.angles, raw[:, [5, 6, 7, 8, 2, 3, 4, 1]])
    ds = csv_dataset(d, n=30)
    assert ds.limbs == ("right_arm", "left_leg") and ds.X.shape == (1, 2, 30, 8)
    leg_only = csv_dataset(d, n=30, limbs="left_leg")
    np.testing.assert_allclose(leg_only.X[0], ds.X[0][..., 4:])
    with pytest.raises(InputError, match=r"k1.csv: line 1: holds the limbs.*left_arm"):
        csv_dataset(d, n=30, limbs="left_arm")


def _bad_case(d: Path, case: str):
    """Break the folder of `_folder` one way; returns what the error must say."""
    if case == "header":
        text = (d / "a2.csv").read_text().replace("twist", "roll", 1)
        (d / "a2.csv").write_text(text)
        return r"a2\.csv: line 1: column 4 is 'roll'; expected 'time' first"
    if case == "time header":
        text = (d / "a2.csv").read_text().replace("time", "t", 1)
        (d / "a2.csv").write_text(text)
        return r"a2\.csv: line 1: header .*expected 'time' \(seconds\) first"
    if case == "cell":
        lines = (d / "a2.csv").read_text().splitlines()
        lines[4] = lines[4].rsplit(",", 1)[0] + ",n/a"
        (d / "a2.csv").write_text("\n".join(lines) + "\n")
        return r"a2\.csv: line 5: column 'flexion' is 'n/a'; expected a finite number \(degrees\)"
    if case == "cells":
        lines = (d / "a2.csv").read_text().splitlines()
        lines[6] += ",1.0"
        (d / "a2.csv").write_text("\n".join(lines) + "\n")
        return r"a2\.csv: line 7: 6 cells; expected 5"
    if case == "time":
        lines = (d / "a2.csv").read_text().splitlines()
        lines[3], lines[4] = lines[4], lines[3]
        (d / "a2.csv").write_text("\n".join(lines) + "\n")
        return (
            r"a2\.csv: line 5: time 0\.04 s is not after 0\.06 s on line 4; expected "
            r"strictly increasing"
        )
    if case == "rows":
        (d / "a2.csv").write_text("\n".join((d / "a2.csv").read_text().splitlines()[:4]))
        return r"a2\.csv: 3 frame line\(s\) after the header; expected at least 4"
    if case == "missing":
        (d / "a2.csv").unlink()
        return r"manifest\.csv: line 3: names a2\.csv, which is not in the folder"
    if case == "unnamed":
        shutil.copy(d / "a2.csv", d / "extra.csv")
        return r"extra\.csv: not named in .*manifest\.csv; expected a row for every CSV file"
    if case == "manifest":
        (d / "manifest.csv").write_text("file,gesture,take\na1.csv,wave,1\n")
        return r"manifest\.csv: line 1: header \['file', 'gesture', 'take'\]; expected"
    raise AssertionError(case)


BAD = ["header", "time header", "cell", "cells", "time", "rows", "missing", "unnamed", "manifest"]


@pytest.mark.parametrize("case", BAD)
def test_bad_files_name_the_file_the_line_and_what_was_expected(tmp_path, case):
    d = _folder(tmp_path)
    match = _bad_case(d, case)
    with pytest.raises(InputError, match=match):
        csv_dataset(d, n=30)


@pytest.mark.parametrize("case", ["header", "cell", "time", "rows", "missing", "unnamed"])
def test_cli_bad_file_is_one_line_and_status_2(tmp_path, capsys, case):
    d = _folder(tmp_path)
    match = _bad_case(d, case)
    out = tmp_path / "ds"
    assert main(["dataset", "build", str(d), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert err.startswith("gesture-prims dataset: error: ") and re.search(match, err)
    assert not out.exists() and not list(tmp_path.glob(".ds.*"))


def test_skip_bad_names_each_file_and_uses_the_others(tmp_path, capsys):
    d = _folder(tmp_path)
    _bad_case(d, "cell")
    shutil.copy(d / "r1.csv", d / "stray.csv")
    out = tmp_path / "ds"
    assert main(["dataset", "build", str(d), "--out", str(out), "--skip-bad", "--n", "30"]) == 1
    err = capsys.readouterr().err.splitlines()
    assert any(re.match(r"skipped .*a2\.csv: line 5: column 'flexion'", e) for e in err)
    assert any(re.match(r"skipped .*stray\.csv: not named", e) for e in err)
    ds = load_dataset(out)
    assert ds.counts.tolist() == [5, 2] and ds.X.shape[2] == 30
    assert "a2.csv" not in {r.source for r in ds.manifest}


def test_dataset_build_replaces_a_dataset_but_no_other_folder(tmp_path, capsys):
    d = _folder(tmp_path)
    out = tmp_path / "ds"
    assert main(["dataset", "build", str(d), "--out", str(out), "--n", "30"]) == 0
    line = capsys.readouterr().out
    assert "2 gestures, 8 repetitions (wave 6, raise 2) from csv" in line
    meta = json.loads((out / "meta.json").read_text())
    assert meta["extra"]["input"] == {
        "source": "csv",
        "path": str(d.resolve()),
        "sha256": _sha256_folder(d),
    }
    assert main(["dataset", "build", str(d), "--out", str(out), "--n", "25"]) == 0
    assert load_dataset(out).X.shape[2] == 25
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "mine"]
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    assert main(["dataset", "build", str(d), "--out", str(other)]) == 2
    assert "holds files but no dataset" in capsys.readouterr().err
    assert [p.name for p in other.iterdir()] == ["keep.txt"]


def test_folder_kinds(tmp_path):
    d = _folder(tmp_path)
    bvh = tmp_path / "bvh"
    bvh.mkdir()
    write_bvh(bvh / "take.bvh", _gesture_frames("front", 2)[0], frame_time=1 / RATE)
    labelled = tmp_path / "labelled"
    labelled.mkdir()
    write_bvh(labelled / "t.bvh", _gesture_frames("front", 2)[0], frame_time=1 / RATE)
    (labelled / "manifest.csv").write_text("file,gesture\nt.bvh,front\n")
    fastrak = tmp_path / "set"
    fastrak.mkdir()
    (fastrak / "manifest.csv").write_text("subject,gesture,repetition,source\n")
    assert [own_data_kind(p) for p in (d, bvh, labelled, fastrak, bvh / "take.bvh")] == [
        "csv",
        "bvh",
        "bvh",
        None,
        "bvh",
    ]
    assert find_inputs(tmp_path) == [
        ("bvh", bvh),
        ("bvh", labelled),
        ("csv", d),
        ("recordings", fastrak),
    ]


# --- reprocess and provenance -------------------------------------------------------------


def test_reprocess_a_csv_folder_names_a_bad_file_and_the_provenance(tmp_path, capsys):
    d = _folder(tmp_path)
    _bad_case(d, "time")
    out = tmp_path / "out"
    assert main(["reprocess", str(d), "--out", str(out), *FAST]) == 1
    err = capsys.readouterr().err
    assert re.search(r"skipped .*a2\.csv: line 5: time 0\.04 s is not after", err)
    res = json.loads((out / "mine" / "results.json").read_text())
    assert {g["name"]: g["repetitions"] for g in res["gestures"]} == {"wave": 5, "raise": 2}
    assert res["config"] == "defaults"
    assert res["data"] == {"source": "csv", "path": str(d.resolve()), "sha256": _sha256_folder(d)}
    assert res["members"] == {"used": 5, "total": 6, "what": "files"}
    report = (out / "mine" / "report.md").read_text().splitlines()
    assert report[2].startswith(
        f"Config: `defaults`; data source `csv`, input `{d.resolve()}` "
        f"(SHA-256 `{_sha256_folder(d)}`)"
    )


def test_run_names_its_config_and_input(tmp_path):
    d = _folder(tmp_path)
    assert main(["dataset", "build", str(d), "--out", str(tmp_path / "ds"), "--n", "30"]) == 0
    cfg = tmp_path / "c.toml"
    cfg.write_text('[dataset]\nsource = "dataset"\npath = "ds"\n')
    assert main(["run", str(cfg), "--out", str(tmp_path / "run"), *FAST]) == 0
    res = json.loads((tmp_path / "run" / "results.json").read_text())
    ds = (tmp_path / "ds").resolve()
    assert res["config"] == str(cfg.resolve())
    assert res["data"] == {"source": "dataset", "path": str(ds), "sha256": _sha256_folder(ds)}
    first = (tmp_path / "run" / "report.md").read_text().splitlines()[2]
    assert first.startswith(
        f"Config: `{cfg.resolve()}`; data source `dataset`, input `{ds}` "
        f"(SHA-256 `{_sha256_folder(ds)}`);"
    )


# --- the README section, as written ---------------------------------------------------------


def _section():
    """`(None, language, body)` of every fenced block of the section."""
    text = README.read_text()
    assert SECTION in text, f"README.md has no section {SECTION!r}"
    text = text.split(SECTION, 1)[1].split("\n## ", 1)[0]  # up to the next section
    return [
        (None, lang, body) for lang, body in re.findall(r"```(\w+)\n(.*?)```", text, flags=re.S)
    ]


def _commands(blocks, *starts):
    """The `gesture-prims` command lines of the sh blocks whose first command is one of
    `starts`, in order."""
    out = []
    for _, lang, body in blocks:
        lines = [x for x in body.splitlines() if x.startswith("gesture-prims ")]
        if lang == "sh" and lines and any(lines[0].startswith(s) for s in starts):
            out += lines
    return out


def _run_line(line: str) -> int:
    argv = shlex.split(line)
    assert argv[0] == "gesture-prims"
    return main(argv[1:])


@pytest.mark.slow  # two builds, a run and two reprocess runs: about 40 s of CPU
def test_readme_section_csv_and_bvh_examples_run_as_written(tmp_path, monkeypatch):
    blocks = _section()
    csvs = [body for _, lang, body in blocks if lang == "csv"]
    manifest, sample, bvh_manifest = csvs[0], csvs[1], csvs[2]
    config = next(body for _, lang, body in blocks if lang == "toml")
    assert manifest.startswith("file,gesture,subject,repetition\n")
    monkeypatch.chdir(tmp_path)
    Path("my_config.toml").write_text(config)

    # the CSV example: the manifest as shown, each file with the header shown, synthetic
    # frames (a file of one repetition per numbered row, a recording of 3 otherwise)
    rng = np.random.default_rng(3)
    header = sample.splitlines()[0]
    shown = np.array([[float(c) for c in x.split(",")] for x in sample.splitlines()[1:]])
    assert shown.shape[1] == 5 and np.all(np.diff(shown[:, 0]) > 0)
    src = Path("my_recordings")
    src.mkdir()
    (src / "manifest.csv").write_text(manifest)
    expected: dict[str, int] = {}
    for row in manifest.splitlines()[1:]:
        file, gesture, _, number = row.split(",")
        data = _cycle(rng) if number else _recording(rng, 3)
        _write_csv(src / file, *data, header=header)
        expected[gesture] = expected.get(gesture, 0) + (1 if number else 3)
    lines = _commands(
        blocks, "gesture-prims dataset build my_recordings", "gesture-prims reprocess my_recordings"
    )
    assert [x.split()[1] for x in lines] == ["dataset", "run", "reprocess"]
    for line in lines:
        assert _run_line(line) == 0, line
    ds = load_dataset("my_dataset")
    assert dict(zip(ds.names, ds.counts.tolist(), strict=True)) == expected
    cfg = str(Path("my_config.toml").resolve())
    for out, source, data in (
        ("my_run", "dataset", "my_dataset"),
        ("my_reprocessed/my_recordings", "csv", "my_recordings"),
    ):
        res = json.loads((Path(out) / "results.json").read_text())
        sha = _sha256_folder(Path(data))
        assert res["config"] == cfg
        assert res["data"] == {"source": source, "path": str(Path(data).resolve()), "sha256": sha}
        assert {g["name"]: g["repetitions"] for g in res["gestures"]} == expected
        first = (Path(out) / "report.md").read_text().splitlines()[2]
        assert first.startswith(
            f"Config: `{cfg}`; data source `{source}`, input "
            f"`{Path(data).resolve()}` (SHA-256 `{sha}`)"
        )
    # the shell line of the section gives the same hash
    hash_line = next(
        x for _, lang, body in blocks if lang == "sh" for x in body.splitlines() if "sha256sum" in x
    )
    if shutil.which("sha256sum") and shutil.which("find"):
        printed = subprocess.run(
            ["bash", "-c", hash_line], capture_output=True, text=True, check=True
        ).stdout.split()[0]
        assert printed == _sha256_folder(Path("my_dataset"))

    # the BVH example: the manifest as shown; wave files raise the arm forward, the
    # others sideways, 3 repetitions each
    bvh = Path("my_bvh")
    bvh.mkdir()
    (bvh / "manifest.csv").write_text(bvh_manifest)
    expected = {}
    for row in bvh_manifest.splitlines()[1:]:
        file, gesture = row.split(",")[:2]
        kind = "front" if gesture == "wave" else "side"
        write_bvh(bvh / file, _gesture_frames(kind, 3)[0], frame_time=1 / RATE)
        expected[gesture] = expected.get(gesture, 0) + 3
    lines = _commands(blocks, "gesture-prims dataset build my_bvh")
    assert [x.split()[1] for x in lines] == ["dataset", "reprocess"]
    for line in lines:
        assert _run_line(line) == 0, line
    ds = load_dataset("my_bvh_dataset")
    assert dict(zip(ds.names, ds.counts.tolist(), strict=True)) == expected
    res = json.loads(Path("my_bvh_reprocessed/my_bvh/results.json").read_text())
    assert res["data"] == {
        "source": "bvh",
        "path": str(bvh.resolve()),
        "sha256": _sha256_folder(bvh),
    }
    assert {g["name"]: g["repetitions"] for g in res["gestures"]} == expected
