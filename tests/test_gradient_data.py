"""The gradient method's results are sets of distinct samples, on real and simulated data
(DESIGN.md: times a sample spacing apart and from the endpoints, distinct nearest
samples). Its own file so that the two pytest workers share the gradient tests."""

import functools
from pathlib import Path

import numpy as np
import pytest
from conftest import MSRC12

import gesture_prims as gp


@functools.cache
def _shared_and_simulated_gestures():
    """Every gesture of the simulated set and of the shared MSRC-12 files, N = 40."""
    import tempfile

    from gesture_prims._config import Config, DatasetConfig, ResamplingConfig
    from gesture_prims._pipeline import load_repetitions

    cfg = Config(
        dataset=DatasetConfig(subjects=2, reps=3, seed=4), resampling=ResamplingConfig(n=40)
    )
    with tempfile.TemporaryDirectory() as work:
        sets = list(load_repetitions(cfg, Path(work)).x)
    if MSRC12.is_dir():
        ds = gp.msrc12_dataset(MSRC12, n=40)
        sets += [ds.repetitions(g) for g in range(len(ds.names))]
    return sets


@pytest.mark.slow
@pytest.mark.parametrize("boundary", ["natural", "not-a-knot"])
def test_gradient_primitives_are_distinct_samples(boundary):
    """On every gesture of the simulated and the shared MSRC-12 data, every density and
    every k: times a sample apart (and from the ends), distinct nearest samples."""
    sets = _shared_and_simulated_gestures()
    k = 10
    n = 40
    means, betas = [], []  # every gesture with every density, in one batch
    for kind in ("none", "det", "diag"):
        for x in sets:
            st = gp.trajectory_stats(x)
            means.append(np.asarray(st.mean))
            betas.append(np.asarray(gp.density_weights(st.cov, kind)))
    res = gp.find_primitives(
        np.stack(means),
        np.stack(betas),
        n_primitives=k,
        boundary=boundary,
        method=gp.Gradient(n_starts=2),
    )
    tk = np.asarray(res.times_per_k)
    ik = np.asarray(res.indices_per_k)
    for row in range(k):
        t = np.sort(tk[:, row, : row + 1], axis=1)
        gaps = np.diff(
            np.concatenate([np.zeros((len(t), 1)), t, np.ones((len(t), 1))], axis=1), axis=1
        )
        assert np.all(gaps >= (1 - 1e-9) / (n - 1)), row
        idx = ik[:, row, : row + 1]
        assert all(len(set(r)) == row + 1 for r in idx), row
        assert np.all((idx >= 1) & (idx <= n - 2))
        gp.reconstruct(np.stack(means), tk[:, row], boundary)  # accepts every result
