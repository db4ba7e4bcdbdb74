"""Placement methods as objects (`gesture_prims._methods`): each object gives the numbers
of its string alias, its options are checked, and every list of choices has one source."""

import typing

import jax
import numpy as np
import optimistix as optx
import pytest
from conftest import CANON_D, CANON_G, CANON_N, CANON_R, random_gestures

import gesture_prims as gp
from gesture_prims import _config, _methods
from gesture_prims._cli import build_parser
from gesture_prims._parallel import gesture_mesh
from gesture_prims._select import LOCAL_RTOL
from gesture_prims._solver import CholeskyLevenbergMarquardt
from gesture_prims._stats import DENSITIES
from gesture_prims._validate import BOUNDARIES
from gesture_prims.recognition import _model

# the canonical size (tests/conftest.py) and tests/test_gradient.py's K: the programs of
# each method compile once for both files in a worker
N, K, K_EXHAUSTIVE = CANON_N, 4, 3


@pytest.fixture(scope="module")
def data():
    x = random_gestures(np.random.default_rng(7), CANON_G, CANON_R, N, CANON_D)
    st = gp.trajectory_stats(x)
    return np.asarray(st.mean), np.asarray(gp.density_weights(st.cov))


def _same(a: gp.Primitives, b: gp.Primitives) -> None:
    for field in ("indices", "indices_per_k", "n_used", "solver_result", "kept_start"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    for field in ("times", "times_per_k", "error_curve"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)


@pytest.mark.parametrize(
    ("name", "obj"),
    [
        ("greedy", gp.Greedy()),
        ("local", gp.Local()),
        ("local", gp.Local(tolerance=LOCAL_RTOL)),
        ("gradient", gp.Gradient()),
        ("exhaustive", gp.Exhaustive()),
    ],
)
def test_a_method_object_gives_the_numbers_of_its_name(data, name, obj):
    mean, beta = data
    k = K_EXHAUSTIVE if name == "exhaustive" else K
    by_name = gp.find_primitives(mean, beta, n_primitives=k, method=name)
    by_object = gp.find_primitives(mean, beta, n_primitives=k, method=obj)
    _same(by_name, by_object)
    assert obj.name == name and _methods.as_method(name) == obj


def test_local_tolerance_stops_moves(data):
    """A tolerance of all of E takes no move: the local search is then the greedy one;
    the default takes moves (the data is chosen so that it does)."""
    mean, beta = data
    greedy = gp.find_primitives(mean, beta, n_primitives=K, method="greedy")
    local = gp.find_primitives(mean, beta, n_primitives=K, method="local")
    frozen = gp.find_primitives(mean, beta, n_primitives=K, method=gp.Local(tolerance=1.0))
    _same(frozen, greedy)
    assert not np.array_equal(local.indices_per_k, greedy.indices_per_k)
    assert np.all(np.asarray(local.error_curve) <= np.asarray(greedy.error_curve))


def test_options_after_the_arrays_are_keyword_only(data):
    mean, beta = data
    with pytest.raises(TypeError, match="positional"):
        gp.find_primitives(mean, beta, K)  # type: ignore[misc]  (old call on purpose)
    with pytest.raises(TypeError, match="positional"):
        gp.find_primitives(mean, beta, K, "local")  # type: ignore[misc]  (old call on purpose)
    with pytest.raises(TypeError, match="positional"):
        gp.find_primitives_sharded(mean, beta, K)  # type: ignore[misc]  (old call on purpose)
    for removed in ("solver", "n_starts", "seed"):  # they belong in Gradient(...)
        with pytest.raises(TypeError, match=removed):
            gp.find_primitives(mean, beta, n_primitives=K, method="gradient", **{removed: 1})


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: gp.Local(tolerance=-1e-3), r"^tolerance: expected a finite number >= 0"),
        (lambda: gp.Local(tolerance=float("inf")), r"^tolerance: "),
        (lambda: gp.Local(tolerance="1e-10"), r"^tolerance: "),  # type: ignore[arg-type]
        (lambda: gp.Local(tolerance=True), r"^tolerance: "),
        (lambda: gp.Exhaustive(max_subsets=0), r"^max_subsets: expected a positive integer"),
        (lambda: gp.Exhaustive(max_subsets=2.5), r"^max_subsets: "),  # type: ignore[arg-type]
        (lambda: gp.Gradient(solver="newton"), r"^solver: expected one of \('levenberg"),  # type: ignore[arg-type]
        (lambda: gp.Gradient(solver=optx.Newton(1e-6, 1e-6)), r"^solver: .*least-squares"),  # type: ignore[arg-type]
        (
            lambda: gp.Gradient(solver=optx.LevenbergMarquardt(rtol=1e-8, atol=1e-8)),
            r"^solver: expected a solver whose state is arrays only",
        ),
        (
            lambda: gp.Gradient(solver=optx.BFGS(rtol=1e-8, atol=1e-8), rtol=1e-3),
            r"^rtol: the tolerances of a solver object are its own",
        ),
        (lambda: gp.Gradient(n_starts=0), r"^n_starts: "),
        (lambda: gp.Gradient(max_steps=0), r"^max_steps: "),
    ],
)
@pytest.mark.unchecked  # wrong types on purpose: the package's own checks
def test_bad_options_name_the_option(make, match):
    with pytest.raises(gp.InputError, match=match):
        make()


class _Own(_methods.AbstractMethod):
    name = "own"


@pytest.mark.unchecked  # wrong types on purpose: the package's own checks
def test_bad_method_names_the_choices(data):
    mean, beta = data
    for bad in ("best", gp.Local, 3, _Own()):
        with pytest.raises(gp.InputError, match=r"^method: expected one of \('greedy', 'local'"):
            gp.find_primitives(mean, beta, n_primitives=K, method=bad)  # type: ignore[arg-type]


def test_exhaustive_limit_is_an_option(data):
    mean, beta = data
    k = K_EXHAUSTIVE
    with pytest.raises(gp.InputError, match=r"exceed the limit of 20 \(Exhaustive"):
        gp.find_primitives(mean, beta, n_primitives=k, method=gp.Exhaustive(max_subsets=20))
    # C(28, 1) + C(28, 2) + C(28, 3) = 3682 subsets at N = 30, k <= 3: exactly at the
    # limit runs
    res = gp.find_primitives(mean, beta, n_primitives=k, method=gp.Exhaustive(max_subsets=3682))
    assert res.indices.shape == (CANON_G, k)


def test_methods_are_immutable_and_hashable():
    assert gp.Local() == gp.Local() and hash(gp.Local()) == hash(gp.Local())
    assert gp.Gradient(n_starts=2) != gp.Gradient()
    with pytest.raises(AttributeError):
        gp.Local().tolerance = 1.0  # type: ignore[misc]
    solver = optx.BFGS(rtol=1e-8, atol=1e-10)
    assert hash(gp.Gradient(solver=solver)) == hash(gp.Gradient(solver=solver))


@pytest.mark.parametrize(
    "solver",
    [
        optx.BFGS(rtol=1e-9, atol=1e-10),
        pytest.param(CholeskyLevenbergMarquardt(rtol=1e-9, atol=0.0), marks=pytest.mark.slow),
    ],
    ids=["BFGS", "CholeskyLevenbergMarquardt"],
)
def test_an_optimistix_solver_object_with_tighter_tolerances_runs(data, solver):
    """Never worse than the local start (DESIGN.md), every code one of optimistix's."""
    mean, beta = data
    local = gp.find_primitives(mean, beta, n_primitives=K, method="local")
    res = gp.find_primitives(
        mean, beta, n_primitives=K, method=gp.Gradient(solver=solver, n_starts=2)
    )
    e, e_local = np.asarray(res.error_curve), np.asarray(local.error_curve)
    assert np.all(e <= e_local * (1 + 1e-12))
    assert np.any(e[:, 1:] < e_local[:, 1:] * (1 - 1e-6))  # it did refine somewhere
    assert all(isinstance(gp.solver_message(int(c)), str) for c in np.ravel(res.solver_result))


def test_solver_message_is_optimistix_message():
    assert gp.solver_message(0) == ""
    capped = optx.RESULTS.nonlinear_max_steps_reached
    code = int(jax.tree.leaves(capped)[0])
    assert gp.solver_message(code) == optx.RESULTS[capped]
    assert "maximum number of steps" in gp.solver_message(code)
    with pytest.raises(gp.InputError, match="code"):
        gp.solver_message(len(optx.RESULTS))


def test_the_public_sharded_call_gives_the_numbers_of_the_plain_one(data):
    """One device here (tests/test_parallel.py runs four in a subprocess)."""
    mean, beta = data
    for method in ("local",):  # (the sharded gradient: tests/test_parallel.py)
        plain = gp.find_primitives(mean, beta, n_primitives=K, method=method)
        for devices in (jax.devices(), gesture_mesh()):
            sharded = gp.find_primitives(mean, beta, n_primitives=K, method=method, devices=devices)
            _same(jax.device_get(sharded), plain)
        direct = gp.find_primitives_sharded(mean, beta, n_primitives=K, method=method)
        _same(jax.device_get(direct), plain)


def test_every_list_of_choices_has_one_source():
    assert _methods.METHODS == typing.get_args(_methods.MethodName)
    assert _methods.METHODS == ("greedy", "local", "gradient", "exhaustive")
    assert tuple(cls.name for cls in (gp.Greedy, gp.Local, gp.Gradient, gp.Exhaustive)) == (
        _methods.METHODS
    )
    assert _config.CHOICES[("primitives", "methods")] == _methods.METHODS
    assert _config.CHOICES[("primitives", "solver")] == _methods.SOLVERS
    assert _config.CHOICES[("primitives", "densities")] == DENSITIES
    assert _config.CHOICES[("primitives", "boundary")] == BOUNDARIES
    assert _model.METHODS == _methods.METHODS + ("uniform", "learned")
    assert _model.DENSITIES == DENSITIES
    sub = build_parser()._subparsers._group_actions[0].choices["primitives"]  # type: ignore[union-attr]
    choices = {a.dest: tuple(a.choices) for a in sub._actions if a.choices}
    assert choices["method"] == _methods.METHODS
    assert choices["solver"] == _methods.SOLVERS
    assert choices["density"] == DENSITIES
    assert choices["boundary"] == BOUNDARIES
