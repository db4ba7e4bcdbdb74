"""Properties of the placement methods, checked on generated gesture sets (hypothesis)."""

import numpy as np
import pytest
from conftest import random_gestures
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import gesture_prims as gp
from gesture_prims._select import select_primitives

N = 32  # one shape for all examples: one compilation
K = 6
SETTINGS = settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
gesture_sets = st.builds(
    lambda seed, kind, boundary: (np.random.default_rng(seed), kind, boundary),
    st.integers(0, 2**32 - 1),
    st.sampled_from(["det", "diag", "none"]),
    st.sampled_from(["natural", "not-a-knot"]),
)


def _problem(rng, kind, g=3):
    x = random_gestures(rng, g, 6, N)
    stats = gp.trajectory_stats(x)
    return stats.mean, gp.density_weights(stats.cov, kind)


def _error(mean, beta, indices, boundary):
    times = np.asarray(indices, float) / (N - 1)
    return float(gp.total_error(mean, gp.reconstruct(mean, times, boundary), beta))


@pytest.mark.slow
@SETTINGS
@given(gesture_sets)
def test_local_result_is_a_one_step_local_minimum(problem):
    rng, kind, boundary = problem
    mean, beta = _problem(rng, kind)
    res = gp.find_primitives(mean, beta, n_primitives=K, method="local", boundary=boundary)
    # every one-sample move of every primitive, at every k, in one batched evaluation
    owner, moves, best = [], [], []
    for g in range(mean.shape[0]):
        for k in range(1, K + 1):
            idx = list(np.asarray(res.indices_per_k[g, k - 1, :k]))
            taken = set(idx) | {0, N - 1}
            for p in range(k):
                for step in (-1, 1):
                    if idx[p] + step in taken:
                        continue
                    moved = np.full(K, np.nan)
                    moved[:k] = np.asarray(idx, float) / (N - 1)
                    moved[p] = (idx[p] + step) / (N - 1)
                    owner.append(g)
                    moves.append(moved)
                    best.append(float(res.error_curve[g, k]))
    pad = 3 * K * 2 * K - len(moves)  # a fixed batch size: one compilation for all examples
    owner = np.array(owner + [0] * pad)
    moves = np.array(moves + [np.full(K, np.nan)] * pad)
    m = np.asarray(mean)[owner]
    e = gp.total_error(m, gp.reconstruct(m, moves, boundary), np.asarray(beta)[owner])
    assert np.all(np.asarray(e)[: len(best)] >= np.array(best) * (1 - 1e-10))


@pytest.mark.slow
@SETTINGS
@given(gesture_sets)
def test_local_search_never_raises_the_error_of_its_start(problem):
    """At every k the local search starts from (set at k - 1) + the greedy pick."""
    rng, kind, boundary = problem
    mean, beta = _problem(rng, kind)
    g_all = mean.shape[0]
    res = gp.find_primitives(mean, beta, n_primitives=K, method="local", boundary=boundary)
    per_k = np.asarray(res.indices_per_k)
    for k in range(1, K + 1):
        prev = per_k[:, k - 2, : k - 1] if k > 1 else np.zeros((g_all, 0), int)
        times = np.full((g_all, K), np.nan)
        times[:, : k - 1] = prev / (N - 1)
        lam = np.array(gp.criterion(mean, gp.reconstruct(mean, times, boundary), beta))
        for g in range(g_all):
            lam[g, list(prev[g]) + [0, N - 1]] = -np.inf
        times[:, k - 1] = np.argmax(lam, axis=1) / (N - 1)
        start = gp.total_error(mean, gp.reconstruct(mean, times, boundary), beta)
        assert np.all(np.asarray(res.error_curve[:, k]) <= np.asarray(start) * (1 + 1e-12))


@pytest.mark.slow
@SETTINGS
@given(gesture_sets, st.sampled_from(["greedy", "local"]))
def test_batch_equals_one_at_a_time(problem, method):
    rng, kind, boundary = problem
    mean, beta = _problem(rng, kind)
    batch = gp.find_primitives(mean, beta, n_primitives=K, method=method, boundary=boundary)
    for g in range(mean.shape[0]):
        one = gp.find_primitives(mean[g], beta[g], n_primitives=K, method=method, boundary=boundary)
        np.testing.assert_array_equal(one.indices, batch.indices[g])
        np.testing.assert_allclose(one.error_curve, batch.error_curve[g], rtol=1e-12)
        assert one.indices.shape == (K,) and one.error_curve.shape == (K + 1,)


def test_leading_batch_axes_are_kept(rng):
    mean, beta = _problem(rng, "det", g=6)
    res = gp.find_primitives(mean.reshape(2, 3, N, 4), beta.reshape(2, 3, N, 4), n_primitives=4)
    flat = gp.find_primitives(mean, beta, n_primitives=4)
    assert res.indices.shape == (2, 3, 4) and res.error_curve.shape == (2, 3, 5)
    np.testing.assert_array_equal(res.indices.reshape(6, 4), flat.indices)


def test_threshold_stops_as_soon_as_error_falls_below(rng):
    mean, beta = _problem(rng, "det", g=4)
    full = gp.find_primitives(mean, beta, n_primitives=10, method="local")
    thr = float(np.median(np.asarray(full.error_curve[:, 4])))
    res = gp.find_primitives(mean, beta, n_primitives=10, method="local", threshold=thr)
    for g in range(4):
        curve = np.asarray(full.error_curve[g])
        below = np.nonzero(curve < thr)[0]
        n_used = int(below[0]) if below.size else 10
        assert int(res.n_used[g]) == n_used
        np.testing.assert_array_equal(
            res.indices[g, :n_used], full.indices_per_k[g, n_used - 1, :n_used] if n_used else []
        )
        assert np.all(np.asarray(res.indices[g, n_used:]) == -1)
        assert np.all(np.isnan(np.asarray(res.times[g, n_used:])))
        assert np.all(np.isnan(np.asarray(res.error_curve[g, n_used + 1 :])))
        assert float(res.error_curve[g, n_used]) < thr or n_used == 10
    assert not np.all(np.asarray(res.n_used) == 10)  # the threshold did stop some


@pytest.mark.slow
def test_one_compilation_serves_k_1_to_10(rng):
    """k is traced; the capacity (16) is static: greedy and local compile once each."""
    x = random_gestures(rng, 3, 6, 43)  # a shape no other test uses
    stats = gp.trajectory_stats(x)
    beta = gp.density_weights(stats.cov)
    for method in ("greedy", "local"):
        before = select_primitives._cache_size()
        curves = [
            gp.find_primitives(stats.mean, beta, n_primitives=k, method=method).error_curve
            for k in range(1, 11)
        ]
        assert select_primitives._cache_size() - before == 1
        # and the k runs are consistent: run k's curve is a prefix of run 10's
        for k, c in enumerate(curves, start=1):
            np.testing.assert_allclose(c, curves[-1][:, : k + 1], rtol=1e-12)
