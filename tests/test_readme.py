"""The README's Python example runs as written.

The example is at the canonical test size (3 gestures x 6 repetitions, N = 30, D = 4:
tests/conftest.py), so its selection programs are the ones other tests of the worker
compile too."""

import re
from pathlib import Path

import numpy as np
from conftest import CANON_D, CANON_G, CANON_N

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_example_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "README has no python example"
    namespace: dict = {}
    exec(compile(blocks[0], str(README), "exec"), namespace)
    res, few, same = namespace["res"], namespace["few"], namespace["same"]
    assert namespace["st"].mean.shape == (CANON_G, CANON_N, CANON_D)
    assert res.times.shape == (CANON_G, 6) and res.error_curve.shape == (CANON_G, 7)
    assert namespace["lam"].shape == (CANON_G, CANON_N)
    # the threshold is reached: each gesture needs fewer than the 10 primitives allowed
    assert few.n_used.shape == (CANON_G,) and np.all((few.n_used > 0) & (few.n_used < 10))
    # the comments' claims: the method object gives the alias's numbers
    assert np.array_equal(same.indices, res.indices)
    out = capsys.readouterr().out
    assert "[" in out and out.rstrip().endswith("True")
