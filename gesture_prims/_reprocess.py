"""`gesture-prims reprocess`: every recording set or dataset under a folder, through the
chain of one config, batched.

Inputs found under INPUT_DIR (searched recursively, the first match wins per folder):

- a folder with ``dataset.npz``: a saved dataset (`gesture_prims.io.save_dataset`);
- a folder with ``manifest.csv``: a set of FASTRAK recordings (as `simulate` writes
  them, or your own with a manifest naming each recording's gesture);
- a folder with ``raw.bin`` and ``meta.json`` outside such a set: one recording of one
  gesture, repeated; the gesture is named after the folder;
- a folder with a ``manifest.csv`` whose ``file`` column names CSV angle files: one's
  own recordings or repetitions (`gesture_prims.csv_dataset`);
- a folder with a ``manifest.csv`` naming ``.bvh`` files, or holding ``.bvh`` files:
  BVH motion capture (`gesture_prims.bvh_dataset`);
- a folder holding MSRC-12 ``.csv`` / ``.tagstream`` files (e.g. the published
  ``MicrosoftGestureDataset-RC/data``): one input, one gesture per MSRC-12 gesture id
  over all subjects (or per gesture and subject with ``dataset.per_subject``).

The files of a CSV, BVH or MSRC-12 folder that cannot be used are named, skipped, and
make the exit status 1; the others are used.

Each input's output goes to ``OUT/<input path, '/' -> '__'>/`` (results.json,
report.md; both name the config file, the data source and the input with its SHA-256,
`gesture_prims._files.describe_input`). The key is a SHA-256 of the input's bytes
and the resolved config, kept in results.json (``input_key``): an output whose key
matches is up to date, and nothing is rewritten. Every input is loaded first, then all
gestures of all inputs go through each variant in one batched call.

Failures are isolated at the smallest unit: a recording of a set, a file of an MSRC-12
or BVH folder, a gesture with too few repetitions is named on stderr with the reason
and left out, and its input is processed without it (the line says how many of its
recordings or files were used); an input that cannot be used at all is named and
skipped. The exit status is then 1. Files are written atomically, report.md first and
results.json last: a run killed at any point leaves every output either as it was or
whole and new, and the next run redoes exactly the inputs without a matching
results.json: those that failed, were not reached, or changed. A recording that failed
inside a set that was processed is named again on a resume; if its bytes change (it is
fixed, replaced or deleted) the set's key changes and the set is redone.
"""

import dataclasses
import hashlib
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ._config import Config, config_to_toml
from ._datasets import build_dataset
from ._errors import InputError
from ._files import remove_stale_temporaries, write_bytes_atomic, write_json_atomic
from ._pipeline import (
    Analysis,
    Repetitions,
    analyse,
    describe_error,
    describe_input,
    drop_unusable,
    reps_from_bvh,
    reps_from_csv,
    reps_from_dataset,
    reps_from_dataset_object,
    reps_from_msrc12,
    reps_from_recordings,
    results_dict,
)
from ._progress import Progress
from ._recordings import recording_angles
from ._run import report_text
from ._stages import (
    DataParams,
    OutputParams,
    PlacementParams,
    StageParams,
    StatsParams,
    stage_params,
)
from .io import Recording, own_data_kind


def find_inputs(root: Path, exclude: Path | None = None) -> list[tuple[str, Path]]:
    """(kind, path) of every input under `root`, sorted by path (nothing inside
    `exclude`, the output folder when it lies inside `root`)."""
    found: list[tuple[str, Path]] = []
    claimed: list[Path] = [] if exclude is None else [exclude]
    for path in sorted([root, *root.rglob("*")]):
        if any(c in path.parents or c == path for c in claimed):
            continue
        if path.is_dir():
            own = own_data_kind(path)
            if (path / "dataset.npz").is_file():
                kind = "dataset"
            elif (path / "manifest.csv").is_file() and own is None:
                kind = "recordings"
            elif (path / "raw.bin").is_file() and (path / "meta.json").is_file():
                kind = "recording"
            elif own is not None:
                kind = own
            else:
                continue
            found.append((kind, path))
            claimed.append(path)
    return found


def input_key(origin: dict, config: str) -> str:
    """SHA-256 of the resolved config (`config`: its TOML without the file's name, as
    `reprocess` makes it), the input's kind and name and its files' hash (`origin`, from
    `describe_input`: every file's name and bytes; a file that cannot be read counts by
    its name and the error, so fixing it changes the key)."""
    h = hashlib.sha256(config.encode())
    h.update(f"\0{origin['source']}\0{Path(origin['path']).name}\0{origin['sha256']}".encode())
    return h.hexdigest()


def _finished(dest: Path, key: str) -> dict | None:
    """The results.json in `dest` if it is whole and made from `key`, else None (missing,
    unreadable, from other bytes or another config: the input is redone)."""
    try:
        results = json.loads((dest / "results.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(results, dict) or results.get("input_key") != key:
        return None
    return results


def _load(
    kind: str, path: Path, data: DataParams, stats: StatsParams, origin: dict | None = None
) -> Repetitions:
    """The data stage for one input of `kind`: its repetitions (`origin` named), without
    the gestures of too few for `stats` (`drop_unusable`)."""
    reps = dataclasses.replace(_load_kind(kind, path, data), origin=origin)
    return drop_unusable(reps, stats)


def _load_kind(kind: str, path: Path, data: DataParams) -> Repetitions:
    if kind == "dataset":
        return reps_from_dataset(path)
    if kind == "recordings":
        return reps_from_recordings(path, data)
    if kind == "recording":
        return _single_recording(path, data)
    if kind == "csv":
        return reps_from_csv(path, data)
    if kind == "bvh":
        return reps_from_bvh(path, data)
    return reps_from_msrc12(path, data)


def _single_recording(path: Path, data: DataParams) -> Repetitions:
    """One recording of one gesture, named after its folder."""
    times, angles = recording_angles(path, min_frames=10)
    ds = build_dataset(
        [Recording(path.name, "", path.name, times, angles)],
        n=data.n,
        spacing=data.spacing,
        params=data.segmentation,
    )
    return reps_from_dataset_object(ds)


def _progress(i: int, n: int, label: str) -> None:
    width = 24
    done = int(width * i / max(n, 1))
    sys.stderr.write(f"\r[{'#' * done}{'.' * (width - done)}] {i}/{n} {label[:50]:<50}")
    sys.stderr.flush()


def _say(line: str) -> None:
    sys.stderr.write(f"\r{line}\n")
    sys.stderr.flush()


def _name_bad(name: str, skipped, members, notes=()) -> list[tuple[str, str]]:
    """Name an input's unusable members on stderr (one line each), how many it used, and
    the members used with something missing (a recording cut short)."""
    for file, why in skipped:
        _say(f"skipped {file}: {why}")
    for file, note in notes:
        _say(f"note {file}: {note}")
    if members and members[0] < members[1]:
        _say(f"{name}: {members[0]} of {members[1]} {members[2]} used")
    return list(skipped)


@dataclass
class _Tally:
    """What `reprocess` has met so far: the inputs to analyse (`todo`: `(name, dest, key,
    reps)`), their load seconds, the output names taken, the inputs up to date
    (`skipped`), failed (`(path, reason)`) and the units inside inputs left out
    (`bad_files`: `(path, reason)`)."""

    todo: list[tuple[str, Path, str, Repetitions]] = field(default_factory=list)
    load_s: dict[str, float] = field(default_factory=dict)
    names: set[str] = field(default_factory=set)
    skipped: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)
    bad_files: list[tuple[str, str]] = field(default_factory=list)


def _inputs_under(root: Path, out: Path) -> tuple[list[tuple[str, Path]], Path | None]:
    """Every input under `root` (`find_inputs`) and the folder left out of the search
    (`out`, where it lies inside `root`; else None); an `InputError` when `root` is not a
    folder or holds no input."""
    if not root.is_dir():
        raise InputError(f"INPUT_DIR: {root} is not a folder")
    inside = out.resolve() if root.resolve() in out.resolve().parents else None
    exclude = None if inside is None else root / inside.relative_to(root.resolve())
    inputs = find_inputs(root, exclude)
    if not inputs:
        raise InputError(
            f"INPUT_DIR: {root} holds no recordings, recording sets, datasets, "
            "MSRC-12 files, BVH files, or CSV files with a manifest.csv (columns "
            "file, gesture, subject, repetition: see `gesture-prims dataset "
            "build --help`)"
        )
    return inputs, exclude


def _output_name(root: Path, path: Path) -> str:
    """The output folder's name of the input `path` under `root`: its path from `root`,
    '/' -> '__' (`root`'s own name for `root` itself)."""
    rel = path.relative_to(root)
    return root.name if rel == Path(".") else str(rel).replace("/", "__")


def _refused(path: Path, name: str, dest: Path, tally: _Tally) -> bool:
    """Whether the input `path`'s output folder `dest` cannot be used (another input's,
    or a symbolic link that writes would go through): then a failure, named on stderr."""
    if name in tally.names:
        tally.failed.append((str(path), f"its output folder {dest} is another input's"))
        _say(f"skipped {path}: its output folder {dest} is another input's")
        return True
    tally.names.add(name)
    if dest.is_symlink():  # written through, it would put outputs outside --out
        tally.failed.append((str(path), f"its output folder {dest} is a symbolic link"))
        _say(
            f"skipped {path}: its output folder {dest} is a symbolic link; refusing "
            "to write through it"
        )
        return True
    return False


def _up_to_date(name: str, dest: Path, done: dict, tally: _Tally) -> None:
    """An input whose finished results.json `done` in `dest` matches its key: a
    temporary a killed writer may have left is removed, and the input's own bad units
    are named again (the status stays 1 on a resume)."""
    remove_stale_temporaries(dest, ("results.json", "report.md", "key.txt"))
    members = done.get("members")
    tally.bad_files += _name_bad(
        name,
        [(s["input"], s["reason"]) for s in done.get("skipped", [])],
        members and (members["used"], members["total"], members["what"]),
        [(n["input"], n["note"]) for n in done.get("notes", [])],
    )


def _take_input(
    kind: str,
    path: Path,
    dest: Path,
    exclude: Path | None,
    config: str,
    params: StageParams,
    tally: _Tally,
    progress: Progress,
) -> None:
    """One input of `kind` at `path`, its outputs to go to `dest`: refused, up to date
    (its key, of `config` and its bytes, matches `dest`'s results.json), failed (named
    on stderr), or loaded (the data stage, `params.data` and `params.stats`) for the
    batched analysis."""
    name = dest.name
    if _refused(path, name, dest, tally):
        return
    try:
        origin = describe_input(kind, path, exclude)
        key = input_key(origin, config)
        done = _finished(dest, key)
        if done is not None:
            tally.skipped.append(name)
            progress.done += 1
            _up_to_date(name, dest, done, tally)
            return
        loading = time.perf_counter()
        reps = _load(kind, path, params.data, params.stats, origin)
        tally.load_s[name] = time.perf_counter() - loading
    except Exception as err:  # noqa: BLE001 - one input never stops the others
        why = describe_error(err)
        tally.failed.append((str(path), why))
        _say(f"skipped {path}: {why}")
        return
    tally.bad_files += _name_bad(name, reps.skipped, reps.members, reps.notes)
    tally.todo.append((name, dest, key, reps))


def _analyse_and_write(tally: _Tally, params: StageParams, progress: Progress) -> list[str]:
    """Every input of `tally.todo` analysed, all gestures of the same shape (limb set:
    D; samples: N) in one batch per variant, and its outputs written; returns the names
    of the inputs written (the others are failures in `tally.failed`)."""
    groups: dict[tuple, list] = {}
    for item in tally.todo:
        reps = item[3]
        groups.setdefault((tuple(reps.limbs), reps.x[0].shape[-2]), []).append(item)
    written = []
    for (limbs, _), group in groups.items():
        for item, part, seconds in _analyse_group(
            limbs, group, params.stats, params.placement, tally.failed
        ):
            name, dest, key, reps = item
            wall = {"load": tally.load_s[name], "analysis_batch": seconds}
            try:
                _write_outputs(dest, key, name, part, reps, params.output, wall)
            except OSError as err:
                why = f"cannot write the outputs ({describe_error(err)})"
                tally.failed.append((str(dest), why))
                _say(f"failed {dest}: {why}")
                continue
            written.append(name)
            progress.done += 1
    return written


def reprocess(root: Path, out: Path, cfg: Config, progress: Progress | None = None) -> dict:
    """Reprocess every input under `root` into `out`; returns the inputs done, skipped
    (up to date) and failed (with the messages), and the units inside inputs that could
    not be used (`bad_files`: a recording of a set, an MSRC-12 recording without a
    skeleton, a gesture of too few repetitions), with the reasons; those are named again
    when their input is up to date. Nothing is written outside `out`. `progress`, if
    given, counts the inputs whose outputs are finished (up to date or written) of all
    found, as it goes (for the line of an interrupted command).

    The command's entry: `cfg` is resolved here once into each stage's parameters
    (`stage_params`) and the inputs' keys' config part."""
    root, out = Path(root), Path(out)
    inputs, exclude = _inputs_under(root, out)
    params = stage_params(cfg)
    # every input's key holds the resolved config, without its file's name: the same
    # settings in another file give the same outputs
    config = config_to_toml(dataclasses.replace(cfg, source_file=""))
    tally = _Tally()
    progress = progress or Progress("inputs")
    progress.total = len(inputs)
    for i, (kind, path) in enumerate(inputs):
        _progress(i, len(inputs), f"loading {path.name}")
        dest = out / _output_name(root, path)
        _take_input(kind, path, dest, exclude, config, params, tally, progress)
    _progress(len(inputs), len(inputs), "analysing")
    written = _analyse_and_write(tally, params, progress)
    sys.stderr.write("\n")
    return {
        "done": written,
        "skipped": tally.skipped,
        "failed": tally.failed,
        "bad_files": tally.bad_files,
    }


def _analyse_group(
    limbs: tuple[str, ...],
    group: list,
    stats: StatsParams,
    placement: PlacementParams,
    failed: list[tuple[str, str]],
) -> list[tuple[tuple, Analysis, float]]:
    """`(item, analysis, seconds)` for every input of `group` (one limb set; `item`:
    `(name, dest, key, reps)`): all in one batch (`analyse` with `stats` and
    `placement`); if the batch is refused (`InputError`), each input alone, so one
    input's problem is that input's failure only (in `failed`)."""
    merged = Repetitions(
        [f"{n}::{g}" for n, _, _, r in group for g in r.names],
        [x for *_, r in group for x in r.x],
        [s for *_, r in group for s in r.subjects],
        [s for *_, r in group for s in r.sources],
        limbs,
    )
    start = time.perf_counter()
    try:
        analysis = analyse(merged, stats, placement)
    except InputError as err:
        if len(group) > 1:
            return [
                r for item in group for r in _analyse_group(limbs, [item], stats, placement, failed)
            ]
        failed.append((group[0][0], str(err)))
        _say(f"skipped {group[0][0]}: {err}")
        return []
    seconds = time.perf_counter() - start
    out, offset = [], 0
    for item in group:
        g = len(item[3].names)
        out.append((item, analysis.gestures(offset, offset + g, item[3].names), seconds))
        offset += g
    return out


def _write_outputs(
    dest: Path,
    key: str,
    name: str,
    part: Analysis,
    reps: Repetitions,
    output: OutputParams,
    wall: dict,
) -> None:
    """The output stage of one input: report.md, then results.json (with the key):
    results.json is the commit point, so a kill between the two leaves an output that
    the next run redoes."""
    dest.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(dest, ("results.json", "report.md", "key.txt"))
    (dest / "key.txt").unlink(missing_ok=True)  # the key's old place; results.json has it
    results = results_dict(part, reps, output, wall)
    results["input"] = name
    results["input_key"] = key
    write_bytes_atomic(
        dest / "report.md",
        report_text(
            part,
            output,
            [],
            wall,
            "reprocess draws no figures",
            reps.skipped,
            reps.usage(),
            reps.notes,
            reps.origin,
        ).encode(),
    )
    write_json_atomic(dest / "results.json", results)
