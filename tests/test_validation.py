"""Bad input raises a clear gp.InputError (a ValueError) that names the problem."""

import numpy as np
import pytest
from conftest import random_gestures

import gesture_prims as gp

# every test here feeds bad input on purpose (tests/conftest.py: unchecked)
pytestmark = pytest.mark.unchecked


@pytest.fixture
def problem(rng):
    x = random_gestures(rng, 2, 6, 20)
    st = gp.trajectory_stats(x)
    return x, st.mean, gp.density_weights(st.cov)


def test_errors_are_value_errors():
    assert issubclass(gp.InputError, ValueError)


@pytest.mark.parametrize("weights", [(0.3, 0.3, 0.3, 0.3), (0.5, 0.5, 0.0, 0.1), (1.0,)])
def test_weights_must_sum_to_one(problem, weights):
    _, mean, beta = problem
    with pytest.raises(gp.InputError, match="weights"):
        gp.find_primitives(mean, beta, n_primitives=3, weights=weights)
    with pytest.raises(gp.InputError, match="weights"):
        gp.criterion(mean, mean, beta, weights=weights)


def test_negative_weight(problem):
    _, mean, beta = problem
    with pytest.raises(gp.InputError, match="non-negative"):
        gp.find_primitives(mean, beta, n_primitives=3, weights=(1.5, -0.5, 0.0, 0.0))


def test_nan_input_is_named(problem):
    x, mean, beta = problem
    x = x.copy()
    x[1, 2, 5, 3] = np.nan
    with pytest.raises(gp.InputError, match=r"X: 1 value\(s\) are NaN.*\(1, 2, 5, 3\)"):
        gp.trajectory_stats(x)
    bad = np.array(mean)
    bad[0, 4, 1] = np.inf
    with pytest.raises(gp.InputError, match="mean: .*NaN or infinite"):
        gp.find_primitives(bad, beta, n_primitives=3)
    bad_beta = np.array(beta)
    bad_beta[0, 0, 0] = np.nan
    with pytest.raises(gp.InputError, match="beta"):
        gp.find_primitives(mean, bad_beta, n_primitives=3)


def test_too_few_repetitions_says_singular_and_eps(rng):
    x = random_gestures(rng, 1, 4, 20)  # R = 4 < D + 1 = 5
    with pytest.raises(gp.InputError, match=r"singular.*eps") as info:
        gp.trajectory_stats(x)
    assert "at least 5 repetitions" in str(info.value)
    st = gp.trajectory_stats(x, allow_singular=True)
    assert np.all(np.isfinite(gp.density_weights(st.cov)))
    with pytest.raises(gp.InputError, match="at least 2"):
        gp.trajectory_stats(x[:, :1], allow_singular=True)


def test_too_few_samples(rng):
    x = random_gestures(rng, 1, 6, 3)
    st = gp.trajectory_stats(x)
    beta = gp.density_weights(st.cov)
    with pytest.raises(gp.InputError, match="N = 4"):
        gp.find_primitives(st.mean, beta, n_primitives=1)
    with pytest.raises(gp.InputError, match="N = 4"):
        gp.reconstruct(st.mean, np.full((1, 1), 0.5))


def test_shapes_and_options(problem):
    _, mean, beta = problem
    with pytest.raises(gp.InputError, match="beta: expected the shape"):
        gp.find_primitives(mean, beta[:, :-1], n_primitives=3)
    with pytest.raises(gp.InputError, match="n_primitives"):
        gp.find_primitives(mean, beta, n_primitives=19)
    with pytest.raises(gp.InputError, match="n_primitives"):
        gp.find_primitives(mean, beta, n_primitives=0)
    with pytest.raises(gp.InputError, match="method"):
        gp.find_primitives(mean, beta, n_primitives=3, method="simplex")
    with pytest.raises(gp.InputError, match="boundary"):
        gp.find_primitives(mean, beta, n_primitives=3, boundary="clamped")
    with pytest.raises(gp.InputError, match="kind"):
        gp.density_weights(np.eye(4)[None], kind="volume")
    with pytest.raises(gp.InputError, match=r"times: .*inside \(0, 1\)"):
        gp.reconstruct(mean, np.array([[0.5], [1.0]]))
    with pytest.raises(gp.InputError, match="share one time"):
        gp.reconstruct(mean, np.array([[0.5, 0.5], [0.2, 0.3]]))
    with pytest.raises(gp.InputError, match="mean, recon, beta"):
        gp.criterion(mean, mean[:1], beta)
