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
  `tag_segments` cuts a recording into the repetitions its tags mark (between the
  midpoints of consecutive tags).

The file name ``P<A>_<B>_<C>_p<D>`` or ``P<A>_<B>_<C>A_p<D>`` gives the
instruction modality (A_B; the ``A`` after the gesture id marks the sequences
recorded with two instructions, e.g. text and video, per the dataset's
``MSRC_12_gesture_dataset.pdf``), the gesture id (C) and the subject (D). The
published dataset spells one tagstream with a lower-case ``p``
(``p2_1_2A_p12.tagstream``): the tagstream is matched to its csv ignoring case.

Limb angles: the torso frame comes from SPINE, SHOULDER_CENTER and the two
shoulders (`torso_frame_from_joints`); each limb's chain is SHOULDER, ELBOW,
WRIST or HIP, KNEE, ANKLE of its side, the left limbs mirrored so their angles
read like the right ones (`gesture_prims.kinematics.limb_set_angles`). Kinect
gives positions only, so a limb's twist is defined by its lower segment and is
measured from `KINECT_MIN_FLEXION` degrees of flexion on (interpolated where the
limb is straighter, never accumulating turns: see `gesture_prims.kinematics`).

The dataset (Fothergill, Mentis, Kohli, Nowozin, CHI 2012) is for research use:
cite the paper. Never copy its files into a repository.
"""

import dataclasses
import io
import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .._checks import check_int, check_path
from .._errors import InputError
from ..kinematics import (
    DEFAULT_LIMBS,
    check_limbs,
    limb_set_angles,
    torso_frame_from_joints,
)

JOINT_NAMES = (
    "HIP_CENTER",
    "SPINE",
    "SHOULDER_CENTER",
    "HEAD",
    "SHOULDER_LEFT",
    "ELBOW_LEFT",
    "WRIST_LEFT",
    "HAND_LEFT",
    "SHOULDER_RIGHT",
    "ELBOW_RIGHT",
    "WRIST_RIGHT",
    "HAND_RIGHT",
    "HIP_LEFT",
    "KNEE_LEFT",
    "ANKLE_LEFT",
    "FOOT_LEFT",
    "HIP_RIGHT",
    "KNEE_RIGHT",
    "ANKLE_RIGHT",
    "FOOT_RIGHT",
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

LIMB_JOINTS = {
    "right_arm": (8, 9, 10),
    "left_arm": (4, 5, 6),
    "right_leg": (16, 17, 18),
    "left_leg": (12, 13, 14),
}
"""Each limb's (upper, middle, end) joints in `JOINT_NAMES` order."""
KINECT_MIN_FLEXION = 15.0
"""Degrees of flexion from which Kinect v1 joints define a limb's twist (measured on
MSRC-12: the frame-to-frame twist change has a median of 38 degrees below 2 degrees of
flexion, 6 at 5-10, 3 at 10-15, 1.7-3 above 15, motion included)."""
TAG_SLACK_US = 100_000
"""A tag up to this many microseconds outside the recording's frames still counts as in it."""
_STEM = re.compile(r"^P(\d+)_(\d+)_(\d+)(A?)_p(\d+)$", re.IGNORECASE)


@dataclasses.dataclass(frozen=True, eq=False)
class Msrc12Recording:
    """One MSRC-12 recording, the frames without a skeleton dropped.

    - `path`: the ``.csv`` file.
    - `times`: `(T,)` seconds from the first kept frame (the csv timestamps,
      which jitter around 33 ms).
    - `timestamps`: `(T,)` int64, the csv timestamps in microseconds.
    - `frames`: `(T,)` int, the csv line (0-based) of each kept frame.
    - `joints`: `(T, 20, 3)` metres, Kinect camera space, `JOINT_NAMES` order.
    - `angles`: `(T, 4 x L)` degrees, elevation, azimuth, twist, flexion of each
      limb of `limbs` (`gesture_prims.kinematics.limb_set_angles`).
    - `limbs`: the limb set, e.g. ``("right_arm",)``.
    - `tag_times`: `(K,)` seconds on the `times` axis, one action point per
      tagged repetition, in file order (tags outside the recording dropped, see
      `dropped_tags`).
    - `tag_frames`: `(K,)` int, index into `times` of the frame nearest each tag.
    - `tag_names`: the tags' text, e.g. ``"G3  Push right"``.
    - `gesture`: gesture id (1..12) from the file name; `gesture_name` its name.
    - `subject`: subject id from the file name, e.g. ``"p05"``.
    - `instruction`: instruction-modality code from the file name, e.g. ``"2_2"``,
      or ``"2_2A"`` for a sequence recorded with two instructions.
    - `tag_path`: the ``.tagstream`` file read (None with `tags=False`).
    - `dropped_tags`: `(J,)` int, the 1-based tagstream lines' tags (counting the
      header as line 1) that lay outside the recording and were dropped.
    """

    path: Path
    times: np.ndarray
    timestamps: np.ndarray
    frames: np.ndarray
    joints: np.ndarray
    angles: np.ndarray
    limbs: tuple[str, ...]
    tag_times: np.ndarray
    tag_frames: np.ndarray
    tag_names: tuple[str, ...]
    gesture: int
    gesture_name: str
    subject: str
    instruction: str
    tag_path: Path | None = None
    dropped_tags: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int64))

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
    except OSError as e:  # unreadable, or gone since it was listed
        raise InputError(f"{path}: cannot read the {what} file ({e.strerror})") from e


def _parse_fast(text: str) -> tuple[np.ndarray, np.ndarray] | None:
    """The whole file in one C-level parse (`np.loadtxt`, 4x faster than line by line)
    when it is well formed; None when anything is off, for the careful parse to name."""
    body = text.rstrip()
    if not body or "\n\n" in body.replace("\r", "") or "#" in body:
        return None
    try:
        values = np.loadtxt(io.StringIO(body), dtype=np.float64, ndmin=2)
    except ValueError:
        return None
    if values.shape[1] != N_COLUMNS:
        return None
    stamps = values[:, 0]
    if not (
        np.all(np.isfinite(values))
        and np.all(stamps == np.round(stamps))
        and np.all(np.abs(stamps) < 2.0**53)
    ):
        return None
    joints = values[:, 1:].reshape(len(values), len(JOINT_NAMES), 4)[..., :3]
    return stamps.astype(np.int64), np.ascontiguousarray(joints)


def _timestamps(path: Path, rows: list[list[str]]) -> np.ndarray:
    """`(F,)` int64 microseconds, the first value of each line."""
    try:
        return np.array([row[0] for row in rows], dtype=np.int64)
    except ValueError:
        i = next(i for i, row in enumerate(rows) if not re.fullmatch(r"[+-]?\d+", row[0]))
        raise InputError(
            f"{path}: line {i + 1}: timestamp {rows[i][0]!r} is not an integer number of "
            "microseconds"
        ) from None


def _raise_not_a_number(path: Path, rows: list[list[str]]) -> None:
    """Name the first joint coordinate of the lines `rows` that is not a number."""
    for i, row in enumerate(rows):
        for j, v in enumerate(row[1:]):
            try:
                float(v)
            except ValueError:
                raise InputError(
                    f"{path}: line {i + 1}, column {j + 2}: {v!r} is not a number"
                ) from None


def read_msrc12_csv(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Parse one MSRC-12 ``.csv`` file as it is, no frame dropped.

    **Returns:** `(timestamps (F,) int64 microseconds, joints (F, 20, 3) metres)`.

    Raises `InputError` naming the file and line for a missing file, an empty
    file, a line without 81 numbers, a value that is not a number, or a
    timestamp that is not an integer.
    """
    path = Path(path)
    text = _read_text(path, "MSRC-12 csv")
    fast = _parse_fast(text)
    if fast is not None:
        return fast
    # the line-by-line parse below finds and names what is wrong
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
    stamps = _timestamps(path, rows)
    try:
        values = np.array([row[1:] for row in rows], dtype=np.float64)
    except ValueError:
        _raise_not_a_number(path, rows)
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
            f"{path}: expected an MSRC-12 file name P<A>_<B>_<C>_p<D> or P<A>_<B>_<C>A_p<D> "
            f"(e.g. P2_2_3_p05, P1_1_1A_p19), got {path.stem!r}"
        )
    a, b, c, two, d = m.groups()
    return f"{a}_{b}{two.upper()}", int(c), f"p{d}"


def is_msrc12_name(path: str | os.PathLike) -> bool:
    """Whether `path`'s stem is an MSRC-12 name, ``P<A>_<B>_<C>[A]_p<D>`` (any case)."""
    return bool(_STEM.match(Path(check_path("path", path)).stem))


def find_tagstream(csv: str | os.PathLike) -> Path | None:
    """The ``.tagstream`` next to an MSRC-12 csv: the same stem, or the same stem in
    another case (the published ``p2_1_2A_p12.tagstream``); None if there is none."""
    csv = Path(check_path("csv", csv))
    exact = csv.with_suffix(".tagstream")
    if exact.is_file():
        return exact
    want = exact.name.lower()
    try:
        for p in csv.parent.iterdir():
            if p.name.lower() == want and p.is_file():
                return p
    except OSError:
        return None
    return None


def load_msrc12(
    path: str | os.PathLike,
    limbs: Sequence[str] | str = DEFAULT_LIMBS,
    tags: bool = True,
    outside_tags: str = "error",
) -> Msrc12Recording:
    """Load one MSRC-12 recording and compute the angles of a limb set.

    **Arguments:**

    - `path`: the ``.csv`` file, its ``.tagstream`` or the stem without suffix.
    - `limbs`: the limb set whose angles fill `angles`, from ``"right_arm"`` (the
      default, the paper's), ``"left_arm"``, ``"right_leg"``, ``"left_leg"``.
    - `tags`: read the ``.tagstream`` next to the csv (an `InputError` if it is
      missing); False to skip it (empty tag arrays).
    - `outside_tags`: what a tag more than 0.1 s outside the recording's frames does:
      ``"error"`` (an `InputError` naming it) or ``"drop"`` (left out, its line in
      `dropped_tags`).

    **Returns:** an `Msrc12Recording`.

    Raises `InputError` naming the file for a missing file, a malformed line,
    a recording without any skeleton frame, non-increasing timestamps or (with
    ``outside_tags="error"``) a tag outside the recording.
    """
    limbs = check_limbs(limbs)
    if outside_tags not in ("error", "drop"):
        raise InputError(f"outside_tags: expected 'error' or 'drop', got {outside_tags!r}")
    path = Path(check_path("path", path))
    if path.suffix.lower() in (".csv", ".tagstream"):
        path = path.with_suffix("")
    csv = path.with_name(path.name + ".csv")
    instruction, gesture, subject = _parse_stem(csv)
    stamps, joints = read_msrc12_csv(csv)
    kept = np.flatnonzero(np.abs(joints).sum(axis=(1, 2)) > 0)
    if kept.size < 2:
        raise InputError(
            f"{csv}: {kept.size} frame(s) with a skeleton (of {len(stamps)}); expected at least 2"
        )
    stamps, joints = stamps[kept], joints[kept]
    step = np.diff(stamps)
    if np.any(step <= 0):
        i = int(np.argmax(step <= 0)) + 1
        raise InputError(
            f"{csv}: line {kept[i] + 1}: timestamp {stamps[i]} does not increase "
            f"(previous frame {stamps[i - 1]}); expected strictly increasing microseconds"
        )
    times = (stamps - stamps[0]) / 1e6
    try:
        torso = torso_frame_from_joints(joints[:, 1], joints[:, 2], joints[:, 4], joints[:, 8])
        # (root, middle, end) joints of each limb, (T, 3) each
        chains = {
            limb: (joints[:, j0], joints[:, j1], joints[:, j2])
            for limb in limbs
            for j0, j1, j2 in [LIMB_JOINTS[limb]]
        }
        angles = limb_set_angles(torso, chains, limbs, min_flexion=KINECT_MIN_FLEXION)
    except InputError as err:
        raise InputError(f"{csv}: {err}") from err

    tag_us = np.zeros(0, np.int64)
    tag_names: tuple[str, ...] = ()
    tag_path = None
    dropped = np.zeros(0, np.int64)
    if tags:
        tag_path = find_tagstream(csv)
        if tag_path is None:
            raise InputError(
                f"{csv.with_suffix('.tagstream')}: MSRC-12 tagstream file not "
                "found (the csv's action-point tags)"
            )
        tag_us, tag_names = read_msrc12_tags(tag_path)
        span_lo, span_hi = stamps[0], stamps[-1]
        outside = (tag_us < span_lo - TAG_SLACK_US) | (tag_us > span_hi + TAG_SLACK_US)
        if np.any(outside):
            k = int(np.argmax(outside))
            if outside_tags == "error":
                raise InputError(
                    f"{tag_path}: tag {k + 1} at {tag_us[k]} us lies outside the recording "
                    f"({span_lo}..{span_hi} us in {csv.name}); expected the tags of this csv"
                )
            dropped = np.flatnonzero(outside).astype(np.int64) + 2
            tag_us = tag_us[~outside]
            tag_names = tuple(n for n, o in zip(tag_names, outside, strict=True) if not o)
    tag_frames = _nearest(stamps, tag_us)
    name = tag_names[0].split(None, 1)[-1] if tag_names else GESTURE_NAMES.get(gesture, "")
    return Msrc12Recording(
        path=csv,
        times=times,
        timestamps=stamps,
        frames=kept,
        joints=joints,
        angles=angles,
        limbs=limbs,
        tag_times=(tag_us - stamps[0]) / 1e6,
        tag_frames=tag_frames,
        tag_names=tag_names,
        gesture=gesture,
        gesture_name=name,
        subject=subject,
        instruction=instruction,
        tag_path=tag_path,
        dropped_tags=dropped,
    )


def _nearest(stamps: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Index of the timestamp nearest each `t` (the earlier one on a tie)."""
    i = np.clip(np.searchsorted(stamps, t), 1, stamps.size - 1)
    left = stamps[i - 1]
    right = stamps[i]
    return np.where(t - left <= right - t, i - 1, i).astype(np.int64)


def tag_segments(tag_frames, n_frames: int) -> np.ndarray:
    """The repetitions the action points mark: `(K', 2)` `[start, stop)` frame indices.

    A recording of one gesture repeated has one tag per repetition, at its action point
    (`Msrc12Recording.tag_frames`). Repetition i runs from the midpoint between tags
    i - 1 and i to the midpoint between tags i and i + 1 (the first frame at or past the
    midpoint starts the next); the first and the last extend as far before and after
    their tag as they do on their inner side, within the recording. One tag: the whole
    recording. Repetitions of fewer than 2 frames (tags on one frame) are dropped.

    **Arguments:** `tag_frames`: `(K,)` int indices into the recording's frames;
    `n_frames`: T, its frame count.
    """
    t = int(n_frames)
    f = np.sort(np.asarray(tag_frames).reshape(-1))
    if f.dtype.kind not in "iu" or (f.size and (f[0] < 0 or f[-1] >= t)):
        raise InputError(f"tag_frames: expected frame indices in [0, {t}), got {f.tolist()}")
    if f.size == 0:
        raise InputError(
            "tag_frames: no tag in the recording's frames; expected at least one action point"
        )
    if f.size == 1:
        return np.array([[0, t]], np.int64)
    b = (f[:-1] + f[1:] + 1) // 2  # the first frame of repetition i + 1
    starts = np.concatenate([[max(0, f[0] - (b[0] - f[0]))], b])
    stops = np.concatenate([b, [min(t, f[-1] + (f[-1] - b[-1]) + 1)]])
    out = np.stack([starts, stops], axis=1).astype(np.int64)
    return out[out[:, 1] - out[:, 0] >= 2]


def list_msrc12(folder: str | os.PathLike) -> list[Path]:
    """The MSRC-12 ``.csv`` files in `folder` (named ``P<A>_<B>_<C>[A]_p<D>.csv``), sorted
    by name. Raises `InputError` if the folder does not exist or holds none."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: MSRC-12 folder not found")
    files = sorted(
        p for p in folder.iterdir() if p.suffix.lower() == ".csv" and _STEM.match(p.stem)
    )
    if not files:
        raise InputError(f"{folder}: no MSRC-12 recordings (P<A>_<B>_<C>[A]_p<D>.csv) in it")
    return files


@dataclasses.dataclass(frozen=True)
class Skipped:
    """A file a folder loader could not use: `path` and the `reason`, one line."""

    path: Path
    reason: str


@dataclasses.dataclass(frozen=True, eq=False)
class Msrc12Folder:
    """What `load_msrc12_folder` found.

    - `recordings`: every recording that loaded, sorted by file name.
    - `skipped`: every file that did not, with the reason: a csv that cannot be
      read or has no skeleton, a csv without its tagstream, a tagstream without
      its csv.
    - `notes`: files that loaded with something left out (tags outside the
      recording, dropped), one line each.
    """

    recordings: tuple[Msrc12Recording, ...]
    skipped: tuple[Skipped, ...]
    notes: tuple[Skipped, ...] = ()

    def __iter__(self):
        return iter(self.recordings)

    def __len__(self) -> int:
        return len(self.recordings)

    def __getitem__(self, i: int) -> Msrc12Recording:
        return self.recordings[i]

    def report(self) -> str:
        """One line per skipped file and per note, or "" when every file loaded whole."""
        return "\n".join(
            [f"skipped {s.path.name}: {s.reason}" for s in self.skipped]
            + [f"note {s.path.name}: {s.reason}" for s in self.notes]
        )


def _gesture_ids(gesture) -> frozenset[int] | None:
    """The gesture ids a folder loader keeps: None for all, else ids in 1..12."""
    if gesture is None:
        return None
    if isinstance(gesture, set | frozenset):
        gesture = list(gesture)
    if not (
        isinstance(gesture, list | tuple) or (isinstance(gesture, np.ndarray) and gesture.ndim == 1)
    ):
        return frozenset({check_int("gesture", gesture, 1, 12)})
    ids = [check_int(f"gesture[{i}]", g, 1, 12) for i, g in enumerate(gesture)]
    if not ids:
        raise InputError(
            "gesture: expected a gesture id in 1..12, a sequence of them or "
            "None for all, got an empty sequence"
        )
    return frozenset(ids)


def load_msrc12_folder(
    folder: str | os.PathLike,
    limbs: Sequence[str] | str = DEFAULT_LIMBS,
    gesture: int | Sequence[int] | None = None,
    subjects: Sequence[str] | None = None,
) -> Msrc12Folder:
    """Every MSRC-12 recording in `folder` that can be loaded, and the reason for each
    file that cannot: one bad file never stops the others.

    **Arguments:**

    - `folder`: a folder of ``.csv`` + ``.tagstream`` pairs (e.g. the published
      ``MicrosoftGestureDataset-RC/data``).
    - `limbs`: as for `load_msrc12`.
    - `gesture`: only this gesture id (1..12), or these ids (e.g. ``(2, 4, 6, 8, 10,
      12)``, the six iconic gestures); None for all.
    - `subjects`: only these subjects (e.g. ``["p05"]``); None for all.

    **Returns:** an `Msrc12Folder` (iterating it gives the recordings). Tags outside a
    recording are dropped and noted. Raises `InputError` only when the folder is
    missing or none of its files is an MSRC-12 recording of the selection.
    """
    limbs = check_limbs(limbs)
    wanted = _gesture_ids(gesture)
    files = list_msrc12(folder)
    stems = {p.stem.lower() for p in files}
    orphans = sorted(
        p
        for p in Path(folder).iterdir()
        if p.suffix.lower() == ".tagstream" and p.stem.lower() not in stems
    )
    keep = []
    for p in [*files, *orphans]:
        m = _STEM.match(p.stem)
        if m and (
            (wanted is None or int(m.group(3)) in wanted)
            and (subjects is None or f"p{m.group(5)}" in subjects)
        ):
            keep.append(p)
    if not keep:
        raise InputError(
            f"{folder}: no recording of gesture {gesture} and subjects {subjects} in it"
        )
    recs, skipped, notes = [], [], []
    for p in keep:
        if p.suffix.lower() == ".tagstream":
            skipped.append(
                Skipped(
                    p,
                    f"no csv {p.stem}.csv next to the tagstream (the "
                    "recording's skeleton frames are missing)",
                )
            )
            continue
        try:
            rec = load_msrc12(p, limbs=limbs, outside_tags="drop")
        except InputError as err:
            skipped.append(Skipped(p, str(err).replace(f"{p}: ", "")))
            continue
        except Exception as err:  # noqa: BLE001 - a corrupt file never stops the others
            text = " ".join(str(err).split()) or "no message"
            skipped.append(Skipped(p, f"unreadable ({type(err).__name__}: {text})"))
            continue
        if rec.dropped_tags.size:
            notes.append(
                Skipped(
                    p,
                    f"{rec.dropped_tags.size} tag(s) outside the recording "
                    f"dropped (tagstream lines {rec.dropped_tags.tolist()})",
                )
            )
        if rec.tag_path is not None and rec.tag_path.name != p.with_suffix(".tagstream").name:
            notes.append(Skipped(p, f"tagstream found as {rec.tag_path.name}"))
        recs.append(rec)
    return Msrc12Folder(tuple(recs), tuple(skipped), tuple(notes))
