"""MSRC-12 Kinect gesture recordings (Fothergill et al., CHI 2012).

One recording is a pair of files with the same stem:

- ``NAME.csv``: space separated, no header, one line per frame, 81 numbers: the
  timestamp in microseconds, then 20 Kinect v1 joints x (x, y, z, w), metres,
  camera space (y up, z away from the sensor, the subject's right shoulder at
  the larger x). Frames whose 80 joint values are all zero carry no skeleton
  (before the tracker locks on, after it loses the subject); they are dropped.
- ``NAME.tagstream``: header ``XQPCTick;Tag``, then one line per repetition,
  ``<tick>;<gesture name>``, marking the repetition's *action point*. A tick
  converts to the csv time base by ``t_us = (tick * 1000 + 49875 // 2) // 49875``
  (integer arithmetic); the tag's frame is the kept frame nearest in time.

The file name ``P<A>_<B>_<C>_p<D>`` gives the instruction modality (A_B), the
gesture id (C) and the subject (D).

Arm angles: the torso frame comes from SPINE, SHOULDER_CENTER and the two
shoulders (`torso_frame_from_joints`); the arm chain is SHOULDER, ELBOW, WRIST
of the chosen side, the left arm mirrored so its angles read like a right
arm's. Kinect gives positions only, so the humeral twist is defined by the
forearm and is interpolated where the elbow is straight (see
`gesture_prims.kinematics`).
"""

import dataclasses
import os
import re
from pathlib import Path

import numpy as np

from .._errors import InputError
from ..kinematics import arm_angles, torso_frame_from_joints

JOINT_NAMES = (
    "HIP_CENTER", "SPINE", "SHOULDER_CENTER", "HEAD",
    "SHOULDER_LEFT", "ELBOW_LEFT", "WRIST_LEFT", "HAND_LEFT",
    "SHOULDER_RIGHT", "ELBOW_RIGHT", "WRIST_RIGHT", "HAND_RIGHT",
    "HIP_LEFT", "KNEE_LEFT", "ANKLE_LEFT", "FOOT_LEFT",
    "HIP_RIGHT", "KNEE_RIGHT", "ANKLE_RIGHT", "FOOT_RIGHT",
)
"""The 20 Kinect v1 joints in file order (NUI_SKELETON_POSITION_* order)."""

GESTURE_NAMES = {
    1: "lift outstretched arms",
    2: "Duck",
    3: "Push right",
    4: "Goggles",
    5: "Wind it up",
    6: "Shoot",
    7: "Bow",
    8: "Throw",
    9: "Had enough",
    10: "Change weapon",
    11: "Beat both",
    12: "Kick",
}
"""MSRC-12 gesture ids and names (the tagstreams' spelling where this subset has them)."""

N_COLUMNS = 1 + 4 * len(JOINT_NAMES)
TICKS_PER_MS = 49875
"""Tagstream ticks per millisecond: `t_us = (tick * 1000 + 49875 // 2) // 49875`."""

_ARM = {"right": (8, 9, 10), "left": (4, 5, 6)}
_STEM = re.compile(r"^P(\d+)_(\d+)_(\d+)_p(\d+)$")


@dataclasses.dataclass(frozen=True, eq=False)
class Msrc12Recording:
    """One MSRC-12 recording, the frames without a skeleton dropped.

    - `path`: the ``.csv`` file.
    - `times`: `(T,)` seconds from the first kept frame (the csv timestamps,
      which jitter around 33 ms).
    - `timestamps`: `(T,)` int64, the csv timestamps in microseconds.
    - `frames`: `(T,)` int, the csv line (0-based) of each kept frame.
    - `joints`: `(T, 20, 3)` metres, Kinect camera space, `JOINT_NAMES` order.
    - `angles`: `(T, 4)` degrees, elevation, azimuth, twist, flexion of the
      `side` arm (`gesture_prims.kinematics.arm_angles`).
    - `side`: ``"right"`` or ``"left"``.
    - `tag_times`: `(K,)` seconds on the `times` axis, one action point per
      tagged repetition, in file order.
    - `tag_frames`: `(K,)` int, index into `times` of the frame nearest each tag.
    - `tag_names`: the tags' text, e.g. ``"G3  Push right"``.
    - `gesture`: gesture id (1..12) from the file name; `gesture_name` its name.
    - `subject`: subject id from the file name, e.g. ``"p05"``.
    - `instruction`: instruction-modality code from the file name, e.g. ``"2_2"``.
    """

    path: Path
    times: np.ndarray
    timestamps: np.ndarray
    frames: np.ndarray
    joints: np.ndarray
    angles: np.ndarray
    side: str
    tag_times: np.ndarray
    tag_frames: np.ndarray
    tag_names: tuple[str, ...]
    gesture: int
    gesture_name: str
    subject: str
    instruction: str

    @property
    def name(self) -> str:
        """The file stem, e.g. ``"P2_2_3_p05"``."""
        return self.path.stem

    @property
    def rate(self) -> float:
        """Median frame rate, Hz."""
        return float(1.0 / np.median(np.diff(self.times)))


def _read_text(path: Path, what: str) -> str:
    if not path.is_file():
        raise InputError(f"{path}: {what} file not found")
    try:
        return path.read_text(encoding="ascii")
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: expected an ASCII text file, byte {e.start} is not") from e


def read_msrc12_csv(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Parse one MSRC-12 ``.csv`` file as it is, no frame dropped.

    **Returns:** `(timestamps (F,) int64 microseconds, joints (F, 20, 3) metres)`.

    Raises `InputError` naming the file and line for a missing file, an empty
    file, a line without 81 numbers, a value that is not a number, or a
    timestamp that is not an integer.
    """
    path = Path(path)
    text = _read_text(path, "MSRC-12 csv")
    rows = [line.split() for line in text.splitlines()]
    while rows and not rows[-1]:
        rows.pop()
    if not rows:
        raise InputError(f"{path}: no frames; expected lines of {N_COLUMNS} numbers")
    for i, row in enumerate(rows):
        if len(row) != N_COLUMNS:
            raise InputError(
                f"{path}: line {i + 1} has {len(row)} values; expected {N_COLUMNS} "
                "(a timestamp and 20 joints x (x, y, z, w))"
            )
    try:
        stamps = np.array([row[0] for row in rows], dtype=np.int64)
    except ValueError:
        i = next(i for i, row in enumerate(rows) if not re.fullmatch(r"[+-]?\d+", row[0]))
        raise InputError(
            f"{path}: line {i + 1}: timestamp {rows[i][0]!r} is not an integer number of "
            "microseconds"
        ) from None
    try:
        values = np.array([row[1:] for row in rows], dtype=np.float64)
    except ValueError:
        for i, row in enumerate(rows):
            for j, v in enumerate(row[1:]):
                try:
                    float(v)
                except ValueError:
                    raise InputError(
                        f"{path}: line {i + 1}, column {j + 2}: {v!r} is not a number"
                    ) from None
        raise  # pragma: no cover
    if not np.all(np.isfinite(values)):
        i = int(np.argwhere(~np.isfinite(values))[0, 0])
        raise InputError(f"{path}: line {i + 1}: NaN or infinite joint coordinate")
    joints = values.reshape(len(rows), len(JOINT_NAMES), 4)[..., :3]
    return stamps, np.ascontiguousarray(joints)


def read_msrc12_tags(path: str | os.PathLike) -> tuple[np.ndarray, tuple[str, ...]]:
    """Parse one MSRC-12 ``.tagstream`` file.

    **Returns:** `(times (K,) int64 microseconds in the csv time base, names)`,
    converted by the integer formula in the module docstring.
    """
    path = Path(path)
    lines = [line.strip() for line in _read_text(path, "MSRC-12 tagstream").splitlines()]
    lines = [line for line in lines if line]
    if not lines or lines[0].replace(" ", "").lower() != "xqpctick;tag":
        got = lines[0] if lines else "an empty file"
        raise InputError(f"{path}: expected the header 'XQPCTick;Tag', got {got!r}")
    ticks, names = [], []
    for i, line in enumerate(lines[1:], start=2):
        tick, sep, name = line.partition(";")
        if not sep or not re.fullmatch(r"\d+", tick.strip()):
            raise InputError(
                f"{path}: line {i}: expected '<integer tick>;<gesture name>', got {line!r}"
            )
        t = int(tick)
        ticks.append((t * 1000 + TICKS_PER_MS // 2) // TICKS_PER_MS)
        names.append(name.strip())
    return np.array(ticks, dtype=np.int64), tuple(names)


def _parse_stem(path: Path) -> tuple[str, int, str]:
    m = _STEM.match(path.stem)
    if not m:
        raise InputError(
            f"{path}: expected an MSRC-12 file name P<A>_<B>_<C>_p<D> (e.g. P2_2_3_p05), "
            f"got {path.stem!r}"
        )
    a, b, c, d = m.groups()
    return f"{a}_{b}", int(c), f"p{d}"


def load_msrc12(
    path: str | os.PathLike,
    side: str = "right",
    tags: bool = True,
) -> Msrc12Recording:
    """Load one MSRC-12 recording and compute the arm angles of one side.

    **Arguments:**

    - `path`: the ``.csv`` file, its ``.tagstream`` or the stem without suffix.
    - `side`: ``"right"`` (default) or ``"left"``: whose arm gives `angles`
      (the left arm mirrored, `mirror=True`).
    - `tags`: read the ``.tagstream`` next to the csv (an `InputError` if it is
      missing); False to skip it (empty tag arrays).

    **Returns:** an `Msrc12Recording`.

    Raises `InputError` naming the file for a missing file, a malformed line,
    a recording without any skeleton frame, non-increasing timestamps or a
    tag outside the recording.
    """
    if side not in _ARM:
        raise InputError(f"side: expected 'right' or 'left', got {side!r}")
    path = Path(path)
    if path.suffix in (".csv", ".tagstream"):
        path = path.with_suffix("")
    csv = path.with_name(path.name + ".csv")
    instruction, gesture, subject = _parse_stem(csv)
    stamps, joints = read_msrc12_csv(csv)
    kept = np.flatnonzero(np.abs(joints).sum(axis=(1, 2)) > 0)
    if kept.size < 2:
        raise InputError(f"{csv}: {kept.size} frame(s) with a skeleton; expected at least 2")
    stamps, joints = stamps[kept], joints[kept]
    step = np.diff(stamps)
    if np.any(step <= 0):
        i = int(np.argmax(step <= 0)) + 1
        raise InputError(
            f"{csv}: line {kept[i] + 1}: timestamp {stamps[i]} does not increase "
            f"(previous frame {stamps[i - 1]}); expected strictly increasing microseconds"
        )
    times = (stamps - stamps[0]) / 1e6
    s, e, w = _ARM[side]
    torso = torso_frame_from_joints(joints[:, 1], joints[:, 2], joints[:, 4], joints[:, 8])
    try:
        angles = arm_angles(torso, joints[:, s], joints[:, e], joints[:, w],
                            mirror=side == "left")
    except InputError as err:
        raise InputError(f"{csv}: {err}") from err

    tag_us = np.zeros(0, np.int64)
    tag_names: tuple[str, ...] = ()
    if tags:
        tag_path = path.with_name(path.name + ".tagstream")
        tag_us, tag_names = read_msrc12_tags(tag_path)
        span_lo, span_hi = stamps[0], stamps[-1]
        outside = (tag_us < span_lo - 100_000) | (tag_us > span_hi + 100_000)
        if np.any(outside):
            k = int(np.argmax(outside))
            raise InputError(
                f"{tag_path}: tag {k + 1} at {tag_us[k]} us lies outside the recording "
                f"({span_lo}..{span_hi} us in {csv.name}); expected the tags of this csv"
            )
    tag_frames = _nearest(stamps, tag_us)
    name = tag_names[0].split(None, 1)[-1] if tag_names else GESTURE_NAMES.get(gesture, "")
    return Msrc12Recording(
        path=csv,
        times=times,
        timestamps=stamps,
        frames=kept,
        joints=joints,
        angles=angles,
        side=side,
        tag_times=(tag_us - stamps[0]) / 1e6,
        tag_frames=tag_frames,
        tag_names=tag_names,
        gesture=gesture,
        gesture_name=name,
        subject=subject,
        instruction=instruction,
    )


def _nearest(stamps: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Index of the timestamp nearest each `t` (the earlier one on a tie)."""
    i = np.clip(np.searchsorted(stamps, t), 1, stamps.size - 1)
    left = stamps[i - 1]
    right = stamps[i]
    return np.where(t - left <= right - t, i - 1, i).astype(np.int64)


def list_msrc12(folder: str | os.PathLike) -> list[Path]:
    """The MSRC-12 ``.csv`` files in `folder` (named ``P<A>_<B>_<C>_p<D>.csv``), sorted
    by name. Raises `InputError` if the folder does not exist or holds none."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: MSRC-12 folder not found")
    files = sorted(p for p in folder.glob("*.csv") if _STEM.match(p.stem))
    if not files:
        raise InputError(f"{folder}: no MSRC-12 recordings (P<A>_<B>_<C>_p<D>.csv) in it")
    return files


def load_msrc12_folder(
    folder: str | os.PathLike,
    side: str = "right",
    gesture: int | None = None,
) -> list[Msrc12Recording]:
    """Every MSRC-12 recording in `folder`, sorted by file name.

    **Arguments:**

    - `folder`: a folder of ``.csv`` + ``.tagstream`` pairs.
    - `side`: as for `load_msrc12`.
    - `gesture`: only this gesture id (1..12); None for all.
    """
    files = list_msrc12(folder)
    if gesture is not None:
        files = [p for p in files if _parse_stem(p)[1] == gesture]
        if not files:
            raise InputError(f"{folder}: no recording of gesture {gesture} in it")
    return [load_msrc12(p, side=side) for p in files]
