"""Sharding the gesture axis over devices, and the persistent compilation cache.

Each test runs JAX in a fresh subprocess (the host device count is fixed when JAX
starts). No timing assertions: the benchmarks in experiments/benchmarks report those.
"""

import json
import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent("""
    import json, sys
    import numpy as np
    import jax
    sys.path.insert(0, "tests")
    from conftest import random_gestures
    import gesture_prims as gp
    from gesture_prims._parallel import gesture_mesh, shard_gestures

    x = random_gestures(np.random.default_rng(3), 7, 6, 30)  # B = 7: not a multiple of 4
    st = gp.trajectory_stats(x)
    beta = gp.density_weights(st.cov)
    mesh = gesture_mesh()
    placed, b = shard_gestures(st.mean, mesh)
    out = {"devices": len(jax.devices()), "shards": len(placed.sharding.device_set),
           "spec": placed.sharding.spec == jax.sharding.PartitionSpec("gestures"),
           "padded": placed.shape[0], "b": b}
    runs = {"greedy": gp.Greedy(), "local": "local", "gradient": gp.Gradient(n_starts=2)}
    for method, how in runs.items():
        k = 2 if method == "gradient" else 5
        # the public sharded call: find_primitives(..., devices=...)
        res = gp.find_primitives(st.mean, beta, n_primitives=k, method=how, devices=mesh)
        out[method] = {"indices": np.asarray(res.indices).tolist(),
                       "curve": np.asarray(res.error_curve).tolist(),
                       "result_devices": len(res.error_curve.sharding.device_set)}
    # a batch with two leading axes, float32 (greedy: the cheapest program to compile)
    res = gp.find_primitives_sharded(np.asarray(st.mean[:6], np.float32).reshape(2, 3, 30, 4),
                                     np.asarray(beta[:6], np.float32).reshape(2, 3, 30, 4),
                                     n_primitives=3, method="greedy", mesh=jax.devices())
    out["float32"] = {"dtype": str(res.error_curve.dtype), "shape": list(res.indices.shape),
                      "indices": np.asarray(res.indices).reshape(6, 3).tolist()}
    print(json.dumps(out))
""")


def _start(devices: int, script: str = SCRIPT) -> subprocess.Popen:
    env = dict(
        os.environ,
        JAX_PLATFORMS="cpu",
        XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}",
    )
    return subprocess.Popen(
        [sys.executable, "-c", script],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _result(proc: subprocess.Popen, timeout: int = 300) -> dict:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def _close(a, b, rtol=1e-10):
    for u, v in zip(a, b, strict=True):
        if isinstance(u, list):
            _close(u, v, rtol)
        else:
            assert abs(u - v) <= rtol * max(1.0, abs(v)), (u, v)


@pytest.mark.slow  # 1.5 min: every method compiled for four devices (`make test-slow`)
def test_four_devices_give_the_numbers_of_one():
    runs = _start(4), _start(1)  # side by side
    four, one = (_result(p) for p in runs)
    assert four["devices"] == 4 and four["shards"] == 4 and four["padded"] == 8
    assert four["spec"] and four["b"] == 7
    assert one["devices"] == 1
    for method in ("greedy", "local", "gradient"):
        assert four[method]["result_devices"] == 4  # the results stay sharded
        assert four[method]["indices"] == one[method]["indices"]
        assert len(four[method]["indices"]) == 7
        _close(four[method]["curve"], one[method]["curve"])
    assert four["float32"]["dtype"] == "float32" and four["float32"]["shape"] == [2, 3, 3]
    assert four["float32"]["indices"] == one["float32"]["indices"]


LARGE = textwrap.dedent("""
    import json
    import numpy as np
    import jax
    import gesture_prims as gp

    rng = np.random.default_rng(0)
    mean = rng.normal(size=(2049, 100, 4)).cumsum(axis=1)
    beta = rng.uniform(0.5, 2.0, size=mean.shape)
    one = gp.find_primitives(mean, beta, n_primitives=10)
    two = gp.find_primitives(mean, beta, n_primitives=10, devices=jax.local_devices())
    print(json.dumps({"same": bool(np.array_equal(one.indices, two.indices)),
                      "curve": float(np.max(np.abs(one.error_curve - two.error_curve)
                                            / np.abs(one.error_curve)))}))
""")


@pytest.mark.slow
def test_large_batch_on_two_devices_completes():
    """1025 gestures per device: jaxlib's CPU tridiagonal solver deadlocks here (it waits
    on XLA's intra-op pool from inside it); the package's own solver must not."""
    out = _result(_start(2, LARGE), timeout=240)
    assert out["same"] and out["curve"] <= 1e-12


DEVICES = textwrap.dedent("""
    from gesture_prims._parallel import use_host_devices
    asked = use_host_devices(3)
    import jax
    print(asked, len(jax.devices()), use_host_devices(5))
""")


def test_use_host_devices_before_jax_starts():
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["JAX_PLATFORMS"] = "cpu"
    proc = subprocess.run(
        [sys.executable, "-c", DEVICES], capture_output=True, text=True, env=env, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["3", "3", "0"]  # too late the second time: 0


CACHE_SCRIPT = textwrap.dedent("""
    import sys
    import numpy as np
    from gesture_prims._parallel import enable_compilation_cache
    enable_compilation_cache(sys.argv[1])
    import jax
    from jax._src import monitoring
    hits = []
    monitoring.register_event_listener(
        lambda name, **kw: hits.append(name) if "cache_hits" in name else None)
    import gesture_prims as gp
    x = np.random.default_rng(0).normal(size=(2, 6, 20, 4)).cumsum(axis=2)
    st = gp.trajectory_stats(x)
    gp.find_primitives(st.mean, gp.density_weights(st.cov), n_primitives=3, method="greedy")
    print(len(hits))
""")


def test_compilation_cache_is_written_then_hit(tmp_path):
    cache = tmp_path / "cache"
    run = [sys.executable, "-c", CACHE_SCRIPT, str(cache)]
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    first = subprocess.run(run, capture_output=True, text=True, env=env, timeout=300)
    assert first.returncode == 0, first.stderr
    entries = list(cache.iterdir())
    assert entries  # compiled programs were written
    second = subprocess.run(run, capture_output=True, text=True, env=env, timeout=300)
    assert second.returncode == 0, second.stderr
    assert int(second.stdout.split()[-1]) > int(first.stdout.split()[-1])
    assert sorted(p.name for p in cache.iterdir()) == sorted(p.name for p in entries)
