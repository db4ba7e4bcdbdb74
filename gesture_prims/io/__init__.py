"""Real motion-capture files and the dataset format.

- MSRC-12 Kinect recordings (`load_msrc12`, `load_msrc12_folder`; `tag_segments`, the
  repetitions its action points mark), see `_msrc12.py`.
- BVH skeletons (`load_bvh`, `bvh_arm_angles`), see `_bvh.py`.
- One's own angle files as CSV with a manifest (`read_angle_csv`, `csv_dataset`) and
  which own-data folder a path is (`own_data_kind`), see `_csv.py`.
- Datasets of resampled repetitions on disk (`save_dataset`, `load_dataset`,
  `build_dataset`, `msrc12_dataset`), see `_dataset.py`.

Plain Python/NumPy; nothing here runs under jit.
"""

from ._bvh import (
    BvhMotion,
    bvh_arm_angles,
    bvh_arm_joints,
    bvh_dataset,
    bvh_limb_angles,
    bvh_limb_joints,
    load_bvh,
)
from ._csv import AngleTable, csv_dataset, own_data_kind, own_dataset, read_angle_csv
from ._dataset import (
    Dataset,
    ManifestRow,
    Recording,
    build_dataset,
    load_dataset,
    msrc12_dataset,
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
    "csv_dataset",
    "own_data_kind",
    "own_dataset",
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
    "build_dataset",
    "bvh_arm_angles",
    "bvh_arm_joints",
    "bvh_dataset",
    "bvh_limb_angles",
    "bvh_limb_joints",
    "list_msrc12",
    "load_bvh",
    "load_dataset",
    "load_msrc12",
    "load_msrc12_folder",
    "msrc12_dataset",
    "tag_segments",
    "read_msrc12_csv",
    "read_msrc12_tags",
    "save_dataset",
]
