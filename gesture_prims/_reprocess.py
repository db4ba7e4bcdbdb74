"""`gesture-prims reprocess`: every recording set or dataset under a folder, through the
chain of one config, batched.

Inputs found under INPUT_DIR (searched recursively, the first match wins per folder):

- a folder with ``dataset.npz``: a saved dataset (`gesture_prims.io.save_dataset`);
- a folder with ``manifest.csv``: a set of FASTRAK recordings (as `simulate` writes
  them, or your own with a manifest naming each recording's gesture);
- a folder with ``raw.bin`` and ``meta.json`` outside such a set: one recording of one
  gesture, repeated; the gesture is named after the folder;
- a folder holding MSRC-12 ``.csv`` / ``.tagstream`` files (e.g. the published
  ``MicrosoftGestureDataset-RC/data``): one input, one gesture per MSRC-12 gesture id
  over all subjects (or per gesture and subject with ``dataset.per_subject``); its
  files that cannot be used are named, skipped, and make the exit status 1.

Each input's output goes to ``OUT/<input path, '/' -> '__'>/`` (results.json,
report.md, key.txt). The key is a SHA-256 of the input's bytes and the resolved
config: an output whose key.txt matches is skipped and nothing is rewritten. Every
input is loaded first (a bad one is named on stderr and skipped), then all gestures of
all inputs go through each variant in one batched call. Files are written atomically.
"""

import dataclasses
import hashlib
import json
import sys
import time
from pathlib import Path

from ._config import Config, config_to_toml
from ._errors import InputError
from ._files import write_bytes_atomic, write_json_atomic
from ._pipeline import (
    Repetitions,
    analyse,
    drop_unusable,
    reps_from_dataset,
    reps_from_msrc12,
    reps_from_recordings,
    results_dict,
)


def find_inputs(root: Path) -> list[tuple[str, Path]]:
    """(kind, path) of every input under `root`, sorted by path."""
    found: list[tuple[str, Path]] = []
    claimed: list[Path] = []
    for path in sorted([root, *root.rglob("*")]):
        if any(c in path.parents or c == path for c in claimed):
            continue
        if path.is_dir():
            if (path / "dataset.npz").is_file():
                kind = "dataset"
            elif (path / "manifest.csv").is_file():
                kind = "recordings"
            elif (path / "raw.bin").is_file() and (path / "meta.json").is_file():
                kind = "recording"
            elif _holds_msrc12(path):
                kind = "msrc12"
            else:
                continue
            found.append((kind, path))
            claimed.append(path)
    return found


def _holds_msrc12(folder: Path) -> bool:
    from .io import is_msrc12_name

    return any(p.suffix.lower() in (".csv", ".tagstream") and is_msrc12_name(p)
               for p in folder.iterdir())


def input_key(kind: str, path: Path, cfg: Config) -> str:
    """SHA-256 of every file of the input (names and bytes) and the resolved config."""
    h = hashlib.sha256(config_to_toml(dataclasses.replace(cfg, source_file="")).encode())
    h.update(kind.encode())
    files = sorted(p for p in (path.iterdir() if kind == "msrc12" else path.rglob("*"))
                   if p.is_file())
    for f in files:
        h.update(str(f.relative_to(path.parent)).encode())
        with open(f, "rb") as fh:
            for block in iter(lambda fh=fh: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def _load(kind: str, path: Path, cfg: Config) -> Repetitions:
    return drop_unusable(_load_kind(kind, path, cfg))


def _load_kind(kind: str, path: Path, cfg: Config) -> Repetitions:
    if kind == "dataset":
        return reps_from_dataset(path)
    if kind == "recordings":
        return reps_from_recordings(path, cfg)
    if kind == "recording":
        return _single_recording(path, cfg)
    return reps_from_msrc12(path, cfg)


def _single_recording(path: Path, cfg: Config) -> Repetitions:
    """One recording of one gesture, named after its folder."""
    from ._pipeline import _recording_angles, reps_from_dataset_object
    from .io import Recording, build_dataset

    times, angles = _recording_angles(path)
    r = cfg.resampling
    ds = build_dataset([Recording(path.name, "", path.name, times, angles)], n=r.n,
                       spacing=r.spacing, **cfg.segmentation)
    return reps_from_dataset_object(ds)


def _progress(i: int, n: int, label: str) -> None:
    width = 24
    done = int(width * i / max(n, 1))
    sys.stderr.write(f"\r[{'#' * done}{'.' * (width - done)}] {i}/{n} {label[:50]:<50}")
    sys.stderr.flush()


def reprocess(root: Path, out: Path, cfg: Config) -> dict:
    """Reprocess every input under `root` into `out`; returns the inputs done, skipped
    (up to date) and failed (with the messages), and the files inside inputs that could
    not be used (`bad_files`, e.g. an MSRC-12 recording without a skeleton), with the
    reasons; those are named again when their input is up to date."""
    root, out = Path(root), Path(out)
    if not root.is_dir():
        raise InputError(f"INPUT_DIR: {root} is not a folder")
    inputs = find_inputs(root)
    if not inputs:
        raise InputError(f"INPUT_DIR: {root} holds no recordings, recording sets, datasets "
                         "or MSRC-12 files")
    todo, skipped, failed, bad_files = [], [], [], []
    load_s: dict[str, float] = {}
    for i, (kind, path) in enumerate(inputs):
        _progress(i, len(inputs), f"loading {path.name}")
        rel = path.relative_to(root)
        name = root.name if rel == Path(".") else str(rel).replace("/", "__")
        dest = out / name
        try:
            key = input_key(kind, path, cfg)
            if (dest / "key.txt").is_file() and (dest / "key.txt").read_text().strip() == key \
                    and (dest / "results.json").is_file():
                skipped.append(name)
                # the input's own bad files, named again: the status stays 1 on a resume
                for item in json.loads((dest / "results.json").read_text()).get("skipped", []):
                    bad_files.append((item["input"], item["reason"]))
                    sys.stderr.write(f"\rskipped {item['input']}: {item['reason']}\n")
                continue
            loading = time.perf_counter()
            reps = _load(kind, path, cfg)
            load_s[name] = time.perf_counter() - loading
        except (InputError, OSError, ValueError) as err:
            failed.append((str(path), str(err)))
            sys.stderr.write(f"\rskipped {path}: {err}\n")
            continue
        for file, why in reps.skipped:  # the input's own files that could not be used
            bad_files.append((file, why))
            sys.stderr.write(f"\rskipped {file}: {why}\n")
        todo.append((name, dest, key, reps))
    _progress(len(inputs), len(inputs), "analysing")
    # all gestures of all inputs with the same limb set (the same D) in one batch per variant
    groups: dict[tuple[str, ...], list] = {}
    for item in todo:
        groups.setdefault(tuple(item[3].limbs), []).append(item)
    for limbs, group in groups.items():
        merged = Repetitions(
            [f"{n}::{g}" for n, _, _, r in group for g in r.names],
            [x for *_, r in group for x in r.x],
            [s for *_, r in group for s in r.subjects],
            [s for *_, r in group for s in r.sources], limbs)
        start = time.perf_counter()
        analysis = analyse(merged, cfg)
        seconds = time.perf_counter() - start
        offset = 0
        for name, dest, key, reps in group:
            g = len(reps.names)
            part = _slice_analysis(analysis, offset, offset + g, reps.names)
            offset += g
            wall = {"load": load_s[name], "analysis_batch": seconds}
            results = results_dict(part, reps, cfg, wall)
            results["input"] = name
            write_json_atomic(dest / "results.json", results)
            from ._run import report_text

            write_bytes_atomic(dest / "report.md",
                               report_text(part, cfg, [], wall, "reprocess draws no figures",
                                           reps.skipped).encode())
            write_bytes_atomic(dest / "key.txt", (key + "\n").encode())
    sys.stderr.write("\n")
    return {"done": [t[0] for t in todo], "skipped": skipped, "failed": failed,
            "bad_files": bad_files}


def _slice_analysis(a, lo: int, hi: int, names: list[str]):
    from ._pipeline import Analysis

    variants = {k: {f: (v[f][lo:hi] if f in ("error_curve", "rms", "times_per_k", "n_used",
                                             "kept_start") else v[f]) for f in v}
                for k, v in a.variants.items()}
    return Analysis(names, a.counts[lo:hi], a.mean[lo:hi], a.var[lo:hi],
                    {k: b[lo:hi] for k, b in a.beta.items()}, variants, a.seconds, a.limbs)
