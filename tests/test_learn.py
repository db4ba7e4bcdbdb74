"""Primitive times learnt for recognition (`fit(..., method="learned")`, `_learn.py`): the
loss's gradient against NumPy central differences, the held-out distances against the
model's own leave-one-subject-out scores, the loss going down, and a constructed case:
two classes whose means differ only in a short window between the reconstruction
primitives, where the learnt times move into the window and the accuracy goes up."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gesture_prims import InputError
from gesture_prims.recognition import Learned, fit
from gesture_prims.recognition import _learn as L
from gesture_prims.recognition import _model as M

N = 41
CENTRE, WIDTH, AMP = 0.62, 0.05, 8.0  # the window where the classes differ (dimension 1)


def _two_classes(rng, subjects=3, reps=6):
    """Class "a": a large swing in dimension 0 and a slow ramp in dimension 1; class "b":
    the same plus a bump of AMP degrees at CENTRE in dimension 1. Subject offsets and
    smooth repetition noise of about 1.5 degrees."""
    t = np.linspace(0, 1, N)
    base = np.stack([60 * np.sin(2 * np.pi * t), 10 * t], axis=1)
    bump = AMP * np.exp(-0.5 * ((t - CENTRE) / WIDTH) ** 2)
    xs, ys, gs = [], [], []
    for s in range(subjects):
        off = rng.normal(scale=1.0, size=2)
        for c in range(2):
            for _ in range(reps):
                w = np.sin(
                    2 * np.pi * rng.uniform(0.5, 2, size=2) * t[:, None] + rng.uniform(0, 6, size=2)
                )
                x = base + off + 1.5 * w * rng.normal(size=2) + 0.3 * rng.normal(size=(N, 2))
                x[:, 1] += bump * (c == 1)
                xs.append(x)
                ys.append("ab"[c])
                gs.append(f"s{s}")
    return np.array(xs), np.array(ys), np.array(gs)


@pytest.fixture(scope="module")
def case():
    x, y, g = _two_classes(np.random.default_rng(0))
    local = fit(x, y, n_primitives=2, method="local", groups=g, periods=(0, 0))
    learned = fit(x, y, n_primitives=2, method="learned", groups=g, periods=(0, 0))
    return {"x": x, "y": y, "g": g, "local": local, "learned": learned}


def _problem(x, y, g, periods=(0.0, 0.0), max_reps=64, tolerance=0.05):
    classes, train, weight, _, subject = M._group_classes(x, y, g)
    codes = L._group_codes(subject, weight)
    offsets = M._offsets(tolerance, 11)
    p = L._problem(train, weight, codes, offsets, np.asarray(periods), 0.1, 1.0, 1.0, max_reps)
    return p, train, weight, offsets


# the tests below use data shaped like `case`'s (3 subjects x 6 repetitions x 2 classes, two
# primitive slots), so the functions `fit` compiled for it are reused


@pytest.mark.slow
def test_gradient_matches_central_differences(case):
    rng = np.random.default_rng(3)
    x, y, g = _two_classes(rng)
    x[:, :, 0] += 100.0  # dimension 0 periodic (360), its values far from the wrap
    p, *_ = _problem(x, y, g, periods=(360.0, 0.0))
    t = np.array([[0.31, 0.58], [0.22, 0.67]])
    t0 = jnp.asarray([[0.25, 0.75], [0.27, 0.72]])
    value_and_grad = jax.jit(jax.value_and_grad(L._loss))

    for kmask in (jnp.asarray([True, True]), jnp.asarray([True, False])):

        def f(tt, kmask=kmask):
            return float(value_and_grad(jnp.asarray(tt), p, kmask, 2.0, t0, 0.3)[0])

        grad = np.asarray(value_and_grad(jnp.asarray(t), p, kmask, 2.0, t0, 0.3)[1])
        fd = np.zeros_like(t)
        h = 1e-6
        for i in range(2):
            for j in range(2):
                e = np.zeros_like(t)
                e[i, j] = h
                fd[i, j] = (f(t + e) - f(t - e)) / (2 * h)
        assert np.max(np.abs(fd)) > 1e-2  # a real gradient
        np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-7)
    assert np.all(fd[:, 1] == 0) and np.all(grad[:, 1] == 0)  # the unused slot (k = 1)


@pytest.mark.slow
def test_held_out_distances_match_the_model(case):
    """The loss's own-class distances with the hard min are the model's leave-one-subject-out
    scores (`_held_out_scores`, used for the thresholds)."""
    x, y, g = _two_classes(np.random.default_rng(4))
    p, train, weight, offsets = _problem(x, y, g)
    _, _, _, fold, _ = M._group_classes(x, y, g)
    times = np.array([[0.3, 0.6], [0.4, 0.7]])
    mask = np.ones_like(times, bool)
    ref = np.asarray(
        M._held_out_scores(train, weight, fold, times, mask, offsets, 0.1, 1.0, jnp.zeros(2))
    )
    own = np.asarray(L._own(_distances(p, jnp.asarray(times), jnp.asarray([True, True]))))
    valid = np.asarray(p.loss_valid)  # every repetition is a loss repetition here, in order
    assert valid.sum() == np.sum(weight) == np.isfinite(ref).sum()
    np.testing.assert_allclose(own[valid], ref[:, : own.shape[1]][valid], rtol=1e-9)


_distances = jax.jit(lambda p, t, kmask: L._distances(p, t, kmask, hard=True))


@pytest.mark.slow
def test_loss_goes_down_and_times_move_into_the_window(case):
    x, y, g = case["x"], case["y"], case["g"]
    classes, train, weight, _, subject = M._group_classes(x, y, g)
    codes = L._group_codes(subject, weight)
    start = np.asarray(case["local"].times_per_k)
    learnt, info = L.learn_times(
        train, weight, codes, start, M._offsets(0.05, 11), np.zeros(2), 0.1, 1.0, Learned()
    )
    assert np.all(info.loss_end < info.loss_start - 0.1)
    assert np.all(info.accuracy_end > info.accuracy_start + 0.2) and not info.kept_start.any()

    # the reconstruction primitives miss the window, the learnt ones sit in it
    def in_window(tt):
        return np.abs(tt - CENTRE) < 2 * WIDTH

    assert not np.any(in_window(start[:, 1, :2]))
    assert np.all(np.any(in_window(learnt[:, 1, :2]), axis=1))  # every class, k = 2
    assert np.all(in_window(learnt[:, 0, 0]))  # k = 1: the one primitive
    np.testing.assert_allclose(learnt, np.asarray(case["learned"].times_per_k))  # = fit's
    # ordered, inside (0, 1), at least half a sample apart
    k2 = learnt[:, 1, :2]
    assert np.all(np.diff(k2, axis=1) >= 0.5 / (N - 1) - 1e-12)
    assert np.all((k2 > 0) & (k2 < 1))


@pytest.mark.slow
def test_learned_model_is_more_accurate_and_a_normal_model(case):
    x, y = case["x"], case["y"]
    local, learned = case["local"], case["learned"]
    assert learned.method == "learned" and learned.error_curve is None
    for k in (1, 2):
        acc_local = np.mean(local.at_k(k).predict(x) == y)
        acc_learned = np.mean(learned.at_k(k).predict(x) == y)
        assert acc_learned >= acc_local + 0.25, (k, acc_local, acc_learned)
        # at_k(k) is the k-set learnt for k
        np.testing.assert_allclose(
            np.asarray(learned.at_k(k).times)[:, :k], np.asarray(learned.times_per_k)[:, k - 1, :k]
        )
    assert np.all(np.isfinite(np.asarray(learned.threshold)))


@pytest.mark.slow
def test_coordinate_search_is_exact_for_the_loss(case):
    """The table's column at a grid time is the distance with one primitive there, and
    the loss recomputed from scratch at the swept times is below the start's."""
    x, y, g = _two_classes(np.random.default_rng(5))
    p, *_ = _problem(x, y, g)
    grid = np.arange(1, N - 1) / (N - 1)
    table = L._table(p, grid)
    t0 = jnp.asarray([[0.25, 0.75], [0.275, 0.725]])
    kmask = jnp.asarray([True, True])
    one = _soft(p, jnp.asarray([[grid[7], 0.5], [grid[7], 0.5]]), jnp.asarray([True, False]))
    np.testing.assert_allclose(np.asarray(table[..., 7]), np.asarray(one), rtol=1e-12)
    swept = L._sweep(
        p,
        t0,
        t0,
        jnp.asarray(2),
        kmask,
        table,
        jnp.asarray(grid),
        jnp.asarray(2.0),
        jnp.asarray(0.1),
        0.5 / (N - 1),
        2,
    )
    before = float(L._report(p, t0, kmask, 2.0, t0, jnp.asarray(0.1))[0])
    after = float(L._report(p, swept, kmask, 2.0, t0, jnp.asarray(0.1))[0])
    assert after < before - 0.05
    moved = np.asarray(swept) != np.asarray(t0)
    assert moved.any() and np.all(np.isin(np.asarray(swept)[moved], grid))


_soft = jax.jit(lambda p, t, kmask: L._distances(p, t, kmask))


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"start": "learned"}, "start"),
        ({"max_steps": -1}, "max_steps"),
        ({"max_reps": 0}, "max_reps"),
        ({"sweeps": 1.5}, "sweeps"),
        ({"penalty": -0.1}, "penalty"),
        ({"softmin": 0.0}, "softmin"),
        ({"rtol": float("nan")}, "rtol"),
        ({"temperature": 0.0}, "temperature"),
        ({"guard": "yes"}, "guard"),
    ],
)
@pytest.mark.unchecked
def test_learned_options_are_checked(kwargs, name):
    with pytest.raises(InputError, match=f"^{name}:"):
        Learned(**kwargs)


def test_fit_checks_the_method():
    x, y, g = _two_classes(np.random.default_rng(1))
    with pytest.raises(InputError, match="^method:"):
        fit(x, y, n_primitives=2, method="learnt", groups=g)
