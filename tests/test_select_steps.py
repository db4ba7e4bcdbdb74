"""The named steps of the greedy and local selection (`gesture_prims._select`), each alone
against a plain NumPy/SciPy loop (`reference`'s independent spline): one gesture, a
capacity of 4 primitives with 3 placed (so one knot slot and one piece are padding). Each
step is called jitted, one compiled program (op by op its operations compile one by one)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference
from scipy.interpolate import CubicSpline

from gesture_prims import _select as S

N, D, CAP = 30, 3, 4
INNER = (5, 6, 20)  # knots 5 and 6 are neighbours: their moves towards each other are refused
T = np.arange(N) / (N - 1)


def _gesture(seed=0):
    rng = np.random.default_rng(seed)
    freq, phase = rng.uniform(0.5, 2, (1, D)), rng.uniform(0, 6, (1, D))
    mean = 20 * np.sin(2 * np.pi * freq * T[:, None] + phase) + rng.normal(0, 1, (N, D))
    wbeta = rng.uniform(0.1, 1, (N, D)) / D
    return mean, wbeta


def _knots(inner=INNER):
    """Sorted knot sample indices with both endpoints, padded with 0 to `CAP + 2` slots."""
    active = sorted([0, N - 1, *inner])
    return np.array(active + [0] * (CAP + 2 - len(active)), np.int32), len(active)


@functools.cache
def _spline(boundary):
    return jax.jit(S._spline_on_grid, static_argnames="boundary")


def _grid_spline(boundary, seed=0):
    mean, wbeta = _gesture(seed)
    knots, n = _knots()
    sp = _spline(boundary)(jnp.asarray(mean), jnp.asarray(wbeta), jnp.asarray(knots), n, boundary)
    return mean, wbeta, knots, n, sp


def _numpy_piece_sums(mean, wbeta, knots, n):
    """The 14 `PieceSums` of every piece by a loop over pieces and samples, `(14, M-1, D)`."""
    out = np.zeros((14, CAP + 1, D))
    for i in range(n - 1):
        lo, hi = knots[i], knots[i + 1]
        last = i == n - 2  # the last piece holds its right end, the grid's last sample
        for j in range(lo, hi + 1 if last else hi):
            u = (T[j] - T[lo]) / (T[hi] - T[lo])
            f = {"v": 1 - u, "u": u, "a": (1 - u) ** 3 - (1 - u), "b": u**3 - u}
            for row, name in enumerate(S.PieceSums._fields):
                if name[0] == "m":
                    out[row, i] += wbeta[j] * mean[j] * f[name[1]]
                else:
                    out[row, i] += wbeta[j] * f[name[0]] * f[name[1]]
    return out


def test_greedy_pick_takes_the_free_sample_of_largest_lambda_first_on_ties():
    lam = np.random.default_rng(1).integers(0, 4, N).astype(float)  # many ties
    lam[[0, 5, 6]] = 10.0  # taken samples (an endpoint and two knots) are never picked
    knots, n = _knots()
    j = int(jax.jit(S._greedy_pick)(jnp.asarray(lam), jnp.asarray(knots), n))
    free = [i for i in range(N) if i not in knots[:n]]
    assert j == max(free, key=lambda i: (lam[i], -i))
    grown = np.asarray(jax.jit(S._insert_sorted)(jnp.asarray(knots), n, j))
    assert list(grown[: n + 1]) == sorted([*knots[:n], j])


@pytest.mark.parametrize("boundary", ["natural", "not-a-knot"])
def test_the_spline_on_the_grid_is_scipys(boundary):
    mean, wbeta, knots, n, sp = _grid_spline(boundary)
    want = reference.criterion(mean, wbeta, 1.0, list(knots[:n]), boundary)
    np.testing.assert_allclose(np.asarray(sp.lam), want, rtol=1e-9, atol=1e-12)
    cs = CubicSpline(T[knots[:n]], mean[knots[:n]], bc_type=boundary)
    np.testing.assert_allclose(np.asarray(sp.mom)[:n], cs(T[knots[:n]], 2), rtol=1e-9, atol=1e-9)


def test_refreshed_piece_sums_are_the_sums_over_each_piece():
    mean, wbeta, knots, n, sp = _grid_spline("natural")
    refresh = jax.jit(S._refresh_sums)
    table = jnp.zeros((14, CAP + 1, D))
    for dirty in ([0, 1], [2, 3]):  # the four active pieces, two at a time
        table = refresh(
            jnp.asarray(mean), jnp.asarray(wbeta), sp, table, jnp.asarray(dirty, jnp.int32)
        )  # the queue's dirty pieces are int32
    np.testing.assert_allclose(
        np.asarray(table), _numpy_piece_sums(mean, wbeta, knots, n), rtol=1e-12, atol=1e-12
    )
    assert not np.any(np.asarray(table)[:, n - 1 :])  # the padding piece stays 0
    # a step with no dirty piece leaves the sums alone
    again = refresh(
        jnp.asarray(mean), jnp.asarray(wbeta), sp, table, jnp.asarray([-1, -1], jnp.int32)
    )
    np.testing.assert_array_equal(np.asarray(again), np.asarray(table))


def test_residual_sums_are_the_weighted_residual_times_each_basis_function():
    mean, wbeta, knots, n, sp = _grid_spline("natural")
    table = jnp.asarray(_numpy_piece_sums(mean, wbeta, knots, n))
    res = jax.jit(S._residual_sums)(sp, table)
    recon = CubicSpline(T[knots[:n]], mean[knots[:n]], bc_type="natural")(T)
    for name in ("v", "u", "a", "b"):
        want = np.zeros((CAP + 1, D))
        for i in range(n - 1):
            lo, hi = knots[i], knots[i + 1]
            for j in range(lo, hi + 1 if i == n - 2 else hi):
                u = (T[j] - T[lo]) / (T[hi] - T[lo])
                f = {"v": 1 - u, "u": u, "a": (1 - u) ** 3 - (1 - u), "b": u**3 - u}[name]
                want[i] += wbeta[j] * (mean[j] - recon[j]) * f
        got = np.asarray(getattr(res, name))[: n - 1]
        np.testing.assert_allclose(got, want[: n - 1], rtol=1e-8, atol=1e-9)


def test_candidate_moves_are_every_primitive_by_one_sample_into_a_free_one():
    mean, _, knots, n, sp = _grid_spline("natural")
    moves = jax.jit(S._candidate_moves)(jnp.asarray(mean), jnp.asarray(knots), n, sp)
    for c in range(2 * CAP):
        r, step = c // 2 + 1, (-1 if c % 2 == 0 else 1)
        assert int(moves.rank[c]) == r and int(moves.step[c]) == step
        if r > n - 2:  # a slot past the last primitive
            assert not moves.valid[c]
            continue
        new = knots[r] + step
        assert bool(moves.valid[c]) == (new not in (knots[r - 1], knots[r + 1]))
        assert int(moves.p[c]) == knots[r] and int(moves.q[c]) == new
        assert float(moves.t_new[c]) == pytest.approx(T[new], rel=1e-15)
        assert float(moves.h_left[c]) == pytest.approx(T[new] - T[knots[r - 1]], rel=1e-12)
        assert float(moves.h_right[c]) == pytest.approx(T[knots[r + 1]] - T[new], rel=1e-12)
    assert int(np.sum(np.asarray(moves.valid))) == 4  # 5 -> 6 and 6 -> 5 refused


@pytest.mark.parametrize("boundary", ["natural", "not-a-knot"])
def test_each_candidates_moments_and_error_are_those_of_its_moved_knots(boundary):
    """`_moment_changes` (Woodbury) against SciPy's moments of every moved knot set, and
    the whole evaluation (`_step_one`: E + the far and near changes) against the E of
    the moved knots on the grid."""
    mean, wbeta, knots, n, sp = _grid_spline(boundary)
    moves = jax.jit(S._candidate_moves)(jnp.asarray(mean), jnp.asarray(knots), n, sp)
    dm = jax.jit(S._moment_changes, static_argnames="boundary")(sp, moves, n, boundary)
    table = jnp.asarray(_numpy_piece_sums(mean, wbeta, knots, n))
    step = jax.jit(S._step_one, static_argnames="boundary")
    ev = step(
        jnp.asarray(mean), jnp.asarray(wbeta), jnp.asarray(knots), n, table,
        jnp.asarray([-1, -1], jnp.int32), boundary=boundary,
    )  # fmt: skip
    e = reference.error(mean, wbeta, 1.0, list(knots[:n]), boundary)
    assert float(ev.e) == pytest.approx(e, rel=1e-10)
    for c in range(2 * CAP):
        if not moves.valid[c]:
            assert np.isinf(float(ev.errs[c]))
            continue
        trial = knots[:n].copy()
        trial[c // 2 + 1] = int(ev.new[c])
        cs = CubicSpline(T[trial], mean[trial], bc_type=boundary)
        want = cs(T[trial], 2) - np.asarray(sp.mom)[:n]
        np.testing.assert_allclose(np.asarray(dm)[:n, :, c], want, rtol=1e-8, atol=1e-8)
        e_trial = reference.error(mean, wbeta, 1.0, list(trial), boundary)
        assert float(ev.errs[c]) == pytest.approx(e_trial, rel=1e-10)


def _search():
    knots, n = _knots()
    order = np.array([20, 5, 6, -1], np.int32)  # selection order
    sums = np.arange(14 * (CAP + 1) * D, dtype=float).reshape(14, CAP + 1, D)
    return S.SearchState(
        knots=jnp.asarray(knots),
        n_knots=jnp.asarray(n, jnp.int32),
        order=jnp.asarray(order),
        per_k=jnp.full((CAP, CAP), -1, jnp.int32),
        curve=jnp.full(CAP + 1, jnp.nan),
        sums=jnp.asarray(sums),
    )


def test_a_move_changes_the_knot_and_its_place_in_the_order():
    search = _search()
    moved = jax.jit(S._moved)(search, jnp.asarray(3), jnp.asarray(21, jnp.int32))
    assert list(np.asarray(moved.knots)) == [0, 5, 6, 21, 29, 0]
    assert list(np.asarray(moved.order)) == [21, 5, 6, -1]
    np.testing.assert_array_equal(np.asarray(moved.sums), np.asarray(search.sums))


def test_a_finished_k_is_recorded_in_the_curve_and_the_index_sets():
    recorded = jax.jit(S._recorded)(_search(), jnp.asarray(2.5))
    curve = np.asarray(recorded.curve)
    assert curve[3] == 2.5 and np.all(np.isnan(np.delete(curve, 3)))
    per_k = np.asarray(recorded.per_k)
    assert list(per_k[2]) == [20, 5, 6, -1]
    assert np.all(np.delete(per_k, 2, axis=0) == -1)


def test_a_greedy_step_inserts_the_pick_and_shifts_the_later_pieces_sums():
    search = _search()
    lam = np.zeros(N)
    lam[12] = 1.0
    grown, pos = jax.jit(S._grown)(search, jnp.asarray(lam))
    assert list(np.asarray(grown.knots)) == [0, 5, 6, 12, 20, 29]
    assert list(np.asarray(grown.order)) == [20, 5, 6, 12]
    assert int(grown.n_knots) == 6 and int(pos) == 3  # splits piece 2 = [6, 20]
    old, new = np.asarray(search.sums), np.asarray(grown.sums)
    np.testing.assert_array_equal(new[:, :4], old[:, :4])  # piece 3 is recomputed (dirty)
    np.testing.assert_array_equal(new[:, 4], old[:, 3])


def test_widening_pads_every_field_with_its_empty_value():
    search = jax.tree.map(lambda a: jnp.asarray(np.asarray(a)[None]), _search())
    wide = jax.jit(S._widen, static_argnums=1)(search, 2 * CAP)
    assert wide.knots.shape == (1, 2 * CAP + 2) and not np.any(np.asarray(wide.knots)[0, -4:])
    assert np.all(np.asarray(wide.order)[0, CAP:] == -1)
    assert wide.per_k.shape == (1, 2 * CAP, 2 * CAP) and np.all(np.asarray(wide.per_k) == -1)
    assert np.all(np.isnan(np.asarray(wide.curve)))
    assert wide.sums.shape == (1, 14, 2 * CAP + 1, D)
    np.testing.assert_array_equal(
        np.asarray(wide.sums)[0, :, : CAP + 1], np.asarray(search.sums)[0]
    )
    assert not np.any(np.asarray(wide.sums)[0, :, CAP + 1 :])
