"""Primitive selection on the sample grid: greedy and the paper's local optimisation.

Both run under jit with `lax` loops and are vmapped over gestures. The number
of primitives `k` is a traced value and the knot arrays have a fixed capacity
(a bucket of 16, 32, ...), so one compiled function serves every k up to it.

- greedy (paper section 6): add the sample with the largest `lambda` (first
  index on ties, never an endpoint or a taken sample), recompute, repeat.
- local (paper section 6.1): after each new primitive, evaluate every move of
  one primitive by one sample to either side (into a free sample) and take the
  move that lowers E most; repeat until no single move lowers E. Candidate
  moves are ordered by primitive time, the earlier-in-time move first and `-1`
  before `+1`; ties go to the first. A move never passes a neighbouring knot,
  so the sorted knot list stays sorted and is updated in place.
"""

import functools

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from . import _jax  # noqa: F401  (float64)
from ._criterion import criterion_values, reconstruct_from_indices
from ._spline import Boundary

# The local search stops after this many accepted moves even if E still falls
# (it never does in practice: E strictly decreases over a finite set of states).
MAX_LOCAL_MOVES = 100_000


def capacity(k: int) -> int:
    """Static knot capacity for k primitives: 16, 32, 64, ... (one compile per bucket)."""
    cap = 16
    while cap < k:
        cap *= 2
    return cap


def _error(mean, wbeta, knots, n_knots, boundary):
    recon = reconstruct_from_indices(mean, knots, n_knots, boundary)
    return criterion_values(mean, recon, wbeta)


def _insert_sorted(knots, n_knots, j):
    """Insert sample index `j` into the first `n_knots` (sorted) entries of `knots`."""
    slot = jnp.arange(knots.shape[0])
    pos = jnp.sum((knots < j) & (slot < n_knots))
    shifted = jnp.concatenate([knots[:1], knots[:-1]])
    return jnp.where(slot < pos, knots, jnp.where(slot == pos, j, shifted))


def _local_search(mean, wbeta, knots, n_knots, order, e_cur, boundary):
    """Best-improvement one-step moves until none lowers E (paper section 6.1)."""
    m = knots.shape[0]
    rank = jnp.arange(m, dtype=jnp.int32)
    # candidate c = 2 r + (0 for -1, 1 for +1) moves the knot at sorted rank r
    cand_rank = jnp.repeat(rank, 2)
    cand_step = jnp.tile(jnp.array([-1, 1], jnp.int32), m)

    def candidate_errors(knots):
        new = knots[cand_rank] + cand_step
        left = knots[jnp.maximum(cand_rank - 1, 0)]
        right = knots[jnp.minimum(cand_rank + 1, m - 1)]
        valid = (cand_rank >= 1) & (cand_rank <= n_knots - 2) & (new != left) & (new != right)
        moved = jax.vmap(lambda r, v: knots.at[r].set(v))(cand_rank, new)
        errs = jax.vmap(lambda kn: _error(mean, wbeta, kn, n_knots, boundary).sum())(moved)
        return jnp.where(valid, errs, jnp.inf), new

    def cond(state):
        _, _, e, improved, moves = state
        return improved & (moves < MAX_LOCAL_MOVES)

    def body(state):
        knots, order, e, _, moves = state
        errs, new = candidate_errors(knots)
        best = jnp.argmin(errs)  # first on ties
        better = errs[best] < e
        old = knots[cand_rank[best]]
        knots = jnp.where(better, knots.at[cand_rank[best]].set(new[best]), knots)
        order = jnp.where(better & (order == old), new[best], order)
        e = jnp.where(better, errs[best], e)
        return knots, order, e, better, moves + better.astype(jnp.int32)

    state = (knots, order, e_cur, jnp.array(True), jnp.array(0, jnp.int32))
    knots, order, e, _, _ = jax.lax.while_loop(cond, body, state)
    return knots, order, e


def _select_one(
    mean: Float[Array, "N D"],
    wbeta: Float[Array, "N D"],
    k: Int[Array, ""],
    cap: int,
    boundary: Boundary,
    local: bool,
):
    """Select `k <= cap` primitives for one gesture.

    Returns the indices in selection order `(cap,)` (-1 past k), the index set
    after each k `(cap, cap)`, and the error curve `(cap + 1,)` (NaN past k).
    """
    n = mean.shape[0]
    dtype = mean.dtype
    knots = jnp.zeros(cap + 2, jnp.int32).at[1].set(n - 1)
    order = jnp.full(cap, -1, jnp.int32)
    per_k = jnp.full((cap, cap), -1, jnp.int32)
    curve = jnp.full(cap + 1, jnp.nan, dtype)
    lam = _error(mean, wbeta, knots, 2, boundary)
    curve = curve.at[0].set(lam.sum())
    sample = jnp.arange(n)

    def body(i, carry):
        knots, order, per_k, curve, lam = carry
        n_knots = i + 2
        taken = jnp.any(
            (sample[:, None] == knots[None, :]) & (jnp.arange(cap + 2) < n_knots)[None, :],
            axis=1,
        )
        j = jnp.argmax(jnp.where(taken, -jnp.inf, lam)).astype(jnp.int32)
        knots = _insert_sorted(knots, n_knots, j)
        order = order.at[i].set(j)
        lam = _error(mean, wbeta, knots, n_knots + 1, boundary)
        e = lam.sum()
        if local:
            knots, order, e = _local_search(mean, wbeta, knots, n_knots + 1, order, e, boundary)
            lam = _error(mean, wbeta, knots, n_knots + 1, boundary)
        per_k = per_k.at[i].set(jnp.where(jnp.arange(cap) <= i, order, -1))
        curve = curve.at[i + 1].set(e)
        return knots, order, per_k, curve, lam

    _, order, per_k, curve, _ = jax.lax.fori_loop(
        0, k, body, (knots, order, per_k, curve, lam)
    )
    return order, per_k, curve


@functools.partial(jax.jit, static_argnames=("cap", "boundary", "local"))
def select_primitives(
    mean: Float[Array, "B N D"],
    wbeta: Float[Array, "B N D"],
    k: Int[Array, ""],
    cap: int,
    boundary: Boundary,
    local: bool,
):
    """Greedy (``local=False``) or greedy + local selection for a batch of gestures.

    **Arguments:**

    - `mean`: mean trajectories, shape `(B, N, D)`.
    - `wbeta`: weighted density `w_i beta_i(t_j)`, shape `(B, N, D)`.
    - `k`: number of primitives (traced), `1 <= k <= min(cap, N - 2)`.
    - `cap`: static capacity (see `capacity`).

    **Returns:** `(order (B, cap), per_k (B, cap, cap), curve (B, cap + 1))`.
    """
    return jax.vmap(_select_one, in_axes=(0, 0, None, None, None, None))(
        mean, wbeta, k, cap, boundary, local
    )
