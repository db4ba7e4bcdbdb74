"""Cubic splines in JAX with a fixed maximum number of knots and a mask.

A spline is described by `M` knot slots of which the first `n_knots` are active
and sorted ascending; the remaining slots are padding and never influence the
result. One compiled function therefore serves every number of knots, which is
what lets the primitive search compile once for every k.

The spline is solved for its second derivatives `M_i` at the knots (the
"moments"), a tridiagonal system:

    h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1} = 6 (s_i - s_{i-1}),

with `h_i = x_{i+1} - x_i` and `s_i = (y_{i+1} - y_i) / h_i`. Boundaries follow
`scipy.interpolate.CubicSpline`:

- ``"natural"``: `M_0 = M_{n-1} = 0`.
- ``"not-a-knot"``: the third derivative is continuous at `x_1` and `x_{n-2}`.
  `M_0` and `M_{n-1}` are eliminated from the first and last interior rows,
  which keeps the system tridiagonal (and diagonally dominant). Two knots give
  the straight line, three the parabola through them.

Everything is differentiable with respect to both the knot values and the knot
times (the gradient placement needs the latter).
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from . import _jax  # noqa: F401  (float64)
from ._errors import InputError
from ._validate import (  # Boundary: defined once, beside BOUNDARIES
    Boundary,
    check_boundary,
    check_increasing,
    check_int,
    float_array,
    is_traced,
)


def _active(n_knots: Int[ArrayLike, ""]) -> Int[Array, ""]:
    """The active-knot count as JAX's default integer (that of `jnp.arange`), whatever
    integer the caller holds it in (the selection's are int32): row indices meet it
    without a mixed-dtype promotion. Counts are small; the cast keeps the value."""
    return jnp.asarray(n_knots, dtype=int)


def pad_knots(
    x: Float[Array, " M"], y: Float[Array, "M D"], n_knots: Int[ArrayLike, ""]
) -> tuple[Float[Array, " M"], Float[Array, "M D"]]:
    """Replace the padding slots by harmless knots past the last active one.

    Padding slot `i >= n` gets time `x_{n-1} + (i - n + 1)` and value `y_{n-1}`,
    so every interval has positive width and no NaN can leak into the solve.
    """
    n_knots = _active(n_knots)
    slot = jnp.arange(x.shape[0])
    active = slot < n_knots
    x_last = x[n_knots - 1]
    x = jnp.where(active, x, x_last + (slot - n_knots + 1).astype(x.dtype))
    y = jnp.where(active[:, None], y, y[n_knots - 1])
    return x, y


def tridiagonal_solve(
    lower: Float[Array, " M"],
    diag: Float[Array, " M"],
    upper: Float[Array, " M"],
    rhs: Float[Array, "M K"],
    unroll: int | bool = 1,
) -> Float[Array, "M K"]:
    """Solve a tridiagonal system `lower_i x_{i-1} + diag_i x_i + upper_i x_{i+1} = rhs_i`
    (`lower_0` and `upper_{M-1}` ignored) by Gaussian elimination without pivoting.

    The spline systems here are diagonally dominant, where this is LAPACK's `gtsv`
    step for step (gtsv pivots only where a subdiagonal entry exceeds the pivot), as
    two `lax.scan`s over the rows (forward elimination, back substitution). It is
    plain JAX on purpose: jaxlib's CPU `tridiagonal_solve` splits large batches over
    XLA's intra-op thread pool and blocks on them, which deadlocks when several host
    devices (`--xla_force_host_platform_device_count`) run programs on that pool at
    once (seen with 2 devices on 2 cores and 1024 gestures per device). The scans
    also compile faster than unrolled elimination; `unroll` (`lax.scan`'s) trades
    compile time for run time in hot loops. Differentiable by JAX's rules.
    """

    def forward(carry, row):
        d_prev, b_prev, u_prev = carry
        low, dia, up, r = row
        fact = low / d_prev
        d_i = dia - fact * u_prev
        b_i = r - fact[..., None] * b_prev
        return (d_i, b_i, up), (d_i, b_i)

    first = (diag[0], rhs[0], upper[0])
    _, (d, b) = jax.lax.scan(
        forward, first, (lower[1:], diag[1:], upper[1:], rhs[1:]), unroll=unroll
    )
    d = jnp.concatenate([diag[:1], d])
    b = jnp.concatenate([rhs[:1], b])

    def backward(x_next, row):
        d_i, b_i, u_i = row
        x_i = (b_i - u_i[..., None] * x_next) / d_i[..., None]
        return x_i, x_i

    last = b[-1] / d[-1][..., None]
    _, xs = jax.lax.scan(backward, last, (d[:-1], b[:-1], upper[:-1]), reverse=True, unroll=unroll)
    return jnp.concatenate([xs, last[None]])


def _spacings(x: Float[Array, " M"], dtype) -> tuple[Array, Array, Array]:
    """`h` `(M - 1,)` and per row `h_{i-1}`, `h_i` `(M,)` (1 out of range)."""
    h = jnp.diff(x).astype(dtype)
    one = jnp.ones((1,), dtype)
    return h, jnp.concatenate([one, h]), jnp.concatenate([h, one])


class SystemInputs(NamedTuple):
    """What the rows of the moment system are built from (`system_rows`), for `M` padded
    knots (see `pad_knots`) of `D` angles; times in the units of the knot times, values
    in those of the knot values (degrees)."""

    h: Float[Array, " M-1"]
    """The knot spacings `h_i = x_{i+1} - x_i`."""
    h_prev: Float[Array, " M"]
    """`h_{i-1}` of row `i` (1 at row 0)."""
    h_next: Float[Array, " M"]
    """`h_i` of row `i` (1 at row `M - 1`)."""
    s_prev: Float[Array, "M D"]
    """The slope `(y_i - y_{i-1}) / h_{i-1}` left of knot `i` (0 at row 0)."""
    s_next: Float[Array, "M D"]
    """The slope `(y_{i+1} - y_i) / h_i` right of knot `i` (0 at row `M - 1`)."""
    ends: tuple[Float[Array, ""], Float[Array, ""], Float[Array, ""], Float[Array, ""]]
    """`(h_0, h_1, h_{n-3}, h_{n-2})`, the spacings next to the ends (``"not-a-knot"``)."""


def system_inputs(
    x: Float[Array, " M"], y: Float[Array, "M D"], n_knots: Int[Array, ""] | int
) -> SystemInputs:
    """The spacings and slopes of padded knots `x` `(M,)`, `y` `(M, D)` (see `pad_knots`)
    with `n_knots` active, from which `system_rows` builds the moment system."""
    n = _active(n_knots)
    h, h_prev, h_next = _spacings(x, y.dtype)
    s = jnp.diff(y, axis=0) / h[:, None]  # (M-1, D)
    zero_d = jnp.zeros((1, y.shape[1]), y.dtype)
    i = jnp.maximum(n - 2, 0)
    return SystemInputs(
        h=h,
        h_prev=h_prev,
        h_next=h_next,
        s_prev=jnp.concatenate([zero_d, s]),
        s_next=jnp.concatenate([s, zero_d]),
        ends=(h_next[0], h_next[1], h_prev[i], h_next[i]),
    )


def spline_system(
    x: Float[Array, " M"],
    y: Float[Array, "M D"],
    n_knots: Int[Array, ""] | int,
    boundary: Boundary = "natural",
) -> tuple[Float[Array, " M"], Float[Array, " M"], Float[Array, " M"], Float[Array, "M D"]]:
    """The tridiagonal system for the moments, before the not-a-knot end moments.

    **Arguments:** as for `spline_moments`, with `x` and `y` already passed through
    `pad_knots` (every interval of positive width).

    **Returns:** `(lower, diag, upper, rhs)`, shapes `(M,)` x 3 and `(M, D)`: row `i`
    reads `lower_i z_{i-1} + diag_i z_i + upper_i z_{i+1} = rhs_i`. Rows 0, `n - 1`
    and the padding rows are identity rows with zero right-hand side; its solution
    `z` gives the moments through `moments_from_solution`.
    """
    inp = system_inputs(x, y, n_knots)
    return system_rows(
        jnp.arange(x.shape[0]),
        inp.h_prev,
        inp.h_next,
        inp.s_prev,
        inp.s_next,
        n_knots,
        inp.ends,
        boundary,
    )


def system_rows(
    row: Int[Array, "*R"],
    h_prev: Float[Array, "*R"],
    h_next: Float[Array, "*R"],
    s_prev: Float[Array, "*R D"],
    s_next: Float[Array, "*R D"],
    n_knots: Int[Array, ""] | int,
    ends: tuple[Float[Array, "*#R"], Float[Array, "*#R"], Float[Array, "*#R"], Float[Array, "*#R"]],
    boundary: Boundary = "natural",
) -> tuple[Float[Array, "*R"], Float[Array, "*R"], Float[Array, "*R"], Float[Array, "*R D"]]:
    """Rows `row` (any shape `R`) of the system of `spline_system`.

    **Arguments:**

    - `row`: the row indices `i`.
    - `h_prev`, `h_next`: the knot spacings `h_{i-1}` and `h_i` of each row (1 where
      the index is out of range).
    - `s_prev`, `s_next`: the slopes `(y_i - y_{i-1}) / h_{i-1}` and
      `(y_{i+1} - y_i) / h_i`, shape `R + (D,)` (0 out of range).
    - `n_knots`: active knots; `ends`: `(h_0, h_1, h_{n-3}, h_{n-2})` (the spacings
      next to the ends, for ``"not-a-knot"``; `h_{n-3}` taken at row `max(n - 2, 0)`).

    **Returns:** `(lower, diag, upper, rhs)` of those rows.
    """
    n = jnp.asarray(n_knots, dtype=row.dtype)  # the rows' integer (int32 in the selection)
    interior = (row >= 1) & (row <= n - 2)
    lower = jnp.where(interior, h_prev, 0.0)
    diag = jnp.where(interior, 2.0 * (h_prev + h_next), 1.0)
    upper = jnp.where(interior, h_next, 0.0)

    if boundary == "not-a-knot":
        h0, h1, a, b = ends  # first two intervals, last two intervals
        first = row == 1
        last = row == n - 2
        # n >= 4: eliminate M_0 from row 1 and M_{n-1} from row n-2.
        big = n >= 4
        diag = jnp.where(big & first, (h0 + h1) * (h0 + 2.0 * h1) / h1, diag)
        upper = jnp.where(big & first, (h1 * h1 - h0 * h0) / h1, upper)
        lower = jnp.where(big & first, 0.0, lower)
        diag = jnp.where(big & last, (a + b) * (2.0 * a + b) / a, diag)
        lower = jnp.where(big & last, (a * a - b * b) / a, lower)
        upper = jnp.where(big & last, 0.0, upper)
        # n == 3: one parabola, M_0 = M_1 = M_2.
        para = (n == 3) & first
        diag = jnp.where(para, 3.0 * (h0 + h1), diag)
        lower = jnp.where(para, 0.0, lower)
        upper = jnp.where(para, 0.0, upper)

    rhs = jnp.where(interior[..., None], 6.0 * (s_next - s_prev), 0.0)
    return lower, diag, upper, rhs


def moments_from_solution(
    z: Float[Array, "M D"],
    x: Float[Array, " M"],
    n_knots: Int[Array, ""] | int,
    boundary: Boundary = "natural",
) -> Float[Array, "M D"]:
    """The moments from the solution `z` of `spline_system` (padded knot times `x`):
    `z` itself for ``"natural"``; for ``"not-a-knot"`` the end moments `M_0` and
    `M_{n-1}` filled in from the third-derivative conditions."""
    if boundary != "not-a-knot":
        return z
    n = _active(n_knots)
    row = jnp.arange(x.shape[0])
    m0, m_last = not_a_knot_ends(z, x, n)
    z = z.at[0].set(m0)
    return jnp.where((row == n - 1)[:, None], m_last, z)


def not_a_knot_ends(
    z: Float[Array, "M D"], x: Float[Array, " M"], n_knots: Int[Array, ""] | int
) -> tuple[Float[Array, " D"], Float[Array, " D"]]:
    """The not-a-knot end moments `(M_0, M_{n-1})` from the solution `z` of
    `spline_system` (padded knot times `x`)."""
    n = _active(n_knots)
    _, h_prev, h_next = _spacings(x, z.dtype)
    i = jnp.maximum(n - 2, 1)
    return end_moments(z[1], z[2], z[i], z[i - 1], h_next[0], h_next[1], h_prev[i], h_next[i], n)


def end_moments(z1, z2, zi, zim1, h0, h1, a, b, n_knots):
    """`(M_0, M_{n-1})` of a not-a-knot spline from the solution rows 1, 2, `i` and
    `i - 1` (`i = max(n - 2, 1)`) and the spacings `h_0`, `h_1`, `a = h_{i-1}`, `b = h_i`
    (arrays of any matching shapes)."""
    n = _active(n_knots)
    m0 = z1 * (1.0 + h0 / h1) - z2 * (h0 / h1)
    m_last = zi * (1.0 + b / a) - zim1 * (b / a)
    m0 = jnp.where(n == 3, z1, m0)
    m_last = jnp.where(n == 3, z1, m_last)
    m0 = jnp.where(n == 2, 0.0, m0)
    m_last = jnp.where(n == 2, 0.0, m_last)
    return m0, m_last


def spline_moments(
    x: Float[Array, " M"],
    y: Float[Array, "M D"],
    n_knots: Int[Array, ""] | int,
    boundary: Boundary = "natural",
) -> Float[Array, "M D"]:
    """Second derivatives of the interpolating cubic spline at its knots.

    **Arguments:**

    - `x`: knot times, shape `(M,)`; the first `n_knots` strictly increasing.
    - `y`: knot values, shape `(M, D)`.
    - `n_knots`: number of active knots, `2 <= n_knots <= M` (may be traced).
    - `boundary`: ``"natural"`` or ``"not-a-knot"`` (static).

    **Returns:** the moments `M_i`, shape `(M, D)`; zero in padding slots.
    """
    n = _active(n_knots)
    x, y = pad_knots(x, y, n)
    lower, diag, upper, rhs = spline_system(x, y, n, boundary)
    z = tridiagonal_solve(lower, diag, upper, rhs)
    return moments_from_solution(z, x, n, boundary)


def spline_evaluate(
    x: Float[Array, " M"],
    y: Float[Array, "M D"],
    moments: Float[Array, "M D"],
    n_knots: Int[Array, ""] | int,
    t: Float[Array, " P"],
    derivative: int = 0,
) -> Float[Array, "P D"]:
    """Evaluate the spline given by its knots and moments at times `t`, shape `(P,)`.

    `derivative` (static) is 0 for values, 1 for the first derivative `dS/dt`.
    Times outside `[x_0, x_{n-1}]` extrapolate the end pieces, as SciPy does.
    Returns shape `(P, D)`.
    """
    n = _active(n_knots)
    x, y = pad_knots(x, y, n)
    # Per-piece polynomial y_i + c1 dx + c2 dx^2 + c3 dx^3 first (O(M D)), so each of the
    # P points costs a gather and three multiply-adds: several times faster than
    # evaluating the moment form at every point.
    c0, c1, c2, c3 = piece_polynomials(x, y, moments)
    # few knots: compare against all (vectorises); many: binary search
    method = "compare_all" if x.shape[0] <= 64 else "scan"
    piece = jnp.searchsorted(x, t, side="right", method=method).astype(n.dtype)  # int32
    i = jnp.clip(piece - 1, 0, n - 2)
    dx = (t - x[i])[:, None]
    if derivative == 1:
        return c1[i] + dx * (2.0 * c2[i] + dx * (3.0 * c3[i]))
    return c0[i] + dx * (c1[i] + dx * (c2[i] + dx * c3[i]))


def piece_polynomials(
    x: Float[Array, " M"], y: Float[Array, "M D"], moments: Float[Array, "M D"]
) -> tuple[Float[Array, "M-1 D"], ...]:
    """Coefficients `(c0, c1, c2, c3)`, each `(M - 1, D)`, of every piece in powers of
    the offset from its left knot: `S(t) = c0 + c1 dx + c2 dx^2 + c3 dx^3` on
    `[x_i, x_{i+1}]` (padded knots `x`, values `y`, moments `M`)."""
    h = jnp.diff(x)[:, None]
    m0, m1 = moments[:-1], moments[1:]
    c1 = (y[1:] - y[:-1]) / h - h * (2.0 * m0 + m1) / 6.0
    return y[:-1], c1, 0.5 * m0, (m1 - m0) / (6.0 * h)


def cubic_spline(
    x: Float[ArrayLike, " M"],
    y: Float[ArrayLike, " M *D"],
    t: Float[ArrayLike, " P"],
    n_knots: Int[ArrayLike, ""] | int | None = None,
    boundary: Boundary = "natural",
) -> Float[Array, " P *D"]:
    """Interpolate knots `(x, y)` with a cubic spline and evaluate it at `t`.

    **Arguments:**

    - `x`: knot times, shape `(M,)`, the first `n_knots` strictly increasing.
    - `y`: knot values, shape `(M, D)` (or `(M,)` for one curve).
    - `t`: evaluation times, shape `(P,)`.
    - `n_knots`: active knots (the first ones); default all `M`. May be traced,
      so one compiled function serves every count.
    - `boundary`: ``"natural"`` or ``"not-a-knot"`` (SciPy's semantics).

    **Returns:** values at `t`, shape `(P, D)` (or `(P,)` if `y` was 1-D).
    """
    x, y, t, n_knots = _check_spline_inputs(x, y, t, n_knots, boundary)
    y = jnp.asarray(y)
    squeeze = y.ndim == 1
    if squeeze:
        y = y[:, None]
    x = jnp.asarray(x, dtype=y.dtype)
    t = jnp.asarray(t, dtype=y.dtype)
    if n_knots is None:
        n_knots = x.shape[0]
    moments = spline_moments(x, y, n_knots, boundary)
    out = spline_evaluate(x, y, moments, n_knots, t)
    return out[:, 0] if squeeze else out


def _check_spline_inputs(x, y, t, n_knots, boundary):
    """`cubic_spline`'s arguments checked on the host (traced ones pass unchecked)."""
    check_boundary(boundary)
    x = float_array("x", x, 1, "(M,)")
    y = float_array("y", y, 1, "(M, D) or (M,)")
    t = float_array("t", t, 1, "(P,)")
    if not is_traced(x) and x.ndim != 1:
        raise InputError(f"x: expected knot times of shape (M,), got shape {x.shape}")
    if not is_traced(t) and t.ndim != 1:
        raise InputError(f"t: expected evaluation times of shape (P,), got shape {t.shape}")
    if not is_traced(y):
        if y.ndim > 2:
            raise InputError(f"y: expected knot values of shape (M, D) or (M,), got {y.shape}")
        if not is_traced(x) and y.shape[0] != x.shape[0]:
            raise InputError(
                f"y: expected one row per knot, {x.shape[0]} rows like x, got shape {y.shape}"
            )
        if y.ndim == 2 and y.shape[1] < 1:
            raise InputError(f"y: expected at least one curve (D >= 1), got shape {y.shape}")
    if is_traced(x):
        return x, y, t, n_knots
    m = x.shape[0]
    if n_knots is not None and not is_traced(n_knots):
        n_knots = check_int("n_knots", n_knots, lo=2, hi=m)
    active = m if n_knots is None or is_traced(n_knots) else n_knots
    if active < 2:
        raise InputError(f"x: expected at least 2 knots for a spline, got {active}")
    check_increasing("x", np.asarray(x)[:active], "knot times")
    return x, y, t, n_knots


cubic_spline_jit = jax.jit(cubic_spline, static_argnames="boundary")
