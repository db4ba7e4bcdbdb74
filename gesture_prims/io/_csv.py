"""One's own recordings as plain CSV files, and which own-data folder a path is.

A folder of CSV files and a ``manifest.csv``:

```
my_data/
  manifest.csv          file,gesture,subject,repetition
                        alice_wave_1.csv,wave,alice,1
                        bob_session.csv,wave,bob,
  alice_wave_1.csv      time,elevation,azimuth,twist,flexion
                        0.00,-88.1,3.0,10.2,5.1
                        0.04,-85.7,3.9,11.0,6.3
  bob_session.csv       ...
```

- Every angle file: a header line, then one line per frame. The first column is
  ``time`` (seconds, strictly increasing), the others the angles in degrees, named as
  the package names them (`gesture_prims.kinematics.limb_angle_names`): the four
  angles ``elevation, azimuth, twist, flexion`` of the paper's right arm, or
  ``<limb>.<angle>`` for any limbs (``right_arm.elevation``, ..., ``left_leg.flexion``;
  limbs ``right_arm``, ``left_arm``, ``right_leg``, ``left_leg``), each limb's four
  once, in any order. The header says which limbs a file holds. At least `MIN_ROWS`
  frames.
- ``manifest.csv`` (the same columns as a BVH folder's, `gesture_prims.bvh_dataset`): ``file`` (the
  CSV file, relative to the folder) and ``gesture`` (its name), optionally ``subject``,
  ``repetition`` and ``start``, ``stop``. A row with a ``repetition`` number is a file
  that is one repetition (as it is); a row without is a recording of repetitions, cut
  by the package's segmentation (`segment_gestures` on every limb the file holds).
  ``start``, ``stop``: `[start, stop)` frames (0-based lines after the header) of the
  file, both empty for the whole file.
- Every CSV file of the folder (and its sub-folders) must be named in the manifest.

`gesture_prims.csv_dataset` reads such a folder here (`_csv_recordings`): it checks
everything and raises `InputError` naming the file, the line and what was expected (a
wrong header, a cell that is not a number, a time not after the one before, too few
frames, a file the manifest names but the folder lacks, a CSV file the manifest does
not name), or, with ``skip_bad``, leaves such files out and names them in the
dataset's `skipped`; then `gesture_prims.build_dataset` cuts and resamples the
recordings.

Plain Python/NumPy; nothing here runs under jit.
"""

import csv
import dataclasses
import io
import math
import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np
from jaxtyping import Float

from .._checks import check_path
from .._errors import InputError
from ..kinematics import ANGLE_NAMES, LIMBS, limb_columns
from ._bvh import MANIFEST, _read_bvh_manifest, _Stretch
from ._dataset import Recording
from ._msrc12 import Skipped, is_msrc12_name

TIME_COLUMN = "time"
"""The first column of an angle file: seconds."""
MIN_ROWS = 4
"""The fewest frames an angle file may have (a cubic spline through a repetition)."""
OWN_KINDS = ("csv", "bvh")
"""The kinds of own-data folder `own_data_kind` tells apart."""


@dataclasses.dataclass(frozen=True, eq=False)
class AngleTable:
    """One angle file: `times` `(T,)` seconds, `angles` `(T, 4 x L)` degrees in the order
    of `limb_angle_names(limbs)`, `limbs` the limb set its header holds."""

    times: Float[np.ndarray, " T"]
    angles: Float[np.ndarray, "T D"]
    limbs: tuple[str, ...]


def _header_limbs(names: Sequence[str], where: str) -> tuple[tuple[str, ...], np.ndarray]:
    """The limb set of a header's angle columns and, per angle of
    `limb_angle_names(limbs)`, its column among `names`."""
    expected = (
        f"expected {TIME_COLUMN!r} first, then the four angles {list(ANGLE_NAMES)} "
        "of the right arm, or '<limb>.<angle>' for each limb held (limbs "
        f"{list(LIMBS)}), each once, e.g. time,elevation,azimuth,twist,flexion"
    )
    found: dict[tuple[str, str], int] = {}
    for i, raw in enumerate(names):
        name = raw.strip()
        limb, dot, angle = name.rpartition(".")
        if not dot:
            limb, angle = "right_arm", name
        if limb not in LIMBS or angle not in ANGLE_NAMES or (limb, angle) in found:
            raise InputError(f"{where}: line 1: column {i + 2} is {raw!r}; {expected}")
        found[(limb, angle)] = i
    limbs = tuple(x for x in LIMBS if any(k[0] == x for k in found))
    missing = [f"{x}.{a}" for x in limbs for a in ANGLE_NAMES if (x, a) not in found]
    if not limbs or missing:
        what = f"lacks {missing}" if missing else "has no angle columns"
        raise InputError(f"{where}: line 1: the header {what}; {expected}")
    cols = np.array([found[(x, a)] for x in limbs for a in ANGLE_NAMES])
    return limbs, cols


def _angle_text(path: Path) -> str:
    """The text of the angle file `path` (UTF-8, a byte-order mark allowed)."""
    try:
        return path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except UnicodeDecodeError as e:
        raise InputError(
            f"{path}: not UTF-8 text (byte {e.start}); expected a CSV file of times and angles"
        ) from None
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None


def _frame_values(path: Path, number: int, header: list[str], cells: list[str]) -> list[float]:
    """The numbers of the frame line `number`: one finite number per `header` column."""
    if len(cells) != len(header):
        raise InputError(
            f"{path}: line {number}: {len(cells)} cells; expected {len(header)}, "
            "one per header column"
        )
    values = []
    for name, cell in zip(header, cells, strict=True):
        try:
            v = float(cell)
        except ValueError:
            v = math.nan
        if not math.isfinite(v):
            unit = "seconds" if name.strip() == TIME_COLUMN else "degrees"
            raise InputError(
                f"{path}: line {number}: column {name.strip()!r} is "
                f"{cell!r}; expected a finite number ({unit})"
            )
        values.append(v)
    return values


def read_angle_csv(path: str | os.PathLike) -> AngleTable:
    """Read and check one angle file (see the module docstring).

    **Arguments:**

    - `path`: the CSV file: a header ``time,<angle names>``, then one line per frame,
      seconds and degrees.

    **Returns:** an `AngleTable`. Raises `InputError` naming the file, the line and
    what was expected: a missing or unreadable file, a wrong header, a line of another
    number of cells, a cell that is not a finite number, a time not after the one
    before, fewer than `MIN_ROWS` frames.
    """
    path = Path(check_path("path", path))
    lines = csv.reader(io.StringIO(_angle_text(path)))
    header = next(lines, None)
    if not header or header[0].strip() != TIME_COLUMN:
        raise InputError(
            f"{path}: line 1: header {header or []}; expected {TIME_COLUMN!r} "
            "(seconds) first, then the angle columns in degrees, e.g. "
            "time,elevation,azimuth,twist,flexion"
        )
    limbs, cols = _header_limbs(header[1:], str(path))
    rows = []
    for number, cells in enumerate(lines, start=2):
        if not cells or not any(c.strip() for c in cells):
            continue
        values = _frame_values(path, number, header, cells)
        if rows and not values[0] > rows[-1][1][0]:
            raise InputError(
                f"{path}: line {number}: time {values[0]:g} s is not after "
                f"{rows[-1][1][0]:g} s on line {rows[-1][0]}; expected strictly "
                "increasing times (seconds)"
            )
        rows.append((number, values))
    if len(rows) < MIN_ROWS:
        raise InputError(
            f"{path}: {len(rows)} frame line(s) after the header; expected at least {MIN_ROWS}"
        )
    data = np.array([v for _, v in rows], dtype=np.float64)
    return AngleTable(data[:, 0], data[:, 1:][:, cols], limbs)


def _csv_files(folder: Path) -> list[Path]:
    return sorted(
        p
        for p in folder.rglob("*")
        if p.is_file() and p.suffix.lower() == ".csv" and p != folder / MANIFEST
    )


def _recording(
    s: _Stretch,
    folder: Path,
    limbs: tuple[str, ...] | None,
    first: tuple[str, tuple[str, ...]] | None,
) -> tuple[Recording, tuple]:
    """The `Recording` of one manifest row and the limbs its file holds (first: the
    file that set the dataset's limbs when `limbs` is None)."""
    where = f"{folder / MANIFEST}: line {s.line}"
    if not s.file.is_file():
        raise InputError(
            f"{where}: names {s.source}, which is not in the folder; expected "
            f"a CSV file of {folder}"
        )
    table = read_angle_csv(s.file)
    if limbs is None and first is not None and table.limbs != first[1]:
        raise InputError(
            f"{s.file}: line 1: holds the limbs {list(table.limbs)} but "
            f"{first[0]} holds {list(first[1])}; expected the same limbs in "
            "every file (or choose the limbs to use)"
        )
    try:
        cols = limb_columns(limbs or table.limbs, table.limbs)
    except InputError:
        raise InputError(
            f"{s.file}: line 1: holds the limbs {list(table.limbs)}; expected "
            f"the angles of {list(limbs or ())}"
        ) from None
    times, angles, motion = table.times, table.angles[:, cols], table.angles
    frames = np.arange(times.shape[0])
    segments = None
    if s.span is not None:
        start, stop = s.span
        if stop > times.shape[0]:
            raise InputError(
                f"{where}: frames [{start}, {stop}) of {s.source}; expected "
                f"stop <= its {times.shape[0]} frames"
            )
        times, angles, motion, frames = (x[start:stop] for x in (times, angles, motion, frames))
    if s.repetition is not None:
        segments = np.array([[0, times.shape[0]]])
    return (
        Recording(
            s.gesture,
            s.subject,
            s.source,
            times,
            angles,
            frames,
            motion=motion,
            segments=segments,
            repetition=s.repetition,
        ),
        table.limbs,
    )


def _check_csv_folder(folder: Path) -> None:
    if not folder.is_dir():
        raise InputError(
            f"{folder}: folder not found; expected a folder of CSV files with a {MANIFEST}"
        )
    if not (folder / MANIFEST).is_file():
        raise InputError(
            f"{folder}: no {MANIFEST}; expected one naming each CSV file's "
            "gesture (columns file, gesture, subject, repetition)"
        )


def _manifest_misfits(
    folder: Path, stretches: Sequence[_Stretch]
) -> Iterator[tuple[Path, InputError]]:
    """The manifest's rows that name a file other than CSV, then the folder's CSV files
    that no row names: each file with what is wrong."""
    for s in stretches:
        if s.file.suffix.lower() != ".csv":
            yield (
                s.file,
                InputError(
                    f"{folder / MANIFEST}: line {s.line}: names {s.source}; expected a .csv file"
                ),
            )
    named = {s.file.resolve() for s in stretches}
    for p in _csv_files(folder):
        if p.resolve() not in named:
            yield (
                p,
                InputError(
                    f"{p}: not named in {folder / MANIFEST}; expected a row for "
                    "every CSV file of the folder (or the file moved out of it)"
                ),
            )


def _stretch_recordings(
    stretches: Sequence[_Stretch],
    folder: Path,
    limbs: tuple[str, ...] | None,
    bad: Callable[[Path, InputError], None],
) -> tuple[list[Recording], tuple[str, tuple[str, ...]] | None]:
    """The `Recording` of every CSV stretch (a file that failed once is not read again;
    `bad` is told of each failure) and the first file used with its limbs."""
    recordings, first, failed = [], None, set()
    for s in stretches:
        if s.file.suffix.lower() != ".csv" or s.file in failed:
            continue
        try:
            rec, held = _recording(s, folder, limbs, first)
        except InputError as err:
            failed.add(s.file)
            bad(s.file, err)
            continue
        first = first or (s.source, held)
        recordings.append(rec)
    return recordings, first


@dataclasses.dataclass(frozen=True)
class _CsvRecordings:
    """What `gesture_prims.csv_dataset` builds from: one `Recording` per manifest row
    used, the dataset's `limbs` (as asked, or the first file's) and the files left out
    (`skipped`, with ``skip_bad``)."""

    recordings: list[Recording]
    limbs: tuple[str, ...]
    skipped: list[Skipped]


def _csv_recordings(folder: Path, limbs: tuple[str, ...] | None, skip_bad: bool) -> _CsvRecordings:
    """The recordings of a CSV folder and its manifest (the module docstring): `limbs` a
    checked limb set or None (the files' own); `skip_bad` as for
    `gesture_prims.csv_dataset`. Raises `InputError` for a missing folder or manifest, a
    malformed manifest, the first unusable file (without `skip_bad`), or when no file
    can be used."""
    _check_csv_folder(folder)
    stretches = _read_bvh_manifest(folder)
    skipped: list[Skipped] = []

    def bad(path: Path, err: InputError) -> None:
        if not skip_bad:
            raise err
        skipped.append(Skipped(path, str(err).replace(f"{path}: ", "")))

    for path, err in _manifest_misfits(folder, stretches):
        bad(path, err)
    recordings, first = _stretch_recordings(stretches, folder, limbs, bad)
    if not recordings or first is None:  # (first: set with the first recording)
        why = f" ({skipped[0].path}: {skipped[0].reason})" if skipped else ""
        raise InputError(f"{folder}: no CSV file could be used{why}")
    return _CsvRecordings(recordings, limbs or first[1], skipped)


def own_data_kind(path: str | os.PathLike) -> str | None:
    """Which kind of one's own data `path` is: ``"csv"`` (a folder whose ``manifest.csv``
    has a ``file`` column naming CSV files), ``"bvh"`` (a ``.bvh`` file, a folder whose
    manifest names BVH files, or a folder of ``.bvh`` files), ``"msrc12"`` (a folder of
    MSRC-12 ``.csv`` / ``.tagstream`` files), or None."""
    path = Path(check_path("path", path))
    if path.is_file():
        return "bvh" if path.suffix.lower() == ".bvh" else None
    if not path.is_dir():
        return None
    manifest = path / MANIFEST
    if manifest.is_file():
        try:
            with open(manifest, newline="", encoding="utf-8-sig") as f:
                rows = list(csv.reader(f))
        except (OSError, UnicodeDecodeError, csv.Error):
            return None
        header = [h.strip() for h in rows[0]] if rows else []
        if "file" not in header:
            return None
        col = header.index("file")
        named = [r[col].strip().lower() for r in rows[1:] if len(r) > col and r[col].strip()]
        bvh = sum(x.endswith(".bvh") for x in named)
        return "bvh" if bvh and bvh >= len(named) - bvh else "csv"
    files = [p for p in path.iterdir() if p.is_file()]
    if any(p.suffix.lower() == ".bvh" for p in files):
        return "bvh"
    if any(p.suffix.lower() in (".csv", ".tagstream") and is_msrc12_name(p) for p in files):
        return "msrc12"
    return None
