"""Recognising gestures from their primitives (beyond the paper).

- `fit`: one Gaussian model per gesture at its primitive times; `model.predict(X)`,
  `model.scores(X)`, `model.classify(X)` (labels, confidence, "none of these");
  `model.at_k(k)` for fewer primitives from the same placement;
  ``fit(..., neighbours=1)`` / `model.with_neighbours(1)` scores by the nearest training
  repetition at the primitives (in the pooled within-class metric, `_neighbours.py`);
  `select_neighbours(model)` chooses how many and the metric's shrinkage by
  cross-validation over the training subjects (`_selection.py`).
- `Learned`: the options of ``fit(..., method="learned")``, primitive times learnt for
  recognition (a classification loss, held out by subject) from a reconstruction start.
- Baselines: `fit_trajectory` (Mahalanobis over the whole resampled trajectory) and
  `fit_dtw` / `dtw_distances` (1-nearest-neighbour dynamic time warping on the raw
  trajectories).
- Streaming: `StreamRecogniser` segments a continuous stream and classifies each gesture
  as it ends; `recognise_recording` replays (or follows, live) a FASTRAK recording.
- The experiment behind ``gesture-prims recognise``: `run_recognition`, `evaluate`,
  `load_labelled`, `load_recognition_config`, `RecognitionConfig`.

Numerics are JAX (float64, jitted, batched over repetitions, classes and primitives);
I/O is plain Python/NumPy.
"""

from ._data import LabelledData, Stream, load_labelled
from ._dtw import DTWClassifier, dtw_distances, fit_dtw, nearest_neighbour_scores
from ._evaluate import evaluate
from ._experiment import run_recognition
from ._learn import Learned
from ._model import (
    ARM_PERIODS,
    PrimitiveModel,
    Recognition,
    fit,
    fit_trajectory,
    recognition_from_scores,
)
from ._rconfig import RecognitionConfig, load_recognition_config
from ._selection import Selection, select_neighbours
from ._stream import Event, StreamRecogniser, recognise_recording, recognise_stream

__all__ = [
    "ARM_PERIODS",
    "DTWClassifier",
    "Event",
    "LabelledData",
    "Learned",
    "PrimitiveModel",
    "Recognition",
    "RecognitionConfig",
    "Selection",
    "Stream",
    "StreamRecogniser",
    "dtw_distances",
    "evaluate",
    "fit",
    "fit_dtw",
    "fit_trajectory",
    "load_labelled",
    "load_recognition_config",
    "nearest_neighbour_scores",
    "recognise_recording",
    "recognise_stream",
    "recognition_from_scores",
    "run_recognition",
    "select_neighbours",
]
