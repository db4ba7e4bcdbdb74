"""Periodic angles (the twist) and limb sets of any size: D = 4, 8 and 16.

Shifting any repetition of any periodic angle by whole turns changes neither the
statistics nor the primitives; the alignment follows DESIGN.md's rule, checked against a
plain NumPy loop; the core gives the reference's primitives for every limb-set size.
"""

import jax
import numpy as np
import pytest
import reference as ref
from conftest import CANON_G, CANON_N, random_gestures
from hypothesis import given, settings
from hypothesis import strategies as st

import gesture_prims as gp
from gesture_prims.kinematics import limb_periods

LIMB_SETS = {
    4: ("right_arm",),
    8: ("right_arm", "left_arm"),
    16: ("right_arm", "left_arm", "right_leg", "left_leg"),
}


def _aligned_loop(x: np.ndarray, period) -> np.ndarray:
    """DESIGN.md's rule one repetition and one angle at a time: repetition r of periodic
    angle i moves by the whole number of periods bringing its mean nearest to the
    circular mean of all repetitions' means."""
    out = x.copy()
    r_count, _, d = x.shape
    for i in range(d):
        p = period[i]
        if p is None:
            continue
        means = [float(np.mean(x[r, :, i])) for r in range(r_count)]
        ang = [2 * np.pi * m / p for m in means]
        c = np.arctan2(np.mean(np.sin(ang)), np.mean(np.cos(ang))) * p / (2 * np.pi)
        for r in range(r_count):
            out[r, :, i] += p * round((c - means[r]) / p)
    return out


def _with_twist_spread(rng, g, r, n, d):
    """Random gestures whose twist columns sit near +-180 (where wrapping bites) and
    whose repetitions start whole turns apart."""
    x = random_gestures(rng, g, r, n, d)
    x[..., 2::4] = 170 + 0.5 * x[..., 2::4]
    x[..., 2::4] += 360.0 * rng.integers(-3, 4, size=(g, r, 1, d // 4))
    return x


@pytest.mark.parametrize("d", [4, 8, 16])
def test_alignment_is_the_rule(d, rng):
    period = limb_periods(LIMB_SETS[d])
    x = _with_twist_spread(rng, 3, d + 2, 30, d)
    stats = jax.tree.map(np.asarray, gp.trajectory_stats(x, period=period))  # on the host
    for g in range(3):
        mean, cov = ref.stats(_aligned_loop(x[g], period))
        np.testing.assert_allclose(stats.mean[g], mean, atol=1e-9)
        np.testing.assert_allclose(stats.cov[g], cov, atol=1e-8)
    # without the period, whole turns between repetitions inflate the twist's variance
    plain = gp.trajectory_stats(x)
    assert np.min(np.asarray(plain.cov)[..., 2, 2]) > np.max(np.asarray(stats.cov)[..., 2, 2])


@pytest.mark.slow
@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), d=st.sampled_from([4, 8, 16]))
def test_whole_turns_change_nothing(seed, d):
    rng = np.random.default_rng(seed)
    period = limb_periods(LIMB_SETS[d])
    x = _with_twist_spread(rng, CANON_G, d + 2, CANON_N, d)  # the shapes of the test below
    turns = rng.integers(-5, 6, size=x.shape[:2] + (1, d))
    turns[..., [p is None for p in period]] = 0
    shifted = x + 360.0 * turns
    a = gp.trajectory_stats(x, period=period)
    b = gp.trajectory_stats(shifted, period=period)
    np.testing.assert_allclose(b.cov, a.cov, atol=1e-7)
    # the mean moves by whole turns at most (which turn the circular mean lies on can
    # differ by one only for a circular mean exactly at +-180: never with random data)
    np.testing.assert_allclose(b.mean, a.mean, atol=1e-8)
    for kind in ("det", "diag"):
        ba, bb = gp.density_weights(a.cov, kind), gp.density_weights(b.cov, kind)
        ra = gp.find_primitives(a.mean, ba, n_primitives=5, method="local", weights=(1 / d,) * d)
        rb = gp.find_primitives(b.mean, bb, n_primitives=5, method="local", weights=(1 / d,) * d)
        np.testing.assert_array_equal(ra.indices, rb.indices)
        np.testing.assert_allclose(rb.error_curve, ra.error_curve, rtol=1e-6)


def test_period_is_checked():
    x = np.zeros((3, 10, 4))
    x += np.random.default_rng(0).normal(size=x.shape)
    with pytest.raises(gp.InputError, match="period: expected 4 entries"):
        gp.trajectory_stats(x, period=[360.0])
    with pytest.raises(gp.InputError, match=r"period\[1\]"):
        gp.trajectory_stats(x, period=[None, -5.0, 360.0, None])
    with pytest.raises(gp.InputError, match=r"period\[0\]"):
        gp.trajectory_stats(x, period=["twist", None, None, None])


@pytest.mark.parametrize(
    "d", [4, pytest.param(8, marks=pytest.mark.slow), pytest.param(16, marks=pytest.mark.slow)]
)
@pytest.mark.parametrize("local", [False, True])
def test_core_matches_the_reference_for_every_limb_set(d, local, rng):
    # the canonical size (tests/conftest.py) at every D: its compiled placements serve the
    # suite's other tests of that size (D = 4) and test_whole_turns_change_nothing (D = 8, 16)
    x = random_gestures(rng, CANON_G, d + 2, CANON_N, d)
    stats = gp.trajectory_stats(x)
    beta = gp.density_weights(stats.cov, "diag")
    w = (1.0 / d,) * d
    res = gp.find_primitives(
        stats.mean, beta, n_primitives=6, method="local" if local else "greedy", weights=w
    )
    indices, error_curve = np.asarray(res.indices), np.asarray(res.error_curve)  # on the host
    for g in range(CANON_G):
        mean, cov = ref.stats(x[g])
        idx, curve, _ = ref.select(mean, ref.density(cov, "diag"), 6, w=w, local=local)
        np.testing.assert_array_equal(np.sort(indices[g]), np.sort(idx))
        np.testing.assert_allclose(error_curve[g], curve, rtol=1e-8)
