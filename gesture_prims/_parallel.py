"""Scale-out over devices and compile-time control, with JAX's own machinery.

- `enable_compilation_cache` (from `._jax`, which calls it on import): JAX's
  persistent compilation cache in a folder of ours, so that a second process loads
  the compiled selection loops instead of compiling them again.
- `use_host_devices`: split the CPU into several XLA host devices (before JAX starts
  its backend), so that the sharded path below runs one device per core.
- `gesture_mesh`, `shard_gestures`, `find_primitives_sharded`: the gesture axis
  sharded over all local devices (`jax.sharding.Mesh` with one axis ``"gestures"``
  and `NamedSharding`). Gestures are independent, so every device runs the
  selection's work queue on its own block of gestures (`jax.shard_map`); the
  numbers are exactly those of the one-device call.

Multi-host: after `jax.distributed.initialize()` in every process, `jax.devices()`
lists the devices of all hosts. With `gesture_mesh(jax.devices())` and the same
input in every process, `shard_gestures` builds the global array from each
process's own blocks (`jax.make_array_from_callback`), and ``"greedy"`` and
``"local"`` run across hosts; results are global arrays (fetch them with
`jax.experimental.multihost_utils.process_allgather`). ``"gradient"`` and
``"exhaustive"`` gather intermediate results on the host and need one process.
"""

import functools
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P
from jaxtyping import Array, ArrayLike, Float

from . import _jax  # noqa: F401  (float64, the compilation cache)
from ._criterion import DEFAULT_WEIGHTS
from ._gradient import refine_batch, refine_times
from ._jax import JIT_OPTIONS, default_cache_dir, enable_compilation_cache  # re-exported
from ._methods import Gradient, Method, as_method
from ._primitives import Primitives, solve_flat, unflatten, validate_inputs
from ._select import LOCAL_RTOL, select_batch
from ._spline import Boundary

if TYPE_CHECKING:
    from typing import Any, TypeAlias

    Device: TypeAlias = Any  # a `jax.Device` (which pyright takes for a variable)

AXIS = "gestures"


# --- devices and sharding --------------------------------------------------------------------


def use_host_devices(count: int | None = None) -> int:
    """Ask XLA for `count` CPU devices (default: one per core), for the sharded path.

    JAX reads this (its ``jax_num_cpu_devices`` option) when it starts its backends, so
    it must run before the first computation; it leaves an existing setting alone (the
    option set already, or ``--xla_force_host_platform_device_count`` in `XLA_FLAGS`).
    Accelerator devices are not affected.

    **Returns:** the number of CPU devices asked for, or 0 if it is too late (the
    backends are running) or `XLA_FLAGS` already says.
    """
    if "--xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return 0
    # attribute read (config.read refuses flags with a context manager; not in the stubs)
    if jax.config.jax_num_cpu_devices >= 0:  # pyright: ignore[reportAttributeAccessIssue]  # set already (-1: not set)
        return 0
    count = int(count or os.cpu_count() or 1)
    try:
        jax.config.update("jax_num_cpu_devices", count)
    except RuntimeError:  # JAX refuses it once its backends are running
        return 0
    return count


def gesture_mesh(devices: "Sequence[Device] | None" = None) -> Mesh:
    """A one-axis mesh (axis ``"gestures"``) over `devices` (default: all local devices)."""
    devices = jax.local_devices() if devices is None else list(devices)
    return Mesh(np.array(devices), (AXIS,))


def padded_size(n_gestures: int, mesh: Mesh) -> int:
    """`n_gestures` rounded up to a multiple of the mesh's device count."""
    size = mesh.devices.size
    return -(-n_gestures // size) * size


def shard_gestures(x: Float[ArrayLike, "B ..."], mesh: Mesh) -> tuple[Float[Array, "B2 ..."], int]:
    """Put `x` on the mesh, its leading (gesture) axis split over the devices.

    **Arguments:**

    - `x`: an array with the gestures on its first axis, shape `(B, ...)`.
    - `mesh`: from `gesture_mesh`.

    **Returns:** `(array, B)`: the array with `NamedSharding(mesh, P("gestures"))`,
    padded to `padded_size(B, mesh)` gestures by repeating the last one, and the
    original `B` (strip the padding from results with `[:B]`).
    """
    host = np.asarray(x)
    b = host.shape[0]
    pad = padded_size(b, mesh) - b
    if pad:
        host = np.concatenate([host, np.repeat(host[-1:], pad, axis=0)])
    sharding = NamedSharding(mesh, P(AXIS))
    if jax.process_count() == 1:
        return jax.device_put(host, sharding), b
    return jax.make_array_from_callback(host.shape, sharding, lambda index: host[index]), b


def _shard_map(f, **kw):
    """`jax.shard_map` without its replication checks (`jax.experimental.shard_map` on
    the jax versions before it was public)."""
    if hasattr(jax, "shard_map"):
        return jax.shard_map(f, check_vma=False, **kw)
    from jax.experimental.shard_map import shard_map  # noqa: PLC0415

    return shard_map(f, check_rep=False, **kw)


@functools.cache
def _sharded_refine(mesh: Mesh, boundary: Boundary, options: Gradient):
    spec = P(AXIS)

    def block(mean, wbeta, start):
        return refine_batch(mean, wbeta, start, boundary, options)

    run = _shard_map(block, mesh=mesh, in_specs=(spec, spec, spec), out_specs=(spec,) * 5)
    return jax.jit(run)


@functools.cache
def _sharded_select(mesh: Mesh, cap: int, boundary: Boundary, local: bool):
    spec = P(AXIS)

    def block(mean, wbeta, k, tolerance):
        return select_batch(mean, wbeta, k, cap, boundary, local, tolerance)

    run = _shard_map(
        block, mesh=mesh, in_specs=(spec, spec, P(), P()), out_specs=(spec, spec, spec)
    )
    return jax.jit(run, compiler_options=JIT_OPTIONS or None)


def find_primitives_sharded(
    mean: Float[ArrayLike, "... N D"],
    beta: Float[ArrayLike, "... N D"],
    *,
    n_primitives: int = 10,
    method: Method = "greedy",
    boundary: Boundary = "natural",
    weights: Sequence[float] | None = DEFAULT_WEIGHTS,
    threshold: float | None = None,
    mesh: "Mesh | Sequence[Device] | None" = None,
) -> Primitives:
    """`find_primitives` with the gestures sharded over the devices of `mesh`
    (`gesture_prims.find_primitives(..., devices=...)` calls this).

    **Arguments:** those of `gesture_prims.find_primitives` (the same meaning, shapes
    and checks; keyword-only after the arrays), and `mesh`: a one-axis mesh from
    `gesture_mesh`, or a sequence of devices (its mesh); default `gesture_mesh()` (all
    local devices).

    Each device runs the selection and the gradient refinement on its own block of
    gestures (`jax.shard_map`, a work queue per device; BFGS, whose optimistix linear
    operators do not run inside shard_map, as one jit partitioned over the sharded
    gesture axis). The blocks are padded to equal size with copies of the
    last gesture, which are removed from the result.

    **Returns:** the same `Primitives`, with the same numbers as the one-device call;
    its arrays are sharded over the mesh along the (flattened) gesture axis.
    """
    if mesh is None or not isinstance(mesh, Mesh):
        mesh = gesture_mesh(mesh)
    method = as_method(method)
    mean, beta, w, k = validate_inputs(
        mean, beta, n_primitives, method, boundary, weights, threshold
    )
    batch = mean.shape[:-2]
    n, d = mean.shape[-2:]
    dtype = mean.dtype
    flat_mean = np.asarray(mean).reshape((-1, n, d))
    flat_wbeta = (np.asarray(beta, dtype) * np.asarray(w, dtype)).reshape((-1, n, d))

    def select(mean, wbeta, k, cap, boundary, local, tolerance=LOCAL_RTOL):
        return _sharded_select(mesh, cap, boundary, local)(mean, wbeta, k, tolerance)

    def refine(mean, wbeta, start, boundary, options: Gradient):
        start = jax.device_put(start, NamedSharding(mesh, P(AXIS)))
        if not options.polishes:
            # optimistix's BFGS (and any solver object) does not run inside shard_map (its
            # linear operators compare shapes with shardings); jit partitions the solve
            return refine_times(mean, wbeta, start, boundary, options)
        return _sharded_refine(mesh, boundary, options)(mean, wbeta, start)

    placed_mean, n_flat = shard_gestures(flat_mean, mesh)
    placed_wbeta, _ = shard_gestures(flat_wbeta, mesh)
    flat = solve_flat(
        placed_mean,
        placed_wbeta,
        k,
        method,
        boundary,
        threshold,
        select=select,
        refine=refine,
    )
    flat = jax.tree.map(lambda a: a[:n_flat], flat)
    return unflatten(flat, batch)


__all__ = [
    "AXIS",
    "default_cache_dir",
    "enable_compilation_cache",
    "find_primitives_sharded",
    "gesture_mesh",
    "padded_size",
    "shard_gestures",
    "use_host_devices",
]
