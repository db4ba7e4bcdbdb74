"""The persistent compilation cache is on from ``import gesture_prims`` (gesture_prims._jax):
where it goes, how it is turned off, that a cache the user configured is left alone, and
that an unusable folder does not break the import. Each case is a fresh process (the
cache is set up at import); its HOME is a temporary folder, so nothing here can reach
the user's real cache."""

import json
import os
import subprocess
import sys
import textwrap

import pytest
from conftest import ROOT

# Imports the package (optionally after configuring JAX itself), runs one small jitted
# call and prints what JAX was left with, the warnings, and the cache hits.
SCRIPT = textwrap.dedent("""
    import json, sys, warnings
    warnings.simplefilter("always")
    with warnings.catch_warnings(record=True) as caught:
        import jax
        if len(sys.argv) > 1:
            jax.config.update("jax_compilation_cache_dir", sys.argv[1])
        from jax._src import monitoring
        hits = []
        monitoring.register_event_listener(
            lambda name, **kw: hits.append(name) if "cache_hits" in name else None)
        import gesture_prims  # noqa: F401
        float(jax.jit(lambda x: (x * x).sum())(jax.numpy.arange(3.0)))
    print(json.dumps({
        "dir": jax.config.jax_compilation_cache_dir,
        "min_compile_s": jax.config.jax_persistent_cache_min_compile_time_secs,
        "warnings": [str(w.message) for w in caught if "gesture-prims" in str(w.message)],
        "hits": len(hits)}))
""")


def run(tmp_path, env: dict, *args: str) -> dict:
    """`SCRIPT` in a fresh process with `env` added to a clean environment (no cache
    settings inherited from the test session, HOME under `tmp_path`)."""
    base = {
        k: v
        for k, v in os.environ.items()
        if k
        not in ("GESTURE_PRIMS_CACHE", "JAX_COMPILATION_CACHE_DIR", "JAX_ENABLE_COMPILATION_CACHE")
    }
    base.update(
        JAX_PLATFORMS="cpu",
        HOME=str(tmp_path / "home"),
        PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    )
    base.update(env)
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, *args], capture_output=True, text=True, env=base, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def entries(folder) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith("-cache"))


def test_import_turns_the_cache_on_in_the_named_folder(tmp_path):
    cache = tmp_path / "cache"
    first = run(tmp_path, {"GESTURE_PRIMS_CACHE": str(cache)})
    assert first["dir"] == str(cache.resolve())
    assert first["min_compile_s"] == 0.0  # every program is kept, however quick
    assert first["warnings"] == []
    written = entries(cache)
    assert written  # the small jitted call was written
    second = run(tmp_path, {"GESTURE_PRIMS_CACHE": str(cache)})
    assert second["hits"] > first["hits"]  # and read back by the next process
    assert entries(cache) == written
    assert not (tmp_path / "home" / ".cache").exists()


def test_default_folder_is_under_home(tmp_path):
    out = run(tmp_path, {})
    folder = tmp_path / "home" / ".cache" / "gesture-prims" / "jax"
    assert out["dir"] == str(folder.resolve())
    assert entries(folder)


@pytest.mark.parametrize("value", ["off", "NONE"])
def test_disable_value_leaves_the_cache_off(tmp_path, value):
    out = run(tmp_path, {"GESTURE_PRIMS_CACHE": value})
    assert out["dir"] is None
    assert out["warnings"] == []
    assert not (tmp_path / "home" / ".cache").exists()
    assert not (tmp_path / value).exists()


def test_users_jax_cache_from_the_environment_is_left_alone(tmp_path):
    mine = tmp_path / "mine"
    out = run(
        tmp_path,
        {"JAX_COMPILATION_CACHE_DIR": str(mine), "GESTURE_PRIMS_CACHE": str(tmp_path / "ours")},
    )
    assert out["dir"] == str(mine)
    assert out["min_compile_s"] == 1.0  # JAX's default threshold, not ours
    assert not (tmp_path / "ours").exists()


def test_users_jax_cache_set_in_python_is_left_alone(tmp_path):
    mine = tmp_path / "mine"
    out = run(tmp_path, {"GESTURE_PRIMS_CACHE": str(tmp_path / "ours")}, str(mine))
    assert out["dir"] == str(mine)
    assert out["min_compile_s"] == 1.0
    assert not (tmp_path / "ours").exists()


@pytest.mark.parametrize("where", ["env", "home"])
def test_unusable_folder_warns_once_and_runs_without_cache(tmp_path, where):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    # a folder under a regular file cannot be created (even by root, unlike a
    # read-only permission): the cache named by the variable, or a home that is a file
    env = (
        {"GESTURE_PRIMS_CACHE": str(blocker / "cache")}
        if where == "env"
        else {"HOME": str(blocker)}
    )
    out = run(tmp_path, env)
    assert out["dir"] is None
    assert len(out["warnings"]) == 1
    assert "compilation cache off" in out["warnings"][0]
    assert blocker.read_text() == "not a folder"


# The selection of `find_primitives` in a fresh process: which functions JAX traced, and
# the result, written to the .npy file named by the second argument. The smallest
# problem (one gesture of N = 8, k = 2): the programs kept do not depend on its size.
EXPORT_SCRIPT = textwrap.dedent("""
    import json, sys
    import numpy as np
    from jax._src import monitoring
    traced = []
    monitoring.register_event_duration_secs_listener(
        lambda name, secs, **kw: traced.append(kw.get("fun_name", ""))
        if name == "/jax/core/compile/jaxpr_trace_duration" else None)
    import gesture_prims as gp
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.normal(size=(1, 6, 8, 4)), axis=2)
    st = gp.trajectory_stats(x)
    method = gp.Gradient(n_starts=2) if sys.argv[1] == "gradient" else sys.argv[1]
    res = gp.find_primitives(st.mean, gp.density_weights(st.cov), n_primitives=2, method=method)
    np.save(sys.argv[2], np.asarray(res.times_per_k))
    print(json.dumps({"traced": traced}))
""")


def _start_selection(tmp_path, cache, method, out, **env) -> subprocess.Popen:
    """`EXPORT_SCRIPT` started in a fresh process with the cache folder `cache` (or
    "off"), HOME under `tmp_path` and `env` added; `_selection_result` waits for it."""
    base = {
        k: v
        for k, v in os.environ.items()
        if k not in ("GESTURE_PRIMS_CACHE", "JAX_COMPILATION_CACHE_DIR")
    }
    base.update(
        JAX_PLATFORMS="cpu",
        HOME=str(tmp_path / "home"),
        GESTURE_PRIMS_CACHE=cache,
        PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
        **env,
    )
    return subprocess.Popen(
        [sys.executable, "-c", EXPORT_SCRIPT, method, str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=base,
    )


def _selection_result(proc: subprocess.Popen) -> dict:
    try:
        out, err = proc.communicate(timeout=300)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def _selection(tmp_path, cache, method, out, **env) -> dict:
    return _selection_result(_start_selection(tmp_path, cache, method, out, **env))


# the kept programs of each method (in the order they run) and their artifacts' count
KEPT = {"greedy": (["select_batch"], 1), "gradient": (["select_batch", "refine_batch"], 2)}


@pytest.mark.parametrize("method", ["greedy", pytest.param("gradient", marks=pytest.mark.slow)])
def test_a_second_process_loads_the_programs_instead_of_tracing_them(tmp_path, method):
    """The first process keeps the selection's (and the gradient refinement's) lowered
    programs (gesture_prims._export); the next one reads them and traces neither, with
    the same numbers as a process without any cache; a damaged artifact is made
    again."""
    import numpy as np

    kept_names, count = KEPT[method]
    cache = tmp_path / "cache"
    mine = tmp_path / "mine"  # a cache the user set up for JAX: nothing of ours added
    # the processes that do not read each other's files run side by side
    started = [
        _start_selection(tmp_path, "off", method, tmp_path / "plain.npy"),
        _start_selection(tmp_path, str(cache), method, tmp_path / "first.npy"),
        _start_selection(
            tmp_path,
            str(tmp_path / "ours"),
            method,
            tmp_path / "mine.npy",
            JAX_COMPILATION_CACHE_DIR=str(mine),
        ),
    ]
    plain, first, _ = (_selection_result(p) for p in started)
    for name in kept_names:
        assert name in plain["traced"] and name in first["traced"], name
    kept = sorted((cache / "exported").glob("*.jaxexport"), key=lambda p: p.stat().st_mtime)
    assert len(kept) == count
    second = _selection(tmp_path, str(cache), method, tmp_path / "second.npy")
    assert not set(kept_names) & set(second["traced"])
    kept[-1].write_bytes(kept[-1].read_bytes()[:100])  # cut short
    third = _selection(tmp_path, str(cache), method, tmp_path / "third.npy")
    assert kept_names[-1] in third["traced"]  # made again
    assert kept[-1].stat().st_size > 100
    assert mine.is_dir() and not (mine / "exported").exists()
    assert not (tmp_path / "ours").exists()
    ref = np.load(tmp_path / "plain.npy")
    for name in ("first", "second", "third", "mine"):
        np.testing.assert_array_equal(np.load(tmp_path / f"{name}.npy"), ref)
