"""Scoring by the nearest training repetitions at the primitives (`fit(..., neighbours=n)`,
`_neighbours.py`) against plain NumPy/SciPy loops: the distances, the held-out
distances behind the reject thresholds, and the checks of `neighbours`."""

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from gesture_prims import InputError
from gesture_prims.recognition import fit, fit_trajectory

N, D = 30, 4
PERIODS = np.array([0.0, 360.0, 360.0, 0.0])


def _data(seed=0, subjects=3, reps=4):
    """Two classes of smooth 4-angle repetitions; azimuth near the 180-degree wrap so the
    wrapping matters; three subjects."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, N)
    xs, ys, gs = [], [], []
    for s in range(subjects):
        for c in range(2):
            for _ in range(reps):
                base = np.stack(
                    [
                        40 * np.sin(np.pi * t * (1 + c)),
                        175 + 20 * np.sin(3 * t + c),
                        30 * t,
                        50 + 20 * c * t,
                    ],
                    axis=1,
                )
                xs.append(base + rng.normal(scale=3.0, size=(N, D)))
                ys.append("ab"[c])
                gs.append(f"s{s}")
    return np.array(xs), np.array(ys), np.array(gs)


def _wrap(d):
    safe = np.where(PERIODS > 0, PERIODS, 1.0)
    return np.where(PERIODS > 0, d - safe * np.floor(d / safe + 0.5), d)


def _at(rep, times):
    return CubicSpline(np.linspace(0, 1, N), rep, bc_type="natural")(times)


def _circular_mean(v):
    """Mean over axis 0 of `(n, D)` angles, circular for the periodic ones."""
    rad = np.radians(v)
    circ = np.degrees(np.arctan2(np.sin(rad).mean(0), np.cos(rad).mean(0)))
    return np.where(PERIODS > 0, circ, v.mean(0))


_POOLED: dict = {}


def _pooled_prec(x, y, t, shrinkage=0.1, min_std=1.0):
    """The regularised inverse of the within-class covariance at time `t`, pooled over
    the classes: each class's configurations about its own (circular) mean. Computed
    once per training set and time (the loops below ask for it for every pair)."""
    key = (id(x), id(y), float(t), shrinkage, min_std)
    hit = _POOLED.get(key)
    if hit is not None and hit[0] is x and hit[1] is y:  # the same arrays, not a reused id
        return hit[2]
    prec = _pooled_prec_uncached(x, y, t, shrinkage, min_std)
    _POOLED[key] = (x, y, prec)
    return prec


def _pooled_prec_uncached(x, y, t, shrinkage, min_std):
    scatter, n = np.zeros((D, D)), 0
    for name in dict.fromkeys(y):
        at = np.array([_at(r, t) for r in x[y == name]])
        dev = _wrap(at - _circular_mean(at))
        scatter += dev.T @ dev
        n += len(at) - 1
    cov = scatter / n
    reg = (1 - shrinkage) * cov + shrinkage * np.diag(np.diag(cov)) + min_std**2 * np.eye(D)
    return np.linalg.inv(reg)


def _pair(model, c, a, b, train=None):
    """The module doc's d_c(a, b): mean over the primitives of the squared Mahalanobis
    distance of the two repetitions' configurations (wrapped about the class mean), in
    the class's metric, or with `train` `(x, y)` the pooled within-class one."""
    times = np.asarray(model.times)[c][np.asarray(model.mask)[c]]
    mean, prec = np.asarray(model.mean)[c], np.asarray(model.prec)[c]
    total = 0.0
    for k, t in enumerate(times):
        da = _wrap(_at(a, t) - mean[k])
        db = _wrap(_at(b, t) - mean[k])
        metric = prec[k] if train is None else _pooled_prec(*train, t)
        total += (da - db) @ metric @ (da - db)
    return total / len(times)


@pytest.fixture(scope="module")
def train():
    """The training set of the module, `_data()`: every fit below has its shapes (24
    repetitions of 3 subjects, K = 3), so each compiled program serves the later fits."""
    return _data()


@pytest.fixture(scope="module")
def gauss(train):
    """The Gaussian model (no neighbours) of `train`, uniform times, K = 3."""
    x, y, g = train
    return fit(x, y, n_primitives=3, method="uniform", groups=g)


@pytest.mark.parametrize("metric", ["pooled", "class"])
@pytest.mark.parametrize("n", [1, 3])
def test_scores_are_the_mean_of_the_nearest_training_distances(train, n, metric):
    x, y, g = train
    model = fit(x, y, n_primitives=3, method="uniform", groups=g, neighbours=n, metric=metric)
    assert model.metric == metric
    test = _data(5, subjects=1, reps=2)[0]  # a fourth subject: 2 repetitions of each class
    got = model.scores(test)
    pooled = (x, y) if metric == "pooled" else None
    for c, name in enumerate(model.classes):
        own = x[y == name]
        for m, rep in enumerate(test):
            d = sorted(_pair(model, c, rep, r, pooled) for r in own)
            assert got[m, c] == pytest.approx(np.mean(d[:n]), rel=1e-9, abs=1e-9)


def test_the_pooled_metric_is_one_for_all_classes_at_shared_times():
    """Uniform times are the same for every class, so is the pooled metric; the class
    metrics differ (the second class varies more)."""
    x, y, g = _data(3)
    x = x.copy()
    x[y == "b"] += np.random.default_rng(4).normal(scale=9.0, size=x[y == "b"].shape)
    pooled = fit(x, y, n_primitives=3, method="uniform", groups=g, neighbours=1)
    own = pooled.with_neighbours(1, metric="class")
    np.testing.assert_allclose(pooled.chol[0], pooled.chol[1], rtol=1e-12)
    assert not np.allclose(own.chol[0], own.chol[1], rtol=0.1)
    assert own.metric == "class" and own.at_k(2).metric == "class"


def test_thresholds_from_the_held_out_nearest_distances():
    x, y, g = _data(1)
    model = fit(
        x,
        y,
        n_primitives=3,
        method="uniform",
        groups=g,
        neighbours=3,
        reject_quantile=0.9,
        reject_scale=1.5,
    )
    for c, name in enumerate(model.classes):
        own = np.flatnonzero(y == name)
        held = []
        for i in own:
            d = sorted(_pair(model, c, x[i], x[j], (x, y)) for j in own if g[j] != g[i])
            held.append(np.mean(d[:3]))
        assert float(model.threshold[c]) == pytest.approx(1.5 * np.quantile(held, 0.9), rel=1e-9)


def test_with_neighbours_is_a_refit_with_them_and_zero_is_the_gaussian_model(train, gauss):
    x, y, g = train
    near = fit(x, y, n_primitives=3, method="uniform", groups=g, neighbours=1)
    np.testing.assert_allclose(gauss.with_neighbours(1).scores(x), near.scores(x), rtol=1e-12)
    np.testing.assert_allclose(near.with_neighbours(0).scores(x), gauss.scores(x), rtol=1e-12)
    assert near.at_k(2).neighbours == 1


@pytest.fixture(scope="module")
def trajectory(train):
    x, y, _ = train
    return fit_trajectory(x, y)


@pytest.mark.parametrize("bad", [-1, True, 1.5, 12])
@pytest.mark.unchecked
def test_neighbours_are_checked(train, trajectory, bad):
    x, y, g = train
    with pytest.raises(InputError, match=r"^neighbours: expected an integer from 0 to 11"):
        fit(x, y, n_primitives=2, method="uniform", groups=g, neighbours=bad)
    with pytest.raises(InputError, match="full-trajectory"):
        trajectory.with_neighbours(1)


@pytest.mark.parametrize("bad", ["own", None, 1])
@pytest.mark.unchecked
def test_metric_is_checked(train, gauss, bad):
    x, y, g = train
    with pytest.raises(InputError, match=r"^metric: expected one of \['pooled', 'class'\]"):
        fit(x, y, n_primitives=2, method="uniform", groups=g, neighbours=1, metric=bad)
    with pytest.raises(InputError, match=r"^metric: expected one of"):
        gauss.with_neighbours(1, metric=bad if bad is not None else "x")
