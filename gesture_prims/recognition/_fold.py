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

import numpy as np

from ._data import LabelledData, Stream
from ._dtw import nearest_neighbour_scores
from ._model import fit, fit_trajectory, limb_periods, recognition_from_scores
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
    variants, names = _variants(rcfg)
    kmax, y, kw = rcfg.k_max, data.labels, _fit_kwargs(rcfg)
    people = [name] if people is None else list(people)
    kw["periods"] = limb_periods(data.x.shape[-1])
    classes = list(data.classes)
    train = ~test
    xtr, ytr, gtr, xte = data.x[train], y[train], data.subjects[train], data.x[test]
    present = [c for c in data.classes if c in set(ytr)]
    out: dict[str, np.ndarray] = {}
    # one placement, and its model at each k, serve every entry of `neighbours`
    placed: dict[tuple[str, str], tuple[float, dict]] = {}
    for i, (method, dens, neighbours) in enumerate(variants):
        t0 = time.perf_counter()
        if (method, dens) not in placed:
            model = fit(
                xtr,
                ytr,
                n_primitives=kmax,
                method=_method(rcfg, method),
                density=dens,
                groups=gtr,
                n_starts=rcfg.n_starts,
                calibrate=False,
                **kw,
            )
            # the reject thresholds (most of the cost) only where the report shows them
            placed[method, dens] = (
                time.perf_counter() - t0,
                {k: model.at_k(k, calibrate=k == rcfg.table_k) for k in range(1, kmax + 1)},
            )
            t0 = time.perf_counter()
        fit_seconds, at_k = placed[method, dens]
        pred, acc, near, scores = [], [], np.zeros(kmax), []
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
        for k in range(1, kmax + 1):
            mk = at_k[k]
            if count:
                mk = mk.with_neighbours(
                    count, calibrate=k == rcfg.table_k, metric=rcfg.metric, shrinkage=shrink
                )
            t_k = np.asarray(mk.times)[np.asarray(mk.mask)]
            near[k - 1] += np.mean((t_k < 0.1) | (t_k > 0.9)) / n_folds
            rec = mk.classify(xte)
            pred.append(rec.best)
            acc.append(rec.accepted)
            scores.append(_aligned(rec.scores, mk.classes, classes))
            if k == rcfg.table_k:
                out[f"times_{i}"] = np.asarray(mk.times)
                out[f"times_classes_{i}"] = _strings(list(mk.classes))
        out[f"seconds_{i}"] = np.asarray(time.perf_counter() - t0 + fit_seconds)
        out[f"pred_{i}"] = _strings(pred).reshape(kmax, len(xte))
        out[f"accepted_{i}"] = np.asarray(acc, dtype=bool).reshape(kmax, len(xte))
        out[f"scores_{i}"] = np.asarray(scores, float).reshape(kmax, len(xte), len(classes))
        out[f"near_ends_{i}"] = near
    if rcfg.trajectory:
        for j, tol in enumerate((0.0, rcfg.tolerance)):
            t0 = time.perf_counter()
            tm = fit_trajectory(xtr, ytr, groups=gtr, **{**kw, "tolerance": tol})
            rec = tm.classify(xte)
            out[f"traj_pred_{j}"] = _strings(rec.best)
            out[f"traj_acc_{j}"] = np.asarray(rec.accepted, dtype=bool)
            out[f"traj_scores_{j}"] = _aligned(rec.scores, tm.classes, classes)
            out[f"traj_seconds_{j}"] = np.asarray(time.perf_counter() - t0)
    if dist is not None:
        sc = nearest_neighbour_scores(dist[np.ix_(test, train)], ytr, present)
        out["dtw_pred"] = _strings(recognition_from_scores(sc, present).best)
        out["dtw_scores"] = _aligned(sc, present, classes)
    sm = None
    if (rcfg.open_set and len(present) >= 3) or (rcfg.stream and data.streams):
        sm = fit(
            xtr,
            ytr,
            n_primitives=rcfg.table_k,
            method=rcfg.stream_method,
            density=rcfg.stream_density,
            groups=gtr,
            n_starts=rcfg.n_starts,
            **kw,
        )
    if rcfg.open_set and len(present) >= 3:
        t0 = time.perf_counter()
        known = sm.classify(xte)
        base = np.asarray(sm.threshold) / rcfg.reject_scale
        best = np.array([sm.classes.index(b) for b in known.best])
        ratios_known = (known.scores[np.arange(len(best)), best] / base[best]).tolist()
        ratios_unknown, rejected, of, per_class = [], 0, 0, {}
        for c in present:
            keep = ytr != c
            om = fit(
                xtr[keep],
                ytr[keep],
                n_primitives=rcfg.table_k,
                method=rcfg.stream_method,
                density=rcfg.stream_density,
                groups=gtr[keep],
                n_starts=rcfg.n_starts,
                **kw,
            )
            unknown = test & (y == c)
            if unknown.any():
                rec = om.classify(data.x[unknown])
                rej = ~rec.accepted
                ob = np.asarray(om.threshold) / rcfg.reject_scale
                bi = np.array([om.classes.index(b) for b in rec.best])
                ratios_unknown += (rec.scores[np.arange(len(bi)), bi] / ob[bi]).tolist()
                rejected += int(rej.sum())
                of += int(rej.size)
                per_class[c] = [int(rej.sum()), int(rej.size)]
        out["open_rejected"], out["open_of"] = np.asarray(rejected), np.asarray(of)
        out["open_classes"] = _strings(list(per_class))
        out["open_counts"] = np.asarray(list(per_class.values()), dtype=np.int64).reshape(-1, 2)
        out["ratios_known"] = np.asarray(ratios_known, dtype=float)
        out["ratios_unknown"] = np.asarray(ratios_unknown, dtype=float)
        out["open_seconds"] = np.asarray(time.perf_counter() - t0)
    if rcfg.stream and data.streams:
        t0 = time.perf_counter()
        stream_counts = []
        for st in data.streams:
            if st.subject not in people:
                continue
            rec = StreamRecogniser(sm, hop_s=rcfg.stream_hop_s, spacing=spacing, boundary=boundary)
            events = recognise_stream(rec, st.times, st.angles)
            counts = _match_events(events, st)
            counts["stream"] = st.name
            stream_counts.append(counts)
        out["stream_counts"] = np.asarray(json.dumps(stream_counts))
        out["stream_seconds"] = np.asarray(time.perf_counter() - t0)
    yte = y[test]
    out["log"] = np.asarray(
        ", ".join(
            [
                f"{n} {np.mean(out[f'pred_{i}'][rcfg.table_k - 1] == yte):.2f}"
                for i, n in enumerate(names)
            ]
            + [
                f"{b} {np.mean(out[f'traj_pred_{j}'] == yte):.2f}"
                for j, b in enumerate(_TRAJECTORIES)
                if f"traj_pred_{j}" in out
            ]
            + ([f"dtw {np.mean(out['dtw_pred'] == yte):.2f}"] if "dtw_pred" in out else [])
        )
    )
    return out
