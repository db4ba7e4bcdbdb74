"""The recognition experiment over every fold: `evaluate` runs (or reads back) each
fold (`_fold._evaluate_fold`) and pools the answers into the results dict (schema v1):
accuracy per repetition and per sequence (`_sequence_vote`), confusion matrices, the
open set, the streams and the seconds.
"""

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .._errors import InputError
from .._files import Checkpoints
from .._progress import Progress
from ._data import LabelledData, _sequences
from ._dtw import dtw_distances
from ._fold import _evaluate_fold
from ._model import angle_periods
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


@dataclass
class _Pooled:
    """The folds' answers pooled over the repetitions they test (`M` of them, `C`
    classes, `k_max` rows per variant), filled fold by fold (`_add_fold`)."""

    pred: dict[str, np.ndarray]  # variant -> (k_max, M) answers
    accepted: dict[str, np.ndarray]  # variant -> (k_max, M) bool
    scores: dict[str, np.ndarray]  # variant -> (k_max, M, C) distances
    times_at: dict[str, list]  # variant -> per fold, class -> times at table_k
    chosen: dict[str, list]  # selected-NN: per fold
    near_ends: dict[str, np.ndarray]  # primitives with t < 0.1 or t > 0.9
    base_pred: dict[str, np.ndarray] = field(default_factory=dict)  # baseline -> (M,)
    base_acc: dict[str, np.ndarray] = field(default_factory=dict)
    base_scores: dict[str, np.ndarray] = field(default_factory=dict)  # baseline -> (M, C)
    seconds: dict[str, float] = field(default_factory=dict)
    open_set: dict = field(default_factory=lambda: {"rejected": 0, "of": 0, "per_class": {}})
    # d_best / (99 % quantile)
    ratios: dict[str, list] = field(default_factory=lambda: {"known": [], "unknown": []})
    stream_counts: list[dict] = field(default_factory=list)
    fold_info: list[dict] = field(default_factory=list)


def _pooled(data: LabelledData, rcfg: RecognitionConfig, names: list[str], use_dtw: bool):
    """An empty `_Pooled` for the variants `names` and the baselines `rcfg` runs."""
    kmax, m, c = rcfg.k_max, len(data.labels), len(data.classes)
    pool = _Pooled(
        pred={n: np.full((kmax, m), "", dtype=object) for n in names},
        accepted={n: np.zeros((kmax, m), bool) for n in names},
        scores={n: np.full((kmax, m, c), np.inf) for n in names},
        times_at={n: [] for n in names},
        chosen={n: [] for n in names},
        near_ends={n: np.zeros(kmax) for n in names},
        seconds={n: 0.0 for n in names},
    )
    baselines = [*(_TRAJECTORIES if rcfg.trajectory else ()), *(("dtw",) if use_dtw else ())]
    for b in baselines:
        pool.seconds[b] = 0.0
        pool.base_pred[b] = np.full(m, "", dtype=object)
        pool.base_acc[b] = np.ones(m, bool) if b == "dtw" else np.zeros(m, bool)
        pool.base_scores[b] = np.full((m, c), np.inf)
    return pool


def _add_variants(pool: _Pooled, names: list[str], r: dict, name: str, test: np.ndarray):
    for i, vname in enumerate(names):
        pool.pred[vname][:, test] = r[f"pred_{i}"]
        pool.accepted[vname][:, test] = r[f"accepted_{i}"]
        pool.scores[vname][:, test] = r[f"scores_{i}"]
        pool.near_ends[vname] += r[f"near_ends_{i}"]
        pool.times_at[vname].append(
            {
                str(c): row.tolist()
                for c, row in zip(r[f"times_classes_{i}"], r[f"times_{i}"], strict=True)
            }
        )
        pool.seconds[vname] += float(r[f"seconds_{i}"])
        if f"selected_{i}" in r:
            n_sel, s_sel = (float(v) for v in r[f"selected_{i}"])
            pool.chosen[vname].append({"test": name, "neighbours": int(n_sel), "shrinkage": s_sel})


def _add_baselines(pool: _Pooled, r: dict, test: np.ndarray, dtw_from_fold: bool):
    """The trajectory and DTW answers; `dtw_from_fold`: the DTW seconds are the fold's
    (no fold needed the matrix, this is the first)."""
    for j, b in enumerate(_TRAJECTORIES):
        if b in pool.base_pred:
            pool.base_pred[b][test], pool.base_acc[b][test] = (
                r[f"traj_pred_{j}"],
                r[f"traj_acc_{j}"],
            )
            pool.base_scores[b][test] = r[f"traj_scores_{j}"]
            pool.seconds[b] += float(r[f"traj_seconds_{j}"])
    if "dtw" in pool.base_pred:
        pool.base_pred["dtw"][test] = r["dtw_pred"]
        pool.base_scores["dtw"][test] = r["dtw_scores"]
        if dtw_from_fold:
            pool.seconds["dtw"] = float(r["dtw_seconds"])


def _add_checks(pool: _Pooled, r: dict):
    """The open set's counts and ratios and the streams' counts, where the fold ran them."""
    if "open_of" in r:
        pool.ratios["known"] += r["ratios_known"].tolist()
        pool.ratios["unknown"] += r["ratios_unknown"].tolist()
        pool.open_set["rejected"] += int(r["open_rejected"])
        pool.open_set["of"] += int(r["open_of"])
        for c, (a, b) in zip(r["open_classes"].tolist(), r["open_counts"].tolist(), strict=True):
            pc = pool.open_set["per_class"].setdefault(c, [0, 0])
            pc[0] += a
            pc[1] += b
        pool.seconds["open_set"] = pool.seconds.get("open_set", 0.0) + float(r["open_seconds"])
    if "stream_counts" in r:
        pool.stream_counts += json.loads(str(r["stream_counts"]))
        pool.seconds["stream"] = pool.seconds.get("stream", 0.0) + float(r["stream_seconds"])


def _fold_info(data: LabelledData, name: str, test: np.ndarray) -> dict:
    return {
        "test": name,
        "n_train": int((~test).sum()),
        "n_test": int(test.sum()),
        "test_subjects": sorted(set(data.subjects[test].tolist()), key=_person_order),
    }


def _check_inputs(data, rcfg, checkpoints) -> None:
    if not isinstance(data, LabelledData):
        raise InputError(
            f"data: expected a LabelledData (from load_labelled), got {type(data).__name__}"
        )
    _check_rcfg(rcfg)
    if checkpoints is not None and not isinstance(checkpoints, Checkpoints):
        raise InputError(
            f"checkpoints: expected a Checkpoints store or None, got {type(checkpoints).__name__}"
        )


def _dtw_matrix(
    data: LabelledData, rcfg: RecognitionConfig, folds: list, checkpoints, log
) -> tuple[np.ndarray, float]:
    """The `(M, M)` DTW distances between all repetitions and their seconds: from the
    store where it holds them with their key, else computed (and kept)."""
    m = len(data.labels)
    groups = _dtw_groups(folds, m)
    dkey, kept = "", None
    if checkpoints is not None:
        dkey = _dtw_key(data, rcfg, groups)
        kept = checkpoints.load("recognition dtw", dkey)
    if kept is not None and kept.get("dist") is not None and kept["dist"].shape == (m, m):
        log(f"  DTW, {m} x {m} distances: up to date")
        return kept["dist"], float(kept["seconds"])
    t0 = time.perf_counter()
    dist = dtw_distances(
        _dtw_raw(data, rcfg),
        band=_dtw_band(rcfg),
        periods=angle_periods(data.x.shape[-1]),
        groups=groups,
    )
    seconds = time.perf_counter() - t0
    if checkpoints is not None:
        _keep(
            checkpoints,
            "recognition dtw",
            dkey,
            {"dist": dist, "seconds": np.asarray(seconds)},
            log,
        )
    log(f"  DTW, {m} x {m} distances: {seconds:.1f} s")
    return dist, seconds


class _SequenceTable(NamedTuple):
    """The sequences (`_sequences`) of the repetitions `seq` `(M,)`: their `names` in
    order of first appearance, their true labels `truth`, `mask` those whose every
    repetition was tested, and per fold with test repetitions the sequences it tests."""

    seq: np.ndarray
    names: list[str]
    truth: np.ndarray
    mask: np.ndarray
    per_fold: list[np.ndarray]


def _sequence_table(data: LabelledData, folds: list, run: list) -> _SequenceTable:
    y = data.labels
    seq = _sequences(data)
    names = list(dict.fromkeys(seq.tolist()))
    first = {s: i for i, s in reversed(list(enumerate(seq.tolist())))}
    truth = np.asarray([y[first[s]] for s in names], dtype=object)
    ran = np.zeros(len(y), bool)
    for _, test in run:
        ran |= test
    mask = np.asarray([bool(ran[seq == s].all()) for s in names])
    per_fold = [
        np.asarray([bool(test[first[s]]) for s in names]) for _, test in folds if test.any()
    ]
    return _SequenceTable(seq, names, truth, mask, per_fold)


def _by_sequence(st: _SequenceTable, p: np.ndarray, sc: np.ndarray, classes: list) -> dict:
    """Accuracy, per fold, confusion and answers per sequence of the answers `p` `(M,)`
    with their distances `sc` `(M, C)` (the vote: `_sequence_vote`)."""
    _, answer = _sequence_vote(p, sc, list(classes), st.seq)
    hit = (answer == st.truth)[st.mask]
    return {
        "accuracy": float(np.mean(hit)) if hit.size else math.nan,
        "accuracy_per_fold": [
            float(np.mean((answer == st.truth)[f & st.mask]))
            for f in st.per_fold
            if (f & st.mask).any()
        ],
        "confusion": _confusion(st.truth[st.mask], answer[st.mask], classes),
        "answers": [str(a) if m else "" for a, m in zip(answer, st.mask, strict=True)],
    }


def _per_fold(p: np.ndarray, y: np.ndarray, folds: list) -> list[float]:
    return [float(np.mean(p[test] == y[test])) for _, test in folds if test.any()]


def _variant_result(
    pool: _Pooled,
    variant: tuple[str, str, int],
    vname: str,
    rcfg: RecognitionConfig,
    data: LabelledData,
    folds: list,
    st: _SequenceTable,
) -> dict:
    """A primitives variant's entry of the results."""
    method, dens, neighbours = variant
    y, classes, kmax, tk = data.labels, data.classes, rcfg.k_max, rcfg.table_k
    p = pool.pred[vname]
    per_seq = [_by_sequence(st, p[k], pool.scores[vname][k], classes) for k in range(kmax)]
    return {
        "kind": "primitives",
        "method": method,
        "density": dens,
        "neighbours": "selected" if neighbours == SELECTED else neighbours,
        **(
            {
                "selected": pool.chosen[vname],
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
        "accuracy_per_fold": [_per_fold(p[k], y, folds) for k in range(kmax)],
        # calibrated at table_k only (None elsewhere: no thresholds were fitted)
        "rejected": [
            float(np.mean(~pool.accepted[vname][k])) if k == tk - 1 else None for k in range(kmax)
        ],
        "accuracy_with_reject": [
            float(np.mean((p[k] == y) & pool.accepted[vname][k])) if k == tk - 1 else None
            for k in range(kmax)
        ],
        "confusion_table_k": _confusion(y, p[tk - 1], classes),
        "sequence_accuracy": [q["accuracy"] for q in per_seq],
        "sequence_accuracy_per_fold": [q["accuracy_per_fold"] for q in per_seq],
        "sequence_confusion_table_k": per_seq[tk - 1]["confusion"],
        "answers_table_k": [str(a) for a in p[tk - 1]],
        "sequence_answers_table_k": per_seq[tk - 1]["answers"],
        "errors_per_k": [_errors(y, p[k]) for k in range(kmax)],
        "primitive_times_table_k": pool.times_at[vname],
        "near_ends": pool.near_ends[vname].tolist(),
        "seconds": pool.seconds[vname],
    }


def _baseline_result(
    pool: _Pooled, b: str, data: LabelledData, folds: list, st: _SequenceTable
) -> dict:
    """A baseline's entry of the results."""
    y, p = data.labels, pool.base_pred[b]
    q = _by_sequence(st, p, pool.base_scores[b], data.classes)
    return {
        "kind": "baseline",
        "accuracy": float(np.mean(p == y)),
        "accuracy_per_fold": _per_fold(p, y, folds),
        "rejected": float(np.mean(~pool.base_acc[b])),
        "confusion": _confusion(y, p, data.classes),
        "sequence_accuracy": q["accuracy"],
        "sequence_accuracy_per_fold": q["accuracy_per_fold"],
        "sequence_confusion": q["confusion"],
        "answers": [str(a) for a in p],
        "sequence_answers": q["answers"],
        "seconds": pool.seconds[b],
    }


def _open_set_result(pool: _Pooled, rcfg: RecognitionConfig) -> dict:
    """The open set's pooled counts, rate and threshold sweep."""
    scales = [0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0]
    kn, un = np.asarray(pool.ratios["known"]), np.asarray(pool.ratios["unknown"])
    pool.open_set["threshold_sweep"] = [
        {
            "reject_scale": sc,
            "known_rejected": float(np.mean(kn > sc)),
            "unknown_rejected": float(np.mean(un > sc)),
        }
        for sc in scales
    ]
    return {
        **pool.open_set,
        "rate": pool.open_set["rejected"] / pool.open_set["of"],
        "variant": f"{rcfg.stream_method}/{rcfg.stream_density}",
        "k": rcfg.table_k,
    }


def _stream_result(pool: _Pooled, rcfg: RecognitionConfig) -> dict:
    counts = pool.stream_counts
    total = {k: sum(c[k] for c in counts) for k in counts[0] if k != "stream"}
    return {
        "variant": f"{rcfg.stream_method}/{rcfg.stream_density}",
        "k": rcfg.table_k,
        "total": total,
        "per_stream": counts,
    }


def _results(
    pool: _Pooled,
    data: LabelledData,
    rcfg: RecognitionConfig,
    protocol: str,
    folds: list,
    run: list,
) -> dict:
    """The results dict (schema v1) from the pooled answers."""
    y, classes = data.labels, data.classes
    variants, names = _variants(rcfg)
    # per sequence: a file's repetitions of one gesture, by majority vote (_sequence_vote)
    st = _sequence_table(data, folds, run)
    out_variants = {
        vname: _variant_result(pool, v, vname, rcfg, data, folds, st)
        for v, vname in zip(variants, names, strict=True)
    }
    for b in pool.base_pred:
        out_variants[b] = _baseline_result(pool, b, data, folds, st)
    result = {
        "schema": SCHEMA,
        "protocol": protocol,
        "folds": pool.fold_info,
        "classes": classes,
        "counts": {c: int(np.sum(y == c)) for c in classes},
        "subjects": sorted(set(data.subjects.tolist())),
        "N": int(data.x.shape[1]),
        "k": list(range(1, rcfg.k_max + 1)),
        "variants": out_variants,
        "repetitions": {
            "source": [str(v) for v in data.sources],
            "label": [str(v) for v in y],
            "subject": data.subjects.tolist(),
            "sequence": st.seq.tolist(),
        },
        "sequences": {
            "names": st.names,
            "label": [str(v) for v in st.truth],
            "count": int(st.mask.sum()),
            "per_class": {c: int(np.sum(st.truth[st.mask] == c)) for c in classes},
            "rule": "a recording file's repetitions of one gesture; the majority vote of "
            "their answers, a tie broken by the smallest summed distance, then by "
            "the class order",
        },
        "settings": {
            k: (None if isinstance(v, float) and math.isnan(v) else v)
            for k, v in dataclasses.asdict(rcfg).items()
        },
    }
    if pool.open_set["of"]:
        result["open_set"] = _open_set_result(pool, rcfg)
    if pool.stream_counts:
        result["stream"] = _stream_result(pool, rcfg)
    result["seconds"] = pool.seconds
    return result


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
    _check_inputs(data, rcfg, checkpoints)
    protocol, folds, fold_people = _folds(data, rcfg)
    people_of = {name: g for (name, _), g in zip(folds, fold_people, strict=True)}
    names = _variants(rcfg)[1]
    use_dtw = rcfg.dtw and data.raw is not None
    pool = _pooled(data, rcfg, names, use_dtw)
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
        dist, pool.seconds["dtw"] = _dtw_matrix(data, rcfg, folds, checkpoints, log)
    for name, test in run:
        pool.fold_info.append(_fold_info(data, name, test))
        r = stored.get(name)
        if r is not None:
            progress.done += 1  # counted before its line: a Ctrl-C after the line counts it
            log(f"  fold {name}: up to date ({r['log']})")
        else:
            r = _evaluate_fold(
                data, rcfg, name, test, len(folds), dist, spacing, boundary, people_of[name]
            )
            if use_dtw:
                r["dtw_seconds"] = np.asarray(pool.seconds["dtw"])
            if checkpoints is not None:
                _keep(checkpoints, _fold_unit(name), keys[name], r, log)
            progress.done += 1
            log(f"  fold {name}: {r['log']}")
        _add_variants(pool, names, r, name, test)
        _add_baselines(pool, r, test, dtw_from_fold=dist is None and name == run[0][0])
        _add_checks(pool, r)
    return _results(pool, data, rcfg, protocol, folds, run)
