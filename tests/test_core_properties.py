"""Properties of the placement methods, checked on generated gesture sets (hypothesis)."""

import jax
import numpy as np
from conftest import CANON_D, CANON_G, CANON_N, CANON_R, random_gestures
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import gesture_prims as gp
from gesture_prims._select import select_primitives

# One shape for every example and test, the canonical size (tests/conftest.py): each method
# and boundary compiles once (K <= 10 shares one knot capacity) for the whole file, and for
# the suite's other tests of that size in the same worker.
G, N, D = CANON_G, CANON_N, CANON_D
K = 6
# the programs are compiled by the first example; 10 examples run in a few seconds
SETTINGS = settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
gesture_sets = st.builds(
    lambda seed, kind, boundary: (np.random.default_rng(seed), kind, boundary),
    st.integers(0, 2**32 - 1),
    st.sampled_from(["det", "diag", "none"]),
    st.sampled_from(["natural", "not-a-knot"]),
)


def _problem(rng, kind):
    """Mean `(G, N, D)` and density `(G, N, D)` of random gestures, on the host."""
    x = random_gestures(rng, G, CANON_R, N, D)
    stats = gp.trajectory_stats(x)
    return np.asarray(stats.mean), np.asarray(gp.density_weights(stats.cov, kind))


def _host(res: gp.Primitives) -> gp.Primitives:
    """`res` with NumPy fields: indexing a device array compiles one slice per index."""
    return jax.tree.map(np.asarray, res)


@SETTINGS
@given(gesture_sets)
def test_local_result_is_a_one_step_local_minimum(problem):
    rng, kind, boundary = problem
    mean, beta = _problem(rng, kind)
    res = _host(gp.find_primitives(mean, beta, n_primitives=K, method="local", boundary=boundary))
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
    pad = G * K * 2 * K - len(moves)  # a fixed batch size: one compilation for all examples
    owner = np.array(owner + [0] * pad)
    moves = np.array(moves + [np.full(K, np.nan)] * pad)
    m = mean[owner]
    e = gp.total_error(m, gp.reconstruct(m, moves, boundary), beta[owner])
    assert np.all(np.asarray(e)[: len(best)] >= np.array(best) * (1 - 1e-10))


@SETTINGS
@given(gesture_sets)
def test_local_search_never_raises_the_error_of_its_start(problem):
    """At every k the local search starts from (set at k - 1) + the greedy pick."""
    rng, kind, boundary = problem
    mean, beta = _problem(rng, kind)
    g_all = mean.shape[0]
    res = _host(gp.find_primitives(mean, beta, n_primitives=K, method="local", boundary=boundary))
    per_k = res.indices_per_k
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


@SETTINGS
@given(gesture_sets, st.sampled_from(["greedy", "local"]))
def test_batch_equals_one_at_a_time(problem, method):
    """Each gesture of a batch gets what it gets alone. With the natural boundary only: the
    batching (greedy's vmap, the local search's work queue of one slot per gesture here)
    is the same for both boundaries, and a gesture alone is another compiled program per
    boundary and method (about 15 s for the local search); both boundaries' selections
    are checked against the reference by tests/test_core_reference.py."""
    rng, kind, _ = problem
    boundary = "natural"
    mean, beta = _problem(rng, kind)
    batch = _host(gp.find_primitives(mean, beta, n_primitives=K, method=method, boundary=boundary))
    for g in range(G):
        one = gp.find_primitives(mean[g], beta[g], n_primitives=K, method=method, boundary=boundary)
        np.testing.assert_array_equal(one.indices, batch.indices[g])
        np.testing.assert_allclose(one.error_curve, batch.error_curve[g], rtol=1e-12)
        assert one.indices.shape == (K,) and one.error_curve.shape == (K + 1,)


def test_leading_batch_axes_are_kept(rng):
    """Batch shapes (G, 1) and (1, G): the flat batch of G gestures each time (one compiled
    program), the result in the input's batch shape."""
    mean, beta = _problem(rng, "det")
    flat = _host(gp.find_primitives(mean, beta, n_primitives=4))
    for batch in ((G, 1), (1, G)):
        res = _host(
            gp.find_primitives(
                mean.reshape(*batch, N, D), beta.reshape(*batch, N, D), n_primitives=4
            )
        )
        assert res.indices.shape == (*batch, 4) and res.error_curve.shape == (*batch, 5)
        assert res.times_per_k.shape == (*batch, 4, 4) and res.n_used.shape == batch
        np.testing.assert_array_equal(res.indices.reshape(G, 4), flat.indices)
        np.testing.assert_array_equal(res.error_curve.reshape(G, 5), flat.error_curve)


def test_threshold_stops_as_soon_as_error_falls_below(rng):
    mean, beta = _problem(rng, "det")
    full = _host(gp.find_primitives(mean, beta, n_primitives=10, method="local"))
    thr = float(np.median(full.error_curve[:, 4]))
    res = _host(gp.find_primitives(mean, beta, n_primitives=10, method="local", threshold=thr))
    for g in range(G):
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


def test_one_compilation_serves_k_1_to_10(rng):
    """k is traced; the capacity (10) is static: greedy and local compile at most once
    each for k = 1..10 (none where an earlier test of the worker compiled the shape)."""
    mean, beta = _problem(rng, "det")
    for method in ("greedy", "local"):
        before = select_primitives._cache_size()
        curves = [
            gp.find_primitives(mean, beta, n_primitives=k, method=method).error_curve
            for k in range(1, 11)
        ]
        assert select_primitives._cache_size() - before <= 1
        # and the k runs are consistent: run k's curve is a prefix of run 10's
        for k, c in enumerate(curves, start=1):
            np.testing.assert_allclose(c, curves[-1][:, : k + 1], rtol=1e-12)
