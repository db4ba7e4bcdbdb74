"""gesture-prims: motion primitives in human body gestures.

Implements and extends Reng, Moeslund & Granum, "Finding Motion Primitives in
Human Body Gestures" (GW 2005). Importing the package turns on JAX's float64
mode (``jax_enable_x64``); pass float32 arrays for the accelerator mode.
"""

from . import _jax  # noqa: F401, I001  (float64 before anything else)
from . import ingest, io, kinematics, recognition
from ._criterion import criterion, mean_curve, reconstruct, sample_grid, total_error
from ._errors import InputError
from ._gradient import Gradient
from ._primitives import Primitives, find_primitives, solver_message
from ._resample import resample, resample_many
from ._segment import SegmentParams, segment_gestures, split_repetitions
from ._spline import cubic_spline
from ._stats import TrajectoryStats, density_weights, trajectory_stats

__version__ = "0.1.0"

__all__ = [
    "ingest",
    "io",
    "kinematics",
    "recognition",
    "Gradient",
    "InputError",
    "Primitives",
    "SegmentParams",
    "TrajectoryStats",
    "criterion",
    "cubic_spline",
    "density_weights",
    "find_primitives",
    "mean_curve",
    "reconstruct",
    "resample",
    "resample_many",
    "sample_grid",
    "segment_gestures",
    "solver_message",
    "split_repetitions",
    "total_error",
    "trajectory_stats",
]
