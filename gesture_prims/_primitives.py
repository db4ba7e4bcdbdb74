"""`find_primitives`: the one entry point to every placement method, and its result."""

from collections.abc import Sequence
from typing import Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from . import _jax  # noqa: F401  (float64)
from ._criterion import DEFAULT_WEIGHTS
from ._errors import InputError
from ._select import capacity, select_primitives
from ._spline import Boundary
from ._validate import check_boundary, check_samples, check_weights, float_array

Method = Literal["greedy", "local"]
METHODS = ("greedy", "local")


class Primitives(eqx.Module):
    """Primitives found for one gesture or a batch of them.

    - `indices`: `(..., K)` sample index of each primitive, in selection order;
      -1 for primitives beyond `n_used`.
    - `times`: `(..., K)` primitive times in `(0, 1)` (`index / (N - 1)` for the
      discrete methods); NaN beyond `n_used`.
    - `error_curve`: `(..., K + 1)` total error E with 0, 1, ..., K primitives;
      NaN past `n_used` when a threshold stopped the search.
    - `n_used`: `(...)` number of primitives used: K, or fewer when `threshold`
      was reached first.
    - `indices_per_k`: `(..., K, K)` row k - 1 is the index set with k
      primitives (selection order, -1 padded). For greedy it is a prefix of
      `indices`; after local optimisation earlier primitives may have moved.
    - `times_per_k`: `(..., K, K)` the same as times (NaN padded).
    """

    indices: Int[Array, "... K"]
    times: Float[Array, "... K"]
    error_curve: Float[Array, "... K+1"]
    n_used: Int[Array, "..."]
    indices_per_k: Int[Array, "... K K"]
    times_per_k: Float[Array, "... K K"]


def _index_times(indices, n_samples, dtype):
    return jnp.where(indices >= 0, indices.astype(dtype) / (n_samples - 1), jnp.nan)


def find_primitives(
    mean: Float[Array, "... N D"],
    beta: Float[Array, "... N D"],
    n_primitives: int = 10,
    method: Method = "greedy",
    boundary: Boundary = "natural",
    weights: Sequence[float] = DEFAULT_WEIGHTS,
    threshold: float | None = None,
) -> Primitives:
    """Find the primitives of one gesture `(N, D)` or of a batch `(..., N, D)` at once.

    **Arguments:**

    - `mean`: mean trajectories `m(t_j)`, shape `(..., N, D)`, degrees, on the
      grid `t_j = j / (N - 1)`.
    - `beta`: density `beta_i(t_j)`, shape `(..., N, D)` (`density_weights`).
    - `n_primitives`: K, the most primitives to place, `1 <= K <= N - 2`.
    - `method`: ``"greedy"`` (paper section 6) or ``"local"`` (greedy with the
      one-step local optimisation of section 6.1 after every new primitive).
    - `boundary`: reconstruction spline boundary, ``"natural"`` or ``"not-a-knot"``.
    - `weights`: the criterion's per-angle weights `w`, summing to 1 (eq. 11).
    - `threshold`: stop as soon as E falls below this (E with 0 primitives
      included); `n_used` then says how many primitives were used.

    **Returns:** a `Primitives` result; every field has the batch shape of `mean`
    in front.

    Calling this for every K up to 16 compiles once per method and boundary
    (then once per doubling of K).
    """
    if method not in METHODS:
        raise InputError(f"method: expected one of {METHODS}, got {method!r}")
    check_boundary(boundary)
    mean = float_array("mean", mean, 2, "(..., N, D)")
    beta = float_array("beta", beta, 2, "(..., N, D)")
    if mean.shape != beta.shape:
        raise InputError(
            f"beta: expected the shape of mean {mean.shape}, got {beta.shape}"
        )
    n, d = mean.shape[-2:]
    check_samples("mean", n)
    w = check_weights(weights, d)
    if np.any(beta < 0):
        raise InputError("beta: expected a non-negative density, found negative values")
    k = int(n_primitives)
    if k != n_primitives or not 1 <= k <= n - 2:
        raise InputError(
            f"n_primitives: expected an integer from 1 to N - 2 = {n - 2} "
            f"(interior samples), got {n_primitives!r}"
        )
    if threshold is not None and not np.isfinite(threshold):
        raise InputError(f"threshold: expected a finite number or None, got {threshold!r}")

    batch = mean.shape[:-2]
    dtype = mean.dtype
    flat_mean = jnp.asarray(mean).reshape((-1, n, d))
    flat_wbeta = (jnp.asarray(beta, dtype) * jnp.asarray(w, dtype)).reshape((-1, n, d))
    cap = capacity(k)
    order, per_k, curve = select_primitives(
        flat_mean, flat_wbeta, jnp.asarray(k), cap, boundary, method == "local"
    )
    order, per_k, curve = order[:, :k], per_k[:, :k, :k], curve[:, : k + 1]

    if threshold is None:
        n_used = jnp.full(order.shape[0], k, jnp.int32)
    else:
        below = curve < threshold
        n_used = jnp.where(jnp.any(below, axis=1), jnp.argmax(below, axis=1), k).astype(jnp.int32)
        slot = jnp.arange(k)
        # the result is the set with n_used primitives (after local search, earlier
        # primitives may sit elsewhere than in the K-set)
        at_n = jnp.take_along_axis(per_k, jnp.maximum(n_used - 1, 0)[:, None, None], axis=1)
        order = jnp.where(slot[None, :] < n_used[:, None], at_n[:, 0], -1)
        per_k = jnp.where(slot[None, :, None] < n_used[:, None, None], per_k, -1)
        curve = jnp.where(jnp.arange(k + 1)[None, :] <= n_used[:, None], curve, jnp.nan)

    return Primitives(
        indices=order.reshape(batch + (k,)),
        times=_index_times(order, n, dtype).reshape(batch + (k,)),
        error_curve=curve.reshape(batch + (k + 1,)),
        n_used=n_used.reshape(batch),
        indices_per_k=per_k.reshape(batch + (k, k)),
        times_per_k=_index_times(per_k, n, dtype).reshape(batch + (k, k)),
    )
