"""Gradient-refined continuous placement and the exhaustive optimum."""

import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest
import reference as ref
from conftest import CANON_D, CANON_G, CANON_N, CANON_R, random_gestures

import gesture_prims as gp
from gesture_prims._gradient import (
    min_gap,
    nearest_samples,
    params_to_knots,
    refine_times,
    times_to_params,
)

# The shared problem of the gradient tests: the canonical size (tests/conftest.py), K
# primitives, the default `Gradient()`; its programs (the local search, the seeds, the
# refinement's work queue) compile once per boundary for the whole file (and for
# tests/test_methods.py's, of the same size, in the same worker).
B, N, K = CANON_G, CANON_N, 4


def _problem(rng, kind="det", g=B, n=N):
    x = random_gestures(rng, g, CANON_R, n, CANON_D)
    st = gp.trajectory_stats(x)
    return st.mean, gp.density_weights(st.cov, kind)


@functools.cache
def _solved(kind: str, boundary: str):
    """The shared problem with density `kind` (the same gestures for every kind), its
    local and its default gradient solution at K: `(mean, beta, local, gradient)`."""
    mean, beta = _problem(np.random.default_rng(12345), kind)
    loc = gp.find_primitives(mean, beta, n_primitives=K, method="local", boundary=boundary)
    grad = gp.find_primitives(mean, beta, n_primitives=K, method="gradient", boundary=boundary)
    return mean, beta, loc, grad


# natural in the quick suite (the shared programs: no new compilation), not-a-knot with
# the other not-a-knot runs
@pytest.mark.parametrize(
    "kind,boundary",
    [
        ("det", "natural"),
        pytest.param("none", "not-a-knot", marks=pytest.mark.slow),
        ("diag", "natural"),
    ],
)
def test_gradient_never_worse_than_local(kind, boundary):
    mean, beta, loc, grad = _solved(kind, boundary)
    k = K
    e_loc, e_grad = np.asarray(loc.error_curve), np.asarray(grad.error_curve)
    assert np.all(e_grad <= e_loc * (1 + 1e-12))
    assert np.mean(e_grad[:, 1:] < e_loc[:, 1:] * (1 - 1e-6)) > 0.5  # it does improve
    # the reported error is the error of the reported times
    for i in range(k):
        recon = gp.reconstruct(mean, grad.times_per_k[:, i], boundary)
        np.testing.assert_allclose(gp.total_error(mean, recon, beta), e_grad[:, i + 1], rtol=1e-9)
    t = np.asarray(grad.times)
    assert np.all((t > 0) & (t < 1))
    gaps = np.diff(np.concatenate([np.zeros((B, 1)), np.sort(t, 1), np.ones((B, 1))], 1), axis=1)
    assert np.all(gaps >= min_gap(N) * (1 - 1e-9))
    assert grad.kept_start.shape == (B, k) and grad.solver_result.shape == (B, k)
    assert np.array_equal(np.asarray(grad.indices), np.floor(t * (N - 1) + 0.5).astype(int))
    # a solve cut at its first step cannot move (max_steps is traced: no new compilation):
    # where no other start begins lower the local start is kept, exactly, and flagged
    cut = gp.find_primitives(
        mean, beta, n_primitives=k, method=gp.Gradient(max_steps=1), boundary=boundary
    )
    kept = np.asarray(cut.kept_start)
    assert kept.any()
    np.testing.assert_array_equal(
        np.asarray(cut.times_per_k)[kept], np.asarray(loc.times_per_k)[kept]
    )
    np.testing.assert_allclose(
        np.asarray(cut.error_curve)[:, 1:][kept], e_loc[:, 1:][kept], rtol=1e-12
    )  # E of the same times, evaluated elsewhere
    assert np.all(
        np.asarray(cut.solver_result)[kept] == optx.RESULTS.nonlinear_max_steps_reached._value
    )
    # not kept: a seed that begins lower, or the local start a rounding lower
    assert np.all(np.asarray(cut.error_curve)[:, 1:] <= e_loc[:, 1:] * (1 + 1e-12))


# natural in the quick suite: the shared gradient run (`_solved`)
@pytest.mark.parametrize(
    "boundary", ["natural", pytest.param("not-a-knot", marks=pytest.mark.slow)]
)
def test_gradient_reaches_the_discrete_optimum_for_small_k(boundary):
    """For k <= 2 every sample subset is a seed, so the discrete optimum is a start and the
    result is at most its E (by construction); for k = 3 the seeds come from a grid of
    every few samples and reach it on most gestures."""
    mean, beta, _, grad = _solved("det", boundary)
    ex = gp.find_primitives(mean, beta, n_primitives=3, method="exhaustive", boundary=boundary)
    e_grad, e_ex = np.asarray(grad.error_curve[:, 1:4]), np.asarray(ex.error_curve[:, 1:])
    assert np.all(e_grad[:, :2] <= e_ex[:, :2] * (1 + 1e-12))
    assert np.mean(e_grad[:, 2] <= e_ex[:, 2] * (1 + 1e-9)) >= 0.75


def test_seed_grid_search_matches_a_plain_loop(rng):
    """The seeds' E of every sample subset (one cardinal basis per knot set, shared by
    the gestures) is E of the reconstruction through those samples, and the distinct
    best are those a plain loop picks."""
    from gesture_prims import _gradient as G

    mean, beta = (np.asarray(a) for a in _problem(rng, "det", g=3, n=30))
    wbeta = beta * 0.25
    for boundary in ("natural", "not-a-knot"):
        # one table of every k <= 3, the smaller knot sets padded (one compilation)
        table, bases, rows = G._seed_table(30, 3, boundary)
        e_all = np.asarray(
            G._grid_subset_energies(
                jnp.asarray(mean), jnp.asarray(wbeta), jnp.asarray(table), jnp.asarray(bases)
            )
        )
        for k in (1, 2, 3):
            begin, end, stride = rows[k - 1]
            knots = table[begin:end, : k + 2]
            points = range(1, 29, stride)  # every interior sample for k <= 2 (full grid)
            assert (stride == 1) == (k <= 2)
            want_sets = [[0, *c, 29] for c in itertools.combinations(points, k)]
            np.testing.assert_array_equal(knots, want_sets)
            assert np.all(table[begin:end, k + 2 :] == 29)
            e = e_all[:, begin:end]
            for i in rng.choice(len(knots), min(20, len(knots)), replace=False):
                for g in range(3):
                    want = ref.error(mean[g], beta[g], 0.25, list(knots[i]), boundary)
                    np.testing.assert_allclose(e[g, i], want, rtol=1e-9)
            subsets = knots[:, 1:-1]
            got = G._distinct_best(e, subsets, 7, 3)
            for g in range(3):
                taken = []
                for i in np.argsort(e[g], kind="stable"):
                    if all(np.max(np.abs(subsets[i] - t)) > 3 for t in taken):
                        taken.append(subsets[i])
                    if len(taken) == 7:
                        break
                taken += [taken[-1]] * (7 - len(taken))  # fewer that distinct: the last again
                np.testing.assert_array_equal(got[g], np.stack(taken))


@pytest.mark.slow
def test_solver_second_order_term_saves_steps():
    """Levenberg-Marquardt with the secant estimate of the second-order term reaches the
    same minima as without it (from the local solutions: one basin) in fewer steps in
    all, every solve before the step cap."""
    from gesture_prims import _gradient as G
    from gesture_prims._solver import CholeskyLevenbergMarquardt

    mean, beta, loc, _ = _solved("det", "natural")
    wbeta = np.asarray(beta) * 0.25
    times = np.sort(np.asarray(loc.times_per_k), axis=-1)
    gap = min_gap(N)
    grid = jnp.arange(N) / (N - 1)

    def fn(q, args):
        return G._residuals(q, args, gap, "natural"), None

    @jax.jit
    def solve(t0, mean, wbeta, k, secant):
        args = (mean, jnp.sqrt(wbeta), G.spline_moments(grid, mean, N, "natural"), k)
        q0 = G.times_to_params(t0, k, gap, G.START_FLOOR * gap)
        out = {}
        for name, sec in (("plain", False), ("secant", True)):
            sol = optx.least_squares(
                fn,
                CholeskyLevenbergMarquardt(1e-12, 0.0, secant=sec),
                q0,
                args,
                max_steps=256,
                throw=False,
                has_aux=True,
            )
            e = lambda q: jnp.sum(fn(q, args)[0] ** 2)  # noqa: E731
            out[name] = (e(sol.value), sol.stats["num_steps"])
        return out

    total = {"plain": 0, "secant": 0}
    for g in range(B):
        for k in range(2, K + 1):
            t0 = np.full(10, np.nan)
            t0[:k] = times[g, k - 1, :k]
            out = solve(jnp.asarray(t0), jnp.asarray(mean[g]), jnp.asarray(wbeta[g]), k, 0)
            np.testing.assert_allclose(out["secant"][0], out["plain"][0], rtol=1e-6)
            for name, (_, steps) in out.items():
                total[name] += int(steps)
                assert int(steps) < 256, (name, g, k)
    assert total["secant"] < total["plain"], total


def test_parametrisation_round_trip(rng):
    gap = min_gap(50)
    for k in (1, 3, 7):
        times = np.full(16, np.nan)
        times[:k] = np.sort(rng.choice(np.arange(1, 49), k, replace=False)) / 49
        q = times_to_params(jnp.asarray(times), k, gap)
        knots = np.asarray(params_to_knots(q, k, gap))
        np.testing.assert_allclose(knots[1 : k + 1], times[:k], atol=1e-12)
        assert knots[0] == 0 and np.all(knots[k + 1 :] == 1)
        # any parameters give ordered knots at least one sample apart, and from the ends
        q = jnp.asarray(rng.normal(scale=5, size=17))
        kn = np.asarray(params_to_knots(q, k, gap))[: k + 2]
        assert np.all(np.diff(kn) >= gap * (1 - 1e-9))
    # a start at adjacent samples is widened by the floor, not sent to infinity
    times = np.full(4, np.nan)
    times[:2] = np.array([10, 11]) / 49
    q = np.asarray(times_to_params(jnp.asarray(times), 2, gap, 0.01 * gap))
    assert np.all(np.isfinite(q)) and q[1] > 0
    np.testing.assert_allclose(
        np.asarray(params_to_knots(q, 2, gap))[1:3], times[:2], atol=0.03 * gap
    )


def test_nearest_samples_are_distinct_interior_samples(rng):
    n = 30
    h = 1.0 / (n - 1)
    # half-sample ties and times an ulp under a whole sample apart
    times = np.array(
        [
            [1.5 * h, 2.5 * h * (1 - 1e-15), 3.5 * h, np.nan],
            [h, 2 * h, (n - 2) * h, np.nan],
            [0.5, 0.5 + h * (1 - 1e-14), np.nan, np.nan],
        ]
    )
    idx = np.asarray(nearest_samples(times, n))
    assert np.all(idx[:, -1] == -1) and idx[2, 2] == -1
    for row, t in zip(idx, times, strict=True):
        got = row[~np.isnan(t)]
        assert len(set(got)) == got.size and np.all((got >= 1) & (got <= n - 2))
        assert np.all(np.abs(got - t[~np.isnan(t)] * (n - 1)) <= 1.0)
    # random sets of times a sample apart: distinct, nearest up to ties, order kept (40
    # sets of k <= 9, NaN padded: one batch, one compilation)
    ks, qs, perms = [], np.zeros((40, 10)), []
    for row in range(40):
        k = int(rng.integers(1, 10))
        qs[row, : k + 1] = rng.normal(size=k + 1)  # the padding past k is unused
        ks.append(k)
        perms.append(rng.permutation(k))
    knots = np.asarray(jax.vmap(params_to_knots, (0, 0, None))(qs, jnp.asarray(ks, jnp.int32), h))
    times = np.full((40, 9), np.nan)
    for row, (k, perm) in enumerate(zip(ks, perms, strict=True)):
        times[row, :k] = knots[row, 1 : k + 1][perm]
    idx = np.asarray(nearest_samples(times, n))
    for k, got, t in zip(ks, idx, times, strict=True):
        assert np.all(got[k:] == -1)
        got, t = got[:k], t[:k]
        assert len(set(got)) == k and np.all((got >= 1) & (got <= n - 2))
        assert np.all(np.abs(got - t * (n - 1)) <= 0.5 + 1e-9)


def test_error_gradient_with_respect_to_times_matches_finite_differences(rng):
    mean, beta = _problem(rng, "det", g=1)
    mean, beta = mean[0], beta[0]
    t = jnp.array([0.13, 0.37, 0.52, 0.81])
    h = 1e-6
    # the points t and t +- h e_i, E and its gradient at each in one program per boundary
    shifts = np.concatenate([np.zeros((1, 4)), h * np.eye(4), -h * np.eye(4)])
    for boundary in ("natural", "not-a-knot"):

        def energy(t, boundary=boundary):
            return gp.total_error(mean, gp.reconstruct(mean, t, boundary), beta)

        e, grads = jax.jit(jax.vmap(jax.value_and_grad(energy)))(t + shifts)
        e, grad = np.asarray(e), np.asarray(grads[0])
        for i in range(4):
            fd = (e[1 + i] - e[5 + i]) / (2 * h)
            assert abs(grad[i] - fd) <= 1e-5 * max(1.0, abs(float(fd)))


@pytest.mark.slow
@pytest.mark.parametrize("boundary", ["natural", "not-a-knot"])
def test_exhaustive_matches_brute_force(boundary, rng):
    n, k_max = 14, 3
    mean, beta = _problem(rng, "det", g=3, n=n)
    w = np.full(4, 0.25)
    res = gp.find_primitives(mean, beta, n_primitives=k_max, method="exhaustive", boundary=boundary)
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
        np.testing.assert_allclose(
            res.error_curve[g, 0], ref.error(m, b, w, [0, n - 1], boundary), rtol=1e-9
        )
    # the optimum is never worse than local search
    loc = gp.find_primitives(mean, beta, n_primitives=k_max, method="local", boundary=boundary)
    assert np.all(np.asarray(res.error_curve) <= np.asarray(loc.error_curve) * (1 + 1e-12))


@pytest.mark.parametrize(
    "boundary", ["natural", pytest.param("not-a-knot", marks=pytest.mark.slow)]
)
def test_piece_tables_give_the_error_of_every_subset(boundary, rng, monkeypatch):
    """E from the per-piece sums (O(k) a subset) is E of the spline evaluated on the grid,
    for random subsets of every size the exhaustive search uses, gesture blocks too."""
    from gesture_prims import _exhaustive

    n, g = N, B
    mean, beta = _problem(rng, "diag", g=g, n=n)
    wbeta = np.asarray(beta) * 0.25
    w = np.full(4, 0.25)
    for k in (1, 2, 3):
        subsets = np.sort(
            np.stack([rng.choice(np.arange(1, n - 1), k, replace=False) for _ in range(40)]), axis=1
        )
        knots = np.zeros((40, 5), np.int32)
        knots[:, 1 : k + 1] = subsets
        knots[:, k + 1] = n - 1  # slots past k + 2 hold garbage (zeros)
        got = np.asarray(
            _exhaustive.subset_errors(
                _exhaustive.piece_sums(jnp.asarray(mean), jnp.asarray(wbeta)),
                jnp.asarray(mean),
                knots,
                k + 2,
                boundary,
            )
        )
        assert got.shape == (g, 40)
        for j in range(g):
            want = [
                ref.error(np.asarray(mean[j]), np.asarray(beta[j]), w, [0, *s, n - 1], boundary)
                for s in subsets
            ]
            np.testing.assert_allclose(got[j], want, rtol=1e-11)
    # blocks of gestures give the result of one block
    monkeypatch.setattr(_exhaustive, "GESTURE_BLOCK", 1)  # three blocks of gestures
    full = _exhaustive.exhaustive_primitives(jnp.asarray(mean), jnp.asarray(wbeta), 3, boundary)
    monkeypatch.setattr(_exhaustive, "GESTURE_BLOCK", 100)
    one = _exhaustive.exhaustive_primitives(jnp.asarray(mean), jnp.asarray(wbeta), 3, boundary)
    np.testing.assert_array_equal(full[0], one[0])
    np.testing.assert_allclose(full[1], one[1], rtol=1e-13)  # other batch shapes: rounding


def test_exhaustive_refuses_large_problems(rng):
    mean, beta = _problem(rng, "det", g=1, n=100)
    with pytest.raises(gp.InputError, match=r"exhaustive.*exceed the limit"):
        gp.find_primitives(mean, beta, n_primitives=6, method="exhaustive")


def _local_starts(kind="det", n_starts=8):
    """The shared problem's local solution as every one of `n_starts` starts,
    `(B, n_starts, K, 10)` (the shape of the default `Gradient()` at K: its compiled
    work queue), and `(mean, w beta, local)`."""
    mean, beta, loc, _ = _solved(kind, "natural")
    start = np.sort(np.asarray(loc.times_per_k), axis=-1)
    start = np.pad(start, ((0, 0), (0, 0), (0, 10 - K)), constant_values=np.nan)[:, None]
    return np.repeat(start, n_starts, axis=1), (mean, np.asarray(beta) * 0.25, loc)


def test_vmapped_solve_compiles_once():
    """Every gesture x start x k in one solve: one compilation, reused for new data and
    for other tolerances and step caps (traced, not static)."""
    start, (mean, wbeta, _) = _local_starts()
    refine_times(mean, wbeta, start, "natural", gp.Gradient())
    before = refine_times._cache_size()
    refine_times(mean * 1.1, wbeta, start, "natural", gp.Gradient(rtol=1e-3, max_steps=50))
    assert refine_times._cache_size() == before


@pytest.mark.slow
def test_both_solvers():
    mean, beta, loc, _ = _solved("none", "natural")
    for solver in ("levenberg-marquardt", "bfgs"):
        res = gp.find_primitives(mean, beta, n_primitives=K, method=gp.Gradient(solver=solver))
        assert np.all(np.asarray(res.error_curve) <= np.asarray(loc.error_curve) * (1 + 1e-12))


@pytest.mark.unchecked  # wrong types on purpose: the package's own checks
def test_bad_gradient_options_name_the_option():
    """Refused when `Gradient(...)` is built or `find_primitives` called, before any work
    (so any arrays of the right shapes will do)."""
    mean, beta = np.zeros((1, N, 4)), np.ones((1, N, 4))
    with pytest.raises(gp.InputError, match="solver"):
        gp.find_primitives(mean, beta, n_primitives=K, method=gp.Gradient(solver="adam"))
    with pytest.raises(gp.InputError, match="n_starts"):
        gp.find_primitives(mean, beta, n_primitives=K, method=gp.Gradient(n_starts=0))
    # the gradient's options live in Gradient(...) only: no shorthands beside it
    with pytest.raises(TypeError, match="n_starts"):
        gp.find_primitives(mean, beta, n_primitives=K, method=gp.Gradient(), n_starts=2)  # type: ignore[call-arg]  (old call on purpose)
    with pytest.raises(TypeError, match="solver"):
        gp.find_primitives(mean, beta, n_primitives=K, method="local", solver="bfgs")  # type: ignore[call-arg]  (old call on purpose)
    for bad in (
        dict(rtol=-1.0),
        dict(atol=float("nan")),
        dict(max_steps=0),
        dict(max_steps=2.5),
        dict(seed=True),
        dict(race_steps=-1),
        dict(survivors=0),
        dict(rtol=0.0, atol=0.0),
        dict(race_steps=128),
    ):
        with pytest.raises(gp.InputError, match=next(iter(bad))):
            gp.Gradient(**bad)
    assert gp.solver_message(0) == ""


def test_options_reach_the_solver():
    """The step cap and the tolerances are the solver's: a cap of 2 steps stops every
    start there (its code says so) and a loose tolerance takes fewer steps. (Every start
    is the local solution: the default's shapes and static options, one compilation.)"""
    start, (mean, wbeta, loc) = _local_starts()
    capped = optx.RESULTS.nonlinear_max_steps_reached._value
    steps = {}
    for name, options in (
        ("cap", gp.Gradient(max_steps=2)),
        ("tight", gp.Gradient(rtol=1e-10)),
        ("loose", gp.Gradient(rtol=1e-2)),
    ):
        _, e, code, _, st = (
            np.asarray(a) for a in refine_times(mean, wbeta, start, "natural", options)
        )
        steps[name] = st
        assert np.all(e <= np.asarray(loc.error_curve)[:, None, 1:] * (1 + 1e-12))
        if name == "cap":  # every start's solve, 2 steps, and the polish of the best of
            # each (gesture, k), 2 steps more: one of the equal starts
            assert np.all(code == capped)
            assert np.all((st == 2) | (st == 4)) and np.all(np.sum(st == 4, axis=1) == 1)
    assert steps["loose"].sum() < steps["tight"].sum()
    assert np.all(steps["tight"] < 128)


@pytest.mark.slow
def test_work_queue_gives_each_problem_its_own_solve(rng):
    """The queue (slots taking new problems as others end) ends every problem where a
    solve of that problem alone ends (`optx.least_squares` with the same solver), with
    the same steps; fewer slots than problems, so slots are reused."""
    from gesture_prims import _gradient as G

    mean, beta = _problem(rng, "diag", g=3, n=30)
    wbeta = np.asarray(beta) * 0.25
    n, k_max = 30, 4
    gap = min_gap(n)
    starts = np.sort(rng.uniform(0.1, 0.9, size=(3, 2, k_max, k_max)), axis=-1)
    starts[..., np.arange(k_max)[None, :] > np.arange(k_max)[:, None]] = np.nan
    solver = gp.Gradient().optimistix_solver()
    grid = jnp.arange(n) / (n - 1)
    moments = jax.vmap(lambda m: G.spline_moments(grid, m, n, "natural"))(jnp.asarray(mean))
    sqrt_wbeta = jnp.sqrt(jnp.asarray(wbeta))
    flat = jnp.asarray(starts.reshape(-1, k_max))
    problems = jnp.arange(flat.shape[0], dtype=jnp.int32)  # int32 counts, as the package's
    gesture = problems // (2 * k_max)
    ks = problems % k_max + 1
    q0 = jax.vmap(lambda t, k: G.times_to_params(t, k, gap, G.START_FLOOR * gap))(flat, ks)

    def fn(q, args):
        return G._residuals(q, args, gap, "natural"), None

    def load(i):
        return (jnp.asarray(mean)[gesture[i]], sqrt_wbeta[gesture[i]], moments[gesture[i]], ks[i])

    # a cap of 10 steps: some problems end before it, the others there (over more steps
    # the batched and the single arithmetic round differently, and in a flat valley the
    # paths part at the solver's tolerance)
    q, code, steps = jax.jit(lambda q0: G.solve_queue(solver, fn, q0, load, 10, 5))(q0)
    steps = np.asarray(steps)
    assert 0 < np.sum(steps < 10) < len(steps)

    @jax.jit
    def alone(q0, args):  # one problem, by optimistix's own loop
        sol = optx.least_squares(fn, solver, q0, args, max_steps=10, throw=False, has_aux=True)
        return sol.value, sol.stats["num_steps"]

    for p in range(flat.shape[0]):
        want, st = alone(q0[p], load(jnp.asarray(p)))
        k = int(ks[p])
        np.testing.assert_allclose(
            np.asarray(G.params_to_knots(q[p], k, gap))[1 : k + 1],
            np.asarray(G.params_to_knots(want, k, gap))[1 : k + 1],
            atol=1e-9,
        )
        assert int(steps[p]) == int(st)


@pytest.mark.slow
def test_local_search_does_not_move_on_rounding():
    """A straight-line mean is reproduced exactly by any knots: E is rounding, and no move
    may be taken on it (without the tolerance: 300,007 moves, 9.6 s)."""
    from gesture_prims._select import _local_queue

    n = 40
    t = np.linspace(0.0, 1.0, n)
    mean = np.stack([10 + 30 * t, -20 + 5 * t, 40 - 60 * t, 3 + t], -1)[None]
    wbeta = np.full_like(mean, 0.25)
    _, _, curve, steps = _local_queue(
        jnp.asarray(mean), jnp.asarray(wbeta), jnp.asarray(5), 10, "natural", 1
    )
    assert int(steps) <= 2 * 5 + 2  # a pick and a finished search per k, no move
    assert np.all(np.asarray(curve)[0, :6] < 1e-20)


def test_a_gesture_alone_gets_its_result_in_the_batch():
    """DESIGN.md: a gesture gets the numbers of its row whatever batch it is in (the random
    starts are drawn per seed and k, not per batch): the same gestures in reverse order,
    and one gesture repeated in place of the others (same shapes: no new compilation)."""
    mean, beta, _, batch = _solved("det", "natural")
    for order in ([2, 1, 0], [1, 1, 1]):
        other = gp.find_primitives(
            np.asarray(mean)[order], np.asarray(beta)[order], n_primitives=K, method="gradient"
        )
        row = order.index(1)
        np.testing.assert_allclose(
            np.asarray(other.error_curve[row]), np.asarray(batch.error_curve[1]), rtol=1e-9
        )
        np.testing.assert_allclose(
            np.asarray(other.times_per_k[row]), np.asarray(batch.times_per_k[1]), atol=1e-9
        )
