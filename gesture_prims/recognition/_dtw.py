"""1-nearest-neighbour dynamic time warping on raw trajectories (a recognition baseline).

`dtw_distances` computes the DTW distance between every pair of trajectories of
different lengths in JAX: the textbook recursion over the cost matrix, row by row and
cell by cell, each step one vector operation over a chunk of pairs (`PAIRS_PER_CALL`,
jit-compiled once per padded length); pairs of similar lengths share a chunk, which
sweeps only the rows and columns its longest pair needs. The local cost is the Euclidean
distance between the two frames' angle vectors, degrees, with the periodic angles'
differences wrapped (azimuth and twist, as in `PrimitiveModel`); the accumulated cost
of the best warping path is divided by `T_a + T_b` so that long and short repetitions
compare fairly. An optional Sakoe-Chiba band (`band`, a fraction of normalised time)
limits the warping. experiments/benchmarks/dtw.py measures it against dtaidistance's C.
"""

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from .. import _jax  # noqa: F401  (float64)
from .._errors import InputError
from .._validate import as_array, float_array
from ._model import Labels, Recognition, _periods, _wrap, recognition_from_scores

PAIRS_PER_CALL = 128
"""Pairs per compiled call: the vector every step of the recursion works on (128 was the
fastest of 32 to 2048 on the MSRC-12 segments and on synthetic ones of 128 frames)."""
LENGTH_STEP = 32
"""The sequences are padded to a multiple of this (one compilation per padded length)."""
ROWS_STEP = 16
"""Pairs are grouped by their shorter sequence's length in steps of this, then sorted by
the longer one's (the fewest padded cells of the orders tried on MSRC-12)."""


def _round_up(n, step: int = LENGTH_STEP):
    return step * -(-n // step)


@partial(jax.jit, static_argnames=("wrap", "banded"))
def _dtw_chunk(
    a: Float[Array, "M D P"],
    la: Int[Array, " P"],
    b: Float[Array, "M D P"],
    lb: Int[Array, " P"],
    rows: Int[Array, ""],
    cols: Int[Array, ""],
    band: Float[Array, ""],
    period: Float[Array, " D"],
    wrap: bool,
    banded: bool,
) -> Float[Array, " P"]:
    """DTW of `P` pairs `(a[:la], b[:lb])` (time first, pairs last, padded to `M`
    frames), path cost / (la + lb).

    Cell by cell, row by row, each step one vector operation over the pairs: `D[i, j] =
    c[i, j] + min(min(D[i-1, j], D[i-1, j-1]), D[i, j-1])`, the row `D[i-1, :]` kept
    (and overwritten in place by row `i`). Only the first `rows` rows and `cols` columns
    (the largest `la`, `lb`) are swept; the cells past a pair's ends or outside its
    band cost inf. `wrap`: some angle is periodic; `banded`: a finite band."""
    m, _, p = b.shape
    dtype = b.dtype
    inf = jnp.asarray(jnp.inf, dtype)
    fa = jnp.maximum(la - 1, 1).astype(dtype)
    fb = jnp.maximum(lb - 1, 1).astype(dtype)
    # the band in normalised time, never narrower than one cell (a path always exists)
    # (the count in float64, as int / float promotes it, then in the band's dtype)
    cells = jnp.asarray(jnp.maximum(jnp.minimum(la, lb) - 1, 1), float)
    width = jnp.maximum(band, (1.0 / cells).astype(jnp.result_type(band)))

    def row(i, carry):
        prev, result = carry  # D[i-1, :] (M, P), the distances so far (P,)
        ai = a[i]
        corner = jnp.where(i == 0, jnp.zeros((1, p), dtype), inf)  # D[-1, -1] = 0
        up = jnp.minimum(prev, jnp.concatenate([corner, prev[:-1]], axis=0))
        row_ok = i < la

        def cell(j, carry):
            left, cur = carry  # D[i, j-1] (P,), the row so far
            diff = b[j] - ai
            if wrap:
                diff = _wrap(diff, period[:, None])
            cost = jnp.sqrt(jnp.sum(diff**2, axis=0))
            ok = row_ok & (j < lb)
            if banded:
                ok = ok & (
                    jnp.abs(jnp.asarray(i, dtype) / fa - jnp.asarray(j, dtype) / fb) <= width + 1e-9
                )
            d = jnp.where(ok, cost + jnp.minimum(up[j], left), inf)
            return d, cur.at[j].set(d)

        _, cur = jax.lax.fori_loop(0, cols, cell, (jnp.full((p,), inf), prev))
        here = jnp.take_along_axis(cur, jnp.clip(lb - 1, 0, m - 1)[None, :], axis=0)[0]
        return cur, jnp.where(i == la - 1, here, result)

    _, result = jax.lax.fori_loop(0, rows, row, (jnp.full((m, p), inf), jnp.full((p,), inf)))
    return result / (la + lb).astype(dtype)


def _pad_all(seqs: list[np.ndarray], length: int) -> tuple[np.ndarray, np.ndarray]:
    """`(length, D, N)` the sequences, zero after their ends, and their lengths."""
    d = seqs[0].shape[1]
    out = np.zeros((length, d, len(seqs)))
    for n, s in enumerate(seqs):
        out[: len(s), :, n] = s
    return out, np.array([len(s) for s in seqs], np.int32)


def _pair_distances(
    seqs: list[np.ndarray], ii: np.ndarray, jj: np.ndarray, band: float | None, period: np.ndarray
) -> np.ndarray:
    """DTW of the pairs `(seqs[ii[n]], seqs[jj[n]])`, path cost / (T_a + T_b).

    Each pair is put with its shorter sequence first (the rows; DTW is symmetric); the
    pairs are grouped by the shorter one's length (`ROWS_STEP`), sorted by the longer
    one's, and computed `PAIRS_PER_CALL` at a time, each call sweeping only the rows and
    columns its longest sequences need (every call has the same shapes: one
    compilation)."""
    padded, lens = _pad_all(seqs, _round_up(int(max(len(s) for s in seqs))))
    swap = lens[ii] > lens[jj]
    short, long_ = np.where(swap, jj, ii), np.where(swap, ii, jj)
    order = np.lexsort((lens[short], lens[long_], _round_up(lens[short], ROWS_STEP)))
    band_value = jnp.asarray(np.inf if band is None else float(band))
    wrap = bool(np.any(period > 0))
    period_j = jnp.asarray(period)
    values = np.empty(len(ii))

    def chunk(s: int) -> tuple[int, int, np.ndarray]:
        idx = order[s : s + PAIRS_PER_CALL]
        n = len(idx)
        idx = np.pad(idx, (0, PAIRS_PER_CALL - n), mode="edge")  # static shapes
        cs, cl = short[idx], long_[idx]
        out = _dtw_chunk(
            jnp.asarray(padded[:, :, cs]),
            jnp.asarray(lens[cs]),
            jnp.asarray(padded[:, :, cl]),
            jnp.asarray(lens[cl]),
            jnp.asarray(int(lens[cs].max()), jnp.int32),
            jnp.asarray(int(lens[cl].max()), jnp.int32),
            band_value,
            period_j,
            wrap=wrap,
            banded=band is not None,
        )
        return s, n, np.asarray(out)

    # one chunk per core at a time: each call is a sequential recursion on one core (the
    # compiled loop releases the GIL), so the threads run side by side
    starts = range(0, len(order), PAIRS_PER_CALL)
    with ThreadPoolExecutor(max_workers=max(1, min(os.cpu_count() or 1, len(starts)))) as pool:
        for s, n, out in pool.map(chunk, starts):
            values[order[s : s + n]] = out[:n]
    return values


def _check_seqs(name: str, seqs) -> list[np.ndarray]:
    seqs = [float_array(f"{name}[{i}]", s, 2, "(T, D)") for i, s in enumerate(seqs)]
    if not seqs:
        raise InputError(f"{name}: expected at least one trajectory, got none")
    d = seqs[0].shape[1]
    for i, s in enumerate(seqs):
        if s.ndim != 2 or s.shape[1] != d or s.shape[0] < 2:
            raise InputError(
                f"{name}[{i}]: expected shape (T, {d}) with T >= 2 frames, got shape {s.shape}"
            )
    return [np.asarray(s, np.float64) for s in seqs]


def dtw_distances(
    a: Sequence[Float[ArrayLike, "_T D"]],
    b: Sequence[Float[ArrayLike, "_T D"]] | None = None,
    band: float | None = None,
    periods: Sequence[float] | None = None,
    groups: Sequence | np.ndarray | None = None,
) -> np.ndarray:
    """DTW distance between every trajectory of `a` and every one of `b`.

    **Arguments:**

    - `a`: `A` trajectories, each `(T_i, D)` (any lengths), degrees.
    - `b`: `B` trajectories `(T_j, D)`, or None for `a` against itself (each pair is
      computed once; the diagonal is 0).
    - `band`: Sakoe-Chiba band, the largest `|i / (T_a - 1) - j / (T_b - 1)|` a path may
      take (widened to `1 / (min(T_a, T_b) - 1)` if narrower, so a path exists), or None
      for unconstrained warping.
    - `periods`: `(D,)` degrees, each angle's period (0: linear); None: `angle_periods(D)`
      (see `fit`).
    - `groups`: with `b` None, `(A,)` a group (a fold of people) per trajectory: the
      pairs within one group are not computed and are NaN (1-NN across folds never
      reads them); None: every pair.

    **Returns:** `(A, B)` the cost of the best warping path (sum of frame-to-frame
    Euclidean distances, degrees) divided by `T_a + T_b`.
    """
    seqs_a = _check_seqs("a", a)
    same = b is None
    seqs_b = seqs_a if b is None else _check_seqs("b", b)
    if seqs_b[0].shape[1] != seqs_a[0].shape[1]:
        raise InputError(
            f"b: expected {seqs_a[0].shape[1]} angles per frame like a, got {seqs_b[0].shape[1]}"
        )
    if band is not None and not band > 0:
        raise InputError(
            f"band: expected a positive fraction of the duration or None, got {band!r}"
        )
    period = _periods(periods, seqs_a[0].shape[1])
    group = None
    if groups is not None:
        group = np.asarray(groups).reshape(-1)
        if not same or group.shape != (len(seqs_a),):
            raise InputError(
                f"groups: expected one group per trajectory of a ({len(seqs_a)}) "
                f"and b None, got {group.size} groups" + ("" if same else " with b given")
            )
    if same:
        ii, jj = np.triu_indices(len(seqs_a), k=1)
        if group is not None:
            cross = group[ii] != group[jj]
            ii, jj = ii[cross], jj[cross]
        seqs = seqs_a
    else:
        ii, jj = (
            x.ravel()
            for x in np.meshgrid(np.arange(len(seqs_a)), np.arange(len(seqs_b)), indexing="ij")
        )
        seqs = seqs_a + seqs_b
        jj = jj + len(seqs_a)
    values = _pair_distances(seqs, ii, jj, band, period) if len(ii) else np.empty(0)
    if not same:
        jj = jj - len(seqs_a)
    dist = np.zeros((len(seqs_a), len(seqs_b)))
    if group is not None:
        dist[group[:, None] == group[None, :]] = np.nan
        np.fill_diagonal(dist, 0.0)
    dist[ii, jj] = values
    if same:
        dist[jj, ii] = values
    return dist


def nearest_neighbour_scores(
    dist: Float[ArrayLike, "M M_train"], train_labels: Labels, classes: Sequence[str]
) -> np.ndarray:
    """`(M, C)`: for each query row of `dist` `(M, M_train)`, the smallest distance to a
    training trajectory of each class."""
    dist = as_array("dist", dist, "(M, M_train)")
    if dist.ndim != 2 or dist.dtype.kind not in "fiu":
        raise InputError(
            f"dist: expected a real array of shape (M, M_train), got shape "
            f"{dist.shape}, dtype {dist.dtype}"
        )
    if isinstance(train_labels, str):
        raise InputError(
            f"train_labels: expected a sequence of M_train = {dist.shape[1]} "
            f"labels, got the string {train_labels!r}"
        )
    labels = np.asarray([str(v) for v in train_labels])
    if labels.shape != (dist.shape[1],):
        raise InputError(
            f"train_labels: expected one label per column of dist "
            f"(M_train = {dist.shape[1]}), got {labels.size}"
        )
    absent = [c for c in classes if not np.any(labels == str(c))]
    if absent:
        raise InputError(
            f"classes: expected classes found in train_labels, got {absent!r} "
            "with no training trajectory"
        )
    return np.stack([dist[:, labels == c].min(axis=1) for c in classes], axis=1)


@dataclass(frozen=True)
class DTWClassifier:
    """1-nearest-neighbour DTW classifier: the training trajectories and their labels.

    - `trajectories`: the `M` raw training trajectories `(T_i, D)`, degrees.
    - `labels`: `(M,)` their classes; `classes` the class names in order of appearance.
    - `band`: the Sakoe-Chiba band (None: unconstrained); `periods`: see `dtw_distances`.
    """

    trajectories: tuple[np.ndarray, ...]
    labels: np.ndarray
    classes: tuple[str, ...]
    band: float | None = None
    periods: tuple[float, ...] | None = None

    def scores(self, trajectories: Sequence[Float[ArrayLike, "_T D"]]) -> np.ndarray:
        """`(M, C)` distance of each query trajectory to its nearest training trajectory of
        each class (`dtw_distances` units)."""
        dist = dtw_distances(
            list(trajectories), list(self.trajectories), band=self.band, periods=self.periods
        )
        return nearest_neighbour_scores(dist, self.labels, self.classes)

    def classify(self, trajectories: Sequence[Float[ArrayLike, "_T D"]]) -> Recognition:
        """Nearest class and confidence (`1 - d_best / d_second`); never rejects."""
        return recognition_from_scores(self.scores(trajectories), self.classes)

    def predict(self, trajectories: Sequence[Float[ArrayLike, "_T D"]]) -> np.ndarray:
        """`(M,)` the class of each query's nearest training trajectory."""
        return self.classify(trajectories).best


def fit_dtw(
    trajectories: Sequence[Float[ArrayLike, "_T D"]],
    labels: Labels,
    band: float | None = None,
    periods: Sequence[float] | None = None,
) -> DTWClassifier:
    """A `DTWClassifier` from raw (not resampled) training trajectories `(T_i, D)` degrees
    and their labels `(M,)`; `band`, `periods` as for `dtw_distances`."""
    seqs = _check_seqs("trajectories", trajectories)
    names = np.asarray([str(v) for v in labels])
    if len(names) != len(seqs):
        raise InputError(
            f"labels: expected one label per trajectory ({len(seqs)}), got {len(names)}"
        )
    per = None if periods is None else tuple(float(p) for p in periods)
    return DTWClassifier(tuple(seqs), names, tuple(dict.fromkeys(names.tolist())), band, per)
