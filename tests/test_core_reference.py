"""The numerical core against the plain NumPy/SciPy reference in `reference.py`."""

import jax
import numpy as np
import pytest
import reference as ref
from conftest import CANON_D, CANON_G, CANON_N, CANON_R, random_gestures
from scipy.interpolate import CubicSpline

import gesture_prims as gp

# Every test here uses the canonical size (tests/conftest.py): the sizes prove nothing, and
# the compiled selection (greedy and local, each boundary) serves all of them and the
# suite's other tests of that size in the same worker.
G, R, N = CANON_G, CANON_R, CANON_N
GRID = np.arange(N) / (N - 1)


def _host(res: gp.Primitives) -> gp.Primitives:
    """`res` with NumPy fields: indexing a device array compiles one slice per index."""
    return jax.tree.map(np.asarray, res)


def test_trajectory_stats_and_density(rng):
    x = random_gestures(rng, G, R, N, CANON_D)
    st = jax.tree.map(np.asarray, gp.trajectory_stats(x))
    for g in range(G):
        mean, cov = ref.stats(x[g])
        np.testing.assert_allclose(st.mean[g], mean, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(st.cov[g], cov, rtol=1e-10, atol=1e-10)
        for kind in ("det", "diag", "none"):
            np.testing.assert_allclose(
                gp.density_weights(st.cov[g], kind), ref.density(cov, kind), rtol=1e-9
            )


@pytest.mark.parametrize("boundary", ["natural", "not-a-knot"])
def test_reconstruct_and_error_at_continuous_times(boundary, rng):
    x = random_gestures(rng, G, R, N, CANON_D)
    st = gp.trajectory_stats(x)
    beta = gp.density_weights(st.cov)
    # 6 times: the reconstruction compiled here serves the other tests' K = 6 too
    times = np.stack([np.sort(rng.uniform(0.02, 0.98, 6)) for _ in range(G)])
    times[1, 3] = np.nan  # an unused primitive
    recon = np.asarray(gp.reconstruct(st.mean, times, boundary=boundary))
    e = np.asarray(gp.total_error(st.mean, recon, beta))
    beta, means = np.asarray(beta), np.asarray(st.mean)
    for g in range(G):
        mean = means[g]
        tk = np.concatenate([[0.0], times[g][~np.isnan(times[g])], [1.0]])
        values = CubicSpline(GRID, mean, bc_type="natural")(tk)  # m~(t)
        expect = CubicSpline(tk, values, bc_type=boundary)(GRID)
        np.testing.assert_allclose(recon[g], expect, atol=1e-9)
        lam = np.sum(0.25 * beta[g] * (mean - expect) ** 2, axis=1)
        np.testing.assert_allclose(e[g], lam.sum(), rtol=1e-9)


@pytest.mark.parametrize("method", ["greedy", "local"])
@pytest.mark.parametrize("boundary", ["natural", "not-a-knot"])
@pytest.mark.parametrize("kind", ["det", "diag", "none"])
def test_selection_matches_reference(method, boundary, kind, rng):
    k = 8
    x = random_gestures(rng, G, R, N, CANON_D)
    st = gp.trajectory_stats(x)
    beta = gp.density_weights(st.cov, kind)
    weights = (0.4, 0.3, 0.2, 0.1)
    res = gp.find_primitives(
        st.mean, beta, n_primitives=k, method=method, boundary=boundary, weights=weights
    )
    res = _host(res)
    means, beta = np.asarray(st.mean), np.asarray(beta)
    for g in range(G):
        order, curve, per_k = ref.select(
            means[g],
            beta[g],
            k,
            weights,
            boundary,
            local=method == "local",
        )
        np.testing.assert_array_equal(res.indices[g], order)
        np.testing.assert_allclose(res.error_curve[g], curve, rtol=1e-8)
        for i, s in enumerate(per_k):
            np.testing.assert_array_equal(res.indices_per_k[g, i, : i + 1], s)
            assert np.all(np.asarray(res.indices_per_k[g, i, i + 1 :]) == -1)
    np.testing.assert_allclose(res.times, np.asarray(res.indices) / (N - 1))


def test_error_curve_equals_error_of_reconstruction(rng):
    # the shapes of test_selection_matches_reference (k = 6 and 8 share one knot
    # capacity): its compiled local search serves this test too
    x = random_gestures(rng, G, R, N, CANON_D)
    st = gp.trajectory_stats(x)
    beta = gp.density_weights(st.cov)
    res = _host(gp.find_primitives(st.mean, beta, n_primitives=6, method="local"))
    for i in range(6):
        recon = gp.reconstruct(st.mean, res.times_per_k[:, i])
        np.testing.assert_allclose(
            gp.total_error(st.mean, recon, beta), res.error_curve[:, i + 1], rtol=1e-9
        )
