"""Beyond the paper: are primitives enough to recognise gestures?

Leave-one-subject-out accuracy against the number of primitives (k = 1..10), with and
without the density, for greedy, local and gradient placement (and evenly spaced times as
a control), against Mahalanobis over the full resampled trajectory (with and without the
time tolerance) and 1-nearest-neighbour DTW on the raw segments; plus the "none of these"
answer on a class left out of training (open set) and streaming recognition of the
held-out subject's whole recordings. On the simulated eight gestures (3 subjects x 10
repetitions, the whole chain from FASTRAK bytes) and on the MSRC-12 Kinect recordings in
../shared/data/msrc12 (4 gestures x 3 subjects), when that folder is there.

    python experiments/recognition.py [--out runs/recognition] [--only simulated|msrc12]
                                      [--quick] [key=value ...]

Each dataset gets OUT/<dataset>/ with recognition.json, recognition.md, recognition.png and
the resolved config.toml (the same as `gesture-prims recognise configs/recognition.toml
--out OUT/<dataset>`); OUT/summary.md puts the two tables side by side with the wall time.
`--quick` runs k <= 4 with greedy and local only (a smoke test, about a minute).
"""

import argparse
import time
from pathlib import Path

from gesture_prims._files import write_bytes_atomic
from gesture_prims.recognition import load_recognition_config, run_recognition

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "recognition.toml"
MSRC12 = ROOT.parent / "shared" / "data" / "msrc12"
DATASETS = {
    "simulated": [],
    "msrc12": ["dataset.source=msrc12", "dataset.path=../../shared/data/msrc12"],
}
QUICK = ["recognition.k_max=4", "recognition.table_k=4", 'recognition.methods=["greedy","local"]']


def _row(name: str, v: dict, ks: list[int]) -> str:
    if v["kind"] == "primitives":
        cells = [f"{100 * v['accuracy'][k - 1]:.1f}" for k in ks]
    else:
        cells = [f"{100 * v['accuracy']:.1f}"] * len(ks)
    return f"| {name} | " + " | ".join(cells) + " |"


def summary(results: dict, wall: float) -> str:
    lines = [
        "# Recognition from primitives: summary",
        "",
        "Leave-one-subject-out accuracy (%), pooled over the folds; baselines repeat "
        "their one value in every column.",
        "",
    ]
    for name, res in results.items():
        ks = res["k"]
        lines += [
            f"## {name}: {res['dataset']}",
            "",
            f"`{res['command']}`",
            "",
            "| variant | " + " | ".join(f"k={k}" for k in ks) + " |",
            "|---" * (len(ks) + 1) + "|",
        ]
        lines += [_row(n, v, ks) for n, v in res["variants"].items()]
        if "open_set" in res:
            o = res["open_set"]
            lines += [
                "",
                f"Open set ({o['variant']}, k = {o['k']}): {o['rejected']} of "
                f"{o['of']} repetitions of a class left out of training answered none.",
            ]
        if "stream" in res:
            s = res["stream"]["total"]
            lines += [
                "",
                f"Streaming ({res['stream']['variant']}, k = {res['stream']['k']}): "
                f"{s['correct']} of {s['truth']} gestures correct, {s['wrong']} wrong, "
                f"{s['none']} none, {s['missed']} missed, {s['duplicates']} duplicates, "
                f"{s['spurious']} spurious.",
            ]
        lines += ["", f"Wall time {res['wall_seconds']['total']:.1f} s.", ""]
    lines += [f"Total wall time {wall:.1f} s.", ""]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "runs" / "recognition"))
    parser.add_argument("--only", choices=list(DATASETS), default=None)
    parser.add_argument("--quick", action="store_true", help="k <= 4, greedy and local only")
    parser.add_argument("overrides", nargs="*", metavar="key=value")
    args = parser.parse_args()
    out = Path(args.out)
    start = time.perf_counter()
    results = {}
    for name, data_overrides in DATASETS.items():
        if args.only and name != args.only:
            continue
        if name == "msrc12" and not MSRC12.is_dir():
            print(f"msrc12: skipped, no data at {MSRC12}")
            continue
        overrides = data_overrides + (QUICK if args.quick else []) + list(args.overrides)
        cfg, rcfg = load_recognition_config(CONFIG, overrides)
        command = " ".join(
            [
                "gesture-prims recognise",
                str(CONFIG.relative_to(ROOT)),
                *overrides,
                "--out",
                str(out / name),
            ]
        )
        print(f"== {name}")
        results[name] = run_recognition(cfg, rcfg, out / name, title=name, command=command)
    wall = time.perf_counter() - start
    write_bytes_atomic(out / "summary.md", summary(results, wall).encode())
    print(f"{wall:.1f} s; {out / 'summary.md'}")


if __name__ == "__main__":
    main()
