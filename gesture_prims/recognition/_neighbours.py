"""Nearest training repetitions at the primitives (beyond the paper).

The class model of `_model.py` is one Gaussian per primitive: it scores how far a
repetition is from the class's *mean* configuration. A gesture class performed by
thirty people is not one blob: people duck deep or shallow, throw overarm or sidearm.
With ``fit(..., neighbours=n)`` the distance of a repetition `x` to class `c` is
instead the mean over the `n` nearest training repetitions `x_r` of class `c` of

    d_c(x, x_r) = (1/k) sum_k w_ck(x)^T w_ck(x_r),    w_ck(z) = L_ck^T wrap(z(t_ck) - mu_ck)

i.e. the squared Mahalanobis distance between the two repetitions' configurations at
the class's k primitive times, in a metric `L_ck L_ck^T = S_reg^-1` (periodic angles
wrapped about the class mean). `fit`'s `metric` picks `S`: ``"pooled"`` (the default),
the within-class covariance at those times pooled over every class, so that all
classes are measured alike; ``"class"``, the class's own covariance (the Gaussian
model's), under which a broad class (a continuous circling) is near every repetition.
It is still recognition from the primitives only: `k x D` numbers per repetition and
class, against 1-NN DTW's every frame. No time tolerance is searched
(the configurations are compared at the primitive times).

The reject threshold of class `c` is, as for the Gaussian model, `reject_scale` times
the `reject_quantile` quantile of its training repetitions' held-out distances: each
repetition against the class's repetitions of the other subjects (folds).
"""

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int


def _whitened(
    z: Float[Array, "M N D"],
    times: Float[Array, " K"],
    mask: Bool[Array, " K"],
    mean: Float[Array, "K D"],
    chol: Float[Array, "K D D"],
    period: Float[Array, " D"],
) -> Float[Array, "M K D"]:
    """`w_k(z)` of every repetition at one class's primitive times; 0 in unused slots."""
    from ._model import _wrap, spline_basis

    t = jnp.where(mask, times, 0.5)
    at = jnp.einsum("kn,mnd->mkd", spline_basis(z.shape[1], t, z.dtype), z)  # (M, K, D)
    dev = _wrap(at - mean[None], period)
    w = jnp.einsum("mkd,kde->mke", dev, chol)
    return jnp.where(mask[None, :, None], w, 0.0)


def _smallest(d2: Float[Array, "M R"], n: int) -> Float[Array, "M n"]:
    """Each row's `n` smallest entries, ascending (inf where a row has fewer finite)."""
    # n passes of a row minimum, each masking the entry it took: for the few neighbours
    # asked for, ten times faster on the CPU than `lax.top_k` or a sort
    out = []
    for _ in range(n):
        i = jnp.argmin(d2, axis=-1)
        out.append(jnp.take_along_axis(d2, i[..., None], axis=-1)[..., 0])
        d2 = jnp.where(jnp.arange(d2.shape[-1]) == i[..., None], jnp.inf, d2)
    return jnp.stack(out, axis=-1)


def _mean_smallest(d2: Float[Array, "M R"], n: int) -> Float[Array, " M"]:
    """The mean of each row's `n` smallest entries (inf where a row has fewer finite)."""
    return jnp.mean(_smallest(d2, n), axis=-1)


def _pairwise(a: Float[Array, "M K D"], b: Float[Array, "R K D"]) -> Float[Array, "M R"]:
    a2 = a.reshape(a.shape[0], -1)
    b2 = b.reshape(b.shape[0], -1)
    d2 = jnp.sum(a2**2, 1)[:, None] + jnp.sum(b2**2, 1)[None, :] - 2.0 * a2 @ b2.T
    return jnp.maximum(d2, 0.0)  # rounding: never below 0


class NeighbourModel(NamedTuple):
    """What the nearest-repetition distances of `C` classes read (a pytree of arrays):

    - `times` `(C, K)`: each class's primitive times in [0, 1], `mask` `(C, K)` the slots
      in use (a class with fewer primitives is padded);
    - `mean` `(C, K, D)` degrees, the class mean at its times (`mu_ck`), and `chol`
      `(C, K, D, D)` the lower Cholesky factor `L_ck` of the metric;
    - `train` `(C, R, N, D)` degrees, each class's training repetitions, `weight` `(C, R)`
      1 for a repetition, 0 for padding;
    - `period` `(D,)` degrees, each angle's period (0: not periodic).
    """

    times: Float[Array, "C K"]
    mask: Bool[Array, "C K"]
    mean: Float[Array, "C K D"]
    chol: Float[Array, "C K D D"]
    train: Float[Array, "C R N D"]
    weight: Float[Array, "C R"]
    period: Float[Array, " D"]


def neighbour_scores(
    x: Float[Array, "M N D"], model: NeighbourModel, n: int
) -> Float[Array, "M C"]:
    """`(M, C)`: each repetition's mean distance to its `n` nearest training repetitions
    of every class (the module doc's `d_c`)."""
    return jnp.mean(nearest_distances(x, model, n), axis=-1)


@partial(jax.jit, static_argnames="n")
def nearest_distances(
    x: Float[Array, "M N D"], model: NeighbourModel, n: int
) -> Float[Array, "M C n"]:
    """`(M, C, n)`: each repetition's distances `d_c(x, x_r)` to its `n` nearest training
    repetitions of every class, ascending (inf where a class has fewer)."""
    k = jnp.maximum(jnp.sum(model.mask, axis=1), 1)
    period = model.period

    def per_class(tc, mc, mu, ch, tr, wt, kc):
        d2 = _pairwise(_whitened(x, tc, mc, mu, ch, period), _whitened(tr, tc, mc, mu, ch, period))
        d2 = d2 / kc.astype(d2.dtype)  # the count cast, not promoted
        return _smallest(jnp.where(wt[None] > 0, d2, jnp.inf), n)

    m = model
    return jax.vmap(per_class, out_axes=1)(m.times, m.mask, m.mean, m.chol, m.train, m.weight, k)


@partial(jax.jit, static_argnames="n")
def held_out_neighbour_scores(
    model: NeighbourModel, fold: Int[Array, "C R"], n: int
) -> Float[Array, "C R"]:
    """`(C, R)`: each training repetition's distance to the `n` nearest repetitions of its
    class in the other folds (subjects); NaN for padding or where none is left."""
    k = jnp.maximum(jnp.sum(model.mask, axis=1), 1)
    period = model.period

    def per_class(tc, mc, mu, ch, tr, wt, fd, kc):
        w = _whitened(tr, tc, mc, mu, ch, period)
        d2 = _pairwise(w, w)
        d2 = d2 / kc.astype(d2.dtype)  # the count cast, not promoted
        other = (wt[None] > 0) & (fd[None, :] != fd[:, None])
        d = _mean_smallest(jnp.where(other, d2, jnp.inf), n)
        return jnp.where((wt > 0) & jnp.isfinite(d), d, jnp.nan)

    m = model
    return jax.vmap(per_class)(m.times, m.mask, m.mean, m.chol, m.train, m.weight, fold, k)
