"""Checks on concrete host inputs: plain Python and NumPy, no JAX.

Each check raises `InputError` naming the argument, what is wrong and what was
expected. The file readers (`gesture_prims.io`), the kinematics and the tracker driver
use these alone, so that they never load JAX; `_validate` re-exports them beside the
checks that know traced and device arrays.
"""

import os
import sys
from collections.abc import Sequence

import numpy as np

from ._errors import InputError


def _is_scalar_array(value) -> bool:
    """`value` a 0-d NumPy or JAX array. JAX is looked up, never imported: a JAX array
    cannot exist before JAX is loaded."""
    jax = sys.modules.get("jax")
    kinds = (np.ndarray,) if jax is None else (np.ndarray, jax.Array)
    return isinstance(value, kinds) and np.ndim(value) == 0


def as_array(name: str, x, dims: str) -> np.ndarray:
    """`np.asarray(x)`, with a ragged or otherwise unconvertible `x` an `InputError`."""
    try:
        return np.asarray(x)
    except (ValueError, TypeError) as err:
        raise InputError(
            f"{name}: expected an array of shape {dims}, got {type(x).__name__} "
            f"that is not one ({err})"
        ) from None


def _check_inf(name: str, arr: np.ndarray) -> None:
    if np.issubdtype(arr.dtype, np.floating) and np.any(np.isinf(arr)):
        first = tuple(int(i) for i in np.argwhere(np.isinf(arr))[0])
        raise InputError(
            f"{name}: infinite value at index {first}; expected finite numbers "
            "(NaN only for unused entries)"
        )


def _check_finite(name: str, arr: np.ndarray) -> None:
    n_bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
    if n_bad:
        first = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise InputError(
            f"{name}: {n_bad} value(s) are NaN or infinite (first at index {first}); "
            "expected finite numbers (drop or interpolate missing samples first)"
        )


def check_weights(weights: Sequence[float] | None, n_angles: int) -> np.ndarray:
    """The criterion's angle weights: D non-negative numbers summing to 1 (paper eq. 11);
    None gives `1/D` each (0.25 for the paper's one arm)."""
    if weights is None:
        return np.full(n_angles, 1.0 / n_angles)
    try:
        w = np.asarray(weights, dtype=np.float64)
    except (ValueError, TypeError):
        raise InputError(
            f"weights: expected {n_angles} numbers summing to 1, got {weights!r}"
        ) from None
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


def check_int(name: str, value, lo: int | None = None, hi: int | None = None) -> int:
    """`value` as a Python int: an integer (not a bool, not a float), `lo <= value <= hi`
    where given."""
    if _is_scalar_array(value):
        value = np.asarray(value)[()]
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise InputError(f"{name}: expected an integer{_range_words(lo, hi)}, got {value!r}")
    value = int(value)
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise InputError(f"{name}: expected an integer{_range_words(lo, hi)}, got {value}")
    return value


def _range_words(lo, hi) -> str:
    if lo is not None and hi is not None:
        return f" from {lo} to {hi}"
    if lo is not None:
        return f" >= {lo}"
    if hi is not None:
        return f" <= {hi}"
    return ""


def check_number(
    name: str, value, lo: float | None = None, lo_open: bool = False, finite: bool = True
) -> float:
    """`value` as a Python float: a real number (not a bool, a string or an array of more
    than one element), finite where `finite`, `>= lo` (`> lo` with `lo_open`)."""
    if _is_scalar_array(value):
        value = np.asarray(value)[()]
    bound = "" if lo is None else f" {'>' if lo_open else '>='} {lo:g}"
    what = f"a {'finite ' if finite else ''}number{bound}"
    if isinstance(value, bool | np.bool_) or not isinstance(
        value, int | float | np.integer | np.floating
    ):
        raise InputError(f"{name}: expected {what}, got {value!r}")
    value = float(value)
    if (
        (finite and not np.isfinite(value))
        or np.isnan(value)
        or (lo is not None and (value <= lo if lo_open else value < lo))
    ):
        raise InputError(f"{name}: expected {what}, got {value!r}")
    return value


def check_bool(name: str, value) -> bool:
    """`value` as a Python bool: True or False (a NumPy bool too), nothing else."""
    if not isinstance(value, bool | np.bool_):
        raise InputError(f"{name}: expected True or False, got {value!r}")
    return bool(value)


def check_choice(name: str, value, choices: Sequence[str]) -> str:
    """`value`, one of the strings `choices`."""
    if not isinstance(value, str) or value not in choices:
        raise InputError(f"{name}: expected one of {tuple(choices)}, got {value!r}")
    return value


def check_increasing(name: str, x: np.ndarray, what: str = "times") -> None:
    """`x` `(M,)` (concrete) strictly increasing; the message names the first repeat or
    decrease."""
    step = np.diff(np.asarray(x))
    bad = np.flatnonzero(~(step > 0))
    if bad.size:
        i = int(bad[0]) + 1
        kind = "a repeat" if x[i] == x[i - 1] else "a decrease"
        raise InputError(
            f"{name}: expected strictly increasing {what}, got {kind} at index {i} "
            f"({name}[{i}] = {x[i]!r}, {name}[{i - 1}] = {x[i - 1]!r})"
        )


def real_array(
    name: str,
    x,
    dims: str,
    ndim: int | None = None,
    min_ndim: int = 0,
    allow_nan: bool = False,
    min_len: int | None = None,
) -> np.ndarray:
    """`x` as a float64 NumPy array (host code: kinematics, file readers): real (no bool,
    string, object or complex), of exactly `ndim` (or at least `min_ndim`) dimensions,
    finite (NaN allowed with `allow_nan`, inf never), with at least `min_len` entries
    along axis 0 where given. `dims` is the expected shape in words."""
    arr = as_array(name, x, dims)
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)
    ):
        raise InputError(f"{name}: expected a real array of shape {dims}, got dtype {arr.dtype}")
    if (ndim is not None and arr.ndim != ndim) or arr.ndim < min_ndim:
        raise InputError(f"{name}: expected shape {dims}, got shape {arr.shape}")
    arr = arr.astype(np.float64, copy=False)
    (_check_inf if allow_nan else _check_finite)(name, arr)
    if min_len is not None and (arr.ndim == 0 or arr.shape[0] < min_len):
        raise InputError(
            f"{name}: expected at least {min_len} entries along axis 0 "
            f"(shape {dims}), got shape {arr.shape}"
        )
    return arr


def check_path(name: str, path) -> os.PathLike | str:
    """`path`: a `str` or an `os.PathLike` (a `pathlib.Path`), not empty."""
    if not isinstance(path, str | os.PathLike) or os.fspath(path) in ("", b""):
        raise InputError(
            f"{name}: expected a file or folder path (str or pathlib.Path), got {path!r}"
        )
    return path


def check_bytes(name: str, data) -> None:
    """`data`: bytes, a bytearray or a memoryview (raw bytes, not text)."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise InputError(
            f"{name}: expected bytes (the raw stream), got {type(data).__name__}"
            + (" (encode text first)" if isinstance(data, str) else "")
        )
