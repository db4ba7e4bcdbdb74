"""A Levenberg-Marquardt least-squares solver in optimistix's style, for small problems.

The gradient placement (`_gradient.py`) minimises `E = |r(z)|^2` over k <= 10
parameters with a few hundred residuals `r`. Such a problem wants the normal
equations: the exact Jacobian `J` (forward mode, one pass with k tangents), the
k x k system `(H + mu D) p = -J^T r` (Marquardt's scaling `D = diag(J^T J)`) solved
by an unrolled Cholesky, and Nielsen's update of the damping `mu` from the gain ratio
(Madsen, Nielsen & Tingleff, "Methods for non-linear least squares problems", 2004,
section 3.2). `optx.LevenbergMarquardt` solves the step by a QR factorisation of the
`(4 N) x k` Jacobian through lineax and a trust-region search, several times the cost
per step here, and its state holds jaxprs (no restart slot by slot).

Three things make it converge in fewer steps than textbook LM on this problem, whose
residuals stay large at the minimum (a few primitives cannot rebuild the mean):

- **The second-order term.** `J^T J` leaves out `S = sum_i r_i Hess(r_i)`, which is
  not small here: Gauss-Newton steps overshoot, and LM converges only linearly with a
  large damping. With `secant=True` (default) `S` is estimated from the gradients of
  the accepted steps by the structured secant update of Dennis, Gay & Welsch (NL2SOL,
  ACM TOMS 7, 1981: their sized symmetric rank-two update, with
  `y# = (g_+ - g) - J^T J s`, which approximates their `(J_+ - J)^T r_+` without
  keeping `J`), and the model is `H = J^T J + S` where it is
  positive definite and predicts a decrease, `J^T J` otherwise.
- **Backtracking on a rejected step.** Raising `mu` from a small value changes the
  step little until `mu` reaches the eigenvalues of the scaled `J^T J`, so a rejection
  used to cost several evaluations of the same step. A rejected step is instead
  shortened at once, to the minimum of the quadratic through `E(0)`, its slope and
  the rejected `E` (clipped to 0.1..0.5 of its length); `mu` still grows, for the next
  solve.
- **A predicted-decrease stop.** A solve also ends when the model predicts that the
  next step lowers `E` by at most `rtol * E + atol` (no evaluation spent to confirm it).

The solver is an `optx.AbstractLeastSquaresSolver` (so `optx.least_squares` runs it
like any other) whose state holds arrays only and whose `step` evaluates the
residuals once, at the point it proposed in the step before. `init` evaluates
nothing. So a work queue (`_gradient.solve_queue`) can restart any slot on a new
problem by replacing its state with `init`'s, at no cost: problems of one batch
then need not run in lock-step.

Termination: after an accepted step that lowered E by at most `rtol * E + atol`, or
whose next step is predicted to, or once no step can lower E (the damping has grown
past `MAX_DAMPING` times its start: E is at a minimum up to rounding). All end with
`RESULTS.successful`; a non-finite E at the start ends with
`RESULTS.nonlinear_divergence`.
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int, PyTree, Scalar

MAX_DAMPING = 1e16  # the damping may grow this far above its start before the solve ends
INITIAL_DAMPING = 1e-3  # mu_0, relative to the scaling D = diag(J^T J) (Madsen et al. 3.14)
SCALE_FLOOR = 1e-12  # D_ii is at least this times the largest diagonal entry
BACKTRACK = (0.1, 0.5)  # a rejected step is shortened to this range of its length


class _State(eqx.Module):
    y: Float[Array, " n"]  # the last accepted point
    y_eval: Float[Array, " n"]  # the point the next step evaluates
    f: Scalar  # E = |r|^2 at y
    grad: Float[Array, " n"]  # J^T r at y
    gram: Float[Array, "n n"]  # J^T J at y
    second: Float[Array, "n n"]  # secant estimate of S = sum_i r_i Hess(r_i) at y
    mu: Scalar  # damping
    mu_start: Scalar
    nu: Scalar  # the factor mu grows by on the next rejection
    gain: Scalar  # the model's predicted decrease of E for the step to y_eval
    first: Bool[Array, ""]
    terminate: Bool[Array, ""]
    result: optx.RESULTS
    num_accepted: Int[Array, ""]


class CholeskyLevenbergMarquardt(optx.AbstractLeastSquaresSolver):
    """Levenberg-Marquardt on the normal equations with Nielsen's damping update.

    For a 1-D parameter vector `y` of a few dozen entries at most and residuals of any
    shape (flattened). Parameters the residuals do not depend on (a zero Jacobian
    column) keep their value.

    **Arguments:**

    - `rtol`, `atol`: the solve ends after an accepted step that lowered `E = |r|^2` by
      at most `rtol * E + atol`.
    - `norm`: unused by the test above; kept for optimistix's interface.
    - `secant`: estimate the second-order term of the Hessian (module docstring);
      `False` is plain Levenberg-Marquardt on `J^T J`.
    """

    rtol: float | Scalar  # a traced scalar in the gradient's phases
    atol: float | Scalar
    norm: Callable[[PyTree], Scalar] = optx.max_norm
    secant: bool = eqx.field(default=True, static=True)

    def init(self, fn, y, args, options, f_struct, aux_struct, tags) -> _State:
        n = y.shape[0]
        zero = jnp.zeros((), y.dtype)
        return _State(
            y=y,
            y_eval=y,
            f=jnp.asarray(jnp.inf, y.dtype),
            grad=jnp.zeros_like(y),
            gram=jnp.zeros((n, n), y.dtype),
            second=jnp.zeros((n, n), y.dtype),
            mu=zero,
            mu_start=zero,
            nu=jnp.asarray(2.0, y.dtype),
            gain=zero,
            first=jnp.array(True),
            terminate=jnp.array(False),
            result=optx.RESULTS.successful,
            num_accepted=jnp.zeros((), jnp.int32),
        )

    def step(self, fn, y, args, options, state: _State, tags):
        def residuals(z):
            r = fn(z, args)[0].reshape(-1)
            return r, r

        jac, r = jax.jacfwd(residuals, has_aux=True)(state.y_eval)  # (R, n), (R,)
        # a barrier, so XLA does not fuse the Jacobian's computation into the products
        # below (it would recompute it for every entry: twice the step's time)
        jac, r = jax.lax.optimization_barrier((jac, r))
        f_new = jnp.sum(r * r)
        finite = jnp.isfinite(f_new)
        drop = state.f - f_new
        rho = drop / jnp.where(state.gain > 0, state.gain, 1.0)  # gain ratio
        accept = state.first | (finite & (drop > 0) & (state.gain > 0))
        gram_new = jac.T @ jac
        grad_new = jac.T @ r
        # Nielsen's update (Madsen et al. eq. 3.16): shrink mu by up to 3 on a good step,
        # grow it by nu (doubling on every further rejection) on a bad one
        mu_first = jnp.asarray(INITIAL_DAMPING, y.dtype)
        mu = jnp.where(
            state.first,
            mu_first,
            jnp.where(
                accept,
                state.mu * jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3),
                state.mu * state.nu,
            ),
        )
        nu = jnp.where(accept, 2.0, 2.0 * state.nu)
        mu_start = jnp.where(state.first, mu_first, state.mu_start)
        stuck = mu > MAX_DAMPING * mu_start
        y_acc = jnp.where(accept, state.y_eval, state.y)
        f = jnp.where(accept, f_new, state.f)
        grad = jnp.where(accept, grad_new, state.grad)
        gram = jnp.where(accept, gram_new, state.gram)
        second = state.second
        if self.secant:
            second = jnp.where(
                accept & ~state.first,
                _secant_update(
                    state.second, state.y_eval - state.y, grad_new - state.grad, state.gram
                ),
                second,
            )
        # the next step from the accepted point: (H + mu D) p = -J^T r, with Marquardt's
        # scaling D = diag(J^T J) (invariant to the scale of each parameter), floored so a
        # parameter the residuals do not depend on keeps its value
        diag = jnp.diag(gram)
        scale = jnp.diag(jnp.maximum(diag, SCALE_FLOOR * jnp.max(diag) + jnp.finfo(y.dtype).tiny))
        if self.secant:  # both models in one (batched) factorisation: half the code
            ps, gains = jax.vmap(_model_step, in_axes=(0, None, None))(
                jnp.stack([gram + second, gram]), mu * scale, grad
            )
            use = jnp.all(jnp.isfinite(ps[0])) & (gains[0] > 0)
            p, gain = jnp.where(use, ps[0], ps[1]), jnp.where(use, gains[0], gains[1])
        else:
            p, gain = _model_step(gram, mu * scale, grad)
        p = jnp.where(jnp.all(jnp.isfinite(p)), p, 0.0)
        # a rejected step: the same direction, shortened to the minimum of the quadratic
        # through E(0), its slope 2 g.p and the rejected E (a non-finite one: the least)
        back = state.y_eval - state.y
        slope = 2.0 * grad @ back
        curve = f_new - state.f - slope
        alpha = jnp.where(
            finite & (curve > 0), -slope / (2.0 * jnp.where(curve > 0, curve, 1.0)), BACKTRACK[0]
        )
        alpha = jnp.clip(alpha, *BACKTRACK)
        p = jnp.where(accept, p, alpha * back)
        gain = jnp.where(
            accept, gain, -(slope * alpha + jnp.where(finite, curve, 0.0) * alpha * alpha)
        )
        converged = (
            accept
            & ~state.first
            & ((drop <= self.rtol * state.f + self.atol) | (gain <= self.rtol * f + self.atol))
        )
        diverged = state.first & ~finite
        result = optx.RESULTS.where(
            diverged, optx.RESULTS.nonlinear_divergence, optx.RESULTS.successful
        )
        new = _State(
            y=y_acc,
            y_eval=y_acc + p,
            f=f,
            grad=grad,
            gram=gram,
            second=second,
            mu=mu,
            mu_start=mu_start,
            nu=nu,
            gain=gain,
            first=jnp.array(False),
            terminate=converged | stuck | diverged,
            result=result,
            num_accepted=state.num_accepted + accept.astype(jnp.int32),
        )
        return y_acc, new, None

    def terminate(self, fn, y, args, options, state: _State, tags):
        return state.terminate, state.result

    def postprocess(self, fn, y, aux, args, options, state: _State, tags, result):
        return state.y, aux, {"num_accepted_steps": state.num_accepted}


def _model_step(hess, damping, grad):
    """The step `p = -(hess + damping)^{-1} grad` and the decrease of E its quadratic
    model `E + 2 g.p + p^T hess p` predicts (Madsen et al. eq. 3.15 for E = |r|^2);
    NaN where `hess + damping` is not positive definite."""
    p = -cholesky_solve(hess + damping, grad)
    return p, -(2.0 * grad @ p + p @ hess @ p)


def _secant_update(second, s, yv, gram):
    """Dennis, Gay & Welsch's update of the estimate `second` `(n, n)` of `sum_i r_i
    Hess(r_i)` after the step `s` with the change `yv` of `g = J^T r`: sized by
    `min(1, |s.y#| / |s.S s|)`, then the symmetric rank-two correction that makes it
    map `s` to `y# = yv - J^T J s` (`gram`: `J^T J` before the step); unchanged where
    `yv.s <= 0`."""
    ysharp = yv - gram @ s
    ss = s @ second @ s
    size = jnp.where(
        ss != 0, jnp.minimum(1.0, jnp.abs(s @ ysharp) / jnp.where(ss != 0, jnp.abs(ss), 1.0)), 1.0
    )
    sized = size * second
    v = ysharp - sized @ s
    ys = yv @ s
    d = jnp.where(ys > 0, ys, 1.0)
    new = sized + (jnp.outer(v, yv) + jnp.outer(yv, v)) / d - (v @ s) * jnp.outer(yv, yv) / (d * d)
    return jnp.where(ys > 0, new, second)


def cholesky_solve(a: Float[Array, "n n"], b: Float[Array, " n"]) -> Float[Array, " n"]:
    """Solve `a x = b` for a small symmetric positive definite `a` by Cholesky, the
    elimination unrolled (static `n`): under vmap it is elementwise work over the
    batch that XLA fuses, where LAPACK's batched `potrf` and `trsm` pay a call per
    matrix (five times the whole step of the solver at 11 x 11). NaN where `a` is not
    positive definite."""
    n = a.shape[0]
    zero = jnp.zeros((), a.dtype)
    low = [[zero] * n for _ in range(n)]  # placeholders, each set before it is read
    for j in range(n):
        d = a[j, j] - sum((low[j][m] * low[j][m] for m in range(j)), jnp.zeros((), a.dtype))
        low[j][j] = jnp.sqrt(d)
        for i in range(j + 1, n):
            off = a[i, j] - sum((low[i][m] * low[j][m] for m in range(j)), jnp.zeros((), a.dtype))
            low[i][j] = off / low[j][j]
    z = [zero] * n  # L z = b
    for i in range(n):
        z[i] = (b[i] - sum((low[i][m] * z[m] for m in range(i)), jnp.zeros((), a.dtype))) / low[i][
            i
        ]
    x = [zero] * n  # L^T x = z
    for i in reversed(range(n)):
        x[i] = (
            z[i] - sum((low[m][i] * x[m] for m in range(i + 1, n)), jnp.zeros((), a.dtype))
        ) / low[i][i]
    return jnp.stack(x)
