"""Gradient-refined continuous placement and the exhaustive optimum."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference as ref
from conftest import random_gestures

import gesture_prims as gp
from gesture_prims._gradient import logits_to_knots, min_gap, refine_times, times_to_logits


def _problem(rng, kind="det", g=4, n=40):
    x = random_gestures(rng, g, 6, n)
    st = gp.trajectory_stats(x)
    return st.mean, gp.density_weights(st.cov, kind)


@pytest.mark.parametrize("kind,boundary", [("det", "natural"), ("none", "not-a-knot"),
                                           ("diag", "natural")])
def test_gradient_never_worse_than_local(kind, boundary, rng):
    mean, beta = _problem(rng, kind)
    k = 6
    loc = gp.find_primitives(mean, beta, k, method="local", boundary=boundary)
    grad = gp.find_primitives(mean, beta, k, method="gradient", boundary=boundary)
    e_loc, e_grad = np.asarray(loc.error_curve), np.asarray(grad.error_curve)
    assert np.all(e_grad <= e_loc * (1 + 1e-12))
    assert np.mean(e_grad[:, 1:] < e_loc[:, 1:] * (1 - 1e-6)) > 0.5  # it does improve
    # the reported error is the error of the reported times
    for i in range(k):
        recon = gp.reconstruct(mean, grad.times_per_k[:, i], boundary)
        np.testing.assert_allclose(gp.total_error(mean, recon, beta), e_grad[:, i + 1], rtol=1e-9)
    t = np.asarray(grad.times)
    assert np.all((t > 0) & (t < 1))
    gaps = np.diff(np.concatenate([np.zeros((4, 1)), np.sort(t, 1), np.ones((4, 1))], 1), axis=1)
    assert np.all(gaps >= min_gap(40) * (1 - 1e-9))
    assert grad.kept_start.shape == (4, k) and grad.solver_result.shape == (4, k)
    # kept starts are exactly the local solution
    kept = np.asarray(grad.kept_start)
    np.testing.assert_array_equal(np.asarray(grad.times_per_k)[kept],
                                  np.asarray(loc.times_per_k)[kept])
    assert np.array_equal(np.asarray(grad.indices), np.rint(t * 39).astype(int))


def test_gradient_reaches_the_discrete_optimum_for_small_k(rng):
    mean, beta = _problem(rng, "det", g=6, n=40)
    ex = gp.find_primitives(mean, beta, 3, method="exhaustive")
    grad = gp.find_primitives(mean, beta, 3, method="gradient")
    reach = np.asarray(grad.error_curve[:, 1:]) <= np.asarray(ex.error_curve[:, 1:]) * (1 + 1e-9)
    assert reach.mean() >= 0.75, reach


def test_logit_parametrisation_round_trip(rng):
    gap = min_gap(50)
    for k in (1, 3, 7):
        times = np.full(16, np.nan)
        times[:k] = np.sort(rng.choice(np.arange(1, 49), k, replace=False)) / 49
        z = times_to_logits(jnp.asarray(times), k, gap)
        knots = np.asarray(logits_to_knots(z, k, gap))
        np.testing.assert_allclose(knots[1 : k + 1], times[:k], atol=1e-12)
        assert knots[0] == 0 and np.all(knots[k + 1 :] == 1)
        # any logits give ordered knots at least `gap` apart
        z = jnp.asarray(rng.normal(scale=5, size=17))
        kn = np.asarray(logits_to_knots(z, k, gap))[: k + 2]
        assert np.all(np.diff(kn) >= gap * (1 - 1e-9))


def test_error_gradient_with_respect_to_times_matches_finite_differences(rng):
    mean, beta = _problem(rng, "det", g=1, n=40)
    mean, beta = mean[0], beta[0]
    for boundary in ("natural", "not-a-knot"):
        def energy(t, boundary=boundary):
            return gp.total_error(mean, gp.reconstruct(mean, t, boundary), beta)

        t = jnp.array([0.13, 0.37, 0.52, 0.81])
        grad = np.asarray(jax.grad(energy)(t))
        h = 1e-6
        for i in range(4):
            e = np.zeros(4)
            e[i] = h
            fd = (energy(t + e) - energy(t - e)) / (2 * h)
            assert abs(grad[i] - fd) <= 1e-5 * max(1.0, abs(float(fd)))


@pytest.mark.parametrize("boundary", ["natural", "not-a-knot"])
def test_exhaustive_matches_brute_force(boundary, rng):
    n, k_max = 14, 3
    mean, beta = _problem(rng, "det", g=3, n=n)
    w = np.full(4, 0.25)
    res = gp.find_primitives(mean, beta, k_max, method="exhaustive", boundary=boundary)
    for g in range(3):
        m, b = np.asarray(mean[g]), np.asarray(beta[g])
        for k in range(1, k_max + 1):
            best_e, best = np.inf, None
            for subset in itertools.combinations(range(1, n - 1), k):
                e = ref.error(m, b, w, [0, *subset, n - 1], boundary)
                if e < best_e:
                    best_e, best = e, subset
            np.testing.assert_allclose(res.error_curve[g, k], best_e, rtol=1e-9)
            np.testing.assert_array_equal(res.indices_per_k[g, k - 1, :k], best)
        np.testing.assert_array_equal(res.indices[g], res.indices_per_k[g, -1])
        np.testing.assert_allclose(res.error_curve[g, 0], ref.error(m, b, w, [0, n - 1],
                                                                    boundary), rtol=1e-9)
    # the optimum is never worse than local search
    loc = gp.find_primitives(mean, beta, k_max, method="local", boundary=boundary)
    assert np.all(np.asarray(res.error_curve) <= np.asarray(loc.error_curve) * (1 + 1e-12))


@pytest.mark.parametrize("boundary", ["natural", "not-a-knot"])
def test_piece_tables_give_the_error_of_every_subset(boundary, rng, monkeypatch):
    """E from the per-piece sums (O(k) a subset) is E of the spline evaluated on the grid,
    for random subsets of every size the exhaustive search uses, gesture blocks too."""
    from gesture_prims import _exhaustive

    n, g = 30, 5
    mean, beta = _problem(rng, "diag", g=g, n=n)
    wbeta = np.asarray(beta) * 0.25
    w = np.full(4, 0.25)
    for k in (1, 2, 3):
        subsets = np.sort(np.stack([rng.choice(np.arange(1, n - 1), k, replace=False)
                                    for _ in range(40)]), axis=1)
        knots = np.zeros((40, 5), np.int32)
        knots[:, 1 : k + 1] = subsets
        knots[:, k + 1] = n - 1  # slots past k + 2 hold garbage (zeros)
        monkeypatch.setattr(_exhaustive, "GESTURE_BLOCK", 2)  # three blocks of gestures
        got = _exhaustive.errors_of_subsets(jnp.asarray(mean), jnp.asarray(wbeta), knots,
                                             k + 2, boundary)
        assert got.shape == (g, 40)
        for j in range(g):
            want = [ref.error(np.asarray(mean[j]), np.asarray(beta[j]), w,
                              [0, *s, n - 1], boundary) for s in subsets]
            np.testing.assert_allclose(got[j], want, rtol=1e-11)
    # blocks of gestures give the result of one block
    full = _exhaustive.exhaustive_primitives(jnp.asarray(mean), jnp.asarray(wbeta), 2, boundary)
    monkeypatch.setattr(_exhaustive, "GESTURE_BLOCK", 100)
    one = _exhaustive.exhaustive_primitives(jnp.asarray(mean), jnp.asarray(wbeta), 2, boundary)
    np.testing.assert_array_equal(full[0], one[0])
    np.testing.assert_allclose(full[1], one[1], rtol=1e-13)  # other batch shapes: rounding


def test_exhaustive_refuses_large_problems(rng):
    mean, beta = _problem(rng, "det", g=1, n=100)
    with pytest.raises(ValueError, match=r"exhaustive.*exceed the limit"):
        gp.find_primitives(mean, beta, 6, method="exhaustive")


def test_vmapped_solve_compiles_once(rng):
    """Eight gestures x every k in one solve: one compilation, reused for new data."""
    mean, beta = _problem(rng, "det", g=8, n=37)
    k, cap = 4, 16
    loc = gp.find_primitives(mean, beta, k, method="local")
    start = np.sort(np.asarray(loc.times_per_k), axis=-1)
    start = np.pad(start, ((0, 0), (0, 0), (0, cap - k)), constant_values=np.nan)
    wbeta = np.asarray(beta) * 0.25
    before = refine_times._cache_size()
    refine_times(mean, wbeta, start, "natural", "bfgs")
    refine_times(mean * 1.1, wbeta, start, "natural", "bfgs")
    assert refine_times._cache_size() - before == 1


def test_both_solvers_and_bad_options(rng):
    mean, beta = _problem(rng, "none", g=2, n=30)
    loc = gp.find_primitives(mean, beta, 3, method="local")
    lm = gp.find_primitives(mean, beta, 3, method="gradient", solver="levenberg-marquardt",
                            n_starts=1)
    assert np.all(np.asarray(lm.error_curve) <= np.asarray(loc.error_curve) * (1 + 1e-12))
    with pytest.raises(ValueError, match="solver"):
        gp.find_primitives(mean, beta, 3, method="gradient", solver="adam")
    with pytest.raises(ValueError, match="n_starts"):
        gp.find_primitives(mean, beta, 3, method="gradient", n_starts=0)
    assert gp.solver_message(0) == ""
