"""Datasets shared by the experiment scripts."""

import tempfile
from pathlib import Path

import numpy as np

from gesture_prims._config import Config, DatasetConfig
from gesture_prims._pipeline import load_repetitions


def default_gestures(
    subjects: int = 3, reps: int = 10, seed: int = 0
) -> tuple[np.ndarray, list[str]]:
    """The simulated eight gestures through the whole chain (FASTRAK recordings ->
    angles -> segments -> repetitions resampled to N = 100): X `(8, R, 100, 4)`
    degrees (R: the fewest repetitions any gesture kept) and the gesture names."""
    cfg = Config(dataset=DatasetConfig(subjects=subjects, reps=reps, seed=seed))
    with tempfile.TemporaryDirectory() as work:
        found = load_repetitions(cfg, Path(work))
    r = min(x.shape[0] for x in found.x)
    return np.stack([x[:r] for x in found.x]), found.names
