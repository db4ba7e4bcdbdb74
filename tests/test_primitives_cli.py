"""`gesture-prims primitives` (issue 17): every method on a small saved ragged dataset
against the Python API's numbers, the three ways to name the input, and one-line errors
that say what the file is.

The command runs in-process (`gesture_prims._cli.main`, the console script's own
function: parsing, files, messages and exit status as from a shell), so it shares the
compiled programs of `test_ragged.py`'s shapes (3 gestures, N = 12, D = 4).
"""

import json

import numpy as np
import pytest
from conftest import random_gestures

import gesture_prims as gp
from gesture_prims._cli import main

N, D, R = 12, 4, 7
COUNTS = (7, 5, 6)
NAMES = ["wave", "push", "throw"]
PERIOD = gp.kinematics.limb_periods("right_arm")  # twist 360: what a dataset's limbs give
K = {"greedy": 4, "local": 4, "gradient": 2, "exhaustive": 2}


@pytest.fixture(scope="module")
def padded():
    x = random_gestures(np.random.default_rng(17), 3, R, N, D)
    x[1, 2, :, 2] += 360.0
    for g, c in enumerate(COUNTS):
        x[g, c:] = np.nan
    return x


@pytest.fixture(scope="module")
def dataset(padded, tmp_path_factory):
    folder = tmp_path_factory.mktemp("ragged") / "ds"
    gp.io.save_dataset(folder, padded, NAMES, counts=COUNTS)
    return folder


def _api(x, method, period=PERIOD):
    how = gp.Gradient(n_starts=2) if method == "gradient" else method
    st = gp.trajectory_stats(x, period=period)
    return gp.find_primitives(
        st.mean, gp.density_weights(st.cov), n_primitives=K[method], method=how
    )


def _cli(capsys, *args) -> tuple[int, str, str]:
    rc = main(["primitives", *map(str, args)])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.parametrize(
    "method", ["greedy", "local", "exhaustive", pytest.param("gradient", marks=pytest.mark.slow)]
)
def test_each_method_on_a_ragged_dataset_matches_the_api(dataset, padded, tmp_path, capsys, method):
    extra = ["--n-starts", "2"] if method == "gradient" else []
    rc, out, err = _cli(
        capsys, dataset, "--out", tmp_path, "--method", method, "-k", K[method], *extra
    )
    assert rc == 0, err
    assert out.strip() == str(tmp_path / "primitives.json")
    got = json.loads((tmp_path / "primitives.json").read_text())
    ref = _api(padded, method)
    assert got["method"] == method and got["k"] == K[method]
    assert got["limbs"] == ["right_arm"] and got["shape"] == [3, R, N, D]
    assert [g["name"] for g in got["gestures"]] == NAMES
    assert [g["repetitions"] for g in got["gestures"]] == list(COUNTS)
    for g, res in enumerate(got["gestures"]):
        assert res["indices"] == np.asarray(ref.indices[g]).tolist()
        np.testing.assert_allclose(res["error_curve"], ref.error_curve[g], rtol=1e-12)
        np.testing.assert_allclose(res["times"], ref.times[g], rtol=1e-12)
    if method == "gradient":
        assert got["gradient"] == {"solver": "levenberg-marquardt", "n_starts": 2, "seed": 0}


def test_folder_its_npz_and_a_plain_npz(dataset, padded, tmp_path, capsys):
    """The folder and its dataset.npz read the same; a plain .npz holding X alone has no
    names and no limbs (no periodic angle), and is otherwise the same data."""
    runs = {}
    np.savez(tmp_path / "plain.npz", X=padded)
    np.savez(tmp_path / "named.npz", X=padded, names=np.array(NAMES))
    for label, path in [
        ("folder", dataset),
        ("file", dataset / "dataset.npz"),
        ("plain", tmp_path / "plain.npz"),
        ("named", tmp_path / "named.npz"),
    ]:
        rc, _, err = _cli(capsys, path, "--out", tmp_path / label, "--method", "greedy", "-k", 4)
        assert rc == 0, err
        runs[label] = json.loads((tmp_path / label / "primitives.json").read_text())
    assert runs["folder"]["gestures"] == runs["file"]["gestures"]
    assert "name" not in runs["plain"]["gestures"][0] and runs["plain"]["limbs"] is None
    assert [g["name"] for g in runs["named"]["gestures"]] == NAMES
    ref = _api(padded, "greedy", period=None)
    for g, res in enumerate(runs["plain"]["gestures"]):
        assert res["indices"] == np.asarray(ref.indices[g]).tolist()
        np.testing.assert_allclose(res["error_curve"], ref.error_curve[g], rtol=1e-12)


def _bad_inputs(tmp, padded):
    """(name, path, extra options, words the one-line message must hold)."""
    (tmp / "rec.csv").write_text("0.1,0.2,0.3,1\n0.1,0.2,0.3,1\n")
    (tmp / "take.bvh").write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n")
    (tmp / "junk.npz").write_bytes(b"\x00\x01garbage" * 10)
    (tmp / "recordings").mkdir()
    (tmp / "recordings" / "a.csv").write_text("1,2\n")
    (tmp / "recordings" / "a.tagstream").write_text("XQPCTick;Tag\n")
    np.savez(tmp / "objects.npz", X=np.array([1.0, "a", None], dtype=object))
    part = padded.copy()
    part[1, 3, 5, 0] = np.nan
    np.savez(tmp / "part.npz", X=part, names=np.array(NAMES))
    np.savez(tmp / "good.npz", X=padded)
    np.savez(tmp / "long.npz", X=random_gestures(np.random.default_rng(1), 1, 6, 40, D))
    np.savez(tmp / "few.npz", X=padded[:, :3], names=np.array(NAMES))
    return [
        ("csv", tmp / "rec.csv", [], ["rec.csv: a CSV file", "not an .npz archive"]),
        (
            "singular",
            tmp / "few.npz",
            [],  # the command's flag, not the API's argument
            ["3 repetitions", "singular covariance", "pass --allow-singular"],
        ),
        ("bvh", tmp / "take.bvh", [], ["take.bvh: a BVH file"]),
        ("garbage", tmp / "junk.npz", [], ["junk.npz: not an .npz archive"]),
        (
            "folder",
            tmp / "recordings",
            [],
            ["a folder without dataset.npz (found: a.csv, a.tagstream)"],
        ),
        (
            "objects",
            tmp / "objects.npz",
            [],
            ["objects.npz: holds object arrays, which are never unpickled"],
        ),
        ("missing", tmp / "nothere.npz", [], ["nothere.npz: no such file"]),
        ("partly-NaN", tmp / "part.npz", [], ["repetition 3 of gesture 1 ('push')", "not all"]),
        (
            "gradient-option",
            tmp / "good.npz",
            ["--method", "local", "--n-starts", "3"],
            ["n_starts: options of method 'gradient'"],
        ),
        (
            "exhaustive-k",
            tmp / "long.npz",
            ["--method", "exhaustive", "-k", "10"],
            ["exceed the limit of 5,000,000"],
        ),
    ]


def test_bad_input_is_one_line_that_says_what_the_file_is(padded, tmp_path, capsys):
    for name, path, extra, words in _bad_inputs(tmp_path, padded):
        out = tmp_path / f"out-{name}"
        rc, _, err = _cli(capsys, path, "--out", out, *extra)
        lines = err.strip().splitlines()
        assert rc == 2, (name, err)
        assert len(lines) == 1, (name, err)
        for w in words:
            assert w in lines[0], (name, lines[0])
        assert not out.exists(), name


def test_help_names_every_method_and_the_defaults(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["primitives", "--help"])
    assert stop.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for words in [
        "{greedy,local,gradient,exhaustive}",
        "default local",
        "default 10",
        "default det",
        "default natural",
        "starts per k",
        "(default 8)",
        "{levenberg-marquardt,bfgs}",
        "5,000,000 subsets",
        "dataset.npz",
    ]:
        assert words in text, words
