"""The benchmark's plain SciPy implementation stays what it claims: the same primitives
as the package (the full benchmark refuses to time anything otherwise)."""

import numpy as np
import pytest
from conftest import load_script


def _benchmark_module():
    return load_script("experiments/benchmarks/run_benchmarks.py", "run_benchmarks")


@pytest.mark.slow
def test_scipy_loop_agrees_with_the_package():
    bench = _benchmark_module()
    mean, beta = bench.problem(3, seed=1)
    assert mean.shape == (3, bench.N_SAMPLES, bench.N_ANGLES) and np.all(beta > 0)
    agreement = bench.check_agreement(mean, beta, 3)
    for method in ("greedy", "local"):
        assert agreement[method]["identical_indices"] == 3
        assert agreement[method]["max_rel_curve_diff"] < 1e-10
