"""Real motion-capture files and the dataset format.

- MSRC-12 Kinect recordings (`load_msrc12`, `load_msrc12_folder`; `tag_segments`, the
  repetitions its action points mark), see `_msrc12.py`.
- BVH skeletons (`load_bvh`, `bvh_arm_angles`), see `_bvh.py`.
- One's own angle files as CSV with a manifest (`read_angle_csv`) and which own-data
  folder a path is (`own_data_kind`), see `_csv.py`.
- The dataset format: resampled repetitions on disk (`save_dataset`, `load_dataset`,
  `Dataset`, `ManifestRow`) and the continuous recordings they are cut from
  (`Recording`), see `_dataset.py`.

Plain Python/NumPy: nothing here imports JAX or the package's numerics. The builders
that cut recordings into repetitions and resample them sit above, with the pipeline:
`gesture_prims.build_dataset`, `msrc12_dataset`, `csv_dataset`, `own_dataset`,
`bvh_dataset` (`gesture_prims/_datasets.py`).
"""

import warnings

from ._bvh import (
    BvhMotion,
    bvh_arm_angles,
    bvh_arm_joints,
    bvh_limb_angles,
    bvh_limb_joints,
    load_bvh,
)
from ._csv import AngleTable, own_data_kind, read_angle_csv
from ._dataset import (
    Dataset,
    ManifestRow,
    Recording,
    load_dataset,
    save_dataset,
)
from ._msrc12 import (
    GESTURE_NAMES,
    JOINT_NAMES,
    KINECT_MIN_FLEXION,
    LIMB_JOINTS,
    Msrc12Folder,
    Msrc12Recording,
    Skipped,
    find_tagstream,
    is_msrc12_name,
    list_msrc12,
    load_msrc12,
    load_msrc12_folder,
    read_msrc12_csv,
    read_msrc12_tags,
    tag_segments,
)

__all__ = [
    "AngleTable",
    "own_data_kind",
    "read_angle_csv",
    "GESTURE_NAMES",
    "JOINT_NAMES",
    "KINECT_MIN_FLEXION",
    "LIMB_JOINTS",
    "Msrc12Folder",
    "Skipped",
    "find_tagstream",
    "is_msrc12_name",
    "BvhMotion",
    "Dataset",
    "ManifestRow",
    "Msrc12Recording",
    "Recording",
    "bvh_arm_angles",
    "bvh_arm_joints",
    "bvh_limb_angles",
    "bvh_limb_joints",
    "list_msrc12",
    "load_bvh",
    "load_dataset",
    "load_msrc12",
    "load_msrc12_folder",
    "tag_segments",
    "read_msrc12_csv",
    "read_msrc12_tags",
    "save_dataset",
]


# The builders moved up to `gesture_prims` (they segment and resample through JAX); their
# old names here still work, loaded on first use, so that importing io never loads the
# pipeline.
_MOVED = ("build_dataset", "bvh_dataset", "csv_dataset", "msrc12_dataset", "own_dataset")


def __getattr__(name: str):
    if name in _MOVED:
        import gesture_prims

        warnings.warn(
            f"gesture_prims.io.{name} is now gesture_prims.{name}; the io name will go",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(gesture_prims, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
