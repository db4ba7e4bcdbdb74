"""Every public name, driven with the inputs people get wrong (issue 15).

Each row of `CASES` is one bad input to one public function or class: it must raise
`gp.InputError` (not a bare `ValueError`, which a deep JAX error also is) with a message
that names the argument. Where a bad-looking input has a correct answer (no
primitives, an empty batch, a batch of means), the `test_works_*` tests compare it with
plain NumPy/SciPy. `test_every_public_name_is_driven` fails when a public name is added
without a row here (or an entry in `NOT_DRIVEN` saying why it takes no input).

Inputs are tiny and share shapes (N = 12 samples, D = 4 angles, R = 6 repetitions),
and almost every row raises before any JAX call, so the file runs in seconds.
"""

import functools
import inspect
import re
import types

import numpy as np
import pytest
import scipy.interpolate
from hypothesis import given, settings
from hypothesis import strategies as st

import gesture_prims as gp
from gesture_prims import ingest, io, kinematics, recognition

N, D, R = 12, 4, 6
MODULES = {
    "gp": gp,
    "kinematics": kinematics,
    "io": io,
    "ingest": ingest,
    "recognition": recognition,
}


@functools.cache
def data() -> types.SimpleNamespace:
    """Small valid inputs, computed once."""
    rng = np.random.default_rng(15)
    x = np.cumsum(rng.normal(size=(R, N, D)), axis=1) * 5.0
    stats = gp.trajectory_stats(x)
    mean, cov = np.asarray(stats.mean), np.asarray(stats.cov)
    beta = np.asarray(gp.density_weights(cov))
    t = np.linspace(0.0, 2.0, 40)
    # one arm in a T-frame recording: shoulder fixed, elbow and wrist swinging
    a = np.linspace(0, np.pi, 8)
    shoulder = np.zeros((8, 3))
    elbow = np.stack([np.cos(a), np.sin(a), np.ones(8)], -1) * 30.0
    wrist = elbow + np.stack([np.ones(8), np.zeros(8), np.sin(a) + 2.0], -1) * 10.0
    not_psd = np.stack([cov, cov])
    not_psd[0, 5] = np.diag([1.0, 2.0, -3.0, 4.0])
    return types.SimpleNamespace(
        x=x,
        mean=mean,
        cov=cov,
        beta=beta,
        not_psd=not_psd,
        grid=np.linspace(0, 1, N),
        times=t,
        angles=np.stack([np.sin(3 * t) * 40 + k for k in range(D)], -1),
        eye=np.eye(3),
        shoulder=shoulder,
        elbow=elbow,
        wrist=wrist,
        rot8=np.broadcast_to(np.eye(3), (8, 3, 3)).copy(),
    )


def case(name: str, what: str, call, match: str, xfail: str | None = None):
    """One row: `call(d)` with `d = data()` must raise `InputError` matching `match`."""
    marks = [pytest.mark.xfail(strict=True, reason=xfail)] if xfail else []
    return pytest.param(name, call, match, id=f"{name}-{what}", marks=marks)


def _not_bvh():
    return "not a BvhMotion"


def _text_file(tmp, name, text):
    path = tmp / name
    path.write_text(text)
    return path


def _garbage_recording(tmp):
    """A recording folder whose raw.bin is 135 bytes of text, none of it a record."""
    folder = tmp / "garbage"
    folder.mkdir()
    (folder / "meta.json").write_text(
        '{"format": "ascii", "stations": [1, 2, 3, 4], "output_items": [2, 11, 1], "units": "cm"}'
    )
    (folder / "raw.bin").write_bytes(b"hello world, not a record\r\n" * 5)
    return folder


NAN = float("nan")
INF = float("inf")

CASES = [
    # -- gp: statistics and density -------------------------------------------------------
    case(
        "trajectory_stats",
        "N=0",
        lambda d: gp.trajectory_stats(np.zeros((R, 0, D))),
        r"X: .*N >= 1",
    ),
    case(
        "trajectory_stats",
        "D=0",
        lambda d: gp.trajectory_stats(np.zeros((R, N, 0))),
        r"X: .*D >= 1",
    ),
    case("trajectory_stats", "rank-2", lambda d: gp.trajectory_stats(d.mean), r"X: expected shape"),
    case("trajectory_stats", "scalar", lambda d: gp.trajectory_stats(1.0), r"X: expected shape"),
    case(
        "trajectory_stats",
        "NaN",
        lambda d: gp.trajectory_stats(np.where(np.arange(N)[None, :, None] == 3, NAN, d.x)),
        r"X: .*NaN or infinite",
    ),
    case(
        "trajectory_stats",
        "inf",
        lambda d: gp.trajectory_stats(d.x + np.where(np.arange(D) == 1, INF, 0.0)),
        r"X: .*NaN or infinite",
    ),
    case("trajectory_stats", "bool", lambda d: gp.trajectory_stats(d.x > 0), r"X: .*dtype bool"),
    case(
        "trajectory_stats",
        "str",
        lambda d: gp.trajectory_stats(np.full((R, N, D), "a")),
        r"X: .*dtype",
    ),
    case(
        "trajectory_stats",
        "complex",
        lambda d: gp.trajectory_stats(d.x + 1j),
        r"X: .*dtype complex",
    ),
    case(
        "trajectory_stats",
        "ragged",
        lambda d: gp.trajectory_stats([[[1.0]], [[1.0, 2.0]]]),
        r"X: expected an array",
    ),
    case(
        "trajectory_stats",
        "one-repetition",
        lambda d: gp.trajectory_stats(d.x[:1]),
        r"X: 1 repetition",
    ),
    case("trajectory_stats", "singular", lambda d: gp.trajectory_stats(d.x[:3]), r"singular"),
    case(
        "trajectory_stats",
        "allow_singular-str",
        lambda d: gp.trajectory_stats(d.x, allow_singular="yes"),
        r"allow_singular: expected",
    ),
    case(
        "trajectory_stats",
        "period-length",
        lambda d: gp.trajectory_stats(d.x, period=(360,)),
        r"period: expected 4 entries",
    ),
    case(
        "trajectory_stats",
        "period-negative",
        lambda d: gp.trajectory_stats(d.x, period=(None, None, -360, None)),
        r"period\[2\]",
    ),
    case(
        "trajectory_stats",
        "period-bool",
        lambda d: gp.trajectory_stats(d.x, period=(None, True, None, None)),
        r"period\[1\]",
    ),
    case(
        "density_weights",
        "eps-array",
        lambda d: gp.density_weights(d.cov, eps=np.array([1e-9, 1e-9])),
        r"eps: expected",
    ),
    case(
        "density_weights",
        "eps-inf",
        lambda d: gp.density_weights(d.cov, eps=INF),
        r"eps: expected a finite number",
    ),
    case(
        "density_weights", "eps-nan", lambda d: gp.density_weights(d.cov, eps=NAN), r"eps: expected"
    ),
    case(
        "density_weights",
        "eps-negative",
        lambda d: gp.density_weights(d.cov, eps=-1e-9),
        r"eps: expected .*>= 0",
    ),
    case(
        "density_weights",
        "eps-str",
        lambda d: gp.density_weights(d.cov, eps="1e-9"),
        r"eps: expected",
    ),
    case(
        "density_weights",
        "eps-bool",
        lambda d: gp.density_weights(d.cov, eps=True),
        r"eps: expected",
    ),
    case(
        "density_weights",
        "kind",
        lambda d: gp.density_weights(d.cov, kind="full"),
        r"kind: expected",
    ),
    case(
        "density_weights",
        "not-psd",
        lambda d: gp.density_weights(d.not_psd),
        r"cov: expected positive semi-definite.*\(0, 5\)",
    ),
    case(
        "density_weights",
        "not-psd-diag",
        lambda d: gp.density_weights(d.not_psd, kind="diag"),
        r"cov: expected positive semi-definite",
    ),
    case(
        "density_weights",
        "not-symmetric",
        lambda d: gp.density_weights(d.cov + np.triu(np.ones((D, D)), 1)),
        r"cov: expected symmetric",
    ),
    case(
        "density_weights",
        "not-square",
        lambda d: gp.density_weights(d.cov[..., :3]),
        r"cov: expected shape",
    ),
    case(
        "density_weights",
        "rank-2",
        lambda d: gp.density_weights(d.cov[0, 0]),
        r"cov: expected shape",
    ),
    case("density_weights", "NaN", lambda d: gp.density_weights(d.cov * np.nan), r"cov: .*NaN"),
    case(
        "density_weights",
        "D=0",
        lambda d: gp.density_weights(np.zeros((N, 0, 0))),
        r"cov: expected shape .*D >= 1",
    ),
    # -- gp: find_primitives -------------------------------------------------------------------
    case(
        "find_primitives",
        "n_primitives-bool",
        lambda d: gp.find_primitives(d.mean, d.beta, n_primitives=True),
        r"n_primitives: expected an integer",
    ),
    case(
        "find_primitives",
        "n_primitives-float",
        lambda d: gp.find_primitives(d.mean, d.beta, n_primitives=2.5),
        r"n_primitives: expected an integer",
    ),
    case(
        "find_primitives",
        "n_primitives-str",
        lambda d: gp.find_primitives(d.mean, d.beta, n_primitives="3"),
        r"n_primitives: expected an integer",
    ),
    case(
        "find_primitives",
        "n_primitives-0",
        lambda d: gp.find_primitives(d.mean, d.beta, n_primitives=0),
        r"n_primitives: .*from 1 to 10",
    ),
    case(
        "find_primitives",
        "n_primitives-N-1",
        lambda d: gp.find_primitives(d.mean, d.beta, n_primitives=N - 1),
        r"n_primitives: .*from 1 to 10",
    ),
    case(
        "find_primitives",
        "threshold-str",
        lambda d: gp.find_primitives(d.mean, d.beta, n_primitives=3, threshold="1"),
        r"threshold: expected",
    ),
    case(
        "find_primitives",
        "threshold-inf",
        lambda d: gp.find_primitives(d.mean, d.beta, n_primitives=3, threshold=INF),
        r"threshold: expected",
    ),
    case(
        "find_primitives",
        "threshold-nan",
        lambda d: gp.find_primitives(d.mean, d.beta, n_primitives=3, threshold=NAN),
        r"threshold: expected",
    ),
    case(
        "find_primitives",
        "threshold-bool",
        lambda d: gp.find_primitives(d.mean, d.beta, n_primitives=3, threshold=True),
        r"threshold: expected",
    ),
    case(
        "find_primitives",
        "method",
        lambda d: gp.find_primitives(d.mean, d.beta, n_primitives=3, method="best"),
        r"method: expected",
    ),
    case(
        "find_primitives",
        "boundary",
        lambda d: gp.find_primitives(d.mean, d.beta, n_primitives=3, boundary="clamped"),
        r"boundary: expected",
    ),
    case(
        "find_primitives",
        "weights-sum",
        lambda d: gp.find_primitives(d.mean, d.beta, n_primitives=3, weights=(0.3,) * 4),
        r"weights: must sum",
    ),
    case(
        "find_primitives",
        "weights-length",
        lambda d: gp.find_primitives(d.mean, d.beta, n_primitives=3, weights=(1.0,)),
        r"weights: expected 4",
    ),
    case(
        "find_primitives",
        "weights-str",
        lambda d: gp.find_primitives(d.mean, d.beta, n_primitives=3, weights="even"),
        r"weights: expected",
    ),
    case(
        "find_primitives",
        "weights-nan",
        lambda d: gp.find_primitives(
            d.mean, d.beta, n_primitives=3, weights=(NAN, 0.5, 0.25, 0.25)
        ),
        r"weights: expected finite",
    ),
    case(
        "find_primitives",
        "mean-NaN",
        lambda d: gp.find_primitives(
            np.where(d.grid[:, None] > 0.5, NAN, d.mean), d.beta, n_primitives=3
        ),
        r"mean: .*NaN",
    ),
    case(
        "find_primitives",
        "mean-scalar",
        lambda d: gp.find_primitives(1.0, 1.0, n_primitives=3),
        r"mean: expected shape",
    ),
    case(
        "find_primitives",
        "mean-N=3",
        lambda d: gp.find_primitives(d.mean[:3], d.beta[:3], n_primitives=1),
        r"mean: .*N = 4",
    ),
    case(
        "find_primitives",
        "mean-D=0",
        lambda d: gp.find_primitives(np.zeros((N, 0)), np.zeros((N, 0)), n_primitives=3),
        r"mean: .*D >= 1",
    ),
    case(
        "find_primitives",
        "beta-shape",
        lambda d: gp.find_primitives(d.mean, d.beta[:, :3], n_primitives=3),
        r"beta: expected the shape",
    ),
    case(
        "find_primitives",
        "beta-negative",
        lambda d: gp.find_primitives(d.mean, -d.beta, n_primitives=3),
        r"beta: expected a non-negative",
    ),
    case(
        "find_primitives",
        "beta-bool",
        lambda d: gp.find_primitives(d.mean, d.beta > 0, n_primitives=3),
        r"beta: .*dtype bool",
    ),
    case(
        "find_primitives",
        "solver",
        lambda d: gp.find_primitives(
            d.mean, d.beta, n_primitives=3, method=gp.Gradient(solver="newton")
        ),
        r"solver: expected",
    ),
    case(
        "find_primitives",
        "method-object-bad",
        lambda d: gp.find_primitives(d.mean, d.beta, n_primitives=3, method=gp.Greedy),
        r"method: expected one of \('greedy', 'local', 'gradient', 'exhaustive'\) or a method",
    ),
    case(
        "find_primitives_sharded",
        "n_primitives-0",
        lambda d: gp.find_primitives_sharded(d.mean, d.beta, n_primitives=0),
        r"n_primitives: expected",
    ),
    case(
        "find_primitives_sharded",
        "method-unknown",
        lambda d: gp.find_primitives_sharded(d.mean, d.beta, n_primitives=2, method="best"),
        r"method: expected one of",
    ),
    case("Local", "tolerance-negative", lambda d: gp.Local(tolerance=-1.0), r"tolerance: expected"),
    case("Local", "tolerance-nan", lambda d: gp.Local(tolerance=NAN), r"tolerance: expected"),
    case("Exhaustive", "max_subsets-0", lambda d: gp.Exhaustive(max_subsets=0), r"max_subsets: "),
    case(
        "find_primitives",
        "exhaustive-over-max_subsets",
        lambda d: gp.find_primitives(
            d.mean, d.beta, n_primitives=2, method=gp.Exhaustive(max_subsets=10)
        ),
        r"exceed the limit of 10 \(Exhaustive\(max_subsets=...\)\)",
    ),
    case(
        "find_primitives",
        "exhaustive-too-big",
        lambda d: gp.find_primitives(
            np.zeros((400, D)), np.ones((400, D)), n_primitives=9, method="exhaustive"
        ),
        r"exhaustive",
    ),
    case("Gradient", "solver", lambda d: gp.Gradient(solver="newton"), r"solver: expected"),
    case("Gradient", "n_starts-0", lambda d: gp.Gradient(n_starts=0), r"n_starts: expected"),
    case("Gradient", "n_starts-bool", lambda d: gp.Gradient(n_starts=True), r"n_starts: expected"),
    case("Gradient", "seed-float", lambda d: gp.Gradient(seed=1.5), r"seed: expected an integer"),
    case("Gradient", "rtol-negative", lambda d: gp.Gradient(rtol=-1.0), r"rtol: expected"),
    case("Gradient", "rtol-nan", lambda d: gp.Gradient(rtol=NAN), r"rtol: expected"),
    case("Gradient", "tolerances-0", lambda d: gp.Gradient(rtol=0.0, atol=0.0), r"rtol, atol"),
    case("Gradient", "race_steps", lambda d: gp.Gradient(race_steps=500), r"race_steps: expected"),
    case("solver_message", "negative", lambda d: gp.solver_message(-1), r"code: expected"),
    case("solver_message", "too-big", lambda d: gp.solver_message(10_000), r"code: expected"),
    case("solver_message", "str", lambda d: gp.solver_message("0"), r"code: expected an integer"),
    case("solver_message", "bool", lambda d: gp.solver_message(True), r"code: expected an integer"),
    # -- gp: reconstruction and criterion ------------------------------------------------------
    case(
        "reconstruct",
        "times-scalar",
        lambda d: gp.reconstruct(d.mean, 0.5),
        r"times: expected shape",
    ),
    case(
        "reconstruct",
        "times-batch-shape",
        lambda d: gp.reconstruct(d.mean, np.full((2, 3), 0.5)),
        r"times: expected shape",
    ),
    case(
        "reconstruct",
        "times-outside",
        lambda d: gp.reconstruct(d.mean, np.array([0.5, 1.0])),
        r"times: .*inside \(0, 1\)",
    ),
    case(
        "reconstruct",
        "times-inf",
        lambda d: gp.reconstruct(d.mean, np.array([0.5, INF])),
        r"times: infinite",
    ),
    case(
        "reconstruct",
        "times-duplicate",
        lambda d: gp.reconstruct(d.mean, np.array([0.3, 0.3])),
        r"times: two primitives share one time",
    ),
    case(
        "reconstruct",
        "times-str",
        lambda d: gp.reconstruct(d.mean, np.array(["0.5"])),
        r"times: .*dtype",
    ),
    case(
        "reconstruct",
        "boundary",
        lambda d: gp.reconstruct(d.mean, np.array([0.5]), "periodic"),
        r"boundary: expected",
    ),
    case(
        "reconstruct",
        "mean-N=3",
        lambda d: gp.reconstruct(d.mean[:3], np.array([0.5])),
        r"mean: .*N = 4",
    ),
    case(
        "reconstruct",
        "mean-rank-1",
        lambda d: gp.reconstruct(d.mean[:, 0], np.array([0.5])),
        r"mean: expected shape",
    ),
    case("mean_curve", "t-scalar", lambda d: gp.mean_curve(d.mean, 0.5), r"t: expected shape"),
    case(
        "mean_curve",
        "t-2d",
        lambda d: gp.mean_curve(d.mean, np.full((2, 2), 0.5)),
        r"t: expected shape \(P,\)",
    ),
    case("mean_curve", "t-NaN", lambda d: gp.mean_curve(d.mean, np.array([NAN])), r"t: .*NaN"),
    case(
        "mean_curve",
        "mean-rank-1",
        lambda d: gp.mean_curve(d.mean[:, 0], d.grid),
        r"mean: expected shape",
    ),
    case("mean_curve", "mean-N=1", lambda d: gp.mean_curve(d.mean[:1], d.grid), r"mean: .*N >= 2"),
    case("sample_grid", "n=1", lambda d: gp.sample_grid(1), r"n: expected an integer >= 2"),
    case("sample_grid", "n=0", lambda d: gp.sample_grid(0), r"n: expected an integer >= 2"),
    case("sample_grid", "n-bool", lambda d: gp.sample_grid(True), r"n: expected an integer"),
    case("sample_grid", "n-float", lambda d: gp.sample_grid(12.0), r"n: expected an integer"),
    case(
        "sample_grid",
        "dtype-int",
        lambda d: gp.sample_grid(12, np.int32),
        r"dtype: expected a floating dtype",
    ),
    case(
        "cubic_spline",
        "one-knot",
        lambda d: gp.cubic_spline([0.0], [[1.0]], d.grid),
        r"x: expected at least 2 knots",
    ),
    case(
        "cubic_spline",
        "boundary",
        lambda d: gp.cubic_spline(d.grid, d.mean, d.grid, boundary="foo"),
        r"boundary: expected",
    ),
    case(
        "cubic_spline",
        "unsorted",
        lambda d: gp.cubic_spline(d.grid[::-1], d.mean, d.grid),
        r"x: expected strictly increasing knot times, got a decrease at index 1",
    ),
    case(
        "cubic_spline",
        "duplicate",
        lambda d: gp.cubic_spline(np.r_[0.0, 0.2, 0.2, 1.0], d.mean[:4], d.grid),
        r"x: expected strictly increasing knot times, got a repeat at index 2",
    ),
    case(
        "cubic_spline",
        "n_knots-too-many",
        lambda d: gp.cubic_spline(d.grid, d.mean, d.grid, n_knots=N + 1),
        r"n_knots: .*from 2 to",
    ),
    case(
        "cubic_spline",
        "n_knots-1",
        lambda d: gp.cubic_spline(d.grid, d.mean, d.grid, n_knots=1),
        r"n_knots: .*from 2 to",
    ),
    case(
        "cubic_spline",
        "n_knots-bool",
        lambda d: gp.cubic_spline(d.grid, d.mean, d.grid, n_knots=True),
        r"n_knots: expected",
    ),
    case(
        "cubic_spline",
        "y-rows",
        lambda d: gp.cubic_spline(d.grid, d.mean[:5], d.grid),
        r"y: expected one row per knot",
    ),
    case(
        "cubic_spline",
        "y-rank-3",
        lambda d: gp.cubic_spline(d.grid, d.cov, d.grid),
        r"y: expected knot values",
    ),
    case(
        "cubic_spline",
        "y-NaN",
        lambda d: gp.cubic_spline(d.grid, d.mean * NAN, d.grid),
        r"y: .*NaN",
    ),
    case(
        "cubic_spline",
        "x-2d",
        lambda d: gp.cubic_spline(d.mean, d.mean, d.grid),
        r"x: expected knot times of shape \(M,\)",
    ),
    case(
        "cubic_spline",
        "t-scalar",
        lambda d: gp.cubic_spline(d.grid, d.mean, 0.5),
        r"t: expected shape",
    ),
    case(
        "cubic_spline",
        "t-inf",
        lambda d: gp.cubic_spline(d.grid, d.mean, np.r_[0.5, INF]),
        r"t: .*NaN or infinite",
    ),
    case(
        "criterion",
        "shapes",
        lambda d: gp.criterion(d.mean, d.mean[:5], d.beta),
        r"mean, recon, beta: expected one shape",
    ),
    case(
        "criterion",
        "weights",
        lambda d: gp.criterion(d.mean, d.mean, d.beta, (0.5,) * 4),
        r"weights: must sum",
    ),
    case(
        "criterion",
        "recon-NaN",
        lambda d: gp.criterion(d.mean, d.mean * NAN, d.beta),
        r"recon: .*NaN",
    ),
    case(
        "total_error",
        "beta-rank-1",
        lambda d: gp.total_error(d.mean, d.mean, d.beta[:, 0]),
        r"beta: expected shape",
    ),
    case(
        "total_error",
        "mean-str",
        lambda d: gp.total_error("mean", d.mean, d.beta),
        r"mean: .*dtype",
    ),
    # -- gp: resampling and segmentation ------------------------------------------------------
    case(
        "resample",
        "times-unsorted",
        lambda d: gp.resample(d.times[::-1], d.angles),
        r"times: expected strictly increasing",
    ),
    case(
        "resample",
        "times-duplicate",
        lambda d: gp.resample(np.r_[0.0, 1.0, 1.0, 2.0], d.angles[:4]),
        r"times: expected strictly increasing",
    ),
    case(
        "resample", "times-scalar", lambda d: gp.resample(1.0, d.angles), r"times: expected shape"
    ),
    case("resample", "times-NaN", lambda d: gp.resample(d.times * NAN, d.angles), r"times: .*NaN"),
    case("resample", "T=1", lambda d: gp.resample(d.times[:1], d.angles[:1]), r"T = 2"),
    case(
        "resample",
        "angles-rows",
        lambda d: gp.resample(d.times, d.angles[:5]),
        r"angles: expected one row per frame",
    ),
    case(
        "resample",
        "angles-D=0",
        lambda d: gp.resample(d.times, d.angles[:, :0]),
        r"angles: expected at least one angle",
    ),
    case(
        "resample",
        "angles-bool",
        lambda d: gp.resample(d.times, d.angles > 0),
        r"angles: .*dtype bool",
    ),
    case("resample", "n=1", lambda d: gp.resample(d.times, d.angles, n=1), r"n: expected at least"),
    case("resample", "n-bool", lambda d: gp.resample(d.times, d.angles, n=True), r"n: expected"),
    case("resample", "n-float", lambda d: gp.resample(d.times, d.angles, n=10.0), r"n: expected"),
    case(
        "resample",
        "spacing",
        lambda d: gp.resample(d.times, d.angles, spacing="path"),
        r"spacing: expected",
    ),
    case(
        "resample",
        "boundary",
        lambda d: gp.resample(d.times, d.angles, boundary="x"),
        r"boundary: expected",
    ),
    case(
        "resample_many",
        "empty",
        lambda d: gp.resample_many([], []),
        r"times_list: expected at least one",
    ),
    case(
        "resample_many",
        "lengths",
        lambda d: gp.resample_many([d.times], []),
        r"angles_list: expected one angle array per times array",
    ),
    case(
        "resample_many",
        "D-mismatch",
        lambda d: gp.resample_many([d.times, d.times], [d.angles, d.angles[:, :2]]),
        r"angles_list\[1\]: expected D = 4",
    ),
    case(
        "resample_many",
        "not-a-list",
        lambda d: gp.resample_many(5, 5),
        r"times_list: expected a sequence",
    ),
    case(
        "resample_many",
        "unsorted",
        lambda d: gp.resample_many([d.times, d.times[::-1]], [d.angles, d.angles]),
        r"times_list\[1\]: expected strictly increasing",
    ),
    case(
        "segment_gestures",
        "times-unsorted",
        lambda d: gp.segment_gestures(d.times[::-1], d.angles),
        r"times: ",
    ),
    case(
        "segment_gestures",
        "angles-D=3",
        lambda d: gp.segment_gestures(d.times, d.angles[:, :3]),
        r"angles: expected shape",
    ),
    case(
        "segment_gestures",
        "rows",
        lambda d: gp.segment_gestures(d.times, d.angles[:9]),
        r"angles: expected one row per frame",
    ),
    case(
        "segment_gestures",
        "NaN",
        lambda d: gp.segment_gestures(d.times, d.angles * NAN),
        r"angles: .*NaN",
    ),
    case(
        "segment_gestures",
        "unknown-override",
        lambda d: gp.segment_gestures(d.times, d.angles, start_sped=50.0),
        r"unknown parameter",
    ),
    case(
        "segment_gestures",
        "params-type",
        lambda d: gp.segment_gestures(d.times, d.angles, params={"start_speed": 5}),
        r"params: expected a SegmentParams",
    ),
    case(
        "split_repetitions",
        "segments-shape",
        lambda d: gp.split_repetitions(d.times, d.angles, np.array([1, 5, 9])),
        r"segments: expected shape \(M, 2\)",
    ),
    case(
        "split_repetitions",
        "segments-range",
        lambda d: gp.split_repetitions(d.times, d.angles, [[30, 45]]),
        r"segments\[0\]: expected",
    ),
    case(
        "split_repetitions",
        "segments-float",
        lambda d: gp.split_repetitions(d.times, d.angles, [[0.5, 9.0]]),
        r"segments: expected integer frame indices",
    ),
    case(
        "split_repetitions",
        "n=1",
        lambda d: gp.split_repetitions(d.times, d.angles, [[0, 9]], n=1),
        r"n: expected",
    ),
    case(
        "SegmentParams",
        "negative",
        lambda d: gp.SegmentParams(start_speed=-1.0),
        r"start_speed: expected a finite number >= 0",
    ),
    case("SegmentParams", "nan", lambda d: gp.SegmentParams(rest_band=NAN), r"rest_band: expected"),
    case("SegmentParams", "str", lambda d: gp.SegmentParams(pad_s="0.1"), r"pad_s: expected"),
    case(
        "SegmentParams",
        "hysteresis",
        lambda d: gp.SegmentParams(stop_speed=99.0),
        r"stop_speed: expected at most start_speed",
    ),
    case(
        "SegmentParams",
        "bool-field",
        lambda d: gp.SegmentParams(drop_cut_end="yes"),
        r"drop_cut_end: expected True or False",
    ),
    case(
        "SegmentParams",
        "quantile",
        lambda d: gp.SegmentParams(noise_quantile=2.0),
        r"noise_quantile: expected a quantile",
    ),
    # -- kinematics ---------------------------------------------------------------------------
    case(
        "arm_angles",
        "shape",
        lambda d: kinematics.arm_angles(d.eye, d.shoulder[:, :2], d.elbow, d.wrist),
        r"shoulder: expected",
    ),
    case(
        "arm_angles",
        "frames",
        lambda d: kinematics.arm_angles(d.eye, d.shoulder, d.elbow[:5], d.wrist),
        r"elbow: expected 8",
    ),
    case(
        "arm_angles",
        "T=0",
        lambda d: kinematics.arm_angles(
            d.eye, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3))
        ),
        r"shoulder: .*one frame",
    ),
    case(
        "arm_angles",
        "bool",
        lambda d: kinematics.arm_angles(d.eye, d.shoulder > 0, d.elbow, d.wrist),
        r"shoulder: .*dtype bool",
    ),
    case(
        "arm_angles",
        "str",
        lambda d: kinematics.arm_angles(d.eye, np.full((8, 3), "x"), d.elbow, d.wrist),
        r"shoulder: .*dtype",
    ),
    case(
        "arm_angles",
        "NaN",
        lambda d: kinematics.arm_angles(d.eye, d.shoulder, d.elbow * NAN, d.wrist),
        r"elbow: NaN",
    ),
    case(
        "arm_angles",
        "not-rotation",
        lambda d: kinematics.arm_angles(2 * d.eye, d.shoulder, d.elbow, d.wrist),
        r"torso_rot: not rotation",
    ),
    case(
        "arm_angles",
        "coincident",
        lambda d: kinematics.arm_angles(d.eye, d.shoulder, d.shoulder, d.wrist),
        r"shoulder->elbow: zero-length",
    ),
    case(
        "arm_angles",
        "twist_axis",
        lambda d: kinematics.arm_angles(
            d.eye, d.shoulder, d.elbow, d.wrist, upper_arm_rot=d.rot8, twist_axis=3
        ),
        r"twist_axis: expected an integer from 0 to 2",
    ),
    case(
        "arm_angles",
        "mirror",
        lambda d: kinematics.arm_angles(d.eye, d.shoulder, d.elbow, d.wrist, mirror="left"),
        r"mirror: expected True or False",
    ),
    case(
        "arm_angles",
        "min_flexion",
        lambda d: kinematics.arm_angles(d.eye, d.shoulder, d.elbow, d.wrist, min_flexion=-1.0),
        r"min_flexion: expected",
    ),
    case(
        "arm_positions",
        "angles-shape",
        lambda d: kinematics.arm_positions(np.zeros((8, 3)), d.eye, d.shoulder, 30.0, 28.0),
        r"angles: expected shape \(T, 4\)",
    ),
    case(
        "arm_positions",
        "angles-NaN",
        lambda d: kinematics.arm_positions(np.full((8, 4), NAN), d.eye, d.shoulder, 30.0, 28.0),
        r"angles: .*NaN",
    ),
    case(
        "arm_positions",
        "upper_len-0",
        lambda d: kinematics.arm_positions(np.zeros((8, 4)), d.eye, d.shoulder, 0.0, 28.0),
        r"upper_len: expected .*> 0",
    ),
    case(
        "arm_positions",
        "fore_len-array",
        lambda d: kinematics.arm_positions(np.zeros((8, 4)), d.eye, d.shoulder, 30.0, np.ones(8)),
        r"fore_len: expected",
    ),
    case(
        "arm_positions",
        "rows",
        lambda d: kinematics.arm_positions(np.zeros((5, 4)), d.eye, d.shoulder, 30.0, 28.0),
        r"shoulder: expected 5 frames",
    ),
    case(
        "leg_angles",
        "shape",
        lambda d: kinematics.leg_angles(d.eye, d.shoulder.T, d.elbow, d.wrist),
        r"hip: expected",
    ),
    case(
        "leg_angles",
        "mirror",
        lambda d: kinematics.leg_angles(d.eye, d.shoulder, d.elbow, d.wrist, mirror=1),
        r"mirror: expected True or False",
    ),
    case(
        "torso_frame_from_joints",
        "shape",
        lambda d: kinematics.torso_frame_from_joints(d.shoulder, d.elbow, d.wrist, np.zeros(3)),
        r"shoulder_right: expected",
    ),
    case(
        "torso_frame_from_joints",
        "coincident",
        lambda d: kinematics.torso_frame_from_joints(d.shoulder, d.shoulder, d.elbow, d.wrist),
        r"spine->neck: zero-length",
    ),
    case(
        "segment_lengths",
        "T=0",
        lambda d: kinematics.segment_lengths(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3))),
        r"shoulder: .*one frame",
    ),
    case(
        "segment_lengths",
        "frames",
        lambda d: kinematics.segment_lengths(d.shoulder, d.elbow, d.wrist[:3]),
        r"wrist: expected 8 frames",
    ),
    case(
        "rotvec_matrix",
        "shape",
        lambda d: kinematics.rotvec_matrix(np.zeros((5, 2))),
        r"rotvec: expected rotation vectors",
    ),
    case(
        "rotvec_matrix",
        "NaN",
        lambda d: kinematics.rotvec_matrix(np.full(3, NAN)),
        r"rotvec: .*NaN",
    ),
    case("rotvec_matrix", "str", lambda d: kinematics.rotvec_matrix("x"), r"rotvec: .*dtype"),
    case(
        "swing_matrix",
        "shapes",
        lambda d: kinematics.swing_matrix(np.zeros(3), np.zeros(4)),
        r"azimuth: expected the shape of elevation",
    ),
    case(
        "swing_matrix",
        "inf",
        lambda d: kinematics.swing_matrix(np.zeros(3), np.full(3, INF)),
        r"azimuth: .*NaN or infinite",
    ),
    case(
        "twist_without_drift",
        "measured-float",
        lambda d: kinematics.twist_without_drift(np.zeros(5), np.ones(5)),
        r"measured: expected a bool array",
    ),
    case(
        "twist_without_drift",
        "measured-shape",
        lambda d: kinematics.twist_without_drift(np.zeros(5), np.ones(4, bool)),
        r"measured: expected a bool array of shape \(5,\)",
    ),
    case(
        "twist_without_drift",
        "twist-2d",
        lambda d: kinematics.twist_without_drift(np.zeros((5, 2)), np.ones(5, bool)),
        r"twist: expected shape",
    ),
    case(
        "twist_without_drift",
        "NaN-measured",
        lambda d: kinematics.twist_without_drift(np.r_[0.0, NAN, 1.0], np.ones(3, bool)),
        r"twist: NaN at measured frame 1",
    ),
    case(
        "twist_without_drift",
        "max_step-0",
        lambda d: kinematics.twist_without_drift(np.zeros(5), np.ones(5, bool), 0.0),
        r"max_step: expected .*> 0",
    ),
    case(
        "check_limbs",
        "unknown",
        lambda d: kinematics.check_limbs("right_hand"),
        r"limbs: unknown limb",
    ),
    case("check_limbs", "empty", lambda d: kinematics.check_limbs(()), r"limbs: expected at least"),
    case("check_limbs", "int", lambda d: kinematics.check_limbs(5), r"limbs: expected a limb name"),
    case(
        "check_limbs",
        "twice",
        lambda d: kinematics.check_limbs(["left_arm", "left_arm"]),
        r"limbs: .*twice",
    ),
    case(
        "limb_angle_names",
        "unknown",
        lambda d: kinematics.limb_angle_names(["arm"]),
        r"limbs: unknown",
    ),
    case("limb_periods", "int", lambda d: kinematics.limb_periods(4), r"limbs: expected"),
    case(
        "limb_columns",
        "not-among",
        lambda d: kinematics.limb_columns("left_leg", "right_arm"),
        r"limbs: \['left_leg'\] not among",
    ),
    case(
        "limbs_from_angle_names",
        "int",
        lambda d: kinematics.limbs_from_angle_names(4),
        r"names: expected a sequence",
    ),
    case(
        "limbs_from_angle_names",
        "unknown",
        lambda d: kinematics.limbs_from_angle_names(["a"]),
        r"angle names \['a'\]: expected",
    ),
    case(
        "limb_set_angles",
        "chains-list",
        lambda d: kinematics.limb_set_angles(d.eye, [d.shoulder, d.elbow, d.wrist]),
        r"chains: expected a mapping",
    ),
    case(
        "limb_set_angles",
        "chains-missing",
        lambda d: kinematics.limb_set_angles(d.eye, {"left_arm": (d.shoulder, d.elbow, d.wrist)}),
        r"chains: no joints for 'right_arm'",
    ),
    case(
        "limb_set_angles",
        "chains-two",
        lambda d: kinematics.limb_set_angles(d.eye, {"right_arm": (d.shoulder, d.elbow)}),
        r"chains\['right_arm'\]: expected",
    ),
    case(
        "limb_set_angles",
        "upper_rots",
        lambda d: kinematics.limb_set_angles(
            d.eye, {"right_arm": (d.shoulder, d.elbow, d.wrist)}, upper_rots=[d.rot8]
        ),
        r"upper_rots: expected None or a mapping",
    ),
]


def _twice(got: str, which: str) -> str:
    """The message for stations given more than once: `got` is their repr, `which`
    names the repeated ones."""
    return (
        r"^stations: expected distinct station numbers in 1\.\.4, got "
        + re.escape(got)
        + rf" \({which} more than once\)$"
    )


def _tmp_cases():
    """Rows that need files: `call(d, tmp)` with a fresh temporary folder `tmp`."""
    bad_csv = "1 2 3\nnot numbers\n"
    return [
        # -- io -----------------------------------------------------------------------------
        case("load_bvh", "missing", lambda d, tmp: io.load_bvh(tmp / "none.bvh"), r"not found"),
        case(
            "read_angle_csv",
            "missing",
            lambda d, tmp: io.read_angle_csv(tmp / "none.csv"),
            r"none.csv: file not found",
        ),
        case(
            "read_angle_csv", "int", lambda d, tmp: io.read_angle_csv(5), r"path: expected a file"
        ),
        case(
            "read_angle_csv",
            "header",
            lambda d, tmp: io.read_angle_csv(_text_file(tmp, "a.csv", "junk\n1,2\n")),
            r"a.csv: line 1: header \['junk'\]; expected 'time'",
        ),
        case(
            "read_angle_csv",
            "cell",
            lambda d, tmp: io.read_angle_csv(
                _text_file(tmp, "b.csv", "time,elevation,azimuth,twist,flexion\n0,1,2,3,x\n")
            ),
            r"b.csv: line 2: column 'flexion' is 'x'; expected a finite number",
        ),
        case(
            "csv_dataset",
            "missing",
            lambda d, tmp: gp.csv_dataset(tmp / "none"),
            r"none: folder not found; expected a folder of CSV files with a manifest.csv",
        ),
        case(
            "csv_dataset",
            "no-manifest",
            lambda d, tmp: gp.csv_dataset(tmp),
            r"no manifest.csv; expected one naming each CSV file's gesture",
        ),
        case("csv_dataset", "n=1", lambda d, tmp: gp.csv_dataset(tmp, n=1), r"n: expected"),
        case("csv_dataset", "None", lambda d, tmp: gp.csv_dataset(None), r"folder: expected"),
        case(
            "own_dataset",
            "missing",
            lambda d, tmp: gp.own_dataset(tmp / "none"),
            r"none: not found; expected a folder of CSV files with a manifest.csv, a BVH",
        ),
        case(
            "own_dataset",
            "not-data",
            lambda d, tmp: gp.own_dataset(_text_file(tmp, "a.csv", "junk\n")),
            r"a.csv: not a folder of CSV files with a manifest.csv",
        ),
        case("own_dataset", "int", lambda d, tmp: gp.own_dataset(3), r"path: expected a file"),
        case(
            "own_data_kind",
            "None",
            lambda d, tmp: io.own_data_kind(None),
            r"path: expected a file or folder path",
        ),
        case("load_bvh", "int", lambda d, tmp: io.load_bvh(5), r"path: expected a file"),
        case("load_bvh", "folder", lambda d, tmp: io.load_bvh(tmp), r"not found"),
        case(
            "load_bvh",
            "garbage",
            lambda d, tmp: io.load_bvh(_text_file(tmp, "a.bvh", "junk")),
            r"a.bvh",
        ),
        case(
            "bvh_limb_angles",
            "not-bvh",
            lambda d, tmp: io.bvh_limb_angles(_not_bvh()),
            r"bvh: expected a BvhMotion",
        ),
        case(
            "bvh_limb_joints",
            "not-bvh",
            lambda d, tmp: io.bvh_limb_joints(None),
            r"bvh: expected a BvhMotion",
        ),
        case(
            "bvh_arm_angles",
            "side",
            lambda d, tmp: io.bvh_arm_angles(_not_bvh(), side="up"),
            r"side: expected 'right' or 'left'",
        ),
        case(
            "bvh_arm_joints",
            "joints-type",
            lambda d, tmp: io.bvh_arm_joints(_not_bvh(), joints=["elbow"]),
            r"joints: expected None or a mapping",
        ),
        case("bvh_dataset", "missing", lambda d, tmp: gp.bvh_dataset(tmp / "none"), r"not found"),
        case("bvh_dataset", "n=1", lambda d, tmp: gp.bvh_dataset(tmp, n=1), r"n: expected"),
        case(
            "bvh_dataset",
            "twist",
            lambda d, tmp: gp.bvh_dataset(tmp, twist="sensor"),
            r"twist: expected",
        ),
        case("bvh_dataset", "path-None", lambda d, tmp: gp.bvh_dataset(None), r"path: expected"),
        case(
            "load_msrc12",
            "missing",
            lambda d, tmp: io.load_msrc12(tmp / "P1_1_1_p01.csv"),
            r"P1_1_1_p01",
        ),
        case(
            "load_msrc12",
            "limbs",
            lambda d, tmp: io.load_msrc12(tmp / "a.csv", limbs="arm"),
            r"limbs: unknown",
        ),
        case(
            "load_msrc12",
            "path-int",
            lambda d, tmp: io.load_msrc12(5),
            r"^path: expected a file or folder path .*got 5",
        ),
        case(
            "load_msrc12_folder",
            "missing",
            lambda d, tmp: io.load_msrc12_folder(tmp / "none"),
            r"none",
        ),
        case("msrc12_dataset", "missing", lambda d, tmp: gp.msrc12_dataset(tmp / "none"), r"none"),
        case(
            "msrc12_dataset",
            "n-bool",
            lambda d, tmp: gp.msrc12_dataset(tmp, n=True),
            r"^n: expected an integer >= 2, got True",
        ),
        case(
            "read_msrc12_csv", "missing", lambda d, tmp: io.read_msrc12_csv(tmp / "x.csv"), r"x.csv"
        ),
        case(
            "read_msrc12_csv",
            "garbage",
            lambda d, tmp: io.read_msrc12_csv(_text_file(tmp, "x.csv", bad_csv)),
            r"x.csv",
        ),
        case(
            "read_msrc12_tags",
            "missing",
            lambda d, tmp: io.read_msrc12_tags(tmp / "x.tagstream"),
            r"x.tagstream",
        ),
        case(
            "msrc12_dataset",
            "segmentation",
            lambda d, tmp: gp.msrc12_dataset(tmp, segmentation="beats"),
            r"^segmentation: expected 'motion' or 'tags', got 'beats'",
        ),
        case(
            "tag_segments",
            "none",
            lambda d, tmp: io.tag_segments(np.array([], int), 50),
            r"^tag_frames: no tag in the recording's frames; expected at least one",
        ),
        case(
            "tag_segments",
            "float",
            lambda d, tmp: io.tag_segments(np.array([1.5, 9.0]), 50),
            r"^tag_frames: expected frame indices in \[0, 50\)",
        ),
        case(
            "tag_segments",
            "past-end",
            lambda d, tmp: io.tag_segments(np.array([3, 50]), 50),
            r"^tag_frames: expected frame indices in \[0, 50\), got \[3, 50\]",
        ),
        case(
            "find_tagstream",
            "int",
            lambda d, tmp: io.find_tagstream(5),
            r"^csv: expected a file or folder path .*got 5",
        ),
        case(
            "is_msrc12_name",
            "int",
            lambda d, tmp: io.is_msrc12_name(5),
            r"^path: expected a file or folder path .*got 5",
        ),
        case("list_msrc12", "missing", lambda d, tmp: io.list_msrc12(tmp / "none"), r"none"),
        case("build_dataset", "empty", lambda d, tmp: gp.build_dataset([]), r"recordings"),
        case(
            "build_dataset",
            "not-recordings",
            lambda d, tmp: gp.build_dataset([5]),
            r"^recordings\[0\]: expected a Recording .*got int",
        ),
        case(
            "save_dataset",
            "X-NaN",
            lambda d, tmp: io.save_dataset(tmp / "ds", d.x * NAN, ["a"] * R),
            r"X",
        ),
        case(
            "save_dataset",
            "names",
            lambda d, tmp: io.save_dataset(tmp / "ds", d.x[None], ["a", "b"]),
            r"names",
        ),
        case("load_dataset", "missing", lambda d, tmp: io.load_dataset(tmp / "none"), r"none"),
        # -- ingest -------------------------------------------------------------------------
        case(
            "load_recording", "missing", lambda d, tmp: ingest.load_recording(tmp / "none"), r"none"
        ),
        case(
            "load_recording",
            "timing",
            lambda d, tmp: ingest.load_recording(tmp, timing="x"),
            r"timing: expected",
        ),
        case(
            "load_recording", "path-int", lambda d, tmp: ingest.load_recording(5), r"path: expected"
        ),
        case(
            "load_recording",
            "not-records",
            lambda d, tmp: ingest.load_recording(_garbage_recording(tmp)),
            r"^path: the 135 bytes of its raw.bin hold no complete record; expected FASTRAK "
            r"data records \(ascii\) of the output lists in meta.json \(2,11,1 on stations "
            r"1, 2, 3, 4\)$",
        ),
        case(
            "load_recording",
            "missing-named-once",
            lambda d, tmp: ingest.load_recording(tmp / "rec" / "s2"),
            r"^path: not a recording \('s2' has no meta.json\); expected a folder written by "
            r"'gesture-prims record'$",
        ),
        case(
            "load_recording",
            "meta-stations-twice",
            lambda d, tmp: ingest.load_recording(
                _text_file(
                    tmp,
                    "meta.json",
                    (
                        '{"format": "ascii", "stations": [1, 1, 2], "output_items": [2, 11, 1], '
                        '"units": "cm"}'
                    ),
                ).parent
            ),
            r"^path: its meta.json is not a valid recording meta file \(stations: expected "
            r"distinct station numbers in 1\.\.4, got \[1, 1, 2\] \(station 1 more than "
            r"once\)\)$",
        ),
        case(
            "Recorder",
            "baud-bool",
            lambda d, tmp: ingest.Recorder(tmp / "r", "/dev/null", baud=True),
            r"baud: expected",
        ),
        case(
            "Recorder", "out-int", lambda d, tmp: ingest.Recorder(5, "/dev/null"), r"out: expected"
        ),
        case(
            "Recorder",
            "stations-twice",
            lambda d, tmp: ingest.Recorder(tmp / "r", "/dev/null", stations=(1, 2, 2)),
            _twice("(1, 2, 2)", "station 2"),
        ),
    ]


INGEST_CASES = [
    case(
        "list_error",
        "format",
        lambda d: ingest.list_error((2, 4, 1), format="hex"),
        r"format: expected",
    ),
    case("record_length", "format", lambda d: ingest.record_length("hex"), r"format: expected"),
    case("record_length", "item", lambda d: ingest.record_length("ascii", (2, 99)), r"items"),
    case("record_length", "items-bool", lambda d: ingest.record_length("ascii", (True,)), r"items"),
    case("status_flags", "int", lambda d: ingest.status_flags(5), r"text: expected a str"),
    case("status_flags", "bytes", lambda d: ingest.status_flags(b"21S 0"), r"text: expected a str"),
    case(
        "encode_record",
        "station",
        lambda d: ingest.encode_record(0, (1, 2, 3), (0, 0, 0)),
        r"station",
    ),
    case(
        "encode_record",
        "station-bool",
        lambda d: ingest.encode_record(True, (1, 2, 3), (0, 0, 0)),
        r"station",
    ),
    case(
        "encode_record",
        "format",
        lambda d: ingest.encode_record(1, (1, 2, 3), (0, 0, 0), format="hex"),
        r"format",
    ),
    case(
        "encode_record",
        "position-shape",
        lambda d: ingest.encode_record(1, (1, 2), (0, 0, 0)),
        r"position",
    ),
    case(
        "encode_record",
        "position-str",
        lambda d: ingest.encode_record(1, "abc", (0, 0, 0)),
        r"position",
    ),
    case(
        "encode_frames",
        "positions-shape",
        lambda d: ingest.encode_frames((1, 2), np.zeros((3, 2, 2)), np.zeros((3, 2, 3))),
        r"positions",
    ),
    case(
        "encode_frames",
        "stations",
        lambda d: ingest.encode_frames((), np.zeros((3, 0, 3)), np.zeros((3, 0, 3))),
        r"stations",
    ),
    case(
        "encode_frames",
        "stations-twice",
        lambda d: ingest.encode_frames((1, 1), np.zeros((3, 2, 3)), np.zeros((3, 2, 3))),
        _twice("(1, 1)", "station 1"),
    ),
    case(
        "parse_records",
        "str-data",
        lambda d: ingest.parse_records("01 1.0"),
        r"data: expected bytes",
    ),
    case("parse_records", "format", lambda d: ingest.parse_records(b"", format="hex"), r"format"),
    case("parse_records", "units", lambda d: ingest.parse_records(b"", units="mm"), r"units"),
    case(
        "parse_records",
        "stations-twice",
        lambda d: ingest.parse_records(b"", stations="1,1"),
        _twice("[1, 1]", "station 1"),
    ),
    case(
        "record_arrays",
        "str-data",
        lambda d: ingest.record_arrays("01 1.0"),
        r"data: expected bytes",
    ),
    case(
        "record_arrays", "stations", lambda d: ingest.record_arrays(b"", stations=(0,)), r"stations"
    ),
    case(
        "record_arrays",
        "stations-twice",
        lambda d: ingest.record_arrays(b"", stations=np.array([3, 1, 3])),
        _twice("array([3, 1, 3])", "station 3"),
    ),
    case("RecordParser", "format", lambda d: ingest.RecordParser("hex"), r"format"),
    case("RecordParser", "stations", lambda d: ingest.RecordParser(stations=(5,)), r"stations"),
    case(
        "RecordParser",
        "stations-twice",
        lambda d: ingest.RecordParser(stations=(1, 1, 2, 2)),
        _twice("(1, 1, 2, 2)", "stations 1, 2"),
    ),
    case(
        "attitude_angles",
        "shape",
        lambda d: ingest.attitude_angles(np.zeros(3)),
        r"rotation: expected shape",
    ),
    case(
        "attitude_angles",
        "str",
        lambda d: ingest.attitude_angles(np.full((3, 3), "a")),
        r"rotation: .*dtype",
    ),
    case(
        "attitude_matrix", "str", lambda d: ingest.attitude_matrix("a", 0, 0), r"azimuth: .*dtype"
    ),
    case(
        "attitude_matrix", "inf", lambda d: ingest.attitude_matrix(INF, 0, 0), r"azimuth: infinite"
    ),
    case(
        "attitude_matrix",
        "shapes",
        lambda d: ingest.attitude_matrix(np.zeros(2), np.zeros(3), 0),
        r"azimuth, elevation, roll: expected broadcastable",
    ),
    case(
        "dircos_matrix",
        "shape",
        lambda d: ingest.dircos_matrix(np.zeros(2), np.zeros(2), np.zeros(2)),
        r"direction cosines",
    ),
    case(
        "dircos_matrix",
        "bool",
        lambda d: ingest.dircos_matrix(*np.eye(3, dtype=bool)),
        r"xdircos: .*dtype bool",
    ),
    case(
        "matrix_quaternion",
        "shape",
        lambda d: ingest.matrix_quaternion(np.zeros((2, 3))),
        r"rotation: expected shape",
    ),
    case(
        "matrix_quaternion",
        "inf",
        lambda d: ingest.matrix_quaternion(np.full((3, 3), INF)),
        r"rotation: infinite",
    ),
    case(
        "quaternion_matrix",
        "shape",
        lambda d: ingest.quaternion_matrix(np.zeros(3)),
        r"quaternion: expected shape",
    ),
    case(
        "quaternion_matrix",
        "str",
        lambda d: ingest.quaternion_matrix("wxyz"),
        r"quaternion: .*dtype",
    ),
    case(
        "records_to_poses",
        "units",
        lambda d: ingest.records_to_poses(np.zeros(3), np.zeros(3), "mm"),
        r"units",
    ),
    case(
        "records_to_poses",
        "shapes",
        lambda d: ingest.records_to_poses(np.zeros((2, 3)), np.zeros(3)),
        r"angles: expected the shape of positions",
    ),
    case(
        "records_to_poses",
        "bool",
        lambda d: ingest.records_to_poses(np.ones(3, bool), np.zeros(3)),
        r"positions: .*dtype bool",
    ),
    case("arm_motion", "t-nan", lambda d: ingest.arm_motion(NAN), r"t: expected a finite"),
    case("arm_motion", "period-0", lambda d: ingest.arm_motion(0.0, 0.0), r"period: expected"),
    case("arm_motion", "t-array", lambda d: ingest.arm_motion(np.zeros(3)), r"t: expected"),
    case("Fastrak", "port", lambda d: ingest.Fastrak(5), r"port: expected"),
    case(
        "Fastrak", "baud-bool", lambda d: ingest.Fastrak("/dev/null", baud=True), r"baud: expected"
    ),
    case(
        "Fastrak",
        "timeout-nan",
        lambda d: ingest.Fastrak("/dev/null", timeout=NAN),
        r"timeout: expected",
    ),
    case(
        "Fastrak",
        "timeout-bool",
        lambda d: ingest.Fastrak("/dev/null", timeout=True),
        r"timeout: expected",
    ),
    case(
        "Fastrak",
        "stations-twice",
        lambda d: ingest.Fastrak("/dev/null", stations=(1, 1)),
        _twice("(1, 1)", "station 1"),
    ),
    case("FastrakEmulator", "rate", lambda d: ingest.FastrakEmulator(rate=-1.0), r"rate: expected"),
    case(
        "FastrakEmulator",
        "rate-str",
        lambda d: ingest.FastrakEmulator(rate="30"),
        r"rate: expected",
    ),
    case(
        "FastrakEmulator",
        "garbage_every",
        lambda d: ingest.FastrakEmulator(garbage_every=1.5),
        r"garbage_every: expected",
    ),
    case(
        "FastrakEmulator",
        "baud-bool",
        lambda d: ingest.FastrakEmulator(baud=True),
        r"baud: expected",
    ),
    case(
        "FastrakEmulator",
        "vanish_mode",
        lambda d: ingest.FastrakEmulator(vanish_mode="x"),
        r"vanish_mode: expected",
    ),
    case(
        "FastrakEmulator",
        "duration",
        lambda d: ingest.FastrakEmulator(duration=-1.0),
        r"duration: expected",
    ),
    case(
        "FastrakEmulator",
        "stations-twice",
        lambda d: ingest.FastrakEmulator(stations=(4, 4)),
        _twice("(4, 4)", "station 4"),
    ),
]

RECOGNITION_CASES = [
    case("fit", "x-NaN", lambda d: recognition.fit(d.x * NAN, ["a"] * R), r"X: .*NaN"),
    case("fit", "labels", lambda d: recognition.fit(d.x, ["a"] * 2), r"labels"),
    case(
        "fit",
        "n_primitives-str",
        lambda d: recognition.fit(d.x, ["a"] * R, n_primitives="3"),
        r"n_primitives",
    ),
    case(
        "fit",
        "n_primitives-bool",
        lambda d: recognition.fit(d.x, ["a"] * R, n_primitives=True),
        r"^n_primitives: expected an integer from 1 to 10, got True",
    ),
    case(
        "fit",
        "method-misspelt",
        lambda d: recognition.fit(d.x, ["a"] * R, method="learnt"),
        r"method: expected",
    ),
    case(
        "fit",
        "neighbours-negative",
        lambda d: recognition.fit(d.x, ["a"] * R, neighbours=-1),
        r"^neighbours: expected",
    ),
    case(
        "select_neighbours",
        "model-trajectory",
        lambda d: recognition.select_neighbours(
            recognition.fit_trajectory(d.x, ["a"] * (R // 2) + ["b"] * (R - R // 2))
        ),
        r"^select_neighbours: the full",
    ),
    case(
        "select_neighbours",
        "neighbours-0",
        lambda d: recognition.select_neighbours(
            recognition.fit(
                d.x,
                ["a"] * (R // 2) + ["b"] * (R - R // 2),
                n_primitives=2,
                method="uniform",
                calibrate=False,
            ),
            neighbours=(0,),
        ),
        r"^neighbours: expected counts >= 1",
    ),
    case("Learned", "start", lambda d: recognition.Learned(start="x"), r"^start: expected"),
    case(
        "Learned",
        "max_steps",
        lambda d: recognition.Learned(max_steps=-1),
        r"^max_steps: expected an integer >= 0, got -1",
    ),
    case(
        "Learned",
        "sweeps-float",
        lambda d: recognition.Learned(sweeps=1.5),
        r"^sweeps: expected an integer",
    ),
    case(
        "Learned",
        "softmin-0",
        lambda d: recognition.Learned(softmin=0.0),
        r"^softmin: expected a finite number > 0",
    ),
    case(
        "Learned",
        "temperature-0",
        lambda d: recognition.Learned(temperature=0.0),
        r"^temperature: expected a positive number or None",
    ),
    case(
        "Learned",
        "guard-str",
        lambda d: recognition.Learned(guard="yes"),
        r"^guard: expected True or False",
    ),
    case(
        "fit_trajectory",
        "x-rank-2",
        lambda d: recognition.fit_trajectory(d.mean, ["a"] * N),
        r"X: expected shape",
    ),
    case("fit_dtw", "labels", lambda d: recognition.fit_dtw([d.angles] * 2, ["a"]), r"labels"),
    case("dtw_distances", "NaN", lambda d: recognition.dtw_distances([d.angles * NAN]), r"NaN"),
    case("dtw_distances", "empty", lambda d: recognition.dtw_distances([]), r"a"),
    case(
        "nearest_neighbour_scores",
        "shape",
        lambda d: recognition.nearest_neighbour_scores(np.zeros((2, 3)), ["a", "b"], ["a", "b"]),
        r"^train_labels: expected one label per column of dist \(M_train = 3\), got 2",
    ),
    case(
        "recognition_from_scores",
        "rank-1",
        lambda d: recognition.recognition_from_scores(np.zeros(3), ["a", "b", "c"]),
        r"^scores: expected a real distance matrix of shape \(M, C\).*got shape \(3,\)",
    ),
    case(
        "evaluate",
        "data-type",
        lambda d: recognition.evaluate(None, recognition.RecognitionConfig()),
        r"^data: expected a LabelledData .*got NoneType",
    ),
    case(
        "RecognitionConfig",
        "k_max-0",
        lambda d: recognition.RecognitionConfig(k_max=0),
        r"^k_max: expected an integer from 1 to 50, got 0",
    ),
    case(
        "RecognitionConfig",
        "k_max-bool",
        lambda d: recognition.RecognitionConfig(k_max=True),
        r"^k_max: expected an integer from 1 to 50, got True",
    ),
    case(
        "StreamRecogniser",
        "model",
        lambda d: recognition.StreamRecogniser(None),
        r"^model: expected a fitted PrimitiveModel .*got NoneType",
    ),
    case(
        "recognise_stream",
        "recogniser",
        lambda d: recognition.recognise_stream(None, d.times, d.angles),
        r"^recogniser: expected a StreamRecogniser, got NoneType",
    ),
]


def _recognition_tmp_cases():
    return [
        case(
            "load_recognition_config",
            "missing",
            lambda d, tmp: recognition.load_recognition_config(tmp / "none.toml"),
            r"none.toml",
        ),
        case(
            "load_labelled",
            "cfg-type",
            lambda d, tmp: recognition.load_labelled(None, tmp),
            r"^cfg: expected a Config .*got NoneType",
        ),
        case(
            "run_recognition",
            "cfg-type",
            lambda d, tmp: recognition.run_recognition(None, recognition.RecognitionConfig(), tmp),
            r"^cfg: expected a Config .*got NoneType",
        ),
        case(
            "recognise_recording",
            "missing",
            lambda d, tmp: recognition.recognise_recording(tmp / "none", None),
            r"none",
        ),
    ]


ALL_PLAIN = CASES + INGEST_CASES + RECOGNITION_CASES
ALL_TMP = _tmp_cases() + _recognition_tmp_cases()


def _check(call, match):
    with pytest.raises(gp.InputError, match=match) as info:
        call()
    # the message names the argument: "<name>: ..." or "<path>: ..." up front
    assert re.match(r"^[\w\[\]'./\\:, ->-]+: ", str(info.value)), str(info.value)


@pytest.mark.parametrize("name, call, match", ALL_PLAIN)
@pytest.mark.unchecked
def test_bad_input(name, call, match):
    _check(lambda: call(data()), match)


@pytest.mark.parametrize("name, call, match", ALL_TMP)
@pytest.mark.unchecked
def test_bad_input_files(name, call, match, tmp_path):
    _check(lambda: call(data(), tmp_path), match)


# -- coverage: every public name has rows, or a reason it takes no input ---------------------

NOT_DRIVEN = {
    # modules (their names are driven one by one)
    "gp.ingest",
    "gp.io",
    "gp.kinematics",
    "gp.recognition",
    # exceptions
    "gp.InputError",
    # methods without options: the base class, and greedy (`gp.Greedy()` takes nothing)
    "gp.AbstractMethod",
    "gp.Greedy",
    "ingest.DeviceLost",
    # results and records: dataclasses the package fills in, not user input
    "gp.Primitives",
    "gp.TrajectoryStats",
    "io.Msrc12Folder",
    "io.Skipped",
    "io.BvhMotion",
    "io.Dataset",
    "io.ManifestRow",
    "io.AngleTable",
    "io.Msrc12Recording",
    "io.Recording",
    "ingest.Item",
    "ingest.Progress",
    "ingest.Record",
    "ingest.RecordArrays",
    "ingest.Recording",
    "ingest.RecordingSummary",
    "ingest.SentRecord",
    "recognition.DTWClassifier",
    "recognition.Event",
    "recognition.LabelledData",
    "recognition.PrimitiveModel",
    "recognition.Recognition",
    "recognition.Selection",
    "recognition.Stream",
}


def _public_names():
    for mod_name, mod in MODULES.items():
        for name in mod.__all__:
            yield f"{mod_name}.{name}", getattr(mod, name)


def _driven() -> set[str]:
    owners = {}
    for full, _ in _public_names():
        owners.setdefault(full.split(".", 1)[1], []).append(full)
    driven = set()
    for p in ALL_PLAIN + ALL_TMP:
        driven.update(owners[p.values[0]])
    return driven


def test_every_public_name_is_driven():
    driven = _driven()
    missing = []
    for full, obj in _public_names():
        if full in driven or full in NOT_DRIVEN:
            continue
        if not callable(obj):
            continue  # constants
        missing.append(full)
    assert not missing, f"public names without bad-input rows: {missing}"
    for full in NOT_DRIVEN:  # each exemption is a module, an exception or a data class
        mod_name, name = full.split(".", 1)
        obj = getattr(MODULES[mod_name], name)
        assert inspect.ismodule(obj) or inspect.isclass(obj), full


def test_count_of_names_and_cases():
    """The numbers the issue asks for (printed with ``-s``); at least one row per name."""
    names = list(_public_names())
    driven = _driven()
    n_cases = len(ALL_PLAIN) + len(ALL_TMP) + len(HYPOTHESIS_DRIVEN)
    print(f"\npublic names: {len(names)}, driven: {len(driven)}, bad-input cases: {n_cases}")
    assert len(driven) >= 80


# -- inputs that look bad and have a right answer --------------------------------------------


@pytest.mark.parametrize("method", ["greedy", "local", "gradient", "exhaustive"])
def test_works_empty_batch(method):
    k = 3
    res = gp.find_primitives(
        np.zeros((0, 2, N, D)), np.ones((0, 2, N, D)), n_primitives=k, method=method
    )
    shapes = {
        "indices": (k,),
        "times": (k,),
        "error_curve": (k + 1,),
        "n_used": (),
        "indices_per_k": (k, k),
        "times_per_k": (k, k),
        "solver_result": (k,),
        "kept_start": (k,),
    }
    kinds = {
        "indices": "i",
        "times": "f",
        "error_curve": "f",
        "n_used": "i",
        "indices_per_k": "i",
        "times_per_k": "f",
        "solver_result": "i",
        "kept_start": "b",
    }
    for field, shape in shapes.items():
        got = getattr(res, field)
        assert got.shape == (0, 2) + shape, field
        assert got.dtype.kind == kinds[field], field


def test_works_reconstruct_without_primitives():
    """No primitives: the spline through the two endpoints, a straight line."""
    d = data()
    line = d.mean[0] + d.grid[:, None] * (d.mean[-1] - d.mean[0])
    batch = np.stack([d.mean, 2 * d.mean])
    got = np.asarray(gp.reconstruct(batch, np.zeros((2, 0))))
    np.testing.assert_allclose(got[0], line, atol=1e-12)
    np.testing.assert_allclose(got[1], 2 * line, atol=1e-12)


def test_works_mean_curve_on_a_batch():
    d = data()
    t = np.array([0.0, 0.13, 0.5, 0.77, 1.0])
    batch = np.stack([d.mean, -d.mean, d.mean + 3.0])
    got = np.asarray(gp.mean_curve(batch, t))
    assert got.shape == (3, t.size, D)
    ref = scipy.interpolate.CubicSpline(d.grid, d.mean, bc_type="natural")(t)
    np.testing.assert_allclose(got[0], ref, atol=1e-10)
    np.testing.assert_allclose(got[1], -ref, atol=1e-10)
    np.testing.assert_allclose(got[2], ref + 3.0, atol=1e-10)
    np.testing.assert_allclose(np.asarray(gp.mean_curve(d.mean, t)), ref, atol=1e-10)


def test_works_sample_grid_of_two():
    np.testing.assert_array_equal(np.asarray(gp.sample_grid(2)), [0.0, 1.0])
    np.testing.assert_array_equal(np.asarray(gp.sample_grid(np.int64(5))), np.linspace(0, 1, 5))


def test_psd_check_accepts_singular_covariance():
    """Too few repetitions give a singular (PSD, not PD) covariance: accepted with
    allow_singular, with the same numbers as the closed form."""
    d = data()
    st = gp.trajectory_stats(d.x[:3], allow_singular=True)
    beta = np.asarray(gp.density_weights(st.cov, eps=1e-3))
    cov = np.asarray(st.cov)
    ref = np.linalg.det(cov + 1e-3 * np.eye(D)) ** -0.5
    np.testing.assert_allclose(beta[..., 0], ref, rtol=1e-9)


# -- hypothesis ------------------------------------------------------------------------------

HYPOTHESIS_DRIVEN = (
    "cubic_spline: any non-increasing knots",
    "check_number: junk scalars",
    "check_int: junk integers",
)

_knots = st.lists(st.floats(0.0, 1.0, allow_nan=False), min_size=6, max_size=6)


@pytest.mark.unchecked
@settings(max_examples=40, deadline=None)
@given(_knots)
def test_spline_knots_increasing_or_input_error(xs):
    """Any 6 knot times: strictly increasing gives SciPy's natural spline, anything else
    an InputError naming `x` and the first bad index."""
    x = np.asarray(xs)
    y = np.stack([np.sin(7 * x), np.cos(5 * x)], -1)
    t = np.linspace(0.0, 1.0, 7)
    step = np.diff(x)
    if np.all(step > 1e-3):
        got = np.asarray(gp.cubic_spline(x, y, t))
        ref = scipy.interpolate.CubicSpline(x, y, bc_type="natural")(t)
        np.testing.assert_allclose(got, ref, rtol=1e-7, atol=1e-7 * np.abs(ref).max())
    elif np.any(step <= 0):
        first = int(np.flatnonzero(step <= 0)[0]) + 1
        with pytest.raises(
            gp.InputError,
            match=rf"x: expected strictly increasing .* index "
            rf"{first} ",
        ):
            gp.cubic_spline(x, y, t)


_junk = st.one_of(
    st.booleans(),
    st.text(max_size=3),
    st.none(),
    st.just(float("nan")),
    st.just(float("inf")),
    st.lists(st.floats(), min_size=2, max_size=3),
    st.complex_numbers(allow_nan=False),
)


@pytest.mark.unchecked
@settings(max_examples=40, deadline=None)
@given(_junk)
def test_eps_and_threshold_reject_junk(value):
    d = data()
    if value is None:  # threshold=None is the default, eps=None is not
        with pytest.raises(gp.InputError, match=r"^eps: expected"):
            gp.density_weights(d.cov, eps=value)
        return
    with pytest.raises(gp.InputError, match=r"^eps: expected"):
        gp.density_weights(d.cov, eps=value)
    with pytest.raises(gp.InputError, match=r"^threshold: expected"):
        gp.find_primitives(d.mean, d.beta, n_primitives=3, threshold=value)


@pytest.mark.unchecked
@settings(max_examples=40, deadline=None)
@given(st.one_of(_junk, st.floats(), st.integers(max_value=0), st.integers(min_value=N - 1)))
def test_counts_reject_junk(value):
    d = data()
    with pytest.raises(gp.InputError, match=r"^n_primitives: expected an integer"):
        gp.find_primitives(d.mean, d.beta, n_primitives=value)
    if not (isinstance(value, int) and not isinstance(value, bool) and value >= 2):
        with pytest.raises(gp.InputError, match=r"^n: expected"):
            gp.sample_grid(value)
