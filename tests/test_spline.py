"""The masked JAX cubic spline against scipy.interpolate.CubicSpline."""

import jax
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

import gesture_prims as gp
from gesture_prims._spline import cubic_spline_jit


@pytest.mark.parametrize("boundary", ["natural", "not-a-knot"])
@pytest.mark.parametrize("n_knots", range(2, 13))
def test_matches_scipy(boundary, n_knots, rng):
    capacity = 14
    for _ in range(6):
        x = np.sort(rng.uniform(0.0, 1.0, n_knots))
        while np.min(np.diff(x), initial=1.0) < 1e-3:
            x = np.sort(rng.uniform(0.0, 1.0, n_knots))
        y = rng.normal(scale=30.0, size=(n_knots, 4))
        t = np.concatenate([rng.uniform(x[0], x[-1], 64 - n_knots), x])  # fixed shape: one compile
        # padding slots hold garbage: the mask must keep it out
        xp = np.concatenate([x, rng.uniform(-5, 5, capacity - n_knots)])
        yp = np.concatenate([y, rng.normal(scale=1e6, size=(capacity - n_knots, 4))])
        got = np.asarray(cubic_spline_jit(xp, yp, t, n_knots, boundary=boundary))
        ref = CubicSpline(x, y, bc_type=boundary)(t)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10 * max(1.0, np.abs(ref).max()))


def test_one_compilation_serves_every_knot_count(rng):
    x = np.sort(rng.uniform(0, 1, 17))
    y = rng.normal(size=(17, 3))
    t = np.linspace(0, 1, 33)
    before = cubic_spline_jit._cache_size()
    for n in range(2, 18):
        cubic_spline_jit(x, y, t, n, boundary="not-a-knot")
    assert cubic_spline_jit._cache_size() - before == 1


def test_one_dimensional_values(rng):
    x = np.array([0.0, 0.3, 0.5, 1.0])
    y = rng.normal(size=4)
    t = np.linspace(0, 1, 11)
    got = cubic_spline_jit(x, y, t)  # `gp.cubic_spline` compiled: op by op, ~60 programs
    assert got.shape == (11,)
    np.testing.assert_allclose(got, CubicSpline(x, y, bc_type="natural")(t), atol=1e-12)


@pytest.mark.parametrize("boundary", ["natural", "not-a-knot"])
def test_gradient_with_respect_to_knot_times(boundary, rng):
    """d/dx of the spline's values matches central finite differences (`f` and its
    gradient compiled once each: run op by op they compile a few hundred small programs)."""
    x = np.array([0.0, 0.21, 0.38, 0.64, 0.8, 1.0])
    y = rng.normal(size=(6, 2))
    t = np.linspace(0.0, 1.0, 41)

    @jax.jit
    def f(x):
        return (gp.cubic_spline(x, y, t, boundary=boundary) ** 2).sum()

    grad = np.asarray(jax.jit(jax.grad(f))(x))
    h = 1e-6
    for i in range(1, 5):
        e = np.zeros(6)
        e[i] = h
        fd = (f(x + e) - f(x - e)) / (2 * h)
        assert abs(grad[i] - fd) < 1e-5 * max(1.0, abs(fd))
