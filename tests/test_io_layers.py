"""`gesture_prims.io` sits below the pipeline: the readers and the dataset format are
plain Python and NumPy, and the builders that segment and resample (through JAX) live
above, in `gesture_prims._datasets`."""

import ast
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

import gesture_prims as gp

PACKAGE = Path(gp.__file__).resolve().parent
THIRD_PARTY = {"numpy", "jaxtyping"}  # jaxtyping: the annotations; it loads no JAX itself
PLAIN = {"_errors", "_files", "_checks", "_version", "kinematics"}
"""The package's modules io may import: each itself plain (checked below)."""
MOVED = ("build_dataset", "bvh_dataset", "csv_dataset", "msrc12_dataset", "own_dataset")


def _module_file(name: str) -> Path:
    """The file of the package module ``gesture_prims.<name>`` (dotted below the package)."""
    base = PACKAGE.joinpath(*name.split("."))
    return base / "__init__.py" if base.is_dir() else base.with_suffix(".py")


def _imports(name: str):
    """`(kind, target, function)` of every import statement in module `name`: kind
    ``"package"`` with the package module imported (dotted below ``gesture_prims``), or
    ``"external"`` with the top-level module; `function` the enclosing function's name,
    None at module level."""
    path = _module_file(name)
    here = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    tree = ast.parse(path.read_text(), str(path))
    scopes = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            for inner in ast.walk(node):
                scopes.setdefault(id(inner), node.name)
    for node in ast.walk(tree):
        where = scopes.get(id(node))
        if isinstance(node, ast.Import):
            for alias in node.names:
                top = alias.name.split(".")[0]
                if top == "gesture_prims":
                    yield "package", alias.name.partition(".")[2] or "__init__", where
                else:
                    yield "external", top, where
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                yield "external", (node.module or "").split(".")[0], where
                continue
            parts = here[: len(here) - (node.level - 1)] if node.level > 1 else list(here)
            base = [*parts, *(node.module.split(".") if node.module else [])]
            for alias in node.names:  # `from . import x` may name a module
                sub = ".".join([*base, alias.name])
                target = sub if _module_file(sub).exists() else ".".join(base)
                yield "package", target, where


def _io_modules() -> list[str]:
    return sorted(
        "io" if p.name == "__init__.py" else f"io.{p.stem}" for p in (PACKAGE / "io").glob("*.py")
    )


def _allowed(target: str) -> bool:
    return target == "io" or target.startswith("io.") or target.split(".")[0] in PLAIN


def test_io_imports_only_the_standard_library_numpy_and_plain_modules():
    bad = []
    for name in _io_modules():
        for kind, target, where in _imports(name):
            if name == "io" and where == "__getattr__" and target == "__init__":
                continue  # the deprecated builder names, loaded on first use only
            if kind == "external":
                ok = target in sys.stdlib_module_names or target in THIRD_PARTY
            else:
                ok = _allowed(target)
            if not ok:
                bad.append(f"{name}: {kind} {target}" + (f" (in {where})" if where else ""))
    assert not bad, bad


def test_the_plain_modules_io_reaches_import_no_jax():
    # every package module io reaches, followed transitively: stdlib, numpy, jaxtyping only
    seen, todo, bad = set(), list(_io_modules()), []
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        for kind, target, where in _imports(name):
            if where == "__getattr__" and name == "io":
                continue
            if kind == "external":
                if target not in sys.stdlib_module_names and target not in THIRD_PARTY:
                    bad.append(f"{name}: {target}")
            elif not _allowed(target):
                bad.append(f"{name}: gesture_prims.{target}")
            else:
                todo.append(target)
    assert not bad, bad
    assert {"_checks", "_errors", "kinematics", "kinematics._angles"} <= seen


def test_importing_io_alone_loads_no_jax():
    # the package's __init__ loads JAX, so io is imported under a bare package object
    code = (
        "import sys, types\n"
        f"pkg = types.ModuleType('gesture_prims'); pkg.__path__ = [{str(PACKAGE)!r}]\n"
        "sys.modules['gesture_prims'] = pkg\n"
        "import gesture_prims.io\n"
        "bad = sorted({m.split('.')[0] for m in sys.modules} & {'jax', 'jaxlib', "
        "'optimistix', 'equinox'} | {m for m in sys.modules if m in ("
        "'gesture_prims._segment', 'gesture_prims._resample', 'gesture_prims._spline', "
        "'gesture_prims._validate')})\n"
        "assert not bad, bad\n"
        "assert 'gesture_prims.io._bvh' in sys.modules\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_the_builders_are_top_level_names_and_not_in_io():
    from gesture_prims import _datasets

    for name in MOVED:
        assert getattr(gp, name) is getattr(_datasets, name)
        assert name in gp.__all__ and name in dir(gp)
        assert name not in gp.io.__all__ and name not in vars(gp.io)


@pytest.mark.parametrize("name", MOVED)
def test_the_old_io_names_warn_and_give_the_top_level_builder(name):
    with pytest.warns(
        DeprecationWarning, match=rf"gesture_prims\.io\.{name} is now gesture_prims\.{name}"
    ):
        got = getattr(gp.io, name)
    assert got is getattr(gp, name)


def test_other_missing_io_names_are_attribute_errors():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(AttributeError, match="has no attribute 'nope'"):
            gp.io.nope  # noqa: B018
