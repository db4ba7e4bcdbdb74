"""Per-sample statistics of a gesture's repetitions and the density (paper sections 3 and 5)."""

import functools
from typing import Literal, get_args

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from . import _jax  # noqa: F401  (float64)
from ._errors import InputError
from ._validate import as_array, check_bool, check_number, float_array, is_traced

DensityKind = Literal["det", "diag", "none"]
"""The densities `beta` of `density_weights` (DESIGN.md)."""
DENSITIES: tuple[str, ...] = get_args(DensityKind)
EPS = 1e-9


class TrajectoryStats(eqx.Module):
    """Mean trajectory and per-sample covariance of one or more gestures.

    - `mean`: shape `(..., N, D)`, degrees.
    - `cov`: shape `(..., N, D, D)`, degrees squared, ddof = 1.
    """

    mean: Float[Array, "... N D"]
    cov: Float[Array, "... N D D"]


@jax.jit
def align_periods(
    x: Float[Array, "... R N D"],
    period: Float[Array, " D"],
    valid: Bool[Array, "... R"] | None = None,
) -> Float[Array, "... R N D"]:
    """Shift each repetition of each periodic angle by whole periods toward the others.

    Repetition r of angle i (period `P_i > 0`) moves by `n_ri * P_i`, the whole number
    of periods that brings its mean over the samples `mu_ri` nearest to the circular
    mean of all repetitions' means `c_i` (DESIGN.md): `n_ri = round((c_i - mu_ri) / P_i)`.
    Angles with `P_i = 0` are not periodic and stay as they are. A repetition shifted by
    whole periods beforehand comes out the same.

    - `x`: `(..., R, N, D)` degrees; `period`: `(D,)` degrees, 0 for "not periodic".
    - `valid`: `(..., R)` the repetitions present (None: all); the circular mean is over
      those alone, and the others (padding) come back as they are.
    """
    periodic = period > 0
    p = jnp.where(periodic, period, 1.0)
    w = (jnp.ones(x.shape[:-2], x.dtype) if valid is None else valid.astype(x.dtype))[
        ..., None, None
    ]  # (..., R, 1, 1)
    mu = jnp.mean(jnp.where(w > 0, x, 0.0), axis=-2, keepdims=True)  # (..., R, 1, D)
    phase = 2 * jnp.pi * mu / p
    count = jnp.sum(w, axis=-3, keepdims=True)
    centre = (
        jnp.arctan2(
            jnp.sum(w * jnp.sin(phase), axis=-3, keepdims=True) / count,
            jnp.sum(w * jnp.cos(phase), axis=-3, keepdims=True) / count,
        )
        * p
        / (2 * jnp.pi)
    )
    turns = jnp.round((centre - mu) / p)
    return x + jnp.where(periodic & (w > 0), turns * p, 0.0)


@jax.jit
def _stats(x: Float[Array, "... R N D"], period: Float[Array, " D"]) -> TrajectoryStats:
    """Mean and covariance over the repetitions present: a repetition entirely NaN is
    padding (a gesture with fewer repetitions than the batch's `R`) and counts for
    nothing; each gesture's divisors are its own count `R_g` and `R_g - 1`."""
    valid = ~jnp.all(jnp.isnan(x), axis=(-2, -1))  # (..., R)
    x = align_periods(x, period, valid)
    w = valid.astype(x.dtype)[..., None, None]
    x = jnp.where(w > 0, x, 0.0)
    count = jnp.sum(w, axis=-3)  # (..., 1, 1)
    mean = jnp.sum(x, axis=-3) / count
    dev = (x - mean[..., None, :, :]) * w
    # a deviation within the rounding of the mean is no deviation: repetitions identical
    # but for rounding (copies) then give a covariance of exact zeros, not of rounding
    # noise that is neither symmetric nor positive semi-definite to its own scale
    noise = 16 * jnp.finfo(x.dtype).eps * jnp.abs(mean)[..., None, :, :]
    dev = jnp.where(jnp.abs(dev) <= noise, 0.0, dev)
    cov = jnp.einsum("...rni,...rnj->...nij", dev, dev) / (count - 1)[..., None]
    return TrajectoryStats(mean=mean, cov=cov)


def repetition_counts(x: np.ndarray, name: str = "X") -> np.ndarray | np.integer:
    """The repetitions present per gesture of NaN-padded repetitions `x` `(..., R, N, D)`:
    `(...)` int, the repetitions that hold numbers. A repetition entirely NaN is padding
    (a dataset's gestures with fewer than `R` repetitions, `gesture_prims.io`); one that
    is NaN (or infinite) in some values only is an `InputError` naming it: missing
    samples are not padding (drop the repetition or interpolate them)."""
    x = np.asarray(x)
    if x.ndim < 3 or x.dtype.kind not in "fc":
        return np.full(x.shape[:-3], x.shape[-3] if x.ndim >= 3 else 0)
    flat = x.reshape(x.shape[:-2] + (-1,))
    padding = np.all(np.isnan(flat), axis=-1)
    bad = ~np.isfinite(flat) & ~padding[..., None]
    if np.any(bad):
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        rep = first[:-1]
        n_bad = int(bad[rep].sum())
        j = first[-1]
        where = f"repetition {rep[-1]}" + (
            f" of gesture {rep[0] if len(rep) == 2 else rep[:-1]}" if len(rep) > 1 else ""
        )
        raise InputError(
            f"{name}: {n_bad} value(s) are NaN or infinite in {where} (first at index "
            f"{rep + (j // x.shape[-1], j % x.shape[-1])}: sample {j // x.shape[-1]}, angle "
            f"{j % x.shape[-1]}), not all of its {flat.shape[-1]}: "
            "expected finite numbers, or a repetition entirely NaN (the padding of a "
            "gesture with fewer repetitions); drop the repetition or interpolate the "
            "missing samples"
        )
    return np.sum(~padding, axis=-1)


def check_period(period, d: int) -> np.ndarray:
    """`period` (None, or `D` entries each None or a positive number of degrees) as a
    `(D,)` float array with 0 for "not periodic"."""
    if period is None:
        return np.zeros(d)
    items = list(period) if isinstance(period, list | tuple) else None
    if items is None:
        arr = np.asarray(period)
        if arr.ndim != 1 or arr.dtype == object:
            raise InputError(
                f"period: expected None or {d} periods (degrees, or None per angle), got {period!r}"
            )
        items = arr.tolist()
    if len(items) != d:
        raise InputError(f"period: expected {d} entries, one per angle, got {len(items)}")
    out = np.zeros(d)
    for i, v in enumerate(items):
        if v is None or (isinstance(v, float) and np.isnan(v)):
            continue
        if (
            isinstance(v, bool)
            or not isinstance(v, int | float | np.integer | np.floating)
            or not np.isfinite(v)
            or v < 0
        ):
            raise InputError(
                f"period[{i}]: expected None or a positive number of degrees "
                f"(360 for an angle that wraps), got {v!r}"
            )
        out[i] = float(v)
    return out


def trajectory_stats(
    x: Float[ArrayLike, "... R N D"], period=None, allow_singular: bool = False
) -> TrajectoryStats:
    """Mean and covariance at every sample of the resampled repetitions (paper section 3).

    **Arguments:**

    - `x`: repetitions resampled to a common grid, shape `(..., R, N, D)`: any
      leading batch axes (gestures), `R` repetitions, `N` samples on
      `t_j = j / (N - 1)`, `D` angles in degrees. Gestures of a batch with fewer than
      `R` repetitions are padded with repetitions entirely NaN (as a saved dataset's
      `X` is, `gesture_prims.io`), anywhere along the axis: each gesture's mean and
      covariance are over its own `R_g` repetitions present (divisors `R_g` and
      `R_g - 1`), the same as for that gesture alone. A repetition NaN in some values
      only is an error (`repetition_counts`); each gesture needs 2 repetitions, `D + 1`
      unless `allow_singular`.
    - `period`: None (no angle is periodic) or `D` entries, each the angle's period in
      degrees or None: `gesture_prims.kinematics.limb_periods(limbs)` gives 360 for
      every twist. Each repetition of a periodic angle is first shifted by the whole
      number of periods that brings its mean nearest to the circular mean of all the
      repetitions' means (`align_periods`), so a repetition a whole turn away from the
      others changes neither the mean nor the covariance.
    - `allow_singular`: accept `R < D + 1` repetitions, whose covariance is
      singular; only the `eps` regularisation of `density_weights` then makes
      the density finite.

    **Returns:** a `TrajectoryStats` with `.mean` `(..., N, D)` and `.cov`
    `(..., N, D, D)` (ddof = 1).
    """
    if not is_traced(x):  # NaN padding allowed; NaN or inf inside a repetition is not
        repetition_counts(as_array("X", x, "(..., R, N, D)"))
    x = float_array("X", x, 3, "(..., R, N, D)", allow_nan=True)
    allow_singular = check_bool("allow_singular", allow_singular)
    if not is_traced(x):
        r, n, d = x.shape[-3:]
        if n < 1 or d < 1:
            raise InputError(
                f"X: expected shape (..., R, N, D) with N >= 1 samples and "
                f"D >= 1 angles, got shape {x.shape}"
            )
    per = check_period(period, x.shape[-1])
    if not is_traced(x):
        counts = repetition_counts(np.asarray(x))
        _check_counts(counts, x.shape, allow_singular)
    return _stats(jnp.asarray(x), jnp.asarray(per, dtype=x.dtype))


def _check_counts(
    counts: np.ndarray | np.integer, shape: tuple[int, ...], allow_singular: bool
) -> None:
    """Raise `InputError` unless every gesture has at least 2 repetitions present (`D + 1`
    unless `allow_singular`); `counts` `(...)` from `repetition_counts`, `shape` X's."""
    r, d = shape[-3], shape[-1]
    counts = np.asarray(counts).reshape(-1)
    batch = shape[:-3]
    g = int(np.argmin(counts)) if counts.size else 0
    fewest = int(counts[g]) if counts.size else r
    where = ""
    if fewest < r:  # a gesture of the batch with NaN padding
        at = tuple(int(i) for i in np.unravel_index(g, batch))
        where = f" (gesture {at[0] if len(at) == 1 else at}, the rest NaN padding)"
    if fewest < 2:
        raise InputError(
            f"X: {fewest} repetition(s){where} along axis -3 of shape {shape}; the "
            "covariance (ddof = 1) needs at least 2, and a full-rank one D + 1"
        )
    if fewest < d + 1 and not allow_singular:
        raise InputError(
            f"X: {fewest} repetitions{where} of {d} angles (shape {shape}) give a singular "
            f"covariance (rank at most {fewest - 1} < {d}): its determinant is 0 and the "
            f"density is then set by the regularisation eps = {EPS:g} alone. Record at "
            f"least {d + 1} repetitions, or pass allow_singular=True if eps is meant to "
            "make it usable"
        )


@functools.partial(jax.jit, static_argnames="kind")
def _density(cov: Float[Array, "... N D D"], kind: DensityKind, eps: Float[ArrayLike, ""]):
    d = cov.shape[-1]
    if kind == "none":
        return jnp.ones(cov.shape[:-1], cov.dtype)
    if kind == "diag":
        return 1.0 / (jnp.diagonal(cov, axis1=-2, axis2=-1) + eps)
    # "det": |C + eps I|^(-1/2), paper eq. 2 reduced to V = |C|^(1/2); the density
    # is the inverse volume, the same for every angle. slogdet avoids underflow.
    _, logdet = jnp.linalg.slogdet(cov + eps * jnp.eye(d, dtype=cov.dtype))
    beta = jnp.exp(-0.5 * logdet)
    return jnp.broadcast_to(beta[..., None], cov.shape[:-1])


def density_weights(
    cov: Float[ArrayLike, "... N D D"], kind: DensityKind = "det", eps: float = EPS
) -> Float[Array, "... N D"]:
    """The density `beta_i(t_j)` of the training data at every sample (paper section 5).

    **Arguments:**

    - `cov`: per-sample covariance, shape `(..., N, D, D)`, degrees squared.
    - `kind`: ``"det"``: `|C + eps I|^(-1/2)` for every angle (eq. 2 reduced);
      ``"diag"``: `1 / (C_ii + eps)`; ``"none"``: 1.
    - `eps`: regularisation added to the covariance, default `1e-9`.

    **Returns:** `beta`, shape `(..., N, D)`, unnormalised.
    """
    if kind not in DENSITIES:
        raise InputError(f"kind: expected one of {DENSITIES}, got {kind!r}")
    cov = float_array("cov", cov, 3, "(..., N, D, D)")
    if not is_traced(eps):
        eps = check_number("eps", eps, lo=0.0)
    if not is_traced(cov):
        if cov.shape[-1] != cov.shape[-2] or cov.shape[-1] < 1:
            raise InputError(f"cov: expected shape (..., N, D, D) with D >= 1, got {cov.shape}")
        if kind != "none":
            check_covariance("cov", np.asarray(cov))
    return _density(jnp.asarray(cov), kind, eps)


PSD_RTOL = 1e-9
"""Relative tolerance of `check_covariance`: an eigenvalue down to `-PSD_RTOL` times the
matrix's largest diagonal entry is rounding, not a negative variance (for float32,
`1000 * eps` = 1.2e-4 instead)."""


def check_covariance(name: str, cov: np.ndarray) -> None:
    """Raise `InputError` unless every matrix of `cov` `(..., D, D)` is a covariance:
    symmetric and positive semi-definite, both up to rounding (`PSD_RTOL` of the matrix's
    largest diagonal entry).

    Positive semi-definite is tested as: `C + tol I` has only positive pivots in its
    `LDL^T` elimination, with every step one vector operation across the batch (the lower
    triangle held as `D (D + 1) / 2` vectors): several times faster than
    `np.linalg.eigvalsh` on many small matrices."""
    if cov.size == 0:
        return
    rtol = max(PSD_RTOL, 1e3 * float(np.finfo(cov.dtype).eps))  # float32: rounding is larger
    batch, d = cov.shape[:-2], cov.shape[-1]
    flat = cov.reshape((-1, d, d))
    scale = np.max(np.abs(np.diagonal(flat, axis1=-2, axis2=-1)), axis=-1)
    tol = np.where(scale > 0, scale, 1.0) * rtol  # (B,)
    asym = np.zeros(flat.shape[0], bool)
    for i in range(d):
        for j in range(i + 1, d):
            asym |= np.abs(flat[:, i, j] - flat[:, j, i]) > tol
    if np.any(asym):
        first = tuple(int(i) for i in np.unravel_index(np.argmax(asym), batch))
        raise InputError(
            f"{name}: expected symmetric covariance matrices, got the matrix at "
            f"index {first} != its transpose"
        )
    # the lower triangle as contiguous vectors over the batch, C + tol I
    low = {
        (i, j): flat[:, i, j].astype(np.float64) + (tol if i == j else 0.0)
        for i in range(d)
        for j in range(i + 1)
    }
    ok = np.ones(flat.shape[0], bool)
    with np.errstate(all="ignore"):
        for k in range(d):  # low[i, j] -= low[i, k] low[j, k] / low[k, k], k < j <= i
            piv = low[k, k]
            ok &= piv > 0
            inv = 1.0 / np.where(piv > 0, piv, 1.0)
            for i in range(k + 1, d):
                f = low[i, k] * inv
                for j in range(k + 1, i + 1):
                    low[i, j] -= f * low[j, k]
    if not np.all(ok):
        first = tuple(int(i) for i in np.unravel_index(np.argmin(ok), batch))
        raise InputError(
            f"{name}: expected positive semi-definite covariance matrices; the "
            f"matrix at index {first} has a negative eigenvalue"
        )
