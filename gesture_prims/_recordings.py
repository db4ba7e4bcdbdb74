"""A set of FASTRAK recordings as the pipeline and the recogniser read it.

A recording set is a folder of recordings (``gesture-prims record`` or `simulate`
writes them) and a ``manifest.csv`` naming the gesture in each:

- `read_manifest`: the manifest's rows, typed (`ManifestRow`): who performed which
  gesture in which recording, and where the manifest gives them, the `[start, stop)`
  frames of each repetition;
- `recording_angles`: a recording's frame times and the arm's four angles per frame
  (stations 1-4: torso, shoulder, elbow, wrist; `gesture_prims.kinematics.arm_angles`),
  frames where one of those four stations has no record left out (`arm_frames`).

One reader for the whole package, so that the frames the pipeline segments are those
the recogniser replays (frame indices agree).
"""

import csv
from pathlib import Path
from typing import NamedTuple

import numpy as np
from jaxtyping import Float

from ._errors import InputError
from .ingest import load_recording
from .kinematics import arm_angles

MANIFEST = "manifest.csv"
MANIFEST_COLUMNS = ("subject", "gesture", "repetition", "source", "start", "stop")
REQUIRED_COLUMNS = ("subject", "gesture", "source")
ARM_STATIONS = (1, 2, 3, 4)  # torso, shoulder, elbow, wrist


class ManifestRow(NamedTuple):
    """One row of a recording set's manifest: one repetition, or (without frames) a
    recording of one gesture.

    - `subject`: who performed it.
    - `gesture`: the gesture's name.
    - `source`: the recording's folder, relative to the set's folder.
    - `repetition`: the subject's own repetition number, as written ("" when none).
    - `start`, `stop`: its `[start, stop)` frames in the recording; None when the
      manifest gives none (the recording then holds one gesture).
    """

    subject: str
    gesture: str
    source: str
    repetition: str = ""
    start: int | None = None
    stop: int | None = None


def _frame(path: Path, line: int, name: str, text: str | None) -> int | None:
    if text is None or text.strip() == "":
        return None
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise InputError(
            f"{path}: line {line}: {name}: expected a frame index (an integer >= 0) or "
            f"nothing, got {text!r}"
        )
    return value


def read_manifest(folder: str | Path) -> list[ManifestRow]:
    """The rows of `folder/manifest.csv` (columns ``subject, gesture, repetition,
    source[, start, stop]``), in file order.

    `InputError` when there is no manifest, a required column (subject, gesture,
    source) is missing, or a row's `start`/`stop` is not a frame index or only one of
    the two is given."""
    folder = Path(folder)
    path = folder / MANIFEST
    if not path.is_file():
        raise InputError(
            f"{folder}: no {MANIFEST} (columns subject, gesture, repetition, "
            "source[, start, stop]) naming the gesture of each recording"
        )
    with open(path, newline="") as f:
        table = csv.DictReader(f)
        missing = [c for c in REQUIRED_COLUMNS if c not in (table.fieldnames or ())]
        if missing:
            raise InputError(f"{path}: missing column(s) {missing}")
        rows = []
        for line, raw in enumerate(table, start=2):
            start = _frame(path, line, "start", raw.get("start"))
            stop = _frame(path, line, "stop", raw.get("stop"))
            if (start is None) != (stop is None):
                raise InputError(
                    f"{path}: line {line}: expected both start and stop frames or "
                    f"neither, got start {raw.get('start')!r}, stop {raw.get('stop')!r}"
                )
            rows.append(
                ManifestRow(
                    raw["subject"],
                    raw["gesture"],
                    raw["source"],
                    raw.get("repetition") or "",
                    start,
                    stop,
                )
            )
    return rows


def arm_frames(
    stations, positions: Float[np.ndarray, "T S 3"], rotations: Float[np.ndarray, "T S 3 3"]
) -> tuple[np.ndarray, Float[np.ndarray, "T 4 3"], Float[np.ndarray, "T 4 3 3"]]:
    """The arm's stations of a recording's poses, and the frames where all of them have
    a record.

    - `stations`: `(S,)` the station number of each column; 1-4 (torso, shoulder,
      elbow, wrist) must be among them, in any order.
    - `positions`, `rotations`: `(T, S, 3)` cm and `(T, S, 3, 3)` attitude matrices,
      NaN where a station's record is missing (`ingest.Recording.poses`).

    **Returns:** `(complete (T,) bool, positions (T, 4, 3), rotations (T, 4, 3, 3))`,
    the columns of stations 1, 2, 3, 4 in that order; `complete` is True where none of
    the four is NaN (other stations never count)."""
    numbers = [int(s) for s in np.asarray(stations).ravel()]
    if any(s not in numbers for s in ARM_STATIONS):
        raise InputError(
            "stations: expected stations 1-4 (torso, shoulder, elbow, wrist), got "
            f"stations {numbers}"
        )
    arm = [numbers.index(s) for s in ARM_STATIONS]
    pos, rot = np.asarray(positions)[:, arm], np.asarray(rotations)[:, arm]
    complete = ~np.isnan(pos).any(axis=(1, 2)) & ~np.isnan(rot).any(axis=(1, 2, 3))
    return np.asarray(complete, bool), pos, rot


def recording_angles(
    folder: str | Path, min_frames: int = 0
) -> tuple[Float[np.ndarray, " T"], Float[np.ndarray, "T 4"]]:
    """Frame times and arm angles of a FASTRAK recording.

    **Arguments:**

    - `folder`: the recording's folder (raw.bin, meta.json; `ingest.load_recording`).
    - `min_frames`: the fewest complete frames accepted (else `InputError`); 0 accepts
      a recording with none (the recogniser, following a recording as it grows).

    The arm is stations 1-4 (torso, shoulder, elbow, wrist; the elbow receiver gives
    the humeral twist). A frame is used where all four have a record (`arm_frames`);
    another station never drops a frame of the arm.

    **Returns:** `(times (T,) seconds, angles (T, 4) degrees)`, the complete frames in
    recording order.
    """
    folder = Path(folder)
    rec = load_recording(folder)
    pos, rot = rec.poses()
    if rot is None:
        raise InputError(f"{folder}: no orientations recorded; expected stations 1-4 with them")
    try:
        ok, pos, rot = arm_frames(rec.stations, pos, rot)
    except InputError as err:
        raise InputError(f"{folder}: {str(err).removeprefix('stations: ')}") from None
    if ok.sum() < min_frames:
        raw = folder / "raw.bin"
        size = raw.stat().st_size if raw.is_file() else 0
        raise InputError(
            f"{folder}: {int(ok.sum())} complete frame(s) of stations 1-4 in "
            f"{size} bytes of raw.bin (of {len(ok)} frames parsed); expected "
            f"at least {min_frames}: the recording is empty, cut short or not FASTRAK "
            "records of the output list in meta.json"
        )
    times, pos, rot = rec.times[ok], pos[ok], rot[ok]
    if times.size == 0:
        return times, np.zeros((0, 4))
    angles = arm_angles(rot[:, 0], pos[:, 1], pos[:, 2], pos[:, 3], upper_arm_rot=rot[:, 2])
    return times, np.asarray(angles)
