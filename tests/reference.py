"""Plain NumPy / SciPy reference of the paper's method, written the way a researcher
would: loops, `scipy.interpolate.CubicSpline`, no JAX. Tests compare the package
against it; it is deliberately independent of the package's code."""

import numpy as np
from scipy.interpolate import CubicSpline


def stats(x: np.ndarray):
    """x (R, N, D) -> mean (N, D), cov (N, D, D) with ddof = 1, one sample at a time."""
    r, n, d = x.shape
    mean = x.mean(axis=0)
    cov = np.empty((n, d, d))
    for j in range(n):
        cov[j] = np.cov(x[:, j, :], rowvar=False, ddof=1)
    return mean, cov


def density(cov: np.ndarray, kind: str, eps: float = 1e-9) -> np.ndarray:
    n, d, _ = cov.shape
    out = np.empty((n, d))
    for j in range(n):
        if kind == "det":
            out[j] = np.linalg.det(cov[j] + eps * np.eye(d)) ** -0.5
        elif kind == "diag":
            out[j] = 1.0 / (np.diag(cov[j]) + eps)
        else:
            out[j] = 1.0
    return out


def criterion(mean, beta, w, knots, bc):
    """lambda(t_j) for the reconstruction through the sorted sample indices `knots`."""
    n = mean.shape[0]
    t = np.arange(n) / (n - 1)
    knots = sorted(knots)
    recon = CubicSpline(t[knots], mean[knots], bc_type=bc)(t)
    return np.sum(w * beta * (mean - recon) ** 2, axis=1)


def error(mean, beta, w, knots, bc):
    return float(criterion(mean, beta, w, knots, bc).sum())


def local_search(mean, beta, w, knots, order, e, bc):
    """Best single one-sample move (time order, -1 before +1, first on ties) until none
    lowers E by more than rounding. `knots` sorted including both endpoints; `order`
    the primitives in selection order. Returns the new knots, order and E."""
    knots, order = list(knots), list(order)
    while True:
        best_e, best = np.inf, None
        for r in range(1, len(knots) - 1):
            for step in (-1, 1):
                new = knots[r] + step
                if new == knots[r - 1] or new == knots[r + 1]:
                    continue
                trial = knots.copy()
                trial[r] = new
                e_trial = error(mean, beta, w, trial, bc)
                if e_trial < best_e:
                    best_e, best = e_trial, (r, new)
        # the package's documented tolerance: a move must gain more than rounding,
        # 1e-10 of E plus 256 eps^2 sum w beta m^2 (gesture_prims._select.local_tolerance)
        scale = float(np.sum(w * beta * mean**2))
        tol = 1e-10 * e + 256 * np.finfo(float).eps ** 2 * scale
        if best is None or not best_e < e - tol:
            return knots, order, e
        r, new = best
        order[order.index(knots[r])] = new
        knots[r] = new
        e = best_e


def select(mean, beta, k, w=(0.25,) * 4, bc="natural", local=False):
    """Greedy (optionally + local) selection: order (k,), error curve (k + 1,), sets per k."""
    n = mean.shape[0]
    w = np.asarray(w)
    knots, order = [0, n - 1], []
    curve = [error(mean, beta, w, knots, bc)]
    per_k = []
    for _ in range(k):
        lam = criterion(mean, beta, w, knots, bc)
        lam[knots] = -np.inf
        j = int(np.argmax(lam))
        order.append(j)
        knots = sorted(knots + [j])
        e = error(mean, beta, w, knots, bc)
        if local:
            knots, order, e = local_search(mean, beta, w, knots, order, e, bc)
        curve.append(e)
        per_k.append(list(order))
    return np.array(order), np.array(curve), per_k
