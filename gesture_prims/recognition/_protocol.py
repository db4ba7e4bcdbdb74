"""What the recognition experiment evaluates, and what each fold reads.

- The folds (`_folds`): leave one subject out, the fixed folds of people
  (`person_folds`), or folds by repetition index where the subjects are unknown.
- The variants (`_variants`): every placement (method x density, the uniform control,
  ``learned``) scored by every entry of `neighbours` (and ``selected-NN``).
- The content keys of a fold (`_fold_key`) and of the DTW distances (`_dtw_key`): what
  a resumed run compares with its `Checkpoints` store.
"""

import dataclasses
import math
import re

import jax
import numpy as np

from .._errors import InputError
from .._files import content_key
from .._validate import check_int
from .._version import __version__
from ._data import LabelledData
from ._learn import Learned
from ._model import angle_periods
from ._rconfig import RecognitionConfig

SCHEMA = "gesture-prims recognition v1"


def _person_order(person: str) -> tuple:
    """Sort key of a person id: its number where it has one (``p2`` before ``p10``)."""
    digits = re.findall(r"\d+", person)
    return (0, int(digits[-1]), person) if digits else (1, 0, person)


def person_folds(persons, n_folds: int) -> list[list[str]]:
    """The fixed assignment of people to `n_folds` folds of the ``"person_folds"``
    protocol: the distinct ids sorted by their number (then by name), fold f (0-based)
    the ids at positions f, f + n, f + 2n, ... For MSRC-12's p01..p30 and 5 folds:
    fold 0 = p01 p06 p11 p16 p21 p26, fold 1 = p02 p07 ... p27, ..., fold 4 = p05 p10
    ... p30 (6 people each). Raises `InputError` with fewer people than folds."""
    if isinstance(persons, str):
        raise InputError(f"persons: expected a sequence of person ids, got the string {persons!r}")
    n_folds = check_int("n_folds", n_folds, 2)
    ids = sorted({str(p) for p in persons}, key=_person_order)
    if len(ids) < n_folds:
        raise InputError(
            f"n_person_folds: expected at most as many folds as people, got "
            f"{n_folds} folds for {len(ids)} people ({', '.join(ids)})"
        )
    return [ids[f::n_folds] for f in range(n_folds)]


def _folds(
    data: LabelledData, rcfg: RecognitionConfig
) -> tuple[str, list[tuple[str, np.ndarray]], list[list[str]]]:
    """The protocol's name, its folds `(name, test mask)` and each fold's test people
    (empty for folds by repetition)."""
    subjects = list(dict.fromkeys(data.subjects.tolist()))
    by_subject = len(subjects) >= 2 and "?" not in subjects
    if rcfg.protocol == "person_folds":
        if not by_subject:
            raise InputError(
                f'rcfg.protocol: "person_folds" needs the subject of every '
                f"repetition, got subjects {subjects[:5]}"
            )
        groups = person_folds(subjects, rcfg.n_person_folds)
        name = (
            f"{rcfg.n_person_folds} folds of people (person ids sorted, fold f holds "
            f"every {rcfg.n_person_folds}-th from the f-th)"
        )
        return (
            name,
            [(f"f{f + 1}", np.isin(data.subjects, g)) for f, g in enumerate(groups)],
            groups,
        )
    if rcfg.protocol != "loso":
        raise InputError(f'rcfg.protocol: expected "loso" or "person_folds", got {rcfg.protocol!r}')
    if by_subject:
        return (
            "leave-one-subject-out",
            [(s, data.subjects == s) for s in subjects],
            [[s] for s in subjects],
        )
    n_folds = rcfg.folds
    index = np.zeros(len(data.labels), int)
    for c in data.classes:
        idx = np.flatnonzero(data.labels == c)
        index[idx] = np.arange(len(idx)) % n_folds
    return (
        f"{n_folds}-fold by repetition",
        [(f"fold {f}", index == f) for f in range(n_folds)],
        [[] for _ in range(n_folds)],
    )


def _fit_kwargs(rcfg: RecognitionConfig) -> dict:
    return dict(
        tolerance=rcfg.tolerance,
        n_offsets=rcfg.n_offsets,
        shrinkage=rcfg.shrinkage,
        min_std=rcfg.min_std,
        reject_quantile=rcfg.reject_quantile,
        reject_scale=rcfg.reject_scale,
    )


def _variants(rcfg: RecognitionConfig) -> tuple[list[tuple[str, str, int]], list[str]]:
    """The variants `(method, density, neighbours)` and their names: every placement
    scored by every entry of `neighbours` (0: the Gaussian model; n: the n nearest
    training repetitions, named ``... n-NN``) and, with `select_neighbours`, by the
    nearest repetitions as the training subjects choose (neighbours -1, ``...
    selected-NN``). ``"learned"`` starts from `learn_start`
    placed with each density (``learned/det``: learnt from local/det), or, from uniform
    times, which no density changes, is one placement (``learned:uniform``) after
    ``uniform``."""
    from_uniform = rcfg.learn_start == "uniform"
    places = [
        (m, dens)
        for dens in rcfg.densities
        for m in rcfg.methods
        if not (m == "learned" and from_uniform)
    ]
    if rcfg.uniform:
        places.append(("uniform", "none"))
    if from_uniform and "learned" in rcfg.methods:
        places.append(("learned", "none"))
    variants, names = [], []
    for m, dens in places:
        base = (
            m
            if m == "uniform"
            else "learned:uniform"
            if m == "learned" and from_uniform
            else f"{m}/{dens}"
        )
        for n in rcfg.neighbours:
            variants.append((m, dens, n))
            names.append(base if n == 0 else f"{base} {n}-NN")
        if rcfg.select_neighbours:
            variants.append((m, dens, SELECTED))
            names.append(f"{base} selected-NN")
    return variants, names


SELECTED = -1
"""The `neighbours` of a variant whose count and shrinkage `select_neighbours` chooses."""


def _method(rcfg: RecognitionConfig, method: str):
    """What `fit` is given for a variant's method: `Learned` from `learn_start`."""
    return (
        Learned(start=rcfg.learn_start, max_steps=rcfg.learn_max_steps)
        if method == "learned"
        else method
    )


_TRAJECTORIES = ("trajectory", "trajectory+tolerance")
_FOLD_FORMAT = "fold outputs v4: scores per class, thresholds at table_k only, selections"


def _dtw_band(rcfg: RecognitionConfig) -> float | None:
    return None if math.isnan(rcfg.dtw_band) else rcfg.dtw_band


def _dtw_raw(data: LabelledData, rcfg: RecognitionConfig) -> list:
    """The raw segments the DTW baseline compares: every `dtw_step`-th frame (the last
    frame too where the step skips it, so a segment keeps its span and 2 frames)."""
    raw, step = _raw_segments(data), rcfg.dtw_step
    if step == 1:
        return raw
    return [r[np.unique(np.r_[np.arange(0, len(r), step), len(r) - 1])] for r in raw]


def _raw_segments(data: LabelledData) -> list[np.ndarray]:
    """The `M` raw segments `(T_i, D)` of the DTW baseline, or an `InputError` where the
    data has none (a saved dataset)."""
    if data.raw is None:
        raise InputError("data.raw: expected the raw segments for DTW, got None")
    return list(data.raw)


def _fold_key(
    data: LabelledData,
    rcfg: RecognitionConfig,
    name: str,
    test: np.ndarray,
    n_folds: int,
    spacing: str,
    boundary: str,
    people=None,
) -> str:
    """The `content_key` of fold `name`: everything `_evaluate_fold` reads. The package
    version and float mode, the fold's output format, the settings (but `figure`), the
    resampling, the fold's name and count (`near_ends` is divided by it), the class
    order, the angles' periods, the training and test repetitions with their labels and
    subjects, their raw segments where DTW is on, and the held-out people's whole
    recordings (`people`, default ``[name]``) where the streaming check is on."""

    train = ~test
    people = [name] if people is None else list(people)
    settings = {k: v for k, v in dataclasses.asdict(rcfg).items() if k != "figure"}
    raw = None
    if rcfg.dtw and data.raw is not None:
        raw = (
            [data.raw[i] for i in np.flatnonzero(train)],
            [data.raw[i] for i in np.flatnonzero(test)],
        )
    streams = None
    if rcfg.stream:
        streams = (
            bool(data.streams),
            [
                (
                    st.name,
                    st.subject,
                    np.asarray(st.times),
                    np.asarray(st.angles),
                    [list(t) for t in st.truth],
                    [list(t) for t in st.tags],
                )
                for st in data.streams
                if st.subject in people
            ],
        )
    return content_key(
        "recognition fold",
        SCHEMA,
        _FOLD_FORMAT,
        __version__,
        bool(jax.config.read("jax_enable_x64")),
        settings,
        spacing,
        boundary,
        name,
        n_folds,
        list(data.classes),
        angle_periods(data.x.shape[-1]),
        np.asarray(data.x[train]),
        data.labels[train].tolist(),
        data.subjects[train].tolist(),
        np.asarray(data.x[test]),
        data.labels[test].tolist(),
        data.subjects[test].tolist(),
        raw,
        streams,
    )


def _dtw_groups(folds, m: int) -> np.ndarray | None:
    """`(m,)` the fold holding each repetition where every one is tested in exactly one
    fold (folds of people, leave-one-subject-out): DTW then skips the pairs within a
    fold, which no fold reads. None otherwise."""
    count = np.zeros(m, int)
    group = np.zeros(m, int)
    for f, (_, test) in enumerate(folds):
        count += test
        group[test] = f
    return group if np.all(count == 1) else None


def _dtw_key(data: LabelledData, rcfg: RecognitionConfig, groups=None) -> str:
    """The `content_key` of the DTW distance matrix: the raw segments, the band, the
    angles' periods and the groups whose inner pairs are skipped."""

    step = () if rcfg.dtw_step == 1 else ("step", rcfg.dtw_step)  # step 1: the key as before
    return content_key(
        "recognition dtw",
        __version__,
        bool(jax.config.read("jax_enable_x64")),
        _raw_segments(data),
        _dtw_band(rcfg),
        angle_periods(data.x.shape[-1]),
        *step,
        *(() if groups is None else ("groups", groups)),
    )
