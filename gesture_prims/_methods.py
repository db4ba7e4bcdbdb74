"""The placement methods of `find_primitives` as objects, in optimistix's style.

Each method is an immutable equinox Module that holds its options and checks them
when it is built (`__check_init__`, raising `InputError` that names the option):

- `Greedy()`: paper section 6, add the sample with the largest `lambda`.
- `Local(tolerance=...)`: greedy with the one-step local optimisation of section
  6.1 after every new primitive.
- `Gradient(solver=..., n_starts=..., ...)`: the local solution at every k refined
  over continuous times with optimistix (`gesture_prims._gradient`).
- `Exhaustive(max_subsets=...)`: the optimum over all sample subsets at every k.

The strings of `MethodName` are aliases of the default objects: ``method="local"``
is `Local()` and gives identical numbers (`as_method`). Every list of methods
(validation, the config schema, the command line, recognition) derives from
`MethodName` and `SolverName` with `typing.get_args`.
"""

import math
from typing import TYPE_CHECKING, ClassVar, Literal, get_args

import equinox as eqx
import numpy as np

from ._errors import InputError
from ._exhaustive import MAX_SUBSETS
from ._select import LOCAL_RTOL

if TYPE_CHECKING:
    import optimistix as optx

# optimistix (and `_solver`, built on it) is imported where a solver is built, not at
# import: half a second of a warm start that greedy and local selection never need.

MethodName = Literal["greedy", "local", "gradient", "exhaustive"]
METHODS: tuple[str, ...] = get_args(MethodName)
SolverName = Literal["levenberg-marquardt", "bfgs"]
SOLVERS: tuple[str, ...] = get_args(SolverName)

# Gradient defaults (see `Gradient`).
MAX_STEPS = 128
POLISH_RTOL = 1e-12  # the best start's solve goes on to this tolerance (Gradient.polish_rtol)
BFGS_MIN_ATOL = 1e-12  # the least atol BFGS's Cauchy test gets (see Gradient.optimistix_solver)


def _is_int(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, int | np.integer)


def _is_number(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, int | float | np.integer | np.floating)


def _check_positive_int(name: str, value) -> None:
    if not _is_int(value) or value < 1:
        raise InputError(f"{name}: expected a positive integer, got {value!r}")


def _check_tolerance(name: str, value) -> None:
    if not _is_number(value) or not math.isfinite(value) or value < 0:
        raise InputError(f"{name}: expected a finite number >= 0, got {value!r}")


class AbstractMethod(eqx.Module):
    """A placement method of `find_primitives`: its options, checked when built.

    `name` is the method's string alias (`MethodName`)."""

    name: ClassVar[str]


class Greedy(AbstractMethod):
    """Greedy placement (paper section 6): add the sample with the largest `lambda`
    (first index on ties, never an endpoint or a taken sample), recompute, repeat.
    ``method="greedy"`` is `Greedy()`. No options."""

    name: ClassVar[str] = "greedy"


class Local(AbstractMethod):
    """Greedy placement with the paper's one-step local optimisation (section 6.1)
    after every new primitive: every primitive is tried one sample either way, and a
    move is kept while it lowers E by more than rounding. ``method="local"`` is
    `Local()`.

    - `tolerance`: a move is taken only if it lowers E by more than `tolerance * E`
      (plus the rounding floor of `_select.local_tolerance`); a number >= 0, default
      `LOCAL_RTOL` (1e-10). In float32 it is at least `4 eps` (about 5e-7: the
      precision of a candidate's E there). Traced: one compilation serves any value.
    """

    name: ClassVar[str] = "local"
    tolerance: float = LOCAL_RTOL

    def __check_init__(self):
        _check_tolerance("tolerance", self.tolerance)


class Exhaustive(AbstractMethod):
    """The optimum over all sample subsets at every k = 1..K (small problems only).
    ``method="exhaustive"`` is `Exhaustive()`.

    - `max_subsets`: the most subsets, `sum_k C(N - 2, k)` over k = 1..K, one gesture
      may need; a larger problem is refused with `InputError` before any work
      (default `MAX_SUBSETS`, 5,000,000: K <= 3 at N = 100). Static.
    """

    name: ClassVar[str] = "exhaustive"
    max_subsets: int = eqx.field(default=MAX_SUBSETS, static=True)

    def __check_init__(self):
        _check_positive_int("max_subsets", self.max_subsets)


def _is_solver_object(solver) -> bool:
    import optimistix as optx

    return isinstance(solver, optx.AbstractLeastSquaresSolver | optx.AbstractMinimiser)


def _check_solver_state(solver) -> None:
    """Refuse a solver whose state is not a pytree of arrays: the work queue of
    `_gradient.solve_queue` keeps every slot's state in arrays and swaps them with
    `jnp.where` (optx.LevenbergMarquardt's state holds a lineax operator with a jaxpr).
    Checked on a two-parameter problem, by shape only (`jax.eval_shape`)."""
    import jax
    import jax.numpy as jnp
    import optimistix as optx

    minimiser = isinstance(solver, optx.AbstractMinimiser)

    def fn(y, args):
        return (jnp.sum(y**2) if minimiser else y), None

    y = jnp.ones(2)
    f_struct, aux_struct = jax.eval_shape(lambda: fn(y, None))
    try:
        jax.eval_shape(lambda: solver.init(fn, y, None, {}, f_struct, aux_struct, frozenset()))
    except TypeError:
        raise InputError(
            f"solver: expected a solver whose state is arrays only (optx.BFGS(...), "
            f"gesture_prims._solver.CholeskyLevenbergMarquardt(...), ...), got {solver!r}"
        ) from None


class Gradient(AbstractMethod):
    """The gradient method and its options: pass it as `find_primitives(...,
    method=gp.Gradient(...))`; ``method="gradient"`` is `Gradient()`.

    - `solver`: ``"levenberg-marquardt"`` (default) or ``"bfgs"`` (see `_gradient.py`),
      with the tolerances `rtol`, `atol` and `polish_rtol` below; or an optimistix
      least-squares solver or minimiser object with its own tolerances, such as
      `optx.BFGS(rtol=1e-8, atol=1e-10)` or
      `gesture_prims._solver.CholeskyLevenbergMarquardt(rtol=1e-8, atol=0.0)` (a
      least-squares solver gets the residuals `r_ij`, a minimiser `E = sum r^2`;
      every start is solved with it as given, no polish). An object must be hashable
      (floats as tolerances, not arrays): it is static, so a new one compiles again;
      and its state must be arrays only, as the work queue swaps it per slot
      (`optx.LevenbergMarquardt`'s holds a lineax operator: refused). A minimiser's
      atol should be > 0: optimistix's Cauchy test compares the parameters entry by
      entry, and the padding past k never passes a zero atol.
    - `n_starts`: starts per k, the local solution first (default 8).
    - `seed`: seed of the random starts (default 0).
    - `rtol`, `atol`: with a named solver, the solve of one start ends when a step
      lowers E by at most `rtol * E + atol` (Levenberg-Marquardt; defaults 1e-6 and
      0: E to about six digits, far below the differences between basins), or by
      optimistix's Cauchy test with these tolerances (BFGS).
    - `max_steps`: the most solver steps per start (default 128; the polish of the
      best start may take as many again); a start that
      reaches it keeps its end when that is better (its code says so).
    - `polish_rtol`: ``"levenberg-marquardt"`` only: the best start of each (gesture,
      k) is solved on until a step lowers E by at most `polish_rtol * E + atol`
      (default 1e-12: the result to rounding; the other starts only as far as
      ranking needs).
    - `race_steps`, `survivors`: with `race_steps > 0`, after that many steps of every
      start only the local start and the `survivors - 1` lowest-E others of each k go
      on (successive halving: about a fifth less time, E a little higher; see
      `experiments/compare_methods.py`); the default 0 runs every start to its end.

    An equinox module: `rtol`, `atol`, `polish_rtol` and `max_steps` are traced (one
    compilation serves any values), the others are static.
    """

    name: ClassVar[str] = "gradient"
    solver: "SolverName | optx.AbstractLeastSquaresSolver | optx.AbstractMinimiser" = eqx.field(
        default="levenberg-marquardt", static=True
    )
    n_starts: int = eqx.field(default=8, static=True)
    seed: int = eqx.field(default=0, static=True)
    rtol: float = 1e-6
    atol: float = 0.0
    max_steps: int = MAX_STEPS
    polish_rtol: float = POLISH_RTOL
    race_steps: int = eqx.field(default=0, static=True)
    survivors: int = eqx.field(default=3, static=True)

    def __check_init__(self):
        self._check_solver()
        self._check_counts()
        for name in ("rtol", "atol", "polish_rtol"):
            _check_tolerance(name, getattr(self, name))
        if self.rtol == 0 and self.atol == 0:
            raise InputError(
                "rtol, atol: expected at least one > 0 (else no solve ends before max_steps)"
            )

    def _check_solver(self) -> None:
        """`solver`: a name of `SOLVERS`, or a hashable optimistix solver object whose
        state is arrays only, with the named solvers' tolerances left at their defaults
        (an object's tolerances are its own)."""
        if isinstance(self.solver, str):
            if self.solver not in SOLVERS:
                raise InputError(
                    f"solver: expected one of {SOLVERS} or an optimistix solver object, "
                    f"got {self.solver!r}"
                )
            return
        if not _is_solver_object(self.solver):
            raise InputError(
                f"solver: expected one of {SOLVERS} or an optimistix least-squares solver "
                f"or minimiser (optx.BFGS(...), ...), got {self.solver!r}"
            )
        try:
            hash(self.solver)
        except TypeError:
            raise InputError(
                f"solver: expected a hashable solver (float tolerances, not arrays), "
                f"got {self.solver!r}"
            ) from None
        _check_solver_state(self.solver)
        defaults = {"rtol": 1e-6, "atol": 0.0, "polish_rtol": POLISH_RTOL}
        for name, default in defaults.items():
            if getattr(self, name) != default:
                raise InputError(
                    f"{name}: the tolerances of a solver object are its own: expected "
                    f"them on the solver ({type(self.solver).__name__}(rtol=..., "
                    f"atol=...)), got {name}={getattr(self, name)!r} beside it"
                )

    def _check_counts(self) -> None:
        """The counts: `n_starts`, `max_steps` and `survivors` positive integers, `seed`
        an integer, `race_steps` an integer in `[0, max_steps)`."""
        for name in ("n_starts", "max_steps", "survivors"):
            _check_positive_int(name, getattr(self, name))
        if not _is_int(self.seed):
            raise InputError(f"seed: expected an integer, got {self.seed!r}")
        if not _is_int(self.race_steps) or self.race_steps < 0:
            raise InputError(f"race_steps: expected an integer >= 0, got {self.race_steps!r}")
        if self.race_steps >= self.max_steps:
            raise InputError(
                f"race_steps: expected fewer than max_steps = {self.max_steps}, "
                f"got {self.race_steps}"
            )

    @property
    def minimises(self) -> bool:
        """Whether the solver minimises E (BFGS, an optimistix minimiser) rather than
        solving the least-squares problem of the residuals."""
        if isinstance(self.solver, str):
            return self.solver == "bfgs"
        import optimistix as optx

        return isinstance(self.solver, optx.AbstractMinimiser)

    @property
    def polishes(self) -> bool:
        """Whether the best start of each (gesture, k) is solved on to `polish_rtol`
        (``"levenberg-marquardt"`` only)."""
        return isinstance(self.solver, str) and self.solver == "levenberg-marquardt"

    def optimistix_solver(self, rtol=None):
        """The optimistix solver object this configures (with `rtol` in place of
        `self.rtol` where given, e.g. `polish_rtol`); a solver object as given."""
        if not isinstance(self.solver, str):
            return self.solver
        import jax.numpy as jnp
        import optimistix as optx

        from ._solver import CholeskyLevenbergMarquardt

        rtol = self.rtol if rtol is None else rtol
        if self.solver == "bfgs":
            # optimistix's Cauchy test compares |y_diff| with atol + rtol |y| entry by entry:
            # with atol = 0 the padding entries past k (0 against 0) never pass it
            atol = jnp.maximum(self.atol, BFGS_MIN_ATOL)  # traced: an array, not a float
            return optx.BFGS(rtol=rtol, atol=atol)  # pyright: ignore[reportArgumentType]
        return CholeskyLevenbergMarquardt(rtol=rtol, atol=self.atol)


Method = AbstractMethod | MethodName
"""What `find_primitives` takes as `method`: a method object or its string alias."""

_ALIASES: dict[str, type[AbstractMethod]] = {
    cls.name: cls for cls in (Greedy, Local, Gradient, Exhaustive)
}
assert tuple(_ALIASES) == METHODS  # one list: the classes and the Literal agree


def as_method(method) -> AbstractMethod:
    """The method object of `method`: a method object as it is, a name of `METHODS` as
    its default object (``"local"`` -> `Local()`); anything else is an `InputError`."""
    if isinstance(method, tuple(_ALIASES.values())):
        return method
    if isinstance(method, str) and method in _ALIASES:
        return _ALIASES[method]()
    raise InputError(
        f"method: expected one of {METHODS} or a method object (gp.Greedy(), gp.Local(), "
        f"gp.Gradient(...), gp.Exhaustive(...)), got {method!r}"
    )
