"""The true optimum over all sample subsets, for small problems.

For every k = 1..K the error E of every subset of k interior samples is
evaluated, in fixed-size chunks of subsets vmapped over gestures (one
compilation serves every chunk and every k), and the smallest kept. The count
of subsets, `sum_k C(N - 2, k)`, grows quickly: more than `MAX_SUBSETS` per
gesture is refused with a clear message. k <= 3 at N = 100 is 1.6e5 subsets.
"""

import functools
import itertools
from math import comb

import jax
import numpy as np
from jaxtyping import Array, Float, Int

from . import _jax  # noqa: F401  (float64)
from ._errors import InputError
from ._select import _error
from ._spline import Boundary

MAX_SUBSETS = 5_000_000
CHUNK = 4096


def subset_count(n_samples: int, k_max: int) -> int:
    """Number of subsets the exhaustive search evaluates for k = 1..k_max."""
    return sum(comb(n_samples - 2, k) for k in range(1, k_max + 1))


def check_feasible(n_samples: int, k_max: int) -> None:
    count = subset_count(n_samples, k_max)
    if count > MAX_SUBSETS:
        raise InputError(
            f"method='exhaustive': {count:,} subsets of N - 2 = {n_samples - 2} samples for "
            f"k = 1..{k_max} exceed the limit of {MAX_SUBSETS:,}; use fewer primitives "
            "(k <= 3 at N = 100 is feasible) or method='gradient'"
        )


@functools.partial(jax.jit, static_argnames="boundary")
def _chunk_errors(
    mean: Float[Array, "B N D"],
    wbeta: Float[Array, "B N D"],
    knots: Int[Array, "C M"],
    n_knots: Int[Array, ""],
    boundary: Boundary,
) -> Float[Array, "B C"]:
    def one(mean, wbeta):
        return jax.vmap(lambda kn: _error(mean, wbeta, kn, n_knots, boundary).sum())(knots)

    return jax.vmap(one)(mean, wbeta)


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
    endpoints alone). Ties go to the lexicographically first subset.
    """
    b, n, _ = mean.shape
    check_feasible(n, k_max)
    m = k_max + 2
    per_k = np.full((b, k_max, k_max), -1, np.int64)
    curve = np.empty((b, k_max + 1))
    base = np.zeros((1, m), np.int32)
    base[0, 1] = n - 1
    curve[:, 0] = np.asarray(_chunk_errors(mean, wbeta, np.repeat(base, CHUNK, 0), 2, boundary))[
        :, 0
    ]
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
            e = np.asarray(_chunk_errors(mean, wbeta, knots, k + 2, boundary))[:, :count]
            arg = np.argmin(e, axis=1)
            e_min = e[np.arange(b), arg]
            better = e_min < best_e
            best_e = np.where(better, e_min, best_e)
            best[better] = chunk[arg[better]]
        per_k[:, k - 1, :k] = best
        curve[:, k] = best_e
    return per_k, curve
