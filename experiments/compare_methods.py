"""Compare primitive placement: greedy, local (paper 6.1), gradient (ours) and the
exhaustive optimum, with and without the density, for every gesture and k.

Prints and saves (JSON and Markdown) for k = 1..K: E of each method, the gap of
each to the optimum where the exhaustive search is feasible (k <= 3 at N = 100),
how often the gradient method reaches or beats the optimum, its improvement
over local at k = 10, the two optimistix solvers side by side on the same starts,
and the wall time of the vmapped solve against a Python loop of single-gesture solves.

The gradient method runs as `GRADIENT` (every option given: the defaults may change).
The solver comparison calls `start_times` and `refine_times` directly: the package's
starts for the batch (from the local solution, `N_STARTS` per k), then
Levenberg-Marquardt and BFGS with race_steps = 0 (every start to its end) and
Levenberg-Marquardt with race_steps = 15, survivors = 4, all on those same starts;
per solver the steps (median, mean, 95th percentile, fraction at max_steps), the wall
time of a second call (after compilation), E of the best start over E of the local
solution (median and worst over gesture and k) and how often the best start reaches
the exhaustive optimum (k <= --exhaustive-k).

    python experiments/compare_methods.py [--data X.npz] [--out runs/compare-methods]

`--data` is an .npz with `X` (G, R, N, 4) degrees (and optionally `names`);
without it the simulated eight gestures (3 subjects x 10 repetitions, the whole chain
from FASTRAK bytes) are used.
"""

import argparse
import dataclasses
import time
from pathlib import Path

import jax
import numpy as np
import optimistix as optx

import gesture_prims as gp
from gesture_prims._files import write_bytes_atomic, write_json_atomic
from gesture_prims._gradient import refine_times, start_times
from gesture_prims._select import capacity

METHODS = ("greedy", "local", "gradient")
N_STARTS = 8
MAX_STEPS = 128


def gradient_options(
    solver="levenberg-marquardt", race_steps=0, survivors=3, n_starts=N_STARTS
) -> gp.Gradient:
    """A `gp.Gradient` with every option of this script given explicitly."""
    return gp.Gradient(
        solver=solver,
        n_starts=n_starts,
        seed=0,
        rtol=1e-6,
        atol=0.0,
        polish_rtol=1e-12,
        max_steps=MAX_STEPS,
        race_steps=race_steps,
        survivors=survivors,
    )


GRADIENT = gradient_options()  # the "gradient" method of the comparison: every start to its end
SOLVERS = (
    ("levenberg-marquardt", gradient_options()),
    ("bfgs", gradient_options("bfgs")),
    ("levenberg-marquardt, race 15/4", gradient_options(race_steps=15, survivors=4)),
)


def describe(options: gp.Gradient) -> str:
    """Every field of a `gp.Gradient` (its repr leaves out the static ones)."""
    return (
        "Gradient("
        + ", ".join(f"{f.name}={getattr(options, f.name)!r}" for f in dataclasses.fields(options))
        + ")"
    )


def method_arg(method: str):
    return GRADIENT if method == "gradient" else method


def load_dataset(path: str | None) -> tuple[np.ndarray, list[str]]:
    if path is None:
        from datasets import default_gestures

        return default_gestures()
    with np.load(path, allow_pickle=False) as data:
        x = np.asarray(data["X"], float)
        names = (
            [str(s) for s in data["names"]]
            if "names" in data
            else [f"g{i}" for i in range(x.shape[0])]
        )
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
    lines = [
        f"# Placement methods on {g} gestures, N = {n}",
        "",
        f"Gradient: `{describe(GRADIENT)}`.",
        "",
    ]
    report["gradient_options"] = describe(GRADIENT)
    optimum = {}
    for kind in ("none", "det"):
        beta = gp.density_weights(stats.cov, kind)
        curves, seconds = {}, {}
        for method in METHODS:
            gp.find_primitives(
                stats.mean, beta, n_primitives=args.k, method=method_arg(method)
            )  # compile
            res, seconds[method] = timed(
                gp.find_primitives, stats.mean, beta, n_primitives=args.k, method=method_arg(method)
            )
            curves[method] = np.asarray(res.error_curve)
        ex, seconds["exhaustive"] = timed(
            gp.find_primitives,
            stats.mean,
            beta,
            n_primitives=args.exhaustive_k,
            method="exhaustive",
        )
        curves["exhaustive"] = np.asarray(ex.error_curve)
        opt = curves["exhaustive"]
        optimum[kind] = opt
        kx = args.exhaustive_k
        entry: dict = {
            "error_curve": {m: c.tolist() for m, c in curves.items()},
            "seconds_after_compile": seconds,
        }
        reach = curves["gradient"][:, 1 : kx + 1] <= opt[:, 1:] * (1 + 1e-9)
        entry["gradient_reaches_optimum"] = {"count": int(reach.sum()), "of": int(reach.size)}
        gain = 1 - curves["gradient"][:, args.k] / curves["local"][:, args.k]
        entry["gradient_vs_local_at_K"] = {
            "median_improvement": float(np.median(gain)),
            "per_gesture": gain.tolist(),
        }
        report["density"][kind] = entry

        label = "with density (det)" if kind == "det" else "without density"
        lines += [
            f"## {label}",
            "",
            "Median over gestures of E; in brackets the median and largest gap to the "
            "exhaustive optimum (E / E_opt - 1) where it was computed.",
            "",
            "| k | " + " | ".join(list(METHODS) + ["exhaustive"]) + " |",
            "|---" * (len(METHODS) + 2) + "|",
        ]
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
        lines += [
            "",
            f"Gradient reaches or beats the optimum in {reach.sum()} of {reach.size} "
            f"(gesture, k <= {kx}) cases.",
            f"Gradient vs local at k = {args.k}: median improvement {np.median(gain):.1%} "
            f"(min {gain.min():.1%}, max {gain.max():.1%}).",
            "Seconds after compilation: " + ", ".join(f"{m} {s:.2f}" for m, s in seconds.items()),
            "",
        ]

    # the optimistix solvers on the same starts (density "det")
    beta = gp.density_weights(stats.cov, "det")
    wbeta = np.asarray(beta) / stats.mean.shape[-1]  # w = 1/D per angle, as find_primitives
    local = gp.find_primitives(stats.mean, beta, n_primitives=args.k, method="local")
    e_local = np.asarray(local.error_curve)[:, 1:]
    local_sorted = np.sort(np.asarray(local.times_per_k, np.float64), axis=-1)  # NaN last
    starts = start_times(stats.mean, wbeta, local_sorted, N_STARTS, "natural", seed=0)
    cap = capacity(args.k)
    starts = np.pad(starts, ((0, 0), (0, 0), (0, 0), (0, cap - args.k)), constant_values=np.nan)
    kx = min(args.exhaustive_k, args.k)
    opt = optimum["det"][:, 1 : kx + 1]
    capped = optx.RESULTS.nonlinear_max_steps_reached._value
    lines += [
        f"## Solvers on the same starts (density det, {N_STARTS} starts per k)",
        "",
        f"`start_times` from the local solution, then `refine_times` per solver; steps "
        f"over all {starts.shape[0] * N_STARTS * args.k} (gesture, start, k); E of the "
        "best start over E of the local solution over (gesture, k); seconds of a "
        "second call (after compilation). Race r/s: after r steps only s starts per "
        "k go on.",
        "",
        "| solver | race | seconds | steps median | mean | p95 | at max_steps | "
        "cut by race | median E / E local | worst | reaches optimum (k <= "
        f"{kx}) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    report["solvers"] = {}
    for label, options in SOLVERS:

        def run(options=options):
            out = refine_times(stats.mean, wbeta, starts, "natural", options)
            return jax.block_until_ready(out)

        run()  # compile
        t0 = time.perf_counter()
        _, e, code, kept, steps = run()
        sec = time.perf_counter() - t0
        e, code, kept, steps = (np.asarray(a) for a in (e, code, kept, steps))
        best = e.min(axis=1)  # (G, K): the best start
        ratio = best / e_local
        reach = best[:, :kx] <= opt * (1 + 1e-9)
        race = f"{options.race_steps}/{options.survivors}" if options.race_steps else "0"
        entry = {
            "options": describe(options),
            "seconds": sec,
            "steps_median": float(np.median(steps)),
            "steps_mean": float(np.mean(steps)),
            "steps_p95": float(np.percentile(steps, 95)),
            "frac_max_steps": float(np.mean(steps >= options.max_steps)),
            "frac_cut_by_race": float(np.mean((code == capped) & (steps < options.max_steps))),
            "median_ratio_to_local": float(np.median(ratio)),
            "max_ratio_to_local": float(ratio.max()),
            "min_ratio_to_local": float(ratio.min()),
            "reaches_optimum": {"count": int(reach.sum()), "of": int(reach.size)},
            "failed": int(np.sum((code != 0) & (code != capped))),
            "kept_start": int(kept.sum()),
            "problems": int(steps.size),
        }
        report["solvers"][label] = entry
        lines.append(
            f"| {options.solver} | {race} | {sec:.2f} | {entry['steps_median']:.0f} | "
            f"{entry['steps_mean']:.1f} | {entry['steps_p95']:.0f} | "
            f"{entry['frac_max_steps']:.1%} | {entry['frac_cut_by_race']:.1%} | "
            f"{entry['median_ratio_to_local']:.4f} | {entry['max_ratio_to_local']:.4f} | "
            f"{reach.sum()} / {reach.size} |"
        )
    lines += [
        "",
        f"max_steps {MAX_STEPS}; a start cut by the race keeps its end after the race steps.",
    ]

    # the vmapped solve against a Python loop of single-gesture solves
    loop_curves = []

    def loop():
        out = [
            gp.find_primitives(stats.mean[i], beta[i], n_primitives=args.k, method=GRADIENT)
            for i in range(g)
        ]
        loop_curves[:] = [np.asarray(r.error_curve) for r in out]
        return out[-1]

    loop()
    _, sec_loop = timed(loop)
    gp.find_primitives(stats.mean, beta, n_primitives=args.k, method=GRADIENT)  # compile
    batch, sec_batch = timed(
        gp.find_primitives, stats.mean, beta, n_primitives=args.k, method=GRADIENT
    )
    # a gesture's random starts (k above the seeded ones) depend on the batch they are
    # drawn for, so the loop's E need not be the batch's
    diff = np.abs(np.stack(loop_curves) / np.asarray(batch.error_curve) - 1)[:, 1:]
    same = int(np.sum(diff <= 1e-9))
    report["vmap_vs_loop"] = {
        "batch_seconds": sec_batch,
        "loop_seconds": sec_loop,
        "same_e": {"count": same, "of": int(diff.size)},
        "max_rel_e_diff": float(diff.max()),
    }
    lines += [
        "",
        f"Gradient, {g} gestures x k = 1..{args.k}: one vmapped call {sec_batch:.2f} s, "
        f"a Python loop of single-gesture calls {sec_loop:.2f} s "
        f"({sec_loop / sec_batch:.1f}x), both after compilation. The loop's E equal "
        f"the batch's (to 1e-9) in {same} of {diff.size} (gesture, k); largest relative "
        f"difference {diff.max():.1e}.",
        "",
    ]

    out = Path(args.out)
    write_json_atomic(out / "compare_methods.json", report)
    write_bytes_atomic(out / "compare_methods.md", "\n".join(lines).encode())
    print("\n".join(lines))
    print(f"written: {out / 'compare_methods.json'}, {out / 'compare_methods.md'}")


if __name__ == "__main__":
    main()
