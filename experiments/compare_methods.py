"""Compare primitive placement: greedy, local (paper 6.1), gradient (ours) and the
exhaustive optimum, with and without the density, for every gesture and k.

Prints and saves (JSON and Markdown) for k = 1..K: E of each method, the gap of
each to the optimum where the exhaustive search is feasible (k <= 3 at N = 100),
how often the gradient method reaches or beats the optimum, its improvement
over local at k = 10, the two optimistix solvers side by side, and the wall time
of the vmapped solve against a Python loop of single-gesture solves.

    python experiments/compare_methods.py [--data X.npz] [--out runs/compare-methods]

`--data` is an .npz with `X` (G, R, N, 4) degrees (and optionally `names`);
without it the simulated eight gestures (3 subjects x 10 repetitions, the whole chain
from FASTRAK bytes) are used.
"""

import argparse
import time
from pathlib import Path

import numpy as np

import gesture_prims as gp
from gesture_prims._files import write_bytes_atomic, write_json_atomic

METHODS = ("greedy", "local", "gradient")


def load_dataset(path: str | None) -> tuple[np.ndarray, list[str]]:
    if path is None:
        from datasets import default_gestures

        return default_gestures()
    with np.load(path, allow_pickle=False) as data:
        x = np.asarray(data["X"], float)
        names = [str(s) for s in data["names"]] if "names" in data else [
            f"g{i}" for i in range(x.shape[0])]
    return x, names


def timed(fn, *args, **kwargs):
    start = time.perf_counter()
    out = fn(*args, **kwargs)
    np.asarray(out.error_curve)  # wait for the result
    return out, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=None)
    parser.add_argument("--out", default="runs/compare-methods")
    parser.add_argument("-k", type=int, default=10, help="largest k (default 10)")
    parser.add_argument("--table-k", type=int, default=6, help="k shown in the table")
    parser.add_argument("--exhaustive-k", type=int, default=3)
    args = parser.parse_args()

    x, names = load_dataset(args.data)
    stats = gp.trajectory_stats(x)
    g, _, n, _ = x.shape
    report: dict = {"gestures": names, "N": n, "K": args.k, "density": {}}
    lines = [f"# Placement methods on {g} gestures, N = {n}", ""]
    for kind in ("none", "det"):
        beta = gp.density_weights(stats.cov, kind)
        curves, seconds = {}, {}
        for method in METHODS:
            gp.find_primitives(stats.mean, beta, args.k, method=method)  # compile
            res, seconds[method] = timed(gp.find_primitives, stats.mean, beta, args.k,
                                         method=method)
            curves[method] = np.asarray(res.error_curve)
        ex, seconds["exhaustive"] = timed(gp.find_primitives, stats.mean, beta,
                                          args.exhaustive_k, method="exhaustive")
        curves["exhaustive"] = np.asarray(ex.error_curve)
        opt = curves["exhaustive"]
        kx = args.exhaustive_k
        entry: dict = {"error_curve": {m: c.tolist() for m, c in curves.items()},
                       "seconds_after_compile": seconds}
        reach = curves["gradient"][:, 1 : kx + 1] <= opt[:, 1:] * (1 + 1e-9)
        entry["gradient_reaches_optimum"] = {"count": int(reach.sum()), "of": int(reach.size)}
        gain = 1 - curves["gradient"][:, args.k] / curves["local"][:, args.k]
        entry["gradient_vs_local_at_K"] = {"median_improvement": float(np.median(gain)),
                                           "per_gesture": gain.tolist()}
        report["density"][kind] = entry

        label = "with density (det)" if kind == "det" else "without density"
        lines += [f"## {label}", "",
                  "Median over gestures of E; in brackets the median and largest gap to the "
                  "exhaustive optimum (E / E_opt - 1) where it was computed.", "",
                  "| k | " + " | ".join(list(METHODS) + ["exhaustive"]) + " |",
                  "|---" * (len(METHODS) + 2) + "|"]
        for k in range(1, args.table_k + 1):
            cells = []
            for m in list(METHODS) + ["exhaustive"]:
                e = curves[m][:, k] if k < curves[m].shape[1] else None
                if e is None:
                    cells.append("-")
                    continue
                cell = f"{np.median(e):.4g}"
                if k <= kx and m != "exhaustive":
                    gap = e / opt[:, k] - 1
                    cell += f" ({np.median(gap):+.1%}, {np.max(gap):+.1%})"
                cells.append(cell)
            lines.append(f"| {k} | " + " | ".join(cells) + " |")
        lines += ["", f"Gradient reaches or beats the optimum in {reach.sum()} of {reach.size} "
                  f"(gesture, k <= {kx}) cases.",
                  f"Gradient vs local at k = {args.k}: median improvement {np.median(gain):.1%} "
                  f"(min {gain.min():.1%}, max {gain.max():.1%}).",
                  "Seconds after compilation: " + ", ".join(
                      f"{m} {s:.2f}" for m, s in seconds.items()), ""]

    # the two optimistix solvers on the same problems (density "det")
    beta = gp.density_weights(stats.cov, "det")
    local = np.asarray(gp.find_primitives(stats.mean, beta, args.k, method="local").error_curve)
    lines += ["## Solvers (density det, one start: the local solution)", "",
              "| solver | starts | seconds | median E / local E at k = K | worst k, gesture |",
              "|---|---|---|---|---|"]
    report["solvers"] = {}
    for solver in ("bfgs", "levenberg-marquardt"):
        for starts in (1,):
            def run(solver=solver, starts=starts):
                return gp.find_primitives(stats.mean, beta, args.k, method="gradient",
                                          solver=solver, n_starts=starts)
            run()
            res, sec = timed(run)
            ratio = np.asarray(res.error_curve)[:, 1:] / local[:, 1:]
            report["solvers"][f"{solver}/{starts}"] = {
                "seconds": sec, "median_ratio_at_K": float(np.median(ratio[:, -1])),
                "max_ratio": float(ratio.max()),
                "kept_start": int(np.asarray(res.kept_start).sum()),
                "failed": int(np.sum(np.asarray(res.solver_result) != 0))}
            lines.append(f"| {solver} | {starts} | {sec:.2f} | {np.median(ratio[:, -1]):.3f} | "
                         f"{ratio.max():.3f} |")

    # the vmapped solve against a Python loop of single-gesture solves
    def loop():
        out = [gp.find_primitives(stats.mean[i], beta[i], args.k, method="gradient")
               for i in range(g)]
        return out[-1]
    loop()
    _, sec_loop = timed(loop)
    _, sec_batch = timed(gp.find_primitives, stats.mean, beta, args.k, method="gradient")
    report["vmap_vs_loop"] = {"batch_seconds": sec_batch, "loop_seconds": sec_loop}
    lines += ["", f"Gradient, {g} gestures x k = 1..{args.k}: one vmapped call {sec_batch:.2f} s, "
              f"a Python loop of single-gesture calls {sec_loop:.2f} s "
              f"({sec_loop / sec_batch:.1f}x), both after compilation.", ""]

    out = Path(args.out)
    write_json_atomic(out / "compare_methods.json", report)
    write_bytes_atomic(out / "compare_methods.md", "\n".join(lines).encode())
    print("\n".join(lines))
    print(f"written: {out / 'compare_methods.json'}, {out / 'compare_methods.md'}")


if __name__ == "__main__":
    main()
