"""gesture-prims: motion primitives in human body gestures.

Implements and extends Reng, Moeslund & Granum, "Finding Motion Primitives in
Human Body Gestures" (GW 2005). Importing the package turns on JAX's float64
mode (``jax_enable_x64``); pass float32 arrays for the accelerator mode.
"""

from . import _jax  # noqa: F401, I001  (float64 before anything else)
from typing import TYPE_CHECKING
from ._criterion import criterion, mean_curve, reconstruct, sample_grid, total_error
from ._errors import InputError
from ._methods import AbstractMethod, Exhaustive, Gradient, Greedy, Local
from ._parallel import find_primitives_sharded
from ._primitives import Primitives, find_primitives, solver_message
from ._resample import resample, resample_many
from ._segment import SegmentParams, segment_gestures, split_repetitions
from ._spline import cubic_spline
from ._stats import TrajectoryStats, density_weights, trajectory_stats
from ._version import __version__ as __version__


# The subpackages load on first use (`gp.io`, `import gesture_prims.recognition`, ...):
# a script that only finds primitives does not pay for the recognition models, the
# tracker driver or the file readers (and pyserial) at import, part of a warm start
# (README, "Compilation cache").
_SUBPACKAGES = ("ingest", "io", "kinematics", "recognition")

# The dataset builders load with the file readers, on first use, for the same reason.
_DATASET_BUILDERS = ("build_dataset", "bvh_dataset", "csv_dataset", "msrc12_dataset", "own_dataset")

if TYPE_CHECKING:
    from . import ingest, io, kinematics, recognition
    from ._datasets import build_dataset, bvh_dataset, csv_dataset, msrc12_dataset, own_dataset


def __getattr__(name: str):
    import importlib

    if name in _SUBPACKAGES:
        module = importlib.import_module(f".{name}", __name__)
        globals()[name] = module
        return module
    if name in _DATASET_BUILDERS:
        value = getattr(importlib.import_module("._datasets", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_SUBPACKAGES) | set(_DATASET_BUILDERS))


__all__ = [
    "ingest",
    "io",
    "kinematics",
    "recognition",
    "AbstractMethod",
    "Exhaustive",
    "Gradient",
    "Greedy",
    "InputError",
    "Local",
    "Primitives",
    "SegmentParams",
    "TrajectoryStats",
    "build_dataset",
    "bvh_dataset",
    "criterion",
    "csv_dataset",
    "cubic_spline",
    "density_weights",
    "find_primitives",
    "find_primitives_sharded",
    "mean_curve",
    "msrc12_dataset",
    "own_dataset",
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
