"""Tests of `resample` and `resample_many` (paper section 3, homogeneous re-sampling)."""

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.interpolate import CubicSpline, PPoly

import gesture_prims._resample as rs
from gesture_prims._errors import InputError
from gesture_prims._resample import resample, resample_many

BOUNDARIES = ("not-a-knot", "natural")


def _repetition(rng, n_frames, n_angles=4):
    """Irregular, strictly increasing frame times (s) and a random-walk angle path (deg)."""
    times = 3.0 + 0.02 * np.cumsum(rng.uniform(0.2, 1.8, n_frames))
    angles = 20.0 + np.cumsum(rng.normal(scale=5.0, size=(n_frames, n_angles)), axis=0)
    return times, angles


def _normalised(times):
    return (times - times[0]) / (times[-1] - times[0])


def _scipy_spline(times, angles, boundary):
    return CubicSpline(_normalised(times), angles, bc_type=boundary)


def _segment_lengths(spline, u):
    """Arc length of the SciPy spline between consecutive `u`, by adaptive quadrature.

    Break points at the knots and at every zero of an angle's velocity, where the
    speed is not smooth.
    """
    velocity = spline.derivative()
    breaks = [spline.x]
    for d in range(spline.c.shape[-1]):
        breaks.append(PPoly(spline.c[..., d], spline.x).derivative().roots(extrapolate=False))
    breaks = np.unique(np.concatenate(breaks))

    def speed(v):
        return np.linalg.norm(velocity(v))

    out = []
    for a, b in zip(u[:-1], u[1:], strict=True):
        inner = breaks[(breaks > a) & (breaks < b)]
        value, _ = quad(
            speed, a, b, points=inner if inner.size else None, limit=200, epsabs=0, epsrel=1e-12
        )
        out.append(value)
    return np.array(out)


# --- time spacing -------------------------------------------------------------------------


@pytest.mark.parametrize("boundary", BOUNDARIES)
def test_time_spacing_matches_scipy(boundary):
    rng = np.random.default_rng(1)
    n = 100
    for n_frames in [2, 3, 4, 5, *rng.integers(6, 81, size=6)]:
        times, angles = _repetition(rng, int(n_frames))
        samples, sample_times = resample(times, angles, n=n, boundary=boundary, return_times=True)
        expected = _scipy_spline(times, angles, boundary)(np.linspace(0.0, 1.0, n))
        assert samples.shape == (n, 4) and sample_times.shape == (n,)
        np.testing.assert_allclose(samples, expected, rtol=0, atol=1e-10)
        span = times[-1] - times[0]
        np.testing.assert_allclose(
            sample_times, times[0] + np.linspace(0.0, 1.0, n) * span, rtol=0, atol=1e-12
        )
        assert sample_times[0] == times[0] and sample_times[-1] == times[-1]
        np.testing.assert_array_equal(resample(times, angles, n=n, boundary=boundary), samples)


def test_default_is_not_a_knot_time_spacing():
    times, angles = _repetition(np.random.default_rng(2), 30)
    expected = CubicSpline(_normalised(times), angles)(np.linspace(0.0, 1.0, 100))
    np.testing.assert_allclose(resample(times, angles), expected, rtol=0, atol=1e-10)


# --- arc-length spacing -------------------------------------------------------------------


@pytest.mark.parametrize("boundary", BOUNDARIES)
def test_arclength_spacing_is_equidistant(boundary):
    rng = np.random.default_rng(3)
    n = 100
    for n_frames in [3, 9, 33, 64]:
        times, angles = _repetition(rng, n_frames)
        samples, sample_times = resample(
            times, angles, n=n, spacing="arclength", boundary=boundary, return_times=True
        )
        samples, sample_times = np.asarray(samples), np.asarray(sample_times)
        spline = _scipy_spline(times, angles, boundary)
        u = _normalised(sample_times)

        lengths = _segment_lengths(spline, u)
        spread = (lengths.max() - lengths.min()) / lengths.mean()
        assert spread < 1e-6, (n_frames, spread)

        # Each sample lies on the spline at its returned time.
        np.testing.assert_allclose(spline(u), samples, rtol=0, atol=1e-9)
        np.testing.assert_allclose(samples[0], angles[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(samples[-1], angles[-1], rtol=0, atol=1e-12)
        assert sample_times[0] == times[0] and sample_times[-1] == times[-1]
        assert np.all(np.diff(sample_times) > 0)


def test_arclength_single_angle_is_total_variation():
    """D = 1: the arc length is the total variation, the speed has kinks at every turn."""
    rng = np.random.default_rng(4)
    times, angles = _repetition(rng, 50, n_angles=1)
    samples, sample_times = resample(times, angles, spacing="arclength", return_times=True)
    spline = _scipy_spline(times, angles[:, 0], "not-a-knot")
    u = _normalised(np.asarray(sample_times))
    turns = spline.derivative().roots(extrapolate=False)
    points = np.sort(np.concatenate([u, turns]))
    variation = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(spline(points))))])
    lengths = np.diff(variation[np.searchsorted(points, u)])
    assert turns.size > 5
    assert (lengths.max() - lengths.min()) / lengths.mean() < 1e-8
    np.testing.assert_allclose(spline(u), np.asarray(samples)[:, 0], rtol=0, atol=1e-9)


def test_arclength_two_frames_is_the_straight_line():
    times = np.array([0.5, 1.7])
    angles = np.array([[0.0, 10.0, -5.0, 1.0], [30.0, -20.0, 5.0, 1.0]])
    samples, sample_times = resample(times, angles, spacing="arclength", return_times=True)
    weight = np.linspace(0.0, 1.0, 100)[:, None]
    np.testing.assert_allclose(samples, (1 - weight) * angles[0] + weight * angles[1], atol=1e-12)
    np.testing.assert_allclose(sample_times, np.linspace(0.5, 1.7, 100), atol=1e-12)


def test_arclength_slows_down_where_the_motion_is_slow():
    """Uniform in time, the samples crowd where the arm moves slowly; by arc length they don't."""
    times = np.linspace(0.0, 2.0, 41)
    angles = np.outer((times / 2.0) ** 3, [90.0, 10.0, -30.0, 0.0])
    by_time = np.asarray(resample(times, angles))
    by_length = np.asarray(resample(times, angles, spacing="arclength"))
    step_time = np.linalg.norm(np.diff(by_time, axis=0), axis=1)
    step_length = np.linalg.norm(np.diff(by_length, axis=0), axis=1)
    assert step_time.max() / step_time.min() > 100
    assert step_length.max() / step_length.min() < 1 + 1e-6


def test_arclength_rejects_a_repetition_that_does_not_move():
    times = np.linspace(0.0, 1.0, 12)
    still = np.tile([10.0, 20.0, 30.0, 40.0], (12, 1))
    np.testing.assert_allclose(resample(times, still), np.tile(still[0], (100, 1)))
    with pytest.raises(InputError, match="arc-length resampling is undefined.*does not move"):
        resample(times, still, spacing="arclength")
    moving = still + np.linspace(0.0, 1.0, 12)[:, None]
    # 6 repetitions, one of 100 frames: the batch shape of test_resample_many_rows_equal_resample
    # (8 rows of bucket 128), whose compiled program serves this call too
    long_times = np.linspace(0.0, 1.0, 100)
    long_moving = np.outer(long_times, [1.0, 2.0, 3.0, 4.0])
    with pytest.raises(InputError, match=r"angles_list\[1\].*does not move"):
        resample_many(
            [times, times] + [long_times] * 4,
            [moving, still] + [long_moving] * 4,
            spacing="arclength",
        )


def test_float32_inputs_stay_float32():
    times, angles = _repetition(np.random.default_rng(5), 20)
    out = resample(times.astype(np.float32), angles.astype(np.float32), spacing="arclength")
    assert out.dtype == np.float32
    reference = resample(times, angles, spacing="arclength")
    np.testing.assert_allclose(out, reference, rtol=0, atol=1e-2)


# --- compile control ----------------------------------------------------------------------


def test_one_compilation_serves_every_length_in_a_bucket():
    rng = np.random.default_rng(6)
    before = rs._resample_one._cache_size()
    for n_frames in range(20, 61):
        times, angles = _repetition(rng, n_frames, n_angles=3)
        resample(times, angles, n=37)
    assert rs._resample_one._cache_size() - before == 1  # the first call compiles, no other
    assert rs.bucket_size(2) == rs.bucket_size(64) == 64
    assert rs.bucket_size(65) == 128 and rs.bucket_size(128) == 128


def test_one_compilation_serves_batches_of_different_lengths():
    rng = np.random.default_rng(7)
    before = rs._resample_batch._cache_size()
    # 6 repetitions of bucket 128 (8 rows): the shape of test_resample_many_rows_equal_resample,
    # which this compilation serves too
    for longest in (65, 100, 128):
        reps = [_repetition(rng, t) for t in (longest, 7, 2, 3, 17, 64)]
        resample_many([r[0] for r in reps], [r[1] for r in reps])
    assert rs._resample_batch._cache_size() - before <= 1


# --- resample_many ------------------------------------------------------------------------


@pytest.mark.parametrize("spacing", ["time", "arclength"])
def test_resample_many_rows_equal_resample(spacing):
    rng = np.random.default_rng(8)
    lengths = [2, 3, 17, 64, 65, 120]  # buckets 64 and 128, all padded to 128
    reps = [_repetition(rng, t) for t in lengths]
    samples, sample_times = resample_many(
        [r[0] for r in reps], [r[1] for r in reps], spacing=spacing, return_times=True
    )
    assert samples.shape == (len(lengths), 100, 4) and sample_times.shape == (len(lengths), 100)
    for r, (times, angles) in enumerate(reps):
        one, one_times = resample(times, angles, spacing=spacing, return_times=True)
        # Batched and single kernels round differently in the last bit of u, which the
        # path speed (thousands of degrees per unit u here) turns into ~1e-13 relative.
        scale = np.abs(angles).max()
        np.testing.assert_allclose(samples[r], one, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(sample_times[r], one_times, rtol=0, atol=1e-12 * times[-1])
    only = resample_many([r[0] for r in reps], [r[1] for r in reps], spacing=spacing)
    np.testing.assert_array_equal(only, samples)


# --- bad input ----------------------------------------------------------------------------

_T = np.linspace(0.0, 1.0, 6)
_A = np.arange(24.0).reshape(6, 4)


def _with(array, index, value):
    out = np.array(array, dtype=float)
    out[index] = value
    return out


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"angles": _with(_A, (2, 1), np.nan)}, r"angles: 1 value\(s\) are NaN or infinite"),
        ({"times": _with(_T, 4, np.inf)}, r"times: 1 value\(s\) are NaN or infinite"),
        ({"times": _with(_T, 3, _T[2])}, r"times: expected strictly increasing.*times\[3\]"),
        ({"times": _T[::-1].copy()}, r"times: expected strictly increasing.*times\[1\]"),
        ({"angles": _A[:5]}, r"angles: expected one row per frame time, shape \(6, D\)"),
        ({"angles": _A[:, 0]}, r"angles: expected shape \(T, D\)"),
        ({"angles": _A[None]}, r"angles: expected shape \(T, D\)"),
        ({"times": _T[:, None]}, r"times: expected shape \(T,\)"),
        ({"angles": np.zeros((6, 0))}, r"angles: expected at least one angle"),
        ({"times": _T[:1], "angles": _A[:1]}, r"times: expected at least T = 2 frames"),
        ({"times": np.array(["a"] * 6)}, r"times: expected a real array"),
        ({"n": 1}, r"n: expected at least 2 samples"),
        ({"n": 2.5}, r"n: expected an integer"),
        ({"n": True}, r"n: expected an integer"),
        ({"spacing": "uniform"}, r"spacing: expected one of \('time', 'arclength'\)"),
        ({"boundary": "clamped"}, r"boundary: expected one of"),
    ],
)
@pytest.mark.unchecked
def test_bad_input_raises(kwargs, match):
    args = {"times": _T, "angles": _A, **kwargs}
    with pytest.raises(InputError, match=match) as info:
        resample(**args)
    assert isinstance(info.value, InputError)


@pytest.mark.unchecked
def test_resample_many_bad_input_names_the_repetition():
    times, angles = [_T, _T], [_A, _A]
    with pytest.raises(InputError, match=r"times_list\[1\]: expected strictly increasing"):
        resample_many([_T, _with(_T, 2, 0.0)], angles)
    with pytest.raises(InputError, match=r"angles_list\[0\]: .*NaN"):
        resample_many(times, [_with(_A, 0, np.nan), _A])
    with pytest.raises(InputError, match=r"angles_list\[1\]: expected D = 4 angles"):
        resample_many(times, [_A, _A[:, :3]])
    with pytest.raises(InputError, match=r"angles_list: expected one angle array per times"):
        resample_many(times, [_A])
    with pytest.raises(InputError, match=r"times_list: expected at least one repetition"):
        resample_many([], [])
    with pytest.raises(InputError, match=r"spacing: expected one of"):
        resample_many(times, angles, spacing="velocity")
    with pytest.raises(InputError, match=r"n: expected an integer"):
        resample_many(times, angles, n=np.float64(10))
