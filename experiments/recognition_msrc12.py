"""Issue 16: recognition on the whole MSRC-12, both protocols, three limb sets.

    python experiments/recognition_msrc12.py [--data DIR] [--out runs/recognition_msrc12]
                                             [--only iconic|all] [--limbs right_arm,...]
                                             [key=value ...]

Runs `gesture-prims recognise` (in this process) for

- ``iconic``: configs/msrc12_iconic.toml, the six iconic gestures in the 5 fixed folds
  of 6 people of Lehrmann, Gehler & Nowozin (CVPR 2014), per sequence and per
  repetition;
- ``all``: configs/msrc12_all.toml, the twelve gestures, leave-one-subject-out over the
  30 people;

each with the limb sets ``right_arm`` (the paper's), ``arms`` (right and left) and
``body`` (the four limbs), into OUT/<protocol>/<limb set>/ (recognition.json, .md, .png,
config.toml; resumable per fold like the command), and writes OUT/comparison.md: per
protocol a table of every variant and baseline at the config's ``table_k``, per
repetition and per sequence, limb sets side by side, with the published figures of the
iconic protocol and the wall times. ``--data`` replaces the configs' dataset.path (the
whole MSRC-12 is ../data/msrc12full next to the repository by default); the other
``key=value`` overrides go to every run. ``--from-json`` only rewrites comparison.md from
the recognition.json files already in OUT.
"""

import argparse
import json
import time
from pathlib import Path

from gesture_prims._files import write_bytes_atomic
from gesture_prims.recognition import load_recognition_config, run_recognition

ROOT = Path(__file__).resolve().parents[1]
PROTOCOLS = {
    "iconic": ROOT / "configs" / "msrc12_iconic.toml",
    "all": ROOT / "configs" / "msrc12_all.toml",
}
LIMB_SETS = {
    "right_arm": ["right_arm"],
    "arms": ["right_arm", "left_arm"],
    "body": ["right_arm", "left_arm", "right_leg", "left_leg"],
}
PUBLISHED = [  # Lehrmann, Gehler & Nowozin, CVPR 2014, Table 2: 6 iconic, per sequence
    ("kNN, 4-frame windows, vote", 78.4),
    ("1-NN FastDTW", 81.1),
    ("SVM", 83.1),
    ("HMM, raw joints", 63.6),
    ("HMM, PCA", 84.4),
    ("Dynamic Forest Model", 90.9),
]


def _cell(v: dict, tk: int, per: str) -> str:
    key = "accuracy" if per == "repetition" else "sequence_accuracy"
    value = v.get(key)
    if value is None:
        return "-"
    if isinstance(value, list):
        value = value[tk - 1]
    return f"{100 * value:.1f}"


def comparison(results: dict, wall: dict) -> str:
    """The markdown table of every protocol: a row per variant, per limb set the accuracy
    per sequence and per repetition at table_k."""
    lines = [
        "# Recognition on the whole MSRC-12: limb sets side by side",
        "",
        "Accuracy (%) pooled over the folds, nearest class (no rejection); the "
        "primitive variants at the config's `table_k` (fixed before the runs: no k "
        "is chosen on the test people). Per sequence: an MSRC-12 file, the majority "
        "vote of its repetitions (a tie broken by the smallest summed distance).",
        "",
    ]
    for protocol, by_limbs in results.items():
        if not by_limbs:
            continue
        first = next(iter(by_limbs.values()))
        tk = first["settings"]["table_k"]
        lines += [
            f"## {protocol}: {first['protocol']}",
            "",
            f"{len(first['classes'])} classes: {', '.join(first['classes'])}.",
            "",
        ]
        for limbs, res in by_limbs.items():
            reps = sum(res["counts"].values())
            seqs = res.get("sequences", {}).get("count", "?")
            lines.append(
                f"- {limbs}: {seqs} sequences, {reps} repetitions, "
                f"{len(res.get('skipped', []))} inputs skipped; `{res['command']}`; "
                f"wall {res['wall_seconds']['total']:.0f} s (this script: "
                f"{wall.get((protocol, limbs), float('nan')):.0f} s)"
            )
        head = " | ".join(f"{limbs} seq | {limbs} rep" for limbs in by_limbs)
        lines += [
            "",
            f"| variant (k = {tk} for primitives) | {head} |",
            "|---" * (1 + 2 * len(by_limbs)) + "|",
        ]
        names = list(dict.fromkeys(n for res in by_limbs.values() for n in res["variants"]))
        for name in names:
            cells = []
            for res in by_limbs.values():
                v = res["variants"].get(name)
                cells += [_cell(v, tk, "sequence"), _cell(v, tk, "repetition")] if v else ["-", "-"]
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        lines.append("")
        lines += [
            "Best k per variant (seen on the test people, for information only; the "
            "headline is the fixed k above):",
            "",
        ]
        for limbs, res in by_limbs.items():
            parts = []
            for name, v in res["variants"].items():
                if v["kind"] == "primitives":
                    acc = v["sequence_accuracy"]
                    k = max(range(len(acc)), key=lambda i: acc[i])
                    parts.append(f"{name} {100 * acc[k]:.1f} (k={k + 1})")
            lines.append(f"- {limbs}, per sequence: " + ", ".join(parts))
        lines.append("")
        if protocol == "iconic":
            lines += [
                "Published, the same protocol (6 iconic gestures, 5 folds of people, "
                "per sequence, 20 joints' positions): "
                + ", ".join(f"{n} {a}" for n, a in PUBLISHED)
                + " (Lehrmann, Gehler & Nowozin, CVPR 2014).",
                "",
            ]
    total = sum(wall.values())
    if wall:
        lines += [f"Wall time of this script's runs: {total:.0f} s.", ""]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--data",
        default=None,
        help="the MSRC-12 folder (default: the configs' ../../data/msrc12full)",
    )
    parser.add_argument("--out", default=str(ROOT / "runs" / "recognition_msrc12"))
    parser.add_argument("--only", choices=list(PROTOCOLS), default=None)
    parser.add_argument(
        "--limbs",
        default=",".join(LIMB_SETS),
        help=f"comma-separated limb sets of {list(LIMB_SETS)}",
    )
    parser.add_argument(
        "--from-json",
        action="store_true",
        help="only rewrite comparison.md from OUT's recognition.json files",
    )
    parser.add_argument("overrides", nargs="*", metavar="key=value")
    args = parser.parse_args()
    out = Path(args.out)
    limb_sets = [s.strip() for s in args.limbs.split(",") if s.strip()]
    unknown = [s for s in limb_sets if s not in LIMB_SETS]
    if unknown:
        parser.error(f"--limbs: unknown {unknown}; expected some of {list(LIMB_SETS)}")
    protocols = [args.only] if args.only else list(PROTOCOLS)
    results: dict = {p: {} for p in protocols}
    wall: dict = {}
    for protocol in protocols:
        for limbs in limb_sets:
            folder = out / protocol / limbs
            if args.from_json:
                path = folder / "recognition.json"
                if path.is_file():
                    results[protocol][limbs] = json.loads(path.read_text())
                continue
            overrides = [f"dataset.limbs={json.dumps(LIMB_SETS[limbs])}", *args.overrides]
            if args.data:
                overrides.insert(0, f"dataset.path={Path(args.data).resolve()}")
            cfg, rcfg = load_recognition_config(PROTOCOLS[protocol], overrides)
            command = " ".join(
                [
                    "gesture-prims recognise",
                    str(PROTOCOLS[protocol].relative_to(ROOT)),
                    *[f"'{o}'" for o in overrides],
                    "--out",
                    str(folder),
                ]
            )
            print(f"== {protocol}, {limbs}: {command}", flush=True)
            start = time.perf_counter()
            results[protocol][limbs] = run_recognition(
                cfg,
                rcfg,
                folder,
                title=f"MSRC-12 {protocol}, {limbs}",
                command=command,
                log=lambda *a: print(*a, flush=True),
            )
            wall[(protocol, limbs)] = time.perf_counter() - start
            print(f"   {wall[(protocol, limbs)]:.0f} s", flush=True)
            # the table so far, after every run (a long run stopped midway keeps it)
            write_bytes_atomic(out / "comparison.md", comparison(results, wall).encode())
    out.mkdir(parents=True, exist_ok=True)
    path = write_bytes_atomic(out / "comparison.md", comparison(results, wall).encode())
    print(f"{path}")


if __name__ == "__main__":
    main()
