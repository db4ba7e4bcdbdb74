"""Benchmarks: gesture-prims against a plain NumPy/SciPy implementation, on one machine,
in one run.

    python experiments/benchmarks/run_benchmarks.py [--quick] [--out runs/benchmarks]

What is measured (README.md next to this file says how long it takes):

- Throughput (gestures per second, after compilation) of the package for greedy and
  local placement at B = 8, 64, 256, 512, 4096 gestures (N = 100 samples, K = 10
  primitives, D = 4 angles, density "det", float64), against the straightforward SciPy
  version below: a Python loop over gestures calling `scipy.interpolate.CubicSpline`,
  timed on a subset of gestures (its throughput does not depend on B). Before any
  timing the two must agree: the same primitive indices for greedy and local on the
  subset.
- Gradient placement at B = 8, 64 against SciPy from the SAME starts: the package's
  8 starts (`gesture_prims._gradient.start_times` from its local solution; drawn per
  B, not timed), `scipy.optimize.minimize(method="SLSQP")` from each start for each k
  under the constraints t_1 >= h, t_{i+1} - t_i >= h, 1 - t_k >= h (h = 1/(N - 1),
  the package's floor), the lowest E over the starts per (gesture, k) and never worse
  than the local start. Configurations (`gp.Gradient`, every option explicit):
  Levenberg-Marquardt and BFGS with race_steps = 0 (every start to its end), LM with
  race_steps = 15, survivors = 4, and LM with 1 start against SciPy from the local
  solution only. Per row: throughput ratio, E package / E SciPy over the (gesture, k)
  of the subset (median, min, max; both the best over the starts), the fraction with
  E package <= E SciPy (1 + 1e-9) (and (1 + 1e-4), past the solvers' tolerances), and
  the solver steps of a `refine_times` call on the same starts (median, mean, 95th
  percentile, fraction at max_steps, fraction cut by the race).
- float32 against float64 (throughput; agreement of the indices).
- The gesture axis sharded over 2 host devices (`find_primitives_sharded`, both cores).
- Time to the first result in a fresh process, cold (empty compilation cache) and
  warm (the cache filled by the cold run): `warm_start.py` next to this file (the
  README's Python example and each method, with where the time goes), and the same
  for `gesture-prims run configs/paper.toml`.
- Peak memory (VmHWM) of a fresh process per configuration.

`--quick`: greedy and local at B = 8, 64, the gradient at B = 8, smaller SciPy subsets
(8, 4, 2 gestures instead of 64, 16, 8), smaller sharded and memory runs, the first
result of the README example, greedy and local only, no
`paper.toml` run.

Outputs `benchmarks.json` and `benchmarks.md` in `--out` and prints the ratios. No
assertion on timings: this reports. The script exits with status 1 if the package and
SciPy disagree (before any timing), or, after writing its outputs, if the
`paper.toml` run failed.
"""

import argparse
import dataclasses
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
N_SAMPLES, K, N_ANGLES, N_REPS = 100, 10, 4, 10
WEIGHTS = np.full(N_ANGLES, 0.25)


# --- data --------------------------------------------------------------------------------------


def make_gestures(seed: int, g: int, r: int = N_REPS, n: int = N_SAMPLES, d: int = N_ANGLES):
    """`g` random smooth gestures with `r` noisy repetitions each, `(g, r, n, d)` degrees
    (the generator of the tests' `random_gestures`, vectorised)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n)
    freq = rng.uniform(0.3, 2.5, size=(g, 3, 1, d))
    phase = rng.uniform(0, 2 * np.pi, size=(g, 3, 1, d))
    amp = rng.uniform(10, 60, size=(g, 3, 1, d))
    mean = np.sum(amp * np.sin(2 * np.pi * freq * t[None, None, :, None] + phase), axis=1)
    swell = 1 + np.sin(2 * np.pi * rng.uniform(0.5, 2, size=(g, 1)) * t[None, :])
    spread = 0.5 + 4.0 * rng.uniform(size=(g, 1, d)) * swell[:, :, None]  # (g, n, d)
    wob_f = rng.uniform(0.5, 3, size=(g, r, 1, d))
    wob_p = rng.uniform(0, 6, size=(g, r, 1, d))
    wobble = np.sin(2 * np.pi * wob_f * t[None, None, :, None] + wob_p)
    noise = wobble * rng.normal(size=(g, r, 1, d)) + 0.3 * rng.normal(size=(g, r, n, d))
    return mean[:, None] + spread[:, None] * noise


def problem(b: int, dtype=np.float64, seed: int = 0):
    """Mean `(b, N, D)` and density "det" `(b, N, D)` of `b` gestures, as NumPy arrays."""
    import gesture_prims as gp

    st = gp.trajectory_stats(make_gestures(seed, b))
    beta = gp.density_weights(st.cov, "det")
    return np.asarray(st.mean, dtype), np.asarray(beta, dtype)


# --- the plain SciPy implementation (what a researcher would write) ---------------------------


def sp_criterion(mean, beta, knots, bc):
    from scipy.interpolate import CubicSpline

    n = mean.shape[0]
    t = np.arange(n) / (n - 1)
    knots = sorted(knots)
    recon = CubicSpline(t[knots], mean[knots], bc_type=bc)(t)
    return np.sum(WEIGHTS * beta * (mean - recon) ** 2, axis=1)


def sp_error(mean, beta, knots, bc):
    return float(sp_criterion(mean, beta, knots, bc).sum())


def sp_local_search(mean, beta, knots, order, e, bc):
    """Best single one-sample move (time order, -1 before +1, first on ties) until none
    lowers E by more than rounding."""
    knots, order = list(knots), list(order)
    while True:
        best_e, best = np.inf, None
        for r in range(1, len(knots) - 1):
            for step in (-1, 1):
                new = knots[r] + step
                if new == knots[r - 1] or new == knots[r + 1]:
                    continue
                trial = knots.copy()
                trial[r] = new
                e_trial = sp_error(mean, beta, trial, bc)
                if e_trial < best_e:
                    best_e, best = e_trial, (r, new)
        # the package's tolerance: a move must gain 1e-10 of E plus 256 eps^2 times the
        # sum w beta m^2 (gesture_prims._select.local_tolerance)
        tol = 1e-10 * e + 256 * np.finfo(float).eps ** 2 * float(np.sum(WEIGHTS * beta * mean**2))
        if best is None or not best_e < e - tol:
            return knots, order, e
        r, new = best
        order[order.index(knots[r])] = new
        knots[r] = new
        e = best_e


def sp_select(mean, beta, k, bc="natural", local=False):
    """Greedy (optionally + local): order (k,), error curve (k + 1,), sets per k."""
    n = mean.shape[0]
    knots, order = [0, n - 1], []
    curve = [sp_error(mean, beta, knots, bc)]
    per_k = []
    for _ in range(k):
        lam = sp_criterion(mean, beta, knots, bc)
        lam[knots] = -np.inf
        j = int(np.argmax(lam))
        order.append(j)
        knots = sorted(knots + [j])
        e = sp_error(mean, beta, knots, bc)
        if local:
            knots, order, e = sp_local_search(mean, beta, knots, order, e, bc)
        curve.append(e)
        per_k.append(list(order))
    return np.array(order), np.array(curve), per_k


def sp_energy(mean, beta, bc="natural"):
    """E at continuous primitive times `(k,)`: knot values from `m~`, the natural spline
    through the mean samples (as the package), 1e30 where knots coincide or cross."""
    from scipy.interpolate import CubicSpline

    n = mean.shape[0]
    t = np.arange(n) / (n - 1)
    m_tilde = CubicSpline(t, mean, bc_type="natural")

    def energy(times):
        knots = np.concatenate([[0.0], times, [1.0]])
        if np.min(np.diff(knots)) <= 0:
            return 1e30
        recon = CubicSpline(knots, m_tilde(knots), bc_type=bc)(t)
        return float(np.sum(WEIGHTS * beta * (mean - recon) ** 2))

    return energy


def sp_gradient(mean, beta, starts, bc="natural"):
    """Continuous times at every k from each start: `scipy.optimize.minimize` with SLSQP
    (finite-difference gradient) under the ordering constraints t_1 >= gap,
    t_{i+1} - t_i >= gap, 1 - t_k >= gap with gap one sample spacing 1/(N - 1) (the
    package's floor), knot values from the natural spline through the mean.

    `starts` `(S, K, K)`: row `[s, k - 1]` the k sorted start times of start s (NaN
    padded), start 0 the local solution (the package's `start_times`). Per k the lowest
    E over the starts' ends that meet the constraints (to 1e-9 of a gap), never worse
    than E at the local start. Returns E at k = 1..K `(K,)` and `{"nit": SLSQP
    iterations per (k, start), "infeasible": ends left out}`. (L-BFGS-B with only
    bounds stops after one step here: its line search runs into knots that cross.)"""
    from scipy.optimize import LinearConstraint, minimize

    n = mean.shape[0]
    energy = sp_energy(mean, beta, bc)
    gap = 1.0 / (n - 1)
    out, nit, infeasible = [], [], 0
    for k in range(1, starts.shape[1] + 1):
        a = np.zeros((k + 1, k))  # rows: t_1 - 0, t_2 - t_1, ..., 1 - t_k (>= gap)
        a[np.arange(k), np.arange(k)] = 1.0
        a[np.arange(1, k), np.arange(k - 1)] = -1.0
        a[k, k - 1] = -1.0
        lower = np.full(k + 1, gap)
        lower[k] = gap - 1.0
        best = energy(starts[0, k - 1, :k])
        for s in range(starts.shape[0]):
            x0 = np.asarray(starts[s, k - 1, :k], float)
            res = minimize(
                energy,
                x0,
                method="SLSQP",
                constraints=[LinearConstraint(a, lower)],
                options={"maxiter": 128, "ftol": 1e-12},
            )
            nit.append(int(res.nit))
            if np.all(a @ res.x >= lower - 1e-9 * gap):
                best = min(best, float(res.fun))
            else:
                infeasible += 1
        out.append(best)
    return np.array(out), {"nit": nit, "infeasible": infeasible}


# --- the package's gradient configurations -----------------------------------------------------

N_STARTS = 8


def gradient_configs() -> list[tuple[str, object]]:
    """(label, `gp.Gradient`) of each timed gradient configuration, every option that
    matters here given explicitly (the defaults may change)."""
    import gesture_prims as gp

    def opts(solver, n_starts=N_STARTS, race_steps=0, survivors=3):
        return gp.Gradient(
            solver=solver,
            n_starts=n_starts,
            seed=0,
            rtol=1e-6,
            atol=0.0,
            polish_rtol=1e-12,
            max_steps=128,
            race_steps=race_steps,
            survivors=survivors,
        )

    return [
        ("LM, race 0", opts("levenberg-marquardt")),
        ("BFGS, race 0", opts("bfgs")),
        ("LM, race 15/4", opts("levenberg-marquardt", race_steps=15, survivors=4)),
        ("LM, 1 start", opts("levenberg-marquardt", n_starts=1)),
    ]


def package_starts(mean, beta, n_starts: int, seed: int = 0) -> np.ndarray:
    """The starts `(B, S, K, K)` the package's gradient method draws for this batch:
    `start_times` from its local solution (sorted, NaN padded). The random starts (k
    above the seeded ones) depend on B, so they are drawn for each B."""
    import gesture_prims as gp
    from gesture_prims._gradient import start_times

    res = gp.find_primitives(mean, beta, n_primitives=K, method="local")
    local = np.sort(np.asarray(res.times_per_k, np.float64), axis=-1)  # NaN last
    return start_times(mean, beta * WEIGHTS, local, n_starts, "natural", seed)


def refine_stats(mean, beta, starts, options) -> dict:
    """`refine_times` on `starts` `(B, S, K, K)` (padded to the package's capacity):
    solver steps over every (gesture, start, k) and the best E over the starts `(B, K)`."""
    import optimistix as optx

    from gesture_prims._gradient import refine_times
    from gesture_prims._select import capacity

    cap = capacity(K)
    padded = np.pad(starts, ((0, 0), (0, 0), (0, 0), (0, cap - K)), constant_values=np.nan)
    _, e, code, _, steps = refine_times(mean, beta * WEIGHTS, padded, "natural", options)
    steps, code = np.asarray(steps), np.asarray(code)
    capped = optx.RESULTS.nonlinear_max_steps_reached._value
    return {
        "steps_median": float(np.median(steps)),
        "steps_mean": float(np.mean(steps)),
        "steps_p95": float(np.percentile(steps, 95)),
        "frac_max_steps": float(np.mean(steps >= options.max_steps)),
        "frac_cut_by_race": float(np.mean((code == capped) & (steps < options.max_steps))),
        "problems": int(steps.size),
        "_best_e": np.asarray(e).min(axis=1),
    }


def gradient_row(label, options, mean, beta, starts, sp, n_sub) -> dict:
    """A timed gradient configuration at B = `len(mean)` against the SciPy loop from the
    same starts `(B, S, K, K)`: throughput, E package / E SciPy on the first `n_sub`
    gestures (both the best over the starts) and the solver steps of `refine_times`."""
    res, first, med, mn = time_package(mean, beta, options, 3)
    b = mean.shape[0]
    multi = options.n_starts > 1
    ref = sp["gradient" if multi else "gradient (1 start)"]
    e_sp = np.asarray(ref["energies"][str(b)] if multi else ref["energies"])
    curve = np.asarray(res.error_curve)[:, 1:]
    e_pkg = curve[:n_sub]
    ratio = e_pkg / e_sp
    # the same E on both sides: SciPy's E at the package's times
    times = np.sort(np.asarray(res.times_per_k), axis=-1)
    check = 0.0
    for g in range(n_sub):
        energy = sp_energy(mean[g], beta[g])
        for k in range(1, K + 1):
            check = max(check, abs(energy(times[g, k - 1, :k]) / e_pkg[g, k - 1] - 1))
    stats = refine_stats(mean, beta, starts, options)
    best = stats.pop("_best_e")
    return {
        "method": "gradient",
        "config": label,
        "solver": options.solver,
        "n_starts": options.n_starts,
        "race_steps": options.race_steps,
        "survivors": options.survivors,
        "max_steps": options.max_steps,
        "b": b,
        "dtype": "float64",
        "first_call_s": first,
        "median_s": med,
        "min_s": mn,
        "per_second": b / med,
        "ratio_vs_scipy": (b / med) / ref["per_second"],
        "e_cases": int(ratio.size),
        "e_ratio_median": float(np.median(ratio)),
        "e_ratio_min": float(ratio.min()),
        "e_ratio_max": float(ratio.max()),
        "frac_e_le_scipy": float(np.mean(e_pkg <= e_sp * (1 + 1e-9))),
        "frac_e_le_scipy_1e4": float(np.mean(e_pkg <= e_sp * (1 + 1e-4))),
        "e_check_max_rel": check,
        "refine_vs_find_max_rel": float(np.max(np.abs(best / curve - 1))),
        **stats,
    }


# --- timing helpers ----------------------------------------------------------------------------


def block(res):
    import jax

    jax.block_until_ready((res.indices, res.error_curve, res.indices_per_k))
    return res


def time_package(mean, beta, method, repeats, **kw):
    """Seconds of `find_primitives` after a first (compiling) call: (first, median, min)."""
    import gesture_prims as gp

    t0 = time.perf_counter()
    res = block(gp.find_primitives(mean, beta, n_primitives=K, method=method, **kw))
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        block(gp.find_primitives(mean, beta, n_primitives=K, method=method, **kw))
        times.append(time.perf_counter() - t0)
    return res, first, float(np.median(times)), float(np.min(times))


def _warm_start_module():
    """warm_start.py next to this file, imported as a module."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "warm_start", Path(__file__).with_name("warm_start.py")
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


# --- child processes ---------------------------------------------------------------------------


def _vm(field: str) -> int:
    """A `/proc/self/status` field in bytes (0 where not available)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def child_main(args) -> None:
    """One configuration in a fresh process; prints one JSON line."""
    t_start = time.perf_counter()
    import jax

    import gesture_prims as gp

    t_import = time.perf_counter() - t_start
    dtype = np.float32 if args.dtype == "float32" else np.float64
    mean, beta = problem(args.b, dtype)
    rss_setup = _vm("VmRSS")
    out = {
        "b": args.b,
        "method": args.method,
        "dtype": args.dtype,
        "devices": len(jax.devices()),
        "import_s": t_import,
    }
    t0 = time.perf_counter()
    if args.child == "sharded":
        from gesture_prims._parallel import find_primitives_sharded, gesture_mesh

        mesh = gesture_mesh()

        def run():
            return block(
                find_primitives_sharded(mean, beta, n_primitives=K, mesh=mesh, method=args.method)
            )
    else:

        def run():
            return block(gp.find_primitives(mean, beta, n_primitives=K, method=args.method))

    res = run()
    out["first_s"] = time.perf_counter() - t0
    out["first_since_start_s"] = time.perf_counter() - t_start
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        res = run()
        times.append(time.perf_counter() - t0)
    if times:
        out["median_s"] = float(np.median(times))
        out["min_s"] = float(np.min(times))
    out["rss_setup_bytes"] = rss_setup
    out["peak_rss_bytes"] = _vm("VmHWM")
    out["curve_sum"] = float(np.nansum(np.asarray(res.error_curve, np.float64)))
    out["indices"] = np.asarray(res.indices).tolist() if args.b <= 64 else None
    if args.method == "gradient":
        opts = gp.Gradient()  # method="gradient": the defaults (its repr omits static fields)
        out["options"] = (
            "Gradient("
            + ", ".join(f"{f.name}={getattr(opts, f.name)!r}" for f in dataclasses.fields(opts))
            + ")"
        )
    print("RESULT " + json.dumps(out))


def run_child(
    kind: str, b: int, method: str, dtype="float64", repeats=0, env_extra=None, timeout=1800
) -> dict:
    cmd = [
        sys.executable,
        __file__,
        "--child",
        kind,
        "--b",
        str(b),
        "--method",
        method,
        "--dtype",
        dtype,
        "--repeats",
        str(repeats),
    ]
    # no compilation cache (importing the package would turn on the user's)
    env = dict(os.environ, JAX_PLATFORMS="cpu", GESTURE_PRIMS_CACHE="off", **(env_extra or {}))
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout, cwd=ROOT)
    if proc.returncode != 0:
        raise RuntimeError(f"child {kind} {method} B={b} failed:\n{proc.stderr[-3000:]}")
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT ") :])


def paper_run(cache: Path, out: Path) -> dict:
    """`gesture-prims run configs/paper.toml` in a fresh process: its wall time, and the
    seconds after the process started at which each step ended, from the command's
    progress lines (`data`, then each variant, `figures`); the first result is the
    first variant's."""
    cmd = [
        sys.executable,
        "-m",
        "gesture_prims",
        "run",
        "configs/paper.toml",
        "--out",
        str(out),
        "--cache-dir",
        str(cache),
    ]
    t0 = time.perf_counter()
    proc = subprocess.run(
        cmd,
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=1800,
        env=dict(os.environ, JAX_PLATFORMS="cpu"),
    )
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"paper run failed:\n{proc.stderr[-3000:]}")
    steps = {}
    for line in proc.stdout.splitlines():
        m = re.match(r"\s+(\S+): ([0-9.]+) s \(([0-9.]+) s after the process started\)", line)
        if m:
            steps[m[1]] = {"seconds": float(m[2]), "after_start_s": float(m[3])}
    variants = [name for name in steps if "/" in name]
    if not variants:
        raise RuntimeError(f"paper run printed no progress lines:\n{proc.stdout[-2000:]}")
    return {
        "process_wall_s": wall,
        "steps": steps,
        "first_result_s": steps[variants[0]]["after_start_s"],
        "first_variant": variants[0],
    }


# --- the benchmark -----------------------------------------------------------------------------


def check_agreement(mean, beta, n_check: int) -> dict:
    """Package and SciPy: the same indices for greedy and local on `n_check` gestures."""
    import gesture_prims as gp

    out = {}
    for method in ("greedy", "local"):
        res = gp.find_primitives(mean[:n_check], beta[:n_check], n_primitives=K, method=method)
        same, worst = 0, 0.0
        for g in range(n_check):
            order, curve, _ = sp_select(mean[g], beta[g], K, local=method == "local")
            same += int(np.array_equal(np.asarray(res.indices[g]), order))
            rel = np.abs(np.asarray(res.error_curve[g]) - curve) / np.abs(curve)
            worst = max(worst, float(rel.max()))
        out[method] = {"gestures": n_check, "identical_indices": same, "max_rel_curve_diff": worst}
    return out


def scipy_throughput(mean, beta, subset: dict, grad_starts: dict) -> dict:
    """The SciPy loop timed on the subsets. The gradient runs from the package's starts:
    `grad_starts[B]` `(subset, S, K, K)`, those the package draws at batch size B for
    the first gestures (once per B: the random starts depend on it), and with one start
    (the local solution, the same at every B)."""
    out = {}
    for method in ("greedy", "local"):
        b = subset[method]
        t0 = time.perf_counter()
        for g in range(b):
            sp_select(mean[g], beta[g], K, local=method == "local")
        dt = time.perf_counter() - t0
        out[method] = {"gestures": b, "seconds": dt, "per_second": b / dt}
    b = subset["gradient"]
    energies, seconds, nit, infeasible = {}, {}, [], 0
    for size, starts in grad_starts.items():
        t0 = time.perf_counter()
        runs = [sp_gradient(mean[g], beta[g], starts[g]) for g in range(b)]
        seconds[str(size)] = time.perf_counter() - t0
        energies[str(size)] = np.stack([e for e, _ in runs]).tolist()
        nit += [n for _, info in runs for n in info["nit"]]
        infeasible += sum(info["infeasible"] for _, info in runs)
    n_starts = next(iter(grad_starts.values())).shape[1]
    total = sum(seconds.values())
    out["gradient"] = {
        "gestures": b * len(grad_starts),
        "seconds": total,
        "per_second": b * len(grad_starts) / total,
        "starts": n_starts,
        "note": f"the package's {n_starts} starts (from its local solution, not timed) for "
        f"the first {b} gestures of each B in {list(grad_starts)}, SLSQP per start "
        "and k, the best end per k",
        "seconds_by_b": seconds,
        "energies": energies,
        "nit_median": float(np.median(nit)),
        "nit_max": int(np.max(nit)),
        "infeasible_ends": infeasible,
    }
    local = next(iter(grad_starts.values()))[:, :1]
    t0 = time.perf_counter()
    runs = [sp_gradient(mean[g], beta[g], local[g]) for g in range(b)]
    dt = time.perf_counter() - t0
    out["gradient (1 start)"] = {
        "gestures": b,
        "seconds": dt,
        "per_second": b / dt,
        "starts": 1,
        "note": "from the local solution only, SLSQP per k",
        "energies": np.stack([e for e, _ in runs]).tolist(),
        "nit_median": float(np.median([n for _, info in runs for n in info["nit"]])),
    }
    return out


def fmt_rate(x: float) -> str:
    return f"{x:,.0f}" if x >= 100 else f"{x:,.1f}" if x >= 1 else f"{x:.3f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small B only (a few minutes)")
    ap.add_argument("--out", default="runs/benchmarks", help="output folder")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--b", type=int, default=8, help=argparse.SUPPRESS)
    ap.add_argument("--method", default="greedy", help=argparse.SUPPRESS)
    ap.add_argument("--dtype", default="float64", help=argparse.SUPPRESS)
    ap.add_argument("--repeats", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child_main(args)
        return

    import jax
    import jaxlib
    import scipy

    import gesture_prims as gp

    quick = args.quick
    sizes = [8, 64] if quick else [8, 64, 256, 512, 4096]
    grad_sizes = [8] if quick else [8, 64]
    subset = (
        {"greedy": 8, "local": 4, "gradient": 2}
        if quick
        else {"greedy": 64, "local": 16, "gradient": 8}
    )
    out_dir = (ROOT / args.out) if not Path(args.out).is_absolute() else Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    report: dict = {
        "command": " ".join(
            [Path(sys.executable).name, "experiments/benchmarks/run_benchmarks.py"] + sys.argv[1:]
        ),
        "machine": {
            "cpus": os.cpu_count(),
            "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(),
            "jax": jax.__version__,
            "jaxlib": jaxlib.__version__,
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "devices": [str(d) for d in jax.devices()],
            "load_average_start": load(),
        },
        "problem": {
            "N": N_SAMPLES,
            "K": K,
            "D": N_ANGLES,
            "repetitions": N_REPS,
            "density": "det",
            "boundary": "natural",
            "dtype": "float64",
        },
        "quick": quick,
    }
    t_all = time.perf_counter()
    print(
        f"gesture-prims benchmarks ({'quick' if quick else 'full'}), {os.cpu_count()} CPUs, "
        f"jax {jax.__version__}, load {load()}"
    )

    b_max = max(sizes + grad_sizes + list(subset.values()))
    mean_all, beta_all = problem(b_max)

    # 1. agreement before timing
    n_check = max(subset["greedy"], subset["local"])
    agree = check_agreement(mean_all, beta_all, n_check)
    report["agreement"] = agree
    ok = all(v["identical_indices"] == v["gestures"] for v in agree.values())
    print(
        f"agreement with SciPy on {n_check} gestures: "
        + ", ".join(
            f"{m} {v['identical_indices']}/{v['gestures']} identical, curves within "
            f"{v['max_rel_curve_diff']:.1e}"
            for m, v in agree.items()
        )
    )
    if not ok:
        (out_dir / "benchmarks.json").write_text(json.dumps(report, indent=1))
        sys.exit("package and SciPy disagree: no timings")

    # 2. the SciPy loop; its gradient from the package's starts (drawn here, not timed)
    n_sub = subset["gradient"]
    grad_starts = {b: package_starts(mean_all[:b], beta_all[:b], N_STARTS) for b in grad_sizes}
    print("timing the SciPy loop ...", flush=True)
    sp = scipy_throughput(
        mean_all, beta_all, subset, {b: starts[:n_sub] for b, starts in grad_starts.items()}
    )
    report["scipy"] = sp
    for m, v in sp.items():
        print(
            f"  SciPy {m:18s}: {v['gestures']} gestures in {v['seconds']:.2f} s = "
            f"{fmt_rate(v['per_second'])} gestures/s"
            + (
                f" ({v['starts']} start{'s' * (v['starts'] > 1)}, SLSQP iterations median "
                f"{v['nit_median']:.0f})"
                if "starts" in v
                else ""
            )
        )
    if sp["gradient"]["infeasible_ends"]:
        print(
            f"  ({sp['gradient']['infeasible_ends']} SLSQP ends outside the constraints left out)"
        )

    # 3. the package, in this process, after compilation
    rows = []
    for method, bs in (("greedy", sizes), ("local", sizes)):
        for b in bs:
            for dtype in (np.float64, np.float32):
                mean, beta = mean_all[:b].astype(dtype), beta_all[:b].astype(dtype)
                if b > mean_all.shape[0]:
                    mean, beta = problem(b, dtype)
                repeats = 5 if b <= 512 else 3
                res, first, med, mn = time_package(mean, beta, method, repeats)
                row = {
                    "method": method,
                    "b": b,
                    "dtype": np.dtype(dtype).name,
                    "first_call_s": first,
                    "median_s": med,
                    "min_s": mn,
                    "per_second": b / med,
                    "ratio_vs_scipy": (b / med) / sp[method]["per_second"],
                }
                if dtype == np.float32:
                    ref = next(
                        r
                        for r in rows
                        if r["method"] == method and r["b"] == b and r["dtype"] == "float64"
                    )
                    row["indices_equal_float64"] = float(
                        np.mean(
                            np.all(
                                np.asarray(res.indices) == np.asarray(ref.pop("_indices")), axis=1
                            )
                        )
                    )
                    row["ratio_vs_float64"] = row["per_second"] / ref["per_second"]
                else:
                    row["_indices"] = np.asarray(res.indices)
                rows.append(row)
                print(
                    f"  {method:8s} B={b:5d} {row['dtype']}: median {med:.4f} s = "
                    f"{fmt_rate(row['per_second'])} gestures/s = "
                    f"{row['ratio_vs_scipy']:.1f}x SciPy"
                    + (
                        f", {row['ratio_vs_float64']:.2f}x float64, indices as float64 in "
                        f"{100 * row['indices_equal_float64']:.1f}% of gestures"
                        if dtype == np.float32
                        else ""
                    ),
                    flush=True,
                )
    for r in rows:
        r.pop("_indices", None)
    # the gradient: each configuration from the starts SciPy ran from
    for label, options in gradient_configs():
        for b in grad_sizes:
            rows.append(
                gradient_row(
                    label,
                    options,
                    mean_all[:b],
                    beta_all[:b],
                    grad_starts[b][:, : options.n_starts],
                    sp,
                    n_sub,
                )
            )
            r = rows[-1]
            print(
                f"  gradient {label:14s} B={b:3d}: median {r['median_s']:.3f} s = "
                f"{fmt_rate(r['per_second'])} gestures/s = {r['ratio_vs_scipy']:.2f}x SciPy "
                f"({options.n_starts} start{'s' * (options.n_starts > 1)})\n"
                f"      E package / E SciPy over {r['e_cases']} (gesture, k): median "
                f"{r['e_ratio_median']:.4f}, min {r['e_ratio_min']:.4f}, max "
                f"{r['e_ratio_max']:.4f}; package <= SciPy in "
                f"{100 * r['frac_e_le_scipy']:.1f}% (to 1e-4: "
                f"{100 * r['frac_e_le_scipy_1e4']:.1f}%)\n"
                f"      steps over {r['problems']} (gesture, start, k): median "
                f"{r['steps_median']:.0f}, mean {r['steps_mean']:.1f}, p95 "
                f"{r['steps_p95']:.0f}, at max_steps {100 * r['frac_max_steps']:.1f}%, cut by "
                f"the race {100 * r['frac_cut_by_race']:.1f}%",
                flush=True,
            )
    worst_check = max(r["e_check_max_rel"] for r in rows if r["method"] == "gradient")
    worst_refine = max(r["refine_vs_find_max_rel"] for r in rows if r["method"] == "gradient")
    print(
        f"  (SciPy's E at the package's times within {worst_check:.1e} of the package's E; "
        f"refine_times' best E within {worst_refine:.1e} of find_primitives')"
    )
    report["package"] = rows

    # 4. both cores: the gesture axis over 2 host devices
    print("sharded over 2 host devices (fresh processes) ...", flush=True)
    sharded = []
    for method, b in (
        (("greedy", 64), ("local", 64))
        if quick
        else (("greedy", 4096), ("local", 256), ("local", 4096))
    ):
        r = run_child(
            "sharded",
            b,
            method,
            repeats=3 if b <= 512 else 2,
            env_extra={"XLA_FLAGS": "--xla_force_host_platform_device_count=2"},
        )
        one = next(
            x for x in rows if x["method"] == method and x["b"] == b and x["dtype"] == "float64"
        )
        r["per_second"] = b / r["median_s"]
        r["speedup_vs_one_device"] = r["per_second"] / one["per_second"]
        r["ratio_vs_scipy"] = r["per_second"] / sp[method]["per_second"]
        sharded.append(r)
        print(
            f"  {method} B={b}: {fmt_rate(r['per_second'])} gestures/s on {r['devices']} "
            f"devices = {r['speedup_vs_one_device']:.2f}x one device = "
            f"{r['ratio_vs_scipy']:.0f}x SciPy"
        )
    report["sharded"] = sharded

    # 5. time to first result: cold and warm compilation cache, fresh processes
    # (warm_start.py next to this file: the README example and each method)
    print("time to first result, cold and warm cache (fresh processes) ...", flush=True)
    warm_start = _warm_start_module()
    report["first_result"] = warm_start.measure(
        ("readme", "greedy", "local") if quick else warm_start.RUNS
    )
    cache_root = Path(tempfile.mkdtemp(prefix="gp-bench-cache-"))
    try:
        if not quick:
            cache = cache_root / "paper"
            runs = {}
            for label in ("cold", "warm"):
                try:
                    runs[label] = paper_run(cache, cache_root / "paper-out")
                except (RuntimeError, subprocess.TimeoutExpired) as err:
                    # recorded (and the exit status 1) instead of losing the other figures
                    runs[label] = {"error": str(err)}
                    print(
                        f"  gesture-prims run configs/paper.toml ({label} cache) FAILED: "
                        f"{str(err).strip().splitlines()[-1]}"
                    )
                    break
                print(
                    f"  gesture-prims run configs/paper.toml ({label} cache): first result "
                    f"after {runs[label]['first_result_s']:.1f} s, whole run "
                    f"{runs[label]['process_wall_s']:.1f} s"
                )
            report["paper_run"] = runs
    finally:
        shutil.rmtree(cache_root, ignore_errors=True)

    # 6. peak memory, one fresh process per configuration
    print("peak memory (fresh processes) ...", flush=True)
    memory = []
    for method, b in (
        (("greedy", 64), ("local", 64), ("gradient", 8))
        if quick
        else (("greedy", 4096), ("local", 4096), ("gradient", 64))
    ):
        r = run_child("memory", b, method)
        memory.append(
            {
                "method": method,
                "b": b,
                "peak_rss_bytes": r["peak_rss_bytes"],
                "rss_after_setup_bytes": r["rss_setup_bytes"],
                **({"options": r["options"]} if "options" in r else {}),
            }
        )
        print(
            f"  {method} B={b}: peak {r['peak_rss_bytes'] / 2**20:.0f} MiB (after imports "
            f"and data {r['rss_setup_bytes'] / 2**20:.0f} MiB)"
        )
    report["memory"] = memory

    report["machine"]["load_average_end"] = load()
    report["total_s"] = time.perf_counter() - t_all
    (out_dir / "benchmarks.json").write_text(json.dumps(report, indent=1))
    (out_dir / "benchmarks.md").write_text(markdown(report))
    print(
        f"wrote {out_dir / 'benchmarks.json'} and {out_dir / 'benchmarks.md'} "
        f"({report['total_s'] / 60:.1f} min)"
    )
    if any("error" in r for r in report.get("paper_run", {}).values()):
        sys.exit("gesture-prims run configs/paper.toml failed (see benchmarks.json)")
    del gp


def markdown(rep: dict) -> str:
    m = rep["machine"]
    sp = rep["scipy"]
    lines = [
        "# gesture-prims benchmarks",
        "",
        f"Command: `{rep['command']}`",
        f"Machine: {m['cpus']} CPUs ({m['processor']}), Python {m['python']}, jax "
        f"{m['jax']}, numpy {m['numpy']}, scipy {m['scipy']}; load average "
        f"{m['load_average_start']} at the start, {m.get('load_average_end')} at the end.",
        f"Problem: N = {rep['problem']['N']}, K = {rep['problem']['K']}, D = "
        f"{rep['problem']['D']}, density det, natural boundary.",
        "",
        "SciPy: a Python loop over gestures with `scipy.interpolate.CubicSpline` "
        "(greedy and local as in the paper, gradient by SLSQP from each of the package's "
        "starts, the best end per k), timed on a subset: "
        + ", ".join(
            f"{k} {v['gestures']} gestures, {fmt_rate(v['per_second'])} gestures/s"
            for k, v in sp.items()
        )
        + ". Its throughput does not depend on B; the "
        "ratios below are package throughput over SciPy throughput.",
        "",
    ]
    g = sp["gradient"]
    lines += [
        f"SciPy gradient: {g['note']}; SLSQP iterations median {g['nit_median']:.0f}, "
        f"most {g['nit_max']}; {g['infeasible_ends']} ends outside the constraints left out. "
        "One start: the local solution only.",
        "",
        "Agreement before timing: "
        + ", ".join(
            f"{k}: {v['identical_indices']}/{v['gestures']} gestures with identical indices, "
            f"error curves within {v['max_rel_curve_diff']:.1e} relative"
            for k, v in rep["agreement"].items()
        )
        + ".",
        "",
        "## Throughput after compilation (one device, float64 and float32)",
        "",
        "| method | B | dtype | median s | gestures/s | x SciPy | notes |",
        "|---|---:|---|---:|---:|---:|---|",
    ]
    for r in rep["package"]:
        if r["method"] == "gradient":
            continue
        note = ""
        if "ratio_vs_float64" in r:
            note = (
                f"{r['ratio_vs_float64']:.2f}x float64; indices as float64 in "
                f"{100 * r['indices_equal_float64']:.1f}% of gestures"
            )
        lines.append(
            f"| {r['method']} | {r['b']} | {r['dtype']} | {r['median_s']:.4f} | "
            f"{fmt_rate(r['per_second'])} | {r['ratio_vs_scipy']:.1f} | {note} |"
        )
    grad = [r for r in rep["package"] if r["method"] == "gradient"]
    lines += [
        "",
        "## Gradient placement (float64, the same starts as SciPy)",
        "",
        "Both from the same starts (8, or 1: the local solution), the best end per "
        "(gesture, k). E ratios over the (gesture, k) of the SciPy subset (E pkg <= E "
        "SciPy: to 1e-9, and to 1e-4 relative, past the solvers' tolerances); solver steps "
        "from `refine_times` on those starts, over every (gesture, start, k) of the "
        "batch; race r/s: after r steps only s starts per k go on (0: every start to "
        "its end).",
        "",
        "| solver | starts | race | B | median s | gestures/s | x SciPy | "
        "E pkg / E SciPy median | min | max | E pkg <= E SciPy | to 1e-4 | steps median | "
        "mean | p95 | at max_steps | cut by race |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in grad:
        race = f"{r['race_steps']}/{r['survivors']}" if r["race_steps"] else "0"
        lines.append(
            f"| {r['solver']} | {r['n_starts']} | {race} | {r['b']} | {r['median_s']:.3f} | "
            f"{fmt_rate(r['per_second'])} | {r['ratio_vs_scipy']:.2f} | "
            f"{r['e_ratio_median']:.4f} | {r['e_ratio_min']:.4f} | {r['e_ratio_max']:.4f} | "
            f"{100 * r['frac_e_le_scipy']:.1f}% | {100 * r['frac_e_le_scipy_1e4']:.1f}% | "
            f"{r['steps_median']:.0f} | "
            f"{r['steps_mean']:.1f} | {r['steps_p95']:.0f} | {100 * r['frac_max_steps']:.1f}% | "
            f"{100 * r['frac_cut_by_race']:.1f}% |"
        )
    if grad:
        lines += [
            "",
            f"max_steps {grad[0]['max_steps']}. SciPy's E at the package's times is "
            f"within {max(r['e_check_max_rel'] for r in grad):.1e} of the package's E "
            "(the two compute the same E); `refine_times`' best E within "
            f"{max(r['refine_vs_find_max_rel'] for r in grad):.1e} of "
            "`find_primitives`'.",
        ]
    lines += [
        "",
        "## Both cores: gestures sharded over 2 host devices",
        "",
        "| method | B | gestures/s | x one device | x SciPy |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in rep["sharded"]:
        lines.append(
            f"| {r['method']} | {r['b']} | {fmt_rate(r['per_second'])} | "
            f"{r['speedup_vs_one_device']:.2f} | {r['ratio_vs_scipy']:.0f} |"
        )
    lines += [
        "",
        "## Time to first result (fresh process, warm_start.py)",
        "",
        _warm_start_module().table(rep["first_result"]),
    ]
    opts = next((r["options"] for r in rep["memory"] if "options" in r), None)
    if opts:
        lines += ["", f'Under peak memory `method="gradient"`: `{opts}`.']
    if "paper_run" in rep:
        lines += ["", "`gesture-prims run configs/paper.toml`, fresh process:", ""]
        for label, r in rep["paper_run"].items():
            if "error" in r:
                lines.append(f"- {label} cache: FAILED: `{r['error'].strip().splitlines()[-1]}`")
                continue
            lines.append(
                f"- {label} cache: first result ({r['first_variant']}) after "
                f"{r['first_result_s']:.1f} s, whole run {r['process_wall_s']:.1f} s; "
                "steps: " + ", ".join(f"{k} {v['seconds']:.2f} s" for k, v in r["steps"].items())
            )
    lines += [
        "",
        "## Peak memory (VmHWM of a fresh process)",
        "",
        "| method | B | peak MiB | after imports and data MiB |",
        "|---|---:|---:|---:|",
    ]
    for r in rep["memory"]:
        lines.append(
            f"| {r['method']} | {r['b']} | {r['peak_rss_bytes'] / 2**20:.0f} | "
            f"{r['rss_after_setup_bytes'] / 2**20:.0f} |"
        )
    lines += ["", f"Total benchmark time: {rep['total_s'] / 60:.1f} min.", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
