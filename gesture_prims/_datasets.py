"""The dataset builders: recordings cut into repetitions, resampled and stacked by gesture.

The readers (`gesture_prims.io`: MSRC-12, BVH, CSV with a manifest) give continuous
recordings (`gesture_prims.io.Recording`: times in seconds, angles in degrees); here
each is cut into repetitions by the segmentation (`segment_gestures`, or the
repetitions as given), every repetition resampled to `n` samples (`split_repetitions`,
`resample`) and the repetitions stacked by gesture into an in-memory
`gesture_prims.io.Dataset` (`X`: `(G, R, N, D)` degrees, NaN padding after each
gesture's own), which `gesture_prims.io.save_dataset` writes.

These are the pipeline's first stage, above the readers: the data flow down from the
files through `io` to here, and `io` never imports the JAX segmenter or resampler.
"""

import dataclasses
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from ._checks import check_int, check_path
from ._errors import InputError
from ._segment import SegmentParams, segment_gestures, segment_params, split_repetitions
from .io._bvh import MANIFEST, _bvh_recordings, _check_twist
from .io._csv import _csv_recordings, own_data_kind
from .io._dataset import SPACINGS, Dataset, ManifestRow, Recording, _check_degrees, _meta
from .io._msrc12 import Skipped, load_msrc12_folder, tag_segments
from .kinematics import DEFAULT_LIMBS, LIMBS, check_limbs, limb_columns


def _check_recordings(recordings) -> None:
    if isinstance(recordings, str | bytes | os.PathLike) or not hasattr(recordings, "__iter__"):
        raise InputError(
            f"recordings: expected an iterable of Recording, got {type(recordings).__name__}"
        )


def _repetitions(
    rec: Recording, limbs: tuple[str, ...], p: SegmentParams, n: int, spacing: str
) -> tuple[np.ndarray, np.ndarray]:
    """One recording's repetitions, resampled: `(M, n, 4 x L)` degrees, and their
    `(M, 2)` `[start, stop)` indices into `rec.times`. The segments are `rec.segments`,
    else the whole recording (one repetition, `rec.repetition`), else those
    `segment_gestures` finds in `rec.motion` (or `rec.angles`)."""
    angles = np.asarray(rec.angles)
    if angles.ndim != 2 or angles.shape[1] != 4 * len(limbs):
        raise InputError(
            f"angles: expected shape (T, {4 * len(limbs)}), the limbs "
            f"{list(limbs)}, got {angles.shape}"
        )
    motion = angles if rec.motion is None else np.asarray(rec.motion)
    if rec.segments is not None:
        segs = np.asarray(rec.segments)
    elif rec.repetition is not None:  # the whole recording is one repetition
        segs = np.array([[0, angles.shape[0]]])
    else:
        segs = segment_gestures(rec.times, motion, p)
    if segs.shape[0] == 0:
        raise InputError("no gesture found in the recording")
    return split_repetitions(rec.times, angles, segs, n=n, spacing=spacing)


def _manifest_rows(rec: Recording, segs: np.ndarray, first: int) -> list[ManifestRow]:
    """The manifest rows of one recording's segments `(M, 2)`, the first at row `first`
    of its gesture; `start`/`stop` in the recording's own frame numbers."""
    frames = np.arange(len(rec.times)) if rec.frames is None else np.asarray(rec.frames)
    return [
        ManifestRow(
            rec.gesture,
            first + k,
            rec.subject,
            k + 1 if rec.repetition is None else rec.repetition,
            rec.source,
            int(frames[a]),
            int(frames[b - 1]) + 1,
        )
        for k, (a, b) in enumerate(segs)
    ]


def _stack(
    by_gesture: Mapping[str, list[np.ndarray]], n: int, d: int
) -> tuple[np.ndarray, np.ndarray]:
    """`X` `(G, R, n, d)`, each gesture's repetitions first and NaN after, and its
    `(G,)` counts."""
    counts = np.array([len(v) for v in by_gesture.values()], np.int64)
    X = np.full((len(by_gesture), int(counts.max()), n, d), np.nan)
    for g, reps in enumerate(by_gesture.values()):
        X[g, : len(reps)] = np.stack(reps)
    return X, counts


def build_dataset(
    recordings: Iterable[Recording],
    n: int = 100,
    spacing: str = "time",
    params=None,
    extra: dict | None = None,
    limbs: Sequence[str] | str = DEFAULT_LIMBS,
    skip_bad: bool = False,
    **overrides,
) -> Dataset:
    """Segment continuous recordings, resample every repetition and stack them by gesture.

    **Arguments:**

    - `recordings`: `Recording`s; several may share a gesture (different subjects).
    - `n`: samples per repetition; `spacing`: ``"time"`` or ``"arclength"`` (see
      `gesture_prims.resample`).
    - `params`, `**overrides`: the `gesture_prims.SegmentParams` for
      `segment_gestures`; they are recorded in ``meta["extra"]["segment_params"]``.
    - `extra`: more metadata for ``meta["extra"]``.
    - `limbs`: the limb set of the recordings' `angles` (`D = 4 x L`).
    - `skip_bad`: False: a recording in which no gesture is found raises `InputError`
      naming its source; True: it goes to the dataset's `skipped` with the reason.

    **Returns:** an in-memory `Dataset` (`folder` None), gestures in order of first
    appearance, repetitions in recording order; save it with `save_dataset`.
    """
    limbs = check_limbs(limbs)
    n = check_int("n", n, lo=2)
    p = segment_params(params, **overrides)
    if spacing not in SPACINGS:
        raise InputError(f"spacing: expected one of {SPACINGS}, got {spacing!r}")
    _check_recordings(recordings)
    by_gesture: dict[str, list[np.ndarray]] = {}
    rows: list[ManifestRow] = []
    skipped: list[Skipped] = []
    for i, rec in enumerate(recordings):
        if not isinstance(rec, Recording):
            raise InputError(
                f"recordings[{i}]: expected a Recording (gesture, subject, "
                f"source, times, angles), got {type(rec).__name__}"
            )
        try:
            x, segs = _repetitions(rec, limbs, p, n, spacing)
        except InputError as err:
            if not skip_bad:
                raise InputError(f"{rec.source}: {err}") from err
            skipped.append(Skipped(Path(rec.source), str(err)))
            continue
        reps = by_gesture.setdefault(rec.gesture, [])
        rows += _manifest_rows(rec, segs, len(reps))
        reps.extend(x[k] for k in range(len(segs)))
    if not by_gesture:
        why = f" ({skipped[0].path}: {skipped[0].reason})" if skipped else ""
        raise InputError(
            f"recordings: expected at least one recording with gestures, got none{why}"
        )
    X, counts = _stack(by_gesture, n, 4 * len(limbs))
    names = tuple(by_gesture)
    info = {"segment_params": dataclasses.asdict(p), **dict(extra or {})}
    _check_degrees(X, counts, "X", limbs)
    return Dataset(
        X=X,
        names=names,
        counts=counts,
        manifest=tuple(rows),
        meta=_meta(len(names), X.shape[1], n, spacing, info, limbs),
        skipped=tuple(skipped),
    )


def msrc12_dataset(
    folder: str | os.PathLike,
    n: int = 100,
    limbs: Sequence[str] | str = DEFAULT_LIMBS,
    spacing: str = "time",
    params=None,
    per_subject: bool = False,
    gesture: int | Sequence[int] | None = None,
    subjects: Sequence[str] | None = None,
    segmentation: str = "motion",
    **overrides,
) -> Dataset:
    """A dataset from a folder of MSRC-12 recordings: one gesture per MSRC gesture id,
    every subject's repetitions as found by `segment_gestures` (or by the tags).

    **Arguments:**

    - `folder`: the folder of csv + tagstream pairs (e.g. the published
      ``MicrosoftGestureDataset-RC/data``).
    - `n`, `spacing`, `params`, `**overrides`: as for `build_dataset`.
    - `limbs`: the limb set whose angles the dataset holds; the recordings are cut by
      the motion of every limb (`Recording.motion`), whichever limbs the gesture uses.
    - `per_subject`: one gesture per gesture id and subject, named
      ``"G3 Push right/p05"``, instead of one per gesture id over all subjects.
    - `gesture`, `subjects`: only this gesture id (or these ids), only these subjects.
    - `segmentation`: ``"motion"`` (`segment_gestures` on every limb's motion) or
      ``"tags"``: one repetition per action point of the tagstream, between the
      midpoints with its neighbours (`tag_segments`); a file with no tag in its
      frames is skipped.

    Gesture names are ``"G<id> <name>"``, e.g. ``"G3 Push right"``; the manifest's
    `source` is the csv file name and `start`/`stop` its 0-based lines. Files that
    cannot be loaded, or in which no gesture is found, are in the dataset's
    `skipped`; tags dropped from a file are in ``meta["extra"]["notes"]``.
    """
    limbs = check_limbs(limbs)
    check_int("n", n, lo=2)
    if segmentation not in ("motion", "tags"):
        raise InputError(f"segmentation: expected 'motion' or 'tags', got {segmentation!r}")
    found = load_msrc12_folder(folder, limbs=LIMBS, gesture=gesture, subjects=subjects)
    cols = limb_columns(limbs)
    recs = sorted(found.recordings, key=lambda r: (r.gesture, r.subject, r.name))

    def name(r) -> str:
        base = f"G{r.gesture} {r.gesture_name}"
        return f"{base}/{r.subject}" if per_subject else base

    segments, no_tags = {}, []  # by tags: each file's segments, or why it has none
    if segmentation == "tags":
        for r in recs:
            try:
                segments[r.path] = tag_segments(r.tag_frames, len(r.times))
            except InputError as err:
                no_tags.append(Skipped(r.path, str(err)))
        recs = [r for r in recs if r.path in segments]
    ds = build_dataset(
        (
            Recording(
                name(r),
                r.subject,
                r.path.name,
                r.times,
                r.angles[:, cols],
                r.frames,
                motion=r.angles,
                segments=segments.get(r.path),
            )
            for r in recs
        ),
        n=n,
        spacing=spacing,
        params=params,
        limbs=limbs,
        skip_bad=True,
        extra={
            "source": "MSRC-12",
            "folder": str(Path(folder)),
            "notes": [f"{x.path.name}: {x.reason}" for x in found.notes],
        },
        **overrides,
    )
    return dataclasses.replace(ds, skipped=found.skipped + tuple(no_tags) + ds.skipped)


def bvh_dataset(
    path: str | os.PathLike,
    n: int = 100,
    limbs: Sequence[str] | str = DEFAULT_LIMBS,
    spacing: str = "time",
    params=None,
    joints: Mapping[str, str] | None = None,
    twist: str = "rotations",
    **overrides,
) -> Dataset:
    """A dataset from BVH motion capture: every repetition `segment_gestures` finds.

    **Arguments:**

    - `path`, one of:
      - a folder with a ``manifest.csv``: one row per labelled file or stretch, columns
        ``file`` (the .bvh file, relative to the folder), ``gesture`` (its name),
        optionally ``subject``, ``repetition`` and ``start``, ``stop`` (`[start, stop)`
        frames of the file, 0-based MOTION lines, both empty for the whole file). A file
        may have several rows (several stretches, of one or several gestures); each
        stretch is cut into repetitions on its own, so it should start and end at rest;
        a row with a ``repetition`` number is one repetition as it is (not cut). Files in
        the folder that the manifest does not name are left out (noted in
        ``meta["extra"]["notes"]``);
      - a single ``.bvh`` file of repetitions of one gesture, named after the file stem;
      - a folder without a manifest: each ``.bvh`` file in it is one gesture named after
        its stem, and each sub-folder holding ``.bvh`` files is one gesture named after
        the sub-folder, its files the gesture's takes (``wave/take1.bvh``,
        ``wave/take2.bvh``). A CMU-style name such as ``02_05.bvh`` is a take, not a
        gesture: label such files with a manifest.
    - `n`, `spacing`, `params`, `**overrides`: as for `build_dataset` (samples per
      repetition, their spacing, the `SegmentParams`).
    - `limbs`: the limb set whose angles the dataset holds (`D = 4 x L`); the recordings
      are cut by the motion of all four limbs (`Recording.motion`), so that a kick is
      found while the dataset keeps one arm, or, for a skeleton without all four (an
      upper body), by the set's own.
    - `joints`, `twist`: as for `bvh_limb_angles`, for every file.

    Frame times come from each file's Frame Time. The manifest's `source` is the file
    (relative to the folder), `start`/`stop` its frames. Files that cannot be read (or
    lack a joint), stretches past a file's end and recordings in which no gesture is
    found are in the dataset's `skipped`, with the reason; the others are used.

    **Returns:** an in-memory `Dataset`; `save_dataset` writes it. Raises `InputError`
    for a missing path, a malformed manifest, or when no file gives a repetition.
    """
    limbs = check_limbs(limbs)
    _check_twist(twist)
    check_int("n", n, lo=2)
    found = _bvh_recordings(path, limbs, joints, twist)
    ds = build_dataset(
        found.recordings,
        n=n,
        spacing=spacing,
        params=params,
        limbs=limbs,
        skip_bad=True,
        extra={
            "source": "BVH",
            "path": str(found.path),
            "layout": found.layout,
            "twist": twist,
            "notes": found.notes,
        },
        **overrides,
    )
    return dataclasses.replace(ds, skipped=tuple(found.skipped) + ds.skipped)


def csv_dataset(
    folder: str | os.PathLike,
    n: int = 100,
    limbs: Sequence[str] | str | None = None,
    spacing: str = "time",
    params=None,
    skip_bad: bool = False,
    **overrides,
) -> Dataset:
    """A dataset from a folder of CSV angle files and its ``manifest.csv`` (see the module
    docstring for the format).

    **Arguments:**

    - `folder`: the folder holding ``manifest.csv`` and the files it names.
    - `n`, `spacing`, `params`, `**overrides`: as for `build_dataset` (samples per
      repetition, their spacing, the `SegmentParams` that cut the recordings).
    - `limbs`: the limb set the dataset holds (`D = 4 x L`), which every file must
      hold; None: the limbs of the files' headers, the same in every file.
    - `skip_bad`: False: the first unusable file (or manifest row) raises `InputError`
      naming it, the line and what was expected; True: such files are left out and
      named in the dataset's `skipped`, the others used.

    **Returns:** an in-memory `Dataset` (``meta["extra"]["source"]`` ``"CSV"``); the
    manifest's `source` is each file relative to the folder, `start`/`stop` its frames.
    Raises `InputError` for a missing folder or manifest, a malformed manifest, or
    when no file gives a repetition.
    """
    folder = Path(check_path("folder", folder))
    check_int("n", n, lo=2)
    limbs = None if limbs is None else check_limbs(limbs)
    found = _csv_recordings(folder, limbs, skip_bad)
    ds = build_dataset(
        found.recordings,
        n=n,
        spacing=spacing,
        params=params,
        limbs=found.limbs,
        skip_bad=skip_bad,
        extra={"source": "CSV", "folder": str(folder)},
        **overrides,
    )
    return dataclasses.replace(ds, skipped=tuple(found.skipped) + ds.skipped)


def own_dataset(
    path: str | os.PathLike,
    n: int = 100,
    limbs: Sequence[str] | str | None = None,
    spacing: str = "time",
    skip_bad: bool = False,
    **overrides,
) -> tuple[str, Dataset]:
    """A dataset from one's own data, whichever kind `path` is (`own_data_kind`): a CSV
    folder with its manifest (`csv_dataset`), BVH (`bvh_dataset`) or an MSRC-12 folder
    (`msrc12_dataset`).

    **Arguments:**

    - `path`: the folder (or one ``.bvh`` file).
    - `n`, `spacing`, `**overrides`: samples per repetition, their spacing, the
      `SegmentParams` fields.
    - `limbs`: the dataset's limb set; None: the files' own (CSV) or the paper's one
      right arm (BVH, MSRC-12).
    - `skip_bad`: False: an unusable file raises `InputError` naming it and what was
      expected; True: such files are left out (the dataset's `skipped`).

    **Returns:** `(kind, dataset)`, the kind ``"csv"``, ``"bvh"`` or ``"msrc12"``.
    """
    path = Path(check_path("path", path))
    if not path.exists():
        raise InputError(
            f"{path}: not found; expected a folder of CSV files with a "
            f"{MANIFEST}, a BVH folder or file, or an MSRC-12 folder"
        )
    kind = own_data_kind(path)
    if kind is None:
        raise InputError(
            f"{path}: not a folder of CSV files with a {MANIFEST} (columns "
            "file, gesture, subject, repetition), of .bvh files, or of MSRC-12 "
            ".csv/.tagstream files"
        )
    if kind == "csv":
        return kind, csv_dataset(
            path, n=n, limbs=limbs, spacing=spacing, skip_bad=skip_bad, **overrides
        )
    limbs = ("right_arm",) if limbs is None else limbs
    build = bvh_dataset if kind == "bvh" else msrc12_dataset
    ds = build(path, n=n, limbs=limbs, spacing=spacing, **overrides)
    if ds.skipped and not skip_bad:
        first = ds.skipped[0]
        more = f" ({len(ds.skipped) - 1} more unusable)" if len(ds.skipped) > 1 else ""
        raise InputError(
            f"{first.path}: {first.reason}{more}; expected every file usable "
            "(or leave the unusable ones out)"
        )
    return kind, ds
