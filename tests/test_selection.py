"""`select_neighbours` (the nearest-repetition count and the metric's shrinkage chosen by
cross-validation over the training subjects, `_selection.py`) against a plain NumPy/SciPy
loop that redoes every inner fold, and its checks; the experiment's ``selected-NN``
variant and its config keys."""

import numpy as np
import pytest
from test_neighbours import _at, _circular_mean, _wrap

from gesture_prims import InputError
from gesture_prims.recognition import Selection, fit, select_neighbours

D = 4


def _data(seed=0, subjects=4, reps=3):
    """Three overlapping classes of smooth 4-angle repetitions, each subject with its own
    offset (so that who is held out matters), azimuth near the wrap: hard enough that the
    count and the shrinkage change the inner accuracy."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, 30)
    xs, ys, gs = [], [], []
    for s in range(subjects):
        shift = rng.normal(scale=10.0, size=D)
        for c in range(3):
            for _ in range(reps):
                u = 0.5 * c
                base = np.stack(
                    [
                        40 * np.sin(np.pi * t * (1 + u)),
                        175 + 15 * np.sin(3 * t + u),
                        30 * t + 5 * u,
                        50 + 12 * u * t,
                    ],
                    axis=1,
                )
                xs.append(base + shift + rng.normal(scale=20.0, size=(30, D)))
                ys.append("abc"[c])
                gs.append(f"s{s}")
    return np.array(xs), np.array(ys), np.array(gs)


def _reference(x, y, g, model, grid_n, grid_s, n_folds, min_std=1.0):
    """`(S, Q)` accuracy: subjects dealt in sorted order into `n_folds` groups; each group's
    repetitions against the other groups' at the model's times, class means (circular)
    and the pooled within-class covariance from the other groups only."""
    subjects = sorted(set(g))
    group = np.array([subjects.index(s) % n_folds for s in g])
    classes = list(model.classes)
    times = [np.asarray(model.times)[c][np.asarray(model.mask)[c]] for c in range(len(classes))]
    right = np.zeros((len(grid_s), len(grid_n)))
    for h in range(n_folds):
        held, rest = group == h, group != h
        for i, s in enumerate(grid_s):
            # per class c: configurations of every repetition at c's times, c's mean
            # there, and the metric pooled over the classes at those times
            dist = np.zeros((held.sum(), len(classes), max(grid_n)))
            for c, name in enumerate(classes):
                at = np.array([[_at(r, t) for t in times[c]] for r in x])  # (M, K, D)
                own = rest & (y == name)
                mean = np.array([_circular_mean(at[own, k]) for k in range(len(times[c]))])
                metric = []
                for k in range(len(times[c])):
                    scatter, n = np.zeros((D, D)), 0
                    for other in classes:
                        sel = rest & (y == other)
                        dev = _wrap(at[sel, k] - _circular_mean(at[sel, k]))
                        scatter += dev.T @ dev
                        n += sel.sum() - 1
                    cov = scatter / n
                    reg = (1 - s) * cov + s * np.diag(np.diag(cov)) + min_std**2 * np.eye(D)
                    metric.append(np.linalg.inv(reg))
                for a, m in enumerate(np.flatnonzero(held)):
                    pair = []
                    for r in np.flatnonzero(own):
                        total = 0.0
                        for k in range(len(times[c])):
                            dd = _wrap(at[m, k] - mean[k]) - _wrap(at[r, k] - mean[k])
                            total += dd @ metric[k] @ dd
                        pair.append(total / len(times[c]))
                    dist[a, c] = np.sort(pair)[: max(grid_n)]
            truth = np.array([classes.index(v) for v in y[held]])
            for j, n in enumerate(grid_n):
                right[i, j] += np.sum(np.argmin(dist[..., :n].mean(-1), axis=1) == truth)
    return right / len(y)


@pytest.fixture(scope="module")
def data():
    """The data of the module, `_data()`: 4 subjects x 3 classes x 3 repetitions."""
    return _data()


@pytest.fixture(scope="module")
def model(data):
    """The uniform model of `data`, K = 2, uncalibrated: the selections below have its
    shapes, and four folds of 27 training repetitions, so they share compiled programs."""
    x, y, g = data
    return fit(x, y, n_primitives=2, method="uniform", groups=g, calibrate=False)


def test_the_inner_accuracy_and_the_choice_match_a_loop_over_the_folds(data, model):
    x, y, g = data
    grid_n, grid_s = (1, 2, 3), (0.0, 0.5, 1.0)
    chosen, sel = select_neighbours(model, grid_n, grid_s, n_folds=4, calibrate=False)
    want = _reference(x, y, g, model, grid_n, grid_s, 4)
    np.testing.assert_array_equal(sel.accuracy, want)
    assert isinstance(sel, Selection) and sel.n_folds == 4
    i, j = np.unravel_index(np.argmax(want), want.shape)
    assert (sel.shrinkage, sel.neighbours) == (grid_s[i], grid_n[j])
    assert (chosen.neighbours, chosen.shrinkage) == (grid_n[j], grid_s[i])
    # the chosen model is the model refitted with that pair
    again = model.with_neighbours(grid_n[j], calibrate=False, shrinkage=grid_s[i])
    np.testing.assert_allclose(chosen.scores(x), again.scores(x), rtol=1e-12)
    # the table is not flat: the grid matters on these data, so the choice is tested
    assert want.max() > want.min()


def test_folds_are_the_subjects_not_the_calibration_codes(data, model):
    """The per-class calibration codes number each class's subjects from 0 by first
    appearance; the selection's groups are the subjects themselves, the same in every
    class: reordering the repetitions changes nothing."""
    x, y, g = data
    order = np.random.default_rng(2).permutation(len(y))
    a = select_neighbours(model, (1, 3), (0.1, 0.9), n_folds=4, calibrate=False)[1]
    b = select_neighbours(
        fit(x[order], y[order], n_primitives=2, method="uniform", groups=g[order], calibrate=False),
        (1, 3),
        (0.1, 0.9),
        n_folds=4,
        calibrate=False,
    )[1]
    np.testing.assert_array_equal(a.accuracy, b.accuracy)


def test_with_neighbours_shrinkage_is_a_refit_with_it(data, model):
    """The scores of `with_neighbours(n, shrinkage=s)` are a fit's with them (both
    uncalibrated: the calibration sets the thresholds, not the scores; 3 nearest, as the
    grids above, whose programs it reuses)."""
    x, y, g = data
    near = {"neighbours": 3, "shrinkage": 0.7, "calibrate": False}
    refit = fit(x, y, n_primitives=2, method="uniform", groups=g, **near)
    again = model.with_neighbours(**near)
    np.testing.assert_allclose(again.scores(x), refit.scores(x), rtol=1e-12)
    assert again.shrinkage == 0.7 and again.neighbours == 3


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"neighbours": ()}, r"^neighbours: expected counts >= 1"),
        ({"neighbours": (0, 1)}, r"^neighbours: expected counts >= 1"),
        ({"neighbours": (1.5,)}, r"^neighbours: expected an integer"),
        ({"shrinkage": (0.5, 1.2)}, r"^shrinkage: expected values in \[0, 1\]"),
        ({"shrinkage": ()}, r"^shrinkage: expected values in \[0, 1\]"),
        ({"n_folds": 1}, r"^n_folds: expected at least 2 groups"),
        ({"metric": "own"}, r"^metric: expected one of"),
    ],
)
@pytest.mark.unchecked
def test_bad_grids_are_refused(model, kwargs, match):
    with pytest.raises(InputError, match=match):
        select_neighbours(model, **kwargs)


def test_shrinkage_of_with_neighbours_is_checked(model):
    with pytest.raises(InputError, match=r"^shrinkage: expected a number in \[0, 1\]"):
        model.with_neighbours(1, shrinkage=-0.1)


def test_without_groups_the_repetitions_are_dealt_in_turn():
    """Without subjects each repetition is its own, numbered class by class in the
    model's order: the loop with those numbers as subjects (four folds of 27 training
    repetitions, as the subjects' folds above)."""
    x, y, _ = _data(4)
    model = fit(x, y, n_primitives=2, method="uniform", calibrate=False)
    order = np.concatenate([np.flatnonzero(y == c) for c in model.classes])
    fake = np.empty(len(y), object)
    fake[order] = [f"r{i:04d}" for i in range(len(y))]
    _, sel = select_neighbours(model, (1, 3), (0.5,), n_folds=4, calibrate=False)
    np.testing.assert_array_equal(sel.accuracy, _reference(x, y, fake, model, (1, 3), (0.5,), 4))
