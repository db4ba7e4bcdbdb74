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

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from ._criterion import criterion_values, sample_grid
from ._export import ExportedJit
from ._jax import JIT_OPTIONS  # (and float64)
from ._spline import (
    Boundary,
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


def local_tolerance(e: Float[Array, "..."], scale: Float[Array, "..."]) -> Float[Array, "..."]:
    """How much a move of the local search must lower E to be taken (DESIGN.md: "by more
    than rounding"): `rtol * E + 256 eps^2 * S`, with `S = sum_ij w_i beta_ij m_ij^2`
    (the E of a zero reconstruction: the size of the numbers whose differences E sums
    the squares of) and `rtol = LOCAL_RTOL` (1e-10) in float64, `4 eps` in float32.

    A residual is rounding when it is a few ulps of the mean, so E is rounding below
    about `eps^2 S`: a mean that the spline through few knots reproduces exactly (a
    straight line) has E of that size, where a test relative to E alone takes moves on
    noise. Above it a move must gain `rtol` of E, far below any difference the error
    curve shows (and, in float32, about the precision of the candidates' E)."""
    eps = float(jnp.finfo(e.dtype).eps)
    rtol = LOCAL_RTOL if e.dtype == jnp.float64 else 4 * eps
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


def _insert_sorted(knots, n_knots, j):
    """Insert sample index `j` into the first `n_knots` (sorted) entries of `knots`."""
    slot = jnp.arange(knots.shape[0], dtype=jnp.int32)
    pos = jnp.sum((knots < j) & (slot < n_knots), dtype=jnp.int32)
    shifted = jnp.concatenate([knots[:1], knots[:-1]])
    return jnp.where(slot < pos, knots, jnp.where(slot == pos, j, shifted))


def _greedy_pick(lam, knots, n_knots):
    """The free sample with the largest `lambda` (first on ties), int32."""
    active = (jnp.arange(knots.shape[0], dtype=jnp.int32) < n_knots).astype(jnp.int32)
    taken = jnp.zeros(lam.shape[0], jnp.int32).at[knots].add(active) > 0
    return jnp.argmax(jnp.where(taken, -jnp.inf, lam)).astype(jnp.int32)


def _spline_on_grid(mean, wbeta, knots, n_knots, boundary):
    """The reconstruction through the grid samples `knots` (first `n_knots` active) and
    its criterion on the grid, with the pieces of its computation (a dict: padded knot
    times `x` and values `y`, spacings `h`, system rows, solution `z`, moments `mom`,
    piece of every sample `piece` and its offset `dx` into the piece, `lam` (N,)).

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
        inp["h_prev"],
        inp["h_next"],
        inp["s_prev"],
        inp["s_next"],
        n,
        inp["ends"],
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
    return dict(
        x=x,
        y=y,
        h=inp["h"],
        h_prev=inp["h_prev"],
        h_next=inp["h_next"],
        s_prev=inp["s_prev"],
        s_next=inp["s_next"],
        lower=lower,
        diag=diag,
        upper=upper,
        z=z,
        mom=mom,
        piece=piece,
        dx=dx,
        lam=lam,
    )


def _select_one(
    mean: Float[Array, "N D"],
    wbeta: Float[Array, "N D"],
    k: Int[Array, ""],
    cap: int,
    boundary: Boundary,
):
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
    lam = _spline_on_grid(mean, wbeta, knots, 2, boundary)["lam"]
    curve = curve.at[0].set(lam.sum())

    def body(i, carry):
        knots, order, per_k, curve, lam = carry
        n_knots = i + 2
        j = _greedy_pick(lam, knots, n_knots)
        knots = _insert_sorted(knots, n_knots, j)
        order = order.at[i].set(j)
        lam = _spline_on_grid(mean, wbeta, knots, n_knots + 1, boundary)["lam"]
        per_k = per_k.at[i].set(jnp.where(jnp.arange(cap, dtype=jnp.int32) <= i, order, -1))
        curve = curve.at[i + 1].set(lam.sum())
        return knots, order, per_k, curve, lam

    _, order, per_k, curve, _ = jax.lax.fori_loop(0, k, body, (knots, order, per_k, curve, lam))
    return order, per_k, curve


# --- local search: one step of one slot ------------------------------------------------------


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


# Per-piece sums over the grid samples of a piece, with u in [0, 1] across the piece and the
# moment-form basis (v, u, a, b) = (1 - u, u, v^3 - v, u^3 - u): the 10 products of two
# basis functions weighted by w beta, then the 4 functions weighted by w beta m. They
# depend on the piece's end knots only (not on the spline), so they are carried from step
# to step and recomputed only for the two pieces a step changes.
_VV, _VU, _VA, _VB, _UU, _UA, _UB, _AA, _AB, _BB, _MV, _MU, _MA, _MB = range(14)
N_SUMS = 14


def _step_one(
    mean: Float[Array, "N D"],
    wbeta: Float[Array, "N D"],
    knots: Int[Array, " M"],
    n_knots: Int[Array, ""],
    sums: Float[Array, "14 M-1 D"],
    dirty: Int[Array, " 2"],
    boundary: Boundary,
):
    """E of the current knots and of every candidate move, for one slot.

    **Arguments:**

    - `mean`, `wbeta`: `(N, D)`.
    - `knots`: `(M,)` sorted sample indices, the first `n_knots` active (0 and N - 1
      included), `M = cap + 2`.
    - `sums`: `(14, M - 1, D)` the per-piece sums (see `_VV`...) of the current pieces,
      except for the pieces `dirty` `(2,)` (distinct), which are recomputed here.

    **Returns:** `lam` `(N,)` (criterion of the current knots on the grid), `e` (its
    sum), the candidates' E `(2 cap,)` (inf where the move is not allowed; candidate
    `c` moves the knot of sorted rank `c // 2 + 1` by `-1` if `c` is even, else `+1`),
    the candidates' new sample index `(2 cap,)`, and the updated `sums`.
    """
    n_samples, _ = mean.shape
    m = knots.shape[0]
    cap = m - 2
    dtype = mean.dtype
    n = n_knots
    grid = sample_grid(n_samples, dtype)

    slot = jnp.arange(m, dtype=jnp.int32)
    sp = _spline_on_grid(mean, wbeta, knots, n, boundary)
    x, y, h, mom, z, piece, dx, lam = (
        sp[key] for key in ("x", "y", "h", "mom", "z", "piece", "dx", "lam")
    )
    lower, diag, upper = sp["lower"], sp["diag"], sp["upper"]
    h_prev, h_next, s_prev, s_next = sp["h_prev"], sp["h_next"], sp["s_prev"], sp["s_next"]
    e = lam.sum()

    # the sums of the two changed pieces
    u = dx / h[piece]
    v = 1.0 - u
    a = v * v * v - v
    b = u * u * u - u
    prods = jnp.stack([v * v, v * u, v * a, v * b, u * u, u * a, u * b, a * a, a * b, b * b], 0)
    funcs = jnp.stack([v, u, a, b], 0)
    sel = (piece[None, :] == dirty[:, None]).astype(dtype)  # (2, N)
    wm = wbeta * mean
    fresh = jnp.concatenate(
        [
            jnp.einsum("fn,in,nd->fid", prods, sel, wbeta),
            jnp.einsum("fn,in,nd->fid", funcs, sel, wm),
        ],
        axis=0,
    )  # (14, 2, D)
    pid = jnp.arange(m - 1, dtype=jnp.int32)[None, :, None]
    sums = jnp.where(pid == dirty[0], fresh[:, :1], jnp.where(pid == dirty[1], fresh[:, 1:], sums))
    # weighted residual times each basis function: sum w beta (m - c) phi, with c in moment
    # form y_i v + y_{i+1} u + h^2/6 (M_i a + M_{i+1} b) on piece i
    hh = (h * h / 6.0)[:, None]
    yl, yr, ml, mr = y[:-1], y[1:], hh * mom[:-1], hh * mom[1:]
    gram = {
        "v": (sums[_VV], sums[_VU], sums[_VA], sums[_VB]),
        "u": (sums[_VU], sums[_UU], sums[_UA], sums[_UB]),
        "a": (sums[_VA], sums[_UA], sums[_AA], sums[_AB]),
        "b": (sums[_VB], sums[_UB], sums[_AB], sums[_BB]),
    }
    res = {
        f: sums[i] - (yl * g[0] + yr * g[1] + ml * g[2] + mr * g[3])
        for f, i, g in (
            ("v", _MV, gram["v"]),
            ("u", _MU, gram["u"]),
            ("a", _MA, gram["a"]),
            ("b", _MB, gram["b"]),
        )
    }

    # candidates: rank r = 1..cap, step -1, +1; the move changes the spacings h_{r-1},
    # h_r and rows r-1..r+1 of the moment system
    rank = jnp.repeat(jnp.arange(1, cap + 1, dtype=jnp.int32), 2)
    step = jnp.tile(jnp.array([-1, 1], jnp.int32), cap)
    p = knots[rank]
    q = jnp.clip(p + step, 0, n_samples - 1)
    valid = (rank <= n - 2) & (p + step != knots[rank - 1]) & (p + step != knots[rank + 1])
    tq, mq = grid[q], mean[q]
    ta, tp, tb = x[rank - 1], x[rank], x[rank + 1]
    ma, mp, mb = y[rank - 1], y[rank], y[rank + 1]
    k1, k2 = tq - ta, tb - tq  # the two new spacings
    sl1, sl2 = (mq - ma) / k1[:, None], (mb - mq) / k2[:, None]
    rows = rank[:, None] - 1 + jnp.arange(3, dtype=jnp.int32)[None, :]  # (C, 3)
    hp3 = jnp.stack([h_prev[rank - 1], k1, k2], axis=1)
    hn3 = jnp.stack([k1, k2, h_next[rank + 1]], axis=1)
    sp3 = jnp.stack([s_prev[rank - 1], sl1, sl2], axis=1)
    sn3 = jnp.stack([sl1, sl2, s_next[rank + 1]], axis=1)

    def spacing(j):  # h_j of each candidate, (C,)
        return jnp.where(j == rank - 1, k1, jnp.where(j == rank, k2, h[jnp.clip(j, 0, m - 2)]))

    def spacing_prev(i):
        return jnp.where(i >= 1, spacing(i - 1), 1.0)

    def spacing_next(i):
        return jnp.where(i <= m - 2, spacing(i), 1.0)

    i_end = jnp.maximum(n - 2, 0)
    ends = tuple(
        e[:, None] for e in (spacing(0), spacing(1), spacing_prev(i_end), spacing_next(i_end))
    )
    lc, dc, uc, rc = system_rows(rows, hp3, hn3, sp3, sn3, n, ends, boundary)  # (C, 3)

    # moments of every candidate: T' = T + U W with W the changed rows r-1..r+1 (Woodbury)
    tinv = tridiagonal_solve(lower, diag, upper, jnp.eye(m, dtype=dtype), unroll=UNROLL)
    near = jnp.clip(
        rank[:, None] - 2 + jnp.arange(5, dtype=jnp.int32)[None, :], 0, m - 1
    )  # rows r-2..r+2
    tblock = tinv[near[:, :, None], rows[:, None, :]]  # (C, 5, 3)
    dl, dd, du = lc - lower[rows], dc - diag[rows], uc - upper[rows]  # (C, 3)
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
    # the change of the solution, knots x angles x candidates (candidates minor: the sums
    # over pieces and angles below then vectorise over candidates)
    dm = sum(tinv[:, rows[:, j]][:, None, :] * w3[:, j].T[None] for j in range(3))  # (M, D, C)
    cand = jnp.arange(rank.shape[0], dtype=jnp.int32)
    if boundary == "not-a-knot":
        i = jnp.maximum(n - 2, 1)
        zr = lambda r: z[r] + dm[r].T  # noqa: E731
        m0, m_last = end_moments(
            zr(1),
            zr(2),
            zr(i),
            zr(i - 1),
            *(e[:, None] for e in (spacing(0), spacing(1), spacing_prev(i), spacing_next(i))),
            n,
        )
        dm = dm.at[0].set((m0 - mom[0]).T)
        dm = jnp.where((slot == n - 1)[:, None, None], (m_last - mom[n - 1]).T[None], dm)

    # pieces away from the moved knot: dE = quadratic in (dM_i, dM_{i+1}); the sums of
    # padding pieces are zeroed, so all pieces are summed, less the two next to the knot
    act = (jnp.arange(m - 1, dtype=jnp.int32) <= n - 2)[:, None]
    hh2 = hh * hh
    fa = jnp.where(act, hh2 * sums[_AA], 0.0)
    fab = jnp.where(act, 2.0 * hh2 * sums[_AB], 0.0)
    fb = jnp.where(act, hh2 * sums[_BB], 0.0)
    ra = jnp.where(act, 2.0 * hh * res["a"], 0.0)
    rb = jnp.where(act, 2.0 * hh * res["b"], 0.0)

    def far(fa, fab, fb, ra, rb, dl, dr):
        return dl * (fa * dl + fab * dr - ra) + dr * (fb * dr - rb)

    ex = lambda arr: arr[:, :, None]  # noqa: E731
    d_far = jnp.sum(far(ex(fa), ex(fab), ex(fb), ex(ra), ex(rb), dm[:-1], dm[1:]), axis=(0, 1))
    da, dp, db = dm[rank - 1, :, cand], dm[rank, :, cand], dm[rank + 1, :, cand]  # (C, D)
    i1, i2 = rank - 1, rank
    d_far = d_far - _unrolled_sum(
        far(fa[i1], fab[i1], fb[i1], ra[i1], rb[i1], da, dp)
        + far(fa[i2], fab[i2], fb[i2], ra[i2], rb[i2], dp, db)
    )

    # the two pieces next to the moved knot p -> q: old pieces [a, p] and [p, b]
    oa, op, ob = mom[rank - 1], mom[rank], mom[rank + 1]
    na, np_, nb = oa + da, op + dp, ob + db
    h1, h2 = (tp - ta)[:, None], (tb - tp)[:, None]
    k1, k2 = k1[:, None], k2[:, None]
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
    f1 = sums[:, rank - 1]  # (14, C, D)
    f2 = sums[:, rank]
    r1 = {f: arr[rank - 1] for f, arr in res.items()}
    r2 = {f: arr[rank] for f, arr in res.items()}
    q1 = (
        f1[_UU] * be1 * be1
        + f1[_AA] * ga1 * ga1
        + f1[_BB] * et1 * et1
        + 2.0 * (f1[_UA] * be1 * ga1 + f1[_UB] * be1 * et1 + f1[_AB] * ga1 * et1)
        - 2.0 * (r1["u"] * be1 + r1["a"] * ga1 + r1["b"] * et1)
    )
    q2 = (
        f2[_VV] * al2 * al2
        + f2[_AA] * ga2 * ga2
        + f2[_BB] * et2 * et2
        + 2.0 * (f2[_VA] * al2 * ga2 + f2[_VB] * al2 * et2 + f2[_AB] * ga2 * et2)
        - 2.0 * (r2["v"] * al2 + r2["a"] * ga2 + r2["b"] * et2)
    )
    # a +1 move leaves sample p on the new left piece, not on [q, b]
    fix = jnp.where((step == 1)[:, None], wbeta[p] * (be1 * be1 - al2 * al2), 0.0)
    errs = e + d_far + _unrolled_sum(q1 + q2 + fix)
    return lam, e, jnp.where(valid, errs, jnp.inf), (p + step).astype(jnp.int32), sums


# per-gesture state of the local search that a work queue hands on (see `_local_queue`)
_STATE = ("knots", "n", "order", "per_k", "curve", "sums")


def _queue(
    mean: Float[Array, "B N D"],
    wbeta: Float[Array, "B N D"],
    k_stop: Int[Array, ""],
    cap: int,
    boundary: Boundary,
    slots: int,
    start: dict | None,
):
    """Greedy + local selection up to `k_stop <= cap` primitives, `slots` gestures at a
    time (work queue).

    `start` is None (every gesture starts from the endpoints alone) or the per-gesture
    state (`_STATE`, leading axis B) of a search that has finished some k with this
    capacity; such a gesture's first step only records that k and picks the next
    primitive. Returns the per-gesture state after k_stop (`order`, `per_k`, `curve` as
    `select_primitives` returns them) and the number of loop iterations."""
    n_gestures, n_samples, n_angles = mean.shape
    dtype = mean.dtype
    m = cap + 2
    ks = jnp.arange(cap + 1, dtype=jnp.int32)
    start_knots = jnp.zeros(m, jnp.int32).at[1].set(n_samples - 1)

    def initial(index):
        """The state of slots that take gestures `index` (S,)."""
        count = index.shape[0]
        if start is None:
            lane = dict(
                knots=jnp.tile(start_knots, (count, 1)),
                n=jnp.full(count, 2, jnp.int32),
                order=jnp.full((count, cap), -1, jnp.int32),
                per_k=jnp.full((count, cap, cap), -1, jnp.int32),
                curve=jnp.full((count, cap + 1), jnp.nan, dtype),
                sums=jnp.zeros((count, N_SUMS, m - 1, n_angles), dtype),
                dirty=jnp.tile(jnp.array([0, 1], jnp.int32), (count, 1)),
                resume=jnp.zeros(count, bool),
            )
        else:
            lane = {key: start[key][index] for key in _STATE}
            lane.update(
                dirty=jnp.full((count, 2), -1, jnp.int32),  # the sums are current
                resume=jnp.ones(count, bool),
            )
        lane["moves"] = jnp.zeros(count, jnp.int32)
        return lane

    lane = initial(jnp.arange(slots, dtype=jnp.int32))
    lane.update(
        gesture=jnp.arange(slots, dtype=jnp.int32),
        active=jnp.ones(slots, bool),
        mean=mean[:slots],
        wbeta=wbeta[:slots],
    )
    out = {key: jnp.zeros((n_gestures,) + lane[key].shape[1:], lane[key].dtype) for key in _STATE}
    state = (lane, out, jnp.asarray(slots, jnp.int32), jnp.asarray(0, jnp.int32))

    def cond(state):
        return jnp.any(state[0]["active"])

    def body(state):
        lane, out, next_gesture, steps = state
        lam, e, errs, new, sums = jax.vmap(_step_one, in_axes=(0, 0, 0, 0, 0, 0, None))(
            lane["mean"],
            lane["wbeta"],
            lane["knots"],
            lane["n"],
            lane["sums"],
            lane["dirty"],
            boundary,
        )
        active = lane["active"]
        knots, n, order = lane["knots"], lane["n"], lane["order"]
        best = jnp.argmin(errs, axis=1)  # first on ties
        e_best = jnp.take_along_axis(errs, best[:, None], axis=1)[:, 0]
        scale = jnp.sum(lane["wbeta"] * lane["mean"] ** 2, axis=(1, 2))
        better = (
            active
            & ~lane["resume"]
            & (e_best < e - local_tolerance(e, scale))
            & (lane["moves"] < MAX_LOCAL_MOVES)
        )
        # a move: the knot of rank best // 2 + 1 to its new sample
        rank = (best // 2 + 1).astype(jnp.int32)
        new_j = jnp.take_along_axis(new, best[:, None], axis=1)[:, 0]
        old_j = jnp.take_along_axis(knots, rank[:, None], axis=1)[:, 0]
        slot = jnp.arange(m, dtype=jnp.int32)[None, :]
        moved_knots = jnp.where(slot == rank[:, None], new_j[:, None], knots)
        moved_order = jnp.where(order == old_j[:, None], new_j[:, None], order)
        # no move lowers E: k = n - 2 is done; record it, then pick the next primitive
        finish = active & ~better
        n_prim = n - 2
        curve = jnp.where(
            finish[:, None] & (ks[None, :] == n_prim[:, None]), e[:, None], lane["curve"]
        )
        row = jnp.where(jnp.arange(cap, dtype=jnp.int32)[None, :] < n_prim[:, None], order, -1)
        per_k = jnp.where(
            (finish[:, None] & (jnp.arange(cap, dtype=jnp.int32)[None, :] == n_prim[:, None] - 1))[
                :, :, None
            ],
            row[:, None, :],
            lane["per_k"],
        )
        done = finish & (n_prim >= k_stop)
        grow = finish & ~done
        j = jax.vmap(_greedy_pick)(lam, knots, n)
        grown_knots = jax.vmap(_insert_sorted)(knots, n, j)
        # the new knot splits piece pos - 1 into pieces pos - 1 and pos; later ones shift
        pos = jnp.sum((knots < j[:, None]) & (slot < n[:, None]), axis=1, dtype=jnp.int32)
        pid = jnp.arange(m - 1, dtype=jnp.int32)[None, None, :, None]
        shifted = jnp.concatenate([sums[:, :, :1], sums[:, :, :-1]], axis=2)
        grown_sums = jnp.where(pid > pos[:, None, None, None], shifted, sums)
        pair = jnp.arange(2, dtype=jnp.int32)[None, :]
        grown_order = jnp.where(
            jnp.arange(cap, dtype=jnp.int32)[None, :] == n_prim[:, None], j[:, None], order
        )
        lane = dict(
            lane,
            knots=jnp.where(
                better[:, None], moved_knots, jnp.where(grow[:, None], grown_knots, knots)
            ),
            order=jnp.where(
                better[:, None], moved_order, jnp.where(grow[:, None], grown_order, order)
            ),
            n=n + grow.astype(jnp.int32),
            moves=jnp.where(better, lane["moves"] + 1, jnp.where(grow, 0, lane["moves"])),
            curve=curve,
            per_k=per_k,
            sums=jnp.where(grow[:, None, None, None], grown_sums, sums),
            dirty=jnp.where(
                better[:, None],
                rank[:, None] - 1 + pair,
                jnp.where(grow[:, None], pos[:, None] - 1 + pair, lane["dirty"]),
            ),
            resume=jnp.zeros_like(lane["resume"]),
        )
        # a finished gesture: write its state, take the next one
        dest = jnp.where(done, lane["gesture"], n_gestures)  # out of range: dropped
        out = {key: out[key].at[dest].set(lane[key], mode="drop") for key in _STATE}
        nxt = next_gesture + jnp.cumsum(done, dtype=jnp.int32) - 1
        load = done & (nxt < n_gestures)
        src = jnp.clip(nxt, 0, n_gestures - 1)
        reset = initial(src)
        lane = {
            key: jnp.where(done.reshape((-1,) + (1,) * (val.ndim - 1)), reset[key], val)
            if key in reset
            else val
            for key, val in lane.items()
        }
        lane["gesture"] = jnp.where(done, nxt, lane["gesture"])
        lane["active"] = jnp.where(done, load, active)
        lane["mean"] = jnp.where(load[:, None, None], mean[src], lane["mean"])
        lane["wbeta"] = jnp.where(load[:, None, None], wbeta[src], lane["wbeta"])
        return lane, out, next_gesture + jnp.sum(done, dtype=jnp.int32), steps + 1

    _, out, _, steps = jax.lax.while_loop(cond, body, state)
    return out, steps


def _widen(state: dict, cap: int) -> dict:
    """Per-gesture search state (`_STATE`) padded to capacity `cap`."""
    small = state["order"].shape[1]
    extra = cap - small
    pad = lambda a, axes, value: jnp.pad(  # noqa: E731
        a, [(0, extra if i in axes else 0) for i in range(a.ndim)], constant_values=value
    )
    return dict(
        knots=pad(state["knots"], (1,), 0),
        n=state["n"],
        order=pad(state["order"], (1,), -1),
        per_k=pad(state["per_k"], (1, 2), -1),
        curve=pad(state["curve"], (1,), jnp.nan),
        sums=pad(state["sums"], (2,), 0.0),
    )


def _local_queue(
    mean: Float[Array, "B N D"],
    wbeta: Float[Array, "B N D"],
    k: Int[Array, ""],
    cap: int,
    boundary: Boundary,
    slots: int,
):
    """Greedy + local selection for a batch, `slots` gestures at a time (work queue).

    In two stages: k up to `cap // 2` with half the capacity (a step costs about a third
    less there: its candidates and pieces scale with the capacity), then, if k is
    larger, the rest with the full capacity, each gesture resuming where it stopped.

    Returns `order`, `per_k`, `curve` as `select_primitives` does, and the number of
    loop iterations (steps of all slots at once)."""
    half = cap // 2
    first, steps = _queue(mean, wbeta, jnp.minimum(k, half), half, boundary, slots, None)
    first = _widen(first, cap)

    def rest(first):
        return _queue(mean, wbeta, k, cap, boundary, slots, first)

    last, more = jax.lax.cond(
        k > half, rest, lambda first: (first, jnp.asarray(0, jnp.int32)), first
    )
    return last["order"], last["per_k"], last["curve"], steps + more


def select_batch(
    mean: Float[Array, "B N D"],
    wbeta: Float[Array, "B N D"],
    k: Int[Array, ""],
    cap: int,
    boundary: Boundary,
    local: bool,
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

    **Returns:** `(order (B, C), per_k (B, C, C), curve (B, C + 1))`: the indices in
    selection order (-1 past k), the index set after each k, and E with 0..k
    primitives (NaN past k).
    """
    if local:
        return _local_queue(mean, wbeta, k, cap, boundary, queue_slots(mean.shape[0]))[:3]
    return jax.vmap(_select_one, in_axes=(0, 0, None, None, None))(mean, wbeta, k, cap, boundary)


select_primitives = ExportedJit(select_batch, ("cap", "boundary", "local"), JIT_OPTIONS)
"""`select_batch` compiled (with `JIT_OPTIONS`; a top-level jit only: inside another
jit, such as the per-device blocks of `gesture_prims._parallel`, call `select_batch`).
Its lowered programs are kept for later processes (`gesture_prims._export`)."""
