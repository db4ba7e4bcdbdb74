"""`find_primitives`: the one entry point to every placement method, and its result."""

import functools
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from . import _jax  # noqa: F401  (float64)
from ._criterion import DEFAULT_WEIGHTS
from ._errors import InputError
from ._exhaustive import check_feasible, exhaustive_primitives
from ._gradient import nearest_samples, refine_times, start_times
from ._methods import (  # noqa: F401  (METHODS, MethodName re-exported)
    METHODS,
    AbstractMethod,
    Exhaustive,
    Gradient,
    Greedy,
    Local,
    Method,
    MethodName,
    as_method,
)
from ._select import LOCAL_RTOL, capacity, select_primitives
from ._spline import Boundary
from ._validate import (
    check_boundary,
    check_int,
    check_number,
    check_samples,
    check_weights,
    float_array,
)

if TYPE_CHECKING:
    from typing import Any, TypeAlias

    Device: TypeAlias = Any  # a `jax.Device` (which pyright takes for a variable)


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
    - `solver_result`: `(..., K)` for ``"gradient"``, the optimistix result code
      of the solve with k primitives (0 = successful, see `solver_message`);
      0 for the other methods.
    - `kept_start`: `(..., K)` for ``"gradient"``, True where the solve failed
      or ended no better than its local start, which was then kept; False for
      the other methods.

    For ``"gradient"`` the indices are the nearest grid samples of the
    continuous times; for ``"exhaustive"`` the sets are in ascending order.
    """

    indices: Int[Array, "... K"]
    times: Float[Array, "... K"]
    error_curve: Float[Array, "... K+1"]
    n_used: Int[Array, "..."]
    indices_per_k: Int[Array, "... K K"]
    times_per_k: Float[Array, "... K K"]
    solver_result: Int[Array, "... K"]
    kept_start: Bool[Array, "... K"]


def solver_message(code: int) -> str:
    """The optimistix message for a `Primitives.solver_result` code ('' for success)."""
    import optimistix as optx

    code = check_int("code", code, lo=0, hi=len(optx.RESULTS) - 1)
    # an optimistix result is an equinox enumeration item, a pytree whose one leaf is the
    # code: the item of `code` is that structure with `code` as its leaf, and
    # `RESULTS[item]` its message
    item = jax.tree.unflatten(
        jax.tree.structure(optx.RESULTS.successful), [np.asarray(code, np.int32)]
    )
    return optx.RESULTS[item]


def _index_times(indices, n_samples, dtype):
    return jnp.where(indices >= 0, indices.astype(dtype) / (n_samples - 1), jnp.nan)


def validate_inputs(mean, beta, n_primitives, method: AbstractMethod, boundary, weights, threshold):
    """Check the arguments of `find_primitives` (raising `InputError`; `method` an object,
    see `as_method`); returns `mean` and `beta` as arrays, the weights `w` `(D,)` and
    `K`."""
    check_boundary(boundary)
    mean = float_array("mean", mean, 2, "(..., N, D)")
    beta = float_array("beta", beta, 2, "(..., N, D)", what="density", nonnegative=True)
    if mean.shape != beta.shape:
        raise InputError(f"beta: expected the shape of mean {mean.shape}, got {beta.shape}")
    n, d = mean.shape[-2:]
    check_samples("mean", n)
    if d < 1:
        raise InputError(f"mean: expected at least one angle (D >= 1), got shape {mean.shape}")
    w = check_weights(weights, d)
    k = check_int("n_primitives", n_primitives, lo=1, hi=n - 2)
    if threshold is not None:
        check_number("threshold", threshold)

    if isinstance(method, Exhaustive):
        check_feasible(n, k, method.max_subsets)
    return mean, beta, w, k


def find_primitives(
    mean: Float[ArrayLike, "... N D"],
    beta: Float[ArrayLike, "... N D"],
    *,
    n_primitives: int = 10,
    method: Method = "greedy",
    boundary: Boundary = "natural",
    weights: Sequence[float] | None = DEFAULT_WEIGHTS,
    threshold: float | None = None,
    devices: "Sequence[Device] | Mesh | None" = None,
) -> Primitives:
    """Find the primitives of one gesture `(N, D)` or of a batch `(..., N, D)` at once.

    **Arguments:**

    - `mean`: mean trajectories `m(t_j)`, shape `(..., N, D)`, degrees, on the
      grid `t_j = j / (N - 1)`.
    - `beta`: density `beta_i(t_j)`, shape `(..., N, D)` (`density_weights`).

    Everything after the arrays is keyword-only:

    - `n_primitives`: K, the most primitives to place, `1 <= K <= N - 2`.
    - `method`: a method object with its options, or its name (`METHODS`) for the
      default object: `Greedy()` or ``"greedy"`` (paper section 6); `Local()` or
      ``"local"`` (greedy with the one-step local optimisation of section 6.1 after
      every new primitive); `Gradient(...)` or ``"gradient"`` (the local solution at
      every k refined over continuous times with optimistix, never worse than its
      start); `Exhaustive()` or ``"exhaustive"`` (the optimum over all sample subsets
      at every k; small problems only). See `gesture_prims._methods`.
    - `boundary`: reconstruction spline boundary, ``"natural"`` or ``"not-a-knot"``.
    - `weights`: the criterion's per-angle weights `w`, `D` numbers summing to 1
      (eq. 11); None (default): `1/D` each, D taken from `mean` (0.25 for one limb).
    - `threshold`: stop as soon as E falls below this (E with 0 primitives
      included); `n_used` then says how many primitives were used.
    - `devices`: None (default): the default device; else the gestures are sharded
      over these devices (a sequence of `jax.Device`, or a one-axis `jax.sharding.Mesh`
      from `gesture_prims._parallel.gesture_mesh`), each running its own block, with
      the same numbers (`gesture_prims._parallel.find_primitives_sharded`).

    **Returns:** a `Primitives` result; every field has the batch shape of `mean`
    in front.

    Calling this for every K up to 10 compiles once per method and boundary
    (then once per doubling of K: see `_select.capacity`).
    """
    if devices is not None:
        from ._parallel import find_primitives_sharded  # it builds on this module

        return find_primitives_sharded(
            mean,
            beta,
            n_primitives=n_primitives,
            method=method,
            boundary=boundary,
            weights=weights,
            threshold=threshold,
            mesh=devices,
        )
    method = as_method(method)
    mean, beta, w, k = validate_inputs(
        mean, beta, n_primitives, method, boundary, weights, threshold
    )
    n, d = mean.shape[-2:]
    batch = mean.shape[:-2]
    flat_mean = jnp.asarray(mean).reshape((-1, n, d))
    flat_wbeta = (jnp.asarray(beta, mean.dtype) * jnp.asarray(w, mean.dtype)).reshape((-1, n, d))
    flat = solve_flat(flat_mean, flat_wbeta, k, method, boundary, threshold)
    return unflatten(flat, batch)


def unflatten(flat: Primitives, batch: tuple[int, ...]) -> Primitives:
    """A result for a flat batch `(B, ...)` reshaped to the batch shape `batch`."""
    return jax.tree.map(lambda a: a.reshape(batch + a.shape[1:]), flat)


def solve_flat(
    flat_mean: Float[Array, "B N D"],
    flat_wbeta: Float[Array, "B N D"],
    k: int,
    method: AbstractMethod,
    boundary: Boundary,
    threshold: float | None,
    select: Callable = select_primitives,
    refine: Callable = refine_times,
) -> Primitives:
    """`find_primitives` on validated input: a flat batch of means `(B, N, D)` and
    weighted densities `w_i beta_i` `(B, N, D)`, and a method object; every field of
    the result has the leading axis `B`. `select` and `refine` stand in for
    `select_primitives` and `refine_times` (same signatures): `gesture_prims._parallel`
    passes sharded ones."""
    if flat_mean.shape[0] == 0:  # no gestures: the greedy search gives every method's
        method = Greedy()  # empty result
    n = flat_mean.shape[1]
    dtype = flat_mean.dtype
    n_flat = flat_mean.shape[0]
    solver_result = jnp.zeros((n_flat, k), jnp.int32)
    kept_start = jnp.zeros((n_flat, k), bool)
    if isinstance(method, Exhaustive):
        per_k, curve = exhaustive_primitives(flat_mean, flat_wbeta, k, boundary)
        per_k, curve = jnp.asarray(per_k, jnp.int32), jnp.asarray(curve, dtype)
        order = per_k[:, -1]
        per_k_times = _index_times(per_k, n, dtype)
    else:
        cap = capacity(k)
        # the gradient method starts from the local solution (with its default tolerance)
        tolerance = method.tolerance if isinstance(method, Local) else LOCAL_RTOL
        order, per_k, curve = select(
            flat_mean,
            flat_wbeta,
            jnp.asarray(k),
            cap,
            boundary,
            not isinstance(method, Greedy),
            tolerance,
        )
        order, per_k, curve = order[:, :k], per_k[:, :k, :k], curve[:, : k + 1]
        per_k_times = _index_times(per_k, n, dtype)
    if isinstance(method, Gradient):
        per_k_times, curve_k, solver_result, kept_start = _refine(
            flat_mean, flat_wbeta, per_k, n, boundary, method, refine
        )
        curve = curve.at[:, 1:].set(curve_k)
        per_k = nearest_samples(per_k_times, n)
        order = per_k[:, -1]
    return _assemble(
        order,
        per_k,
        per_k_times,
        curve,
        solver_result,
        kept_start,
        0.0 if threshold is None else threshold,
        threshold is not None,
    )


@functools.partial(jax.jit, static_argnames="use_threshold")
def _assemble(
    order, per_k, per_k_times, curve, solver_result, kept_start, threshold, use_threshold
) -> Primitives:
    """The `Primitives` of a flat batch from every k's sets: those with `n_used`
    primitives, the first k whose E is below `threshold` (with `use_threshold`, static;
    else all K). One compiled function, not a few dozen small ones run one by one."""
    k = per_k.shape[1]
    if not use_threshold:
        n_used = jnp.full(order.shape[0], k, jnp.int32)
    else:
        below = curve < threshold
        n_used = jnp.where(jnp.any(below, axis=1), jnp.argmax(below, axis=1), k).astype(jnp.int32)
        slot = jnp.arange(k, dtype=jnp.int32)
        # the result is the set with n_used primitives (after local search, earlier
        # primitives may sit elsewhere than in the K-set)
        at_n = jnp.maximum(n_used - 1, 0)[:, None, None]
        row_valid = slot[None, :, None] < n_used[:, None, None]
        per_k = jnp.where(row_valid, per_k, -1)
        per_k_times = jnp.where(row_valid, per_k_times, jnp.nan)
        solver_result = jnp.where(slot[None] < n_used[:, None], solver_result, 0)
        kept_start = jnp.where(slot[None] < n_used[:, None], kept_start, False)
        order = jnp.take_along_axis(per_k, at_n, axis=1)[:, 0]
        curve = jnp.where(
            jnp.arange(k + 1, dtype=jnp.int32)[None, :] <= n_used[:, None], curve, jnp.nan
        )
    times = jnp.take_along_axis(per_k_times, jnp.maximum(n_used - 1, 0)[:, None, None], axis=1)[
        :, 0
    ]
    times = jnp.where(jnp.arange(k, dtype=jnp.int32)[None] < n_used[:, None], times, jnp.nan)

    return Primitives(
        indices=order,
        times=times,
        error_curve=curve,
        n_used=n_used,
        indices_per_k=per_k,
        times_per_k=per_k_times,
        solver_result=solver_result,
        kept_start=kept_start,
    )


def _refine(mean, wbeta, per_k, n, boundary, options: Gradient, refine: Callable = refine_times):
    """Refine from `n_starts` starts at every k, keep the best end; times back in
    selection order. Start 0 is the local solution, which a failed or no-better
    best end leaves in place (flagged)."""
    k = per_k.shape[1]
    cap = capacity(k)
    local, rank = _sorted_local(per_k, n, mean.dtype)
    starts = start_times(
        mean, wbeta, np.asarray(local), options.n_starts, boundary, options.seed
    )  # (B, S, K, K)
    starts = np.pad(starts, ((0, 0), (0, 0), (0, 0), (0, cap - k)), constant_values=np.nan)
    times, e, code, kept, _ = refine(mean, wbeta, starts, boundary, options)
    return _best_start(per_k, rank, times, e, code, kept)


@functools.partial(jax.jit, static_argnames=("n", "dtype"))
def _sorted_local(per_k, n, dtype):
    """The local solution's times per k sorted (NaN padded) `(B, K, K)`, and each
    slot's sorted position `(B, K, K)`."""
    local = jnp.where(per_k >= 0, per_k.astype(dtype) / (n - 1), jnp.inf)
    rank = jnp.argsort(jnp.argsort(local, axis=-1), axis=-1)  # sorted position of each slot
    local = jnp.sort(local, axis=-1)
    return jnp.where(jnp.isinf(local), jnp.nan, local), rank


@jax.jit
def _best_start(per_k, rank, times, e, code, kept):
    """Of `refine_times`'s ends `(B, S, K, ...)` the best of each (gesture, k), start 0
    (the local solution) on ties and where none is better; times in selection order."""
    k = per_k.shape[1]
    times = times[..., :k]
    e_local = e[:, 0]  # start 0 never ends worse than the local solution
    best = jnp.argmin(e, axis=1)  # (B, K), first (the local start) on ties
    pick = lambda a: jnp.take_along_axis(a, best[:, None], axis=1)[:, 0]  # noqa: E731
    e_best = pick(e)
    improved = e_best < e_local
    best = jnp.where(improved, best, 0)
    kept = jnp.where(improved, False, kept[:, 0])
    times = jnp.take_along_axis(times, best[:, None, :, None], axis=1)[:, 0]
    times = jnp.take_along_axis(times, rank, axis=-1)
    times = jnp.where(per_k >= 0, times, jnp.nan)
    e_out = jnp.where(improved, e_best, e_local)
    code = jnp.take_along_axis(code, best[:, None], axis=1)[:, 0]
    return times, e_out, code.astype(jnp.int32), kept
