"""Programs that a new process loads instead of tracing them again: the warm start.

JAX's persistent compilation cache (`gesture_prims._jax.enable_compilation_cache`) spares
a second process XLA's compilation, not the tracing of the Python functions and their
lowering to StableHLO, which JAX needs to compute the cache key. For the local search
(`_select.select_batch`, two work-queue loops) that is 2-3 s of every process on 2 CPU
cores, most of a warm start. `ExportedJit` keeps the lowered program of each argument
shape as a `jax.export` artifact (a flatbuffer, never a pickle) in the ``exported``
folder of the package's compilation cache. A new process reads it, and its
compilation is then found in the persistent cache without tracing anything.

An artifact's file name is a SHA-256 of the function's name, the argument shapes and
dtypes, the static arguments, the source of the whole package, the jax version, the
backend and the float64 mode, so an edited package or another jax never loads a stale
program. The artifacts are used only where the package's own cache is on (not with a
cache the user configured for JAX, which is left as it is), for arrays on one device,
and outside other traces (inside jit, vmap or grad the function is traced as usual).
An artifact that cannot be read is made again; one that cannot be made leaves the
plain `jax.jit` in place for that shape (one warning)."""

import functools
import hashlib
import inspect
import warnings
from collections.abc import Callable
from pathlib import Path

import jax
from jax.core import Tracer

from . import _jax
from ._files import content_key, write_bytes_atomic

FOLDER = "exported"  # under the compilation cache folder
SUFFIX = ".jaxexport"


@functools.cache
def source_digest() -> str:
    """SHA-256 of every Python file of the package (path and bytes): part of each
    artifact's key, so that any edit to the package makes new artifacts."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode() + b"\0")
        h.update(path.read_bytes())
    return h.hexdigest()


def artifact_folder() -> Path | None:
    """Where the artifacts go: ``exported`` in the compilation cache gesture-prims turned
    on, None where that cache is off or the cache in use is the user's own."""
    folder = _jax.package_cache_dir()
    return None if folder is None else folder / FOLDER


def _single_device(leaf) -> bool:
    devices = getattr(leaf, "devices", None)
    return devices is None or len(devices()) == 1


class ExportedJit:
    """`jax.jit(fn, static_argnames, compiler_options)`, whose lowered program is kept
    per argument shape as a `jax.export` artifact and read back by later processes
    (module docstring). Called like `fn`; the results are those of the plain jit."""

    def __init__(
        self,
        fn: Callable,
        static_argnames: tuple[str, ...] = (),
        compiler_options: dict[str, str] | None = None,
    ):
        self.fn = fn
        self.name = f"{fn.__module__}.{fn.__qualname__}"
        self.static_argnames = tuple(static_argnames)
        self.compiler_options = compiler_options or None
        self.jitted = jax.jit(
            fn, static_argnames=self.static_argnames, compiler_options=self.compiler_options
        )
        self._signature = inspect.signature(fn)
        self._calls: dict[str, Callable] = {}  # artifact key -> its jitted call
        self._failed: set[str] = set()
        functools.update_wrapper(self, fn)

    def __call__(self, *args, **kwargs):
        folder = artifact_folder()
        if folder is None:
            return self.jitted(*args, **kwargs)
        bound = self._signature.bind(*args, **kwargs)
        bound.apply_defaults()
        static = {k: v for k, v in bound.arguments.items() if k in self.static_argnames}
        names = [k for k in bound.arguments if k not in self.static_argnames]
        leaves, treedef = jax.tree.flatten([bound.arguments[k] for k in names])
        if any(isinstance(x, Tracer) for x in leaves) or not all(map(_single_device, leaves)):
            return self.jitted(*args, **kwargs)
        key = self._key(leaves, treedef, static)
        if key in self._failed:
            return self.jitted(*args, **kwargs)
        call = self._calls.get(key)
        if call is None:
            path = folder / f"{key}{SUFFIX}"
            exported = self._read(path) or self._export(path, key, leaves, treedef, names, static)
            if exported is None:
                return self.jitted(*args, **kwargs)
            call = jax.jit(exported.call, compiler_options=self.compiler_options)
            self._calls[key] = call
        return call(*leaves)

    def __getattr__(self, name: str):
        # the plain jit's own methods and attributes (`lower`, `trace`, `_cache_size`)
        if name == "jitted":
            raise AttributeError(name)
        return getattr(self.jitted, name)

    def _key(self, leaves: list, treedef, static: dict) -> str:
        return content_key(
            "gesture-prims exported v1",
            self.name,
            source_digest(),
            jax.__version__,
            jax.default_backend(),
            bool(jax.config.read("jax_enable_x64")),
            str(treedef),
            [str(jax.typeof(x)) for x in leaves],
            {k: repr(v) for k, v in static.items()},
            dict(self.compiler_options or {}),
        )

    @staticmethod
    def _read(path: Path):
        try:
            data = path.read_bytes()
        except OSError:
            return None
        try:
            return jax.export.deserialize(bytearray(data))
        except Exception:  # damaged, cut short or of another format: made again
            return None

    def _export(self, path: Path, key: str, leaves: list, treedef, names: list[str], static: dict):
        def flat(*flat_leaves):  # the function of the argument leaves alone: an artifact
            # holds plain arrays in and out, not the pytree types of the arguments
            values = jax.tree.unflatten(treedef, flat_leaves)
            return self.fn(**dict(zip(names, values, strict=True)), **static)

        flat.__name__, flat.__qualname__ = self.fn.__name__, self.fn.__qualname__
        try:
            exported = jax.export.export(jax.jit(flat, compiler_options=self.compiler_options))(
                *leaves
            )
            data = exported.serialize()
        except Exception as err:  # a program jax.export cannot keep: the plain jit
            self._failed.add(key)
            warnings.warn(
                f"gesture-prims: {self.name} is not kept for a warm start "
                f"({type(err).__name__}: {err})",
                RuntimeWarning,
                stacklevel=3,
            )
            return None
        try:
            write_bytes_atomic(path, bytes(data))
        except OSError:
            pass  # used in this process all the same; the next one makes it again
        return exported
