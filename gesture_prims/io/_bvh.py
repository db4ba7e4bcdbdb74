"""BVH (Biovision hierarchy) motion files: limb angles of CMU-style skeletons, datasets.

A small self-contained reader (NumPy only). The format:

```
HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Spine
  {
    OFFSET 0 5.2 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {
      OFFSET 0 3 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.008333
<one line per frame: every joint's channel values, in hierarchy order>
```

Semantics (the common reading, the one Blender and bvhio use): rotations are
degrees; a joint's local rotation is the product of its rotation channels in
the order listed (`Zrotation Xrotation Yrotation` is `Rz @ Rx @ Ry`); its
local translation is its `OFFSET` plus any position channels. World transforms
compose from the root down:

    R_world[j] = R_world[parent] @ R_local[j]
    p_world[j] = p_world[parent] + R_world[parent] @ (offset[j] + translation[j])

An `End Site` becomes a joint named ``<parent>_End`` without channels.
Lengths are in the file's own unit (CMU files: inches times 1/0.45); the
limb angles do not depend on it.

Limb angles (`bvh_limb_angles`) follow the package's conventions exactly as the
MSRC-12 loader does (`gesture_prims.kinematics.limb_set_angles`): one torso frame
for every limb, "up" from the spine joint to the neck, "lateral" between the two
upper-arm joints; per limb the elevation, azimuth and twist of the upper segment
and the flexion of the middle joint, left limbs mirrored. The chains
(`bvh_limb_joints`): arm = upper arm, forearm, hand joints (CMU ``RightArm``,
``RightForeArm``, ``RightHand``); leg = thigh, shin, foot joints (CMU
``RightUpLeg``, ``RightLeg``, ``RightFoot``: hip, knee, ankle).

The twist comes from the BVH rotations by default (``twist="rotations"``): in a
BVH the middle joint's OFFSET lies in its parent's frame, so that parent's world
orientation turns with the upper segment (the humerus, the femur), and its roll
about the bone is the segment's twist even while the limb is straight, where
positions cannot see it (they leave it undefined and interpolate). Its zero is
put where the positions' convention puts it: the lower segment's mean direction
about the bone in the upper joint's frame (its perpendicular parts summed over the
frames bent `min_flexion` or more, so each frame counts by sin(flexion)). For the
hinge that the elbow and the knee are (CMU: one degree of freedom), the rotation
twist then equals the positions' twist on every bent frame, and stays defined and
noise-free on the straight ones (CMU takes in the 3dsMax-friendly conversion and
retargeted to Reallusion's Character Creator rig: a median difference of 0.1-0.7
degrees on the frames bent 20 degrees or more, every limb). A limb that never bends
takes its zero from a fixed axis of the upper joint (the local axis most
perpendicular to the bone), so the files of one skeleton still agree with each other.
``twist="positions"`` computes it from positions only, like the position-only sources.

Datasets of BVH files: `gesture_prims.bvh_dataset` (see there for the layouts and the
manifest), from the recordings read here (`_bvh_recordings`).
"""

import csv
import dataclasses
import io
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .._checks import check_number, check_path
from .._errors import InputError
from ..kinematics import (
    DEFAULT_LIMBS,
    LIMBS,
    MIN_FLEXION,
    check_limbs,
    limb_columns,
    limb_set_angles,
    torso_frame_from_joints,
)
from ._dataset import Recording
from ._msrc12 import Skipped

_ROT = {"xrotation": 0, "yrotation": 1, "zrotation": 2}
_POS = {"xposition": 0, "yposition": 1, "zposition": 2}


@dataclasses.dataclass(frozen=True, eq=False)
class BvhMotion:
    """A BVH file's skeleton and motion, with forward kinematics done.

    - `path`: the file.
    - `names`: `J` joint names in hierarchy order (parents before children),
      End Sites as ``<parent>_End``.
    - `parents`: `(J,)` int, the parent's index, -1 for the root.
    - `offsets`: `(J, 3)` the joints' OFFSETs, file units.
    - `channels`: per joint, its channel names as written (empty for End Sites).
    - `frame_time`: seconds per frame.
    - `positions`: `(T, J, 3)` world joint positions, file units.
    - `rotations`: `(T, J, 3, 3)` world joint orientations (columns: the joint's
      local axes in world coordinates).
    """

    path: Path
    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    frame_time: float
    positions: np.ndarray
    rotations: np.ndarray

    @property
    def times(self) -> np.ndarray:
        """`(T,)` frame times, seconds from the first frame."""
        return np.arange(self.positions.shape[0]) * self.frame_time

    def index(self, name: str) -> int:
        """The index of joint `name` (exact match); `InputError` if there is none."""
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(
                f"{self.path}: no joint named {name!r}; the skeleton has {list(self.names)}"
            ) from None


def _rotation(axis: int, degrees: np.ndarray) -> np.ndarray:
    """`(T, 3, 3)` rotations by `degrees` `(T,)` about x (0), y (1) or z (2)."""
    a = np.deg2rad(degrees)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    i, j = (axis + 1) % 3, (axis + 2) % 3  # cyclic, so that y gets [[c, 0, s], ...]
    out[:, axis, axis] = 1.0
    out[:, i, i] = c
    out[:, j, j] = c
    out[:, i, j] = -s
    out[:, j, i] = s
    return out


class _Tokens:
    """Whitespace tokens of the HIERARCHY section, with line numbers for messages."""

    def __init__(self, path: Path, lines: list[str]):
        self.path = path
        self.items = [
            (tok, n + 1)
            for n, line in enumerate(lines)
            for tok in re.findall(r"[{}]|[^\s{}]+", line)
        ]
        self.pos = 0

    def peek(self) -> str | None:
        return self.items[self.pos][0] if self.pos < len(self.items) else None

    def next(self, what: str) -> str:
        if self.pos >= len(self.items):
            raise InputError(f"{self.path}: the HIERARCHY ends early; expected {what}")
        tok = self.items[self.pos][0]
        self.pos += 1
        return tok

    def line(self) -> int:
        i = min(self.pos, len(self.items)) - 1
        return self.items[i][1] if i >= 0 else 1

    def expect(self, word: str) -> None:
        tok = self.next(repr(word))
        if tok.upper() != word.upper():
            raise InputError(f"{self.path}: line {self.line()}: expected {word!r}, got {tok!r}")

    def number(self, what: str) -> float:
        tok = self.next(what)
        try:
            return float(tok)
        except ValueError:
            raise InputError(
                f"{self.path}: line {self.line()}: expected {what} (a number), got {tok!r}"
            ) from None


def _parse_joint(tok: _Tokens, name: str, parent: int, joints: list) -> None:
    index = len(joints)
    tok.expect("{")
    tok.expect("OFFSET")
    offset = [tok.number("an OFFSET coordinate") for _ in range(3)]
    channels: list[str] = []
    if (tok.peek() or "").upper() == "CHANNELS":
        tok.next("CHANNELS")
        count = tok.number("the channel count")
        if count != int(count) or not 0 <= count <= 6:
            raise InputError(
                f"{tok.path}: line {tok.line()}: joint {name!r}: expected 0 to 6 channels, "
                f"got {count}"
            )
        for _ in range(int(count)):
            ch = tok.next("a channel name")
            if ch.lower() not in _ROT and ch.lower() not in _POS:
                raise InputError(
                    f"{tok.path}: line {tok.line()}: joint {name!r}: unknown channel {ch!r}; "
                    "expected Xposition, Yposition, Zposition, Xrotation, Yrotation, Zrotation"
                )
            channels.append(ch)
    joints.append((name, parent, offset, tuple(channels)))
    while True:
        word = tok.next(f"JOINT, End Site or '}}' closing joint {name!r}")
        upper = word.upper()
        if upper == "}":
            return
        if upper == "JOINT":
            _parse_joint(tok, tok.next("a joint name"), index, joints)
        elif upper == "END":
            tok.expect("Site")
            tok.expect("{")
            tok.expect("OFFSET")
            end = [tok.number("an End Site OFFSET coordinate") for _ in range(3)]
            tok.expect("}")
            joints.append((f"{name}_End", index, end, ()))
        else:
            raise InputError(
                f"{tok.path}: line {tok.line()}: expected JOINT, End Site or '}}' in joint "
                f"{name!r}, got {word!r}"
            )


def _bvh_lines(path: Path) -> list[str]:
    """The lines of the BVH file `path` (a UTF-8 text file)."""
    if not path.is_file():
        raise InputError(f"{path}: BVH file not found")
    try:
        text = path.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: expected a text BVH file, byte {e.start} is not UTF-8") from e
    return text.splitlines()


def _hierarchy(path: Path, lines: list[str]) -> list:
    """The joints `(name, parent, offset, channels)` of the HIERARCHY section `lines`,
    parents before children."""
    tok = _Tokens(path, lines)
    tok.expect("HIERARCHY")
    tok.expect("ROOT")
    joints: list = []
    _parse_joint(tok, tok.next("the root's name"), -1, joints)
    if tok.peek() is not None:
        raise InputError(
            f"{path}: line {tok.line() + 1}: expected MOTION after the root joint, got "
            f"{tok.peek()!r} (only one ROOT is supported)"
        )
    return joints


def _motion_header(path: Path, lines: list[str], motion_at: int) -> tuple[int, float]:
    """The frame count and the seconds per frame, from the two lines after MOTION."""
    header = [line.strip() for line in lines[motion_at + 1 : motion_at + 3]]
    m_frames = re.fullmatch(r"Frames:\s*(\d+)", header[0] if header else "", re.IGNORECASE)
    m_time = re.fullmatch(
        r"Frame\s+Time:\s*(\S+)", header[1] if len(header) > 1 else "", re.IGNORECASE
    )
    if not m_frames or not m_time:
        raise InputError(
            f"{path}: line {motion_at + 2}: expected 'Frames: N' and 'Frame Time: SECONDS' "
            f"after MOTION, got {header!r}"
        )
    n_frames = int(m_frames.group(1))
    try:
        frame_time = float(m_time.group(1))
    except ValueError:
        raise InputError(f"{path}: Frame Time {m_time.group(1)!r} is not a number") from None
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise InputError(f"{path}: expected a Frame Time > 0 seconds, got {frame_time}")
    return n_frames, frame_time


def _motion_values(
    path: Path, lines: list[str], motion_at: int, n_frames: int, n_channels: int
) -> np.ndarray:
    """`(n_frames, n_channels)` channel values of the frame lines after the MOTION header
    (blank lines skipped), each checked: the count, the width, numbers, finite."""
    rows = [line.split() for line in lines[motion_at + 3 :]]
    first = motion_at + 4
    numbered = [(first + i, r) for i, r in enumerate(rows) if r]
    if len(numbered) != n_frames:
        raise InputError(
            f"{path}: the MOTION header says Frames: {n_frames} but {len(numbered)} frame "
            "line(s) follow"
        )
    for line_no, row in numbered:
        if len(row) != n_channels:
            raise InputError(
                f"{path}: line {line_no}: {len(row)} values; expected {n_channels}, one per "
                "channel of the HIERARCHY"
            )
    try:
        values = np.array([r for _, r in numbered], dtype=np.float64).reshape(n_frames, n_channels)
    except ValueError:
        _raise_not_a_number(path, numbered)
        raise  # pragma: no cover
    if not np.all(np.isfinite(values)):
        line_no = numbered[int(np.argwhere(~np.isfinite(values))[0, 0])][0]
        raise InputError(f"{path}: line {line_no}: NaN or infinite channel value")
    return values


def _raise_not_a_number(path: Path, numbered: list[tuple[int, list[str]]]) -> None:
    """Name the first value of the frame lines `(line number, values)` that is not a
    number."""
    for line_no, row in numbered:
        for v in row:
            try:
                float(v)
            except ValueError:
                raise InputError(f"{path}: line {line_no}: {v!r} is not a number") from None


def load_bvh(path: str | os.PathLike) -> BvhMotion:
    """Read a BVH file and compute every joint's world position and orientation.

    **Arguments:**

    - `path`: the ``.bvh`` file.

    **Returns:** a `BvhMotion`.

    Raises `InputError` naming the file (and line) for a missing file, a malformed
    HIERARCHY, an unknown channel, a frame count or frame length that does not match,
    a value that is not a number, or NaN.
    """
    path = Path(check_path("path", path))
    lines = _bvh_lines(path)
    motion_at = next((i for i, line in enumerate(lines) if line.strip().upper() == "MOTION"), None)
    if motion_at is None:
        raise InputError(f"{path}: no MOTION section; expected HIERARCHY ... MOTION ...")
    joints = _hierarchy(path, lines[:motion_at])
    n_frames, frame_time = _motion_header(path, lines, motion_at)
    values = _motion_values(path, lines, motion_at, n_frames, sum(len(j[3]) for j in joints))
    positions, rotations = _forward_kinematics(joints, values)
    return BvhMotion(
        path=path,
        names=tuple(j[0] for j in joints),
        parents=np.array([j[1] for j in joints], dtype=np.int64),
        offsets=np.array([j[2] for j in joints], dtype=np.float64),
        channels=tuple(j[3] for j in joints),
        frame_time=frame_time,
        positions=positions,
        rotations=rotations,
    )


def _forward_kinematics(joints: list, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions `(T, J, 3)` and orientations `(T, J, 3, 3)` from channel values."""
    t = values.shape[0]
    n = len(joints)
    pos = np.zeros((t, n, 3))
    rot = np.zeros((t, n, 3, 3))
    col = 0
    for j, (_, parent, offset, channels) in enumerate(joints):
        local = np.broadcast_to(np.eye(3), (t, 3, 3)).copy()
        trans = np.broadcast_to(np.asarray(offset, float), (t, 3)).copy()
        for ch in channels:
            key = ch.lower()
            if key in _ROT:
                local = local @ _rotation(_ROT[key], values[:, col])
            else:
                trans[:, _POS[key]] += values[:, col]
            col += 1
        if parent < 0:
            rot[:, j] = local
            pos[:, j] = trans
        else:
            rot[:, j] = rot[:, parent] @ local
            pos[:, j] = pos[:, parent] + np.einsum("tij,tj->ti", rot[:, parent], trans)
    return pos, rot


# Joint-name variants of common skeletons (CMU MotionBuilder- and 3dsMax-friendly
# releases and the ASF names of direct AMC conversions, Mixamo, Poser/DAZ, Unity,
# Reallusion Character Creator, Blender Rigify), compared case-insensitively with the
# joint's name after any namespace ("mixamorig:", "Armature|"), either whole or as its
# end after a separator ("CC_Base_R_Forearm" ends in "_r_forearm"). Only the middle and
# end joints of a limb are found by name: the upper joint is the middle joint's parent
# (the joint whose frame holds the upper segment), whatever the skeleton calls it (CMU
# RightArm or RightShoulder, LeftUpLeg, LeftHip, LeftThigh, lThigh, lfemur, ...).
_MIDDLE_NAMES = {
    "arm": (
        "{S}ForeArm",
        "{S}LowArm",
        "{S}LowerArm",
        "{S}_Forearm",
        "{s}_forearm",
        "{S}Elbow",
        "{s}_elbow",
        "{s}radius",
        "forearm.{s}",
        "lowerarm_{s}",
    ),
    "leg": (
        "{S}Leg",
        "{S}Shin",
        "{s}Shin",
        "{S}Knee",
        "{S}LowerLeg",
        "{S}LowLeg",
        "{S}_Calf",
        "{S}Calf",
        "{s}_calf",
        "{s}_knee",
        "{s}tibia",
        "shin.{s}",
        "calf_{s}",
    ),
}
_END_NAMES = {
    "arm": (
        "{S}Hand",
        "{s}Hand",
        "{S}Wrist",
        "{S}_Hand",
        "{s}_hand",
        "{s}wrist",
        "{s}_wrist",
        "hand.{s}",
        "hand_{s}",
    ),
    "leg": (
        "{S}Foot",
        "{s}Foot",
        "{S}Ankle",
        "{S}_Foot",
        "{s}_foot",
        "{s}_ankle",
        "foot.{s}",
        "foot_{s}",
    ),
}
_SIDE = {"right": {"S": "Right", "s": "r"}, "left": {"S": "Left", "s": "l"}}
_TORSO_NAMES = {
    "spine": ("Spine", "abdomen", "LowerBack", "Spine0", "Spine01", "torso", "Hips", "pelvis"),
    "neck": (
        "Neck",
        "Neck1",
        "lowerneck",
        "Spine2",
        "chest",
        "Spine3",
        "upperchest",
        "NeckTwist01",
    ),
}
TORSO_ROLES = ("spine", "neck", "left", "right")
"""The torso frame's joints: `spine` to `neck` is "up", `left` to `right` (the upper-arm
joints by default) "lateral"."""
LIMB_ROLES = {
    "right_arm": ("shoulder", "elbow", "wrist"),
    "left_arm": ("shoulder", "elbow", "wrist"),
    "right_leg": ("hip", "knee", "ankle"),
    "left_leg": ("hip", "knee", "ankle"),
}
"""Each limb's chain roles (upper, middle, end), named ``"<limb>.<role>"`` in `joints=`."""
TWIST_SOURCES = ("rotations", "positions")
MAX_BONE_SPREAD = 2.0
"""Degrees: with ``twist="rotations"``, the upper segment must keep its direction in the
upper joint's frame within this (the joint turns with the segment)."""


def _check_twist(twist: str) -> str:
    if twist not in TWIST_SOURCES:
        raise InputError(f"twist: expected one of {TWIST_SOURCES}, got {twist!r}")
    return twist


def _short(name: str) -> str:
    return name.rsplit(":", 1)[-1].rsplit("|", 1)[-1].lower()


def _named(bvh: BvhMotion, candidate: str) -> list[int]:
    """The joints called `candidate` (see `_MIDDLE_NAMES`), whole names first."""
    cand = candidate.lower()
    short = [_short(n) for n in bvh.names]
    whole = [j for j, s in enumerate(short) if s == cand]
    ends = [
        j
        for j, s in enumerate(short)
        if len(s) > len(cand) and s.endswith(cand) and s[-len(cand) - 1] in "_.- "
    ]
    return whole + ends


def _find_joint(bvh: BvhMotion, role: str, candidates: tuple[str, ...]) -> int:
    for cand in candidates:
        found = _named(bvh, cand)
        if found:
            return found[0]
    raise InputError(
        f"{bvh.path}: no joint for the {role}; expected one of {list(candidates)}, the "
        f"skeleton has {list(bvh.names)} (pass joints= to name them)"
    )


def _depth_below(bvh: BvhMotion, joint: int, ancestor: int) -> int | None:
    """How many levels `joint` lies below `ancestor`, None if it is not a descendant."""
    depth = 0
    while joint >= 0:
        if joint == ancestor:
            return depth
        joint = int(bvh.parents[joint])
        depth += 1
    return None


def _upper_of(bvh: BvhMotion, middle: int, label: str) -> int:
    """The joint whose frame holds the upper segment: the middle joint's parent (above
    any joints at the middle joint's own position, OFFSET 0)."""
    j = middle
    while np.linalg.norm(bvh.offsets[j]) < 1e-9 and bvh.parents[j] >= 0:
        j = int(bvh.parents[j])
    if bvh.parents[j] < 0:
        raise InputError(
            f"{bvh.path}: the {label} joint {bvh.names[middle]!r} has no parent "
            "joint for the upper segment (pass joints= to name it)"
        )
    return int(bvh.parents[j])


def _end_of(bvh: BvhMotion, middle: int, label: str, candidates: tuple[str, ...]) -> int:
    """The nearest descendant of `middle` with one of the candidate names (the earlier
    name on a tie); else its only child."""
    best = None
    for rank, cand in enumerate(candidates):
        for j in _named(bvh, cand):
            depth = _depth_below(bvh, j, middle)
            if depth and (best is None or (depth, rank) < best[:2]):
                best = (depth, rank, j)
    if best is not None:
        return best[2]
    children = np.flatnonzero(bvh.parents == middle)
    if children.size == 1:
        return int(children[0])
    raise InputError(
        f"{bvh.path}: no joint for the {label} below {bvh.names[middle]!r}; expected one of "
        f"{list(candidates)} (pass joints= to name it)"
    )


def _chain(bvh: BvhMotion, limb: str, joints: Mapping[str, str]) -> tuple[int, int, int]:
    side, part = limb.split("_")
    upper_role, middle_role, end_role = LIMB_ROLES[limb]
    fmt = _SIDE[side]
    key = f"{limb}.{middle_role}"
    if key in joints:
        middle = bvh.index(joints[key])
    else:
        middle = _find_joint(
            bvh,
            f"{side} {middle_role} ({key})",
            tuple(p.format(**fmt) for p in _MIDDLE_NAMES[part]),
        )
    key = f"{limb}.{upper_role}"
    upper = (
        bvh.index(joints[key]) if key in joints else _upper_of(bvh, middle, f"{side} {middle_role}")
    )
    key = f"{limb}.{end_role}"
    end = (
        bvh.index(joints[key])
        if key in joints
        else _end_of(
            bvh,
            middle,
            f"{side} {end_role} ({key})",
            tuple(p.format(**fmt) for p in _END_NAMES[part]),
        )
    )
    return upper, middle, end


def _check_bvh(bvh) -> None:
    if not isinstance(bvh, BvhMotion):
        raise InputError(f"bvh: expected a BvhMotion from load_bvh, got {type(bvh).__name__}")


def _check_joints(joints) -> dict[str, str]:
    """`joints` (None or a mapping role -> joint name) as a dict."""
    if joints is None:
        return {}
    if not isinstance(joints, Mapping) or not all(
        isinstance(k, str) and isinstance(v, str) for k, v in joints.items()
    ):
        raise InputError(
            f"joints: expected None or a mapping from role to joint name "
            f"(str -> str), got {joints!r}"
        )
    return dict(joints)


def bvh_limb_joints(
    bvh: BvhMotion,
    limbs: Sequence[str] | str = DEFAULT_LIMBS,
    joints: Mapping[str, str] | None = None,
) -> dict[str, int]:
    """Indices of the joints `bvh_limb_angles` uses, by role.

    **Arguments:**

    - `bvh`: a `BvhMotion` from `load_bvh`.
    - `limbs`: the limb set (`gesture_prims.kinematics.LIMBS`).
    - `joints`: optional joint names (exact, as in the file) overriding the automatic
      choice, by role: ``"<limb>.<role>"`` with the roles of `LIMB_ROLES`
      (``"right_arm.shoulder"``, ``"right_arm.elbow"``, ``"right_arm.wrist"``,
      ``"left_leg.hip"``, ``"left_leg.knee"``, ``"left_leg.ankle"``, ...) and the torso
      roles ``"spine"``, ``"neck"``, ``"left"``, ``"right"``. Roles of limbs outside the
      set are allowed (and unused).

    Found automatically: the middle joint of each limb by name (CMU ``RightForeArm``,
    ``RightLeg``; 3dsMax-friendly CMU ``RightElbow``, ``RightKnee``; ``RightShin``,
    ``rShin``, ``RightLowerLeg``, ...), its upper joint as its parent (``RightArm``,
    ``RightUpLeg``, ``RightThigh``, ...), its end joint as the nearest descendant named
    like a hand or a foot (``RightHand``, ``RightWrist``, ``RightFoot``, ``RightAnkle``,
    ...) or else its only child; ``spine`` and ``neck`` by name (CMU ``Spine``,
    ``Neck``); ``left`` and ``right`` are the arms' upper joints.

    **Returns:** a dict role -> joint index with the torso roles and the three roles of
    every limb of the set. Raises `InputError` naming what is missing or unknown.
    """
    _check_bvh(bvh)
    limbs = check_limbs(limbs)
    joints = _check_joints(joints)
    valid = [*TORSO_ROLES, *(f"{limb}.{r}" for limb in LIMBS for r in LIMB_ROLES[limb])]
    unknown = sorted(set(joints) - set(valid))
    if unknown:
        raise InputError(f"joints: unknown role(s) {unknown}; expected some of {valid}")
    out: dict[str, int] = {}
    for role in ("spine", "neck"):
        out[role] = (
            bvh.index(joints[role])
            if role in joints
            else _find_joint(bvh, role, _TORSO_NAMES[role])
        )
    if out["spine"] == out["neck"]:
        raise InputError(
            f"{bvh.path}: the spine and neck joints coincide ({bvh.names[out['spine']]}); "
            "expected two joints along the spine"
        )
    chains = {limb: _chain(bvh, limb, joints) for limb in limbs}
    for side in ("left", "right"):
        if side in joints:
            out[side] = bvh.index(joints[side])
        else:
            arm = f"{side}_arm"
            out[side] = (chains[arm] if arm in chains else _chain(bvh, arm, joints))[0]
    for limb, chain in chains.items():
        for role, j in zip(LIMB_ROLES[limb], chain, strict=True):
            out[f"{limb}.{role}"] = j
    return out


def _upper_rotations(
    bvh: BvhMotion, upper: int, middle: int, end: int, label: str, min_flexion: float
) -> np.ndarray:
    """`(T, 3, 3)` world orientations of the upper segment whose column 1 is the twist
    reference (see the module docstring): the upper joint's orientation times a fixed
    local frame (bone axis, reference, their cross product)."""
    rot = bvh.rotations[:, upper]
    p = bvh.positions
    bone = np.einsum("tji,tj->ti", rot, p[:, middle] - p[:, upper])
    lower = np.einsum("tji,tj->ti", rot, p[:, end] - p[:, middle])
    for name, v in (("upper", bone), ("lower", lower)):
        if np.any(np.linalg.norm(v, axis=-1) < 1e-9):
            raise InputError(f"{label}: zero-length {name} segment (its joints coincide)")
    bone /= np.linalg.norm(bone, axis=-1, keepdims=True)
    lower /= np.linalg.norm(lower, axis=-1, keepdims=True)
    axis = bone.mean(0)
    axis /= np.linalg.norm(axis)
    spread = float(np.rad2deg(np.arccos(np.clip(bone @ axis, -1.0, 1.0))).max())
    if spread > MAX_BONE_SPREAD:
        raise InputError(
            f"{label}: the upper segment turns {spread:.1f} degrees in the frame of its joint "
            f"{bvh.names[upper]!r}, which therefore does not turn with it; name the joint "
            "whose frame holds the segment (joints=) or use twist='positions'"
        )
    flexion = np.rad2deg(np.arccos(np.clip(np.sum(bone * lower, -1), -1.0, 1.0)))
    perp = lower - (lower @ axis)[:, None] * axis
    ref = perp[flexion >= min_flexion].sum(0)
    if np.linalg.norm(ref) < 1e-6:  # never bent: a fixed axis of the joint
        ref = np.eye(3)[int(np.argmin(np.abs(axis)))]
        ref = ref - (ref @ axis) * axis
    ref /= np.linalg.norm(ref)
    local = np.stack([axis, ref, np.cross(axis, ref)], -1)
    return rot @ local


def bvh_limb_angles(
    bvh: BvhMotion,
    limbs: Sequence[str] | str = DEFAULT_LIMBS,
    joints: Mapping[str, str] | None = None,
    twist: str = "rotations",
    min_flexion: float = MIN_FLEXION,
) -> np.ndarray:
    """The four angles of each limb of a limb set, from a BVH skeleton, `(T, 4 x L)` degrees.

    **Arguments:**

    - `bvh`: a `BvhMotion` from `load_bvh`.
    - `limbs`: the limb set, in column order, from ``"right_arm"``, ``"left_arm"``,
      ``"right_leg"``, ``"left_leg"`` (left limbs mirrored to read like right ones).
    - `joints`: optional joint names by role (see `bvh_limb_joints`).
    - `twist`: ``"rotations"`` (default) measures each upper segment's twist from its
      joint's BVH rotation, defined on every frame; ``"positions"`` from the joint
      positions only (undefined, interpolated, while the limb is straighter than
      `min_flexion`). See the module docstring.
    - `min_flexion`: degrees; the frames bent less do not define the twist
      (``"positions"``) or its zero (``"rotations"``).

    The torso frame is `torso_frame_from_joints(spine, neck, left, right)` (CMU
    ``Spine``, ``Neck``, ``LeftArm``, ``RightArm``), the same for every limb; each limb's
    chain goes to `gesture_prims.kinematics.arm_angles` (legs as `leg_angles`: standing
    is elevation -90, the thigh raised forward elevation 0, a straight knee flexion 0).

    **Returns:** `(T, 4 x L)` elevation, azimuth, twist, flexion of each limb, degrees,
    `gesture_prims.kinematics.limb_angle_names(limbs)` order.
    """
    _check_bvh(bvh)
    limbs = check_limbs(limbs)
    _check_twist(twist)
    min_flexion = check_number("min_flexion", min_flexion, lo=0.0)
    idx = bvh_limb_joints(bvh, limbs, joints)
    p = bvh.positions
    try:
        torso = torso_frame_from_joints(
            p[:, idx["spine"]], p[:, idx["neck"]], p[:, idx["left"]], p[:, idx["right"]]
        )
        # the (root, middle, end) joint index of each limb
        chain = {
            limb: (idx[f"{limb}.{r0}"], idx[f"{limb}.{r1}"], idx[f"{limb}.{r2}"])
            for limb in limbs
            for r0, r1, r2 in [LIMB_ROLES[limb]]
        }
        rots = (
            {}
            if twist == "positions"
            else {limb: _upper_rotations(bvh, *chain[limb], limb, min_flexion) for limb in limbs}
        )
        return limb_set_angles(
            torso,
            {limb: (p[:, j0], p[:, j1], p[:, j2]) for limb, (j0, j1, j2) in chain.items()},
            limbs,
            min_flexion=min_flexion,
            upper_rots=rots,
            twist_axis=1,
        )
    except InputError as err:
        raise InputError(f"{bvh.path}: {err}") from err


_ARM_ROLES = ("shoulder", "elbow", "wrist")


def _arm_joints(side: str, joints: Mapping[str, str] | None) -> tuple[str, dict[str, str]]:
    """The limb of `side` and `joints` with the arm roles renamed ``"<limb>.<role>"``."""
    if side not in _SIDE:
        raise InputError(f"side: expected 'right' or 'left', got {side!r}")
    limb = f"{side}_arm"
    joints = _check_joints(joints)
    unknown = sorted(set(joints) - set(_ARM_ROLES) - set(TORSO_ROLES))
    if unknown:
        raise InputError(
            f"joints: unknown role(s) {unknown}; expected some of {[*_ARM_ROLES, *TORSO_ROLES]}"
        )
    return limb, {f"{limb}.{k}" if k in _ARM_ROLES else k: v for k, v in joints.items()}


def bvh_arm_joints(
    bvh: BvhMotion, side: str = "right", joints: Mapping[str, str] | None = None
) -> dict[str, int]:
    """Indices of the joints `bvh_arm_angles` uses, by role: ``shoulder``, ``elbow``,
    ``wrist`` of `side`, and the torso's ``spine``, ``neck``, ``left``, ``right``
    (`bvh_limb_joints` for the one arm; `joints` by these role names)."""
    limb, named = _arm_joints(side, joints)
    idx = bvh_limb_joints(bvh, (limb,), named)
    return {**{r: idx[f"{limb}.{r}"] for r in _ARM_ROLES}, **{r: idx[r] for r in TORSO_ROLES}}


def bvh_arm_angles(
    bvh: BvhMotion,
    side: str = "right",
    joints: Mapping[str, str] | None = None,
    twist: str = "rotations",
) -> np.ndarray:
    """The four arm angles of one arm of a BVH skeleton, `(T, 4)` degrees:
    `bvh_limb_angles` of the limb ``"<side>_arm"``.

    **Arguments:**

    - `bvh`: a `BvhMotion` from `load_bvh`.
    - `side`: ``"right"`` or ``"left"`` (mirrored to read like a right arm).
    - `joints`: optional joint names by role: ``shoulder``, ``elbow``, ``wrist``,
      ``spine``, ``neck``, ``left``, ``right`` (see `bvh_arm_joints`).
    - `twist`: ``"rotations"`` or ``"positions"``, as for `bvh_limb_angles`.

    **Returns:** `(T, 4)` elevation, azimuth, twist, flexion, degrees.
    """
    limb, named = _arm_joints(side, joints)
    return bvh_limb_angles(bvh, (limb,), named, twist=twist)


MANIFEST = "manifest.csv"
MANIFEST_COLUMNS = ("file", "gesture", "subject", "repetition", "start", "stop")
"""The ``manifest.csv`` columns of a folder of one's own files (BVH here, CSV in
`gesture_prims.csv_dataset`); ``file`` and ``gesture`` are required. A row with a
``repetition`` number names a file (or stretch) that is one repetition; without, a
recording that is cut into repetitions."""


@dataclasses.dataclass(frozen=True)
class _Stretch:
    """A labelled recording: `file` (`source` as the manifest names it), its `[start, stop)`
    frames (`span`, None for the whole file) and the manifest `line` giving it."""

    file: Path
    source: str
    gesture: str
    subject: str = ""
    span: tuple[int, int] | None = None
    line: int | None = None
    repetition: int | None = None


def _frame(value: str, what: str) -> int | None:
    if value == "":
        return None
    if not re.fullmatch(r"\d+", value):
        raise InputError(f"{what}: expected a frame number (an integer >= 0), got {value!r}")
    return int(value)


def _manifest_header(path: Path, fieldnames: Sequence[str] | None) -> list[str]:
    """The manifest's columns, checked: ``file`` and ``gesture``, optionally ``subject``,
    ``repetition`` and both of ``start``, ``stop``, each once."""
    header = [h.strip() for h in (fieldnames or [])]
    unknown = sorted(set(header) - set(MANIFEST_COLUMNS))
    missing = [c for c in ("file", "gesture") if c not in header]
    if unknown or missing or len(set(header)) != len(header):
        raise InputError(
            f"{path}: line 1: header {header}; expected the columns file, "
            "gesture and optionally subject, repetition, start, stop (each once)"
        )
    if ("start" in header) != ("stop" in header):
        raise InputError(
            f"{path}: line 1: header {header}; expected both start and stop, or neither"
        )
    return header


def _row_span(rec: Mapping[str, str], where: str) -> tuple[int, int] | None:
    """A row's `[start, stop)` frames, None for the whole file."""
    start = _frame(rec.get("start", ""), f"{where}: start")
    stop = _frame(rec.get("stop", ""), f"{where}: stop")
    if start is None and stop is None:
        return None
    if start is not None and stop is not None and start < stop:
        return (start, stop)
    raise InputError(
        f"{where}: start {rec.get('start')!r}, stop {rec.get('stop')!r}; "
        "expected both empty (the whole file) or start < stop"
    )


def _row_repetition(rec: Mapping[str, str], where: str) -> int | None:
    """A row's repetition number (an integer >= 1), None for a recording to cut."""
    number = rec.get("repetition", "")
    if number and not re.fullmatch(r"[1-9]\d*", number):
        raise InputError(
            f"{where}: repetition {number!r}; expected the repetition's "
            "number (an integer >= 1), or empty for a recording to cut"
        )
    return int(number) if number else None


def _manifest_stretch(
    folder: Path, path: Path, line: int, rec: dict, width: int
) -> _Stretch | None:
    """The `_Stretch` of the manifest's `line` (`rec` its cells by column, `width` the
    header's columns), None for a blank row."""
    if None in rec or any(v is None for v in rec.values()):
        raise InputError(f"{path}: line {line}: expected {width} columns")
    rec = {k.strip(): v.strip() for k, v in rec.items()}
    if not any(rec.values()):
        return None
    where = f"{path}: line {line}"
    if not rec["file"] or not rec["gesture"]:
        raise InputError(f"{where}: expected a file and a gesture name, got {rec}")
    span = _row_span(rec, where)
    return _Stretch(
        folder / rec["file"],
        Path(rec["file"]).as_posix(),
        rec["gesture"],
        rec.get("subject", ""),
        span,
        line,
        _row_repetition(rec, where),
    )


def _read_bvh_manifest(folder: Path) -> list[_Stretch]:
    path = folder / MANIFEST
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not UTF-8 text (byte {e.start})") from None
    reader = csv.DictReader(io.StringIO(text))
    width = len(_manifest_header(path, reader.fieldnames))
    rows = [
        row
        for line, rec in enumerate(reader, start=2)
        if (row := _manifest_stretch(folder, path, line, rec, width)) is not None
    ]
    if not rows:
        raise InputError(f"{path}: no rows; expected one row per labelled file or stretch")
    return rows


def _bvh_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() == ".bvh" and p.is_file())


def _layout(path: Path) -> tuple[str, list[_Stretch], list[str]]:
    """How `gesture_prims.bvh_dataset` reads `path`: the layout, the stretches, notes."""
    if path.is_file():
        return "file", [_Stretch(path, path.name, path.stem)], []
    if not path.is_dir():
        raise InputError(f"{path}: BVH file or folder not found")
    if (path / MANIFEST).is_file():
        rows = _read_bvh_manifest(path)
        named = {r.file.resolve() for r in rows}
        unnamed = [p for p in _bvh_files(path) if p.resolve() not in named]
        notes = [f"{p.name}: not in {MANIFEST}, left out" for p in unnamed]
        return "manifest", rows, notes
    rows = [_Stretch(p, p.name, p.stem) for p in _bvh_files(path)]
    for sub in sorted(p for p in path.iterdir() if p.is_dir()):
        rows += [_Stretch(p, f"{sub.name}/{p.name}", sub.name) for p in _bvh_files(sub)]
    if not rows:
        raise InputError(f"{path}: no .bvh files in it (or in its sub-folders) and no {MANIFEST}")
    return "folders", rows, []


def _file_angles(
    path: Path,
    cols: np.ndarray,
    limbs: tuple[str, ...],
    joints: Mapping[str, str] | None,
    twist: str,
):
    """`(times, angles of the set, motion)` of one BVH file (see `gesture_prims.bvh_dataset`)."""
    bvh = load_bvh(path)
    try:
        motion = bvh_limb_angles(bvh, LIMBS, joints, twist=twist)
        return bvh.times, motion[:, cols], motion
    except InputError:  # a skeleton without every limb: cut by the set's own
        angles = bvh_limb_angles(bvh, limbs, joints, twist=twist)
        return bvh.times, angles, angles


@dataclasses.dataclass(frozen=True)
class _BvhRecordings:
    """What `gesture_prims.bvh_dataset` builds from: the `path` read, its `layout` (``"file"``,
    ``"manifest"`` or ``"folders"``), one `Recording` per usable stretch, the files and
    stretches that could not be used (`skipped`) and the `notes` (files left out)."""

    path: Path
    layout: str
    recordings: list[Recording]
    skipped: list[Skipped]
    notes: list[str]


def _stretch_recording(
    s: _Stretch, times: np.ndarray, angles: np.ndarray, motion: np.ndarray
) -> Recording | Skipped:
    """The `Recording` of one stretch of a loaded file, or why it cannot be one (frames
    past the file's end)."""
    frames = np.arange(times.shape[0])
    if s.span is not None:
        start, stop = s.span
        if stop > times.shape[0]:
            return Skipped(
                s.file,
                f"{MANIFEST} line {s.line}: frames "
                f"[{start}, {stop}) run past the file's "
                f"{times.shape[0]} frames",
            )
        times, angles, motion, frames = (x[start:stop] for x in (times, angles, motion, frames))
    return Recording(
        s.gesture,
        s.subject,
        s.source,
        times,
        angles,
        frames,
        motion=motion,
        repetition=s.repetition,
    )


def _bvh_recordings(
    path: str | os.PathLike,
    limbs: tuple[str, ...],
    joints: Mapping[str, str] | None,
    twist: str,
) -> _BvhRecordings:
    """The recordings of `gesture_prims.bvh_dataset`'s `path` (see there for the
    layouts), each file read once: `limbs` a checked limb set, `joints` and `twist` as
    for `bvh_limb_angles`. Raises `InputError` for a missing path, a malformed manifest,
    or when no file gives a recording."""
    joints = _check_joints(joints)
    path = Path(check_path("path", path))
    layout, stretches, notes = _layout(path)
    cols = limb_columns(limbs)
    loaded: dict[Path, tuple | Skipped] = {}
    skipped: list[Skipped] = []
    recordings: list[Recording] = []
    for s in stretches:
        got = loaded.get(s.file)
        if got is None:
            try:
                got = _file_angles(s.file, cols, limbs, joints, twist)
            except InputError as err:
                got = Skipped(s.file, str(err).replace(f"{s.file}: ", ""))
                skipped.append(got)
            loaded[s.file] = got
        if isinstance(got, Skipped):
            continue
        rec = _stretch_recording(s, *got)
        if isinstance(rec, Skipped):
            skipped.append(rec)
        else:
            recordings.append(rec)
    if not recordings:
        why = f" ({skipped[0].path}: {skipped[0].reason})" if skipped else ""
        raise InputError(f"{path}: no BVH recording could be used{why}")
    return _BvhRecordings(path, layout, recordings, skipped, notes)
