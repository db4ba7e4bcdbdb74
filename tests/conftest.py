"""Shared test helpers: random gesture sets and the plain NumPy/SciPy reference."""

import os
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
MSRC12 = SHARED / "data" / "msrc12"
# the one skip of every test that reads the shared MSRC-12 recordings
needs_msrc12 = pytest.mark.skipif(
    not MSRC12.is_dir(), reason=f"MSRC-12 data not found at {MSRC12} (a clone without ../shared)"
)


# The canonical problem size of the tests: a test whose point is not a particular size uses
# G gestures of R repetitions, N samples and D angles, so that the programs compiled for it
# (the selection compiles in 10-20 s per shape) serve every later test of the same pytest
# worker instead of compiling again.
CANON_G, CANON_R, CANON_N, CANON_D = 3, 6, 30, 4


def load_script(relative: str, name: str):
    """A script of the repository (e.g. ``experiments/benchmarks/dtw.py``) imported as a
    module named `name`, without running its ``main``."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, ROOT / relative)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def random_gestures(rng: np.random.Generator, g: int, r: int, n: int, d: int = 4) -> np.ndarray:
    """`g` random gestures, `r` noisy repetitions each, shape (g, r, n, d), degrees.

    Each gesture's mean is a random smooth curve (a few random sinusoids); the
    repetitions add a random smooth deviation whose size varies along the curve,
    so the density varies too.
    """
    t = np.linspace(0.0, 1.0, n)
    out = np.empty((g, r, n, d))
    for gi in range(g):
        freq = rng.uniform(0.3, 2.5, size=(3, d))
        phase = rng.uniform(0, 2 * np.pi, size=(3, d))
        amp = rng.uniform(10, 60, size=(3, d))
        arg = 2 * np.pi * freq[:, None] * t[None, :, None] + phase[:, None]
        mean = np.sum(amp[:, None] * np.sin(arg), axis=0)
        swell = 1 + np.sin(2 * np.pi * rng.uniform(0.5, 2) * t)
        spread = 0.5 + 4.0 * rng.uniform(size=d) * swell[:, None]
        for ri in range(r):
            wobble = np.sin(
                2 * np.pi * rng.uniform(0.5, 3, size=d) * t[:, None] + rng.uniform(0, 6, size=d)
            )
            noise = wobble * rng.normal(size=d) + 0.3 * rng.normal(size=(n, d))
            out[gi, ri] = mean + spread * noise
    return out


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True)
def _unchecked(request):
    """A test marked `unchecked` runs without jaxtyping's run-time checks (the session's
    ``--jaxtyping-packages``, pyproject.toml): one that feeds wrong types or shapes on
    purpose, to test the package's own checks (an `InputError` naming the argument) as a
    user, who runs no such hook, meets them; or one that drives the tracker emulator in
    real time, where the checks' cost on every record would miss its deadlines."""
    if request.node.get_closest_marker("unchecked") is None:
        yield
        return
    import jaxtyping

    before = jaxtyping.config.jaxtyping_disable
    jaxtyping.config.update("jaxtyping_disable", True)
    try:
        yield
    finally:
        jaxtyping.config.update("jaxtyping_disable", before)


def pytest_configure(config):
    """The persistent JAX compilation cache is off for the test session, set before any
    test module imports the package (which turns the cache on from `GESTURE_PRIMS_CACHE`),
    and inherited by the command-line subprocesses of the tests. Nothing is written to
    the user's own cache (~/.cache/gesture-prims, or one named by
    `JAX_COMPILATION_CACHE_DIR`, removed from the session's environment), and no test
    reads back an executable another process wrote: one shared session cache once
    crashed a pytest-xdist worker in CI (a native fault inside a jitted gradient
    selection). The cache itself is tested by tests/test_warm_start.py and
    tests/test_parallel.py, each case with its own folder.

    With the run-time checks on (``--jaxtyping-packages``, pyproject.toml), NumPy-style
    dtype promotion is strict in the session and in its subprocesses (jax
    reads `JAX_NUMPY_DTYPE_PROMOTION`): an operation that mixes dtypes without an
    explicit cast is an error, so no float32 or int silently widens (or narrows) a
    float64 computation."""
    os.environ["GESTURE_PRIMS_CACHE"] = "off"
    os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
    checks = bool(config.getoption("jaxtyping_packages", None))  # pyproject.toml
    if checks:
        os.environ["JAX_NUMPY_DTYPE_PROMOTION"] = "strict"
    import jax

    jax.config.update("jax_enable_compilation_cache", False)  # in case jax was set up before
    if checks:
        jax.config.update("jax_numpy_dtype_promotion", "strict")
