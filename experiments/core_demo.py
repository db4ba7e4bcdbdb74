"""A first look at the numerical core, until the paper experiment (configs/paper.toml)
lands: eight made-up gestures, ten noisy repetitions each, primitives by greedy and by
local placement, with and without the density. Writes runs/core-demo/summary.json.

    python experiments/core_demo.py [--out runs/core-demo]
"""

import argparse
import time
from pathlib import Path

import numpy as np

import gesture_prims as gp
from gesture_prims._files import write_json_atomic


def made_up_gestures(seed: int = 0, g: int = 8, r: int = 10, n: int = 100) -> np.ndarray:
    """Smooth 4-angle paths (degrees) rising from and returning to rest, with noise."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n)
    bump = np.sin(np.pi * t) ** 2
    x = np.empty((g, r, n, 4))
    for gi in range(g):
        peak = rng.uniform(-90, 120, 4)
        wiggle = rng.uniform(5, 25, 4)
        freq = rng.uniform(1, 3, 4)
        for ri in range(r):
            warp = t + 0.03 * rng.normal() * np.sin(np.pi * t)
            path = peak * np.sin(np.pi * warp)[:, None] ** 2 + wiggle * np.sin(
                2 * np.pi * freq * warp[:, None]) * bump[:, None]
            x[gi, ri] = path + rng.normal(scale=2.0, size=4) * bump[:, None] + rng.normal(
                scale=0.5, size=(n, 4))
    return x


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/core-demo")
    args = parser.parse_args()
    x = made_up_gestures()
    stats = gp.trajectory_stats(x)
    summary = {}
    print(f"{x.shape[0]} gestures x {x.shape[1]} repetitions x {x.shape[2]} samples x 4 angles")
    print(f"{'variant':<16}{'E(1)':>12}{'E(5)':>12}{'E(10)':>12}{'seconds':>10}")
    for kind in ("none", "det"):
        beta = gp.density_weights(stats.cov, kind)
        for method in ("greedy", "local"):
            start = time.perf_counter()
            res = gp.find_primitives(stats.mean, beta, 10, method=method)
            curve = np.asarray(res.error_curve)  # blocks until done
            seconds = time.perf_counter() - start
            name = f"{method}/{kind}"
            med = np.median(curve, axis=0)
            print(f"{name:<16}{med[1]:>12.4g}{med[5]:>12.4g}{med[10]:>12.4g}{seconds:>10.2f}")
            summary[name] = {"error_curve": curve.tolist(),
                             "times": np.asarray(res.times).tolist(), "seconds": seconds}
    path = write_json_atomic(Path(args.out) / "summary.json", summary)
    print(f"median E over the gestures (seconds include compilation); written: {path}")


if __name__ == "__main__":
    main()
