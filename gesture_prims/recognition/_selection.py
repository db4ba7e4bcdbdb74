"""The nearest-repetition scorer's settings chosen on the training subjects only.

`fit(..., neighbours=n)` scores a repetition by its `n` nearest training repetitions in a
metric whose covariance is shrunk toward its diagonal by `shrinkage` (`_neighbours.py`).
Which `n` and `shrinkage` recognise new people best is a property of the data, and a
benchmark must not pick them by looking at its test people. `select_neighbours` picks
them by cross-validation over the *training* subjects: the subjects of the model's
training repetitions (`PrimitiveModel.train_subject`, from `fit`'s `groups`; without
them, the repetitions in turn) are dealt, in sorted order, into `n_folds` groups; each
group in turn is scored against the model's training repetitions of the other groups
(class means and metric from those alone, at the model's primitive times), and the pair
of the grid with the most right answers summed over the groups is kept (ties: the first
in grid order, smaller shrinkage and fewer neighbours first). The primitive times stay
those of `model`.
"""

from collections.abc import Sequence
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from ._model import (
    PrimitiveModel,
    _bucket_rows,
    _check_metric,
    _check_neighbours,
    _class_metric,
    _pooled_covariance,
)
from ._neighbours import NeighbourModel, nearest_distances


class Selection(NamedTuple):
    """What `select_neighbours` chose, and why.

    - `neighbours`, `shrinkage`: the pair kept.
    - `grid_neighbours` `(Q,)`, `grid_shrinkage` `(S,)`: the pairs tried.
    - `accuracy`: `(S, Q)` the inner cross-validated accuracy of each pair, in [0, 1].
    - `n_folds`: the groups of training subjects actually used.
    """

    neighbours: int
    shrinkage: float
    grid_neighbours: tuple[int, ...]
    grid_shrinkage: tuple[float, ...]
    accuracy: np.ndarray
    n_folds: int


def select_neighbours(
    model: PrimitiveModel,
    neighbours: Sequence[int] = (1, 3, 5),
    shrinkage: Sequence[float] = (0.1, 0.5, 0.9, 1.0),
    n_folds: int = 5,
    metric: str | None = None,
    calibrate: bool = True,
) -> tuple[PrimitiveModel, Selection]:
    """The number of nearest repetitions and the metric's shrinkage, chosen by
    cross-validation over the training subjects (see the module doc).

    **Arguments:**

    - `model`: a fitted primitive model (`fit`; not the full-trajectory baseline).
    - `neighbours`: `(Q,)` the counts tried, each >= 1.
    - `shrinkage`: `(S,)` the shrinkages tried, each in [0, 1].
    - `n_folds`: groups of training subjects (at most the number of subjects; at least 2).
    - `metric`: ``"pooled"`` or ``"class"`` (None: the model's).
    - `calibrate`: passed to `with_neighbours` for the returned model.

    **Returns:** `(model.with_neighbours(n, calibrate, metric, shrinkage=s), Selection)`.
    """
    if model.times_per_k is None:
        raise InputError("select_neighbours: the full-trajectory model has no primitives")
    metric = model.metric if metric is None else _check_metric(metric)
    grid_n = tuple(_check_neighbours(n, model.train_weight) for n in neighbours)
    if not grid_n or 0 in grid_n:
        raise InputError(f"neighbours: expected counts >= 1 to choose from, got {list(neighbours)}")
    grid_s = tuple(float(s) for s in shrinkage)
    if not grid_s or not all(0.0 <= s <= 1.0 for s in grid_s):
        raise InputError(
            f"shrinkage: expected values in [0, 1] to choose from, got {list(shrinkage)}"
        )
    weight = np.asarray(model.train_weight)
    fold = np.asarray(
        model.train_subject if model.train_subject is not None else np.full(weight.shape, -1)
    )
    if len(np.unique(fold[weight > 0])) < 2:  # fitted without groups: by repetition
        fold = np.where(weight > 0, np.cumsum(weight > 0).reshape(weight.shape) - 1, -1)
    codes = np.unique(fold[weight > 0])
    groups = min(int(n_folds), len(codes))
    if groups < 2:
        raise InputError(
            f"n_folds: expected at least 2 groups of training subjects (folds); "
            f"the model has {len(codes)} and n_folds = {n_folds}"
        )
    group_of = {c: i % groups for i, c in enumerate(codes)}
    member = np.vectorize(lambda c: group_of.get(c, -1))(fold)
    times, mask, var_floor = model.times, model.mask, model.min_std**2
    label = np.broadcast_to(np.arange(weight.shape[0])[:, None], weight.shape)
    right = np.zeros((len(grid_s), len(grid_n)))
    big = max(grid_n)
    for g in range(groups):
        held = (member == g) & (weight > 0)
        inner = jnp.asarray(np.where(held, 0.0, weight))
        x = np.asarray(model.train)[held]
        m, xb = len(x), jnp.asarray(_bucket_rows(x))
        pooled = (
            _pooled_covariance(model.train, inner, times, mask, model.period)
            if metric == "pooled"
            else None
        )  # one per group: shrinkage comes after
        for i, s in enumerate(grid_s):
            mean, _, chol = _class_metric(
                model.train, inner, times, mask, s, var_floor, model.period, metric, pooled
            )
            assert chol is not None  # a metric was given: its factor
            # the `big` nearest once; the mean of the first n of them for every n
            near = np.asarray(
                nearest_distances(
                    xb,
                    NeighbourModel(times, mask, mean, chol, model.train, inner, model.period),
                    n=big,
                )
            )[:m]
            for j, n in enumerate(grid_n):
                guess = np.argmin(np.mean(near[..., :n], axis=-1), axis=1)
                right[i, j] += np.sum(guess == label[held])
    accuracy = right / np.sum(weight > 0)
    i, j = np.unravel_index(int(np.argmax(accuracy)), accuracy.shape)
    chosen = model.with_neighbours(grid_n[j], calibrate, metric=metric, shrinkage=grid_s[i])
    return chosen, Selection(grid_n[j], grid_s[i], grid_n, grid_s, accuracy, groups)
