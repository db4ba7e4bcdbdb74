"""Checks on concrete inputs, run outside jit before any numerics.

Each check raises `InputError` naming the argument, what is wrong and what was
expected. Traced values (inside a user's own jit) are passed through unchecked. The
checks of plain host values live in `_checks` (no JAX there, for the file readers) and
are re-exported here.
"""

from typing import Literal, get_args

import jax
import jax.core
import numpy as np

from ._checks import (  # the host checks, re-exported: one import line for every check
    _check_finite,
    _check_inf,
    as_array,
    check_bool,
    check_bytes,
    check_choice,
    check_increasing,
    check_int,
    check_number,
    check_path,
    check_samples,
    check_weights,
    real_array,
)
from ._errors import InputError

Boundary = Literal["natural", "not-a-knot"]
"""Reconstruction spline boundary (re-exported by `_spline`): SciPy's CubicSpline's."""
BOUNDARIES: tuple[str, ...] = get_args(Boundary)


def is_traced(x) -> bool:
    return isinstance(x, jax.core.Tracer)


def float_array(
    name: str,
    x,
    min_ndim: int,
    dims: str,
    allow_nan: bool = False,
    what: str | None = None,
    nonnegative: bool = False,
) -> np.ndarray | jax.Array:
    """Return `x` as a floating array of at least `min_ndim` dimensions, without NaN or inf
    (NaN allowed with `allow_nan`, inf never), and without negative values where
    `nonnegative` (`what` names the quantity in that message, e.g. "density"). One host
    copy of a device array is checked; the device array itself is returned.

    `dims` is the expected shape in words, for the message, e.g. ``"(..., N, D)"``.
    """
    if is_traced(x):
        return x
    arr = as_array(name, x, dims)
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)
    ):
        raise InputError(f"{name}: expected a real array of shape {dims}, got dtype {arr.dtype}")
    if arr.ndim < min_ndim:
        raise InputError(f"{name}: expected shape {dims}, got shape {arr.shape}")
    (_check_inf if allow_nan else _check_finite)(name, arr)
    if nonnegative and np.any(arr < 0):
        raise InputError(
            f"{name}: expected a non-negative {what or 'array'}, found negative values"
        )
    if not np.issubdtype(arr.dtype, np.floating):
        return arr.astype(np.float64)
    if isinstance(x, jax.Array):
        return x  # checked on a host copy; the device array (and its sharding) is kept
    return arr


def check_boundary(boundary: str) -> str:
    return check_choice("boundary", boundary, BOUNDARIES)


__all__ = [
    "BOUNDARIES",
    "Boundary",
    "as_array",
    "check_bool",
    "check_boundary",
    "check_bytes",
    "check_choice",
    "check_increasing",
    "check_int",
    "check_number",
    "check_path",
    "check_samples",
    "check_weights",
    "float_array",
    "is_traced",
    "real_array",
]
