"""Time to the first result from Python in a fresh process, with an empty (cold) and a
filled (warm) persistent compilation cache, and where that time goes.

    python experiments/benchmarks/warm_start.py [--methods greedy,local,...] [--out runs/benchmarks]

Runs (each in a fresh process, cold then warm, one temporary cache folder per run,
removed at the end; the children get ``GESTURE_PRIMS_CACHE`` set to it and no
``JAX_COMPILATION_CACHE_DIR``, so the user's own cache is never read or written):

- ``readme``: the Python example of README.md (its "## Python" section), exactly as
  written, run as a script; its first result is its first ``print``.
- ``greedy``, ``local``, ``gradient``, ``exhaustive``: `gesture_prims.find_primitives`
  with that method on the README example's data (8 gestures x 10 repetitions, N = 100,
  D = 4, density "det"; k = 6, k = 3 for exhaustive), after `trajectory_stats` and
  `density_weights`.

Columns, seconds: ``jax`` (``import jax``), ``package`` (``import gesture_prims`` after
it), ``data`` (the first `trajectory_stats` and `density_weights` calls, their
compilation included; readme: none), then for the first `find_primitives` call (readme:
everything until the first print) the time JAX spent tracing the Python functions
(``trace``), lowering them to StableHLO (``lower``: the cache key is a hash of that),
compiling or reading the compiled programs from the cache (``compile/read``; ``read``:
the part spent reading cache entries, hits only), the call's other time (``run+``:
dispatch and the computation; ``alone`` is the median of two further calls, the
computation by itself), and ``first`` (the first result, seconds since the process
started, interpreter start-up included; ``CPU``: the CPU seconds the process had used by
then, all threads, which other work on a shared machine inflates less than ``first``).
``hits``/``misses``: cache lookups. The
figures come from JAX's own monitoring events (``/jax/core/compile/...``,
``/jax/compilation_cache/...``).

Writes ``warm_start.json`` and ``warm_start.md`` to ``--out`` and prints the table. No
assertion on timings: this reports; it exits with status 1 if a child fails.
`run_benchmarks.py` runs it as its "time to first result" section (`measure`, `table`).
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RUNS = ("readme", "greedy", "local", "gradient", "exhaustive")
K = {"greedy": 6, "local": 6, "gradient": 6, "exhaustive": 3}
EVENTS = {
    "trace": "/jax/core/compile/jaxpr_trace_duration",
    "lower": "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "compile": "/jax/core/compile/backend_compile_duration",
    "read": "/jax/compilation_cache/cache_retrieval_time_sec",
}
COUNTS = {
    "hits": "/jax/compilation_cache/cache_hits",
    "misses": "/jax/compilation_cache/cache_misses",
}


def readme_example(readme: Path = ROOT / "README.md") -> str:
    """The first ```python block after the ``## Python`` heading of `readme`."""
    text = readme.read_text()
    section = text[text.index("\n## Python") :]
    start = section.index("```python\n") + len("```python\n")
    return section[start : section.index("\n```", start)] + "\n"


def _process_age() -> float:
    """Seconds since this process started (Linux /proc; 0 elsewhere)."""
    try:
        with open("/proc/self/stat") as f:
            started = int(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as f:
            return max(float(f.read().split()[0]) - started / os.sysconf("SC_CLK_TCK"), 0.0)
    except (OSError, ValueError, IndexError):
        return 0.0


def _cpu_seconds() -> float:
    """CPU seconds (user + system) this process has used, all its threads."""
    import resource

    use = resource.getrusage(resource.RUSAGE_SELF)
    return use.ru_utime + use.ru_stime


# --- the child: one run in a fresh process ---------------------------------------------------


def child_main(run: str) -> None:
    """One run; prints one line ``RESULT {json}``."""
    t0 = time.perf_counter()
    age0 = _process_age()
    import jax
    from jax._src import monitoring

    t_jax = time.perf_counter()
    sums = dict.fromkeys([*EVENTS, *COUNTS], 0.0)
    names = {v: k for k, v in EVENTS.items()}
    counts = {v: k for k, v in COUNTS.items()}

    def on_duration(event, duration, **kw):
        if event in names:
            sums[names[event]] += duration

    def on_event(event, **kw):
        if event in counts:
            sums[counts[event]] += 1

    monitoring.register_event_duration_secs_listener(on_duration)
    monitoring.register_event_listener(on_event)
    import numpy as np

    import gesture_prims as gp

    t_pkg = time.perf_counter()
    out = {
        "run": run,
        "cache": jax.config.jax_compilation_cache_dir,
        "jax_s": t_jax - t0,
        "package_s": t_pkg - t_jax,
    }
    if run == "readme":
        import builtins

        first = {}
        real_print = builtins.print

        def timed_print(*a, **kw):
            if not first:
                first["t"] = time.perf_counter()
                first["cpu"] = _cpu_seconds()
                first["events"] = dict(sums)
            real_print(*a, **kw)

        builtins.print = timed_print
        try:
            exec(compile(readme_example(), "README.md", "exec"), {"__name__": "__main__"})
        finally:
            builtins.print = real_print
        out.update(
            first["events"],
            data_s=None,
            first_call_s=first["t"] - t_pkg,
            whole_s=time.perf_counter() - t0 + age0,
            alone_s=None,
        )
        t_first, first_cpu = first["t"], first["cpu"]
    else:
        # the README example's data
        rng = np.random.default_rng(0)
        t = np.linspace(0, 1, 100)
        mean = 60 * np.sin(np.pi * t)[:, None] ** 2 * np.array([1.0, -0.5, 0.3, 0.8])
        x = mean + rng.normal(scale=2.0, size=(8, 10, 100, 4))
        st = gp.trajectory_stats(x)
        beta = gp.density_weights(st.cov, kind="det")
        jax.block_until_ready(beta)
        t_data = time.perf_counter()
        before = dict(sums)

        def call():
            res = gp.find_primitives(st.mean, beta, n_primitives=K[run], method=run)
            return np.asarray(res.error_curve)

        call()
        t_first, first_cpu = time.perf_counter(), _cpu_seconds()
        out.update(
            {k: sums[k] - before[k] for k in sums},
            data_s=t_data - t_pkg,
            first_call_s=t_first - t_data,
        )
        alone = []
        for _ in range(2):
            a = time.perf_counter()
            call()
            alone.append(time.perf_counter() - a)
        out["alone_s"] = float(np.median(alone))
    out["first_s"] = t_first - t0 + age0
    out["cpu_s"] = first_cpu
    out["run_s"] = out["first_call_s"] - out["trace"] - out["lower"] - out["compile"]
    print("RESULT " + json.dumps(out), flush=True)


# --- the parent ------------------------------------------------------------------------------


def run_child(run: str, cache: Path, timeout: float = 1800) -> dict:
    """`run` in a fresh process with the compilation cache in `cache` (only there)."""
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("JAX_COMPILATION_CACHE_DIR", "JAX_ENABLE_COMPILATION_CACHE")
    }
    env["GESTURE_PRIMS_CACHE"] = str(cache)
    env.setdefault("JAX_PLATFORMS", "cpu")
    proc = subprocess.run(
        [sys.executable, __file__, "--child", run],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=timeout,
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"warm_start child {run} failed:\n{proc.stderr[-3000:]}")
    out = json.loads(lines[-1][len("RESULT ") :])
    if out["cache"] != str(cache.resolve()):
        raise RuntimeError(f"child {run} used the cache {out['cache']}, not {cache}")
    return out


def measure(runs=RUNS, log=print) -> list[dict]:
    """Cold then warm for each of `runs`, a fresh temporary cache folder per run (removed
    at the end): one row per (run, cache)."""
    rows = []
    root = Path(tempfile.mkdtemp(prefix="gp-warm-start-"))
    try:
        for run in runs:
            folder = root / run
            for label in ("cold", "warm"):
                r = run_child(run, folder)
                r["cache"] = label
                entries = [p for p in folder.iterdir() if p.name.endswith("-cache")]
                r["entries"] = len(entries)
                r["cache_bytes"] = sum(p.stat().st_size for p in entries)
                rows.append(r)
                log(
                    f"  {run:10s} {label}: first result {r['first_s']:.2f} s after the "
                    f"process started (import {r['jax_s'] + r['package_s']:.2f} s, "
                    f"trace {r['trace']:.2f} s, lower {r['lower']:.2f} s, compile/read "
                    f"{r['compile']:.2f} s)",
                    flush=True,
                )
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return rows


def table(rows: list[dict]) -> str:
    """The rows of `measure` as a markdown table."""

    def f(x, digits=2):
        return "" if x is None else f"{x:.{digits}f}"

    lines = [
        "| run | cache | jax | package | data | trace | lower | compile/read | read "
        "| run+ | alone | first | CPU | hits | misses |",
        "|---|---|" + "---:|" * 13,
    ]
    for r in rows:
        lines.append(
            f"| {r['run']} | {r['cache']} | {f(r['jax_s'])} | {f(r['package_s'])} | "
            f"{f(r['data_s'])} | {f(r['trace'])} | {f(r['lower'])} | {f(r['compile'])} | "
            f"{f(r['read'])} | {f(r['run_s'])} | {f(r['alone_s'], 3)} | "
            f"**{f(r['first_s'])}** | {f(r['cpu_s'])} | {r['hits']:.0f} | "
            f"{r['misses']:.0f} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--methods",
        default=",".join(RUNS),
        help=f"comma-separated runs among {', '.join(RUNS)} (default all)",
    )
    ap.add_argument("--out", default="runs/benchmarks", help="output folder")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child_main(args.child)
        return
    runs = [r.strip() for r in args.methods.split(",") if r.strip()]
    bad = [r for r in runs if r not in RUNS]
    if bad:
        ap.error(f"--methods: unknown {', '.join(bad)}; expected some of {', '.join(RUNS)}")
    out_dir = Path(args.out) if Path(args.out).is_absolute() else ROOT / args.out
    load = [round(x, 2) for x in os.getloadavg()]
    print(f"time to the first result in fresh processes, {os.cpu_count()} CPUs, load {load}")
    try:
        rows = measure(runs)
    except (RuntimeError, subprocess.TimeoutExpired) as err:
        sys.exit(str(err))
    report = {
        "command": " ".join(["python", "experiments/benchmarks/warm_start.py", *sys.argv[1:]]),
        "cpus": os.cpu_count(),
        "load_average_start": load,
        "load_average_end": [round(x, 2) for x in os.getloadavg()],
        "rows": rows,
    }
    md = "\n".join(
        [
            "# Time to the first result from Python (fresh process)",
            "",
            f"{os.cpu_count()} CPUs, load average {load} at the start, "
            f"{report['load_average_end']} at the end; seconds.",
            "",
            table(rows),
            "",
        ]
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "warm_start.json").write_text(json.dumps(report, indent=1))
    (out_dir / "warm_start.md").write_text(md)
    print(table(rows))
    print(f"wrote {out_dir / 'warm_start.json'} and {out_dir / 'warm_start.md'}")


if __name__ == "__main__":
    main()
