"""Primitive times learnt for recognition (beyond the paper and, as far as we know,
beyond the published methods).

The reconstruction placement (`find_primitives`) puts a class's primitives where its
mean trajectory is hardest to interpolate, not where the classes differ. The model of
`_model.py` is differentiable in the times: `mu_ck` and `S_ck` are moments of the
training repetitions at `t_ck` (natural cubic splines through their samples), and a
repetition's distance `d_c(x)` evaluates its own spline near `t_ck`. So the times can
be moved to minimise a classification loss. `fit(..., method="learned")` (or
`method=Learned(...)`) does this:

1. Start: the reconstruction primitives of `Learned.start` (``"local"`` by default; any
   placement of `fit`, ``"uniform"`` included), every k = 1..K (`times_per_k`).
2. For every k separately (one compiled solve serves every k: the slots past k are
   masked), minimise over the `C x k` times

       L(t) = CE(t) + penalty * mean_ck ((t_ck - t0_ck) / 0.1)^2

   with `t0` the start and CE the softmax cross-entropy of the logits `-d_c(x) / T` over
   the training repetitions `x` (at most `max_reps` per class, evenly spread over the
   class's repetitions; the statistics use all of them).
3. First `sweeps` passes of a coordinate search: each primitive in turn moves to the
   interior sample time that lowers L most with the others fixed. Then `optx.BFGS` on
   continuous times from there. Why both: the time tolerance makes L flat, even rising,
   between a primitive and a window where the classes differ that lies beyond its
   `+-tau` (the min over offsets finds the offset where the difference is smallest), so
   a gradient from the reconstruction primitives only fine-tunes them (on the constructed
   case of tests/test_learn.py BFGS alone moved a primitive 0.04 away from the window).
   The search is exact and cheap: a primitive's distances depend on its own time only
   (the statistics are per primitive), so one table of every repetition's distance to
   every class at every grid time (`_table`, `O(C L C (N - 2) O D^2)` once for all k)
   makes a move one cross-entropy per grid time.
4. The result is a normal `PrimitiveModel`: `times_per_k` row k - 1 holds the learnt
   k-set, so `at_k(k)` gives the model learnt for k (not a subset of the K-set: the best
   k-set for telling classes apart need not contain the best (k - 1)-set), with the
   statistics and thresholds of `_model._build` (exact circular means, hard min over the
   offsets) at the learnt times.

Held-out scoring. In-sample own-class distances are biased low (the repetition is part
of its class's model), and a loss on them rewards times where the training subjects fit
their own model, not where a new subject is told apart. So every repetition is scored
against every class's model fitted WITHOUT its subject (`groups`; the repetition's own
class included): the loss is leave-one-subject-out within the training set, what a new
user looks like. Without `groups` (or with a single subject) the repetitions of each
class are dealt round-robin into `LEARN_FOLDS` folds that play the subjects' part. A
(class, subject) with fewer than two repetitions left keeps the class's full statistics.

Differentiable pieces and the approximations of the loss (the final model has none):

- Times: `k + 1` gaps `g_j = gap + (1 - (k + 1) gap) softmax(a)_j`, `t_r = g_0 + ... +
  g_{r-1}`: ordered, in (0, 1), at least `gap` = half a sample spacing apart and from the
  ends, for any logits `a` (`C x (K + 1)` of them, unconstrained: `optx.BFGS`).
- Statistics: deviations are wrapped (periodic angles) about the class's circular mean
  at the current times, then treated as linear; the held-out means and covariances are
  the full sums minus the subject's (one pass, no refit per subject). For angles away
  from the wrap this is the circular statistics of `_model` exactly.
- The min over the `O` time offsets is a soft-min, `-s log(mean_o exp(-r2_o / s))` with
  `s = softmin` (squared Mahalanobis units): between the min and the mean, the min as
  `s -> 0` (`softmin = 0` is not allowed; use a small value).
- `T`: the median held-out own-class distance at the start (per k), so a confusable
  class a few own-class spreads away carries weight and far classes none.

Overfitting. The times are `C k` numbers fitted on hundreds of repetitions, scored
held-out; on top the solve is short (`max_steps` BFGS iterations, default 16, each one
loss and gradient evaluation, counting rejected line-search trials) and the penalty
keeps the times near the start. Last guard: a k whose learnt times give a lower
held-out training accuracy (hard min, hard argmin) than the start keeps the start
(`LearnInfo.kept_start`).

Cost: per step `O(C L C K O D^2)` for the loss (`L` repetitions per class scored
against every class) plus `O(C R K D^2)` for the statistics; reverse mode.
"""

import functools
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from .. import _jax  # noqa: F401  (float64)
from .._criterion import sample_grid
from .._errors import InputError
from .._spline import piece_polynomials, spline_moments

STARTS = ("greedy", "local", "gradient", "exhaustive", "uniform")
LEARN_FOLDS = 5
"""Folds (round-robin within each class) that stand in for subjects without `groups`."""
DISPLACEMENT_SCALE = 0.1
"""The penalty's time scale: moving every primitive by this much costs `penalty`."""
GAP_SAMPLES = 0.5
"""Least gap between learnt times (and to the ends), in sample spacings."""


class Learned(eqx.Module):
    """The learned placement and its options: ``fit(..., method=Learned(...))``;
    ``method="learned"`` is `Learned()`. See `_learn.py` for the loss.

    - `start`: the placement the times start from: ``"local"`` (default), ``"greedy"``,
      ``"gradient"``, ``"exhaustive"`` or ``"uniform"``.
    - `sweeps`: passes of the coordinate search on the sample grid before BFGS (default
      2; 0: BFGS from the start only).
    - `max_steps`: BFGS iterations per k (default 16; a fixed budget that doubles as early
      stopping; 0: no BFGS, the coordinate search only).
    - `penalty`: weight of the pull toward the start, per `DISPLACEMENT_SCALE` of mean
      squared displacement (default 0.1; 0 for none).
    - `softmin`: `s` of the soft-min over the time offsets (default 1.0).
    - `temperature`: `T` of the logits `-d / T`; None (default): the median held-out
      own-class distance at the start.
    - `max_reps`: repetitions per class in the loss (default 64; the statistics use all).
    - `rtol`, `atol`: optimistix's Cauchy termination (defaults 1e-6, 1e-9).
    - `guard`: keep the start for a k whose learnt times lower the held-out training
      accuracy (default True).
    """

    start: str = eqx.field(default="local", static=True)
    max_steps: int = eqx.field(default=16, static=True)
    penalty: float = eqx.field(default=0.1, static=True)
    softmin: float = eqx.field(default=1.0, static=True)
    temperature: float | None = eqx.field(default=None, static=True)
    max_reps: int = eqx.field(default=64, static=True)
    rtol: float = eqx.field(default=1e-6, static=True)
    atol: float = eqx.field(default=1e-9, static=True)
    guard: bool = eqx.field(default=True, static=True)
    sweeps: int = eqx.field(default=2, static=True)

    def __check_init__(self):
        if self.start not in STARTS:
            raise InputError(f"start: expected one of {STARTS}, got {self.start!r}")
        for name, low in (("max_steps", 0), ("max_reps", 1), ("sweeps", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
                raise InputError(f"{name}: expected an integer >= {low}, got {value!r}")
        for name, positive in (
            ("penalty", False),
            ("softmin", True),
            ("rtol", False),
            ("atol", False),
        ):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float | np.floating)
                or not np.isfinite(value)
                or value < 0
                or (positive and value == 0)
            ):
                raise InputError(
                    f"{name}: expected a finite number {'>' if positive else '>='} 0, got {value!r}"
                )
        t = self.temperature
        if t is not None and (
            isinstance(t, bool)
            or not isinstance(t, int | float | np.floating)
            or not np.isfinite(t)
            or t <= 0
        ):
            raise InputError(f"temperature: expected a positive number or None, got {t!r}")
        if not isinstance(self.guard, bool | np.bool_):
            raise InputError(f"guard: expected True or False, got {self.guard!r}")


@dataclass(frozen=True)
class LearnInfo:
    """What the learning did, per k = 1..K (arrays of shape `(K,)`).

    - `loss_start`, `loss_end`: the loss `L` at the start and at the learnt times.
    - `accuracy_start`, `accuracy_end`: held-out training accuracy (hard min over offsets,
      argmin over classes) of the loss repetitions at the start and learnt times.
    - `temperature`: `T` used; `steps`: BFGS iterations taken; `kept_start`: the guard
      kept the start; `shift`: mean |t - t0| of the learnt times (normalised time).
    """

    loss_start: np.ndarray
    loss_end: np.ndarray
    accuracy_start: np.ndarray
    accuracy_end: np.ndarray
    temperature: np.ndarray
    steps: np.ndarray
    kept_start: np.ndarray
    shift: np.ndarray


# --- the problem ---------------------------------------------------------------------------


class _Problem(eqx.Module):
    """The training repetitions as spline pieces, with their groups (jit arguments)."""

    x: Float[Array, "C R N D"]  # every training repetition
    weight: Float[Array, "C R"]  # 1 for real repetitions, 0 padding
    onehot: Float[Array, "C G R"]  # weight of repetition r in group g
    loss_x: Float[Array, "C L N D"]  # the repetitions the loss scores
    loss_group: Int[Array, "C L"]
    loss_valid: Bool[Array, "C L"]
    basis: Float[Array, "4 N-1 N"]  # the cardinal natural spline's piece polynomials
    grid: Float[Array, " N"]
    offsets: Float[Array, " O"]
    period: Float[Array, " D"]
    shrinkage: Float[Array, ""]
    var_floor: Float[Array, ""]
    softmin: Float[Array, ""]


def _cardinal(n: int) -> Float[Array, "4 pieces N"]:
    """Piece polynomials (powers of the offset from the left sample) of the natural cubic
    splines through the N = `n` unit vectors (pieces = N - 1): the spline through samples `y` is
    `_basis(t) @ y` (`_model._spline_at`'s interpolation, linear in the samples)."""
    grid = sample_grid(n)
    eye = jnp.eye(n)
    return jnp.stack(piece_polynomials(grid, eye, spline_moments(grid, eye, n)))


def _eval(
    coef: Float[Array, "4 pieces D"], grid: Float[Array, " N"], t: Float[Array, " P"]
) -> Float[Array, "P D"]:
    """A spline given by its piece polynomials at times `t` in [0, 1] on the N = pieces + 1
    samples `grid` (uniform: the piece is the floor)."""
    pieces = coef.shape[1]
    i = jnp.clip(jnp.floor(t * pieces).astype(jnp.int32), 0, pieces - 1)
    dx = (t - grid[i])[:, None]
    c = coef[:, i]
    return c[0] + dx * (c[1] + dx * (c[2] + dx * c[3]))


def _basis(p: "_Problem", t: Float[Array, "..."]) -> Float[Array, "... N"]:
    """The cardinal basis at times `t`: row `(..., :)` weighs the N samples. Evaluating
    every repetition is then one matrix product, and the gradient in `t` has no
    per-repetition gather (the piece index is the same for every repetition)."""
    return _eval(p.basis, p.grid, t.reshape(-1)).reshape(t.shape + (-1,))


def _group_codes(subject: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """`(C, R)` group code of every training repetition: its subject (`_group_classes`'s
    `subject`, one code across classes) or, without two subjects, a round-robin fold
    within the class; -1 for padding."""
    subject, have = np.asarray(subject), np.asarray(weight) > 0
    if len(np.unique(subject[have])) >= 2 and np.all(subject[have] >= 0):
        return np.where(have, subject, -1)
    # the real repetitions of a class are a prefix of its row
    return np.where(have, (np.cumsum(have, axis=1) - 1) % LEARN_FOLDS, -1)


def _problem(
    train, weight, codes, offsets, period, shrinkage, var_floor, softmin, max_reps
) -> _Problem:
    """The jit arguments of the loss from the padded training set `(C, R, N, D)`."""
    train = np.asarray(train, float)
    weight = np.asarray(weight, float)
    c, r = weight.shape
    n_groups = int(codes.max()) + 1
    onehot = (codes[:, None, :] == np.arange(n_groups)[None, :, None]) * weight[:, None, :]
    n_loss = min(int(max_reps), r)
    pick = np.zeros((c, n_loss), np.int64)
    valid = np.zeros((c, n_loss), bool)
    for ci in range(c):
        m = int(weight[ci].sum())
        idx = np.unique(np.round(np.linspace(0, m - 1, min(n_loss, m))).astype(np.int64))
        pick[ci, : idx.size] = idx
        valid[ci, : idx.size] = True
    return _Problem(
        x=jnp.asarray(train),
        weight=jnp.asarray(weight),
        onehot=jnp.asarray(onehot, float),
        loss_x=jnp.asarray(np.take_along_axis(train, pick[:, :, None, None], axis=1)),
        loss_group=jnp.asarray(np.take_along_axis(codes, pick, 1)),
        loss_valid=jnp.asarray(valid),
        basis=_cardinal(train.shape[2]),
        grid=sample_grid(train.shape[2]),
        offsets=jnp.asarray(offsets, float),
        period=jnp.asarray(period, float),
        shrinkage=jnp.asarray(float(shrinkage)),
        var_floor=jnp.asarray(float(var_floor)),
        softmin=jnp.asarray(float(softmin)),
    )


# --- the loss ------------------------------------------------------------------------------


def _wrap(d, period):
    safe = jnp.where(period > 0, period, 1.0)
    return jnp.where(period > 0, d - safe * jnp.floor(d / safe + 0.5), d)


def _held_out_stats(p: _Problem, t: Float[Array, "C K"]):
    """Circular mean `(C, K, D)` at the times, and per (class, group) the held-out mean
    deviation from it `(C, G, K, D)` and the lower Cholesky factor `(C, G, K, D, D)` of
    the regularised precision (`r2 = |factor^T dev|^2`, twice as fast as `dev^T P dev`
    with its gradient on a CPU): the
    class's statistics without the group's repetitions (all of them where fewer than two
    would remain)."""
    y = jnp.einsum("ckn,crnd->crkd", _basis(p, t), p.x)
    w = p.weight
    scale = 2.0 * jnp.pi / jnp.where(p.period > 0, p.period, 1.0)
    n = jnp.sum(w, axis=1)  # (C,)
    sin = jnp.einsum("cr,crkd->ckd", w, jnp.sin(y * scale))
    cos = jnp.einsum("cr,crkd->ckd", w, jnp.cos(y * scale))
    linear = jnp.einsum("cr,crkd->ckd", w, y) / n[:, None, None]
    mean0 = jnp.where(p.period > 0, jnp.arctan2(sin, cos) / scale, linear)
    dev = _wrap(y - mean0[:, None], p.period)  # (C, R, K, D)
    s1 = jnp.einsum("cr,crkd->ckd", w, dev)
    s2 = jnp.einsum("cr,crki,crkj->ckij", w, dev, dev)
    ng = jnp.sum(p.onehot, axis=2)  # (C, G)
    s1g = jnp.einsum("cgr,crkd->cgkd", p.onehot, dev)
    s2g = jnp.einsum("cgr,crki,crkj->cgkij", p.onehot, dev, dev)
    nh = n[:, None] - ng
    ok = nh >= 2.0
    nh = jnp.where(ok, nh, n[:, None])
    s1h = jnp.where(ok[..., None, None], s1[:, None] - s1g, s1[:, None])
    s2h = jnp.where(ok[..., None, None, None], s2[:, None] - s2g, s2[:, None])
    m = s1h / nh[..., None, None]
    cov = (s2h - nh[..., None, None, None] * m[..., :, None] * m[..., None, :]) / (
        nh[..., None, None, None] - 1.0
    )
    d = cov.shape[-1]
    eye = jnp.eye(d, dtype=cov.dtype)
    diag = jnp.diagonal(cov, axis1=-2, axis2=-1)[..., None, :] * eye
    reg = (1.0 - p.shrinkage) * cov + p.shrinkage * diag + p.var_floor * eye
    return mean0, m, jnp.linalg.cholesky(jnp.linalg.inv(reg))


def _per_primitive(
    p: _Problem, t: Float[Array, "C K"], hard: bool = False
) -> Float[Array, "C L C K"]:
    """Held-out distance of every loss repetition `(c, l)` to every class `c'` at each of
    its primitive times: the soft-min (`hard`: min) over the offsets of the squared
    Mahalanobis distance to class c' without the repetition's group. A primitive's entry
    depends on its own time only (the statistics are per primitive)."""
    mean0, m, factor = _held_out_stats(p, t)
    tq = jnp.clip(t[:, :, None] + p.offsets, 0.0, 1.0)  # (C', K, O)
    c, k, o = tq.shape
    s = p.softmin

    # every loss repetition at every query time: one matrix product (P x N) (N x C L D)
    z = jnp.einsum("ckon,lnd->lckod", _basis(p, tq), p.loss_x.reshape((-1,) + p.x.shape[2:]))
    z = z.reshape(p.loss_x.shape[:2] + z.shape[1:])

    def one(z, g):
        dev = _wrap(z - mean0[:, :, None], p.period) - m[:, g][:, :, None]
        u = jnp.einsum("ckij,ckoi->ckoj", factor[:, g], dev)  # factor^T dev
        r2 = jnp.sum(u * u, axis=-1)
        if hard:
            return jnp.min(r2, axis=-1)
        return -s * (jax.nn.logsumexp(-r2 / s, axis=-1) - jnp.log(o))

    return jax.vmap(jax.vmap(one))(z, p.loss_group)


def _distances(
    p: _Problem, t: Float[Array, "C K"], kmask: Bool[Array, " K"], hard: bool = False
) -> Float[Array, "C L C"]:
    """`d_c'` of every loss repetition `(c, l)`: the mean of `_per_primitive` over the
    active primitives."""
    best = _per_primitive(p, jnp.where(kmask, t, 0.5), hard)
    return jnp.sum(jnp.where(kmask, best, 0.0), axis=-1) / jnp.sum(kmask, dtype=best.dtype)


def _own(d: Float[Array, "C L C"]) -> Float[Array, "C L"]:
    return jnp.diagonal(d, axis1=0, axis2=2).T


def _cross_entropy(d: Float[Array, "C L C ..."], valid, temperature) -> Float[Array, "..."]:
    """Mean softmax cross-entropy of the logits `-d / T` over the valid repetitions (any
    trailing axes of `d` are batch axes)."""
    logits = -d / temperature
    own = jnp.moveaxis(jnp.diagonal(logits, axis1=0, axis2=2), -1, 0)  # (C, L, ...)
    ce = jax.nn.logsumexp(logits, axis=2) - own
    valid = valid.reshape(valid.shape + (1,) * (ce.ndim - 2))
    return jnp.sum(jnp.where(valid, ce, 0.0), axis=(0, 1)) / jnp.sum(valid, dtype=ce.dtype)


def _loss(t, p: _Problem, kmask, temperature, t0, penalty):
    """The loss `L` at times `t` `(C, K)` (slots past k ignored)."""
    ce = _cross_entropy(_distances(p, t, kmask), p.loss_valid, temperature)
    shift = jnp.where(kmask, (t - t0) / DISPLACEMENT_SCALE, 0.0)
    return ce + penalty * jnp.sum(shift * shift) / (t.shape[0] * jnp.sum(kmask, dtype=t.dtype))


@jax.jit
def _report(p: _Problem, t, kmask, temperature, t0, penalty):
    """At times `t`: the loss, the held-out training accuracy (hard min over the offsets,
    argmin over the classes) and the median own-class distance (soft-min; the default
    temperature). One compilation for the three."""
    t = jnp.where(kmask, t, 0.5)
    soft = _per_primitive(p, t)
    hard = _per_primitive(p, t, hard=True)
    nk = jnp.sum(kmask, dtype=soft.dtype)  # the count as a float: strict promotion
    d_soft = jnp.sum(jnp.where(kmask, soft, 0.0), axis=-1) / nk
    d_hard = jnp.sum(jnp.where(kmask, hard, 0.0), axis=-1) / nk
    shift = jnp.where(kmask, (t - t0) / DISPLACEMENT_SCALE, 0.0)
    loss = _cross_entropy(d_soft, p.loss_valid, temperature) + penalty * jnp.sum(shift * shift) / (
        t.shape[0] * nk
    )
    right = jnp.argmin(d_hard, axis=-1) == jnp.arange(d_hard.shape[0])[:, None]
    accuracy = jnp.sum(right & p.loss_valid) / jnp.sum(p.loss_valid)
    median = jnp.nanmedian(jnp.where(p.loss_valid, _own(d_soft), jnp.nan))
    return loss, accuracy, median


# --- the coordinate search on the sample grid -----------------------------------------------

TABLE_CHUNK = 16
"""Grid times per evaluation of the distance table (bounds the memory)."""

_table_chunk = jax.jit(_per_primitive)


def _table(p: _Problem, grid: np.ndarray) -> Float[Array, "C L C U"]:
    """`_per_primitive` with every class's primitive at each of the grid times `U`."""
    c = p.x.shape[0]
    parts = []
    for a in range(0, grid.size, TABLE_CHUNK):
        chunk = grid[a : a + TABLE_CHUNK]
        padded = np.pad(chunk, (0, TABLE_CHUNK - chunk.size), constant_values=0.5)
        part = _table_chunk(p, jnp.asarray(np.broadcast_to(padded, (c, TABLE_CHUNK))))
        parts.append(part[..., : chunk.size])
    return jnp.concatenate(parts, axis=-1)


@functools.partial(jax.jit, static_argnames="sweeps")
def _sweep(p: _Problem, t, anchor, k, kmask, table, grid, temperature, penalty, gap, sweeps):
    """Coordinate search: each active primitive `(c, j)` in turn moves to the grid time
    (or stays) that lowers the loss most with the others fixed, `sweeps` passes. Exact
    for the loss (a primitive's distances depend on its own time only, `table`), so one
    move costs a cross-entropy per grid time, no statistics. Times stay `gap` apart."""
    cur = _per_primitive(p, jnp.where(kmask, t, 0.5))  # (C, L, C', K)
    n_c, n_k = t.shape
    nk = jnp.sum(kmask, dtype=t.dtype)
    scale = penalty / (n_c * nk * DISPLACEMENT_SCALE**2)

    def body(i, state):
        t, cur = state
        c, j = (i // k) % n_c, i % k  # the active primitives only
        dsum = jnp.sum(jnp.where(kmask, cur, 0.0), axis=-1)  # (C, L, C')
        cand = (dsum[:, :, c] - cur[:, :, c, j])[..., None] + table[:, :, c, :]  # (C, L, U)
        column = jnp.arange(n_c)[None, None, :, None] == c
        d = jnp.where(column, cand[:, :, None, :], dsum[..., None]) / nk  # (C, L, C', U)
        total = _cross_entropy(d, p.loss_valid, temperature) + scale * (grid - anchor[c, j]) ** 2
        others = kmask & (jnp.arange(n_k) != j)
        clash = jnp.any(others[:, None] & (jnp.abs(grid[None, :] - t[c][:, None]) < gap), axis=0)
        total = jnp.where(clash, jnp.inf, total)
        now = (
            _cross_entropy(dsum / nk, p.loss_valid, temperature)
            + scale * (t[c, j] - anchor[c, j]) ** 2
        )
        best = jnp.argmin(total)
        move = total[best] < now
        t = t.at[c, j].set(jnp.where(move, grid[best], t[c, j]))
        cur = cur.at[:, :, c, j].set(jnp.where(move, table[:, :, c, best], cur[:, :, c, j]))
        return t, cur

    t, _ = jax.lax.fori_loop(0, sweeps * n_c * k, body, (t, cur))
    return t


# --- the parametrisation and the solve -------------------------------------------------------


def _to_times(a: Float[Array, "C gaps"], k, gap) -> Float[Array, "C gaps-1"]:
    """Ordered times `(C, K)` from gap logits `(C, K + 1)` (slots past k: 0.5, ignored)."""
    slots = a.shape[-1]
    active = jnp.arange(slots) <= k
    z = jnp.where(active, a, -jnp.inf)
    z = z - jax.lax.stop_gradient(jnp.max(z, axis=-1, keepdims=True))
    e = jnp.where(active, jnp.exp(z), 0.0)
    gaps = gap + (1.0 - (k + 1) * gap) * e / jnp.sum(e, axis=-1, keepdims=True)
    t = jnp.cumsum(gaps, axis=-1)[:, :-1]
    return jnp.where(jnp.arange(slots - 1) < k, t, 0.5)


def _to_logits(t0: np.ndarray, k: int, gap: float) -> np.ndarray:
    """Gap logits `(C, K + 1)` of sorted times `t0[:, :k]` (gaps narrower than `gap` plus
    a hundredth of it are widened to that first)."""
    c, kk = t0.shape
    out = np.zeros((c, kk + 1))
    knots = np.concatenate([np.zeros((c, 1)), t0[:, :k], np.ones((c, 1))], axis=1)
    free = np.maximum(np.diff(knots, axis=1) - gap, 0.01 * gap)
    out[:, : k + 1] = np.log(free / free.sum(axis=1, keepdims=True))
    return out


@eqx.filter_jit
def _solve(a0, p: _Problem, k, kmask, temperature, t0, penalty, gap, solver, max_steps):
    def fn(a, _):
        return _loss(_to_times(a, k, gap), p, kmask, temperature, t0, penalty)

    sol = optx.minimise(fn, solver, a0, max_steps=max_steps, throw=False)
    return sol.value, sol.stats["num_steps"]


def learn_times(
    train, weight, codes, times_per_k, offsets, period, shrinkage, var_floor, options: Learned
) -> tuple[np.ndarray, LearnInfo]:
    """Learnt `times_per_k` `(C, K, K)` from the start `times_per_k` (row k - 1 the k-set of
    every class, NaN past k) for the padded training set `train` `(C, R, N, D)`, `weight`
    `(C, R)` and group `codes` `(C, R)` (`_group_codes`); the other arguments as
    `_model._build` uses them."""
    c, kk, _ = times_per_k.shape
    n = np.shape(train)[2]
    p = _problem(
        train,
        weight,
        np.asarray(codes),
        offsets,
        period,
        shrinkage,
        var_floor,
        options.softmin,
        options.max_reps,
    )
    gap = GAP_SAMPLES / (n - 1)
    grid = np.arange(1, n - 1) / (n - 1)
    table = _table(p, grid) if options.sweeps else None
    solver = optx.BFGS(rtol=options.rtol, atol=options.atol)
    penalty = jnp.asarray(float(options.penalty))
    out = np.full((c, kk, kk), np.nan)
    rows = {f: np.zeros(kk) for f in LearnInfo.__dataclass_fields__}
    for k in range(1, kk + 1):
        t0 = np.sort(np.asarray(times_per_k, float)[:, k - 1, :k], axis=1)
        t0 = np.pad(t0, ((0, 0), (0, kk - k)), constant_values=0.5)
        kmask = jnp.arange(kk) < k
        ts = _to_times(jnp.asarray(_to_logits(t0, k, gap)), k, gap)  # the start, widened
        t0j = jnp.asarray(t0)
        temp = float(options.temperature or _report(p, ts, kmask, 1.0, t0j, penalty)[2])
        temp = temp if np.isfinite(temp) and temp > 0 else 1.0
        anchor = t0
        t1 = ts
        if table is not None:
            swept = np.asarray(
                _sweep(
                    p,
                    ts,
                    t0j,
                    jnp.asarray(k),
                    kmask,
                    table,
                    jnp.asarray(grid),
                    jnp.asarray(temp),
                    penalty,
                    gap,
                    int(options.sweeps),
                )
            )
            order = np.argsort(np.where(np.asarray(kmask), swept, 2.0), axis=1)
            anchor = np.take_along_axis(t0, order, 1)  # each time keeps its anchor
            t1 = _to_times(
                jnp.asarray(_to_logits(np.take_along_axis(swept, order, 1), k, gap)), k, gap
            )
        a = jnp.asarray(_to_logits(np.asarray(t1), k, gap))
        steps = 0
        if options.max_steps:
            a, steps = _solve(
                a,
                p,
                jnp.asarray(k),
                kmask,
                jnp.asarray(temp),
                jnp.asarray(anchor),
                penalty,
                gap,
                solver,
                options.max_steps,
            )
        t1 = _to_times(a, k, gap)
        loss0, acc0, _ = (float(v) for v in _report(p, ts, kmask, temp, t0j, penalty))
        loss1, acc1, _ = (
            float(v) for v in _report(p, t1, kmask, temp, jnp.asarray(anchor), penalty)
        )
        keep = not (np.isfinite(loss1) and loss1 <= loss0) or (options.guard and acc1 < acc0)
        learnt = t0[:, :k] if keep else np.asarray(t1)[:, :k]
        out[:, k - 1, :k] = learnt
        shift = float(np.mean(np.abs(learnt - (t0 if keep else anchor)[:, :k])))
        for f, v in (
            ("loss_start", loss0),
            ("loss_end", loss1),
            ("accuracy_start", acc0),
            ("accuracy_end", acc1),
            ("temperature", temp),
            ("steps", int(steps)),
            ("kept_start", keep),
            ("shift", shift),
        ):
            rows[f][k - 1] = v
    rows["steps"] = rows["steps"].astype(int)
    rows["kept_start"] = rows["kept_start"].astype(bool)
    return out, LearnInfo(**rows)


def check_learned(method) -> "Learned | None":
    """The `Learned` options of a `fit` method argument, or None for another method."""
    if isinstance(method, Learned):
        return method
    if isinstance(method, str) and method == "learned":
        return Learned()
    return None
