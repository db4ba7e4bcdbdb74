"""The command line: real subprocesses, one-line errors, exit status 2."""

import json
import subprocess
import sys

import numpy as np
from conftest import random_gestures

import gesture_prims as gp


def _run(*args):
    return subprocess.run(
        [sys.executable, "-m", "gesture_prims", *args], capture_output=True, text=True, timeout=300
    )


def test_primitives_command_matches_the_api(tmp_path, rng):
    x = random_gestures(rng, 2, 6, 30)
    np.savez(tmp_path / "x.npz", X=x)
    out = tmp_path / "out"
    proc = _run(
        "primitives", str(tmp_path / "x.npz"), "--out", str(out), "-k", "3", "--method", "greedy"
    )
    assert proc.returncode == 0, proc.stderr
    got = json.loads((out / "primitives.json").read_text())
    st = gp.trajectory_stats(x)
    res = gp.find_primitives(st.mean, gp.density_weights(st.cov), n_primitives=3, method="greedy")
    for g in range(2):
        assert got["gestures"][g]["indices"] == np.asarray(res.indices[g]).tolist()
        np.testing.assert_allclose(got["gestures"][g]["error_curve"], res.error_curve[g])
    assert not list(out.glob(".*.tmp"))  # no temporary left behind


def test_bad_input_is_one_line_and_status_2(tmp_path, rng):
    np.savez(tmp_path / "flat.npz", X=np.zeros((3, 2)))
    x = random_gestures(rng, 1, 3, 30)  # 3 repetitions: singular covariance
    np.savez(tmp_path / "few.npz", X=x)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    for name, words in [
        ("flat.npz", "shape"),
        ("few.npz", "singular"),
        ("junk.npz", "npz"),
        ("missing.npz", "no such file"),
    ]:
        proc = _run("primitives", str(tmp_path / name), "--out", str(tmp_path / "o"))
        assert proc.returncode == 2
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and words in lines[0] and "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists()
