"""The true optimum over all sample subsets, for small problems.

For every k = 1..K the error E of every subset of k interior samples is
evaluated, in fixed-size chunks of subsets vmapped over gestures (one
compilation serves every chunk and every k), and the smallest kept. The count
of subsets, `sum_k C(N - 2, k)`, grows quickly: more than `MAX_SUBSETS` per
gesture is refused with a clear message. k <= 3 at N = 100 is 1.6e5 subsets.

How a subset's E costs O(k), not O(N): on a piece between knots a < b the
reconstruction is, in moment form (u = (t - t_a) / h, v = 1 - u, h = t_b - t_a),

    s(t) = m_a v + m_b u + h^2 / 6 (M_a A(v) + M_b A(u)),   A(x) = x^3 - x,

so with r = m - (m_a v + m_b u) the piece's share of E (eq. 12) is a quadratic in
c_a = h^2 M_a / 6 and c_b = h^2 M_b / 6 whose six coefficients -- the sums over the
piece's samples of w beta r^2, w beta r A(v), w beta r A(u), w beta A(v)^2,
w beta A(v) A(u), w beta A(u)^2 -- depend on the pair (a, b) alone. They are
tabulated once per gesture for all N^2 / 2 pairs; a subset then costs its
moments (a k x k tridiagonal solve) and k + 1 table lookups. The E reported for
the optimal sets is evaluated on the grid like every other method's; the table's
E agrees with it to rounding (1e-13 relative).
"""

import functools
import itertools
from math import comb

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from . import _jax  # noqa: F401  (float64)
from ._criterion import criterion_values, reconstruct_from_indices, sample_grid
from ._errors import InputError
from ._spline import Boundary, spline_moments

MAX_SUBSETS = 5_000_000
CHUNK = 4096
# gestures per block: the piece tables take 6 N^2 D doubles a gesture (1.9 MB at N = 100)
GESTURE_BLOCK = 256


def subset_count(n_samples: int, k_max: int) -> int:
    """Number of subsets the exhaustive search evaluates for k = 1..k_max."""
    return sum(comb(n_samples - 2, k) for k in range(1, k_max + 1))


def check_feasible(n_samples: int, k_max: int, max_subsets: int = MAX_SUBSETS) -> None:
    """Refuse (`InputError`) a search over more than `max_subsets` subsets per gesture
    (`Exhaustive.max_subsets`) before any work."""
    count = subset_count(n_samples, k_max)
    if count > max_subsets:
        raise InputError(
            f"n_primitives: with method='exhaustive', {count:,} subsets of N - 2 = "
            f"{n_samples - 2} samples for "
            f"k = 1..{k_max} exceed the limit of {max_subsets:,} (Exhaustive(max_subsets=...)); "
            "use fewer primitives (k <= 3 at N = 100 is feasible) or method='gradient'"
        )


def _piece_sums_one(
    mean: Float[Array, "N D"], wbeta: Float[Array, "N D"]
) -> Float[Array, "N 6 N D"]:
    """The six sums of the module docstring for every piece [a, b) of one gesture:
    entry `[a, :, b]`, over the samples a <= j < b (the knot b is interpolated, its
    residual is zero); zero where b <= a."""
    n = mean.shape[0]
    grid = sample_grid(n, mean.dtype)
    j = jnp.arange(n, dtype=jnp.int32)

    def for_start(a):
        h = grid - grid[a]  # (N_b,)
        inside = (j[None, :] >= a) & (j[None, :] < j[:, None])  # (N_b, N_j)
        u = jnp.where(inside, (grid[None, :] - grid[a]) / jnp.where(h > 0, h, 1.0)[:, None], 0.0)
        v = 1.0 - u
        av, au = (v * v * v - v)[..., None], (u * u * u - u)[..., None]
        r = mean[None] - (mean[a] * v[..., None] + mean[:, None, :] * u[..., None])
        w = jnp.where(inside[..., None], wbeta[None], 0.0)  # (N_b, N_j, D)
        wr, wav, wau = w * r, w * av, w * au
        return jnp.stack([wr * r, wr * av, wr * au, wav * av, wav * au, wau * au]).sum(2)

    return jax.lax.map(for_start, j)  # (N_a, 6, N_b, D)


def _subset_error(sums, mean, knots, n_knots, boundary):
    """E of the reconstruction through the grid samples `knots` (M,) (sorted, the
    first `n_knots` active) from the piece table `sums` (N, 6, N, D)."""
    n = mean.shape[0]
    grid = sample_grid(n, mean.dtype)
    x = grid[knots]
    moments = spline_moments(x, mean[knots], n_knots, boundary)
    a, b = knots[:-1], knots[1:]
    s = sums[a, :, b]  # (M - 1, 6, D)
    h2 = ((x[1:] - x[:-1]) ** 2 / 6.0)[:, None]
    ca, cb = h2 * moments[:-1], h2 * moments[1:]
    e = (
        s[:, 0]
        - 2.0 * (ca * s[:, 1] + cb * s[:, 2])
        + ca * ca * s[:, 3]
        + 2.0 * ca * cb * s[:, 4]
        + cb * cb * s[:, 5]
    )
    active = jnp.arange(knots.shape[0] - 1, dtype=jnp.int32) < n_knots - 1
    return jnp.sum(jnp.where(active[:, None], e, 0.0))


piece_sums = jax.jit(jax.vmap(_piece_sums_one))
"""`_piece_sums_one` over a batch of gestures: `(B, N, D)` twice -> `(B, N, 6, N, D)`."""


@functools.partial(jax.jit, static_argnames="boundary")
def subset_errors(
    sums: Float[Array, "B N 6 N D"],
    mean: Float[Array, "B N D"],
    knots: Int[Array, "C M"],
    n_knots: Int[Array, ""],
    boundary: Boundary,
) -> Float[Array, "B C"]:
    """E of every subset `knots` `(C, M)` (rows sorted grid indices, the first `n_knots`
    active, 0 and N - 1 included) for every gesture, from the piece tables `sums` of
    `piece_sums` (to rounding the E evaluated on the grid)."""

    def one(sums, mean):
        return jax.vmap(lambda kn: _subset_error(sums, mean, kn, n_knots, boundary))(knots)

    return jax.vmap(one)(sums, mean)


@functools.partial(jax.jit, static_argnames="boundary")
def _set_errors(
    mean: Float[Array, "B N D"],
    wbeta: Float[Array, "B N D"],
    knots: Int[Array, "B M"],
    n_knots: Int[Array, ""],
    boundary: Boundary,
) -> Float[Array, " B"]:
    """E on the grid of each gesture's own knot set (as the other methods evaluate it)."""

    def one(mean, wbeta, kn):
        recon = reconstruct_from_indices(mean, kn, n_knots, boundary)
        return criterion_values(mean, recon, wbeta).sum()

    return jax.vmap(one)(mean, wbeta, knots)


def exhaustive_primitives(
    mean: Float[Array, "B N D"],
    wbeta: Float[Array, "B N D"],
    k_max: int,
    boundary: Boundary,
) -> tuple[np.ndarray, np.ndarray]:
    """The optimal index set for every k = 1..k_max and every gesture.

    **Arguments:** `mean` and `wbeta` `(B, N, D)` as for `select_primitives`;
    `k_max` the largest k.

    **Returns:** `per_k` `(B, K, K)`: row k - 1 the optimal k-set, ascending, -1
    padded; `curve` `(B, K + 1)`: E with the optimal set at each k (entry 0 the
    endpoints alone), evaluated on the grid. Ties go to the lexicographically first
    subset.
    """
    b, n, _ = mean.shape
    check_feasible(n, k_max)
    if b > GESTURE_BLOCK:
        parts = [
            exhaustive_primitives(
                mean[i : i + GESTURE_BLOCK], wbeta[i : i + GESTURE_BLOCK], k_max, boundary
            )
            for i in range(0, b, GESTURE_BLOCK)
        ]
        indices, curves = (np.concatenate(p) for p in zip(*parts, strict=True))
        return indices, curves
    m = k_max + 2
    sums = piece_sums(mean, wbeta)
    per_k = np.full((b, k_max, k_max), -1, np.int64)
    curve = np.empty((b, k_max + 1))
    ends = np.zeros((b, m), np.int32)
    ends[:, 1] = n - 1
    curve[:, 0] = np.asarray(_set_errors(mean, wbeta, ends, 2, boundary))
    for k in range(1, k_max + 1):
        best_e = np.full(b, np.inf)
        best = np.zeros((b, k), np.int64)
        subsets = itertools.combinations(range(1, n - 1), k)
        while True:
            chunk = np.fromiter(
                itertools.chain.from_iterable(itertools.islice(subsets, CHUNK)), np.int32
            ).reshape(-1, k)
            if chunk.shape[0] == 0:
                break
            count = chunk.shape[0]
            knots = np.zeros((CHUNK, m), np.int32)
            knots[:, k + 1] = n - 1
            knots[:count, 1 : k + 1] = chunk
            knots[count:, 1 : k + 1] = chunk[0]  # padding rows: repeat a valid subset
            e = np.asarray(subset_errors(sums, mean, knots, k + 2, boundary))[:, :count]
            arg = np.argmin(e, axis=1)
            e_min = e[np.arange(b), arg]
            better = e_min < best_e
            best_e = np.where(better, e_min, best_e)
            best[better] = chunk[arg[better]]
        per_k[:, k - 1, :k] = best
        knots = np.zeros((b, m), np.int32)
        knots[:, 1 : k + 1] = best
        knots[:, k + 1] = n - 1
        curve[:, k] = np.asarray(_set_errors(mean, wbeta, knots, k + 2, boundary))
    return per_k, curve
