"""Config validation, `gesture-prims run` (results.json schema), and `reprocess`.

The runs go through the console script's own function (`main`) in this process, so each
compiled program serves every later run of the worker; real processes only where the
process is the point (an exit status as a shell sees it, devices set at start-up)."""

import contextlib
import io
import json
import math
import re
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from conftest import MSRC12, needs_msrc12

from gesture_prims._cli import main
from gesture_prims._config import ConfigError, apply_overrides, config_to_toml, load_config

SMALL = [
    "dataset.subjects=2",
    "dataset.reps=3",
    "primitives.k_max=4",
    "primitives.exhaustive_k=1",
    "primitives.n_starts=2",
    "resampling.n=30",
]


def _cli(*args, timeout=600):
    """`gesture-prims ARGS` as a real process."""
    return subprocess.run(
        [sys.executable, "-m", "gesture_prims", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _main(*args) -> types.SimpleNamespace:
    """`gesture-prims ARGS` in this process: its exit status, stdout and stderr
    (`returncode`, `stdout`, `stderr`), as `_cli` gives them."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return types.SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())


def test_paper_config_mirrors_the_paper():
    cfg = load_config("configs/paper.toml")
    assert (cfg.dataset.subjects, cfg.dataset.reps, cfg.primitives.k_max) == (3, 10, 10)
    assert set(cfg.primitives.densities) == {"none", "det"}
    assert set(cfg.primitives.methods) == {"greedy", "local", "gradient"}
    assert load_config("configs/msrc12.toml").dataset.source == "msrc12"


@pytest.mark.parametrize(
    "text,words",
    [
        ("[dataset]\nsubjectz = 3\n", "[dataset] subjectz: unknown key"),
        ("[primitives]\nk_max = 'ten'\n", "[primitives] k_max: expected an integer"),
        ("[primitives]\nmethods = ['greedy', 'simplex']\n", "expected one of"),
        ("[primitives]\nweights = [0.5, 0.5, 0.5, 0.5]\n", "summing to 1"),
        ("[plots]\nx = 1\n", "[plots]: unknown table"),
        ("[segmentation]\nstart_sped = 3.0\n", "[segmentation] start_sped: unknown key"),
        ("[output]\nfigures = 1\n", "expected true or false"),
        ("[dataset]\nside = 'left'\n", 'replaced by limbs, e.g. limbs = ["left_arm"]'),
        ("[dataset]\nlimbs = ['right_arm', 'tail']\n", "expected one of"),
        (
            "[dataset]\nsource = 'msrc12'\npath = 'x'\nlimbs = ['right_arm', 'left_arm']\n"
            "[primitives]\nweights = [0.25, 0.25, 0.25, 0.25]\n",
            "expected 8 non-negative weights",
        ),
        ("not toml at all", "not valid TOML"),
    ],
)
def test_config_errors_name_the_key_and_the_file(tmp_path, text, words):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert words in str(info.value) and str(path) in str(info.value)


def test_overrides_use_the_same_validation(tmp_path):
    cfg = load_config(
        "configs/paper.toml",
        [
            "primitives.k_max=6",
            "dataset.source=msrc12",
            "dataset.path=somewhere",
            "segmentation.start_speed=50",
        ],
    )
    assert cfg.primitives.k_max == 6 and cfg.dataset.source == "msrc12"
    assert cfg.segmentation == {"start_speed": 50.0}
    for bad, words in [
        ("primitives.k_max=six", "expected an integer"),
        ("primitives.kmax=6", "unknown key"),
        ("k_max=6", "table.key=value"),
        ("dataset.source=nowhere", "expected one of"),
    ]:
        with pytest.raises(ConfigError, match=words):
            apply_overrides(cfg, [bad])
    # the resolved TOML reads back to the same config
    path = tmp_path / "resolved.toml"
    path.write_text(config_to_toml(cfg))
    again = load_config(path)
    # the same config (compared as text: the NaN threshold is not equal to itself)
    assert config_to_toml(again).splitlines()[1:] == config_to_toml(cfg).splitlines()[1:]
    assert again.segmentation == cfg.segmentation and again.dataset == cfg.dataset


def test_overrides_are_applied_together_then_checked(tmp_path):
    """Each override alone would be refused (n = 8 leaves room for k_max <= 6, the file
    says 10); together, and with the file, they are one consistent config."""
    cfg = load_config("configs/paper.toml", ["resampling.n=8", "primitives.k_max=6"])
    assert (cfg.resampling.n, cfg.primitives.k_max) == (8, 6)
    for alone in ("resampling.n=8", "primitives.k_max=99"):
        with pytest.raises(ConfigError, match="configs/paper.toml with override"):
            load_config("configs/paper.toml", [alone])
    # a file only consistent with its overrides: the source needs the path given here
    path = tmp_path / "c.toml"
    path.write_text("[dataset]\nsource = 'msrc12'\n")
    assert load_config(path, ["dataset.path=somewhere"]).dataset.path == "somewhere"
    with pytest.raises(ConfigError, match=f"{path}: \\[dataset\\] path: source 'msrc12'"):
        load_config(path)
    cfg = apply_overrides(
        load_config("configs/paper.toml"), ["resampling.n=8", "primitives.k_max=6"]
    )
    assert cfg.primitives.k_max == 6
    assert load_config("configs/paper.toml").primitives.allow_singular is False


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "paper"
    proc = _main("run", "configs/paper.toml", "--out", str(out), *SMALL)
    assert proc.returncode == 0, proc.stderr
    return out, proc


@pytest.mark.slow
def test_run_writes_the_results_schema(small_run):
    out, proc = small_run
    assert str(out) in proc.stdout
    # a progress line per step as it ends, with the time since the process started
    steps = re.findall(
        r"^  (\S+): [0-9.]+ s \(([0-9.]+) s after the process started\)$", proc.stdout, re.M
    )
    assert [name for name, _ in steps] == [
        "data",
        *(f"{m}/{d}" for d in ("none", "det") for m in ("greedy", "local", "gradient")),
        "exhaustive/none",
        "exhaustive/det",
        "figures",
    ]
    since = [float(t) for _, t in steps]
    assert since == sorted(since) and since[0] > 0
    res = json.loads((out / "results.json").read_text())
    assert res["schema"] == "gesture-prims results v1"
    assert {"package_version", "git_commit", "jax_version", "devices", "wall_seconds"} <= set(
        res["provenance"]
    )
    names = [g["name"] for g in res["gestures"]]
    assert len(names) == 8 and "move_left" in names
    expect = {
        f"{m}/{d}" for m in ("greedy", "local", "gradient", "exhaustive") for d in ("none", "det")
    }
    assert set(res["variants"]) == expect
    for g in res["gestures"]:
        assert g["repetitions"] == 6  # 2 subjects x 3 repetitions, all segmented
        for name, v in g["variants"].items():
            k = 1 if name.startswith("exhaustive") else 4
            assert len(v["error_curve"]) == k + 1 and len(v["rms_degrees"]) == k + 1
            assert [len(t) for t in v["primitive_times"]] == list(range(1, k + 1))
            assert all(0 < t < 1 for ts in v["primitive_times"] for t in ts)
            assert all(math.isfinite(e) for e in v["error_curve"])
        # optimisation never loses to greedy, gradient never to local
        local, grad = g["variants"]["local/det"], g["variants"]["gradient/det"]
        assert all(
            b <= a * (1 + 1e-9)
            for a, b in zip(local["error_curve"], grad["error_curve"], strict=True)
        )
    assert (out / "config.toml").read_text().startswith("# resolved from")
    assert "k_max = 4" in (out / "config.toml").read_text()
    report = (out / "report.md").read_text()
    assert "RMS reconstruction error" in report and "fig7_error.png" in report
    for fig in ("fig7_error.png", "fig5_6_reconstruction.png", "fig2_density.png"):
        assert (out / "figures" / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_run_rejects_bad_input_in_one_line(tmp_path, capsys):
    proc = _cli("run", "configs/paper.toml", "primitives.k_max=zero", "--out", str(tmp_path))
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "k_max" in proc.stderr and "Traceback" not in proc.stderr
    # the second case through the console script's own function (no second process)
    assert main(["run", str(tmp_path / "missing.toml")]) == 2
    assert "cannot read" in capsys.readouterr().err


@pytest.mark.slow
def test_reprocess_resume_and_corrupt_input(small_run, tmp_path):
    from gesture_prims.io import save_dataset

    run_out, _ = small_run
    inputs = tmp_path / "inputs"
    # a recording set (the run's simulated data), a dataset, and a corrupt dataset
    import shutil

    shutil.copytree(run_out / "data", inputs / "lab")
    rng = np.random.default_rng(0)
    x = rng.normal(size=(2, 6, 30, 4)).cumsum(axis=2)
    save_dataset(inputs / "saved", x, ["a", "b"])
    (inputs / "broken").mkdir()
    (inputs / "broken" / "dataset.npz").write_bytes(b"this is not a zip file")
    out = tmp_path / "out"
    args = ["reprocess", str(inputs), "--out", str(out), *SMALL]
    first = _main(*args)
    assert first.returncode == 1  # one input failed
    assert "broken" in first.stderr and "Traceback" not in first.stderr
    assert "2 processed, 0 up to date, 1 failed" in first.stdout
    lab = json.loads((out / "lab" / "results.json").read_text())
    assert len(lab["gestures"]) == 8
    saved = json.loads((out / "saved" / "results.json").read_text())
    assert [g["name"] for g in saved["gestures"]] == ["a", "b"]
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    second = _main(*args)
    assert "0 processed, 2 up to date, 1 failed" in second.stdout
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == stamps
    # a changed config is a new key: reprocessed
    third = _main("reprocess", str(inputs), "--out", str(out), *SMALL, "primitives.k_max=3")
    assert "2 processed" in third.stdout
    assert not list(out.rglob("*.tmp"))
    # the gestures sharded over two CPU devices: the numbers of one device (a real
    # process: the host's device count is fixed when JAX starts)
    two = tmp_path / "two"
    fourth = _cli(
        "reprocess",
        str(inputs),
        "--out",
        str(two),
        "--host-devices",
        "2",
        *SMALL,
        'primitives.methods=["greedy", "local"]',
        "primitives.exhaustive_k=0",
    )
    assert "2 processed" in fourth.stdout
    sharded = json.loads((two / "lab" / "results.json").read_text())
    assert len(sharded["provenance"]["devices"]) == 2
    for g1, g2 in zip(lab["gestures"], sharded["gestures"], strict=True):
        assert set(g2["variants"]) == {"greedy/none", "local/none", "greedy/det", "local/det"}
        for name, v in g2["variants"].items():
            np.testing.assert_allclose(
                v["error_curve"], g1["variants"][name]["error_curve"], rtol=1e-10
            )
            assert v["primitive_times"] == g1["variants"][name]["primitive_times"]


@pytest.mark.slow
@needs_msrc12
def test_reprocess_an_msrc12_folder_names_and_skips_its_bad_files(tmp_path):
    """The shared recordings (linked, not copied) plus the dataset's failure kinds: a csv
    without a skeleton and a tagstream without its csv. One input, every gesture of it,
    both limbs sets' angles, the bad files named, exit status 1, and again on a resume."""
    data = tmp_path / "MicrosoftGestureDataset-RC" / "data"
    data.mkdir(parents=True)
    for f in MSRC12.iterdir():
        if f.suffix in (".csv", ".tagstream"):
            (data / f.name).symlink_to(f)
    (data / "P1_1_12A_p19.csv").write_text(
        " ".join(["1000"] + ["0"] * 80) + "\n" + " ".join(["34000"] + ["0"] * 80) + "\n"
    )
    (data / "P1_1_12A_p19.tagstream").write_text("XQPCTick;Tag\n")
    (data / "P1_2_5_p04.tagstream").write_text("XQPCTick;Tag\n99;G5 Wind it up\n")
    out = tmp_path / "out"
    args = [
        "reprocess",
        str(tmp_path),
        "--out",
        str(out),
        "primitives.k_max=4",
        'primitives.methods=["greedy", "local"]',
        'primitives.densities=["det"]',
        "primitives.exhaustive_k=0",
        "resampling.n=30",
        'dataset.limbs=["right_arm", "left_arm"]',
    ]
    first = _main(*args)
    assert first.returncode == 1, first.stderr
    assert "Traceback" not in first.stderr
    for name in ("P1_1_12A_p19.csv", "P1_2_5_p04.tagstream"):
        assert name in first.stderr
    assert "1 processed, 0 up to date, 0 failed, 2 file(s) skipped" in first.stdout
    res = json.loads((out / "MicrosoftGestureDataset-RC__data" / "results.json").read_text())
    assert [g["name"] for g in res["gestures"]] == [
        "G1 lift outstretched arms",
        "G3 Push right",
        "G8 Throw",
        "G10 Change weapon",
    ]
    assert res["limbs"] == ["right_arm", "left_arm"]
    assert sorted(Path(s["input"]).name for s in res["skipped"]) == [
        "P1_1_12A_p19.csv",
        "P1_2_5_p04.tagstream",
    ]
    for g in res["gestures"]:
        assert g["subjects"] == ["p05", "p09", "p25"] and g["repetitions"] >= 25
        assert len(g["variants"]["local/det"]["rms_degrees"]) == 5
    report = (out / "MicrosoftGestureDataset-RC__data" / "report.md").read_text()
    assert "## Inputs skipped (2)" in report and "P1_1_12A_p19.csv" in report
    second = _main(*args)
    assert second.returncode == 1 and "0 processed, 1 up to date" in second.stdout
    assert "P1_1_12A_p19.csv" in second.stderr
    # one gesture per gesture and subject
    third = _main(*args, "dataset.per_subject=true")
    res = json.loads((out / "MicrosoftGestureDataset-RC__data" / "results.json").read_text())
    assert third.returncode == 1 and len(res["gestures"]) == 12
    assert res["gestures"][0]["name"] == "G1 lift outstretched arms/p05"


def test_a_gesture_of_one_repetition_is_named_and_left_out():
    """Per subject, one MSRC-12 subject did "Beat both" once: that gesture cannot have a
    covariance and must not stop the others."""
    from gesture_prims._errors import InputError
    from gesture_prims._pipeline import Repetitions, drop_unusable

    rng = np.random.default_rng(0)
    reps = Repetitions(
        ["a", "b/p23", "c"],
        [rng.normal(size=(r, 20, 4)) for r in (5, 1, 3)],
        [["p1"] * 5, ["p23"], ["p2"] * 3],
        [[""] * 5, [""], [""] * 3],
        skipped=[("x.csv", "no skeleton")],
    )
    kept = drop_unusable(reps)
    assert kept.names == ["a", "c"] and [x.shape[0] for x in kept.x] == [5, 3]
    assert kept.subjects == [["p1"] * 5, ["p2"] * 3]
    assert kept.skipped == [
        ("x.csv", "no skeleton"),
        ("gesture 'b/p23'", "1 repetition(s); at least 2 are needed for a covariance"),
    ]
    with pytest.raises(InputError, match="no gesture has 2 or more"):
        drop_unusable(Repetitions(["b"], [rng.normal(size=(1, 20, 4))], [["p"]], [[""]]))
