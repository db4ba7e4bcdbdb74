"""The dataset format: resampled repetitions of several gestures, on disk.

A dataset is a folder:

- ``dataset.npz`` (plain arrays, never pickles; read with ``allow_pickle=False``):
  - ``X``: `(G, R, N, D)` float64, degrees: `G` gestures, up to `R` repetitions
    each, `N` samples of `D = 4 x L` angles (elevation, azimuth, twist, flexion of
    each of the `L` limbs in ``meta["limbs"]``) per repetition;
  - ``names``: `(G,)` unicode, the gesture names, unique;
  - ``counts``: `(G,)` int64, the repetitions gesture `g` really has. Gestures with
    fewer than `R` keep their repetitions in rows `0 .. counts[g] - 1`; the rows
    after are padding, all NaN. NaN anywhere else is an error.
- ``manifest.csv``: one row per repetition present, columns
  ``gesture, index, subject, repetition, source, start, stop``: the gesture's name,
  the row `index` in `X[g]`, who performed it, their own repetition number (or
  empty), the recording it was cut from (a path relative to the folder, or any
  name), and its `[start, stop)` frames in that recording (empty when unknown).
- ``meta.json``: ``format`` (``"gesture-prims dataset"``), ``format_version``,
  ``units`` (``"degrees"``), ``limbs`` (the limb set, e.g. ``["right_arm"]``; a file
  without it holds the paper's one right arm), ``angle_names``
  (`gesture_prims.kinematics.limb_angle_names`), ``n_gestures``, ``max_repetitions``,
  ``n_samples``, ``spacing`` (``"time"`` or ``"arclength"``, how the repetitions
  were resampled), ``package_version``, and the caller's ``extra``.

The recordings themselves may sit in the folder too (e.g. ``recordings/``), named by
the manifest's ``source``; the format does not require them.

Every file is written atomically (temporary file + rename), ``meta.json`` last.
`load_dataset` checks everything and raises `InputError` saying what is wrong and
what was expected: the files, shapes and dtypes, the units field, NaN outside the
padding, non-periodic angles beyond +-3600 degrees (the twist is periodic: whole
turns are allowed), data that look like radians (every value
within +-2 pi although the units say degrees: a real gesture set in degrees
always holds the hanging arm, elevation near -90), and the manifest against `X`.
"""

import csv
import dataclasses
import io
import json
import os
import typing
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from .._errors import InputError
from .._files import write_bytes_atomic, write_json_atomic
from .._version import __version__
from ..kinematics import (
    DEFAULT_LIMBS,
    check_limbs,
    limb_angle_names,
    limb_periods,
    limbs_from_angle_names,
)
from ._msrc12 import Skipped

FORMAT = "gesture-prims dataset"
FORMAT_VERSION = 1
DATA_FILE = "dataset.npz"
MANIFEST_FILE = "manifest.csv"
META_FILE = "meta.json"
MANIFEST_COLUMNS = ("gesture", "index", "subject", "repetition", "source", "start", "stop")
MAX_ABS_DEGREES = 3600.0
"""Largest plausible |angle|, degrees (unwrapped angles can exceed 360, not by this much)."""
SPACINGS = ("time", "arclength")


@dataclasses.dataclass(frozen=True)
class ManifestRow:
    """One repetition in a dataset's manifest.

    - `gesture`: the gesture's name (one of the dataset's `names`).
    - `index`: its row in `X[g]`, `0 <= index < counts[g]`.
    - `subject`: who performed it ("" if unknown).
    - `repetition`: the subject's own repetition number, or None.
    - `source`: the recording it was cut from ("" if unknown).
    - `start`, `stop`: its `[start, stop)` frames in the recording, or None.
    """

    gesture: str
    index: int
    subject: str = ""
    repetition: int | None = None
    source: str = ""
    start: int | None = None
    stop: int | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class Dataset:
    """A loaded (or built) dataset; see the module docstring for the fields' meaning.

    - `X`: `(G, R, N, D)` degrees, NaN in the padding rows.
    - `names`: the `G` gesture names.
    - `counts`: `(G,)` repetitions present per gesture.
    - `manifest`: one `ManifestRow` per repetition present.
    - `meta`: the ``meta.json`` contents.
    - `folder`: where it was loaded from (None if built in memory).
    """

    X: np.ndarray
    names: tuple[str, ...]
    counts: np.ndarray
    manifest: tuple[ManifestRow, ...]
    meta: dict
    folder: Path | None = None
    skipped: tuple[Skipped, ...] = ()
    """Inputs a builder could not use (e.g. MSRC-12 files), with the reason; not saved."""

    def repetitions(self, gesture: int | str) -> np.ndarray:
        """The repetitions present of one gesture (by index or name), `(counts[g], N, D)`."""
        g = self.names.index(gesture) if isinstance(gesture, str) else int(gesture)
        return self.X[g, : int(self.counts[g])]

    @property
    def limbs(self) -> tuple[str, ...]:
        """The limb set of `X`'s `D = 4 x L` angles."""
        return tuple(self.meta.get("limbs", DEFAULT_LIMBS))


def _check_x(x, where: str, limbs: tuple[str, ...]) -> np.ndarray:
    x = np.asarray(x)
    if x.dtype == object or not np.issubdtype(x.dtype, np.floating):
        raise InputError(f"{where}: expected a float array of degrees, got dtype {x.dtype}")
    d = 4 * len(limbs)
    if x.ndim != 4 or x.shape[-1] != d or x.shape[2] < 2 or x.shape[1] < 1:
        raise InputError(
            f"{where}: expected shape (G, R, N, {d}) (gestures, repetitions, samples >= 2, "
            f"4 angles of each limb of {list(limbs)}), got {x.shape}"
        )
    if np.any(np.isinf(x)):
        g, r, n, d = (int(i) for i in np.argwhere(np.isinf(x))[0])
        raise InputError(f"{where}: infinite value at gesture {g}, repetition {r}, sample {n}")
    return x.astype(np.float64, copy=False)


def _check_names(names, g: int, where: str) -> tuple[str, ...]:
    arr = np.asarray(names)
    if arr.dtype.kind not in "U" or arr.ndim != 1:
        raise InputError(
            f"{where}: expected a 1-D array of strings, got dtype {arr.dtype} shape {arr.shape}"
        )
    out = tuple(str(s) for s in arr)
    if len(out) != g:
        raise InputError(f"{where}: expected {g} names, one per gesture of X, got {len(out)}")
    if any(not s.strip() for s in out):
        raise InputError(f"{where}: expected non-empty gesture names, got {list(out)}")
    if len(set(out)) != len(out):
        dup = sorted({s for s in out if out.count(s) > 1})
        raise InputError(f"{where}: gesture names must be unique, {dup} repeat")
    return out


def _infer_counts(x: np.ndarray) -> np.ndarray:
    present = np.all(np.isfinite(x), axis=(2, 3))  # (G, R)
    return np.array(
        [int(np.argmin(row)) if not row.all() else row.size for row in present], dtype=np.int64
    )


def _check_counts(
    counts, x: np.ndarray, names: Sequence[str], where: str, angle_names: Sequence[str]
) -> np.ndarray:
    g, r = x.shape[:2]
    c = np.asarray(counts)
    if not np.issubdtype(c.dtype, np.integer) or c.shape != (g,):
        raise InputError(
            f"{where}: expected {g} integer repetition counts, got dtype {c.dtype} shape {c.shape}"
        )
    c = c.astype(np.int64)
    bad = np.flatnonzero((c < 1) | (c > r))
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{where}: gesture {names[i]!r} has count {c[i]}; expected 1 to R = {r} repetitions"
        )
    for gi in range(g):
        kept, pad = x[gi, : c[gi]], x[gi, c[gi] :]
        if np.any(np.isnan(kept)):
            ri, ni, di = (int(i) for i in np.argwhere(np.isnan(kept))[0])
            raise InputError(
                f"X: NaN in gesture {names[gi]!r} repetition {ri} sample {ni} "
                f"({angle_names[di]}), which counts = {c[gi]} says is present; expected finite "
                "angles in the repetitions present and NaN only in the padding after them"
            )
        if pad.size and not np.all(np.isnan(pad)):
            ri = int(np.argwhere(~np.isnan(pad))[0, 0]) + int(c[gi])
            raise InputError(
                f"X: gesture {names[gi]!r} repetition {ri} is padding (counts = {c[gi]}) but "
                "holds numbers; expected all NaN after the repetitions present"
            )
    return c


def _check_degrees(x: np.ndarray, counts: np.ndarray, where: str, limbs: tuple[str, ...]) -> None:
    present = np.concatenate(
        [x[g, : counts[g]].reshape(-1, x.shape[-1]) for g in range(x.shape[0])]
    )
    peak = float(np.max(np.abs(present)))
    # a periodic angle (the twist) may sit any whole number of turns away
    fixed = np.array([p is None for p in limb_periods(limbs)])
    fixed_peak = float(np.max(np.abs(present[:, fixed])))
    if fixed_peak > MAX_ABS_DEGREES:
        raise InputError(
            f"{where}: non-periodic angles reach {fixed_peak:.4g} degrees; expected within "
            f"+-{MAX_ABS_DEGREES:g} (not degrees, or not angles?)"
        )
    if peak < 2 * np.pi:
        raise InputError(
            f"{where}: every angle lies within +-2 pi ({peak:.3g} at most), which looks like "
            "radians; expected degrees (a gesture set holds the hanging arm, elevation near "
            "-90 degrees)"
        )


def _as_rows(manifest: Iterable) -> list[ManifestRow]:
    rows = []
    for i, row in enumerate(manifest):
        if isinstance(row, ManifestRow):
            rows.append(row)
        elif isinstance(row, Mapping):
            unknown = sorted(set(row) - set(MANIFEST_COLUMNS))
            if unknown:
                raise InputError(
                    f"manifest[{i}]: unknown column(s) {unknown}; expected {list(MANIFEST_COLUMNS)}"
                )
            try:
                rows.append(ManifestRow(**row))
            except TypeError as e:
                raise InputError(
                    f"manifest[{i}]: {e}; expected at least gesture and index"
                ) from None
        else:
            raise InputError(
                f"manifest[{i}]: expected a ManifestRow or a mapping, got {type(row).__name__}"
            )
    return rows


def _opt_int(value, what: str) -> int | None:
    if value is None or value == "":
        return None
    if isinstance(value, bool):
        raise InputError(f"{what}: expected an integer, got {value!r}")
    try:
        out = int(value)
    except (TypeError, ValueError):
        raise InputError(f"{what}: expected an integer, got {value!r}") from None
    if isinstance(value, float) and value != out:
        raise InputError(f"{what}: expected an integer, got {value!r}")
    return out


def _check_manifest(
    rows: list[ManifestRow], names: Sequence[str], counts: np.ndarray, where: str
) -> tuple[ManifestRow, ...]:
    seen: dict[tuple[str, int], int] = {}
    out = []
    for i, row in enumerate(rows):
        label = f"{where} row {i + 1}"
        if row.gesture not in names:
            raise InputError(
                f"{label}: gesture {row.gesture!r} is not in the dataset's names {list(names)}"
            )
        index = _opt_int(row.index, f"{label}: index")
        g = names.index(row.gesture)
        if index is None or not 0 <= index < counts[g]:
            raise InputError(
                f"{label}: index {row.index!r} of gesture {row.gesture!r}; expected 0 to "
                f"{counts[g] - 1} (counts = {counts[g]})"
            )
        key = (row.gesture, index)
        if key in seen:
            raise InputError(
                f"{label}: repeats gesture {row.gesture!r} index {index} "
                f"(row {seen[key] + 1}); expected one row per repetition"
            )
        seen[key] = i
        start = _opt_int(row.start, f"{label}: start")
        stop = _opt_int(row.stop, f"{label}: stop")
        if (start is None) != (stop is None) or (
            start is not None and not 0 <= start < stop  # type: ignore[operator]
        ):
            raise InputError(
                f"{label}: start {row.start!r}, stop {row.stop!r}; expected both "
                "empty or 0 <= start < stop"
            )
        out.append(
            dataclasses.replace(
                row,
                index=index,
                subject=str(row.subject or ""),
                source=str(row.source or ""),
                repetition=_opt_int(row.repetition, f"{label}: repetition"),
                start=start,
                stop=stop,
            )
        )
    missing = [
        (names[g], r)
        for g in range(len(names))
        for r in range(int(counts[g]))
        if (names[g], r) not in seen
    ]
    if missing:
        raise InputError(
            f"{where}: no row for {len(missing)} repetition(s), first gesture "
            f"{missing[0][0]!r} index {missing[0][1]}; expected one row per repetition present"
        )
    return tuple(out)


def _manifest_csv(rows: Sequence[ManifestRow]) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(MANIFEST_COLUMNS)
    for row in rows:
        w.writerow(["" if getattr(row, c) is None else getattr(row, c) for c in MANIFEST_COLUMNS])
    return buf.getvalue().encode("utf-8")


def save_dataset(
    folder: str | os.PathLike,
    X,
    names: Sequence[str],
    manifest: Iterable | None = None,
    counts=None,
    spacing: str = "time",
    extra: dict | None = None,
    limbs: Sequence[str] | str = DEFAULT_LIMBS,
) -> Path:
    """Write a dataset folder (see the module docstring), atomically file by file.

    **Arguments:**

    - `folder`: the dataset folder, created if missing; existing dataset files in it
      are replaced.
    - `X`: `(G, R, N, D)` degrees, `D = 4 x L` angles of the limb set `limbs`;
      gestures with fewer than `R` repetitions padded with NaN rows after their own.
    - `names`: `G` unique gesture names.
    - `manifest`: one `ManifestRow` (or mapping with its fields) per repetition
      present; None writes rows with only the gesture and index.
    - `counts`: `(G,)` repetitions present per gesture; None counts the leading rows
      without NaN.
    - `spacing`: how the repetitions were resampled, ``"time"`` or ``"arclength"``.
    - `extra`: JSON-serialisable metadata stored under ``meta["extra"]``.
    - `limbs`: the limb set of `X`'s angles (default the paper's one right arm).

    **Returns:** the folder. Raises `InputError` (and writes nothing) when the
    arguments break the format.
    """
    limbs = check_limbs(limbs)
    x = _check_x(X, "X", limbs)
    g, r, n, _ = x.shape
    names_t = _check_names(np.asarray(list(names), dtype=str), g, "names")
    c = _check_counts(
        _infer_counts(x) if counts is None else counts,
        x,
        names_t,
        "counts",
        limb_angle_names(limbs),
    )
    _check_degrees(x, c, "X", limbs)
    if spacing not in SPACINGS:
        raise InputError(f"spacing: expected one of {SPACINGS}, got {spacing!r}")
    if manifest is None:
        rows = [ManifestRow(names_t[gi], ri) for gi in range(g) for ri in range(int(c[gi]))]
    else:
        rows = _as_rows(manifest)
    rows_t = _check_manifest(rows, names_t, c, "manifest")
    meta = _meta(g, r, n, spacing, extra, limbs)
    try:
        json.dumps(meta, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise InputError(f"extra: expected JSON-serialisable metadata: {e}") from None

    folder = Path(folder)
    buf = io.BytesIO()
    np.savez_compressed(buf, X=x, names=np.asarray(names_t, dtype=str), counts=c)
    write_bytes_atomic(folder / DATA_FILE, buf.getvalue())
    write_bytes_atomic(folder / MANIFEST_FILE, _manifest_csv(rows_t))
    write_json_atomic(folder / META_FILE, meta)
    return folder


def _read_json(path: Path) -> dict:
    """The JSON object in `path`."""
    if not path.is_file():
        raise InputError(f"{path}: missing; expected the dataset's {META_FILE}")
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(meta, dict):
        raise InputError(f"{path}: expected a JSON object, got {type(meta).__name__}")
    return meta


def _meta_limbs(meta: dict, path: Path) -> tuple[str, ...]:
    """The limb set of ``meta.json`` (absent: the paper's one right arm), checked against
    its ``angle_names``."""
    raw = meta.get("limbs", list(DEFAULT_LIMBS))
    if not isinstance(raw, list) or not all(isinstance(x, str) for x in raw):
        raise InputError(f"{path}: limbs is {raw!r}; expected a list of limb names")
    try:
        limbs = check_limbs(raw)
    except InputError as err:
        raise InputError(f"{path}: {err}") from None
    names = meta.get("angle_names")
    try:
        ok = isinstance(names, list) and limbs_from_angle_names(names) == limbs
    except InputError:
        ok = False
    if not ok:
        raise InputError(
            f"{path}: angle_names is {names!r}; expected "
            f"{list(limb_angle_names(limbs))} for the limbs {list(limbs)}"
        )
    return limbs


def _read_meta(path: Path) -> dict:
    meta = _read_json(path)
    if meta.get("format") != FORMAT:
        raise InputError(f"{path}: format is {meta.get('format')!r}; expected {FORMAT!r}")
    if meta.get("format_version") != FORMAT_VERSION:
        raise InputError(
            f"{path}: format_version is {meta.get('format_version')!r}; this "
            f"version of gesture-prims reads version {FORMAT_VERSION}"
        )
    if meta.get("units") != "degrees":
        raise InputError(f"{path}: units is {meta.get('units')!r}; expected 'degrees'")
    meta["limbs"] = list(_meta_limbs(meta, path))
    if meta.get("spacing") not in SPACINGS:
        raise InputError(f"{path}: spacing is {meta.get('spacing')!r}; expected one of {SPACINGS}")
    return meta


def _read_manifest(path: Path) -> list[ManifestRow]:
    if not path.is_file():
        raise InputError(f"{path}: missing; expected the dataset's {MANIFEST_FILE}")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not UTF-8 text (byte {e.start})") from None
    reader = csv.DictReader(io.StringIO(text))
    header = tuple(reader.fieldnames or ())
    if header != MANIFEST_COLUMNS:
        raise InputError(f"{path}: header {list(header)}; expected {list(MANIFEST_COLUMNS)}")
    rows = []
    for i, rec in enumerate(reader, start=2):
        if None in rec or any(v is None for v in rec.values()):
            raise InputError(f"{path}: line {i}: expected {len(MANIFEST_COLUMNS)} columns")
        rows.append(
            ManifestRow(
                gesture=rec["gesture"],
                # None (an empty cell) is refused with its row by _check_manifest
                index=typing.cast(int, _opt_int(rec["index"], f"{path}: line {i}: index")),
                subject=rec["subject"],
                repetition=_opt_int(rec["repetition"], f"{path}: line {i}: repetition"),
                source=rec["source"],
                start=_opt_int(rec["start"], f"{path}: line {i}: start"),
                stop=_opt_int(rec["stop"], f"{path}: line {i}: stop"),
            )
        )
    return rows


def load_dataset(folder: str | os.PathLike) -> Dataset:
    """Read and check a dataset folder written by `save_dataset`.

    **Arguments:**

    - `folder`: the dataset folder.

    **Returns:** a `Dataset`. Raises `InputError` naming the file and what is wrong:
    a missing file, a pickled or object array, a wrong shape or dtype, units other
    than degrees, angles that look like radians or exceed +-3600, NaN outside the
    padding, or a manifest that does not match `X`.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: dataset folder not found")
    meta = _read_meta(folder / META_FILE)
    data_path = folder / DATA_FILE
    if not data_path.is_file():
        raise InputError(f"{data_path}: missing; expected the dataset's arrays")
    if not zipfile.is_zipfile(data_path):
        raise InputError(f"{data_path}: not an .npz (zip) file")
    try:
        with np.load(data_path, allow_pickle=False) as npz:
            keys = set(npz.files)
            arrays = {k: npz[k] for k in ("X", "names", "counts") if k in keys}
    except ValueError as e:
        raise InputError(
            f"{data_path}: holds an object (pickled) array, which is never loaded; expected "
            f"plain numeric and string arrays ({e})"
        ) from None
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        raise InputError(f"{data_path}: not a readable .npz file ({e})") from None
    missing = sorted({"X", "names"} - set(arrays))
    if missing:
        raise InputError(f"{data_path}: no array {missing}; expected X, names and counts")
    limbs = tuple(meta["limbs"])
    x = _check_x(arrays["X"], f"{data_path}: X", limbs)
    names = _check_names(arrays["names"], x.shape[0], f"{data_path}: names")
    counts = arrays.get("counts")
    if counts is None:
        counts = np.full(x.shape[0], x.shape[1], np.int64)
    counts = _check_counts(counts, x, names, f"{data_path}: counts", limb_angle_names(limbs))
    _check_degrees(x, counts, f"{data_path}: X", limbs)
    for key, value in (
        ("n_gestures", x.shape[0]),
        ("max_repetitions", x.shape[1]),
        ("n_samples", x.shape[2]),
    ):
        if meta.get(key) != value:
            raise InputError(
                f"{folder / META_FILE}: {key} is {meta.get(key)!r} but X has "
                f"shape {x.shape}; expected {value}"
            )
    rows = _check_manifest(
        _read_manifest(folder / MANIFEST_FILE), names, counts, str(folder / MANIFEST_FILE)
    )
    return Dataset(X=x, names=names, counts=counts, manifest=rows, meta=meta, folder=folder)


def _meta(
    g: int, r: int, n: int, spacing: str, extra: dict | None, limbs: tuple[str, ...] = DEFAULT_LIMBS
) -> dict:
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "units": "degrees",
        "limbs": list(limbs),
        "angle_names": list(limb_angle_names(limbs)),
        "n_gestures": g,
        "max_repetitions": r,
        "n_samples": n,
        "spacing": spacing,
        "package_version": __version__,
        "extra": dict(extra or {}),
    }


@dataclasses.dataclass(frozen=True, eq=False)
class Recording:
    """One continuous recording to cut into repetitions with `gesture_prims.build_dataset`.

    - `gesture`: the gesture's name; `subject`: who; `source`: where it came from.
    - `times`: `(T,)` seconds; `angles`: `(T, D)` degrees, the dataset's limb set.
    - `frames`: optional `(T,)` frame numbers in the source (e.g. csv lines) for the
      manifest's start/stop; None uses the indices into `times`.
    - `motion`: optional `(T, 4 x L')` degrees, the angles `segment_gestures` cuts the
      recording by (e.g. every limb, so that a bow or a kick is found while the
      dataset keeps one arm); None segments by `angles`.
    - `segments`: optional `(M, 2)` `[start, stop)` indices into `times`, the
      repetitions as given (e.g. `tag_segments`); None finds them by `motion`.
    - `repetition`: the subject's number of a recording that is one repetition (e.g. one
      file per repetition): its whole length is the repetition (unless `segments` says
      otherwise) and the manifest's ``repetition`` is this number; None: a recording of
      repetitions, numbered 1, 2, ... in order.
    """

    gesture: str
    subject: str
    source: str
    times: np.ndarray
    angles: np.ndarray
    frames: np.ndarray | None = None
    motion: np.ndarray | None = None
    segments: np.ndarray | None = None
    repetition: int | None = None
