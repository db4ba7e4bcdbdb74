"""The benchmark's plain SciPy implementation stays what it claims: the same primitives
as the package (the full benchmark refuses to time anything otherwise).

Checked on the benchmark's own gesture generator at the canonical test size (N = 30,
tests/conftest.py) rather than the benchmark's N = 100: the SciPy loop is the same code
at every N and costs a third as much here, and the package's selection at this size is
the program the other tests of the worker compile."""

import numpy as np
from conftest import CANON_G, CANON_N, load_script

import gesture_prims as gp


def _benchmark_module():
    return load_script("experiments/benchmarks/run_benchmarks.py", "run_benchmarks")


def test_scipy_loop_agrees_with_the_package():
    bench = _benchmark_module()
    x = bench.make_gestures(1, CANON_G, n=CANON_N)
    st = gp.trajectory_stats(x)
    mean, beta = np.asarray(st.mean), np.asarray(gp.density_weights(st.cov, "det"))
    assert mean.shape == (CANON_G, CANON_N, bench.N_ANGLES) and np.all(beta > 0)
    agreement = bench.check_agreement(mean, beta, CANON_G)
    for method in ("greedy", "local"):
        assert agreement[method]["identical_indices"] == CANON_G
        assert agreement[method]["max_rel_curve_diff"] < 1e-10
