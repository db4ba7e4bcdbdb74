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

Solvers. The residuals `r_ij = sqrt(w_i beta_i(t_j)) (m_i(t_j) - c_i(t_j))`, with
`E = sum r^2`, suit Levenberg-Marquardt (`optx.least_squares`,
``solver="levenberg-marquardt"``); BFGS (`optx.minimise`, ``solver="bfgs"``, the
default) minimises E directly. `experiments/compare_methods.py` runs both on the same
problems (the simulated eight gestures, density "det", k = 1..10, one start at the
local solution, 2-core CPU, after compilation): BFGS 0.26 s, LM 3.6 s, the same
median E / E_local at k = 10 (0.729), and the same worst case. Earlier runs on other
data had LM ending higher (0.85-0.89 against BFGS 0.83) and hitting its step limit.
BFGS is the default: as good, about ten times faster.

Starts. E has several basins, and the local solution is not always in the
deepest. Every k is solved from `n_starts` starts at once and the best end
kept: start 0 is the local solution; for k <= `SEED_MAX_K` the others are the
best distinct subsets of a coarse-grid exhaustive search (at most
`SEED_SUBSETS` subsets per k: the full grid for k <= 2 at N = 100, every third
sample for k = 3), which finds the global basin; for larger k they are the
local solution jittered by a few samples and random ordered times (fixed seed).

A solve that fails, or whose best end is no better than the local start,
keeps the local start: the result is never worse than the local solution, and
such a k is flagged in `Primitives.kept_start` with the solver's code in
`Primitives.solver_result`.
"""

import itertools
from math import comb
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from . import _jax  # noqa: F401  (float64)
from ._criterion import sample_grid
from ._select import JIT_OPTIONS
from ._spline import Boundary, spline_evaluate, spline_moments

Solver = Literal["levenberg-marquardt", "bfgs"]
SOLVERS = ("levenberg-marquardt", "bfgs")
GAP_FRACTION = 0.25  # minimum gap between knots, in sample spacings
MAX_STEPS = 128
SEED_MAX_K = 3  # seed starts from a coarse exhaustive search up to this k
SEED_SUBSETS = 8192  # most subsets evaluated per k for seeding
JITTER_SAMPLES = 2.0  # standard deviation of the jittered starts, in samples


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


def _refine_one(mean, wbeta, start, k, boundary, solver, rtol, atol, max_steps):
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
                            max_steps=max_steps, throw=False)
    else:
        sol = optx.least_squares(_residuals, optx.LevenbergMarquardt(rtol=rtol, atol=atol), z0,
                                 args, max_steps=max_steps, throw=False)
    e0 = energy(z0, args)
    e1 = energy(sol.value, args)
    # a solve that ran out of steps still moved downhill: keep its end if it is better
    usable = (sol.result == optx.RESULTS.successful) | (
        sol.result == optx.RESULTS.nonlinear_max_steps_reached)
    ok = usable & jnp.isfinite(e1) & (e1 < e0)
    z = jnp.where(ok, sol.value, z0)
    times = logits_to_knots(z, k, gap)[1:-1]
    times = jnp.where(ok, times, start)  # exactly the start when kept
    times = jnp.where(jnp.arange(times.shape[0]) < k, times, jnp.nan)
    return times, jnp.where(ok, e1, e0), sol.result._value, ~ok, sol.stats["num_steps"]


def refine_batch(
    mean: Float[Array, "B N D"],
    wbeta: Float[Array, "B N D"],
    start: Float[Array, "B K C"],
    boundary: Boundary,
    solver: Solver = "levenberg-marquardt",
    rtol: float = 1e-8,
    atol: float = 1e-10,
    max_steps: int = MAX_STEPS,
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
    - `boundary`, `solver`, `max_steps`: static; `rtol`, `atol`: solver tolerances.
      The vmapped solve runs until its slowest problem stops, so `max_steps`
      bounds the time; a solve stopped by it keeps its end when that is better.

    **Returns:** sorted refined times `(B, K, C)` (NaN padded), E `(B, K)`, the
    optimistix result code `(B, K)`, whether the start was kept `(B, K)`, and
    the solver steps taken `(B, K)`.
    """
    ks = jnp.arange(1, start.shape[1] + 1)

    def per_gesture(mean, wbeta, start):
        return jax.vmap(_refine_one, in_axes=(None, None, 0, 0) + (None,) * 5)(
            mean, wbeta, start, ks, boundary, solver, rtol, atol, max_steps
        )

    return jax.vmap(per_gesture)(mean, wbeta, start)


refine_times = jax.jit(refine_batch, static_argnames=("boundary", "solver", "max_steps"),
                       compiler_options=JIT_OPTIONS or None)
"""`refine_batch` compiled (with the selection's `JIT_OPTIONS`); inside another jit (the
per-device blocks of `gesture_prims._parallel`) call `refine_batch`."""


def _coarse_subsets(n: int, k: int) -> np.ndarray:
    """All k-subsets of the finest grid (every `stride`-th interior sample) with at
    most `SEED_SUBSETS` of them, lexicographic, shape `(count, k)`, and the stride."""
    stride = 1
    while comb(len(range(1, n - 1, stride)), k) > SEED_SUBSETS:
        stride += 1
    points = range(1, n - 1, stride)
    subsets = np.fromiter(itertools.chain.from_iterable(itertools.combinations(points, k)),
                          np.int32).reshape(-1, k)
    return subsets, stride


def _distinct_best(errors: np.ndarray, subsets: np.ndarray, count: int, spacing: int):
    """The `count` lowest-error subsets, each differing from every one taken before by
    more than `spacing` samples in some primitive (one seed per basin)."""
    taken: list[np.ndarray] = []
    for i in np.argsort(errors, kind="stable"):
        if all(np.max(np.abs(subsets[i] - t)) > spacing for t in taken):
            taken.append(subsets[i])
            if len(taken) == count:
                break
    while len(taken) < count:
        taken.append(taken[-1])
    return np.stack(taken)


def start_times(
    mean: Float[Array, "B N D"],
    wbeta: Float[Array, "B N D"],
    local_sorted: np.ndarray,
    n_starts: int,
    boundary: Boundary,
    seed: int = 0,
) -> np.ndarray:
    """Start times for every gesture, start and k: shape `(B, S, K, K)`, sorted, NaN padded.

    `local_sorted` `(B, K, K)`: row k - 1 the sorted local solution times with k
    primitives (NaN padded); it is start 0.
    """
    from ._exhaustive import errors_of_subsets  # noqa: PLC0415 (avoid an import cycle)

    b, k_max, _ = local_sorted.shape
    n = mean.shape[1]
    rng = np.random.default_rng(seed)
    starts = np.repeat(local_sorted[:, None], n_starts, axis=1)
    if n_starts == 1:
        return starts
    spacing = 1.0 / (n - 1)
    for k in range(1, k_max + 1):
        if k <= SEED_MAX_K:
            subsets, stride = _coarse_subsets(n, k)
            knots = np.zeros((subsets.shape[0], k + 2), np.int32)
            knots[:, 1:-1] = subsets
            knots[:, -1] = n - 1
            errors = errors_of_subsets(mean, wbeta, knots, k + 2, boundary)
            for g in range(b):
                best = _distinct_best(errors[g], subsets, n_starts - 1, 2 * stride)
                starts[g, 1:, k - 1, :k] = best / (n - 1)
            continue
        base = local_sorted[:, None, k - 1, :k]
        jitter = base + rng.normal(scale=JITTER_SAMPLES * spacing, size=(b, n_starts - 1, k))
        uniform = rng.uniform(0.0, 1.0, size=(b, n_starts - 1, k))
        trial = np.where((np.arange(n_starts - 1) % 2 == 0)[None, :, None], jitter, uniform)
        # sorted in [0, 1], then squeezed so every gap is at least half a sample (> gap)
        half = 0.5 * spacing
        trial = np.sort(np.clip(trial, 0.0, 1.0), axis=-1)
        trial = trial * (1.0 - (k + 1) * half) + half * (1 + np.arange(k))
        starts[:, 1:, k - 1, :k] = trial
    return starts
