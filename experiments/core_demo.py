"""A first look at the numerical core, until the paper experiment (configs/paper.toml)
lands: eight made-up gestures, ten noisy repetitions each, primitives by greedy and by
local placement, with and without the density. Writes runs/core-demo/summary.json.

    python experiments/core_demo.py [--out runs/core-demo]
"""

import argparse
import time
from pathlib import Path

import numpy as np
from datasets import made_up_gestures

import gesture_prims as gp
from gesture_prims._files import write_json_atomic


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
