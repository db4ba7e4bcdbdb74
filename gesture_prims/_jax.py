"""JAX settings shared by the numerical modules (imported first by every one of them).

- ``jax_enable_x64``: arrays are float64 unless the caller passes float32 (the
  accelerator mode: every function keeps the floating dtype of its inputs).
- The persistent compilation cache (`enable_compilation_cache`), on from the first
  import: a second process loads the compiled programs from disk instead of
  compiling them again. The folder is ``$GESTURE_PRIMS_CACHE`` if set, else
  ``~/.cache/gesture-prims/jax``; ``GESTURE_PRIMS_CACHE=off`` (or ``0``, ``none``,
  ``false``, ``no``) leaves the cache off. A cache the user configured for JAX
  (``jax_compilation_cache_dir`` set before the import, e.g. by
  ``JAX_COMPILATION_CACHE_DIR``, or ``jax_enable_compilation_cache`` turned off) is
  left as it is. A folder that cannot be created or written gives one warning and no
  cache.
- `JIT_OPTIONS`: the XLA options of the selection loops.
"""

import os
import tempfile
import warnings
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

CACHE_ENV = "GESTURE_PRIMS_CACHE"
CACHE_OFF = ("off", "0", "none", "false", "no")  # values of $GESTURE_PRIMS_CACHE, any case

_warned = False
_ours: Path | None = None  # the folder enable_compilation_cache turned on, if any


def default_cache_dir() -> Path | None:
    """The compilation cache folder of gesture-prims: ``$GESTURE_PRIMS_CACHE`` if set,
    else ``~/.cache/gesture-prims/jax``; None where ``$GESTURE_PRIMS_CACHE`` is one of
    `CACHE_OFF` (case-insensitive)."""
    env = os.environ.get(CACHE_ENV, "").strip()
    if env.lower() in CACHE_OFF:
        return None
    return Path(env).expanduser() if env else Path.home() / ".cache" / "gesture-prims" / "jax"


def _writable(folder: Path) -> str | None:
    """None if `folder` exists (created if missing) and a file can be written in it,
    else why not."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        return f"{type(err).__name__}: {err}"
    return None


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path | None:
    """Turn on JAX's persistent compilation cache in `path` (created if missing).

    Importing gesture-prims calls it without `path`; the command line calls it with
    ``--cache-dir``.

    **Arguments:**

    - `path`: the cache folder. None: the cache already in use if there is one (the
      user's own, ``jax_compilation_cache_dir`` set before, e.g. from
      ``JAX_COMPILATION_CACHE_DIR``, or the one this function turned on), else
      `default_cache_dir()`; nothing where the user turned
      ``jax_enable_compilation_cache`` off. A `path` given is used whatever was
      configured before.

    Every compilation is cached in a folder of ours, however short or small
    (`jax_persistent_cache_min_compile_time_secs` 0 and
    `jax_persistent_cache_min_entry_size_bytes` -1), since the point is a fast second
    start: the selection and the criterion are many small programs. Calling it again
    with the same folder does nothing; with another folder it switches to that one. A
    folder that cannot be created or written leaves the cache off (a warning, once per
    process), and the computation runs as without a cache.

    **Returns:** the cache folder in use, absolute; None where no cache is on
    (disabled, or the folder is unusable).
    """
    global _warned, _ours
    from jax.experimental.compilation_cache import compilation_cache as cc

    # the cache flags are registered at runtime, unseen by pyright, and jax.config.read
    # raises for flags with a context manager: read as attributes
    current = jax.config.jax_compilation_cache_dir  # pyright: ignore[reportAttributeAccessIssue]
    if path is None:
        if not jax.config.jax_enable_compilation_cache:  # pyright: ignore[reportAttributeAccessIssue]
            return None  # turned off by the user
        if current is not None:
            return Path(current)  # the user's own cache, or ours already on
    try:
        folder = default_cache_dir() if path is None else Path(path).expanduser()
        if folder is None:
            return None
        folder = folder.resolve()
        why = _writable(folder)
    except (OSError, RuntimeError) as err:  # RuntimeError: no home folder to be found
        folder, why = Path(path or "~/.cache/gesture-prims/jax"), f"{type(err).__name__}: {err}"
    if why is not None:
        if not _warned:
            _warned = True
            warnings.warn(
                f"gesture-prims: compilation cache off, {folder} is not usable "
                f"({why}); set {CACHE_ENV} to another folder, or to 'off'",
                RuntimeWarning,
                stacklevel=2,
            )
        return None
    if current != str(folder):
        if current is not None:
            cc.reset_cache()  # the cache object keeps its folder once it is first used
        jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    _ours = folder
    return folder


def package_cache_dir() -> Path | None:
    """The compilation cache folder gesture-prims turned on (`enable_compilation_cache`)
    while it is the one in use; None where the cache is off or is the user's own (set
    for JAX before the import), which the package adds nothing to."""
    # the flags are registered at runtime, unseen by pyright, and jax.config.read
    # raises for flags with a context manager: read as attributes
    enabled = jax.config.jax_enable_compilation_cache  # pyright: ignore[reportAttributeAccessIssue]
    if _ours is None or not enabled:
        return None
    current = jax.config.jax_compilation_cache_dir  # pyright: ignore[reportAttributeAccessIssue]
    return _ours if current == str(_ours) else None


enable_compilation_cache()


def _compiler_options() -> dict[str, str]:
    """XLA options for the selection loops (`_select.select_primitives` and the per-device
    blocks of `_parallel`): YNNPACK fusions off.

    On the CPU backend XLA hands reductions and small dots to YNNPACK, which makes it
    write their elementwise inputs to memory first; for these loops (many small
    arrays per step) that costs 20-25 % of the local search's time. The option is a
    field of XLA's debug options (ignored by other backends); it is set only for the
    jax versions this was measured with, where the field is known to exist."""
    if (0, 10) <= jax.__version_info__[:2] < (0, 11):
        return {"xla_cpu_experimental_ynn_fusion_type": ""}
    return {}


JIT_OPTIONS = _compiler_options()
