"""The labelled data of the recognition experiment: a config's dataset as resampled
repetitions with their labels and subjects, the raw segments (for DTW) and the whole
recordings (for the streaming check).

    load_labelled(cfg, workdir)   -> LabelledData (its `streams`: `Stream`)

A repetition's source ``file[start:stop]`` names its recording and frames (`_SOURCE`);
the repetitions of one file and gesture form a sequence (`_sequences`).
"""

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._config import Config, resolve_path
from .._errors import InputError
from .._pipeline import describe_error, load_repetitions
from .._recordings import MANIFEST, read_manifest, recording_angles
from ..io import load_msrc12
from ._rconfig import _check_cfg


@dataclass
class Stream:
    """A whole recording of one subject, for the streaming check.

    - `times` `(T,)` seconds, `angles` `(T, D)` degrees, the angles of the limbs used.
    - `truth`: `(label, start, stop)` frames of each true repetition, where known.
    - `tags`: `(label, frame)` action points (MSRC-12), where known.
    """

    subject: str
    name: str
    times: np.ndarray
    angles: np.ndarray
    truth: list = field(default_factory=list)
    tags: list = field(default_factory=list)


@dataclass
class LabelledData:
    """Labelled repetitions of one dataset.

    - `x`: `(M, N, D)` resampled repetitions, degrees (4 angles per limb); `labels`,
      `subjects`: `(M,)` str.
    - `raw`: the `M` raw segments `(T_i, D)` at the recording's frame rate, or None.
    - `sources`: where each repetition came from; `classes`: class names in order.
    - `streams`: the whole recordings (empty for a saved dataset).
    - `skipped`: `(path, reason)` of every recording, file or gesture left out.
    - `usage`: e.g. ``"2 of 3 recordings used"`` where some were left out, else "".
    - `notes`: `(path, note)` of recordings used with something missing (cut short).
    """

    description: str
    x: np.ndarray
    labels: np.ndarray
    subjects: np.ndarray
    raw: list | None
    sources: list
    classes: list
    streams: list
    skipped: list = field(default_factory=list)
    usage: str = ""
    notes: list = field(default_factory=list)


_SOURCE = re.compile(r"^(?P<file>.*)\[(?P<start>\d+):(?P<stop>\d+)\]$")


def _source_file(source: str) -> str | None:
    """The recording file a repetition's source ``file[start:stop]`` names, or None."""
    m = _SOURCE.match(str(source))
    return m["file"] if m else None


def _manifest_truth(folder: Path) -> dict[str, list]:
    """`(gesture, start, stop)` frames per recording source, from a recordings manifest
    (`read_manifest`; {} where the folder has none)."""
    if not (folder / MANIFEST).is_file():
        return {}
    out: dict[str, list] = {}
    for row in read_manifest(folder):
        if row.start is not None:
            out.setdefault(row.source, []).append((row.gesture, row.start, row.stop))
    return out


def _streams_and_raw(
    cfg: Config, folder: Path, sources: list, subjects: list, labels: list
) -> tuple[list | None, list, dict[str, str]]:
    """The raw segment of every repetition (from its source ``file[start:stop]``), the
    whole recordings, and the files that could not be read again (file -> reason; their
    repetitions are to be left out); (None, [], {}) where the sources do not name
    recordings."""
    parsed = [_SOURCE.match(str(s)) for s in sources]
    if (
        not parsed
        or not all(parsed)
        or cfg.dataset.source not in ("simulated", "recordings", "msrc12")
    ):
        return None, [], {}
    found = [m for m in parsed if m is not None]  # every source, by the check above
    files = list(dict.fromkeys(m["file"] for m in found))
    loaded: dict[str, tuple] = {}
    streams, failed = [], {}
    truth = _manifest_truth(folder) if cfg.dataset.source != "msrc12" else {}
    for f in files:
        try:
            if cfg.dataset.source in ("simulated", "recordings"):
                times, angles = recording_angles(folder / f)
                index = np.arange(len(times))
                subject = next(s for s, m in zip(subjects, found, strict=True) if m["file"] == f)
                stream = Stream(subject, f, times, angles, truth=truth.get(f, []))
            else:
                rec = load_msrc12(folder / f, limbs=cfg.dataset.limbs, outside_tags="drop")
                times, angles, index = rec.times, rec.angles, np.asarray(rec.frames)
                label = next(lab for lab, m in zip(labels, found, strict=True) if m["file"] == f)
                stream = Stream(
                    rec.subject, f, times, angles, tags=[(label, int(t)) for t in rec.tag_frames]
                )
        except Exception as err:  # noqa: BLE001 - changed since it was read: left out
            failed[f] = (
                "could not be read again for the raw segments and the stream "
                f"({describe_error(err).replace(f'{folder / f}: ', '')})"
            )
            continue
        loaded[f] = (times, angles, index)
        streams.append(stream)
    raw = []
    for m in found:
        if m["file"] in failed:
            continue
        times, angles, index = loaded[m["file"]]
        a = int(np.searchsorted(index, int(m["start"])))
        b = int(np.searchsorted(index, int(m["stop"])))
        if b - a < 2:
            return None, streams, failed
        raw.append(angles[a:b])
    return raw, streams, failed


def load_labelled(cfg: Config, workdir: Path) -> LabelledData:
    """The config's dataset as labelled repetitions, exactly as
    `gesture_prims._pipeline.load_repetitions` segments and resamples them, plus the raw
    segments (read back from the recordings their sources name) and the whole
    recordings. The simulated dataset is written to `workdir/data` first.

    Recordings and files that cannot be used are named in `skipped` and left out (also
    one that changes between the two reads); `InputError` when none is usable. A
    recording cut short is used, with a note in `notes`."""
    _check_cfg(cfg)
    d = cfg.dataset
    if d.source == "simulated":
        folder = workdir / "data"
        description = (
            f"simulated: {d.subjects} subjects x {d.reps} repetitions, seed {d.seed},"
            f" {d.rate:g} Hz, through FASTRAK recordings"
        )
    else:
        folder = resolve_path(cfg, d.path)
        description = f"{d.source}: {folder}"
    # the recognition models have their own regularisation: 2 repetitions per class do
    reps = load_repetitions(cfg, workdir, density_rule=False)
    x = np.concatenate(reps.x)
    labels = np.concatenate([[n] * len(v) for n, v in zip(reps.names, reps.x, strict=True)])
    subjects = [str(s) for group in reps.subjects for s in group]
    sources = [str(s) for group in reps.sources for s in group]
    raw, streams, failed = _streams_and_raw(cfg, folder, sources, subjects, labels.tolist())
    skipped = list(reps.skipped)
    usage = reps.usage() if reps.members and reps.members[0] < reps.members[1] else ""
    if failed:
        keep = np.array([_source_file(s) not in failed for s in sources])
        if not keep.any():
            raise InputError(
                f"{folder}: no recording could be read again ("
                + "; ".join(f"{f}: {why}" for f, why in failed.items())
                + ")"
            )
        x, labels = x[keep], labels[keep]
        subjects = [s for s, k in zip(subjects, keep, strict=True) if k]
        sources = [s for s, k in zip(sources, keep, strict=True) if k]
        skipped += [(str(folder / f), why) for f, why in failed.items()]
        if reps.members:
            used, total, what = reps.members
            usage = f"{used - len(failed)} of {total} {what} used"
    classes = [c for c in reps.names if c in set(labels.tolist())]
    left_out = {str(folder / f) for f in failed}
    notes = [(path, note) for path, note in reps.notes if path not in left_out]
    return LabelledData(
        description,
        x,
        labels.astype(str),
        np.asarray(subjects),
        raw,
        sources,
        classes,
        streams,
        skipped,
        usage,
        notes,
    )


def _sequences(data: LabelledData) -> np.ndarray:
    """`(M,)` the sequence of each repetition: its source's file and its label (a file's
    repetitions of one gesture), or the repetition alone where the source names no
    file."""
    out = []
    for i, (src, lab) in enumerate(zip(data.sources, data.labels, strict=True)):
        m = _SOURCE.match(str(src))
        out.append(f"{m['file']}|{lab}" if m else f"#{i}|{lab}")
    return np.asarray(out)
