"""Reconstruction from primitives and the density-weighted criterion (paper section 6).

- reconstruction `c(t)`: the cubic spline through the endpoints `t = 0`, `t = 1`
  and the primitives, with knot values from the mean trajectory;
- criterion `lambda(t_j) = sum_i w_i beta_i(t_j) (m_i(t_j) - c_i(t_j))^2`
  (eqs. 11 and 12);
- total error `E = sum_j lambda(t_j)`.

Knot values at continuous times come from `m~(t)`, the natural cubic spline
through the N mean samples; at grid times `m~(t_j) = m(t_j)`.
"""

import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from . import _jax  # noqa: F401  (float64)
from ._errors import InputError
from ._spline import Boundary, cubic_spline, spline_evaluate, spline_moments
from ._validate import (
    check_boundary,
    check_int,
    check_samples,
    check_weights,
    float_array,
    is_traced,
)

DEFAULT_WEIGHTS = None
"""The criterion's default weights: None, `1/D` for each of the `D` angles."""


def sample_grid(n: int | np.integer, dtype=jnp.float64) -> Float[Array, " N"]:
    """The normalised time grid `t_j = j / (N - 1)`, shape `(N,)`; `n >= 2` (both
    endpoints), `dtype` a floating dtype."""
    if not is_traced(n):
        n = check_int("n", n, lo=2)
    try:
        floating = jnp.issubdtype(dtype, jnp.floating)
    except TypeError:
        floating = False
    if not floating:
        raise InputError(f"dtype: expected a floating dtype (float32, float64), got {dtype!r}")
    return jnp.arange(n, dtype=dtype) / (n - 1)


def _mean_curve(mean: Float[Array, "N D"], t: Float[Array, " P"]) -> Float[Array, "P D"]:
    grid = sample_grid(mean.shape[0], mean.dtype)
    return cubic_spline(grid, mean, t, boundary="natural")


def mean_curve(
    mean: Float[ArrayLike, "... N D"], t: Float[ArrayLike, " P"]
) -> Float[Array, "... P D"]:
    """`m~(t)`: the natural cubic spline through the N mean samples, at times `t` in [0, 1].

    - `mean`: shape `(N, D)` for one gesture or `(..., N, D)` for a batch, `N >= 2`.
    - `t`: shape `(P,)`, the same times for every gesture of a batch.

    **Returns:** shape `(..., P, D)`.
    """
    mean = float_array("mean", mean, 2, "(..., N, D)")
    t = float_array("t", t, 1, "(P,)")
    if not is_traced(mean):
        if mean.shape[-2] < 2 or mean.shape[-1] < 1:
            raise InputError(
                f"mean: expected shape (..., N, D) with N >= 2 samples and "
                f"D >= 1 angles, got shape {mean.shape}"
            )
    if not is_traced(t) and t.ndim != 1:
        raise InputError(f"t: expected shape (P,), got shape {t.shape}")
    mean = jnp.asarray(mean)
    t = jnp.asarray(t, mean.dtype)
    if mean.ndim == 2:
        return _mean_curve(mean, t)
    batch = mean.shape[:-2]
    out = _mean_curve_batch(mean.reshape((-1,) + mean.shape[-2:]), t)
    return out.reshape(batch + out.shape[-2:])


_mean_curve_batch = jax.jit(jax.vmap(_mean_curve, in_axes=(0, None)))


def reconstruct_from_indices(
    mean: Float[Array, "N D"],
    knots: Int[Array, " M"],
    n_knots: Int[Array, ""],
    boundary: Boundary,
) -> Float[Array, "N D"]:
    """Reconstruction through grid samples: `knots` are sorted sample indices, the first
    `n_knots` active and including `0` and `N - 1`. One gesture; used inside jit."""
    n = mean.shape[0]
    grid = sample_grid(n, mean.dtype)
    x = grid[knots]
    y = mean[knots]
    moments = spline_moments(x, y, n_knots, boundary)
    return spline_evaluate(x, y, moments, n_knots, grid)


def criterion_values(
    mean: Float[Array, "... N D"], recon: Float[Array, "... N D"], wbeta: Float[Array, "... N D"]
) -> Float[Array, "... N"]:
    """`lambda(t_j)` from the weighted density `wbeta = w_i beta_i(t_j)` (eqs. 11, 12)."""
    return jnp.sum(wbeta * (mean - recon) ** 2, axis=-1)


def _reconstruct_one(mean, times, boundary):
    n = mean.shape[0]
    k = times.shape[0]
    valid = ~jnp.isnan(times)
    inner = jnp.sort(jnp.where(valid, times, jnp.inf))  # valid first, ascending
    n_knots = 2 + jnp.sum(valid)
    slot = jnp.arange(k + 2)
    # knot times: 0, the sorted primitives, 1, then padding (ignored by the spline)
    x = jnp.concatenate([jnp.zeros(1, mean.dtype), inner, jnp.ones(1, mean.dtype)])
    x = jnp.where(slot == n_knots - 1, 1.0, x)
    x = jnp.where(slot >= n_knots, 1.0, x)
    y = _mean_curve(mean, jnp.clip(x, 0.0, 1.0))
    return cubic_spline(x, y, sample_grid(n, mean.dtype), n_knots, boundary)


@functools.partial(jax.jit, static_argnames="boundary")
def _reconstruct(mean, times, boundary):
    batch = mean.shape[:-2]
    flat_mean = mean.reshape((-1,) + mean.shape[-2:])
    flat_times = times.reshape((-1, times.shape[-1]))
    out = jax.vmap(_reconstruct_one, in_axes=(0, 0, None))(flat_mean, flat_times, boundary)
    return out.reshape(batch + mean.shape[-2:])


def reconstruct(
    mean: Float[ArrayLike, "... N D"],
    times: Float[ArrayLike, "... K"],
    boundary: Boundary = "natural",
) -> Float[Array, "... N D"]:
    """Rebuild the trajectory from its primitives: the cubic spline through `t = 0`,
    the primitive times and `t = 1`, with values from the mean, on the N-sample grid.

    **Arguments:**

    - `mean`: mean trajectory, shape `(..., N, D)`, degrees.
    - `times`: primitive times in `(0, 1)`, shape `(..., K)`, any order; NaN
      entries are unused primitives and are ignored.
    - `boundary`: ``"natural"`` (default) or ``"not-a-knot"``.

    **Returns:** `c(t_j)`, shape `(..., N, D)`.
    """
    check_boundary(boundary)
    mean = float_array("mean", mean, 2, "(..., N, D)")
    times = float_array("times", times, 1, "(..., K)", allow_nan=True)
    if not is_traced(mean):
        check_samples("mean", mean.shape[-2])
        if mean.shape[-1] < 1:
            raise InputError(f"mean: expected at least one angle (D >= 1), got {mean.shape}")
        if times.shape[:-1] != mean.shape[:-2]:
            raise InputError(
                f"times: expected shape {mean.shape[:-2] + ('K',)} to match mean "
                f"{mean.shape}, got {times.shape}"
            )
    if not is_traced(times):
        host = np.asarray(times)
        t = np.where(np.isnan(host), 0.5, host)
        if np.any((t <= 0) | (t >= 1)):
            raise InputError("times: expected primitive times strictly inside (0, 1)")
        srt = np.sort(host, axis=-1)
        dup = (srt[..., 1:] == srt[..., :-1]) & ~np.isnan(srt[..., 1:])
        if np.any(dup):
            raise InputError("times: two primitives share one time; expected distinct times")
        if host.shape[-1] == 0:  # no primitives: the spline through the endpoints
            times = np.full(host.shape[:-1] + (1,), np.nan)
    mean = jnp.asarray(mean)
    return _reconstruct(mean, jnp.asarray(times).astype(mean.dtype), boundary)


def _weighted_density(beta, weights, n_angles, dtype):
    w = check_weights(weights, n_angles)
    return jnp.asarray(beta) * jnp.asarray(w, dtype)


def criterion(
    mean: Float[ArrayLike, "... N D"],
    recon: Float[ArrayLike, "... N D"],
    beta: Float[ArrayLike, "... N D"],
    weights: Sequence[float] | None = None,
) -> Float[Array, "... N"]:
    """The criterion `lambda(t_j) = sum_i w_i beta_i(t_j) (m_i(t_j) - c_i(t_j))^2`
    (paper eqs. 11 and 12).

    **Arguments:**

    - `mean`: mean trajectory `m`, shape `(..., N, D)`, degrees.
    - `recon`: reconstruction `c`, shape `(..., N, D)`, degrees.
    - `beta`: density, shape `(..., N, D)` (see `density_weights`).
    - `weights`: `w`, D non-negative numbers summing to 1; default (None) `1/D` each.

    **Returns:** `lambda`, shape `(..., N)`.
    """
    mean = float_array("mean", mean, 2, "(..., N, D)")
    recon = float_array("recon", recon, 2, "(..., N, D)")
    beta = float_array("beta", beta, 2, "(..., N, D)")
    if not is_traced(mean) and not (mean.shape == recon.shape == beta.shape):
        raise InputError(
            f"mean, recon, beta: expected one shape (..., N, D), got {mean.shape}, "
            f"{recon.shape}, {beta.shape}"
        )
    mean = jnp.asarray(mean)
    wbeta = _weighted_density(beta, weights, mean.shape[-1], mean.dtype)
    return criterion_values(mean, jnp.asarray(recon), wbeta)


def total_error(
    mean: Float[ArrayLike, "... N D"],
    recon: Float[ArrayLike, "... N D"],
    beta: Float[ArrayLike, "... N D"],
    weights: Sequence[float] | None = None,
) -> Float[Array, "..."]:
    """Total error `E = sum_j lambda(t_j)` over the N samples; shape `(...)`."""
    return jnp.sum(criterion(mean, recon, beta, weights), axis=-1)
