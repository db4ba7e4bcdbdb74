"""The recognition experiment over every fold: `evaluate` runs (or reads back) each
fold (`_fold._evaluate_fold`) and pools the answers into the results dict (schema v1):
accuracy per repetition and per sequence (`_sequence_vote`), confusion matrices, the
open set, the streams and the seconds.
"""

import dataclasses
import json
import math
import time

import numpy as np

from .._errors import InputError
from .._files import Checkpoints
from .._progress import Progress
from ._data import LabelledData, _sequences
from ._dtw import dtw_distances
from ._fold import _evaluate_fold
from ._model import limb_periods
from ._protocol import (
    _TRAJECTORIES,
    SCHEMA,
    SELECTED,
    _dtw_band,
    _dtw_groups,
    _dtw_key,
    _dtw_raw,
    _fold_key,
    _folds,
    _person_order,
    _variants,
)
from ._rconfig import RecognitionConfig, _check_rcfg


def _sequence_vote(
    pred: np.ndarray, scores: np.ndarray, classes: list, seq: np.ndarray
) -> tuple[list[str], np.ndarray]:
    """The answer per sequence: the majority vote of its repetitions' answers `pred`
    `(M,)`; a tie broken by the smallest distance summed over the sequence's
    repetitions (`scores` `(M, C)`, columns `classes`), then by the class order.
    Returns the sequences in order of first appearance and their answers."""
    names = list(dict.fromkeys(seq.tolist()))
    pos = {c: i for i, c in enumerate(classes)}
    votes = np.zeros((len(names), len(classes)), np.int64)
    dist = np.zeros((len(names), len(classes)))
    index = {n: i for i, n in enumerate(names)}
    rows = np.array([index[s] for s in seq.tolist()], np.int64)
    cols = np.array([pos.get(p, -1) for p in pred.tolist()], np.int64)
    ok = cols >= 0
    np.add.at(votes, (rows[ok], cols[ok]), 1)
    np.add.at(dist, rows, np.asarray(scores, float))
    top = votes == votes.max(axis=1, keepdims=True)
    best = np.where(top, dist, np.inf).min(axis=1, keepdims=True)
    answer = np.argmax(top & (dist == best), axis=1)  # the first of the nearest tied
    return names, np.asarray(classes, dtype=object)[answer]


def _confusion(truth: np.ndarray, pred: np.ndarray, classes: list) -> list:
    pos = {c: i for i, c in enumerate(classes)}
    m = np.zeros((len(classes), len(classes)), int)
    for t, p in zip(truth, pred, strict=True):
        if p in pos:
            m[pos[t], pos[p]] += 1
    return m.tolist()


def _errors(truth: np.ndarray, pred: np.ndarray) -> dict:
    """Misclassifications as ``{"truth -> answer": count}``, most frequent first."""
    pairs: dict[str, int] = {}
    for t, p in zip(truth, pred, strict=True):
        if t != p:
            key = f"{t} -> {p}"
            pairs[key] = pairs.get(key, 0) + 1
    return dict(sorted(pairs.items(), key=lambda kv: -kv[1]))


def _keep(checkpoints: Checkpoints, unit: str, key: str, arrays: dict, log) -> None:
    """Save a unit; a store that cannot be written costs the resume, not the run."""
    try:
        checkpoints.save(unit, key, arrays)
    except OSError as err:
        log(f"  {unit}: not kept for a resume ({err})")


def _fold_unit(name: str) -> str:
    """A fold's name in the `Checkpoints` store."""
    return f"recognition fold {name}"


def evaluate(
    data: LabelledData,
    rcfg: RecognitionConfig,
    spacing: str = "time",
    boundary: str = "not-a-knot",
    log=print,
    checkpoints: Checkpoints | None = None,
    progress: Progress | None = None,
) -> dict:
    """Every variant and baseline over every fold; returns the results dict (schema v1).
    `spacing`, `boundary`: how `data.x` was resampled (for the streaming check).

    The folds are `rcfg.protocol`'s (module doc: leave one subject out, or the fixed
    folds of people of `person_folds`); accuracy is given per repetition and per
    sequence (the vote of a file's repetitions, `_sequence_vote`), each with its
    confusion matrix; ``repetitions`` and ``sequences`` name what the answers
    (``answers_table_k``, ``sequence_answers_table_k``; ``answers`` and
    ``sequence_answers`` for the baselines) are aligned to.

    Each fold is `_evaluate_fold`; the folds are merged in order. `checkpoints`, if
    given, keeps each fold's outputs as soon as it is computed (before its progress
    line), keyed by everything the fold reads (`_fold_key`: its training and test data,
    raw segments and streams, the settings, the resampling, the package version); a fold
    found there with its key is not computed again ("fold s3: up to date"), so a run
    killed after some folds, resumed, computes only the rest, and a fold whose data or
    settings changed is computed again, never served stale. The DTW distances (over all
    repetitions, before the folds) are a unit of their own, keyed by the raw segments
    and the band: read from the store, or computed and kept, only when some fold is to
    be computed. A fold from the store brings its stored seconds (the wall times it took
    when it was computed), and so does the DTW matrix; when no fold needed the matrix,
    the DTW seconds are those the first fold stored. The results are the same as
    without `checkpoints`. `progress`, if given, counts the folds finished (computed or
    from the store) of those to run, as it goes (for the line of an interrupted
    command)."""
    if not isinstance(data, LabelledData):
        raise InputError(
            f"data: expected a LabelledData (from load_labelled), got {type(data).__name__}"
        )
    _check_rcfg(rcfg)
    if checkpoints is not None and not isinstance(checkpoints, Checkpoints):
        raise InputError(
            f"checkpoints: expected a Checkpoints store or None, got {type(checkpoints).__name__}"
        )
    protocol, folds, fold_people = _folds(data, rcfg)
    people_of = {name: g for (name, _), g in zip(folds, fold_people, strict=True)}
    classes, kmax = data.classes, rcfg.k_max
    y = data.labels
    variants, names = _variants(rcfg)
    pred = {n: np.full((kmax, len(y)), "", dtype=object) for n in names}
    accepted = {n: np.zeros((kmax, len(y)), bool) for n in names}
    scores = {n: np.full((kmax, len(y), len(classes)), np.inf) for n in names}
    base_scores: dict[str, np.ndarray] = {}
    times_at = {n: [] for n in names}
    chosen: dict[str, list] = {n: [] for n in names}  # selected-NN: per fold
    near_ends = {n: np.zeros(kmax) for n in names}  # primitives with t < 0.1 or t > 0.9
    base_pred: dict[str, np.ndarray] = {}
    base_acc: dict[str, np.ndarray] = {}
    seconds: dict[str, float] = {n: 0.0 for n in names}
    if rcfg.trajectory:
        for b in _TRAJECTORIES:
            base_pred[b] = np.full(len(y), "", dtype=object)
            base_acc[b] = np.zeros(len(y), bool)
            base_scores[b] = np.full((len(y), len(classes)), np.inf)
            seconds[b] = 0.0
    use_dtw = rcfg.dtw and data.raw is not None
    if use_dtw:
        seconds["dtw"] = 0.0
        base_pred["dtw"] = np.full(len(y), "", dtype=object)
        base_acc["dtw"] = np.ones(len(y), bool)
        base_scores["dtw"] = np.full((len(y), len(classes)), np.inf)
    run = [(name, test) for name, test in folds if test.any() and (~test).any()]
    progress = progress or Progress("folds")
    progress.total = len(run)
    keys, stored = {}, {}
    if checkpoints is not None:
        for name, test in run:
            keys[name] = _fold_key(
                data, rcfg, name, test, len(folds), spacing, boundary, people_of[name]
            )
            stored[name] = checkpoints.load(_fold_unit(name), keys[name])
    dist = None
    if use_dtw and (checkpoints is None or any(stored[name] is None for name, _ in run)):
        kept = None
        groups = _dtw_groups(folds, len(y))
        if checkpoints is not None:
            dkey = _dtw_key(data, rcfg, groups)
            kept = checkpoints.load("recognition dtw", dkey)
        if (
            kept is not None
            and kept.get("dist") is not None
            and kept["dist"].shape == (len(y), len(y))
        ):
            dist, seconds["dtw"] = kept["dist"], float(kept["seconds"])
            log(f"  DTW, {len(y)} x {len(y)} distances: up to date")
        else:
            t0 = time.perf_counter()
            dist = dtw_distances(
                _dtw_raw(data, rcfg),
                band=_dtw_band(rcfg),
                periods=limb_periods(data.x.shape[-1]),
                groups=groups,
            )
            seconds["dtw"] = time.perf_counter() - t0
            if checkpoints is not None:
                _keep(
                    checkpoints,
                    "recognition dtw",
                    dkey,
                    {"dist": dist, "seconds": np.asarray(seconds["dtw"])},
                    log,
                )
            log(f"  DTW, {len(y)} x {len(y)} distances: {seconds['dtw']:.1f} s")
    open_set = {"rejected": 0, "of": 0, "per_class": {}}
    ratios: dict[str, list] = {"known": [], "unknown": []}  # d_best / (99 % quantile)
    stream_counts: list[dict] = []
    fold_info = []
    for name, test in run:
        train = ~test
        fold_info.append(
            {
                "test": name,
                "n_train": int(train.sum()),
                "n_test": int(test.sum()),
                "test_subjects": sorted(set(data.subjects[test].tolist()), key=_person_order),
            }
        )
        r = stored.get(name)
        if r is not None:
            progress.done += 1  # counted before its line: a Ctrl-C after the line counts it
            log(f"  fold {name}: up to date ({r['log']})")
        else:
            r = _evaluate_fold(
                data, rcfg, name, test, len(folds), dist, spacing, boundary, people_of[name]
            )
            if use_dtw:
                r["dtw_seconds"] = np.asarray(seconds["dtw"])
            if checkpoints is not None:
                _keep(checkpoints, _fold_unit(name), keys[name], r, log)
            progress.done += 1
            log(f"  fold {name}: {r['log']}")
        for i, vname in enumerate(names):
            pred[vname][:, test] = r[f"pred_{i}"]
            accepted[vname][:, test] = r[f"accepted_{i}"]
            scores[vname][:, test] = r[f"scores_{i}"]
            near_ends[vname] += r[f"near_ends_{i}"]
            times_at[vname].append(
                {
                    str(c): row.tolist()
                    for c, row in zip(r[f"times_classes_{i}"], r[f"times_{i}"], strict=True)
                }
            )
            seconds[vname] += float(r[f"seconds_{i}"])
            if f"selected_{i}" in r:
                n_sel, s_sel = (float(v) for v in r[f"selected_{i}"])
                chosen[vname].append({"test": name, "neighbours": int(n_sel), "shrinkage": s_sel})
        for j, b in enumerate(_TRAJECTORIES):
            if b in base_pred:
                base_pred[b][test], base_acc[b][test] = r[f"traj_pred_{j}"], r[f"traj_acc_{j}"]
                base_scores[b][test] = r[f"traj_scores_{j}"]
                seconds[b] += float(r[f"traj_seconds_{j}"])
        if use_dtw:
            base_pred["dtw"][test] = r["dtw_pred"]
            base_scores["dtw"][test] = r["dtw_scores"]
            if dist is None and name == run[0][0]:
                seconds["dtw"] = float(r["dtw_seconds"])
        if "open_of" in r:
            ratios["known"] += r["ratios_known"].tolist()
            ratios["unknown"] += r["ratios_unknown"].tolist()
            open_set["rejected"] += int(r["open_rejected"])
            open_set["of"] += int(r["open_of"])
            for c, (a, b) in zip(
                r["open_classes"].tolist(), r["open_counts"].tolist(), strict=True
            ):
                pc = open_set["per_class"].setdefault(c, [0, 0])
                pc[0] += a
                pc[1] += b
            seconds["open_set"] = seconds.get("open_set", 0.0) + float(r["open_seconds"])
        if "stream_counts" in r:
            stream_counts += json.loads(str(r["stream_counts"]))
            seconds["stream"] = seconds.get("stream", 0.0) + float(r["stream_seconds"])

    def per_fold(p):
        return [float(np.mean(p[test] == y[test])) for _, test in folds if test.any()]

    # per sequence: a file's repetitions of one gesture, by majority vote (_sequence_vote)
    seq = _sequences(data)
    seq_names = list(dict.fromkeys(seq.tolist()))
    first = {s: i for i, s in reversed(list(enumerate(seq.tolist())))}
    seq_truth = np.asarray([y[first[s]] for s in seq_names], dtype=object)
    seq_ran = np.zeros(len(y), bool)
    for _, test in run:
        seq_ran |= test
    seq_mask = np.asarray([bool(seq_ran[seq == s].all()) for s in seq_names])
    seq_fold = [
        np.asarray([bool(test[first[s]]) for s in seq_names]) for _, test in folds if test.any()
    ]

    def by_sequence(p, sc) -> dict:
        _, answer = _sequence_vote(p, sc, list(classes), seq)
        hit = (answer == seq_truth)[seq_mask]
        return {
            "accuracy": float(np.mean(hit)) if hit.size else math.nan,
            "accuracy_per_fold": [
                float(np.mean((answer == seq_truth)[f & seq_mask]))
                for f in seq_fold
                if (f & seq_mask).any()
            ],
            "confusion": _confusion(seq_truth[seq_mask], answer[seq_mask], classes),
            "answers": [str(a) if m else "" for a, m in zip(answer, seq_mask, strict=True)],
        }

    out_variants = {}
    for (method, dens, neighbours), vname in zip(variants, names, strict=True):
        p = pred[vname]
        per_seq = [by_sequence(p[k], scores[vname][k]) for k in range(kmax)]
        out_variants[vname] = {
            "kind": "primitives",
            "method": method,
            "density": dens,
            "neighbours": "selected" if neighbours == SELECTED else neighbours,
            **(
                {
                    "selected": chosen[vname],
                    "select_neighbours": list(rcfg.select_neighbours),
                    "select_shrinkage": list(rcfg.select_shrinkage),
                }
                if neighbours == SELECTED
                else {}
            ),
            **(
                {"start": rcfg.learn_start, "max_steps": rcfg.learn_max_steps}
                if method == "learned"
                else {}
            ),
            "accuracy": [float(np.mean(p[k] == y)) for k in range(kmax)],
            "accuracy_per_fold": [per_fold(p[k]) for k in range(kmax)],
            # calibrated at table_k only (None elsewhere: no thresholds were fitted)
            "rejected": [
                float(np.mean(~accepted[vname][k])) if k == rcfg.table_k - 1 else None
                for k in range(kmax)
            ],
            "accuracy_with_reject": [
                float(np.mean((p[k] == y) & accepted[vname][k])) if k == rcfg.table_k - 1 else None
                for k in range(kmax)
            ],
            "confusion_table_k": _confusion(y, p[rcfg.table_k - 1], classes),
            "sequence_accuracy": [q["accuracy"] for q in per_seq],
            "sequence_accuracy_per_fold": [q["accuracy_per_fold"] for q in per_seq],
            "sequence_confusion_table_k": per_seq[rcfg.table_k - 1]["confusion"],
            "answers_table_k": [str(a) for a in p[rcfg.table_k - 1]],
            "sequence_answers_table_k": per_seq[rcfg.table_k - 1]["answers"],
            "errors_per_k": [_errors(y, p[k]) for k in range(kmax)],
            "primitive_times_table_k": times_at[vname],
            "near_ends": near_ends[vname].tolist(),
            "seconds": seconds[vname],
        }
    for b, p in base_pred.items():
        q = by_sequence(p, base_scores[b])
        out_variants[b] = {
            "kind": "baseline",
            "accuracy": float(np.mean(p == y)),
            "accuracy_per_fold": per_fold(p),
            "rejected": float(np.mean(~base_acc[b])),
            "confusion": _confusion(y, p, classes),
            "sequence_accuracy": q["accuracy"],
            "sequence_accuracy_per_fold": q["accuracy_per_fold"],
            "sequence_confusion": q["confusion"],
            "answers": [str(a) for a in p],
            "sequence_answers": q["answers"],
            "seconds": seconds[b],
        }
    result = {
        "schema": SCHEMA,
        "protocol": protocol,
        "folds": fold_info,
        "classes": classes,
        "counts": {c: int(np.sum(y == c)) for c in classes},
        "subjects": sorted(set(data.subjects.tolist())),
        "N": int(data.x.shape[1]),
        "k": list(range(1, kmax + 1)),
        "variants": out_variants,
        "repetitions": {
            "source": [str(v) for v in data.sources],
            "label": [str(v) for v in y],
            "subject": data.subjects.tolist(),
            "sequence": seq.tolist(),
        },
        "sequences": {
            "names": seq_names,
            "label": [str(v) for v in seq_truth],
            "count": int(seq_mask.sum()),
            "per_class": {c: int(np.sum(seq_truth[seq_mask] == c)) for c in classes},
            "rule": "a recording file's repetitions of one gesture; the majority vote of "
            "their answers, a tie broken by the smallest summed distance, then by "
            "the class order",
        },
        "settings": {
            k: (None if isinstance(v, float) and math.isnan(v) else v)
            for k, v in dataclasses.asdict(rcfg).items()
        },
    }
    if open_set["of"]:
        scales = [0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0]
        kn, un = np.asarray(ratios["known"]), np.asarray(ratios["unknown"])
        open_set["threshold_sweep"] = [
            {
                "reject_scale": sc,
                "known_rejected": float(np.mean(kn > sc)),
                "unknown_rejected": float(np.mean(un > sc)),
            }
            for sc in scales
        ]
        result["open_set"] = {
            **open_set,
            "rate": open_set["rejected"] / open_set["of"],
            "variant": f"{rcfg.stream_method}/{rcfg.stream_density}",
            "k": rcfg.table_k,
        }
    if stream_counts:
        total = {k: sum(c[k] for c in stream_counts) for k in stream_counts[0] if k != "stream"}
        result["stream"] = {
            "variant": f"{rcfg.stream_method}/{rcfg.stream_density}",
            "k": rcfg.table_k,
            "total": total,
            "per_stream": stream_counts,
        }
    result["seconds"] = seconds
    return result
