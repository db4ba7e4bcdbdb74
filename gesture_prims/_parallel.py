"""Compile once, run everywhere: JAX's persistent compilation cache and the gesture
axis sharded over local devices.

- `enable_compilation_cache(path)`: compiled programs are kept on disk, so a second
  `gesture-prims run` skips compilation. The CLI calls it.
- `gesture_mesh`, `shard_gestures`, `find_primitives_sharded`: the leading gesture
  axis split over every local device with `jax.sharding.Mesh` and `NamedSharding`
  (padded to a multiple of the device count); jit then runs each shard on its own
  device and the numbers equal the one-device call. For several hosts, call
  `jax.distributed.initialize()` on every host first: `jax.devices()` then lists all
  hosts' devices and the same mesh spans them.
"""

import os
from pathlib import Path

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from . import _jax  # noqa: F401  (float64)

AXIS = "gestures"


def default_cache_dir() -> Path:
    """``$GESTURE_PRIMS_CACHE`` or ``~/.cache/gesture-prims/jax``."""
    env = os.environ.get("GESTURE_PRIMS_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "gesture-prims" / "jax"


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path:
    """Keep compiled programs in `path` (default `default_cache_dir()`); idempotent.

    Every compilation is cached (no minimum compile time or size), so the many small
    programs of a run are reused by the next one.
    """
    folder = Path(path).expanduser() if path else default_cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder


def gesture_mesh(devices=None) -> Mesh:
    """A one-axis mesh named ``"gestures"`` over `devices` (default: all local devices)."""
    devices = jax.devices() if devices is None else list(devices)
    return Mesh(np.asarray(devices), (AXIS,))


def shard_gestures(x, mesh: Mesh) -> tuple[jax.Array, int]:
    """Pad the leading (gesture) axis of `x` to a multiple of the mesh size by repeating
    the last gesture and place it sharded over the mesh; returns `(array, original B)`."""
    x = np.asarray(x)
    b = x.shape[0]
    n_dev = mesh.devices.size
    pad = (-b) % n_dev
    if pad:
        x = np.concatenate([x, np.repeat(x[-1:], pad, axis=0)])
    spec = PartitionSpec(AXIS, *([None] * (x.ndim - 1)))
    return jax.device_put(x, NamedSharding(mesh, spec)), b


def find_primitives_sharded(mean, beta, n_primitives: int = 10, mesh: Mesh | None = None,
                            **kwargs):
    """`find_primitives` with the gesture axis `(B, N, D)` sharded over `mesh` (default
    all local devices); the padding is removed from the result."""
    from ._primitives import find_primitives

    mesh = gesture_mesh() if mesh is None else mesh
    mean_s, b = shard_gestures(mean, mesh)
    beta_s, _ = shard_gestures(beta, mesh)
    res = find_primitives(mean_s, beta_s, n_primitives, **kwargs)
    return jax.tree_util.tree_map(lambda a: a[:b], res)
