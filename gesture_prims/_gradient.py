"""Gradient-refined continuous primitive placement (our step beyond the paper).

The paper moves primitives in one-sample steps (section 6.1) and notes that the
result is a local minimum only. Here the k primitive times are continuous and
refined with optimistix, for every k and every gesture in one vmapped solve.

Parametrisation. The k interior times split [0, 1] into k + 1 gaps. With
logits `z_0..z_k` (`z_k` pinned to 0, which removes the softmax's shift
invariance) the gaps are

    g_i = gap + (1 - (k + 1) gap) softmax(z)_i,      t_r = g_0 + ... + g_{r-1},

so the times stay ordered inside (0, 1), at least `gap` apart, for any z.
`gap` is a quarter of the sample spacing, below the spacing of any discrete
start. Knot values come from `m~(t)` (the natural spline through the N mean
samples), so E is smooth in the times.

Residuals `r_ij = sqrt(w_i beta_i(t_j)) (m_i(t_j) - c_i(t_j))` with `E = sum r^2`
suit Levenberg-Marquardt (`optx.least_squares`), the default after the
comparison in `experiments/compare_solvers.py`; `solver="bfgs"` minimises E
directly with `optx.minimise` and BFGS.

A solve that fails, or ends no better than its start, keeps the start: the
result is never worse than the local solution it began from, and it is
flagged in `Primitives.kept_start` with the solver's code in
`Primitives.solver_result`.
"""

import functools
from typing import Literal

import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from . import _jax  # noqa: F401  (float64)
from ._criterion import sample_grid
from ._spline import Boundary, spline_evaluate, spline_moments

Solver = Literal["levenberg-marquardt", "bfgs"]
SOLVERS = ("levenberg-marquardt", "bfgs")
GAP_FRACTION = 0.25  # minimum gap between knots, in sample spacings
MAX_STEPS = 256


def min_gap(n_samples: int) -> float:
    """Smallest distance the parametrisation allows between two knots."""
    return GAP_FRACTION / (n_samples - 1)


def times_to_logits(
    times: Float[Array, " C"], k: Int[Array, ""], gap: float
) -> Float[Array, " C+1"]:
    """Logits of sorted times `times[:k]` (the rest ignored), `z_k = 0` (inverse of
    `logits_to_knots`)."""
    cap = times.shape[0]
    slot = jnp.arange(cap + 1)
    inner = jnp.where(jnp.arange(cap) < k, times, 1.0)
    knots = jnp.concatenate([jnp.zeros(1, times.dtype), inner, jnp.ones(1, times.dtype)])
    gaps = jnp.diff(knots)  # (cap + 1,), gap r between knot r and r + 1; zero past k
    free = jnp.maximum(gaps - gap, 1e-300)
    z = jnp.log(free) - jnp.log(free[k])
    return jnp.where(slot < k, z, 0.0)


def logits_to_knots(
    z: Float[Array, " C+1"], k: Int[Array, ""], gap: float
) -> Float[Array, " C+2"]:
    """Knot times `0, t_1, ..., t_k, 1` (then padding) from gap logits."""
    slot = jnp.arange(z.shape[0])
    active = slot <= k
    z = jnp.where(slot == k, 0.0, z)
    p = jax.nn.softmax(jnp.where(active, z, -jnp.inf))
    gaps = jnp.where(active, gap + (1.0 - (k + 1) * gap) * p, 0.0)
    knots = jnp.concatenate([jnp.zeros(1, z.dtype), jnp.cumsum(gaps)])
    return jnp.where(jnp.arange(knots.shape[0]) >= k + 1, 1.0, knots)


def _residuals(z, args):
    mean, sqrt_wbeta, mean_moments, k, gap, boundary = args
    grid = sample_grid(mean.shape[0], mean.dtype)
    x = logits_to_knots(z, k, gap)
    y = spline_evaluate(grid, mean, mean_moments, mean.shape[0], x)  # m~(x)
    moments = spline_moments(x, y, k + 2, boundary)
    recon = spline_evaluate(x, y, moments, k + 2, grid)
    return sqrt_wbeta * (mean - recon)


def _refine_one(mean, wbeta, start, k, boundary, solver, rtol, atol):
    """Refine one gesture's k sorted start times `start[:k]` (`start` has capacity C)."""
    n = mean.shape[0]
    gap = min_gap(n)
    grid = sample_grid(n, mean.dtype)
    mean_moments = spline_moments(grid, mean, n, "natural")
    args = (mean, jnp.sqrt(wbeta), mean_moments, k, gap, boundary)
    z0 = times_to_logits(start, k, gap)

    def energy(z, args):
        return jnp.sum(_residuals(z, args) ** 2)

    if solver == "bfgs":
        sol = optx.minimise(energy, optx.BFGS(rtol=rtol, atol=atol), z0, args,
                            max_steps=MAX_STEPS, throw=False)
    else:
        sol = optx.least_squares(_residuals, optx.LevenbergMarquardt(rtol=rtol, atol=atol), z0,
                                 args, max_steps=MAX_STEPS, throw=False)
    e0 = energy(z0, args)
    e1 = energy(sol.value, args)
    ok = (sol.result == optx.RESULTS.successful) & jnp.isfinite(e1) & (e1 < e0)
    z = jnp.where(ok, sol.value, z0)
    times = logits_to_knots(z, k, gap)[1:-1]
    times = jnp.where(ok, times, start)  # exactly the start when kept
    times = jnp.where(jnp.arange(times.shape[0]) < k, times, jnp.nan)
    return times, jnp.where(ok, e1, e0), sol.result._value, ~ok, sol.stats["num_steps"]


@functools.partial(jax.jit, static_argnames=("boundary", "solver"))
def refine_times(
    mean: Float[Array, "B N D"],
    wbeta: Float[Array, "B N D"],
    start: Float[Array, "B K C"],
    boundary: Boundary,
    solver: Solver = "levenberg-marquardt",
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> tuple[
    Float[Array, "B K C"], Float[Array, "B K"], Int[Array, "B K"], Bool[Array, "B K"],
    Int[Array, "B K"],
]:
    """Refine the start times of every gesture and every k = 1..K in one vmapped solve.

    **Arguments:**

    - `mean`: mean trajectories, `(B, N, D)`, degrees.
    - `wbeta`: weighted density `w_i beta_i(t_j)`, `(B, N, D)`.
    - `start`: row k - 1 holds the k sorted start times (the local solution with
      k primitives), NaN padded to capacity `C >= K`; shape `(B, K, C)`.
    - `boundary`, `solver`: static; `rtol`, `atol`: solver tolerances.

    **Returns:** sorted refined times `(B, K, C)` (NaN padded), E `(B, K)`, the
    optimistix result code `(B, K)`, whether the start was kept `(B, K)`, and
    the solver steps taken `(B, K)`.
    """
    ks = jnp.arange(1, start.shape[1] + 1)

    def per_gesture(mean, wbeta, start):
        return jax.vmap(_refine_one, in_axes=(None, None, 0, 0, None, None, None, None))(
            mean, wbeta, start, ks, boundary, solver, rtol, atol
        )

    return jax.vmap(per_gesture)(mean, wbeta, start)
