"""BVH (Biovision hierarchy) motion files, and the arm angles of CMU-style skeletons.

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
arm angles do not depend on it.
"""

import dataclasses
import os
import re
from pathlib import Path

import numpy as np

from .._errors import InputError
from ..kinematics import arm_angles, torso_frame_from_joints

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
            (tok, n + 1) for n, line in enumerate(lines)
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


def load_bvh(path: str | os.PathLike) -> BvhMotion:
    """Read a BVH file and compute every joint's world position and orientation.

    **Arguments:**

    - `path`: the ``.bvh`` file.

    **Returns:** a `BvhMotion`.

    Raises `InputError` naming the file (and line) for a missing file, a malformed
    HIERARCHY, an unknown channel, a frame count or frame length that does not match,
    a value that is not a number, or NaN.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: BVH file not found")
    try:
        text = path.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: expected a text BVH file, byte {e.start} is not UTF-8") from e
    lines = text.splitlines()
    motion_at = next((i for i, line in enumerate(lines) if line.strip().upper() == "MOTION"), None)
    if motion_at is None:
        raise InputError(f"{path}: no MOTION section; expected HIERARCHY ... MOTION ...")
    tok = _Tokens(path, lines[:motion_at])
    tok.expect("HIERARCHY")
    tok.expect("ROOT")
    joints: list = []
    _parse_joint(tok, tok.next("the root's name"), -1, joints)
    if tok.peek() is not None:
        raise InputError(
            f"{path}: line {tok.line() + 1}: expected MOTION after the root joint, got "
            f"{tok.peek()!r} (only one ROOT is supported)"
        )

    header = [line.strip() for line in lines[motion_at + 1:motion_at + 3]]
    m_frames = re.fullmatch(r"Frames:\s*(\d+)", header[0] if header else "", re.IGNORECASE)
    m_time = re.fullmatch(r"Frame\s+Time:\s*(\S+)", header[1] if len(header) > 1 else "",
                          re.IGNORECASE)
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

    n_channels = sum(len(j[3]) for j in joints)
    rows = [line.split() for line in lines[motion_at + 3:]]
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
        for line_no, row in numbered:
            for v in row:
                try:
                    float(v)
                except ValueError:
                    raise InputError(f"{path}: line {line_no}: {v!r} is not a number") from None
        raise  # pragma: no cover
    if not np.all(np.isfinite(values)):
        line_no = numbered[int(np.argwhere(~np.isfinite(values))[0, 0])][0]
        raise InputError(f"{path}: line {line_no}: NaN or infinite channel value")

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


# Joint-name variants of common skeletons (CMU, Mixamo, Poser/DAZ, MotionBuilder),
# compared case-insensitively after dropping a namespace prefix such as "mixamorig:".
_ARM_NAMES = {
    "shoulder": ("{S}Arm", "{S}UpArm", "{S}UpperArm", "{s}Shldr", "{S}_UpperArm", "{s}_shoulder",
                 "{S}Shoulder1"),
    "elbow": ("{S}ForeArm", "{S}LowArm", "{S}LowerArm", "{s}ForeArm", "{S}_Forearm",
              "{S}Elbow", "{s}_elbow"),
    "wrist": ("{S}Hand", "{s}Hand", "{S}Wrist", "{S}_Hand", "{s}_wrist"),
}
_SIDE = {"right": {"S": "Right", "s": "r"}, "left": {"S": "Left", "s": "l"}}
_TORSO_NAMES = {
    "spine": ("Spine", "abdomen", "LowerBack", "Spine0", "torso", "Hips", "pelvis"),
    "neck": ("Neck", "Neck1", "neck", "Spine2", "chest", "Spine3", "upperchest"),
}


def _short(name: str) -> str:
    return name.rsplit(":", 1)[-1].rsplit("|", 1)[-1].lower()


def _find_joint(bvh: BvhMotion, role: str, candidates: tuple[str, ...]) -> int:
    short = [_short(n) for n in bvh.names]
    for cand in candidates:
        if cand.lower() in short:
            return short.index(cand.lower())
    raise InputError(
        f"{bvh.path}: no joint for the {role}; expected one of {list(candidates)}, the "
        f"skeleton has {list(bvh.names)} (pass joints= to name them)"
    )


_ROLES = ("shoulder", "elbow", "wrist", "spine", "neck", "left", "right")


def bvh_arm_joints(
    bvh: BvhMotion, side: str = "right", joints: dict[str, str] | None = None
) -> dict[str, int]:
    """Indices of the joints `bvh_arm_angles` uses, by role.

    Roles: ``shoulder``, ``elbow``, ``wrist`` of `side`; ``spine`` and ``neck`` (the
    torso's up axis); ``left`` and ``right`` shoulders (its lateral axis). Each is
    found by the common names of CMU-style skeletons unless `joints` names it.
    """
    if side not in _SIDE:
        raise InputError(f"side: expected 'right' or 'left', got {side!r}")
    joints = dict(joints or {})
    unknown = sorted(set(joints) - set(_ROLES))
    if unknown:
        raise InputError(f"joints: unknown role(s) {unknown}; expected some of {list(_ROLES)}")
    candidates = {role: tuple(p.format(**_SIDE[side]) for p in pattern)
                  for role, pattern in _ARM_NAMES.items()}
    for s in ("left", "right"):
        candidates[s] = tuple(p.format(**_SIDE[s]) for p in _ARM_NAMES["shoulder"])
    candidates.update(_TORSO_NAMES)
    out = {}
    for role in _ROLES:
        if role in joints:
            out[role] = bvh.index(joints[role])
        else:
            label = f"{side} {role}" if role in _ARM_NAMES else role
            out[role] = _find_joint(bvh, label, candidates[role])
    if out["spine"] == out["neck"]:
        raise InputError(
            f"{bvh.path}: the spine and neck joints coincide ({bvh.names[out['spine']]}); "
            "expected two joints along the spine"
        )
    return out


def bvh_arm_angles(
    bvh: BvhMotion,
    side: str = "right",
    joints: dict[str, str] | None = None,
) -> np.ndarray:
    """The four arm angles of one arm of a BVH skeleton, `(T, 4)` degrees.

    **Arguments:**

    - `bvh`: a `BvhMotion` from `load_bvh`.
    - `side`: ``"right"`` or ``"left"`` (mirrored to read like a right arm).
    - `joints`: optional joint names overriding the automatic choice, by role:
      ``shoulder``, ``elbow``, ``wrist``, ``spine``, ``neck``, ``left``, ``right``
      (see `bvh_arm_joints`).

    The torso frame is `torso_frame_from_joints(spine, neck, left shoulder, right
    shoulder)`: "up" from the spine joint (CMU ``Spine``) to the neck (``Neck``),
    "lateral" between the two upper-arm joints (``LeftArm``, ``RightArm``). The arm
    chain is shoulder (``RightArm``), elbow (``RightForeArm``), wrist (``RightHand``);
    `gesture_prims.kinematics.arm_angles` does the rest from positions only, as for
    the other position-only sources (the twist is interpolated where the elbow is
    straight).

    **Returns:** `(T, 4)` elevation, azimuth, twist, flexion, degrees.
    """
    idx = bvh_arm_joints(bvh, side, joints)
    p = bvh.positions
    try:
        torso = torso_frame_from_joints(p[:, idx["spine"]], p[:, idx["neck"]],
                                        p[:, idx["left"]], p[:, idx["right"]])
        return arm_angles(torso, p[:, idx["shoulder"]], p[:, idx["elbow"]], p[:, idx["wrist"]],
                          mirror=side == "left")
    except InputError as err:
        raise InputError(f"{bvh.path}: {err}") from err
