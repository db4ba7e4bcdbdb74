"""DTW throughput: `gesture_prims.recognition.dtw_distances` (JAX, jit-compiled, batched
over pairs) against dtaidistance's C implementation and a plain NumPy/Python loop, on
one machine, in one run.

    python experiments/benchmarks/dtw.py [--quick] [--data FOLDER] [--out runs/benchmarks]

Cases: synthetic repetitions of fixed length (64, 128, 256 frames, 4 angles) and the
real MSRC-12 repetitions (right-arm angles, the raw segments the recognition experiment
uses, from `gesture_prims.recognition.load_labelled`) of the shared subset
``shared/data/msrc12`` next to the repository, or of `--data` (e.g. the whole data set:
`--recordings` and `--max-segments` bound how much of it is read and compared). A case
whose data is absent is skipped with a message. Every case is all pairs of its
repetitions (each unordered pair once); no band.

Cells: the sum over the pairs of `T_a * T_b`, the cells of the full cost matrices (what
every implementation here fills; padded cells that ours also computes do not count).
Throughput is cells per second after the first call: median of `--repeats` calls. The
first-call column is the first call's seconds (for ours, compilation included), the
compile column that minus the warm median: about 0 where an earlier case compiled the
same shapes (ours compiles once per padded length, a multiple of 32 frames, and
wrapping or not).

Rows:

- ``ours``: `dtw_distances(seqs, periods=(0, 0, 0, 0))`: the Euclidean frame distance,
  no angle wrapped (what dtaidistance computes), path cost / (T_a + T_b); it runs one
  chunk of pairs per core at a time (so compare with dtaidistance's OpenMP row on a
  machine of more than one core).
- ``ours, ARM periods`` (MSRC-12 only): `dtw_distances(seqs)`, azimuth and twist
  wrapped (what the recognition runs).
- ``dtaidistance C``: `dtw_ndim.distance_matrix_fast(seqs, inner_dist="euclidean",
  parallel=False, compact=True)`: the same path cost, not normalised (compared after
  dividing by T_a + T_b), one thread; ``dtaidistance C, OpenMP``: the same with
  ``parallel=True`` (every core); ``dtaidistance C, sq. Euclidean``: its default local
  cost (squared Euclidean, the square root of the path sum returned), one thread.
- ``NumPy loop``: the textbook recursion in a Python double loop over a NumPy cost
  matrix (the way a researcher would write it), on a few pairs only (its time per cell
  does not depend on how many); with each row's own local cost it is the reference of
  the agreement column.

Agreement (column ``max rel. diff``): the largest relative difference of a row's
distances from its reference: ours and dtaidistance (both local costs) against the NumPy
loop of the same definition on the NumPy pairs, and ours against dtaidistance C on every
pair (``... / dtaidistance``). The script exits with status 1 (after writing its outputs)
if any is above 1e-9.

`--quick`: lengths 16 and 32, 6 repetitions each, two MSRC-12 recordings and at most 12
of their segments, one warm call (the test of this script runs it).

Outputs `dtw.json` and `dtw.md` in `--out` and prints the table. No assertion on
timings: this reports. The machine's load average is recorded at the start and the
end; other work on the machine shows in the numbers.
"""

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
SHARED_MSRC12 = ROOT.parent / "shared" / "data" / "msrc12"
N_ANGLES = 4
TOLERANCE = 1e-9


# --- data ---------------------------------------------------------------------------------


def synthetic(n_seq: int, length: int, seed: int = 0) -> list[np.ndarray]:
    """`n_seq` smooth random trajectories `(length, 4)` degrees, every angle within
    [-80, 80] (so no difference reaches 180: wrapping the periodic ones changes
    nothing)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, length)[:, None]
    out = []
    for _ in range(n_seq):
        freq = rng.uniform(0.5, 2.5, size=(3, N_ANGLES))
        phase = rng.uniform(0, 2 * np.pi, size=(3, N_ANGLES))
        amp = rng.uniform(5, 25, size=(3, N_ANGLES))
        x = np.sum(amp[:, None] * np.sin(2 * np.pi * freq[:, None] * t + phase[:, None]), 0)
        out.append(np.clip(x + rng.normal(scale=1.0, size=x.shape), -80, 80))
    return out


def msrc12_segments(
    folder: Path, recordings: int | None, max_segments: int | None, seed: int = 0
) -> tuple[list[np.ndarray], str]:
    """The raw right-arm segments `(T_i, 4)` of the MSRC-12 recordings in `folder` (at
    most `recordings` of them, spread over the sorted file names), as the recognition
    experiment cuts them (`load_labelled`); at most `max_segments` of them (a seeded
    random choice, in order)."""
    from gesture_prims.io import list_msrc12
    from gesture_prims.recognition import load_labelled
    from gesture_prims.recognition._rconfig import config_for_data

    files = list_msrc12(folder)
    with tempfile.TemporaryDirectory() as tmp:
        src = folder
        if recordings is not None and recordings < len(files):
            src = Path(tmp) / "data"
            src.mkdir()
            pick = np.linspace(0, len(files) - 1, recordings).round().astype(int)
            for k in dict.fromkeys(pick.tolist()):
                for f in (files[k], files[k].with_suffix(".tagstream")):
                    if f.exists():
                        (src / f.name).symlink_to(f.resolve())
            files = [files[k] for k in dict.fromkeys(pick.tolist())]
        data = load_labelled(config_for_data(src), Path(tmp) / "work")
    if data.raw is None:
        raise RuntimeError(f"{folder}: no raw segments")
    raw = [np.ascontiguousarray(r, np.float64) for r in data.raw]
    total = len(raw)
    if max_segments is not None and total > max_segments:
        keep = np.sort(np.random.default_rng(seed).choice(total, max_segments, replace=False))
        raw = [raw[k] for k in keep]
    lengths = [len(r) for r in raw]
    what = (
        f"MSRC-12 {folder}: {len(files)} recordings, {len(raw)} of {total} segments, "
        f"{min(lengths)}-{max(lengths)} frames (median {int(np.median(lengths))})"
    )
    return raw, what


# --- the plain NumPy implementation -------------------------------------------------------


def numpy_dtw(a: np.ndarray, b: np.ndarray, period=None, squared: bool = False) -> float:
    """The textbook recursion: accumulated cost of the best path through the Euclidean
    (or, `squared`, squared Euclidean) frame distances, the periodic angles' differences
    wrapped into [-p/2, p/2); not normalised (the square root of it for `squared`)."""
    d = a[:, None, :] - b[None, :, :]
    if period is not None:
        p = np.asarray(period, float)
        safe = np.where(p > 0, p, 1.0)
        d = np.where(p > 0, d - safe * np.floor(d / safe + 0.5), d)
    cost = np.sum(d**2, axis=-1)
    if not squared:
        cost = np.sqrt(cost)
    la, lb = cost.shape
    acc = np.full((la + 1, lb + 1), np.inf)
    acc[0, 0] = 0.0
    for i in range(la):
        for j in range(lb):
            acc[i + 1, j + 1] = cost[i, j] + min(acc[i, j], acc[i, j + 1], acc[i + 1, j])
    return float(np.sqrt(acc[la, lb]) if squared else acc[la, lb])


# --- timing -------------------------------------------------------------------------------


def timed(fn, repeats: int) -> tuple[object, float, float]:
    """(result, seconds of the first call, median seconds of `repeats` more)."""
    t0 = time.perf_counter()
    out = fn()
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, first, float(np.median(times)) if times else first


def rel_diff(x, ref) -> float:
    x, ref = np.asarray(x, float), np.asarray(ref, float)
    return float(np.max(np.abs(x - ref) / np.maximum(np.abs(ref), 1e-300)))


def run_case(
    name: str, seqs: list[np.ndarray], repeats: int, n_numpy: int, arm_row: bool
) -> list[dict]:
    """The rows of one case: every implementation on all pairs of `seqs` (the NumPy
    loop on `n_numpy` of them)."""
    from gesture_prims.recognition import dtw_distances
    from gesture_prims.recognition._model import ARM_PERIODS

    n = len(seqs)
    ii, jj = np.triu_indices(n, k=1)
    lens = np.array([len(s) for s in seqs])
    cells = int(np.sum(lens[ii] * lens[jj]))
    norm = (lens[ii] + lens[jj]).astype(float)
    rows = []

    def row(impl, pairs, n_cells, first, warm, agree, against, compile_s=None):
        rows.append(
            {
                "case": name,
                "implementation": impl,
                "pairs": int(pairs),
                "cells": int(n_cells),
                "first_call_s": first,
                "compile_s": compile_s,
                "warm_s": warm,
                "cells_per_s": n_cells / warm if warm > 0 else None,
                "max_rel_diff": agree,
                "against": against,
            }
        )

    # the NumPy loop on a few pairs spread over the list: the reference of each definition
    pick = np.unique(np.linspace(0, len(ii) - 1, min(n_numpy, len(ii))).round().astype(int))
    np_cells = int(np.sum(lens[ii[pick]] * lens[jj[pick]]))
    t0 = time.perf_counter()
    ref_plain = np.array([numpy_dtw(seqs[ii[p]], seqs[jj[p]]) for p in pick])
    np_s = time.perf_counter() - t0
    ref_arm = np.array([numpy_dtw(seqs[ii[p]], seqs[jj[p]], ARM_PERIODS) for p in pick])
    ref_sq = np.array([numpy_dtw(seqs[ii[p]], seqs[jj[p]], squared=True) for p in pick])

    dist, first, warm = timed(lambda: dtw_distances(seqs, periods=(0.0,) * N_ANGLES), repeats)
    ours = dist[ii, jj]
    row(
        "ours",
        len(ii),
        cells,
        first,
        warm,
        rel_diff(ours[pick] * norm[pick], ref_plain),
        "NumPy loop",
        compile_s=max(first - warm, 0.0),
    )
    if arm_row:
        dist_arm, first_a, warm_a = timed(lambda: dtw_distances(seqs), repeats)
        row(
            "ours, ARM periods",
            len(ii),
            cells,
            first_a,
            warm_a,
            rel_diff(dist_arm[ii, jj][pick] * norm[pick], ref_arm),
            "NumPy loop (wrapped)",
            compile_s=max(first_a - warm_a, 0.0),
        )
    try:
        from dtaidistance import dtw_ndim
    except ImportError:
        print(
            f"  {name}: dtaidistance not installed (pip install -e '.[bench]'): its rows skipped",
            flush=True,
        )
    else:

        def dtai(parallel, inner="euclidean"):
            return np.asarray(
                dtw_ndim.distance_matrix_fast(
                    seqs, inner_dist=inner, parallel=parallel, compact=True
                )
            )

        c_eu, first_c, warm_c = timed(lambda: dtai(False), repeats)
        row(
            "dtaidistance C",
            len(ii),
            cells,
            first_c,
            warm_c,
            rel_diff(c_eu[pick], ref_plain),
            "NumPy loop",
        )
        rows.append(
            dict(
                rows[0],
                implementation="ours / dtaidistance",
                max_rel_diff=rel_diff(ours * norm, c_eu),
                against="dtaidistance C",
                pairs=len(ii),
                cells=cells,
                first_call_s=None,
                compile_s=None,
                warm_s=None,
                cells_per_s=None,
            )
        )
        c_par, first_p, warm_p = timed(lambda: dtai(True), repeats)
        row(
            f"dtaidistance C, OpenMP ({os.cpu_count()} cores)",
            len(ii),
            cells,
            first_p,
            warm_p,
            rel_diff(c_par, c_eu),
            "dtaidistance C",
        )
        c_sq, first_s, warm_s = timed(lambda: dtai(False, "squared euclidean"), repeats)
        row(
            "dtaidistance C, sq. Euclidean",
            len(ii),
            cells,
            first_s,
            warm_s,
            rel_diff(c_sq[pick], ref_sq),
            "NumPy loop (sq. Euclidean)",
        )
    row("NumPy loop", len(pick), np_cells, np_s, np_s, None, None)
    base = next((r["cells_per_s"] for r in rows if r["implementation"] == "dtaidistance C"), None)
    for r in rows:
        r["ratio_vs_dtaidistance"] = r["cells_per_s"] / base if base and r["cells_per_s"] else None
    return rows


# --- output -------------------------------------------------------------------------------


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


HEADER = (
    "| case | implementation | pairs | cells | first call s | compile s | warm s "
    "| cells/s | vs dtaidistance C | max rel. diff | against |"
)


def table(rows: list[dict]) -> str:
    lines = [HEADER, "|" + " --- |" * 11]
    for r in rows:
        lines.append(
            f"| {r['case']} | {r['implementation']} | {r['pairs']} | {r['cells']:.3g} "
            f"| {_fmt(r['first_call_s'], '.3g')} | {_fmt(r['compile_s'], '.3g')} "
            f"| {_fmt(r['warm_s'], '.3g')} | {_fmt(r['cells_per_s'], '.3g')} "
            f"| {_fmt(r['ratio_vs_dtaidistance'], '.3g')} | {_fmt(r['max_rel_diff'], '.2g')} "
            f"| {r['against'] or '-'} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny inputs (the test's)")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "benchmarks")
    ap.add_argument(
        "--data",
        type=Path,
        default=None,
        help=f"an MSRC-12 folder (default {SHARED_MSRC12}, skipped if absent)",
    )
    ap.add_argument(
        "--lengths", default=None, help="synthetic lengths, e.g. 64,128,256 (an empty string: none)"
    )
    ap.add_argument(
        "--n-seq",
        type=int,
        default=None,
        help="synthetic repetitions per length (all pairs of them)",
    )
    ap.add_argument(
        "--recordings",
        type=int,
        default=None,
        help="read at most this many MSRC-12 recordings (default all)",
    )
    ap.add_argument(
        "--max-segments",
        type=int,
        default=None,
        help="compare at most this many MSRC-12 segments (default 400)",
    )
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--numpy-pairs", type=int, default=None)
    args = ap.parse_args(argv)
    quick = args.quick
    lengths = (
        [int(v) for v in args.lengths.split(",") if v.strip()]
        if args.lengths is not None
        else [16, 32]
        if quick
        else [64, 128, 256]
    )
    n_seq = args.n_seq or (6 if quick else 64)
    repeats = args.repeats or (1 if quick else 3)
    n_numpy = args.numpy_pairs or (2 if quick else 3)
    recordings = args.recordings or (2 if quick else None)
    max_segments = args.max_segments or (12 if quick else 400)

    import jax

    import gesture_prims  # noqa: F401  (float64)

    meta = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "load_start": [round(x, 2) for x in os.getloadavg()],
        "quick": quick,
    }
    try:
        import dtaidistance

        meta["dtaidistance"] = dtaidistance.__version__
    except ImportError:
        meta["dtaidistance"] = None
    print(
        f"DTW benchmark: jax {meta['jax']} ({meta['backend']}), dtaidistance "
        f"{meta['dtaidistance']}, {meta['cpus']} cpus, load {meta['load_start']}",
        flush=True,
    )
    rows, cases = [], []
    for length in lengths:
        name = f"synthetic T={length}"
        print(f"{name}: {n_seq} repetitions", flush=True)
        rows += run_case(name, synthetic(n_seq, length), repeats, n_numpy, arm_row=False)
        cases.append({"case": name, "what": f"{n_seq} synthetic repetitions of {length} frames"})
    folder = args.data or SHARED_MSRC12
    if not folder.is_dir():
        print(f"MSRC-12: {folder} not found, the real-data case skipped", flush=True)
    else:
        t0 = time.perf_counter()
        seqs, what = msrc12_segments(folder, recordings, max_segments)
        print(f"{what} (read in {time.perf_counter() - t0:.1f} s)", flush=True)
        rows += run_case("MSRC-12", seqs, repeats, n_numpy, arm_row=True)
        cases.append({"case": "MSRC-12", "what": what})
    meta["load_end"] = [round(x, 2) for x in os.getloadavg()]
    text = table(rows)
    print(text, flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "dtw.json").write_text(
        json.dumps({"meta": meta, "cases": cases, "rows": rows}, indent=1) + "\n"
    )
    md = [
        "# DTW throughput",
        "",
        f"jax {meta['jax']} ({meta['backend']}), dtaidistance {meta['dtaidistance']}, "
        f"Python {meta['python']}, {meta['cpus']} cpus; load average {meta['load_start']} "
        f"at the start, {meta['load_end']} at the end.",
        "",
        *[f"- {c['case']}: {c['what']}" for c in cases],
        "",
        "Cells: sum over the pairs of T_a * T_b (full cost matrices, no band). Ratio: "
        "cells/s over dtaidistance C's (one thread). Max rel. diff: against the row named "
        "(the NumPy loop on its pairs, or dtaidistance C on every pair).",
        "",
        text,
        "",
    ]
    (args.out / "dtw.md").write_text("\n".join(md))
    bad = [r for r in rows if r["max_rel_diff"] is not None and not r["max_rel_diff"] <= TOLERANCE]
    for r in bad:
        print(
            f"DISAGREE: {r['case']}, {r['implementation']}: max rel. diff "
            f"{r['max_rel_diff']:.3g} against {r['against']}",
            file=sys.stderr,
        )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
