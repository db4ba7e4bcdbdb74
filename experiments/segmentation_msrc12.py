"""How well `segment_gestures` cuts the MSRC-12 recordings into their repetitions.

Every recording of a folder of MSRC-12 csv + tagstream pairs (the whole published set:
594 sequences, 12 gestures, 30 subjects) is loaded with the angles of all four limbs
(`gp.io.load_msrc12_folder(folder, limbs=gp.kinematics.LIMBS)`, as the dataset builder
does) and segmented; the tags (one action point per repetition) are the truth:

- "own %": tags that lie in exactly one segment which holds no other tag, in percent of
  the tags (a missed repetition, two merged ones or a tag outside every segment all
  lose it);
- "extra %": segments without any tag, in percent of the tags;
- "at rest %": tags that lie where the body is still and back at rest (`at_rest`), which
  no segment of the motion holds: the limit of "own %" for segments without rest.

    python experiments/segmentation_msrc12.py FOLDER [--limbs right_arm,left_arm]
        [--cache /tmp/msrc12_angles.npz] [--processes 2] [--worst 10] [--slack S]
        [key=value ...]

`--limbs` segments with only those limbs' columns (default: all four); `key=value` sets
a `gp.SegmentParams` field (e.g. ``start_speed=60``). `--cache` keeps the loaded angles
and tags in an .npz (loading the whole set takes ~15 s, segmenting it ~5 s on 2
processes); it is rebuilt when missing or made from another folder (delete it after a
change to the loader). `--worst N` lists the N recordings with the most
tags not in their own segment plus extra segments. `--slack S` adds the two columns
again with every segment's end moved S seconds later (never past the next segment's
start), a diagnostic for tags placed after the motion (MSRC-12 "Bow" tags its action
point after the subject is upright again).
"""

import argparse
import multiprocessing
import sys
import time
from pathlib import Path

import numpy as np

import gesture_prims as gp
from gesture_prims._segment import segment_gestures, segment_signals


def load(folder: Path, cache: Path | None) -> dict[str, np.ndarray]:
    """The recordings' times, (T, 16) angles and tag frames, concatenated, with offsets."""
    if cache is not None and cache.is_file():
        with np.load(cache, allow_pickle=False) as z:
            if str(z["folder"]) == str(folder.resolve()):
                return {k: z[k] for k in z.files}
    found = gp.io.load_msrc12_folder(folder, limbs=gp.kinematics.LIMBS)
    if found.report():
        print(found.report(), file=sys.stderr)
    recs = found.recordings
    data = {
        "folder": np.array(str(folder.resolve())),
        "names": np.array([r.name for r in recs]),
        "gestures": np.array([r.gesture for r in recs], np.int64),
        "frame_offsets": np.cumsum([0] + [len(r.times) for r in recs]),
        "tag_offsets": np.cumsum([0] + [len(r.tag_frames) for r in recs]),
        "times": np.concatenate([r.times for r in recs]),
        "angles": np.concatenate([r.angles for r in recs]),
        "tags": np.concatenate([r.tag_frames for r in recs]).astype(np.int64),
        "n_skipped": np.array(len(found.skipped)),
    }
    if cache is not None:
        tmp = cache.with_name(cache.name + ".tmp.npz")
        np.savez(tmp, **data)
        tmp.replace(cache)
    return data


def score(seg: np.ndarray, tags: np.ndarray) -> tuple[int, int]:
    """(tags in their own segment, segments without a tag): a tag is in its own segment
    when it lies in exactly one segment and that segment holds no other tag."""
    per_segment = np.array([np.sum((tags >= a) & (tags < b)) for a, b in seg], np.int64)
    own = 0
    for k in tags:
        inside = np.flatnonzero((seg[:, 0] <= k) & (k < seg[:, 1]))
        own += int(inside.size == 1 and per_segment[inside[0]] == 1)
    return own, int(np.sum(per_segment == 0))


def widen(seg: np.ndarray, times: np.ndarray, slack: float) -> np.ndarray:
    """`seg` with every stop moved `slack` seconds later, never past the next start."""
    out = seg.copy()
    for i, (_, b) in enumerate(seg):
        limit = seg[i + 1, 0] if i + 1 < len(seg) else len(times)
        out[i, 1] = min(int(np.searchsorted(times, times[b - 1] + slack, side="right")), limit)
    return out


def at_rest(times, angles, tags, overrides) -> int:
    """How many tags lie where the body is still and back at rest: every frame within
    0.1 s slower than `stop_speed` and the rest distance below a fifth of the
    recording's 95th percentile. A segmenter of the motion cannot hold such a tag
    without taking rest into the repetition."""
    p = gp.SegmentParams(**overrides)
    sig = segment_signals(times, angles, p)
    near = 0.2 * np.percentile(sig.rest_distance, 95)
    count = 0
    for k in tags:
        w = (times >= times[k] - 0.1) & (times <= times[k] + 0.1)
        count += int(sig.speed[w].max() < p.stop_speed and sig.rest_distance[k] < near)
    return count


def _work(job):
    times, angles, tags, overrides, slack = job
    seg = segment_gestures(times, angles, **overrides)
    return (
        *score(seg, tags),
        len(seg),
        *score(widen(seg, times, slack), tags),
        at_rest(times, angles, tags, overrides),
    )


def _cells(res: np.ndarray, tags: int, slack: float) -> str:
    """The own % and extra % cells of a table row (and the widened ones with a slack)."""
    own, extra, _, own_w, extra_w, rest = res.sum(0)
    out = f"{100 * own / tags:>6.1f} {100 * extra / tags:>7.1f} {100 * rest / tags:>9.1f}"
    if slack:
        out += f"  {'':>7} {100 * own_w / tags:>6.1f} {100 * extra_w / tags:>7.1f}"
    return out


def parse_overrides(items: list[str]) -> dict:
    out = {}
    fields = {f.name: f for f in gp.SegmentParams.__dataclass_fields__.values()}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in fields:
            raise SystemExit(
                f"{item!r}: expected key=value with a SegmentParams field {sorted(fields)}"
            )
        out[key] = (
            value.lower() in ("1", "true", "yes")
            if isinstance(getattr(gp.SegmentParams(), key), bool)
            else float(value)
        )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument(
        "--limbs",
        default=",".join(gp.kinematics.LIMBS),
        help="comma-separated limbs to segment with (default: all four)",
    )
    ap.add_argument(
        "--cache",
        type=Path,
        default=None,
        help="an .npz to keep the loaded angles in (e.g. /tmp/msrc12_angles.npz)",
    )
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument(
        "--worst", type=int, default=0, help="list this many recordings with the most misses"
    )
    ap.add_argument(
        "--slack",
        type=float,
        default=0.0,
        help="also score with segment ends moved this many seconds later",
    )
    ap.add_argument("overrides", nargs="*", help="SegmentParams fields, key=value")
    args = ap.parse_args(argv)
    limbs = gp.kinematics.check_limbs(tuple(x.strip() for x in args.limbs.split(",")))
    overrides = parse_overrides(args.overrides)

    t0 = time.perf_counter()
    d = load(args.folder, args.cache)
    t_load = time.perf_counter() - t0
    cols = gp.kinematics.limb_columns(limbs)
    fo, to = d["frame_offsets"], d["tag_offsets"]
    jobs = [
        (
            d["times"][fo[i] : fo[i + 1]],
            d["angles"][fo[i] : fo[i + 1]][:, cols],
            d["tags"][to[i] : to[i + 1]],
            overrides,
            args.slack,
        )
        for i in range(len(d["names"]))
    ]
    t0 = time.perf_counter()
    if args.processes > 1:
        with multiprocessing.Pool(args.processes) as pool:
            results = pool.map(_work, jobs, chunksize=4)
    else:
        results = [_work(j) for j in jobs]
    t_seg = time.perf_counter() - t0
    # own, extra, segments, widened own and extra, tags at rest
    res = np.array(results, np.int64).reshape(-1, 6)
    n_tags = np.diff(to)

    print(
        f"MSRC-12 segmentation, limbs {','.join(limbs)}"
        + (f", {' '.join(args.overrides)}" if args.overrides else "")
        + f": {len(jobs)} recordings ({int(d['n_skipped'])} files skipped), "
        f"load {t_load:.1f} s, segment {t_seg:.1f} s"
    )
    head = f"{'gesture':<28} {'files':>5} {'tags':>5} {'own %':>6} {'extra %':>7} {'at rest %':>9}"
    if args.slack:
        head += f"  {f'+{args.slack:g} s:':>7} {'own %':>6} {'extra %':>7}"
    print(head)
    print("-" * len(head))
    for g in sorted(gp.io.GESTURE_NAMES):
        m = d["gestures"] == g
        if not m.any():
            continue
        tags = int(n_tags[m].sum())
        print(
            f"{f'G{g} ' + gp.io.GESTURE_NAMES[g]:<28} {int(m.sum()):>5} {tags:>5} "
            + _cells(res[m], tags, args.slack)
        )
    print("-" * len(head))
    tags = int(n_tags.sum())
    print(f"{'all':<28} {len(jobs):>5} {tags:>5} " + _cells(res, tags, args.slack))
    if args.worst:
        bad = (n_tags - res[:, 0]) + res[:, 1]
        print(f"\nworst {args.worst} recordings (tags, own, extra, segments):")
        for i in np.argsort(-bad, kind="stable")[: args.worst]:
            print(
                f"  {d['names'][i]:<16} {n_tags[i]:>3} {res[i, 0]:>3} {res[i, 1]:>3} {res[i, 2]:>3}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
