"""Resampling one repetition of a gesture onto `n` samples (paper section 3).

Each repetition is a sequence of `T` frames: frame times in seconds and `D`
joint angles in degrees. A cubic spline (`_spline.py`, SciPy's boundary
semantics) through the angles over the normalised time

    u = (times - times[0]) / (times[-1] - times[0])  in [0, 1]

is evaluated at `n` samples, either

- ``spacing="time"``: uniform in time, `u_j = j / (n - 1)`; or
- ``spacing="arclength"``: uniform in the arc length of the `D`-dimensional
  angle path, the paper's "homogeneous re-sampling". The speed `|dS/du|` is
  integrated by Gauss-Legendre quadrature on cells bounded by a uniform grid
  of `DENSE_POINTS` values of `u`, the knots and the zeros of each angle's
  velocity (so every cell sees a smooth integrand); the cumulative length is
  inverted at the targets `j / (n - 1)` of the total length by linear
  interpolation refined with Newton steps inside the cell, and the spline is
  evaluated exactly at the `u` found. Consecutive samples are equidistant along
  the path to about 1e-9 relative or better.

The original time of every new sample can be returned as well ("the time and
velocity information is still available from parameters in the new sample
points").

Repetitions have different `T`. The knots are padded to a bucket of
`bucket_size(T)` slots and the true count is passed as a traced `n_knots`, so
one compiled function serves every `T` in a bucket (and every bucket below 64
is the same one). Validation runs in NumPy on concrete inputs, outside jit.
"""

import functools
from collections.abc import Sequence
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from . import _jax  # noqa: F401  (float64)
from ._errors import InputError
from ._spline import Boundary, pad_knots, spline_evaluate, spline_moments
from ._validate import check_boundary, float_array, is_traced

Spacing = Literal["time", "arclength"]
SPACINGS = ("time", "arclength")

MIN_BUCKET = 64
"""Smallest knot bucket: every repetition with `T <= 64` frames shares one compilation."""

DENSE_POINTS = 2048
"""Points of the uniform grid in `u` on which the arc length is integrated. Unused knot slots
only add empty cells at `u = 1`, so a larger bucket computes the same numbers."""

GAUSS_NODES = 8
"""Gauss-Legendre nodes per grid cell for the arc-length integral."""

NEWTON_STEPS = 3
"""Newton steps refining each arc-length sample inside its grid cell."""


def bucket_size(n_frames: int, minimum: int = MIN_BUCKET) -> int:
    """Knot slots for a repetition of `n_frames` frames: the next power of two
    `>= max(T, minimum)` (64 by default)."""
    return max(minimum, 1 << (int(n_frames) - 1).bit_length())


def _spline_speed(
    x: Float[Array, " M"],
    y: Float[Array, "M D"],
    moments: Float[Array, "M D"],
    n_knots: Int[Array, ""],
    t: Float[Array, "*P"],
) -> Float[Array, "*P"]:
    """Speed `|dS/du|` of the spline (degrees per unit `u`) at `t` of any shape."""
    shape = t.shape
    velocity = spline_evaluate(x, y, moments, n_knots, t.reshape(-1), derivative=1)
    return jnp.sqrt(jnp.sum(velocity**2, axis=-1)).reshape(shape)


def _velocity_zeros(
    x: Float[Array, " M"],
    y: Float[Array, "M D"],
    moments: Float[Array, "M D"],
    n_knots: Int[Array, ""],
) -> Float[Array, " 2*M*D"]:
    """Where each angle's velocity vanishes inside a piece of the spline; 1 in unused slots.

    On piece `i` the velocity of angle `d` is the quadratic
    `c + b dx + a dx^2` in `dx = u - x_i`, with `a = (M_{i+1} - M_i) / (2 h_i)`,
    `b = M_i`, `c = (y_{i+1} - y_i) / h_i - h_i (2 M_i + M_{i+1}) / 6`.
    """
    x, y = pad_knots(x, y, n_knots)
    h = jnp.diff(x)[:, None]  # (M-1, 1)
    m0, m1 = moments[:-1], moments[1:]
    a = (m1 - m0) / (2.0 * h)
    b = m0
    c = jnp.diff(y, axis=0) / h - h * (2.0 * m0 + m1) / 6.0
    disc = b * b - 4.0 * a * c
    # Stable roots: q = -(b + sign(b) sqrt(disc)) / 2, roots q / a and c / q.
    q = -0.5 * (b + jnp.where(b < 0, -1.0, 1.0) * jnp.sqrt(jnp.maximum(disc, 0.0)))
    safe_a = jnp.where(a != 0, a, 1.0)
    safe_q = jnp.where(q != 0, q, 1.0)
    r1 = jnp.where((a != 0) & (disc >= 0), q / safe_a, jnp.inf)
    r2 = jnp.where((q != 0) & (disc >= 0), c / safe_q, jnp.inf)  # also the linear case a = 0
    roots = jnp.stack([r1, r2])  # (2, M-1, D)
    piece = jnp.arange(h.shape[0])[None, :, None]
    inside = (roots > 0) & (roots < h) & (piece < n_knots - 1)
    u = jnp.where(inside, x[:-1][None, :, None] + jnp.where(inside, roots, 0.0), 1.0)
    u = jnp.clip(u, 0.0, 1.0).reshape(-1)
    pad = jnp.ones((2 * x.shape[0] * y.shape[1] - u.shape[0],), u.dtype)
    return jnp.concatenate([u, pad])


def _arclength_u(
    x: Float[Array, " M"],
    y: Float[Array, "M D"],
    moments: Float[Array, "M D"],
    n_knots: Int[Array, ""],
    fraction: Float[Array, " n"],
) -> tuple[Float[Array, " n"], Float[Array, ""]]:
    """The `u` at which the arc length is `fraction` of the total, and the total length.

    `x`, `y`, `moments`: the spline over `u` in `[0, 1]`, shapes `(M,)`, `(M, D)`,
    `(M, D)`, the first `n_knots` slots active. `fraction`: targets in `[0, 1]`,
    shape `(n,)`, ascending, starting at 0 and ending at 1.

    The arc length is integrated with `GAUSS_NODES`-point Gauss-Legendre on the
    cells between the sorted uniform grid, knots and velocity zeros. A first
    guess from linear interpolation of the cumulative length is refined by
    Newton steps on the integral from the cell's start, kept inside the cell.
    """
    dtype = y.dtype
    node, weight = np.polynomial.legendre.leggauss(GAUSS_NODES)
    node = jnp.asarray(0.5 * (node + 1.0), dtype)  # on [0, 1]
    weight = jnp.asarray(0.5 * weight, dtype)

    def integral(a, b):  # (K,), (K,) -> arc length from a to b, (K,)
        t = a[:, None] + (b - a)[:, None] * node
        return (b - a) * (_spline_speed(x, y, moments, n_knots, t) @ weight)

    # Cell edges: the uniform grid, the active knots (where the speed's derivatives jump) and
    # the zeros of each angle's velocity (where the speed has a kink or a sharp dip). Unused
    # slots go to u = 1 and only add empty cells at the end.
    knots = jnp.where(jnp.arange(x.shape[0]) < n_knots, x, 1.0)
    uniform = jnp.linspace(0.0, 1.0, DENSE_POINTS, dtype=dtype)
    stops = _velocity_zeros(x, y, moments, n_knots)
    edge = jnp.sort(jnp.concatenate([uniform, knots, stops]))  # (E,), E = P + M + 2 M D
    cell = integral(edge[:-1], edge[1:])  # (E - 1,)
    cum = jnp.concatenate([jnp.zeros((1,), dtype), jnp.cumsum(cell)])  # (E,)
    length = cum[-1]
    target = fraction * length

    k = jnp.clip(jnp.searchsorted(cum, target, side="right") - 1, 0, edge.shape[0] - 2)
    lo, hi = edge[k], edge[k + 1]
    width = cum[k + 1] - cum[k]
    frac = jnp.where(width > 0, (target - cum[k]) / jnp.where(width > 0, width, 1.0), 0.0)
    u = lo + jnp.clip(frac, 0.0, 1.0) * (hi - lo)
    for _ in range(NEWTON_STEPS):
        residual = cum[k] + integral(lo, u) - target
        speed = _spline_speed(x, y, moments, n_knots, u)
        step = jnp.where(speed > 0, residual / jnp.where(speed > 0, speed, 1.0), 0.0)
        u = jnp.clip(u - step, lo, hi)
    u = u.at[0].set(0.0).at[-1].set(1.0)
    return u, length


def _resample_core(
    x: Float[Array, " M"],
    y: Float[Array, "M D"],
    n_knots: Int[Array, ""],
    n: int,
    spacing: Spacing,
    boundary: Boundary,
) -> tuple[Float[Array, "n D"], Float[Array, " n"], Float[Array, ""]]:
    """Resample one padded repetition.

    `x` is frame times `(M,)` in seconds, `y` angles `(M, D)` in degrees; only the
    first `n_knots` slots are used. Returns the samples `(n, D)`, their original
    times `(n,)` in seconds and the path length in degrees (only computed for
    arc-length spacing, NaN otherwise).
    """
    dtype = y.dtype
    x = x.astype(dtype)
    n_knots = jnp.asarray(n_knots, dtype=int)  # int32 from the caller; meets int64 indices
    t0 = x[0]
    span = x[n_knots - 1] - t0
    u_knots = (x - t0) / span  # padding slots are replaced inside the spline
    moments = spline_moments(u_knots, y, n_knots, boundary)
    grid = jnp.arange(n, dtype=dtype) / (n - 1)

    if spacing == "time":
        u = grid
        length = jnp.asarray(jnp.nan, dtype)
    else:
        u, length = _arclength_u(u_knots, y, moments, n_knots, grid)

    samples = spline_evaluate(u_knots, y, moments, n_knots, u)
    # Original time of each sample, seconds, with the endpoints exact.
    slot = jnp.arange(n)
    sample_times = jnp.where(slot == n - 1, x[n_knots - 1], t0 + u * span)
    sample_times = jnp.where(slot == 0, t0, sample_times)
    return samples, sample_times, length


_resample_one = jax.jit(_resample_core, static_argnames=("n", "spacing", "boundary"))
"""One repetition, `(M,)`, `(M, D)`; compiled once per bucket `M`, `D`, `n`, spacing, boundary."""


@functools.partial(jax.jit, static_argnames=("n", "spacing", "boundary"))
def _resample_batch(
    x: Float[Array, "R M"],
    y: Float[Array, "R M D"],
    n_knots: Int[Array, " R"],
    n: int,
    spacing: Spacing,
    boundary: Boundary,
) -> tuple[Float[Array, "R n D"], Float[Array, "R n"], Float[Array, " R"]]:
    """`_resample_core` vmapped over `R` repetitions padded to one bucket `M`."""
    return jax.vmap(lambda a, b, c: _resample_core(a, b, c, n, spacing, boundary))(x, y, n_knots)


def _check_options(n, spacing, boundary) -> None:
    if isinstance(n, bool) or not isinstance(n, int | np.integer):
        raise InputError(f"n: expected an integer number of samples >= 2, got {n!r}")
    if n < 2:
        raise InputError(f"n: expected at least 2 samples (both endpoints), got n = {n}")
    if spacing not in SPACINGS:
        raise InputError(f"spacing: expected one of {SPACINGS}, got {spacing!r}")
    check_boundary(boundary)


def _check_repetition(times, angles, label: str = ""):
    """Validate one repetition; returns `(times (T,), angles (T, D))` as arrays."""
    tname, aname = f"times{label}", f"angles{label}"
    times = float_array(tname, times, 1, "(T,)")
    angles = float_array(aname, angles, 2, "(T, D)")
    if times.ndim != 1:
        raise InputError(f"{tname}: expected shape (T,), got shape {times.shape}")
    if angles.ndim != 2:
        raise InputError(f"{aname}: expected shape (T, D), got shape {angles.shape}")
    t = times.shape[0]
    if angles.shape[0] != t:
        raise InputError(
            f"{aname}: expected one row per frame time, shape ({t}, D) to match {tname} of "
            f"shape {times.shape}, got shape {angles.shape}"
        )
    if angles.shape[1] < 1:
        raise InputError(f"{aname}: expected at least one angle (D >= 1), got shape {angles.shape}")
    if t < 2:
        raise InputError(f"{tname}: expected at least T = 2 frames for a spline, got T = {t}")
    if not is_traced(times):
        step = np.diff(times)
        bad = np.flatnonzero(~(step > 0))
        if bad.size:
            i = int(bad[0]) + 1
            raise InputError(
                f"{tname}: expected strictly increasing frame times, but {tname}[{i}] = "
                f"{times[i]!r} <= {tname}[{i - 1}] = {times[i - 1]!r}"
            )
    return times, angles


def _pad(times, angles, slots: int, dtype):
    """Pad a repetition to `slots` knots by repeating its last frame (the padding is ignored).

    NumPy for concrete inputs, so that no eager JAX operation compiles once per `T`.
    """
    xp = jnp if is_traced(times) or is_traced(angles) else np
    t = times.shape[0]
    times = xp.asarray(times, dtype)
    angles = xp.asarray(angles, dtype)
    times = xp.concatenate([times, xp.broadcast_to(times[-1], (slots - t,))])
    angles = xp.concatenate(
        [angles, xp.broadcast_to(angles[-1], (slots - t, angles.shape[1]))], axis=0
    )
    return times, angles


def _check_length(length, label: str = "") -> None:
    if is_traced(length):
        return
    if not float(length) > 0:
        raise InputError(
            f"angles{label}: the angle path has zero length (the repetition does not move); "
            "arc-length resampling is undefined for a repetition that does not move, use "
            'spacing="time"'
        )


def resample(
    times: Float[ArrayLike, " T"],
    angles: Float[ArrayLike, "T D"],
    n: int = 100,
    spacing: Spacing = "time",
    boundary: Boundary = "not-a-knot",
    return_times: bool = False,
) -> Float[Array, "n D"] | tuple[Float[Array, "n D"], Float[Array, " n"]]:
    """Resample one repetition onto `n` samples along a cubic spline (paper section 3).

    **Arguments:**

    - `times`: frame times, shape `(T,)`, seconds, finite and strictly increasing,
      `T >= 2`.
    - `angles`: joint angles at those frames, shape `(T, D)`, degrees, `D >= 1`.
    - `n`: number of output samples, an integer `>= 2`; the first and last
      samples are the first and last frames.
    - `spacing`: ``"time"`` for samples uniform in time, ``"arclength"`` for
      samples uniform in the arc length of the `D`-dimensional angle path (the
      paper's homogeneous re-sampling; a repetition that does not move is
      rejected).
    - `boundary`: spline boundary, ``"not-a-knot"`` (SciPy `CubicSpline`'s
      default) or ``"natural"``.
    - `return_times`: also return the original time of each sample.

    **Returns:** the samples, shape `(n, D)`, degrees; with `return_times`, the
    tuple `(samples, sample_times)` where `sample_times`, shape `(n,)`, seconds,
    runs from `times[0]` to `times[-1]`.

    One compilation serves every `T` in a bucket (`bucket_size`), for each `D`,
    `n`, `spacing` and `boundary`.
    """
    _check_options(n, spacing, boundary)
    times, angles = _check_repetition(times, angles)
    with jax.numpy_dtype_promotion("standard"):  # the target dtype, chosen explicitly
        dtype = jnp.result_type(times.dtype, angles.dtype, jnp.float32)
    t = times.shape[0]
    x, y = _pad(times, angles, bucket_size(t), dtype)
    samples, sample_times, length = _resample_one(
        x, y, np.int32(t), n=int(n), spacing=spacing, boundary=boundary
    )
    if spacing == "arclength":
        _check_length(length)
    if not return_times:
        return samples
    return samples, sample_times


def _check_repetitions(
    times_list, angles_list
) -> list[tuple[np.ndarray | Array, np.ndarray | Array]]:
    """Validate `resample_many`'s `R` repetitions (each named by its place in the lists,
    all of one `D`); returns `[(times (T_r,), angles (T_r, D))]`."""
    for name, value in (("times_list", times_list), ("angles_list", angles_list)):
        if isinstance(value, str | bytes) or not hasattr(value, "__iter__"):
            raise InputError(
                f"{name}: expected a sequence of arrays, one per repetition, got "
                f"{type(value).__name__}"
            )
    times_list, angles_list = list(times_list), list(angles_list)
    if len(times_list) != len(angles_list):
        raise InputError(
            f"angles_list: expected one angle array per times array, got {len(angles_list)} "
            f"angle arrays for {len(times_list)} times arrays"
        )
    if not times_list:
        raise InputError("times_list: expected at least one repetition, got none")
    reps = [
        _check_repetition(ti, ai, label=f"_list[{r}]")
        for r, (ti, ai) in enumerate(zip(times_list, angles_list, strict=True))
    ]
    d = reps[0][1].shape[1]
    for r, (_, a) in enumerate(reps):
        if a.shape[1] != d:
            raise InputError(
                f"angles_list[{r}]: expected D = {d} angles like angles_list[0], "
                f"got shape {a.shape}"
            )
    return reps


def resample_many(
    times_list: Sequence[Float[ArrayLike, " _T"]],  # ragged: each its own T
    angles_list: Sequence[Float[ArrayLike, "_T D"]],
    n: int = 100,
    spacing: Spacing = "time",
    boundary: Boundary = "not-a-knot",
    return_times: bool = False,
) -> Float[Array, "R n D"] | tuple[Float[Array, "R n D"], Float[Array, "R n"]]:
    """Resample `R` repetitions of possibly different lengths in one batched call.

    **Arguments:**

    - `times_list`: `R` arrays of frame times, repetition `r` of shape `(T_r,)`,
      seconds, strictly increasing, `T_r >= 2`.
    - `angles_list`: `R` arrays of joint angles, repetition `r` of shape
      `(T_r, D)`, degrees; the same `D` for all.
    - `n`, `spacing`, `boundary`, `return_times`: as for `resample`.

    **Returns:** the samples, shape `(R, n, D)`, degrees; with `return_times`,
    the tuple `(samples, sample_times)` with `sample_times` of shape `(R, n)`,
    seconds. Row `r` equals `resample(times_list[r], angles_list[r], ...)` up to
    rounding (batched kernels round differently in the last bit, about 1e-13
    relative after arc-length resampling).

    Every repetition is padded to the bucket of the longest one and the batch is
    one vmapped call.
    """
    _check_options(n, spacing, boundary)
    reps = _check_repetitions(times_list, angles_list)
    with jax.numpy_dtype_promotion("standard"):  # the target dtype, chosen explicitly
        dtype = jnp.result_type(*[a.dtype for rep in reps for a in rep], jnp.float32)
    counts = [rep[0].shape[0] for rep in reps]
    slots = bucket_size(max(counts))
    padded = [_pad(ti, ai, slots, dtype) for ti, ai in reps]
    # the batch too is padded to a power of two (with copies of the first repetition,
    # dropped after): files of 9, 10, 11 or 12 repetitions share one compiled program
    rows = bucket_size(len(padded), minimum=1)
    padded += [padded[0]] * (rows - len(padded))
    xp = jnp if any(is_traced(a) for p in padded for a in p) else np
    x = xp.stack([p[0] for p in padded])
    y = xp.stack([p[1] for p in padded])
    n_knots = np.asarray(counts + [counts[0]] * (rows - len(counts)), np.int32)
    samples, sample_times, length = _resample_batch(
        x, y, n_knots, n=int(n), spacing=spacing, boundary=boundary
    )
    r = len(counts)
    if xp is np:  # sliced on the host: an eager slice would compile once per count
        samples, sample_times, length = (
            jnp.asarray(np.asarray(a)[:r]) for a in (samples, sample_times, length)
        )
    else:
        samples, sample_times, length = samples[:r], sample_times[:r], length[:r]
    if spacing == "arclength" and not is_traced(length):
        for r, value in enumerate(np.asarray(length)):
            _check_length(value, label=f"_list[{r}]")
    if not return_times:
        return samples
    return samples, sample_times
