"""Primitive selection on the sample grid: greedy and the paper's local optimisation.

Both run under jit with `lax` loops and are vmapped over gestures. The number
of primitives `k` is a traced value and the knot arrays have a fixed capacity
(a bucket of 10, 20, 40, ...), so one compiled function serves every k up to it.

- greedy (paper section 6): add the sample with the largest `lambda` (first
  index on ties, never an endpoint or a taken sample), recompute, repeat.
- local (paper section 6.1): after each new primitive, evaluate every move of
  one primitive by one sample to either side (into a free sample) and take the
  move that lowers E most; repeat until no single move lowers E by more than
  rounding (`local_tolerance`: 1e-10 of E, and the size of E of a residual of
  a few ulps of the mean). Candidate
  moves are ordered by primitive time, the earlier-in-time move first and `-1`
  before `+1`; ties go to the first. A move never passes a neighbouring knot,
  so the sorted knot list stays sorted and is updated in place.

How the local search is fast (the numbers are in `experiments/benchmarks/`):

- *One batched step per iteration, all candidates at once.* Every candidate
  move changes one knot, so its spline differs from the current one by a
  rank-3 change of the tridiagonal moment system (rows `r - 1 .. r + 1`). With
  the inverse of the current system (one solve per iteration) every
  candidate's moments follow from a 3 x 3 solve (Woodbury), not a new spline.
- *No re-evaluation on the N-sample grid.* A candidate changes the
  reconstruction on a piece between unchanged knots by `dM_i a(u) + dM_{i+1}
  b(u)` (the moment-form basis), so its change of E there is a quadratic in the
  two moment changes, with coefficients (weighted sums of basis products and of
  basis times residual over the piece) computed once per iteration for all
  candidates; the two pieces next to the moved knot use the same sums in a
  four-function basis. E of a candidate is then `E + dE`, accurate to a few
  1e-14 relative, against E of the current knots evaluated on the grid. The
  error curve holds grid-evaluated E only.
- *A work queue instead of lock-step.* Gestures need very different numbers of
  moves. Instead of `fori(k) { while(moves) }` vmapped over gestures, which
  runs every k as long as its slowest gesture, a fixed number of slots runs
  one `while_loop`: each iteration is one step of every slot (a move, or the
  end of a k and the next greedy pick); a slot whose gesture is done writes its
  result and takes the next gesture.
- *Capacity in two stages.* A step's candidate and piece arrays have the static
  capacity, so small k pay for the largest: k up to half the capacity runs in a
  queue of half the capacity, then the gestures resume in the full one.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ._criterion import criterion_values, sample_grid
from ._export import ExportedJit
from ._jax import JIT_OPTIONS  # (and float64)
from ._spline import (
    Boundary,
    SystemInputs,
    end_moments,
    moments_from_solution,
    pad_knots,
    piece_polynomials,
    system_inputs,
    system_rows,
    tridiagonal_solve,
)

# The local search stops after this many accepted moves even if E still falls
# (it never does in practice: E strictly decreases over a finite set of states).
MAX_LOCAL_MOVES = 100_000
# A move must lower E by this fraction of E (and more than rounding: `local_tolerance`).
LOCAL_RTOL = 1e-10
# Slots of the local search's work queue: about one per 8 gestures, at least 16 and at
# most 256 (measured on 2 CPU cores at B = 64, 256, 4096: fewer slots leave less
# idle at the end, more amortise each step's fixed cost).
MIN_SLOTS = 16
MAX_SLOTS = 256
GESTURES_PER_SLOT = 8
# The moment systems of the selection loops are solved by the elimination as scans
# (`lax.scan`'s `unroll`). Unrolled, the selection compiled in 20 s against 15.5 s and
# ran no faster (local search, B = 256, N = 100, K = 10, 2 CPU cores: 1.10-1.18 s
# against 1.16-1.19 s), so the scans stay.
UNROLL = 1


def local_tolerance(
    e: Float[Array, "..."], scale: Float[Array, "..."], rtol: float | Float[Array, ""] = LOCAL_RTOL
) -> Float[Array, "..."]:
    """How much a move of the local search must lower E to be taken (DESIGN.md: "by more
    than rounding"): `rtol * E + 256 eps^2 * S`, with `S = sum_ij w_i beta_ij m_ij^2`
    (the E of a zero reconstruction: the size of the numbers whose differences E sums
    the squares of) and `rtol` (`Local.tolerance`, default `LOCAL_RTOL` = 1e-10; in
    float32 at least `4 eps`).

    A residual is rounding when it is a few ulps of the mean, so E is rounding below
    about `eps^2 S`: a mean that the spline through few knots reproduces exactly (a
    straight line) has E of that size, where a test relative to E alone takes moves on
    noise. Above it a move must gain `rtol` of E, far below any difference the error
    curve shows (and, in float32, about the precision of the candidates' E)."""
    eps = float(jnp.finfo(e.dtype).eps)
    if e.dtype != jnp.float64:
        rtol = jnp.maximum(jnp.asarray(rtol, e.dtype), 4 * eps)
    return rtol * e + 256 * eps * eps * scale


def capacity(k: int) -> int:
    """Static knot capacity for k primitives: 10, 20, 40, ... (one compile per bucket).

    The paper places up to 10 primitives; a capacity above k costs work in every step
    of the local search (candidates x pieces), so the first bucket is exactly 10."""
    cap = 10
    while cap < k:
        cap *= 2
    return cap


def queue_slots(n_gestures: int) -> int:
    """Slots of the local search's work queue for a batch of `n_gestures` (static)."""
    return max(1, min(n_gestures, MAX_SLOTS, max(MIN_SLOTS, n_gestures // GESTURES_PER_SLOT)))


# --- typed state ------------------------------------------------------------------------------


class GridSpline(NamedTuple):
    """The reconstruction `c(t)` through the grid samples of the current knots and its
    criterion on the grid, with the pieces of its computation that a step of the local
    search reuses. `M` knot slots (the first `n_knots` active, the rest padding past
    the last, see `pad_knots`), `N` grid samples, `D` angles; times on the grid
    `t_j = j / (N - 1)`, values in degrees."""

    x: Float[Array, " M"]
    """Padded knot times."""
    y: Float[Array, "M D"]
    """Knot values: the mean at the knots."""
    inputs: SystemInputs
    """Spacings `h` and slopes of the knots (the moment system's inputs)."""
    lower: Float[Array, " M"]
    """Sub-diagonal of the moment system (`system_rows`)."""
    diag: Float[Array, " M"]
    """Diagonal of the moment system."""
    upper: Float[Array, " M"]
    """Super-diagonal of the moment system."""
    z: Float[Array, "M D"]
    """Solution of the moment system (the moments before the not-a-knot ends)."""
    mom: Float[Array, "M D"]
    """The moments `M_i = c''(x_i)` (degrees per unit time squared)."""
    piece: Int[Array, " N"]
    """The piece `i` (between knots `i` and `i + 1`) of every grid sample."""
    dx: Float[Array, " N"]
    """Offset `t_j - x_i` of every grid sample into its piece."""
    lam: Float[Array, " N"]
    """The criterion `lambda(t_j) = sum_i w_i beta_i (m_i - c_i)^2` (paper eq. 3)."""


class PieceSums(NamedTuple):
    """Per-piece sums over the grid samples of a piece, with `u` in `[0, 1]` across the
    piece and the moment-form basis `(v, u, a, b) = (1 - u, u, v^3 - v, u^3 - u)`
    (`c = y_i v + y_{i+1} u + h_i^2 / 6 (M_i a + M_{i+1} b)`): the ten products of two
    basis functions weighted by `w beta` (field `fg`: `sum w beta f g`), then the four
    functions weighted by `w beta m` (field `mf`: `sum w beta m f`, degrees).

    Each field is `(*B, M - 1, D)` (pieces, angles; `B` any leading axes). They depend
    on a piece's end knots only, not on the spline, so the local search carries them
    from step to step and recomputes only the two pieces a step changes. Padding
    pieces hold zeros. The loop state holds them stacked in field order, one array
    `(14, M - 1, D)` (the loop then moves one array, not fourteen: a smaller program);
    `PieceSums(*table)` names them."""

    vv: Float[Array, "*B P D"]
    vu: Float[Array, "*B P D"]
    va: Float[Array, "*B P D"]
    vb: Float[Array, "*B P D"]
    uu: Float[Array, "*B P D"]
    ua: Float[Array, "*B P D"]
    ub: Float[Array, "*B P D"]
    aa: Float[Array, "*B P D"]
    ab: Float[Array, "*B P D"]
    bb: Float[Array, "*B P D"]
    mv: Float[Array, "*B P D"]
    mu: Float[Array, "*B P D"]
    ma: Float[Array, "*B P D"]
    mb: Float[Array, "*B P D"]


class ResidualSums(NamedTuple):
    """Per piece, the weighted residual times each basis function of `PieceSums`:
    `sum w beta (m - c) f` over the piece's grid samples, for `f = v, u, a, b`; each
    `(M - 1, D)` (degrees)."""

    v: Float[Array, "P D"]
    u: Float[Array, "P D"]
    a: Float[Array, "P D"]
    b: Float[Array, "P D"]


class Moves(NamedTuple):
    """The candidate moves of one step of the local search (paper section 6.1: move a
    primitive by one sample to either side). Candidate `c` moves the knot of sorted rank
    `c // 2 + 1` (a primitive: rank 1 .. cap) by `-1` if `c` is even, else `+1`; there
    are `C = 2 cap` of them, ordered by primitive time, `-1` before `+1`."""

    rank: Int[Array, " C"]
    """Sorted rank `r` of the knot that moves."""
    step: Int[Array, " C"]
    """`-1` or `+1` (samples)."""
    p: Int[Array, " C"]
    """The knot's sample index now."""
    q: Int[Array, " C"]
    """Its sample index after the move (clipped to the grid)."""
    valid: Bool[Array, " C"]
    """Whether the move is allowed: an active primitive into a free sample (a move never
    passes a neighbouring knot)."""
    t_knot: tuple[Float[Array, " C"], Float[Array, " C"], Float[Array, " C"]]
    """The times of the knot and its two neighbours, `x_{r-1}, x_r, x_{r+1}`."""
    m_knot: tuple[Float[Array, "C D"], Float[Array, "C D"], Float[Array, "C D"]]
    """Their values (the mean there, degrees)."""
    t_new: Float[Array, " C"]
    """The knot's time after the move, `t_q`."""
    m_new: Float[Array, " C D"]
    """The mean at `t_q` (degrees)."""
    h_left: Float[Array, " C"]
    """The new spacing `t_q - x_{r-1}`."""
    h_right: Float[Array, " C"]
    """The new spacing `x_{r+1} - t_q`."""


class Evaluation(NamedTuple):
    """E of the current knots of one slot and of each of its candidate moves."""

    lam: Float[Array, " N"]
    """The criterion of the current knots on the grid."""
    e: Float[Array, ""]
    """Its sum E (grid-evaluated)."""
    errs: Float[Array, " C"]
    """E after each candidate move (`Moves`), inf where the move is not allowed."""
    new: Int[Array, " C"]
    """The moved knot's new sample index of each candidate."""
    sums: Float[Array, "14 P D"]
    """The `PieceSums` of the current pieces, stacked (the dirty ones recomputed)."""


class SearchState(NamedTuple):
    """The state of the search of one gesture (leading axes `*B`) that a work queue hands
    on between its stages (`_queue`, `_widen`). `M = cap + 2` knot slots, capacity
    `cap` primitives."""

    knots: Int[Array, "*B M"]
    """Sorted sample indices of the knots, the first `n_knots` active (0 and N - 1
    included)."""
    n_knots: Int[Array, "*B"]
    """Active knots: the primitives placed so far plus the two endpoints."""
    order: Int[Array, "*B cap"]
    """The primitives' sample indices in selection order (-1 past the last)."""
    per_k: Int[Array, "*B cap cap"]
    """Row `k - 1`: the index set of the search with k primitives (-1 past k)."""
    curve: Float[Array, "*B cap+1"]
    """E with 0..k primitives (the error curve; NaN where not reached)."""
    sums: Float[Array, "*B 14 P D"]
    """The `PieceSums` of the current pieces `(P = M - 1)`, stacked in field order."""


class Lane(NamedTuple):
    """The slots of the work queue (leading axis `S`, one gesture each)."""

    search: SearchState
    """The search of each slot's gesture."""
    dirty: Int[Array, "S 2"]
    """The two pieces whose `sums` the next step recomputes (-1: none)."""
    resume: Bool[Array, " S"]
    """The gesture has finished its k in an earlier stage: the next step records it and
    picks the next primitive without a move."""
    moves: Int[Array, " S"]
    """Moves taken at the current k."""
    gesture: Int[Array, " S"]
    """Each slot's gesture (index into the batch)."""
    active: Bool[Array, " S"]
    """Whether the slot holds a gesture still being searched."""
    mean: Float[Array, "S N D"]
    """The mean trajectory `m` of each slot's gesture (degrees)."""
    wbeta: Float[Array, "S N D"]
    """Its weighted density `w_i beta_i(t_j)`."""


# --- greedy selection (paper section 6) -------------------------------------------------------


def _insert_sorted(
    knots: Int[Array, " M"], n_knots: Int[Array, ""], j: Int[Array, ""]
) -> Int[Array, " M"]:
    """Insert sample index `j` into the first `n_knots` (sorted) entries of `knots`."""
    slot = jnp.arange(knots.shape[0], dtype=jnp.int32)
    pos = jnp.sum((knots < j) & (slot < n_knots), dtype=jnp.int32)
    shifted = jnp.concatenate([knots[:1], knots[:-1]])
    return jnp.where(slot < pos, knots, jnp.where(slot == pos, j, shifted))


def _greedy_pick(
    lam: Float[Array, " N"], knots: Int[Array, " M"], n_knots: Int[Array, ""]
) -> Int[Array, ""]:
    """The greedy pick: the free sample with the largest `lambda` (first on ties; the
    endpoints and the first `n_knots` of `knots` are taken), int32."""
    active = (jnp.arange(knots.shape[0], dtype=jnp.int32) < n_knots).astype(jnp.int32)
    taken = jnp.zeros(lam.shape[0], jnp.int32).at[knots].add(active) > 0
    return jnp.argmax(jnp.where(taken, -jnp.inf, lam)).astype(jnp.int32)


def _spline_on_grid(
    mean: Float[Array, "N D"],
    wbeta: Float[Array, "N D"],
    knots: Int[Array, " M"],
    n_knots: Int[Array, ""] | int,
    boundary: Boundary,
) -> GridSpline:
    """The reconstruction through the grid samples `knots` (first `n_knots` active) and
    its criterion on the grid (`GridSpline`).

    The spline of `reconstruct_from_indices` (to rounding); the piece of a grid
    sample is counted from the integer knots, one compare per knot, and the piece
    polynomials are gathered in one step."""
    n_samples = mean.shape[0]
    m = knots.shape[0]
    n = n_knots
    grid = sample_grid(n_samples, mean.dtype)
    x, y = pad_knots(grid[knots], mean[knots], n)
    inp = system_inputs(x, y, n)
    lower, diag, upper, rhs = system_rows(
        jnp.arange(m, dtype=jnp.int32),
        inp.h_prev,
        inp.h_next,
        inp.s_prev,
        inp.s_next,
        n,
        inp.ends,
        boundary,
    )
    z = tridiagonal_solve(lower, diag, upper, rhs, unroll=UNROLL)
    mom = moments_from_solution(z, x, n, boundary)
    slot = jnp.arange(m, dtype=jnp.int32)
    inner = (slot >= 1) & (slot <= n - 2)
    sample = jnp.arange(n_samples, dtype=jnp.int32)
    # knots major, samples minor: the count over knots vectorises over samples
    piece = jnp.sum(
        (knots[:, None] <= sample[None, :]) & inner[:, None], axis=0, dtype=jnp.int32
    )  # (N,)
    dx = grid - x[piece]
    dxc = dx[:, None]
    coef = jnp.stack(piece_polynomials(x, y, mom), axis=1)[piece]  # (N, 4, D): one gather
    recon = coef[:, 0] + dxc * (coef[:, 1] + dxc * (coef[:, 2] + dxc * coef[:, 3]))
    lam = criterion_values(mean, recon, wbeta)
    return GridSpline(x, y, inp, lower, diag, upper, z, mom, piece, dx, lam)


def _select_one(
    mean: Float[Array, "N D"],
    wbeta: Float[Array, "N D"],
    k: Int[Array, ""],
    cap: int,
    boundary: Boundary,
) -> tuple[Int[Array, " cap"], Int[Array, "cap cap"], Float[Array, " cap+1"]]:
    """Greedy selection of `k <= cap` primitives for one gesture.

    Returns the indices in selection order `(cap,)` (-1 past k), the index set
    after each k `(cap, cap)`, and the error curve `(cap + 1,)` (NaN past k).
    """
    dtype = mean.dtype
    n = mean.shape[0]
    knots = jnp.zeros(cap + 2, jnp.int32).at[1].set(n - 1)
    order = jnp.full(cap, -1, jnp.int32)
    per_k = jnp.full((cap, cap), -1, jnp.int32)
    curve = jnp.full(cap + 1, jnp.nan, dtype)
    lam = _spline_on_grid(mean, wbeta, knots, 2, boundary).lam
    curve = curve.at[0].set(lam.sum())

    def body(i, carry):
        knots, order, per_k, curve, lam = carry
        n_knots = i + 2
        j = _greedy_pick(lam, knots, n_knots)
        knots = _insert_sorted(knots, n_knots, j)
        order = order.at[i].set(j)
        lam = _spline_on_grid(mean, wbeta, knots, n_knots + 1, boundary).lam
        per_k = per_k.at[i].set(jnp.where(jnp.arange(cap, dtype=jnp.int32) <= i, order, -1))
        curve = curve.at[i + 1].set(lam.sum())
        return knots, order, per_k, curve, lam

    _, order, per_k, curve, _ = jax.lax.fori_loop(0, k, body, (knots, order, per_k, curve, lam))
    return order, per_k, curve


# --- local search (paper section 6.1): the named steps of one evaluation ----------------------


def _unrolled_sum(x: Float[Array, "... L"]) -> Float[Array, "..."]:
    """Sum over the last (short, static) axis as a chain of adds: XLA fuses it with the
    elementwise work that produces `x` (a reduce op would be a separate kernel, and
    `x` written to memory first)."""
    total = x[..., 0]
    for i in range(1, x.shape[-1]):
        total = total + x[..., i]
    return total


def _inv3(a: Float[Array, "3 3"]) -> Float[Array, "3 3"]:
    """Inverse of a 3 x 3 matrix by its adjugate (elementwise, vectorises)."""
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    c10 = a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]
    c11 = a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]
    c12 = a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]
    c20 = a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]
    c21 = a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]
    c22 = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    adj = jnp.stack(
        [jnp.stack([c00, c10, c20]), jnp.stack([c01, c11, c21]), jnp.stack([c02, c12, c22])]
    )
    return adj / det


def _refresh_sums(
    mean: Float[Array, "N D"],
    wbeta: Float[Array, "N D"],
    spline: GridSpline,
    sums: Float[Array, "14 P D"],
    dirty: Int[Array, " 2"],
) -> Float[Array, "14 P D"]:
    """`sums` (`PieceSums` stacked) with the pieces `dirty` `(2,)` (distinct; -1: none)
    summed afresh over their grid samples (the pieces a move or a new knot changed)."""
    dtype = mean.dtype
    u = spline.dx / spline.inputs.h[spline.piece]
    v = 1.0 - u
    a = v * v * v - v
    b = u * u * u - u
    prods = jnp.stack([v * v, v * u, v * a, v * b, u * u, u * a, u * b, a * a, a * b, b * b], 0)
    funcs = jnp.stack([v, u, a, b], 0)
    sel = (spline.piece[None, :] == dirty[:, None].astype(spline.piece.dtype)).astype(
        dtype
    )  # (2, N)
    wm = wbeta * mean
    fresh = jnp.concatenate(
        [
            jnp.einsum("fn,in,nd->fid", prods, sel, wbeta),
            jnp.einsum("fn,in,nd->fid", funcs, sel, wm),
        ],
        axis=0,
    )  # (14, 2, D), in the order of PieceSums' fields
    pid = jnp.arange(sums.shape[1], dtype=jnp.int32)[None, :, None]
    return jnp.where(pid == dirty[0], fresh[:, :1], jnp.where(pid == dirty[1], fresh[:, 1:], sums))


def _residual_sums(spline: GridSpline, sums: Float[Array, "14 P D"]) -> ResidualSums:
    """`sum w beta (m - c) f` over each piece for the basis functions `f = v, u, a, b`:
    `sum w beta m f` less the Gram sums times the moment form of `c` on piece `i`,
    `y_i v + y_{i+1} u + h_i^2/6 (M_i a + M_{i+1} b)`."""
    s = PieceSums(*sums)
    y, h, mom = spline.y, spline.inputs.h, spline.mom
    hh = (h * h / 6.0)[:, None]
    yl, yr, ml, mr = y[:-1], y[1:], hh * mom[:-1], hh * mom[1:]
    return ResidualSums(
        v=s.mv - (yl * s.vv + yr * s.vu + ml * s.va + mr * s.vb),
        u=s.mu - (yl * s.vu + yr * s.uu + ml * s.ua + mr * s.ub),
        a=s.ma - (yl * s.va + yr * s.ua + ml * s.aa + mr * s.ab),
        b=s.mb - (yl * s.vb + yr * s.ub + ml * s.ab + mr * s.bb),
    )


def _candidate_moves(
    mean: Float[Array, "N D"],
    knots: Int[Array, " M"],
    n_knots: Int[Array, ""],
    spline: GridSpline,
) -> Moves:
    """Every move of one primitive by one sample to either side (`Moves`), with the
    moved knot's new time, mean value and the two new spacings next to it."""
    n_samples = mean.shape[0]
    cap = knots.shape[0] - 2
    grid = sample_grid(n_samples, mean.dtype)
    rank = jnp.repeat(jnp.arange(1, cap + 1, dtype=jnp.int32), 2)
    step = jnp.tile(jnp.array([-1, 1], jnp.int32), cap)
    p = knots[rank]
    q = jnp.clip(p + step, 0, n_samples - 1)
    valid = (rank <= n_knots - 2) & (p + step != knots[rank - 1]) & (p + step != knots[rank + 1])
    tq = grid[q]
    x, y = spline.x, spline.y
    ta, tp, tb = x[rank - 1], x[rank], x[rank + 1]
    knot_t, knot_m = (ta, tp, tb), (y[rank - 1], y[rank], y[rank + 1])
    return Moves(rank, step, p, q, valid, knot_t, knot_m, tq, mean[q], tq - ta, tb - tq)


def _moment_changes(
    spline: GridSpline, moves: Moves, n_knots: Int[Array, ""], boundary: Boundary
) -> Float[Array, "M D C"]:
    """The change of the moments `dM` of every candidate move, knots x angles x
    candidates (candidates minor: the sums over pieces and angles then vectorise over
    candidates).

    A move changes the spacings `h_{r-1}`, `h_r` and so rows `r - 1 .. r + 1` of the
    tridiagonal moment system `T z = rhs`: `T' = T + U W` with `U` the unit columns of
    those rows, and by Woodbury `z' = z + T^-1 U (I + W T^-1 U)^-1 (rhs' - T z)` on
    those rows, a 3 x 3 solve per candidate with the inverse of the current `T`."""
    inp = spline.inputs
    x, h, z, mom = spline.x, inp.h, spline.z, spline.mom
    m = x.shape[0]
    dtype = x.dtype
    n = n_knots
    rank, k1, k2 = moves.rank, moves.h_left, moves.h_right
    ma, _, mb = moves.m_knot
    mq = moves.m_new
    sl1, sl2 = (mq - ma) / k1[:, None], (mb - mq) / k2[:, None]
    rows = rank[:, None] - 1 + jnp.arange(3, dtype=jnp.int32)[None, :]  # (C, 3)
    hp3 = jnp.stack([inp.h_prev[rank - 1], k1, k2], axis=1)
    hn3 = jnp.stack([k1, k2, inp.h_next[rank + 1]], axis=1)
    sp3 = jnp.stack([inp.s_prev[rank - 1], sl1, sl2], axis=1)
    sn3 = jnp.stack([sl1, sl2, inp.s_next[rank + 1]], axis=1)

    def spacing(j):  # h_j of each candidate, (C,)
        return jnp.where(j == rank - 1, k1, jnp.where(j == rank, k2, h[jnp.clip(j, 0, m - 2)]))

    def spacing_prev(i):
        return jnp.where(i >= 1, spacing(i - 1), 1.0)

    def spacing_next(i):
        return jnp.where(i <= m - 2, spacing(i), 1.0)

    i_end = jnp.maximum(n - 2, 0)
    ends = (spacing(0), spacing(1), spacing_prev(i_end), spacing_next(i_end))
    ends = (ends[0][:, None], ends[1][:, None], ends[2][:, None], ends[3][:, None])
    lc, dc, uc, rc = system_rows(rows, hp3, hn3, sp3, sn3, n, ends, boundary)  # (C, 3)

    # T' = T + U W with W the changed rows r-1..r+1 (Woodbury)
    tinv = tridiagonal_solve(
        spline.lower, spline.diag, spline.upper, jnp.eye(m, dtype=dtype), unroll=UNROLL
    )
    near = jnp.clip(
        rank[:, None] - 2 + jnp.arange(5, dtype=jnp.int32)[None, :], 0, m - 1
    )  # rows r-2..r+2
    tblock = tinv[near[:, :, None], rows[:, None, :]]  # (C, 5, 3)
    dl = lc - spline.lower[rows]
    dd = dc - spline.diag[rows]
    du = uc - spline.upper[rows]  # (C, 3)
    wy = (
        dl[:, :, None] * tblock[:, 0:3]
        + dd[:, :, None] * tblock[:, 1:4]
        + du[:, :, None] * tblock[:, 2:5]
    )
    zn = z[near]  # (C, 5, D)
    z3 = rc - (
        lc[:, :, None] * zn[:, 0:3] + dc[:, :, None] * zn[:, 1:4] + uc[:, :, None] * zn[:, 2:5]
    )
    inv = jax.vmap(_inv3)(jnp.eye(3, dtype=dtype) + wy)  # (C, 3, 3)
    w3 = (
        inv[:, :, 0, None] * z3[:, None, 0]
        + inv[:, :, 1, None] * z3[:, None, 1]
        + inv[:, :, 2, None] * z3[:, None, 2]
    )  # (C, 3, D)
    dm = sum(  # (M, D, C)
        (tinv[:, rows[:, j]][:, None, :] * w3[:, j].T[None] for j in range(3)),
        jnp.zeros((), dtype),
    )
    if boundary == "not-a-knot":
        i = jnp.maximum(n - 2, 1)

        def zr(r):  # the candidates' solution rows r, (C, D)
            return z[r] + dm[r].T

        h0, h1 = spacing(0)[:, None], spacing(1)[:, None]
        ha, hb = spacing_prev(i)[:, None], spacing_next(i)[:, None]
        m0, m_last = end_moments(zr(1), zr(2), zr(i), zr(i - 1), h0, h1, ha, hb, n)
        dm = dm.at[0].set((m0 - mom[0]).T)
        slot = jnp.arange(m, dtype=jnp.int32)
        dm = jnp.where((slot == n - 1)[:, None, None], (m_last - mom[n - 1]).T[None], dm)
    return dm


def _far_change(
    spline: GridSpline,
    sums: Float[Array, "14 P D"],
    res: ResidualSums,
    dm: Float[Array, "M D C"],
    d_knot: tuple[Float[Array, "C D"], Float[Array, "C D"], Float[Array, "C D"]],
    moves: Moves,
    n_knots: Int[Array, ""],
) -> Float[Array, " C"]:
    """The change of E on the pieces away from the moved knot, whose ends stay: there the
    reconstruction changes by `h^2/6 (dM_i a + dM_{i+1} b)`, so E changes by the
    quadratic `sum w beta (dc^2 - 2 (m - c) dc)` in the two moment changes. The sums of
    padding pieces are zeroed, so all pieces are summed, less the two next to the knot."""
    s = PieceSums(*sums)
    m = spline.x.shape[0]
    h = spline.inputs.h
    rank = moves.rank
    hh = (h * h / 6.0)[:, None]
    act = (jnp.arange(m - 1, dtype=jnp.int32) <= n_knots - 2)[:, None]
    hh2 = hh * hh
    fa = jnp.where(act, hh2 * s.aa, 0.0)
    fab = jnp.where(act, 2.0 * hh2 * s.ab, 0.0)
    fb = jnp.where(act, hh2 * s.bb, 0.0)
    ra = jnp.where(act, 2.0 * hh * res.a, 0.0)
    rb = jnp.where(act, 2.0 * hh * res.b, 0.0)

    def far(fa, fab, fb, ra, rb, dl, dr):
        return dl * (fa * dl + fab * dr - ra) + dr * (fb * dr - rb)

    def ex(arr):
        return arr[:, :, None]

    d_far = jnp.sum(far(ex(fa), ex(fab), ex(fb), ex(ra), ex(rb), dm[:-1], dm[1:]), axis=(0, 1))
    da, dp, db = d_knot
    i1, i2 = rank - 1, rank
    return d_far - _unrolled_sum(
        far(fa[i1], fab[i1], fb[i1], ra[i1], rb[i1], da, dp)
        + far(fa[i2], fab[i2], fb[i2], ra[i2], rb[i2], dp, db)
    )


def _near_change(
    wbeta: Float[Array, "N D"],
    spline: GridSpline,
    sums: Float[Array, "14 P D"],
    res: ResidualSums,
    d_knot: tuple[Float[Array, "C D"], Float[Array, "C D"], Float[Array, "C D"]],
    moves: Moves,
) -> Float[Array, "C D"]:
    """The change of E, per angle, on the two pieces next to the moved knot `p -> q`: the
    old pieces `[a, p]` and `[p, b]` become `[a, q]` and `[q, b]`. On each old piece the
    change of the reconstruction is written in the piece's own basis (`(u, a, b)` on
    `[a, p]`, `(v, a, b)` on `[p, b]`) from its values and second derivatives at the
    ends, so the same `PieceSums` give its E as a quadratic."""
    mom = spline.mom
    rank, step, p = moves.rank, moves.step, moves.p
    da, dp, db = d_knot
    (ta, tp, tb), tq = moves.t_knot, moves.t_new
    (ma, mp, mb), mq = moves.m_knot, moves.m_new
    oa, op, ob = mom[rank - 1], mom[rank], mom[rank + 1]
    na, np_, nb = oa + da, op + dp, ob + db
    h1, h2 = (tp - ta)[:, None], (tb - tp)[:, None]
    k1, k2 = moves.h_left[:, None], moves.h_right[:, None]
    # new left piece [a, q] and its second derivative, at t_p
    s1 = h1 / k1
    o1 = 1.0 - s1
    c_left = (
        ma * o1 + mq * s1 + k1 * k1 / 6.0 * (na * (o1 * o1 * o1 - o1) + np_ * (s1 * s1 * s1 - s1))
    )
    cpp_left = na * o1 + np_ * s1
    # new right piece [q, b] at t_p
    s2 = (tp - tq)[:, None] / k2
    o2 = 1.0 - s2
    c_right = (
        mq * o2 + mb * s2 + k2 * k2 / 6.0 * (np_ * (o2 * o2 * o2 - o2) + nb * (s2 * s2 * s2 - s2))
    )
    cpp_right = np_ * o2 + nb * s2
    # change on old piece [a, p] in the basis (u, a, b), on [p, b] in (1 - u, a, b)
    be1 = c_left - mp
    ga1 = h1 * h1 / 6.0 * da
    et1 = h1 * h1 / 6.0 * (cpp_left - op)
    al2 = c_right - mp
    ga2 = h2 * h2 / 6.0 * (cpp_right - op)
    et2 = h2 * h2 / 6.0 * db
    f1 = PieceSums(*sums[:, rank - 1])  # (C, D) each
    f2 = PieceSums(*sums[:, rank])
    r1 = jax.tree.map(lambda arr: arr[rank - 1], res)
    r2 = jax.tree.map(lambda arr: arr[rank], res)
    q1 = (
        f1.uu * be1 * be1
        + f1.aa * ga1 * ga1
        + f1.bb * et1 * et1
        + 2.0 * (f1.ua * be1 * ga1 + f1.ub * be1 * et1 + f1.ab * ga1 * et1)
        - 2.0 * (r1.u * be1 + r1.a * ga1 + r1.b * et1)
    )
    q2 = (
        f2.vv * al2 * al2
        + f2.aa * ga2 * ga2
        + f2.bb * et2 * et2
        + 2.0 * (f2.va * al2 * ga2 + f2.vb * al2 * et2 + f2.ab * ga2 * et2)
        - 2.0 * (r2.v * al2 + r2.a * ga2 + r2.b * et2)
    )
    # a +1 move leaves sample p on the new left piece, not on [q, b]
    fix = jnp.where((step == 1)[:, None], wbeta[p] * (be1 * be1 - al2 * al2), 0.0)
    return q1 + q2 + fix


def _step_one(
    mean: Float[Array, "N D"],
    wbeta: Float[Array, "N D"],
    knots: Int[Array, " M"],
    n_knots: Int[Array, ""],
    sums: Float[Array, "14 P D"],
    dirty: Int[Array, " 2"],
    boundary: Boundary,
) -> Evaluation:
    """E of the current knots and of every candidate move, for one slot (`Evaluation`).

    **Arguments:**

    - `mean`, `wbeta`: `(N, D)`.
    - `knots`: `(M,)` sorted sample indices, the first `n_knots` active (0 and N - 1
      included), `M = cap + 2`.
    - `sums`: the `PieceSums` `(14, M - 1, D)` (stacked) of the current pieces, except
      for the pieces `dirty` `(2,)` (distinct), which are recomputed here.

    A candidate's E is `E + dE`, with `dE` the change on the pieces away from the moved
    knot (`_far_change`) and on the two next to it (`_near_change`), accurate to a few
    1e-14 relative; E itself is evaluated on the grid."""
    spline = _spline_on_grid(mean, wbeta, knots, n_knots, boundary)
    e = spline.lam.sum()
    sums = _refresh_sums(mean, wbeta, spline, sums, dirty)
    res = _residual_sums(spline, sums)
    moves = _candidate_moves(mean, knots, n_knots, spline)
    dm = _moment_changes(spline, moves, n_knots, boundary)
    rank, cand = moves.rank, jnp.arange(moves.rank.shape[0], dtype=jnp.int32)
    d_knot = (dm[rank - 1, :, cand], dm[rank, :, cand], dm[rank + 1, :, cand])  # (C, D) each
    d_far = _far_change(spline, sums, res, dm, d_knot, moves, n_knots)
    errs = e + d_far + _unrolled_sum(_near_change(wbeta, spline, sums, res, d_knot, moves))
    new = (moves.p + moves.step).astype(jnp.int32)
    return Evaluation(spline.lam, e, jnp.where(moves.valid, errs, jnp.inf), new, sums)


# --- local search: the named steps of one slot between evaluations ----------------------------


def _moved(search: SearchState, rank: Int[Array, ""], new_j: Int[Array, ""]) -> SearchState:
    """The search after moving the knot of sorted rank `rank` to sample `new_j` (a move
    never passes a neighbour: the knots stay sorted, the order keeps its place)."""
    old_j = search.knots[rank]
    knots = jnp.where(
        jnp.arange(search.knots.shape[0], dtype=jnp.int32) == rank, new_j, search.knots
    )
    order = jnp.where(search.order == old_j, new_j, search.order)
    return search._replace(knots=knots, order=order)


def _recorded(search: SearchState, e: Float[Array, ""]) -> SearchState:
    """The search with its result at `k = n_knots - 2` (no move lowers E) recorded: E in
    the error curve, the index set in row `k - 1` of `per_k`."""
    cap = search.order.shape[0]
    n_prim = search.n_knots - 2
    curve = jnp.where(jnp.arange(cap + 1, dtype=jnp.int32) == n_prim, e, search.curve)
    row = jnp.where(jnp.arange(cap, dtype=jnp.int32) < n_prim, search.order, -1)
    per_k = jnp.where(
        (jnp.arange(cap, dtype=jnp.int32) == n_prim - 1)[:, None], row[None, :], search.per_k
    )
    return search._replace(curve=curve, per_k=per_k)


def _grown(search: SearchState, lam: Float[Array, " N"]) -> tuple[SearchState, Int[Array, ""]]:
    """The search with the next primitive added by the greedy pick (paper section 6), and
    the piece `pos - 1` that the new knot splits (into pieces `pos - 1` and `pos`; the
    sums of the later pieces move up by one)."""
    knots, n = search.knots, search.n_knots
    j = _greedy_pick(lam, knots, n)
    slot = jnp.arange(knots.shape[0], dtype=jnp.int32)
    pos = jnp.sum((knots < j) & (slot < n), dtype=jnp.int32)
    pid = jnp.arange(knots.shape[0] - 1, dtype=jnp.int32)[None, :, None]
    shifted = jnp.concatenate([search.sums[:, :1], search.sums[:, :-1]], axis=1)
    sums = jnp.where(pid > pos, shifted, search.sums)
    order = jnp.where(jnp.arange(search.order.shape[0], dtype=jnp.int32) == n - 2, j, search.order)
    grown = SearchState(_insert_sorted(knots, n, j), n + 1, order, search.per_k, search.curve, sums)
    return grown, pos


def _where(mask: Bool[Array, " S"], new, old):
    """`new` where `mask` (one entry per slot), else `old`, leaf by leaf (a leaf of `new`
    that is `old`'s own passes through: no select for what a step leaves alone)."""

    def pick(a, b):
        return b if a is b else jnp.where(mask.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)

    return jax.tree.map(pick, new, old)


def _advance(
    lane: Lane, ev: Evaluation, k_stop: Int[Array, ""], tolerance: float | Float[Array, ""]
) -> tuple[Lane, Bool[Array, " S"]]:
    """One step of every slot after its evaluation: take the best move where it lowers E by
    more than `local_tolerance` (its `rtol` = `tolerance`); where none does, the slot's k
    is done: record it and either stop (k reached `k_stop`) or add the next primitive by
    the greedy pick.

    Returns the slots after the step and which of them finished their gesture."""
    search = lane.search._replace(sums=ev.sums)
    best = jnp.argmin(ev.errs, axis=1)  # first on ties
    e_best = jnp.take_along_axis(ev.errs, best[:, None], axis=1)[:, 0]
    scale = jnp.sum(lane.wbeta * lane.mean**2, axis=(1, 2))
    better = (
        lane.active
        & ~lane.resume
        & (e_best < ev.e - local_tolerance(ev.e, scale, tolerance))
        & (lane.moves < MAX_LOCAL_MOVES)
    )
    # no move lowers E: k = n - 2 is done; record it, then pick the next primitive
    finish = lane.active & ~better
    search = _where(finish, jax.vmap(_recorded)(search, ev.e), search)
    done = finish & (search.n_knots - 2 >= k_stop)
    grow = finish & ~done
    # a move: the knot of rank best // 2 + 1 to its new sample
    rank = (best // 2 + 1).astype(jnp.int32)
    new_j = jnp.take_along_axis(ev.new, best[:, None], axis=1)[:, 0]
    moved = jax.vmap(_moved)(search, rank, new_j)
    grown, pos = jax.vmap(_grown)(search, ev.lam)
    pair = jnp.arange(2, dtype=jnp.int32)[None, :]
    lane = lane._replace(
        search=_where(better, moved, _where(grow, grown, search)),
        moves=jnp.where(better, lane.moves + 1, jnp.where(grow, 0, lane.moves)),
        dirty=jnp.where(
            better[:, None],
            rank[:, None] - 1 + pair,
            jnp.where(grow[:, None], pos[:, None] - 1 + pair, lane.dirty),
        ),
        resume=jnp.zeros_like(lane.resume),
    )
    return lane, done


# --- local search: the work queue -------------------------------------------------------------


def _queue(
    mean: Float[Array, "B N D"],
    wbeta: Float[Array, "B N D"],
    k_stop: Int[Array, ""],
    cap: int,
    boundary: Boundary,
    slots: int,
    start: SearchState | None,
    tolerance: float | Float[Array, ""] = LOCAL_RTOL,
) -> tuple[SearchState, Int[Array, ""]]:
    """Greedy + local selection up to `k_stop <= cap` primitives, `slots` gestures at a
    time (work queue).

    `start` is None (every gesture starts from the endpoints alone) or the
    `SearchState` (leading axis B) of a search that has finished some k with this
    capacity; such a gesture's first step only records that k and picks the next
    primitive. `tolerance`: `local_tolerance`'s `rtol`. Returns the `SearchState` of
    every gesture after k_stop (`order`,
    `per_k`, `curve` as `select_primitives` returns them) and the number of loop
    iterations."""
    n_gestures, n_samples, n_angles = mean.shape
    dtype = mean.dtype
    m = cap + 2
    start_knots = jnp.zeros(m, jnp.int32).at[1].set(n_samples - 1)

    def initial(index: Int[Array, " S"]) -> Lane:
        """Slots that take gestures `index` `(S,)` (their `gesture`, `active`, `mean` and
        `wbeta` are set by the caller)."""
        count = index.shape[0]
        if start is None:
            search = SearchState(
                knots=jnp.tile(start_knots, (count, 1)),
                n_knots=jnp.full(count, 2, jnp.int32),
                order=jnp.full((count, cap), -1, jnp.int32),
                per_k=jnp.full((count, cap, cap), -1, jnp.int32),
                curve=jnp.full((count, cap + 1), jnp.nan, dtype),
                sums=jnp.zeros((count, len(PieceSums._fields), m - 1, n_angles), dtype),
            )
            dirty = jnp.tile(jnp.array([0, 1], jnp.int32), (count, 1))
            resume = jnp.zeros(count, bool)
        else:
            search = jax.tree.map(lambda a: a[index], start)
            dirty = jnp.full((count, 2), -1, jnp.int32)  # the sums are current
            resume = jnp.ones(count, bool)
        return Lane(
            search=search,
            dirty=dirty,
            resume=resume,
            moves=jnp.zeros(count, jnp.int32),
            gesture=index.astype(jnp.int32),
            active=jnp.ones(count, bool),
            mean=mean[index],
            wbeta=wbeta[index],
        )

    lane = initial(jnp.arange(slots, dtype=jnp.int32))
    out = jax.tree.map(lambda a: jnp.zeros((n_gestures,) + a.shape[1:], a.dtype), lane.search)
    evaluate = jax.vmap(_step_one, in_axes=(0, 0, 0, 0, 0, 0, None))

    def cond(carry):
        return jnp.any(carry[0].active)

    def body(carry):
        lane, out, next_gesture, steps = carry
        ev = evaluate(
            lane.mean,
            lane.wbeta,
            lane.search.knots,
            lane.search.n_knots,
            lane.search.sums,
            lane.dirty,
            boundary,
        )
        lane, done = _advance(lane, ev, k_stop, tolerance)
        # a finished gesture: write its state, take the next one
        dest = jnp.where(done, lane.gesture, n_gestures)  # out of range: dropped
        out = jax.tree.map(lambda o, a: o.at[dest].set(a, mode="drop"), out, lane.search)
        nxt = next_gesture + jnp.cumsum(done, dtype=jnp.int32) - 1
        load = done & (nxt < n_gestures)
        src = jnp.clip(nxt, 0, n_gestures - 1)
        reset = initial(src)
        lane = Lane(
            search=_where(done, reset.search, lane.search),
            dirty=_where(done, reset.dirty, lane.dirty),
            resume=_where(done, reset.resume, lane.resume),
            moves=_where(done, reset.moves, lane.moves),
            gesture=jnp.where(done, nxt, lane.gesture),
            active=jnp.where(done, load, lane.active),
            mean=jnp.where(load[:, None, None], reset.mean, lane.mean),
            wbeta=jnp.where(load[:, None, None], reset.wbeta, lane.wbeta),
        )
        return lane, out, next_gesture + jnp.sum(done, dtype=jnp.int32), steps + 1

    carry = (lane, out, jnp.asarray(slots, jnp.int32), jnp.asarray(0, jnp.int32))
    _, out, _, steps = jax.lax.while_loop(cond, body, carry)
    return out, steps


def _widen(state: SearchState, cap: int) -> SearchState:
    """`state` padded to capacity `cap` (more knot slots, primitives and pieces)."""
    extra = cap - state.order.shape[-1]

    def pad(a, axes, value):
        return jnp.pad(
            a, [(0, extra if i in axes else 0) for i in range(a.ndim)], constant_values=value
        )

    return SearchState(
        knots=pad(state.knots, (1,), 0),
        n_knots=state.n_knots,
        order=pad(state.order, (1,), -1),
        per_k=pad(state.per_k, (1, 2), -1),
        curve=pad(state.curve, (1,), jnp.nan),
        sums=pad(state.sums, (2,), 0.0),
    )


def _local_queue(
    mean: Float[Array, "B N D"],
    wbeta: Float[Array, "B N D"],
    k: Int[Array, ""],
    cap: int,
    boundary: Boundary,
    slots: int,
    tolerance: float | Float[Array, ""] = LOCAL_RTOL,
) -> tuple[Int[Array, "B C"], Int[Array, "B C C"], Float[Array, "B C+1"], Int[Array, ""]]:
    """Greedy + local selection for a batch, `slots` gestures at a time (work queue).

    In two stages: k up to `cap // 2` with half the capacity (a step costs about a third
    less there: its candidates and pieces scale with the capacity), then, if k is
    larger, the rest with the full capacity, each gesture resuming where it stopped.

    Returns `order`, `per_k`, `curve` as `select_primitives` does, and the number of
    loop iterations (steps of all slots at once)."""
    half = cap // 2
    first, steps = _queue(mean, wbeta, jnp.minimum(k, half), half, boundary, slots, None, tolerance)
    first = _widen(first, cap)

    def rest(first):
        return _queue(mean, wbeta, k, cap, boundary, slots, first, tolerance)

    last, more = jax.lax.cond(
        k > half, rest, lambda first: (first, jnp.asarray(0, jnp.int32)), first
    )
    return last.order, last.per_k, last.curve, steps + more


def select_batch(
    mean: Float[Array, "B N D"],
    wbeta: Float[Array, "B N D"],
    k: Int[Array, ""],
    cap: int,
    boundary: Boundary,
    local: bool,
    tolerance: float | Float[Array, ""] = LOCAL_RTOL,
) -> tuple[Int[Array, "B C"], Int[Array, "B C C"], Float[Array, "B C+1"]]:
    """Greedy (``local=False``) or greedy + local selection for a batch of gestures
    (traceable; `select_primitives` is its compiled form).

    **Arguments:**

    - `mean`: mean trajectories, shape `(B, N, D)`.
    - `wbeta`: weighted density `w_i beta_i(t_j)`, shape `(B, N, D)`.
    - `k`: number of primitives (traced), `1 <= k <= min(cap, N - 2)`.
    - `cap`: static capacity `C` (see `capacity`).
    - `boundary`: reconstruction spline boundary (static).
    - `local`: run the local search after each new primitive (static).
    - `tolerance`: the local search's relative tolerance (`Local.tolerance`, traced).

    **Returns:** `(order (B, C), per_k (B, C, C), curve (B, C + 1))`: the indices in
    selection order (-1 past k), the index set after each k, and E with 0..k
    primitives (NaN past k).
    """
    if local:
        slots = queue_slots(mean.shape[0])
        return _local_queue(mean, wbeta, k, cap, boundary, slots, tolerance)[:3]
    return jax.vmap(_select_one, in_axes=(0, 0, None, None, None))(mean, wbeta, k, cap, boundary)


select_primitives = ExportedJit(select_batch, ("cap", "boundary", "local"), JIT_OPTIONS)
"""`select_batch` compiled (with `JIT_OPTIONS`; a top-level jit only: inside another
jit, such as the per-device blocks of `gesture_prims._parallel`, call `select_batch`).
Its lowered programs are kept for later processes (`gesture_prims._export`)."""
