"""Recognising gestures from their primitives (beyond the paper).

A `PrimitiveModel` holds, for every gesture class `c`, the primitive times
`t_ck` placed by `gesture_prims.find_primitives` on the class's mean trajectory,
and the mean `mu_ck` and covariance `S_ck` of the training repetitions at those
times (each repetition evaluated at `t_ck` by the natural cubic spline through
its N samples, so `mu_ck = m~(t_ck)`, the `mean_curve`). The covariance is
regularised so that a handful of repetitions suffices:

    S_reg = (1 - s) S + s diag(S) + min_std^2 I          (s = `shrinkage`)

The distance of a new repetition `x` (resampled to the same N samples) to class
`c` is the mean over the class's k primitives of the smallest squared
Mahalanobis distance within a time tolerance `tau` around each primitive:

    d_c(x) = (1/k) sum_k min_{|dt| <= tau} (x(t_ck + dt) - mu_ck)^T S_reg^-1 (...)

with `dt` on a grid of `n_offsets` values in `[-tau, tau]` and `x(t)` the
natural cubic spline through the repetition's samples (times clipped to
[0, 1]).

Periodic angles. Azimuth and twist are angles about an axis: the kinematics
unwraps them over a whole recording, so two repetitions of one gesture can
differ by a multiple of 360 degrees (on Kinect data, where the twist is
ill-defined with a straight elbow, by up to 720). For the angles with a
`period`, means are circular means, deviations are wrapped into
`[-period/2, period/2)` before any covariance or distance, and the mean
trajectory given to `find_primitives` is the circular mean unwrapped along
time. Without it, a 360-degree offset is a distance of 360 degrees.

A repetition of class `c` gives `d_c` near `D = 4` (chi-square with D degrees
of freedom per primitive, for a perfect Gaussian model); the classification is
`argmin_c d_c`.

"None of these": class `c` rejects a repetition whose `d_c` exceeds its
threshold, `reject_scale` times the `reject_quantile` quantile of held-out
own-class distances of the training repetitions: with `groups` (subjects), each
subject's repetitions scored against the class model of the other subjects
(what a new user looks like to the model), else leave-one-repetition-out, with
the primitive times held fixed. The answer is the nearest class unless that
class rejects it.

Confidence: `1 - d_best / d_second` in [0, 1], 0 for a tie between two classes, near 1
when the second class is much farther.

The full-trajectory baseline (`fit_trajectory`) is the same model with every
one of the N samples as a "primitive": Mahalanobis over the whole resampled
trajectory.

Everything numeric is jitted and batched: repetitions (`lax.map` in chunks),
classes and primitives are array axes; the k primitives sit in a fixed number
of slots with a mask, so one compiled function serves every k.
"""

import typing
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from typing import Literal, get_args

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .. import (
    _jax,  # noqa: F401  (float64)
    kinematics,
)
from .._criterion import DEFAULT_WEIGHTS, sample_grid
from .._errors import InputError
from .._methods import Gradient, MethodName, SolverName
from .._primitives import find_primitives
from .._spline import Boundary, cubic_spline
from .._stats import DENSITIES, DensityKind, density_weights
from .._validate import as_array, check_int, float_array
from ._learn import Learned, _group_codes, check_learned, learn_times
from ._neighbours import NeighbourModel, held_out_neighbour_scores, neighbour_scores

Labels = Sequence[str] | np.ndarray
"""Class names or subjects, one per repetition `(M,)`: a sequence of str or an array."""

RecognitionMethod = Literal[MethodName, "uniform", "learned"]
"""Placements of the recognition models: every method of `find_primitives`, uniform
times, and learned times (`gesture_prims.recognition._learn`)."""
METHODS: tuple[str, ...] = get_args(RecognitionMethod)
BATCH = 32
"""Repetitions scored per vmapped chunk inside `lax.map` (bounds the memory)."""
ROWS_STEP = 32
"""The training repetitions of a class are padded to a multiple of this."""


def _bucket_rows(x: np.ndarray | Array) -> np.ndarray | Array:
    """`x` `(M, ...)` padded with copies of its last row to the next power of two rows (at
    least `BATCH`): the test sets of an experiment's folds, a few repetitions apart,
    share one compiled scoring program (a compile costs seconds, a padded row
    microseconds)."""
    m = max(BATCH, 1 << max(int(x.shape[0]) - 1, 0).bit_length())
    if not 0 < len(x) < m:
        return x
    return np.concatenate([x, np.repeat(x[-1:], m - len(x), axis=0)])


@dataclass(frozen=True)
class Recognition:
    """What `PrimitiveModel.classify` says about `M` repetitions.

    - `labels`: `(M,)` str, the nearest class, or the model's `none_label` where that
      class rejects the repetition.
    - `best`: `(M,)` str, the nearest class regardless of rejection.
    - `confidence`: `(M,)` in [0, 1], `1 - d_best / d_second` (1 with one class).
    - `accepted`: `(M,)` bool, False where the answer is "none of these".
    - `scores`: `(M, C)` the distance `d_c` to every class (`PrimitiveModel.classes`
      order), mean squared Mahalanobis distance per primitive (dimensionless).
    """

    labels: np.ndarray
    best: np.ndarray
    confidence: np.ndarray
    accepted: np.ndarray
    scores: np.ndarray


# --- numerical core (jit) ----------------------------------------------------------------


def spline_basis(n: int, t: Float[Array, " P"], dtype=jnp.float64) -> Float[Array, "P N"]:
    """`(P, N)`: the natural cubic spline on `t_j = j / (N - 1)` is linear in its N sample
    values, so its values at `t` are this matrix times them (column j: the spline of
    the j-th unit vector)."""
    return cubic_spline(sample_grid(n, dtype), jnp.eye(n, dtype=dtype), t, boundary="natural")


def _spline_at(x: Float[Array, "N D"], t: Float[Array, " P"]) -> Float[Array, "P D"]:
    """One resampled repetition at continuous times `t` in [0, 1]: the natural cubic spline
    through its N samples on `t_j = j / (N - 1)` (`mean_curve`'s interpolation). As a
    product with `spline_basis`, which vmapped over repetitions at shared times is
    computed once: one small matrix product per repetition, not a spline solve."""
    return spline_basis(x.shape[0], t, x.dtype) @ x


def _filled(times: Float[Array, "C K"], mask: Bool[Array, "C K"]) -> Float[Array, "C K"]:
    return jnp.where(mask, times, 0.5)


def _window(times, mask, offsets) -> Float[Array, "C K O"]:
    """The query times `t_ck + dt_o`, clipped to [0, 1]."""
    return jnp.clip(_filled(times, mask)[:, :, None] + offsets, 0.0, 1.0)


def _wrap(d, period: Float[Array, "*#P"]):  # (D,), or (D, 1) against (D, P) in DTW
    """Differences `d` (..., D) with the periodic angles wrapped into [-period/2, period/2)."""
    safe = jnp.where(period > 0, period, 1.0)
    return jnp.where(period > 0, d - safe * jnp.floor(d / safe + 0.5), d)


def _moments(y: Float[Array, "C R K D"], w: Float[Array, "C H R"], period: Float[Array, " D"]):
    """Weighted mean `(C, H, K, D)` and covariance (ddof = 1) `(C, H, K, D, D)` of the
    repetitions `y` for each of `H` weight vectors per class (0/1 weights: subsets);
    circular mean and wrapped deviations for the angles with a period > 0."""
    n = jnp.sum(w, axis=-1)  # (C, H)
    safe = jnp.maximum(n, 1.0)[..., None, None]
    scale = 2.0 * jnp.pi / jnp.where(period > 0, period, 1.0)
    linear = jnp.einsum("chr,crkd->chkd", w, y) / safe
    sin = jnp.einsum("chr,crkd->chkd", w, jnp.sin(y * scale))
    cos = jnp.einsum("chr,crkd->chkd", w, jnp.cos(y * scale))
    mean = jnp.where(period > 0, jnp.arctan2(sin, cos) / scale, linear)
    dev = _wrap(y[:, None] - mean[:, :, None], period)  # (C, H, R, K, D)
    cov = jnp.einsum("chr,chrki,chrkj->chkij", w, dev, dev)
    cov = cov / jnp.maximum(n - 1.0, 1.0)[..., None, None, None]
    return mean, cov, n


def _precision(cov: Float[Array, "... D D"], shrinkage, var_floor) -> Float[Array, "... D D"]:
    """Inverse of `(1 - s) S + s diag(S) + var_floor I`."""
    d = cov.shape[-1]
    eye = jnp.eye(d, dtype=cov.dtype)
    diag = jnp.diagonal(cov, axis1=-2, axis2=-1)[..., None, :] * eye
    reg = (1.0 - shrinkage) * cov + shrinkage * diag + var_floor * eye
    return jnp.linalg.inv(reg)


def _distance(y, mean, prec, mask, period):
    """`y` `(C, K, O, D)` -> the masked mean over k of the min over o of the squared
    Mahalanobis distance to `(mean (C, K, D), prec (C, K, D, D))`: `(C,)`."""
    dev = _wrap(y - mean[:, :, None, :], period)
    r2 = jnp.einsum("ckoi,ckij,ckoj->cko", dev, prec, dev)
    best = jnp.min(r2, axis=-1)
    k = jnp.maximum(jnp.sum(mask, axis=-1), 1).astype(best.dtype)  # the count, cast
    return jnp.sum(jnp.where(mask, best, 0.0), axis=-1) / k


@jax.jit
def _scores(
    x: Float[Array, "M N D"],
    times: Float[Array, "C K"],
    mask: Bool[Array, "C K"],
    mean: Float[Array, "C K D"],
    prec: Float[Array, "C K D D"],
    offsets: Float[Array, " O"],
    period: Float[Array, " D"],
) -> Float[Array, "M C"]:
    tq = _window(times, mask, offsets)
    c, k, o = tq.shape

    def one(rep):
        y = _spline_at(rep, tq.reshape(-1)).reshape(c, k, o, -1)
        return _distance(y, mean, prec, mask, period)

    return jax.lax.map(one, x, batch_size=BATCH)


@jax.jit
def _class_stats(train, weight, times, mask, shrinkage, var_floor, period):
    """Mean `(C, K, D)` and precision `(C, K, D, D)` at the primitive times."""
    t = _filled(times, mask)
    y = jax.vmap(lambda reps, tc: jax.vmap(lambda r: _spline_at(r, tc))(reps))(train, t)
    mean, cov, _ = _moments(y, weight[:, None, :], period)
    return mean[:, 0], _precision(cov[:, 0], shrinkage, var_floor)


@jax.jit
def _pooled_covariance(train, weight, times, mask, period):
    """`(C, K, D, D)`: at each class's primitive times, the within-class covariance pooled
    over every class (each class's repetitions about their own mean, sum of scatters /
    (sum n_c - C)): one metric in which the classes are compared, rather than each
    class's own (under which a broad class is near everything)."""
    t = _filled(times, mask)
    at = jax.vmap(lambda reps, tc: jax.vmap(lambda x: _spline_at(x, tc))(reps), in_axes=(0, None))

    def at_times(tc):  # every class at one class's times: (C, R, K, D) -> (K, D, D)
        _, cov, n = _moments(at(train, tc), weight[:, None, :], period)
        scatter = jnp.einsum("c,ckij->kij", jnp.maximum(n[:, 0] - 1.0, 0.0), cov[:, 0])
        return scatter / jnp.maximum(jnp.sum(n[:, 0]) - train.shape[0], 1.0)

    return jax.lax.map(at_times, t)


def _class_metric(
    train, weight, times, mask, shrinkage, var_floor, period, metric=None, pooled=None
):
    """The class statistics at the primitive times (`_class_stats`: mean `(C, K, D)`,
    precision `(C, K, D, D)`) and, with a `metric`, the `(C, K, D, D)` Cholesky factor of
    the nearest-repetition metric: the class's own precision (``"class"``) or the
    regularised inverse of the pooled covariance (``"pooled"``; `pooled`, or
    `_pooled_covariance` of the repetitions with `weight` > 0); None without `metric`."""
    mean, prec = _class_stats(train, weight, times, mask, shrinkage, var_floor, period)
    if metric is None:
        return mean, prec, None
    metric_prec = prec
    if metric == "pooled":
        if pooled is None:
            pooled = _pooled_covariance(train, weight, times, mask, period)
        metric_prec = _precision(pooled, shrinkage, var_floor)
    return mean, prec, jnp.linalg.cholesky(metric_prec)


def _held_out_scores(train, weight, fold, times, mask, offsets, shrinkage, var_floor, period):
    """`(C, R)`: each training repetition's distance to its own class's model fitted
    without its fold (NaN for padding, or where fewer than 2 repetitions remain)."""
    n_folds = int(np.max(np.asarray(fold))) + 1
    return _held_out_jit(
        train, weight, fold, times, mask, offsets, shrinkage, var_floor, period, max(n_folds, 1)
    )


@partial(jax.jit, static_argnames="n_folds")
def _held_out_jit(
    train, weight, fold, times, mask, offsets, shrinkage, var_floor, period, n_folds: int
):
    # one model per (class, fold left out), `n_folds` of them, one fold at a time: the
    # memory is that of one model per class, not of one per repetition
    t = _filled(times, mask)
    tq = _window(times, mask, offsets)
    c, k, o = tq.shape
    r = train.shape[1]
    at = jax.vmap(lambda reps, tc: jax.vmap(lambda x: _spline_at(x, tc))(reps))
    y0 = at(train, t)  # (C, R, K, D)
    yq = at(train, tq.reshape(c, -1)).reshape(train.shape[:2] + (k, o, -1))  # (C, R, K, O, D)

    def without(g):
        kept = (fold != g).astype(weight.dtype)  # the folds kept, as 1.0 / 0.0
        mean, cov, n = _moments(y0, (weight * kept)[:, None, :], period)
        return mean[:, 0], _precision(cov[:, 0], shrinkage, var_floor), n[:, 0]

    mean, prec, n = jax.lax.map(without, jnp.arange(n_folds))  # (G, C, ...)
    g = jnp.clip(fold, 0, n_folds - 1)  # (C, R)

    def one(index):
        ci, ri = index // r, index % r
        gi = g[ci, ri]
        return _distance(
            yq[ci, ri][None], mean[gi, ci][None], prec[gi, ci][None], mask[ci][None], period
        )[0]

    d = jax.lax.map(one, jnp.arange(c * r), batch_size=BATCH).reshape(c, r)
    left = n[g, jnp.arange(c)[:, None]]  # repetitions left in each one's model
    return jnp.where((weight > 0) & (left >= 2), d, jnp.nan)


# --- the model ----------------------------------------------------------------------------


class PrimitiveModel(eqx.Module):
    """One Gaussian model per gesture class at its primitive times (see the module doc).

    - `classes`: the `C` class names, in order of first appearance in the training labels.
    - `times`: `(C, K)` primitive times in (0, 1) (NaN in unused slots), `mask` `(C, K)`.
    - `mean`: `(C, K, D)` degrees, `prec`: `(C, K, D, D)` 1/degrees^2, the regularised
      inverse covariance at each primitive.
    - `threshold`: `(C,)` reject threshold on `d_c` (inf: never reject).
    - `offsets`: `(O,)` the time offsets searched around each primitive, normalised time.
    - `period`: `(D,)` degrees, the period of each angle (0: not periodic).
    - `train`: `(C, R, N, D)` degrees, the training repetitions per class (padded),
      `train_weight` `(C, R)` 1 for real repetitions, `train_fold` `(C, R)` their
      calibration fold; kept so that `at_k` and `with_tolerance` can rebuild;
      `train_subject` `(C, R)` the index of each one's subject among the sorted `groups`
      of `fit` (-1: padding, or fitted without groups), which `select_neighbours` deals
      into folds.
    - `times_per_k`: `(C, K_max, K_max)` row k - 1 the k-primitive set of every class
      (`Primitives.times_per_k`); None for the full-trajectory model.
    - `error_curve`: `(C, K_max + 1)` the placement's total error E, or None.
    - `n_primitives`, `method`, `density`, `tolerance`, `shrinkage`, `min_std`,
      `reject_quantile`, `reject_scale`, `none_label`: the settings it was built with.
    - `neighbours`: 0 for the Gaussian class model; n >= 1: `d_c` is the mean distance
      to the n nearest training repetitions of the class at its primitives
      (`_neighbours.py`), in the metric `metric` (``"pooled"``: the within-class
      covariance pooled over the classes; ``"class"``: each class's own, `prec`),
      whose Cholesky factor is `chol` `(C, K, D, D)` (None for the Gaussian model).
    """

    classes: tuple[str, ...] = eqx.field(static=True)
    times: Float[Array, "C K"]
    mask: Bool[Array, "C K"]
    mean: Float[Array, "C K D"]
    prec: Float[Array, "C K D D"]
    threshold: Float[Array, " C"]
    offsets: Float[Array, " O"]
    period: Float[Array, " D"]
    train: Float[Array, "C R N D"]
    train_weight: Float[Array, "C R"]
    train_fold: Int[Array, "C R"]
    times_per_k: Float[Array, "C Kmax Kmax"] | None
    error_curve: Float[Array, "C Kmax+1"] | None
    n_primitives: int = eqx.field(static=True)
    method: str = eqx.field(static=True)
    density: str = eqx.field(static=True)
    tolerance: float = eqx.field(static=True)
    shrinkage: float = eqx.field(static=True)
    min_std: float = eqx.field(static=True)
    reject_quantile: float = eqx.field(static=True)
    reject_scale: float = eqx.field(static=True)
    none_label: str = eqx.field(static=True)
    neighbours: int = eqx.field(static=True, default=0)
    metric: str = eqx.field(static=True, default="pooled")
    chol: Float[Array, "C K D D"] | None = None
    train_subject: Int[Array, "C R"] | None = None

    @property
    def n_samples(self) -> int:
        """N, the samples per repetition the model expects."""
        return int(self.train.shape[2])

    @property
    def n_angles(self) -> int:
        """D, the angles per sample the model expects."""
        return int(self.train.shape[-1])

    def _neighbour_model(self) -> NeighbourModel:
        """The arrays of the nearest-repetition distances (a model with `neighbours`)."""
        if self.chol is None:
            raise InputError("the model has no nearest-repetition metric (neighbours = 0)")
        return NeighbourModel(
            self.times,
            self.mask,
            self.mean,
            self.chol,
            self.train,
            self.train_weight,
            self.period,
        )

    def scores(self, x: Float[ArrayLike, "M N D"] | Float[ArrayLike, "N D"]) -> np.ndarray:
        """Distances `d_c` of repetitions to every class.

        **Arguments:** `x`: `(M, N, D)` (or one `(N, D)`) repetitions resampled like the
        training data, degrees.

        **Returns:** `(M, C)` (or `(C,)`), mean squared Mahalanobis distance per
        primitive, dimensionless; columns in `classes` order.
        """
        x, single = self._check(x)
        m, x = len(x), _bucket_rows(x)
        if self.neighbours:
            out = np.asarray(
                neighbour_scores(jnp.asarray(x), self._neighbour_model(), n=self.neighbours)
            )
        else:
            out = np.asarray(
                _scores(
                    jnp.asarray(x),
                    self.times,
                    self.mask,
                    self.mean,
                    self.prec,
                    self.offsets,
                    self.period,
                )
            )
        out = out[:m]
        return out[0] if single else out

    def classify(self, x: Float[ArrayLike, "M N D"]) -> Recognition:
        """Nearest class, confidence and "none of these" for `(M, N, D)` repetitions."""
        return recognition_from_scores(
            self.scores(np.asarray(x).reshape((-1,) + np.shape(x)[-2:])),
            self.classes,
            np.asarray(self.threshold),
            self.none_label,
        )

    def predict(self, x: Float[ArrayLike, "M N D"], reject: bool = False) -> np.ndarray:
        """`(M,)` class names of `(M, N, D)` repetitions; with `reject`, `none_label`
        where the nearest class rejects the repetition."""
        rec = self.classify(x)
        return rec.labels if reject else rec.best

    def at_k(self, k: int, calibrate: bool = True) -> "PrimitiveModel":
        """The same model using every class's k-primitive set (`times_per_k` row k - 1),
        with statistics and thresholds recomputed; `1 <= k <= n_primitives`.
        `calibrate=False` skips the reject thresholds (inf: never reject), the costly part
        where only the nearest class is asked for."""
        if self.times_per_k is None:
            raise InputError("at_k: the full-trajectory model has no primitive sets")
        kmax = self.times_per_k.shape[-1]
        if int(k) != k or not 1 <= k <= kmax:
            raise InputError(f"k: expected an integer from 1 to {kmax}, got {k!r}")
        times = np.asarray(self.times_per_k)[:, int(k) - 1]
        return _build(self, times, self.offsets, calibrate, n_primitives=int(k))

    def with_neighbours(
        self,
        neighbours: int,
        calibrate: bool = True,
        metric: str | None = None,
        shrinkage: float | None = None,
    ) -> "PrimitiveModel":
        """The same primitives scored by the `neighbours` nearest training repetitions
        of each class (0: the Gaussian model) in `metric` (None: this model's; see
        `fit`), its covariances shrunk by `shrinkage` (None: this model's; it changes
        `prec` too); thresholds recalibrated (`calibrate=False`: none, as for `at_k`).
        `select_neighbours` chooses `neighbours` and `shrinkage` on the training
        subjects."""
        if self.times_per_k is None:
            raise InputError("with_neighbours: the full-trajectory model has no primitives")
        n = _check_neighbours(neighbours, self.train_weight)
        metric = self.metric if metric is None else _check_metric(metric)
        changes = {"neighbours": n, "metric": metric}
        if shrinkage is not None:
            changes["shrinkage"] = float(_check_shrinkage(shrinkage))
        return _build(self, np.asarray(self.times), np.asarray(self.offsets), calibrate, **changes)

    def with_tolerance(self, tolerance: float, n_offsets: int = 11) -> "PrimitiveModel":
        """The same model with another time tolerance (thresholds recalibrated)."""
        offsets = _offsets(tolerance, n_offsets)
        return _build(self, np.asarray(self.times), offsets, tolerance=float(tolerance))

    def _check(self, x):
        x = float_array("X", x, 2, "(M, N, D)")
        single = x.ndim == 2
        if single:
            x = x[None]
        n, d = self.train.shape[2:]
        if x.ndim != 3 or x.shape[1:] != (n, d):
            raise InputError(
                f"X: expected repetitions of shape (M, {n}, {d}) resampled like "
                f"the training data, got shape {x.shape}"
            )
        return x, single


def recognition_from_scores(
    scores: np.ndarray,
    classes: Sequence[str],
    threshold: np.ndarray | None = None,
    none_label: str = "none",
) -> Recognition:
    """Labels, confidence and rejection from a `(M, C)` distance matrix (smaller is nearer).

    `threshold` `(C,)` rejects where the nearest class's distance exceeds its entry (None:
    never). Used by every classifier of this module, so the baselines answer alike.
    """
    s = as_array("scores", scores, "(M, C)")
    if s.ndim != 2 or s.dtype.kind not in "fiu":
        raise InputError(
            f"scores: expected a real distance matrix of shape (M, C), one column "
            f"per class, got shape {s.shape}, dtype {s.dtype}"
        )
    s = s.astype(float)
    if isinstance(classes, str):
        raise InputError(
            f"classes: expected a sequence of C = {s.shape[1]} class names, got "
            f"the string {classes!r}"
        )
    names = np.asarray(list(classes))
    if names.shape != (s.shape[1],):
        raise InputError(
            f"classes: expected one class name per column of scores "
            f"(C = {s.shape[1]}), got {names.size}"
        )
    order = np.argsort(s, axis=1)
    best = order[:, 0]
    d1 = s[np.arange(len(s)), best]
    if s.shape[1] > 1:
        d2 = s[np.arange(len(s)), order[:, 1]]
        with np.errstate(divide="ignore", invalid="ignore"):
            conf = np.where(d2 > 0, 1.0 - d1 / d2, 0.0)
    else:
        conf = np.ones(len(s))
    accepted = np.ones(len(s), bool) if threshold is None else d1 <= np.asarray(threshold)[best]
    labels = np.where(accepted, names[best], none_label)
    return Recognition(
        labels=labels,
        best=names[best],
        confidence=np.clip(conf, 0.0, 1.0),
        accepted=accepted,
        scores=s,
    )


def _offsets(tolerance: float, n_offsets: int) -> np.ndarray:
    if not (np.isfinite(tolerance) and 0 <= tolerance < 0.5):
        raise InputError(f"tolerance: expected a normalised time in [0, 0.5), got {tolerance!r}")
    if int(n_offsets) != n_offsets or n_offsets < 1:
        raise InputError(f"n_offsets: expected a positive integer, got {n_offsets!r}")
    if tolerance == 0 or n_offsets == 1:
        return np.zeros(1)
    return np.linspace(-tolerance, tolerance, int(n_offsets) + 1 - int(n_offsets) % 2)


def _group_classes(x: np.ndarray, labels, groups):
    """Pad the repetitions of each class to one array: `(C, R, N, D)`, weights, folds
    (per class), subjects (the index of each repetition's group among the sorted
    groups, the same in every class; -1 for padding or without `groups`)."""
    labels = [str(v) for v in np.asarray(labels).reshape(-1).tolist()]
    if len(labels) != x.shape[0]:
        raise InputError(
            f"labels: expected one label per repetition ({x.shape[0]}), got {len(labels)}"
        )
    classes = tuple(dict.fromkeys(labels))
    if groups is not None:
        groups = [str(g) for g in np.asarray(groups).reshape(-1).tolist()]
        if len(groups) != len(labels):
            raise InputError(
                f"groups: expected one group (subject) per repetition "
                f"({len(labels)}), got {len(groups)}"
            )
    members = [[i for i, v in enumerate(labels) if v == c] for c in classes]
    for c, idx in zip(classes, members, strict=True):
        if len(idx) < 2:
            raise InputError(
                f"labels: class {c!r} has {len(idx)} repetition; at least 2 are "
                "needed for a covariance"
            )
    # padded to a multiple of ROWS_STEP (weight 0): the folds of an experiment, whose
    # training sets differ by a few repetitions, share their compiled programs
    r = ROWS_STEP * -(-max(len(idx) for idx in members) // ROWS_STEP)
    train = np.empty((len(classes), r) + x.shape[1:])
    weight = np.zeros((len(classes), r))
    fold = np.full((len(classes), r), -1, np.int64)
    subject = np.full((len(classes), r), -1, np.int64)
    index = {g: j for j, g in enumerate(sorted(set(groups or [])))}
    for ci, idx in enumerate(members):
        train[ci] = x[idx[0]]
        train[ci, : len(idx)] = x[idx]
        weight[ci, : len(idx)] = 1.0
        own = [groups[i] for i in idx] if groups is not None else []
        subject[ci, : len(own)] = [index[g] for g in own]
        if len(set(own)) >= 2:  # leave one subject out
            codes = {g: j for j, g in enumerate(dict.fromkeys(own))}
            fold[ci, : len(idx)] = [codes[g] for g in own]
        else:  # leave one repetition out
            fold[ci, : len(idx)] = np.arange(len(idx))
    return classes, train, weight, fold, subject


def _build(
    base: PrimitiveModel,
    times: np.ndarray,
    offsets: Float[ArrayLike, " O"],
    calibrate: bool = True,
    **changes,
):
    """`base` with new primitive times / offsets: statistics and thresholds recomputed
    (thresholds inf, never rejecting, without `calibrate` or with `reject_scale` inf)."""
    settings = {
        f: getattr(base, f)
        for f in (
            "n_primitives",
            "tolerance",
            "shrinkage",
            "min_std",
            "reject_quantile",
            "reject_scale",
            "neighbours",
            "metric",
        )
    }
    settings.update(changes)
    mask = ~np.isnan(times)
    var_floor = settings["min_std"] ** 2
    mean, prec, chol = _class_metric(
        base.train,
        base.train_weight,
        jnp.asarray(times),
        jnp.asarray(mask),
        settings["shrinkage"],
        var_floor,
        base.period,
        settings["metric"] if settings["neighbours"] else None,
    )
    if not calibrate or not np.isfinite(settings["reject_scale"]):
        threshold = np.full(base.train.shape[0], np.inf)
    elif chol is not None:  # nearest repetitions (neighbours >= 1: a metric was built)
        threshold = _quantile_thresholds(
            np.asarray(
                held_out_neighbour_scores(
                    NeighbourModel(
                        jnp.asarray(times),
                        jnp.asarray(mask),
                        mean,
                        chol,
                        base.train,
                        base.train_weight,
                        base.period,
                    ),
                    base.train_fold,
                    n=settings["neighbours"],
                )
            ),
            settings,
        )
    else:
        threshold = _thresholds(
            base.train,
            base.train_weight,
            base.train_fold,
            times,
            mask,
            offsets,
            base.period,
            settings,
        )
    return PrimitiveModel(
        classes=base.classes,
        times=jnp.asarray(times),
        mask=jnp.asarray(mask),
        mean=mean,
        prec=prec,
        threshold=jnp.asarray(threshold),
        offsets=jnp.asarray(offsets),
        period=base.period,
        train=base.train,
        train_weight=base.train_weight,
        train_fold=base.train_fold,
        train_subject=base.train_subject,
        times_per_k=base.times_per_k,
        error_curve=base.error_curve,
        method=base.method,
        density=base.density,
        none_label=base.none_label,
        chol=chol,
        **settings,
    )


def _thresholds(train, weight, fold, times, mask, offsets, period, settings) -> np.ndarray:
    held = np.asarray(
        _held_out_scores(
            jnp.asarray(train),
            jnp.asarray(weight),
            jnp.asarray(fold),
            jnp.asarray(times),
            jnp.asarray(mask),
            jnp.asarray(offsets),
            settings["shrinkage"],
            settings["min_std"] ** 2,
            period,
        )
    )
    return _quantile_thresholds(held, settings)


def _quantile_thresholds(held: np.ndarray, settings) -> np.ndarray:
    """`(C,)` `reject_scale` times the `reject_quantile` quantile of each class's finite
    held-out distances `held` `(C, R)` (inf: none, or never reject)."""
    q, scale = settings["reject_quantile"], settings["reject_scale"]
    out = np.full(held.shape[0], np.inf)
    if not np.isfinite(scale):
        return out
    for c in range(held.shape[0]):
        ok = held[c][np.isfinite(held[c])]
        if ok.size:
            out[c] = scale * float(np.quantile(ok, q))
    return out


METRICS = ("pooled", "class")
"""The metrics of the nearest-repetition distance (`fit`'s `metric`)."""


def _check_metric(metric) -> str:
    if metric not in METRICS:
        raise InputError(f"metric: expected one of {list(METRICS)}, got {metric!r}")
    return metric


def _check_neighbours(neighbours, weight) -> int:
    """`neighbours` checked: 0, or at most the fewest training repetitions of a class
    less one (the held-out calibration leaves a subject out)."""
    most = max(int(np.min(np.sum(np.asarray(weight) > 0, axis=1))) - 1, 1)
    return check_int("neighbours", neighbours, 0, most)


def _check_shrinkage(shrinkage):
    if not 0 <= shrinkage <= 1:
        raise InputError(f"shrinkage: expected a number in [0, 1], got {shrinkage!r}")
    return shrinkage


def _check_settings(
    method, density, shrinkage, min_std, reject_quantile, reject_scale, none_label, classes
):
    if method not in METHODS:
        raise InputError(f"method: expected one of {METHODS}, got {method!r}")
    if density not in DENSITIES:
        raise InputError(f"density: expected one of {DENSITIES}, got {density!r}")
    _check_shrinkage(shrinkage)
    if not (np.isfinite(min_std) and min_std >= 0):
        raise InputError(f"min_std: expected a standard deviation >= 0 degrees, got {min_std!r}")
    if not 0 < reject_quantile <= 1:
        raise InputError(f"reject_quantile: expected a number in (0, 1], got {reject_quantile!r}")
    if not reject_scale > 0:
        raise InputError(
            f"reject_scale: expected a positive number (inf: never reject), got {reject_scale!r}"
        )
    if none_label in classes:
        raise InputError(f"none_label: {none_label!r} is also a class name; choose another")


def _unpad(x, labels, groups):
    """`fit`'s input as repetitions `(M, N, D)`: `x` as it is, or a dataset's NaN-padded
    `X` `(G, R, N, D)` (`gesture_prims.io`) with `labels` one per gesture, unpadded to the
    repetitions present (gesture by gesture, in row order) with each one's label; `groups`
    then per row of `X` `(G, R)` (padding entries ignored) or per repetition present."""
    from .._stats import repetition_counts

    arr = as_array("X", x, "(M, N, D) or (G, R, N, D)")
    if arr.ndim != 4:
        return x, labels, groups
    repetition_counts(arr)  # NaN inside a repetition is an error; all NaN is padding
    g, r = arr.shape[:2]
    present = (
        ~np.all(np.isnan(arr), axis=(2, 3)) if arr.dtype.kind == "f" else np.ones((g, r), bool)
    )
    names = [str(v) for v in np.asarray(labels).reshape(-1).tolist()]
    if len(names) != g:
        raise InputError(
            f"labels: X of shape {arr.shape} is G = {g} padded gestures; "
            f"expected one label per gesture, got {len(names)}"
        )
    flat_labels = [names[gi] for gi in range(g) for _ in range(int(present[gi].sum()))]
    if groups is not None:
        ga = np.asarray(groups)
        if ga.shape == (g, r):
            groups = ga[present]
        elif ga.ndim != 1 or len(ga) != len(flat_labels):
            raise InputError(
                f"groups: expected one group per row of X {(g, r)} or per "
                f"repetition present ({len(flat_labels)}), got shape {ga.shape}"
            )
    return arr[present], flat_labels, groups


def _check_x(x) -> np.ndarray:
    x = float_array("X", x, 3, "(M, N, D)")
    if x.ndim != 3:
        raise InputError(
            f"X: expected resampled repetitions of shape (M, N, D), got shape {x.shape}"
        )
    if x.shape[1] < 4:
        raise InputError(f"X: expected at least N = 4 samples per repetition, got shape {x.shape}")
    return np.array(x, dtype=np.float64)


ARM_PERIODS = tuple(p or 0.0 for p in kinematics.limb_periods("right_arm", azimuth=True))
"""Periods of elevation, azimuth, twist, flexion, degrees (0: not periodic): (0, 360,
360, 0), `gesture_prims.kinematics.limb_periods` with the azimuth circular."""


def angle_periods(d: int) -> tuple[float, ...]:
    """The period of each of `d` angles: `ARM_PERIODS` per limb of 4 angles (legs have
    the same elevation, azimuth, twist, flexion: `kinematics.limb_angles`), none periodic
    where `d` is not a multiple of 4."""
    return ARM_PERIODS * (d // 4) if d % 4 == 0 and d > 0 else (0.0,) * d


def _periods(periods, d: int) -> np.ndarray:
    if periods is None:
        return np.asarray(angle_periods(d))
    p = np.asarray(periods, dtype=float)
    if p.shape != (d,) or not np.all(np.isfinite(p)) or np.any(p < 0):
        raise InputError(
            f"periods: expected {d} periods >= 0 degrees (0: not periodic), got "
            f"{np.asarray(periods).tolist()}"
        )
    return p


def _unwrap_time(mean: np.ndarray, period: np.ndarray) -> np.ndarray:
    """`(C, N, D)` circular means made continuous along the samples (for the placement)."""
    out = mean.copy()
    for d in np.flatnonzero(period > 0):
        out[..., d] = np.unwrap(mean[..., d], period=period[d], axis=-1)
    return out


def _uniform_times(c: int, k: int) -> np.ndarray:
    """`(C, K, K)`: row k - 1 holds the k evenly spaced times `j / (k + 1)`."""
    out = np.full((c, k, k), np.nan)
    for i in range(1, k + 1):
        out[:, i - 1, :i] = np.arange(1, i + 1) / (i + 1)
    return out


def fit(
    x: Float[ArrayLike, "M N D"] | Float[ArrayLike, "G R N D"],
    labels: Labels,
    n_primitives: int = 6,
    method: str | Learned = "local",
    density: DensityKind = "det",
    tolerance: float = 0.05,
    n_offsets: int = 11,
    shrinkage: float = 0.1,
    min_std: float = 1.0,
    groups: Labels | None = None,
    reject_quantile: float = 0.99,
    reject_scale: float = 1.5,
    none_label: str = "none",
    periods: Sequence[float] | None = None,
    boundary: Boundary = "natural",
    weights: Sequence[float] | None = DEFAULT_WEIGHTS,
    n_starts: int = 8,
    solver: SolverName = "levenberg-marquardt",
    neighbours: int = 0,
    metric: str = "pooled",
    calibrate: bool = True,
) -> PrimitiveModel:
    """Fit one primitive model per gesture class from resampled training repetitions.

    **Arguments:**

    - `x`: `(M, N, D)` training repetitions resampled to N samples (`resample_many`),
      degrees; or a dataset's `X` `(G, R, N, D)`, gestures of different repetition
      counts padded with NaN repetitions (`gesture_prims.io.Dataset.X`), the same as its
      repetitions present given as `(M, N, D)`.
    - `labels`: `(M,)` class name of each repetition (str); at least 2 per class. With
      `x` `(G, R, N, D)`: `(G,)`, one per gesture (`Dataset.names`).
    - `n_primitives`: K, primitives per class; `at_k(k)` gives any k <= K from the same
      placement (`Primitives.times_per_k`).
    - `method`: placement, ``"greedy"``, ``"local"``, ``"gradient"``, ``"exhaustive"``
      (see `find_primitives`), ``"uniform"`` (k evenly spaced times, a control) or
      ``"learned"`` / `Learned(...)` (times learnt for recognition from a reconstruction
      start, every k separately; see `_learn.py`).
    - `density`: `density_weights` kind of the placement: ``"det"``, ``"diag"``, ``"none"``.
    - `tolerance`: the time tolerance `tau` around each primitive, normalised time
      (0.05 = 5 % of the gesture's duration); 0 for none.
    - `n_offsets`: offsets searched in `[-tau, tau]` (made odd, so 0 is one of them).
    - `shrinkage`: `s` in [0, 1], shrinkage of each covariance toward its diagonal.
    - `min_std`: degrees, a standard deviation floor added to every angle's variance.
    - `groups`: `(M,)` subject of each repetition, or None: the reject thresholds are then
      calibrated leave-one-subject-out (else leave-one-repetition-out). With `x`
      `(G, R, N, D)`: `(G, R)`, or one per repetition present.
    - `reject_quantile`, `reject_scale`: the threshold of class c is `reject_scale` times
      this quantile of its held-out own-class distances; `reject_scale=inf` never rejects.
    - `none_label`: the answer for a motion unlike every class.
    - `periods`: `(D,)` degrees, the period of each angle, 0 for a linear one; None:
      `angle_periods(D)` (azimuth and twist 360 in every limb of 4 angles).
    - `boundary`, `weights`, `n_starts`, `solver`: passed to `find_primitives`.
    - `neighbours`: 0 (default): each class is one Gaussian per primitive; n >= 1: a
      repetition's distance to a class is the mean over its n nearest training
      repetitions of the class of their squared Mahalanobis distance at the primitives
      (`_neighbours.py`; no time tolerance).
    - `metric`: the Mahalanobis metric of that distance (with `neighbours` >= 1):
      ``"pooled"`` (default), at each class's primitive times the within-class
      covariance pooled over every class (all classes measured alike); ``"class"``,
      the class's own covariance (a broad class, such as a continuous circling, is
      then near every repetition: 12 MSRC-12 gestures, 5 folds of people, k = 6,
      70.7 % against 81.5 % pooled).
    - `calibrate`: False: no reject thresholds (inf, never rejecting); they cost a
      held-out model per subject and class, more than the fit where only the nearest
      class is wanted (`at_k(k, calibrate=True)` calibrates one k later).

    **Returns:** a `PrimitiveModel` with `n_primitives` primitives per class.
    """
    x, labels, groups = _unpad(x, labels, groups)
    x = _check_x(x)
    classes, train, weight, fold, subject = _group_classes(x, labels, groups)
    neighbours = _check_neighbours(neighbours, weight)
    metric = _check_metric(metric)
    learn = check_learned(method)
    method = "learned" if learn is not None else method
    _check_settings(
        method, density, shrinkage, min_std, reject_quantile, reject_scale, none_label, classes
    )
    n = x.shape[1]
    k = check_int("n_primitives", n_primitives, 1, n - 2)  # 1 to N - 2; True is no count
    offsets = _offsets(tolerance, n_offsets)
    period = _periods(periods, x.shape[2])
    mean, cov, _ = _moments(
        jnp.asarray(train), jnp.asarray(weight)[:, None, :], jnp.asarray(period)
    )
    mean = _unwrap_time(np.asarray(mean[:, 0]), period)
    cov = cov[:, 0]
    start = learn.start if learn is not None else method
    if start == "uniform":
        times_per_k, curve = _uniform_times(len(classes), k), None
    else:
        beta = density_weights(cov, density)
        how = (
            Gradient(solver=solver, n_starts=n_starts)
            if start == "gradient"
            else typing.cast(MethodName, start)  # checked by _check_settings
        )
        res = find_primitives(
            mean, beta, n_primitives=k, method=how, boundary=boundary, weights=weights
        )
        times_per_k, curve = np.asarray(res.times_per_k), res.error_curve
    if learn is not None:
        codes = _group_codes(subject, weight)
        times_per_k, _ = learn_times(
            train, weight, codes, times_per_k, offsets, period, shrinkage, min_std**2, learn
        )
        curve = None  # the start's E is not the learnt times'
    base = _skeleton(
        classes,
        train,
        weight,
        fold,
        subject,
        period,
        jnp.asarray(times_per_k),
        curve,
        k,
        method,
        density,
        float(tolerance),
        float(shrinkage),
        float(min_std),
        float(reject_quantile),
        float(reject_scale),
        none_label,
    )
    return _build(
        base, times_per_k[:, k - 1], offsets, calibrate, neighbours=neighbours, metric=metric
    )


def fit_trajectory(
    x: Float[ArrayLike, "M N D"] | Float[ArrayLike, "G R N D"],
    labels: Labels,
    tolerance: float = 0.0,
    n_offsets: int = 11,
    shrinkage: float = 0.1,
    min_std: float = 1.0,
    groups: Labels | None = None,
    reject_quantile: float = 0.99,
    reject_scale: float = 1.5,
    none_label: str = "none",
    periods: Sequence[float] | None = None,
) -> PrimitiveModel:
    """The full-trajectory Mahalanobis baseline: every one of the N samples (endpoints
    included) is a "primitive", with the per-sample covariance regularised as in `fit`.

    Arguments as for `fit`; `tolerance` defaults to 0 (the plain per-sample distance
    averaged over the N samples).
    """
    x, labels, groups = _unpad(x, labels, groups)
    x = _check_x(x)
    classes, train, weight, fold, subject = _group_classes(x, labels, groups)
    _check_settings(
        "local", "none", shrinkage, min_std, reject_quantile, reject_scale, none_label, classes
    )
    n = x.shape[1]
    offsets = _offsets(tolerance, n_offsets)
    times = np.broadcast_to(np.arange(n) / (n - 1), (len(classes), n)).copy()
    period = _periods(periods, x.shape[2])
    base = _skeleton(
        classes,
        train,
        weight,
        fold,
        subject,
        period,
        None,
        None,
        n,
        "trajectory",
        "none",
        float(tolerance),
        float(shrinkage),
        float(min_std),
        float(reject_quantile),
        float(reject_scale),
        none_label,
    )
    return _build(base, times, offsets)


def _skeleton(
    classes,
    train,
    weight,
    fold,
    subject,
    period,
    times_per_k,
    curve,
    k,
    method,
    density,
    tolerance,
    shrinkage,
    min_std,
    reject_quantile,
    reject_scale,
    none_label,
):
    c, _, _, d = train.shape
    nan = jnp.full((c, 1), jnp.nan)
    return PrimitiveModel(
        classes=classes,
        times=nan,
        mask=jnp.zeros((c, 1), bool),
        mean=jnp.zeros((c, 1, d)),
        prec=jnp.zeros((c, 1, d, d)),
        threshold=jnp.full((c,), jnp.inf),
        offsets=jnp.zeros(1),
        period=jnp.asarray(period),
        train=jnp.asarray(train),
        train_weight=jnp.asarray(weight),
        train_fold=jnp.asarray(fold),
        train_subject=jnp.asarray(subject),
        times_per_k=times_per_k,
        error_curve=curve,
        n_primitives=k,
        method=method,
        density=density,
        tolerance=tolerance,
        shrinkage=shrinkage,
        min_std=min_std,
        reject_quantile=reject_quantile,
        reject_scale=reject_scale,
        none_label=none_label,
    )
