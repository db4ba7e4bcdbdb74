"""One fold of the recognition experiment: every variant and baseline fitted on the
training repetitions and asked about the test repetitions (`_evaluate_fold`), as plain
arrays a `Checkpoints` store can keep.

The steps: the placements and their models at every k (`_variant_outputs`), the
trajectory baselines (`_trajectory_outputs`), DTW from the distance matrix
(`_dtw_outputs`), the open set (`_open_set_outputs`: each class left out of training in
turn), the held-out people's streams (`_stream_outputs`) and the fold's progress line
(`_fold_log`).
"""

import json
import time
import typing
from typing import NamedTuple

import numpy as np

from .._stats import DensityKind
from ._data import LabelledData, Stream
from ._dtw import nearest_neighbour_scores
from ._model import angle_periods, fit, fit_trajectory, recognition_from_scores
from ._protocol import _TRAJECTORIES, SELECTED, _fit_kwargs, _method, _variants
from ._rconfig import RecognitionConfig
from ._selection import select_neighbours
from ._stream import StreamRecogniser, recognise_stream


def _strings(rows) -> np.ndarray:
    """Strings (nested lists of arrays of them) as one fixed-width unicode array."""
    return np.asarray(rows, dtype=str)


def _aligned(scores: np.ndarray, have, classes: list) -> np.ndarray:
    """`(M, C)` scores with columns `have` placed in the columns of `classes`, inf for a
    class the fold's models lack."""
    out = np.full((np.shape(scores)[0], len(classes)), np.inf)
    pos = {c: i for i, c in enumerate(classes)}
    out[:, [pos[str(c)] for c in have]] = np.asarray(scores, float)
    return out


def _match_events(events, stream: Stream) -> dict:
    """Events against the truth: intervals (max overlap) or action-point tags."""
    if stream.truth:
        truth = [(lab, s, e) for lab, s, e in stream.truth]
    else:
        truth = [(lab, f, f + 1) for lab, f in stream.tags]
    hit = np.zeros(len(truth), bool)
    out = {
        "truth": len(truth),
        "events": len(events),
        "correct": 0,
        "wrong": 0,
        "none": 0,
        "spurious": 0,
        "spurious_none": 0,
        "duplicates": 0,
    }
    for ev in events:
        a, b = ev.frames
        inter = [max(0, min(b, e) - max(a, s)) for _, s, e in truth]
        j = int(np.argmax(inter)) if truth else -1
        if j < 0 or inter[j] == 0:
            out["spurious"] += 1
            out["spurious_none"] += not ev.accepted
            continue
        if hit[j]:
            out["duplicates"] += 1
            continue
        hit[j] = True
        if ev.label == truth[j][0]:
            out["correct"] += 1
        elif not ev.accepted:
            out["none"] += 1
        else:
            out["wrong"] += 1
    out["missed"] = int((~hit).sum())
    return out


class _Split(NamedTuple):
    """A fold's repetitions: the training ones (`x` `(M_train, N, D)` degrees, their
    labels `y` and subjects `groups` `(M_train,)`), the test ones (`test_x`
    `(M_test, N, D)`) and the classes with training repetitions (`present`, in the
    order of `LabelledData.classes`)."""

    x: np.ndarray
    y: np.ndarray
    groups: np.ndarray
    test_x: np.ndarray
    present: list


def _split(data: LabelledData, test: np.ndarray) -> _Split:
    train = ~test
    ytr = data.labels[train]
    return _Split(
        data.x[train],
        ytr,
        data.subjects[train],
        data.x[test],
        [c for c in data.classes if c in set(ytr)],
    )


def _place(
    rcfg: RecognitionConfig, split: _Split, method: str, density: str, kw: dict
) -> tuple[float, dict]:
    """One placement with K = `k_max` and its model at every k (`PrimitiveModel.at_k`),
    and the seconds of the placement."""
    t0 = time.perf_counter()
    model = fit(
        split.x,
        split.y,
        n_primitives=rcfg.k_max,
        method=_method(rcfg, method),
        density=typing.cast(DensityKind, density),  # a choice of RecognitionConfig
        groups=split.groups,
        n_starts=rcfg.n_starts,
        calibrate=False,
        **kw,
    )
    seconds = time.perf_counter() - t0
    # the reject thresholds (most of the cost) only where the report shows them
    return seconds, {
        k: model.at_k(k, calibrate=k == rcfg.table_k) for k in range(1, rcfg.k_max + 1)
    }


def _at_every_k(
    rcfg: RecognitionConfig,
    at_k: dict,
    neighbours: int,
    split: _Split,
    classes: list,
    n_folds: int,
    i: int,
) -> dict[str, np.ndarray]:
    """Variant `i`'s answers at every k: its models `at_k` scored as `neighbours` says
    (0: the Gaussian model, n: the n nearest, `SELECTED`: as `select_neighbours`
    chooses on the fold's training subjects, at `table_k`)."""
    kmax, out = rcfg.k_max, {}
    count, shrink = neighbours, None
    if neighbours == SELECTED:  # chosen on this fold's training subjects, at table_k
        _, sel = select_neighbours(
            at_k[rcfg.table_k],
            rcfg.select_neighbours,
            rcfg.select_shrinkage,
            rcfg.select_folds,
            metric=rcfg.metric,
            calibrate=False,
        )
        count, shrink = sel.neighbours, sel.shrinkage
        out[f"selected_{i}"] = np.asarray([count, shrink], float)
    pred, acc, near, scores = [], [], np.zeros(kmax), []
    for k in range(1, kmax + 1):
        mk = at_k[k]
        if count:
            mk = mk.with_neighbours(
                count, calibrate=k == rcfg.table_k, metric=rcfg.metric, shrinkage=shrink
            )
        t_k = np.asarray(mk.times)[np.asarray(mk.mask)]
        near[k - 1] += np.mean((t_k < 0.1) | (t_k > 0.9)) / n_folds
        rec = mk.classify(split.test_x)
        pred.append(rec.best)
        acc.append(rec.accepted)
        scores.append(_aligned(rec.scores, mk.classes, classes))
        if k == rcfg.table_k:
            out[f"times_{i}"] = np.asarray(mk.times)
            out[f"times_classes_{i}"] = _strings(list(mk.classes))
    m = len(split.test_x)
    out[f"pred_{i}"] = _strings(pred).reshape(kmax, m)
    out[f"accepted_{i}"] = np.asarray(acc, dtype=bool).reshape(kmax, m)
    out[f"scores_{i}"] = np.asarray(scores, float).reshape(kmax, m, len(classes))
    out[f"near_ends_{i}"] = near
    return out


def _variant_outputs(
    rcfg: RecognitionConfig, split: _Split, classes: list, n_folds: int, kw: dict
) -> dict[str, np.ndarray]:
    """Every variant's answers (`_at_every_k`) and seconds; one placement, and its model
    at each k, serve every entry of `neighbours`."""
    out: dict[str, np.ndarray] = {}
    placed: dict[tuple[str, str], tuple[float, dict]] = {}
    for i, (method, dens, neighbours) in enumerate(_variants(rcfg)[0]):
        t0 = time.perf_counter()
        if (method, dens) not in placed:
            placed[method, dens] = _place(rcfg, split, method, dens, kw)
            t0 = time.perf_counter()
        fit_seconds, at_k = placed[method, dens]
        out.update(_at_every_k(rcfg, at_k, neighbours, split, classes, n_folds, i))
        out[f"seconds_{i}"] = np.asarray(time.perf_counter() - t0 + fit_seconds)
    return out


def _trajectory_outputs(
    rcfg: RecognitionConfig, split: _Split, classes: list, kw: dict
) -> dict[str, np.ndarray]:
    """The full-trajectory baselines (`_TRAJECTORIES`: without a time tolerance, and
    with `tolerance`)."""
    out = {}
    for j, tol in enumerate((0.0, rcfg.tolerance)):
        t0 = time.perf_counter()
        tm = fit_trajectory(split.x, split.y, groups=split.groups, **{**kw, "tolerance": tol})
        rec = tm.classify(split.test_x)
        out[f"traj_pred_{j}"] = _strings(rec.best)
        out[f"traj_acc_{j}"] = np.asarray(rec.accepted, dtype=bool)
        out[f"traj_scores_{j}"] = _aligned(rec.scores, tm.classes, classes)
        out[f"traj_seconds_{j}"] = np.asarray(time.perf_counter() - t0)
    return out


def _dtw_outputs(
    dist: np.ndarray, test: np.ndarray, split: _Split, classes: list
) -> dict[str, np.ndarray]:
    """The 1-NN DTW answers from the `(M, M)` distances between all repetitions."""
    sc = nearest_neighbour_scores(dist[np.ix_(test, ~test)], split.y, split.present)
    return {
        "dtw_pred": _strings(recognition_from_scores(sc, split.present).best),
        "dtw_scores": _aligned(sc, split.present, classes),
    }


def _table_k_model(
    rcfg: RecognitionConfig, x: np.ndarray, y: np.ndarray, groups: np.ndarray, kw: dict
):
    """The model of the open-set and streaming checks: `stream_method` /
    `stream_density` at `table_k`, calibrated."""
    return fit(
        x,
        y,
        n_primitives=rcfg.table_k,
        method=rcfg.stream_method,
        density=typing.cast(DensityKind, rcfg.stream_density),
        groups=groups,
        n_starts=rcfg.n_starts,
        **kw,
    )


def _threshold_ratios(model, rec, reject_scale: float) -> list[float]:
    """Each answer's distance to its nearest class over that class's held-out quantile
    (the threshold without `reject_scale`): rejected where the ratio exceeds the scale."""
    base = np.asarray(model.threshold) / reject_scale
    best = np.array([model.classes.index(b) for b in rec.best])
    return (rec.scores[np.arange(len(best)), best] / base[best]).tolist()


def _open_set_outputs(
    rcfg: RecognitionConfig, data: LabelledData, test: np.ndarray, split: _Split, sm, kw: dict
) -> dict[str, np.ndarray]:
    """The open set: the test repetitions' ratios under `sm` (known classes), then each
    class left out of training in turn and its test repetitions' rejections and ratios."""
    t0 = time.perf_counter()
    ratios_known = _threshold_ratios(sm, sm.classify(split.test_x), rcfg.reject_scale)
    ratios_unknown, rejected, of, per_class = [], 0, 0, {}
    for c in split.present:
        keep = split.y != c
        om = _table_k_model(rcfg, split.x[keep], split.y[keep], split.groups[keep], kw)
        unknown = test & (data.labels == c)
        if unknown.any():
            rec = om.classify(data.x[unknown])
            rej = ~rec.accepted
            ratios_unknown += _threshold_ratios(om, rec, rcfg.reject_scale)
            rejected += int(rej.sum())
            of += int(rej.size)
            per_class[c] = [int(rej.sum()), int(rej.size)]
    return {
        "open_rejected": np.asarray(rejected),
        "open_of": np.asarray(of),
        "open_classes": _strings(list(per_class)),
        "open_counts": np.asarray(list(per_class.values()), dtype=np.int64).reshape(-1, 2),
        "ratios_known": np.asarray(ratios_known, dtype=float),
        "ratios_unknown": np.asarray(ratios_unknown, dtype=float),
        "open_seconds": np.asarray(time.perf_counter() - t0),
    }


def _stream_outputs(
    rcfg: RecognitionConfig, data: LabelledData, people: list, sm, spacing: str, boundary: str
) -> dict[str, np.ndarray]:
    """The held-out `people`'s whole recordings through a `StreamRecogniser` of `sm`, the
    events matched to their truth (`_match_events`)."""
    t0 = time.perf_counter()
    stream_counts = []
    for st in data.streams:
        if st.subject not in people:
            continue
        rec = StreamRecogniser(sm, hop_s=rcfg.stream_hop_s, spacing=spacing, boundary=boundary)
        counts = _match_events(recognise_stream(rec, st.times, st.angles), st)
        counts["stream"] = st.name
        stream_counts.append(counts)
    return {
        "stream_counts": np.asarray(json.dumps(stream_counts)),
        "stream_seconds": np.asarray(time.perf_counter() - t0),
    }


def _fold_log(out: dict, names: list[str], y_test: np.ndarray, table_k: int) -> np.ndarray:
    """The fold's progress line: each variant's accuracy at `table_k`, each baseline's."""
    return np.asarray(
        ", ".join(
            [
                f"{n} {np.mean(out[f'pred_{i}'][table_k - 1] == y_test):.2f}"
                for i, n in enumerate(names)
            ]
            + [
                f"{b} {np.mean(out[f'traj_pred_{j}'] == y_test):.2f}"
                for j, b in enumerate(_TRAJECTORIES)
                if f"traj_pred_{j}" in out
            ]
            + ([f"dtw {np.mean(out['dtw_pred'] == y_test):.2f}"] if "dtw_pred" in out else [])
        )
    )


def _evaluate_fold(
    data: LabelledData,
    rcfg: RecognitionConfig,
    name: str,
    test: np.ndarray,
    n_folds: int,
    dist: np.ndarray | None,
    spacing: str,
    boundary: str,
    people=None,
) -> dict[str, np.ndarray]:
    """One fold: every variant and baseline fitted on the repetitions outside `test`, and
    asked about those in it. Returns plain arrays (no objects, so the fold can be kept in
    a `Checkpoints` store); `evaluate` merges the folds. Per variant `i` (`_variants`
    order): ``pred_i``, ``accepted_i`` `(k_max, n_test)`, ``scores_i`` `(k_max, n_test, C)`
    (the distance to each of `data.classes`, inf for a class not in training),
    ``near_ends_i`` `(k_max,)` this fold's share, ``times_i`` `(C, K)` and
    ``times_classes_i`` `(C,)` at `table_k`, ``seconds_i``, ``selected_i`` `(2,)` the chosen
    count and shrinkage of a ``selected-NN`` variant; per trajectory baseline `j`:
    ``traj_pred_j``, ``traj_acc_j``, ``traj_scores_j``, ``traj_seconds_j``; ``dtw_pred``
    and ``dtw_scores`` where `dist` is given; the open set's ``open_*`` and ``ratios_*``
    where it ran; ``stream_counts`` (JSON) and ``stream_seconds`` where the held-out
    `people`'s (default ``[name]``) streams were run; ``log``, the fold's progress
    line."""
    people = [name] if people is None else list(people)
    kw = {**_fit_kwargs(rcfg), "periods": angle_periods(data.x.shape[-1])}
    split = _split(data, test)
    classes = list(data.classes)
    out = _variant_outputs(rcfg, split, classes, n_folds, kw)
    if rcfg.trajectory:
        out.update(_trajectory_outputs(rcfg, split, classes, kw))
    if dist is not None:
        out.update(_dtw_outputs(dist, test, split, classes))
    open_set = rcfg.open_set and len(split.present) >= 3
    streams = rcfg.stream and bool(data.streams)
    sm = _table_k_model(rcfg, split.x, split.y, split.groups, kw) if open_set or streams else None
    if open_set:
        out.update(_open_set_outputs(rcfg, data, test, split, sm, kw))
    if streams:
        out.update(_stream_outputs(rcfg, data, people, sm, spacing, boundary))
    out["log"] = _fold_log(out, _variants(rcfg)[1], data.labels[test], rcfg.table_k)
    return out
