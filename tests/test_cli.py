"""The command line: the `primitives` command against the API (through the console
script's own function, `main`, in this process), one-line errors and exit status 2 (one
real process, as a shell sees it)."""

import json
import subprocess
import sys

import numpy as np
from conftest import CANON_G, CANON_N, CANON_R, random_gestures

import gesture_prims as gp
from gesture_prims._cli import main


def _run(*args):
    return subprocess.run(
        [sys.executable, "-m", "gesture_prims", *args], capture_output=True, text=True, timeout=300
    )


def test_primitives_command_matches_the_api(tmp_path, rng, capsys):
    x = random_gestures(rng, CANON_G, CANON_R, CANON_N)
    np.savez(tmp_path / "x.npz", X=x)
    out = tmp_path / "out"
    args = ["primitives", str(tmp_path / "x.npz"), "--out", str(out), "-k", "3"]
    assert main([*args, "--method", "greedy"]) == 0, capsys.readouterr().err
    got = json.loads((out / "primitives.json").read_text())
    st = gp.trajectory_stats(x)
    res = gp.find_primitives(st.mean, gp.density_weights(st.cov), n_primitives=3, method="greedy")
    assert len(got["gestures"]) == CANON_G
    for g in range(CANON_G):
        assert got["gestures"][g]["indices"] == np.asarray(res.indices[g]).tolist()
        np.testing.assert_allclose(got["gestures"][g]["error_curve"], res.error_curve[g])
    assert not list(out.glob(".*.tmp"))  # no temporary left behind


def test_bad_input_is_one_line_and_status_2(tmp_path, rng, capsys):
    """One real process (its exit status and stderr as a shell sees them), then the other
    cases through the console script's own function (`main`: the same parsing, messages
    and status, without a process's import each)."""
    np.savez(tmp_path / "flat.npz", X=np.zeros((3, 2)))
    x = random_gestures(rng, 1, 3, 30)  # 3 repetitions: singular covariance
    np.savez(tmp_path / "few.npz", X=x)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    cases = [
        ("junk.npz", "npz"),
        ("flat.npz", "shape"),
        ("few.npz", "singular"),
        ("missing.npz", "no such file"),
    ]
    for i, (name, words) in enumerate(cases):
        args = ["primitives", str(tmp_path / name), "--out", str(tmp_path / "o")]
        if i == 0:
            proc = _run(*args)
            status, err = proc.returncode, proc.stderr
        else:
            status, err = main(args), capsys.readouterr().err
        assert status == 2, name
        lines = err.strip().splitlines()
        assert len(lines) == 1 and words in lines[0] and "Traceback" not in err, (name, err)
    assert not (tmp_path / "o").exists()
