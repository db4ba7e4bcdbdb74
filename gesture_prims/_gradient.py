"""Gradient-refined continuous primitive placement (our step beyond the paper).

The paper moves primitives in one-sample steps (section 6.1) and notes that the
result is a local minimum only. Here the k primitive times are continuous and
refined by a second-order least-squares solve, for every k, every start and every
gesture of a batch in one compiled work queue.

Parametrisation. The k interior times split [0, 1] into k + 1 gaps. With
parameters `q_0..q_k` the gaps are

    g_i = h + (1 - (k + 1) h) q_i^2 / sum_j q_j^2,      t_r = g_0 + ... + g_{r-1},

so for any q the times are ordered, at least one sample spacing `h = 1/(N - 1)`
apart and at least `h` from the endpoints (DESIGN.md). Nearest samples of such
times, rounded half up, are distinct interior samples (`nearest_samples`). Two
knots closer than a sample would act as a derivative constraint, which the
discrete methods cannot express; with `h` as the floor the result is a set. A gap
that wants to close reaches the floor at a finite point, `q_i = 0`, where E is
quadratic in `q_i` (a logit parametrisation sends it to minus infinity, and the
solver crawls there until its step cap). Knot values come from `m~(t)` (the natural
spline through the N mean samples), so E is smooth in q. A start at adjacent
samples (a gap of exactly `h`, `q_i = 0`, where E's gradient in `q_i` vanishes) is
widened by `START_FLOOR` of a sample first; the never-worse test below compares
with E at the exact start.

Solvers (`Gradient.solver`). The residuals `r_ij = sqrt(w_i beta_i(t_j)) (m_i(t_j) -
c_i(t_j))`, `E = sum r^2`:

- ``"levenberg-marquardt"`` (default): `_solver.CholeskyLevenbergMarquardt`, the
  exact Jacobian (forward mode) and the k x k normal equations, Nielsen's damping.
  It stops when an accepted step lowers E by at most `rtol E + atol`.
- ``"bfgs"``: `optx.BFGS` on E (the gradient by reverse mode, a backtracking line
  search); `rtol`, `atol` as optimistix's Cauchy test.
- an optimistix solver object (`optx.BFGS(rtol=..., atol=...)`,
  `optx.LevenbergMarquardt(...)`, ...) with its own tolerances: a least-squares
  solver gets the residuals, a minimiser E (`Gradient.minimises`).

`experiments/compare_methods.py` runs both on the same starts (steps, wall time, E).

Work queue. Problems (gesture, start, k) need from 3 to over a hundred steps. A
vmapped `while_loop` would run every problem as long as the slowest; here a fixed
number of slots runs one loop (`solve_queue`): each iteration is one solver step
of every slot, and a slot whose problem has ended writes its result and takes the
next problem (the solver's `init` only builds the state, so a restart costs
nothing). The slowest problem then holds up one slot, not the batch. On a CPU 32
slots are fastest (their Jacobians stay in the core's cache: 256 slots took 1.4x
the time); an accelerator gets `MAX_SLOTS_ACCELERATOR`.

Starts. E has several basins, and the local solution is not always in the
deepest. Every k is solved from `n_starts` starts and the best end kept: start 0
is the local solution; for k <= `SEED_MAX_K` the others are the best distinct
sample subsets of a grid search (`_seed_subsets`): every subset for k <=
`SEED_FULL_K` (at N <= 101), so the discrete optimum (the exhaustive method's) is
a start and the result is at most its E; every few samples above. The reconstruction through a
set of samples is a fixed linear map of the mean's values there (its cardinal
basis), so one basis per set serves every gesture. For larger k the starts are the
local solution jittered by a few samples and random ordered times (`seed`). The
best end of each (gesture, k) is then solved on to `polish_rtol` (the others only
had to be ranked).

A solve that fails, or whose best end is no better than the local start,
keeps the local start: the result is never worse than the local solution, and
such a k is flagged in `Primitives.kept_start` with the solver's code in
`Primitives.solver_result`.
"""

import functools
import itertools
from collections.abc import Callable
from math import comb
from typing import TYPE_CHECKING, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int, PyTree

from . import _jax  # noqa: F401  (float64)
from ._criterion import sample_grid
from ._export import ExportedJit
from ._methods import (  # noqa: F401  (the options live with the other methods'; re-exported)
    BFGS_MIN_ATOL,
    MAX_STEPS,
    POLISH_RTOL,
    SOLVERS,
    Gradient,
    SolverName,
)
from ._spline import Boundary, spline_evaluate, spline_moments

if TYPE_CHECKING:
    import optimistix as optx

# optimistix (and `_solver`, built on it) is imported where a solve is set up, not at
# import: half a second of a warm start that greedy and local selection never need.

GAP_FRACTION = 1.0  # minimum gap between knots (and to the endpoints), in sample spacings
START_FLOOR = 0.01  # a start's gaps are widened to at least (1 + this) sample spacings
SEED_MAX_K = 3  # seed starts from a grid search over sample subsets up to this k
SEED_FULL_K = 2  # up to this k the grid search is over every subset (the discrete optimum)
SEED_FULL_SUBSETS = 5000  # ... when there are at most this many (N <= 101 at k = 2)
SEED_SUBSETS = 2400  # most subsets per k above SEED_FULL_K (every stride-th sample)
SEED_SPACING = 4  # seeds differ by more than this many samples (and 2 strides) somewhere
SEED_CHUNK = 64  # subsets per step of the grid search
JITTER_SAMPLES = 2.0  # standard deviation of the jittered starts, in samples
MAX_SLOTS = 32  # slots of the work queue on a CPU: one per 8 problems, at least 16, at most this
MAX_SLOTS_ACCELERATOR = 1024  # the same on a GPU or TPU (wide vector units, no cache to fit)
MIN_SLOTS = 16
PROBLEMS_PER_SLOT = 8


def min_gap(n_samples: int) -> float:
    """Smallest distance the parametrisation allows between two knots (and to the ends)."""
    return GAP_FRACTION / (n_samples - 1)


def times_to_params(
    times: Float[Array, " C"], k: Int[ArrayLike, ""], gap: float, floor: float = 0.0
) -> Float[Array, " C+1"]:
    """Parameters `q` `(C + 1,)` of sorted times `times[:k]` (the rest ignored; inverse of
    `params_to_knots`, `q` normalised to unit length, zero past k). Gaps narrower than
    `gap + floor` are widened to that first (then the times are those of the widened
    gaps, renormalised to sum to 1)."""
    cap = times.shape[0]
    slot = jnp.arange(cap + 1, dtype=jnp.int32)
    inner = jnp.where(jnp.arange(cap, dtype=jnp.int32) < k, times, 1.0)
    knots = jnp.concatenate([jnp.zeros(1, times.dtype), inner, jnp.ones(1, times.dtype)])
    gaps = jnp.diff(knots)  # (cap + 1,), gap r between knot r and r + 1; zero past k
    free = jnp.where(slot <= k, jnp.maximum(gaps - gap, floor), 0.0)
    return jnp.sqrt(free / jnp.sum(free))


def params_to_knots(
    q: Float[ArrayLike, " Q"], k: Int[ArrayLike, ""], gap: float
) -> Float[Array, " Q+1"]:
    """Knot times `0, t_1, ..., t_k, 1` (then padding) from the parameters `q`: gap `i`
    is `h + (1 - (k + 1) h) q_i^2 / sum_j q_j^2` (j <= k)."""
    q = jnp.asarray(q)
    slot = jnp.arange(q.shape[0], dtype=jnp.int32)
    active = slot <= k
    w = jnp.where(active, q * q, 0.0)
    p = w / (jnp.sum(w) + jnp.finfo(q.dtype).tiny)
    # the free share 1 - (k + 1) h, in float64 as an int count times a float would be,
    # then in the parameters' dtype
    free = (1.0 - jnp.asarray(k + 1, float) * gap).astype(q.dtype)
    gaps = jnp.where(active, gap + free * p, 0.0)
    knots = jnp.concatenate([jnp.zeros(1, q.dtype), jnp.cumsum(gaps)])
    return jnp.where(jnp.arange(knots.shape[0], dtype=jnp.int32) >= k + 1, 1.0, knots)


@functools.partial(jax.jit, static_argnames="n_samples")
def nearest_samples(times: Float[Array, "... K"], n_samples: int) -> Int[Array, "... K"]:
    """The nearest grid sample of each primitive time, half a sample rounded up, -1 for NaN.

    For times at least one sample spacing apart and from the endpoints (every result of
    the gradient method) these are distinct interior samples: `u = t (N - 1)` gives
    `u_{r+1} >= u_r + 1`, so `floor(u_{r+1} + 1/2) >= floor(u_r + 1/2) + 1`. A last pass
    keeps them distinct where rounding of the times breaks that by an ulp."""
    times = jnp.asarray(times)
    valid = ~jnp.isnan(times)
    u = jnp.where(valid, times, 2.0) * (n_samples - 1)
    order = jnp.argsort(u, axis=-1)
    srt = jnp.take_along_axis(u, order, axis=-1)
    idx = jnp.floor(srt + 0.5).astype(jnp.int32)
    rank = jnp.arange(idx.shape[-1], dtype=jnp.int32)
    idx = jax.lax.cummax(idx - rank, axis=idx.ndim - 1) + rank  # strictly increasing
    idx = jnp.clip(idx, 1, n_samples - 2)
    out = jnp.zeros_like(idx)
    out = jnp.put_along_axis(out, order, idx, axis=-1, inplace=False)
    return jnp.where(valid, out, -1)


def _mean_at(
    mean: Float[Array, "N D"], moments: Float[Array, "N D"], x: Float[Array, " M"]
) -> Float[Array, "M D"]:
    """`m~(x)`: the natural spline through the mean samples (moments `moments`) at times
    `x` in [0, 1]; the grid is uniform, so the piece of `x` is `floor(x (N - 1))`."""
    n = mean.shape[0]
    h = 1.0 / (n - 1)
    i = jnp.clip(jnp.floor(x * (n - 1)).astype(jnp.int32), 0, n - 2)
    u = (x - (jnp.asarray(i, float) * h).astype(x.dtype)) / h  # the piece's start, cast
    v = 1.0 - u
    return (
        mean[i] * v[:, None]
        + mean[i + 1] * u[:, None]
        + h
        * h
        / 6.0
        * (moments[i] * (v * v * v - v)[:, None] + moments[i + 1] * (u * u * u - u)[:, None])
    )


def _knot_residuals(x, mean, sqrt_wbeta, mean_moments, k, boundary):
    """`sqrt(w beta) (m - c)` `(N, D)` of the reconstruction through knot times `x`
    `(C + 2,)` (`0, t_1..t_k, 1`, padding) with values `m~(x)`."""
    n = mean.shape[0]
    grid = sample_grid(n, mean.dtype)
    y = _mean_at(mean, mean_moments, x)
    moments = spline_moments(x, y, k + 2, boundary)
    recon = spline_evaluate(x, y, moments, k + 2, grid)
    return sqrt_wbeta * (mean - recon)


def _residuals(z, args, gap, boundary):
    """The residuals `(N, D)` at parameters `z` (`params_to_knots`); `args = (mean,
    sqrt_wbeta, mean_moments, k)` of one problem, `gap` and `boundary` static."""
    mean, sqrt_wbeta, mean_moments, k = args
    return _knot_residuals(params_to_knots(z, k, gap), mean, sqrt_wbeta, mean_moments, k, boundary)


def _times_energy(times, k, mean, sqrt_wbeta, mean_moments, boundary):
    """E at the exact sorted times `times[:k]` `(C,)` (NaN padded)."""
    cap = times.shape[0]
    inner = jnp.where(jnp.arange(cap, dtype=jnp.int32) < k, times, 1.0)
    x = jnp.concatenate([jnp.zeros(1, times.dtype), inner, jnp.ones(1, times.dtype)])
    r = _knot_residuals(x, mean, sqrt_wbeta, mean_moments, k, boundary)
    return jnp.sum(r * r)


def queue_slots(n_problems: int) -> int:
    """Slots of the work queue for `n_problems` (static) on the default backend."""
    most = MAX_SLOTS if jax.default_backend() == "cpu" else MAX_SLOTS_ACCELERATOR
    return max(1, min(n_problems, most, max(MIN_SLOTS, n_problems // PROBLEMS_PER_SLOT)))


def result_code(result: "optx.RESULTS") -> Int[Array, "..."]:
    """The integer code of an optimistix result (`optx.RESULTS` item, an equinox
    enumeration item: a pytree whose one leaf is the code), 0 for success: what a
    `Primitives.solver_result` holds (`solver_message` turns it back into words)."""
    (code,) = jax.tree.leaves(result)
    return jnp.asarray(code)  # a NumPy scalar outside jit


def usable(code: Int[Array, "..."]) -> Bool[Array, "..."]:
    """Whether a solve with optimistix result `code` ended downhill of its start: it
    succeeded, or ran out of steps (still downhill; its end is kept when better)."""
    import optimistix as optx

    return (code == result_code(optx.RESULTS.successful)) | (
        code == result_code(optx.RESULTS.nonlinear_max_steps_reached)
    )


def problem_index(pick: Int[Array, "B M K"], n_starts: int) -> Int[Array, " B*M*K"]:
    """Flat problem indices (gesture, start, k) of `refine_batch`'s queue (row-major over
    `(B, S, K)`) of the starts `pick[b, m, k - 1]` of every gesture b and k."""
    b, _, k_max = pick.shape
    pick = pick.astype(jnp.int32)  # argmin's int64; the indices are int32
    return (
        (
            (jnp.arange(b, dtype=jnp.int32)[:, None, None] * n_starts + pick) * k_max
            + jnp.arange(k_max, dtype=jnp.int32)[None, None, :]
        )
        .reshape(-1)
        .astype(jnp.int32)
    )


def solve_queue(
    solver: "optx.AbstractLeastSquaresSolver | optx.AbstractMinimiser",
    fn: Callable,
    y0: Float[Array, "P n"],
    load: Callable[[Int[Array, " S"]], object],
    max_steps: int | Int[Array, ""],
    slots: int,
) -> tuple[Float[Array, "P n"], Int[Array, " P"], Int[Array, " P"]]:
    """Run an optimistix solver on `P` problems, `slots` at a time (a work queue).

    **Arguments:**

    - `solver`: an optimistix least-squares solver or minimiser whose state is a pytree
      of arrays (`CholeskyLevenbergMarquardt`, `optx.BFGS`).
    - `fn`: `fn(y, args) -> (out, aux)`, as optimistix's solvers call it.
    - `y0`: `(P, n)` the start of each problem.
    - `load`: problem indices `(S,)` -> the `args` of those problems (leading axis S).
    - `max_steps`: the most steps of one problem (may be traced); `slots`: static.

    **Returns:** `(y (P, n), result code (P,), steps (P,))`: each problem's end (the
    solver's `postprocess`), its optimistix result code (`nonlinear_max_steps_reached`
    where `max_steps` stopped it) and the steps it took.
    """
    n_problems = y0.shape[0]
    zeros = jnp.zeros(n_problems, jnp.int32)
    return _queue(
        solver,
        fn,
        load,
        max_steps,
        slots,
        (y0, zeros, zeros),
        jnp.arange(n_problems, dtype=jnp.int32),
        n_problems,
        False,
    )


class _Lane(eqx.Module):
    """The slots of `solve_queue`'s work queue (leading axis `S`, one problem each)."""

    y: Float[Array, "S n"]
    """Each slot's iterate (the solver's parameters)."""
    state: PyTree
    """The solver's state of each slot (leaves with leading axis `S`)."""
    problem: Int[Array, " S"]
    """Each slot's problem (index into the `P` problems)."""
    steps: Int[Array, " S"]
    """Solver steps taken on the slot's problem."""
    active: Bool[Array, " S"]
    """Whether the slot holds a problem still being solved."""


def _queue(
    solver: "optx.AbstractLeastSquaresSolver | optx.AbstractMinimiser",
    fn: Callable,
    load: Callable[[Int[Array, " S"]], PyTree],
    max_steps: int | Int[Array, ""],
    slots: int,
    out: tuple[Float[Array, "P n"], Int[Array, " P"], Int[Array, " P"]],
    order: Int[Array, " P"],
    count: int | Int[Array, ""],
    keep_code: bool | Bool[Array, ""],
) -> tuple[Float[Array, "P n"], Int[Array, " P"], Int[Array, " P"]]:
    """`solve_queue` on the problems `order[:count]` (`order` `(P,)`, `count` and
    `keep_code` may be traced) of `out = (y, code, steps)` `(P, n), (P,), (P,)`: each
    starts at `y[p]`; its end replaces `y[p]`, its code `code[p]` (unless `keep_code`),
    its steps are added to `steps[p]`. The others are left as they are."""
    import optimistix as optx

    n_problems = out[0].shape[0]
    tags = frozenset()
    args0 = load(jnp.zeros(1, jnp.int32))
    f_struct, aux_struct = jax.eval_shape(
        lambda: fn(out[0][0], jax.tree.map(lambda a: a[0], args0))
    )

    def init(y, args):
        return solver.init(fn, y, args, {}, f_struct, aux_struct, tags)

    def step(y, args, state):
        y, state, _ = solver.step(fn, y, args, {}, state, tags)
        done, result = solver.terminate(fn, y, args, {}, state, tags)
        end, _, _ = solver.postprocess(fn, y, None, args, {}, state, tags, result)
        return y, state, done, result_code(result), end

    def where(mask, new, old):
        return jax.tree.map(
            lambda a, b: jnp.where(mask.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), new, old
        )

    entry = jnp.arange(slots, dtype=jnp.int32)
    src = order[jnp.clip(entry, 0, n_problems - 1)]
    y_start = out[0][src]
    lane = _Lane(
        y=y_start,
        state=jax.vmap(init)(y_start, load(src)),
        problem=src,
        steps=jnp.zeros(slots, jnp.int32),
        active=entry < count,
    )
    capped = result_code(optx.RESULTS.nonlinear_max_steps_reached)

    def body(carry):
        lane, (y_out, code_out, steps_out), next_entry = carry
        # the arguments are gathered again every step (cheaper than carrying them)
        y, state, done, code, end = jax.vmap(step)(lane.y, load(lane.problem), lane.state)
        steps = lane.steps + 1
        over = ~done & (steps >= max_steps)
        finish = lane.active & (done | over)
        code = jnp.where(over, capped, code).astype(jnp.int32)
        dest = jnp.where(finish, lane.problem, n_problems)  # out of range: dropped
        code = jnp.where(keep_code, code_out[jnp.clip(dest, 0, n_problems - 1)], code)
        y_out = y_out.at[dest].set(end, mode="drop")
        code_out = code_out.at[dest].set(code, mode="drop")
        steps_out = steps_out.at[dest].add(steps, mode="drop")
        nxt = next_entry + jnp.cumsum(finish, dtype=jnp.int32) - 1
        src = order[jnp.clip(nxt, 0, n_problems - 1)]
        new_y = y_out[src]  # a problem not yet started: its start
        lane = _Lane(
            y=where(finish, new_y, y),
            state=where(finish, jax.vmap(init)(new_y, load(src)), state),
            problem=jnp.where(finish, src, lane.problem),
            steps=jnp.where(finish, 0, steps),
            active=jnp.where(finish, nxt < count, lane.active),
        )
        return lane, (y_out, code_out, steps_out), next_entry + jnp.sum(finish, dtype=jnp.int32)

    _, out, _ = jax.lax.while_loop(
        lambda c: jnp.any(c[0].active), body, (lane, out, jnp.asarray(slots, jnp.int32))
    )
    return out


class _Phase(NamedTuple):
    """One phase of `refine_batch`'s solve: which problems it solves (`pick`: one of
    ``"every"``, ``"survivors"``, ``"best"``), to which tolerance, with which step
    cap, and whether it keeps the codes of the phase before."""

    pick: str
    rtol: float | Float[Array, ""]
    max_steps: int | Int[Array, ""]
    keep_code: bool


def _phases(options: Gradient, n_starts: int) -> list[_Phase]:
    """The phases of `refine_batch` for `options` with `n_starts` starts per k: every
    start to `options.rtol`; with a race (`race_steps > 0` and more starts than
    survivors), first every start for `race_steps` steps and then the survivors for the
    rest; with Levenberg-Marquardt, last the best end of each (gesture, k) to
    `polish_rtol`, keeping the codes of its first solve."""
    race = options.race_steps > 0 and n_starts > options.survivors
    first_cap = options.race_steps if race else options.max_steps
    phases = [_Phase("every", options.rtol, first_cap, False)]
    if race:
        rest = options.max_steps - options.race_steps
        phases.append(_Phase("survivors", options.rtol, rest, False))
    if options.polishes:
        phases.append(_Phase("best", options.polish_rtol, options.max_steps, True))
    return phases


def _padded_order(
    problem: Int[Array, " M"], n_problems: int
) -> tuple[Int[Array, " P"], Int[Array, ""]]:
    """`(order (P,), count)` of a queue over the `M` problems `problem`: the order
    zero-padded to all `P = n_problems` problems."""
    return (
        jnp.zeros(n_problems, jnp.int32).at[: problem.shape[0]].set(problem),
        jnp.asarray(problem.shape[0], jnp.int32),
    )


def _pick_survivors(
    e: Float[Array, "B S K"], code: Int[Array, " P"], survivors: int
) -> Int[Array, " M"]:
    """Successive halving: the flat problem indices `(B * survivors * K,)` of the local
    start (start 0) and the `survivors - 1` lowest-E others of each (gesture, k) that
    had not ended, from E `e` `(B, S, K)` at the ends of the first phase and its codes
    `code` `(B * S * K,)` (a start left out keeps its end, with the code
    nonlinear_max_steps_reached)."""
    import optimistix as optx

    n_starts = e.shape[1]
    running = (code == result_code(optx.RESULTS.nonlinear_max_steps_reached)).reshape(e.shape)
    first = jnp.arange(n_starts, dtype=jnp.int32)[None, :, None] == 0
    key = jnp.where(first, -jnp.inf, jnp.where(running & jnp.isfinite(e), e, jnp.inf))
    return problem_index(jnp.argsort(key, axis=1)[:, :survivors], n_starts)


def _pick_best(e: Float[Array, "B S K"], code: Int[Array, " P"]) -> Int[Array, " M"]:
    """The flat problem index `(B * K,)` of the lowest-E usable end of every
    (gesture, k), from E `e` `(B, S, K)` at the ends and their codes `code`
    `(B * S * K,)`."""
    key = jnp.where(usable(code).reshape(e.shape) & jnp.isfinite(e), e, jnp.inf)
    return problem_index(jnp.argmin(key, axis=1)[:, None], e.shape[1])


def _finish(
    z: Float[Array, " Q"],
    t0: Float[Array, " C"],
    k: Int[Array, ""],
    code: Int[Array, ""],
    args: tuple,
    gap: float,
    boundary: Boundary,
) -> tuple[Float[Array, " C"], Float[Array, ""], Bool[Array, ""]]:
    """One problem's result from its solve's end `z` (parameters `(C + 1,)`), its start
    times `t0` `(C,)` (NaN past `k`) and its code: the times `(C,)` (NaN past k), E, and
    whether the start was kept. `args` is the problem's `(mean, sqrt_wbeta,
    mean_moments, k)`."""
    mean, sqrt_wbeta, mean_moments, _ = args
    e0 = _times_energy(t0, k, mean, sqrt_wbeta, mean_moments, boundary)
    e1 = jnp.sum(_residuals(z, args, gap, boundary) ** 2)
    # a solve that ran out of steps still moved downhill: keep its end if it is better
    ok = usable(code) & jnp.isfinite(e1) & (e1 < e0)
    times = jnp.where(ok, params_to_knots(z, k, gap)[1:-1], t0)
    times = jnp.where(jnp.arange(t0.shape[0], dtype=jnp.int32) < k, times, jnp.nan)
    return times, jnp.where(ok, e1, e0), ~ok


def refine_batch(
    mean: Float[Array, "B N D"],
    wbeta: Float[Array, "B N D"],
    start: Float[Array, "B S K C"],
    boundary: Boundary,
    options: Gradient,
) -> tuple[
    Float[Array, "B S K C"],
    Float[Array, "B S K"],
    Int[Array, "B S K"],
    Bool[Array, "B S K"],
    Int[Array, "B S K"],
]:
    """Refine the start times of every gesture, start and k = 1..K in one work queue.

    **Arguments:**

    - `mean`: mean trajectories, `(B, N, D)`, degrees.
    - `wbeta`: weighted density `w_i beta_i(t_j)`, `(B, N, D)`.
    - `start`: `start[b, s, k - 1]` holds the k sorted start times of start s, NaN
      padded to capacity `C >= K`; shape `(B, S, K, C)`.
    - `boundary`: static; `options`: a `Gradient` (its tolerances and step cap traced).

    **Returns:** sorted refined times `(B, S, K, C)` (NaN padded; exactly the start where
    the solve did not lower E below E at the start), E `(B, S, K)`, the optimistix
    result code `(B, S, K)`, whether the start was kept `(B, S, K)`, and the solver
    steps taken `(B, S, K)` (with the polish, for the best start of each k).

    The solve runs in phases over one compiled work queue (`_queue` in a `fori_loop`,
    so its loop is compiled once however many phases): every start to `options.rtol`;
    with a race, first every start for `race_steps` steps and then the survivors; with
    Levenberg-Marquardt, last the best end of each (gesture, k) to `polish_rtol`.
    """
    b, n_starts, k_max, cap = start.shape
    n = mean.shape[1]
    gap = min_gap(n)
    grid = sample_grid(n, mean.dtype)
    mean_moments = jax.vmap(lambda m: spline_moments(grid, m, n, "natural"))(mean)
    sqrt_wbeta = jnp.sqrt(wbeta)
    n_problems = b * n_starts * k_max
    shape = (b, n_starts, k_max)
    gesture = jnp.arange(n_problems, dtype=jnp.int32) // (n_starts * k_max)
    ks = jnp.arange(n_problems, dtype=jnp.int32) % k_max + 1
    flat_start = start.reshape(n_problems, cap)
    z0 = jax.vmap(lambda t, k: times_to_params(t, k, gap, START_FLOOR * gap))(flat_start, ks)

    def load(index):
        g = gesture[index]
        return (mean[g], sqrt_wbeta[g], mean_moments[g], ks[index])

    def energy(z):  # E of every problem at parameters z (P, C + 1)
        return jax.vmap(lambda zp, p: jnp.sum(_residuals(zp, load(p), gap, boundary) ** 2))(
            z, jnp.arange(n_problems, dtype=jnp.int32)
        )

    def fn(z, args):  # E for a minimiser, the residuals for a least-squares solver
        r = _residuals(z, args, gap, boundary)
        return (jnp.sum(r**2) if options.minimises else r), None

    def every(z, code):
        return jnp.arange(n_problems, dtype=jnp.int32), jnp.asarray(n_problems, jnp.int32)

    def survivors(z, code):
        e = energy(z).reshape(shape)
        return _padded_order(_pick_survivors(e, code, options.survivors), n_problems)

    def best(z, code):
        return _padded_order(_pick_best(energy(z).reshape(shape), code), n_problems)

    picks = {"every": every, "survivors": survivors, "best": best}
    phases = _phases(options, n_starts)
    rtols = jnp.stack([jnp.asarray(p.rtol, mean.dtype) for p in phases])
    caps = jnp.stack([jnp.asarray(p.max_steps, jnp.int32) for p in phases])
    keeps = jnp.asarray([p.keep_code for p in phases])
    slots = queue_slots(n_problems)

    def phase(i, out):
        order, count = jax.lax.switch(i, [picks[p.pick] for p in phases], out[0], out[1])
        solver = options.optimistix_solver(rtol=rtols[i])
        return _queue(solver, fn, load, caps[i], slots, out, order, count, keeps[i])

    zeros = jnp.zeros(n_problems, jnp.int32)
    z, code, steps = jax.lax.fori_loop(0, len(phases), phase, (z0, zeros, zeros))

    def finish(zp, t0, k, c, g):
        args = (mean[g], sqrt_wbeta[g], mean_moments[g], k)
        return _finish(zp, t0, k, c, args, gap, boundary)

    times, e, kept = jax.vmap(finish)(z, flat_start, ks, code, gesture)
    return (
        times.reshape(shape + (cap,)),
        e.reshape(shape),
        code.reshape(shape),
        kept.reshape(shape),
        steps.reshape(shape),
    )


refine_times = ExportedJit(refine_batch, ("boundary",))
"""`refine_batch` compiled; inside another jit (the per-device blocks of
`gesture_prims._parallel`) call `refine_batch`. (The selection's `JIT_OPTIONS` make
this loop slower: its Jacobian products want the fusions they turn off.) Its lowered
programs are kept for later processes (`gesture_prims._export`)."""


@functools.lru_cache(maxsize=32)
def _seed_table(
    n: int, k_top: int, boundary: Boundary
) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int, int]]]:
    """The candidate seeds of every k = 1..`k_top` in one table, so one compiled grid
    search serves every k. Per k: every k-subset of the interior samples for k <=
    `SEED_FULL_K` where there are at most `SEED_FULL_SUBSETS` (so the discrete optimum
    is among them), else of every `stride`-th interior sample with at most
    `SEED_SUBSETS` (`SEED_FULL_SUBSETS` for k <= `SEED_FULL_K`) subsets.

    Returns the knot indices `(C, k_top + 2)` (0 and N - 1 included; a set of fewer
    knots padded with N - 1), the cardinal basis of each knot set on the grid `(C, N,
    k_top + 2)` (the reconstruction is `basis @ m[knots]`: it does not depend on the
    gesture; zero in the padding columns, which so add nothing), and per k its rows
    `(begin, end, stride)`. C is padded to a multiple of `SEED_CHUNK` with the first
    set. Cached per process."""
    width = k_top + 2
    knots, counts, rows, begin = [], [], [], 0
    for k in range(1, k_top + 1):
        stride = 1
        most = SEED_FULL_SUBSETS if k <= SEED_FULL_K else SEED_SUBSETS
        while comb(len(range(1, n - 1, stride)), k) > most:
            stride += 1
        points = range(1, n - 1, stride)
        subsets = np.fromiter(
            itertools.chain.from_iterable(itertools.combinations(points, k)), np.int32
        ).reshape(-1, k)
        knots.append(
            np.concatenate(
                [
                    np.zeros((len(subsets), 1), np.int32),
                    subsets,
                    np.full((len(subsets), width - k - 1), n - 1, np.int32),
                ],
                axis=1,
            )
        )
        counts.append(np.full(len(subsets), k + 2, np.int32))
        rows.append((begin, begin + len(subsets), stride))
        begin += len(subsets)
    fill = -begin % SEED_CHUNK
    knots, counts = np.concatenate(knots), np.concatenate(counts)
    knots = np.concatenate([knots, knots[:1].repeat(fill, 0)])
    counts = np.concatenate([counts, counts[:1].repeat(fill, 0)])
    basis = np.asarray(_cardinal_basis(jnp.asarray(knots), jnp.asarray(counts), n, boundary))
    return knots, basis, rows


@functools.partial(jax.jit, static_argnames=("n", "boundary"))
def _cardinal_basis(
    knots: Int[Array, "C M"], counts: Int[Array, " C"], n: int, boundary: Boundary
) -> Float[Array, "C N M"]:
    """The interpolating spline of each unit vector of values at the grid samples
    `knots[c, :counts[c]]`, on the grid: `(C, N, M)`, zero in columns past the count."""
    grid = sample_grid(n, jnp.float64)
    m = knots.shape[1]

    def one(kn, count):
        x, eye = grid[kn], jnp.eye(m, dtype=grid.dtype)  # knots past the count: ignored
        basis = spline_evaluate(x, eye, spline_moments(x, eye, count, boundary), count, grid)
        return jnp.where(jnp.arange(m, dtype=jnp.int32) < count, basis, 0.0)

    return jax.vmap(one)(knots, counts)


@jax.jit
def _grid_subset_energies(
    mean: Float[Array, "B N D"],
    wbeta: Float[Array, "B N D"],
    knots: Int[Array, "C M"],
    basis: Float[Array, "C N M"],
) -> Float[Array, "B C"]:
    """E of every gesture for every knot set of grid samples `knots` with its cardinal
    `basis` (`_seed_subsets`), `SEED_CHUNK` sets at a time (C a multiple of it)."""
    b, n, d = mean.shape
    c, m = knots.shape

    def chunk(args):
        kn, bs = args  # (SEED_CHUNK, M), (SEED_CHUNK, N, M)
        recon = jnp.einsum("cnm,bcmd->bcnd", bs, mean[:, kn])
        return jnp.sum(wbeta[:, None] * (mean[:, None] - recon) ** 2, axis=(2, 3))

    out = jax.lax.map(
        chunk, (knots.reshape(-1, SEED_CHUNK, m), basis.reshape(-1, SEED_CHUNK, n, m))
    )
    return jnp.moveaxis(out, 0, 1).reshape(b, c)


def _distinct_best(errors: np.ndarray, subsets: np.ndarray, count: int, spacing: int) -> np.ndarray:
    """For each gesture the `count` lowest-error subsets, each differing from every one
    taken before by more than `spacing` samples in some primitive (one seed per basin;
    the last repeated where fewer are that distinct). `errors` `(B, C)`, `subsets`
    `(C, k)`; returns `(B, count, k)`."""
    errors = np.array(errors, float)
    taken = []
    for _ in range(count):
        best = np.argmin(errors, axis=1)
        exhausted = ~np.isfinite(errors[np.arange(len(best)), best])
        chosen = subsets[best]
        if taken:
            chosen = np.where(exhausted[:, None], taken[-1], chosen)
        taken.append(chosen)
        near = np.max(np.abs(subsets[None] - chosen[:, None]), axis=-1) <= spacing
        errors[near] = np.inf
    return np.stack(taken, axis=1)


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
    b, k_max, _ = local_sorted.shape
    n = mean.shape[1]
    starts = np.repeat(local_sorted[:, None], n_starts, axis=1)
    if n_starts == 1:
        return starts
    spacing = 1.0 / (n - 1)
    k_top = min(k_max, SEED_MAX_K)
    knots, basis, rows = _seed_table(n, k_top, boundary)
    errors = np.asarray(
        _grid_subset_energies(
            jnp.asarray(mean), jnp.asarray(wbeta), jnp.asarray(knots), jnp.asarray(basis)
        )
    )
    for k in range(1, k_max + 1):
        if k <= k_top:
            begin, end, stride = rows[k - 1]
            best = _distinct_best(
                errors[:, begin:end],
                knots[begin:end, 1 : k + 1],
                n_starts - 1,
                max(2 * stride, SEED_SPACING),
            )
            starts[:, 1:, k - 1, :k] = best / (n - 1)
            continue
        # the same random draws for every gesture (per seed and k): a gesture's starts,
        # and so its result, do not depend on the batch it is in
        rng = np.random.default_rng([seed, k])
        base = local_sorted[:, None, k - 1, :k]
        jitter = base + rng.normal(scale=JITTER_SAMPLES * spacing, size=(1, n_starts - 1, k))
        uniform = np.broadcast_to(
            rng.uniform(0.0, 1.0, size=(1, n_starts - 1, k)), (b, n_starts - 1, k)
        )
        trial = np.where((np.arange(n_starts - 1) % 2 == 0)[None, :, None], jitter, uniform)
        # sorted in [0, 1], then squeezed so every gap (and the distance to each end) is
        # at least one sample spacing, the floor of the parametrisation
        wide = min((1.0 + START_FLOOR) * spacing, 1.0 / (k + 1))
        trial = np.sort(np.clip(trial, 0.0, 1.0), axis=-1)
        trial = trial * (1.0 - (k + 1) * wide) + wide * (1 + np.arange(k))
        starts[:, 1:, k - 1, :k] = trial
    return starts
