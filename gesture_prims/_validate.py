"""Checks on concrete inputs, run outside jit before any numerics.

Each check raises `InputError` naming the argument, what is wrong and what was
expected. Traced values (inside a user's own jit) are passed through unchecked.
"""

from collections.abc import Sequence

import jax
import numpy as np

from ._errors import InputError

BOUNDARIES = ("natural", "not-a-knot")


def is_traced(x) -> bool:
    return isinstance(x, jax.core.Tracer)


def float_array(name: str, x, min_ndim: int, dims: str) -> np.ndarray | jax.Array:
    """Return `x` as a floating array of at least `min_ndim` dimensions, without NaN or inf.

    `dims` is the expected shape in words, for the message, e.g. ``"(..., N, D)"``.
    """
    if is_traced(x):
        return x
    arr = np.asarray(x)
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)
    ):
        raise InputError(f"{name}: expected a real array of shape {dims}, got dtype {arr.dtype}")
    if arr.ndim < min_ndim:
        raise InputError(f"{name}: expected shape {dims}, got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.floating):
        arr = arr.astype(np.float64)
    elif isinstance(x, jax.Array):
        _check_finite(name, arr)
        return x  # checked on a host copy; the device array (and its sharding) is kept
    _check_finite(name, arr)
    return arr


def _check_finite(name: str, arr: np.ndarray) -> None:
    n_bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
    if n_bad:
        first = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise InputError(
            f"{name}: {n_bad} value(s) are NaN or infinite (first at index {first}); "
            "expected finite numbers (drop or interpolate missing samples first)"
        )


def check_boundary(boundary: str) -> str:
    if boundary not in BOUNDARIES:
        raise InputError(f"boundary: expected one of {BOUNDARIES}, got {boundary!r}")
    return boundary


def check_weights(weights: Sequence[float] | None, n_angles: int) -> np.ndarray:
    """The criterion's angle weights: D non-negative numbers summing to 1 (paper eq. 11);
    None gives `1/D` each (0.25 for the paper's one arm)."""
    if weights is None:
        return np.full(n_angles, 1.0 / n_angles)
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (n_angles,):
        raise InputError(
            f"weights: expected {n_angles} weights, one per angle, got shape {w.shape}"
        )
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise InputError(f"weights: expected finite non-negative numbers, got {w.tolist()}")
    if abs(w.sum() - 1.0) > 1e-9:
        raise InputError(
            f"weights: must sum to 1 (paper eq. 11), got {w.tolist()} summing to {w.sum():.12g}"
        )
    return w


def check_samples(name: str, n: int) -> None:
    if n < 4:
        raise InputError(
            f"{name}: expected at least N = 4 samples per trajectory (endpoints plus room for "
            f"primitives and a cubic reconstruction), got N = {n}"
        )
