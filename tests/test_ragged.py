"""Ragged gestures (different numbers of repetitions, NaN-padded as datasets store them)
and default weights that follow D (issue 17).

Every padded computation is compared with the same computation on each gesture alone,
its real repetitions only, and the statistics with a plain NumPy loop. Shapes are shared:
3 gestures of up to 7 repetitions at the canonical N and D of tests/conftest.py, so the
placements compiled for the suite's other tests of that size serve these too.
"""

import numpy as np
import pytest
from conftest import CANON_D, CANON_G, CANON_N, random_gestures

import gesture_prims as gp

N, D, R = CANON_N, CANON_D, 7
COUNTS = (7, 5, 6)
PERIOD = (None, None, 360.0, None)
RTOL = 1e-12


@pytest.fixture(scope="module")
def ragged():
    """`(full, padded)`: 3 gestures `(3, R, N, D)`; in `padded` gesture g keeps its first
    COUNTS[g] repetitions and NaN after them. Gesture 1's repetition 2 is a whole turn of
    twist away from the others (the alignment must still see only real repetitions)."""
    x = random_gestures(np.random.default_rng(17), 3, R, N, D)
    x[1, 2, :, 2] += 360.0
    padded = x.copy()
    for g, c in enumerate(COUNTS):
        padded[g, c:] = np.nan
    return x, padded


@pytest.fixture(scope="module")
def alone(ragged):
    """Each gesture's statistics from its real repetitions alone, stacked `(3, N, ...)`."""
    x, _ = ragged
    stats = [gp.trajectory_stats(x[g, :c], period=PERIOD) for g, c in enumerate(COUNTS)]
    return (
        np.stack([np.asarray(s.mean) for s in stats]),
        np.stack([np.asarray(s.cov) for s in stats]),
    )


@pytest.fixture(scope="module")
def padded_stats(ragged):
    st = gp.trajectory_stats(ragged[1], period=PERIOD)
    return np.asarray(st.mean), np.asarray(st.cov)


def test_stats_of_padded_gestures_are_each_gesture_alone(ragged, alone, padded_stats):
    x, _ = ragged
    mean, cov = padded_stats
    np.testing.assert_allclose(mean, alone[0], rtol=RTOL, atol=1e-12)
    np.testing.assert_allclose(cov, alone[1], rtol=RTOL, atol=1e-12)
    # the plain definition: per sample, over the real repetitions (the turn undone), ddof 1
    for g, c in enumerate(COUNTS):
        reps = x[g, :c].copy()
        if g == 1:
            reps[2, :, 2] -= 360.0
        m = reps.mean(axis=0)
        dev = reps - m
        c_ref = np.einsum("rni,rnj->nij", dev, dev) / (c - 1)
        # the twist mean may sit a whole turn away; everything else is fixed
        shift = np.round((mean[g, :, 2] - m[:, 2]) / 360.0) * 360.0
        m[:, 2] += shift
        np.testing.assert_allclose(mean[g], m, rtol=RTOL, atol=1e-9)
        np.testing.assert_allclose(cov[g], c_ref, rtol=1e-10, atol=1e-9)


def test_padding_anywhere_in_the_batch_is_the_same(ragged, padded_stats):
    """An all-NaN repetition is absent wherever it sits (not only after the others), and
    a batch without padding is unchanged."""
    x, padded = ragged
    moved = padded.copy()
    moved[1] = padded[1][[5, 0, 1, 6, 2, 3, 4]]  # gesture 1's 2 padding rows first and mid
    st = gp.trajectory_stats(moved, period=PERIOD)
    np.testing.assert_allclose(st.mean, padded_stats[0], rtol=RTOL, atol=1e-12)
    np.testing.assert_allclose(st.cov, padded_stats[1], rtol=RTOL, atol=1e-12)


@pytest.mark.parametrize("kind", ["det", "diag"])
def test_density_of_padded_gestures(alone, padded_stats, kind):
    got = gp.density_weights(padded_stats[1], kind)
    np.testing.assert_allclose(got, gp.density_weights(alone[1], kind), rtol=1e-11)


@pytest.mark.parametrize(
    "method", ["greedy", "local", "exhaustive", pytest.param("gradient", marks=pytest.mark.slow)]
)
def test_find_primitives_of_padded_gestures(alone, padded_stats, method):
    k = 2 if method in ("gradient", "exhaustive") else 4
    how = gp.Gradient(n_starts=2) if method == "gradient" else method
    got = gp.find_primitives(
        padded_stats[0], gp.density_weights(padded_stats[1]), n_primitives=k, method=how
    )
    ref = gp.find_primitives(alone[0], gp.density_weights(alone[1]), n_primitives=k, method=how)
    np.testing.assert_array_equal(got.indices, ref.indices)
    np.testing.assert_allclose(got.error_curve, ref.error_curve, rtol=1e-10)
    np.testing.assert_allclose(got.times, ref.times, rtol=1e-8)
    recon = gp.reconstruct(padded_stats[0], got.times)
    np.testing.assert_allclose(recon, gp.reconstruct(alone[0], ref.times), rtol=1e-8, atol=1e-8)


def test_a_repetition_nan_in_part_is_an_error(ragged):
    _, padded = ragged
    bad = padded.copy()
    bad[1, 2, 3, 1] = np.nan
    with pytest.raises(
        gp.InputError,
        match=r"X: 1 value\(s\) are NaN or infinite in "
        r"repetition 2 of gesture 1 \(first at index \(1, 2, 3, 1\): sample 3, "
        r"angle 1\), not all",
    ):
        gp.trajectory_stats(bad)
    bad = padded.copy()
    bad[0, 6, 3:, :] = np.nan  # the last repetition cut short: not padding either
    with pytest.raises(gp.InputError, match=r"repetition 6 of gesture 0 .*interpolate"):
        gp.trajectory_stats(bad)
    bad = padded.copy()
    bad[2, 0, 0, 0] = np.inf
    with pytest.raises(gp.InputError, match=r"infinite in repetition 0 of gesture 2"):
        gp.trajectory_stats(bad)


def test_too_few_real_repetitions_name_the_gesture(ragged):
    _, padded = ragged
    few = padded.copy()
    few[2, 3:] = np.nan  # 3 repetitions of 4 angles: singular
    with pytest.raises(
        gp.InputError,
        match=r"X: 3 repetitions \(gesture 2, the rest NaN "
        r"padding\) .*singular",
    ):
        gp.trajectory_stats(few)
    st = gp.trajectory_stats(few, allow_singular=True)  # allowed: 3 of 4 angles
    few[2, 1:] = np.nan
    with pytest.raises(gp.InputError, match=r"X: 1 repetition\(s\) \(gesture 2"):
        gp.trajectory_stats(few, allow_singular=True)
    assert np.all(np.isfinite(st.cov))


def test_fit_takes_a_padded_dataset(ragged):
    """`recognition.fit` on `(G, R, N, D)` with NaN padding and a label per gesture is
    the fit on the real repetitions `(M, N, D)` with a label each."""
    _, padded = ragged
    names = ["a", "b", "c"]
    subjects = np.array([["s1", "s2"] * 3 + ["s1"]] * 3)
    flat = np.concatenate([padded[g, :c] for g, c in enumerate(COUNTS)])
    labels = [n for n, c in zip(names, COUNTS, strict=True) for _ in range(c)]
    groups = np.concatenate([subjects[g, :c] for g, c in enumerate(COUNTS)])
    kw = {"n_primitives": 2, "method": "greedy"}
    got = gp.recognition.fit(padded, names, groups=subjects, **kw)
    ref = gp.recognition.fit(flat, labels, groups=groups, **kw)
    for field in ("times", "mean", "prec", "threshold"):
        np.testing.assert_allclose(
            getattr(got, field), getattr(ref, field), rtol=RTOL, atol=1e-12, err_msg=field
        )
    assert got.classes == ref.classes == tuple(names)
    np.testing.assert_allclose(got.classify(flat).scores, ref.classify(flat).scores, rtol=RTOL)
    assert (got.classify(flat).best == ref.classify(flat).best).all()
    # a label per repetition is not one per gesture
    with pytest.raises(gp.InputError, match=r"labels: .*one label per gesture"):
        gp.recognition.fit(padded, labels, **kw)
    bad = padded.copy()
    bad[0, 1, 0, 0] = np.nan
    with pytest.raises(gp.InputError, match=r"repetition 1 of gesture 0"):
        gp.recognition.fit(bad, names, **kw)


@pytest.mark.parametrize("d", [3, 4, pytest.param(8, marks=pytest.mark.slow)])
def test_default_weights_are_one_over_d(d):
    """With no `weights`, every function weighs the D angles of its data 1/D: the same
    numbers as passing them, for D other than one limb's 4 too."""
    x = random_gestures(np.random.default_rng(d), CANON_G, d + 2, N, d)  # D = 4: canonical
    st = gp.trajectory_stats(x)
    beta = gp.density_weights(st.cov, "diag")
    w = (1.0 / d,) * d
    times = np.array([[0.3, 0.6], [0.2, 0.7], [0.4, 0.9]])
    recon = gp.reconstruct(st.mean, times)
    e_ref = np.sum(
        np.asarray(beta) / d * (np.asarray(st.mean) - np.asarray(recon)) ** 2, axis=(-2, -1)
    )  # plain NumPy: sum_j sum_i beta_i / D (m_i - c_i)^2
    np.testing.assert_allclose(gp.total_error(st.mean, recon, beta), e_ref, rtol=RTOL)
    np.testing.assert_allclose(gp.total_error(st.mean, recon, beta, w), e_ref, rtol=RTOL)
    for method in ("greedy", "exhaustive"):
        got = gp.find_primitives(st.mean, beta, n_primitives=2, method=method)
        ref = gp.find_primitives(st.mean, beta, n_primitives=2, method=method, weights=w)
        np.testing.assert_array_equal(got.indices, ref.indices)
        np.testing.assert_allclose(got.error_curve, ref.error_curve, rtol=RTOL)
    labels = [name for name in "abc" for _ in range(d + 2)]
    flat = x.reshape(-1, N, d)
    got = gp.recognition.fit(flat, labels, n_primitives=2, method="greedy", calibrate=False)
    ref = gp.recognition.fit(
        flat, labels, n_primitives=2, method="greedy", calibrate=False, weights=w
    )
    np.testing.assert_allclose(got.times, ref.times, rtol=RTOL)
    np.testing.assert_allclose(got.error_curve, ref.error_curve, rtol=RTOL)
