"""Sharding the gesture axis over devices, and the persistent compilation cache."""

import json
import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent("""
    import json, sys
    import numpy as np
    import jax
    sys.path.insert(0, "tests")
    from conftest import random_gestures
    import gesture_prims as gp
    from gesture_prims._parallel import find_primitives_sharded, gesture_mesh, shard_gestures

    x = random_gestures(np.random.default_rng(3), 7, 6, 30)  # B = 7: not a multiple of 4
    st = gp.trajectory_stats(x)
    beta = gp.density_weights(st.cov)
    mesh = gesture_mesh()
    placed, b = shard_gestures(st.mean, mesh)
    out = {"devices": len(jax.devices()), "shards": len(placed.sharding.device_set),
           "padded": placed.shape[0], "b": b}
    for method in ("greedy", "local"):
        res = find_primitives_sharded(st.mean, beta, 5, mesh=mesh, method=method)
        out[method] = {"indices": np.asarray(res.indices).tolist(),
                       "curve": np.asarray(res.error_curve).tolist()}
    print(json.dumps(out))
""")


def _run(devices: int) -> dict:
    env = dict(os.environ, JAX_PLATFORMS="cpu",
               XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}")
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                          env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_four_devices_give_the_numbers_of_one():
    four, one = _run(4), _run(1)
    assert four["devices"] == 4 and four["shards"] == 4 and four["padded"] == 8
    assert one["devices"] == 1
    for method in ("greedy", "local"):
        assert four[method]["indices"] == one[method]["indices"]
        assert len(four[method]["indices"]) == 7
        for a, b in zip(four[method]["curve"], one[method]["curve"], strict=True):
            assert all(abs(u - v) <= 1e-10 * max(1.0, abs(v)) for u, v in zip(a, b, strict=True))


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
    gp.find_primitives(st.mean, gp.density_weights(st.cov), 3, method="local")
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
