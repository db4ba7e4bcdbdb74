"""The recognition experiment: leave-one-subject-out accuracy against the number of primitives.

    load_recognition_config(path)        the config and its [recognition] table (`_rconfig`)
    load_labelled(cfg, workdir)          a config's dataset as labelled repetitions, with the
                                         raw segments (for DTW) and whole streams (`_data`)
    evaluate(data, rcfg)                 every variant and baseline, every fold -> results
                                         (`_evaluate`; the folds and variants: `_protocol`;
                                         one fold: `_fold`)
    run_recognition(cfg, rcfg, out)      the above, written to OUT (json, md, png: `_report`)

Protocol (`RecognitionConfig.protocol`). ``"loso"`` (the default): each subject in
turn is the test subject. ``"person_folds"``: `n_person_folds` folds of people, the
assignment fixed by the person ids alone (`person_folds`): the ids sorted (by their
number, ``p2`` before ``p10``), fold f (1-based, named ``f1``, ``f2``, ...) holds the
ids at positions f - 1, f - 1 + n, f - 1 + 2n, ... (every n-th from the f-th). For the
30 MSRC-12 people and n = 5 (the protocol of Lehrmann, Gehler & Nowozin, CVPR 2014:
24 people train, 6 test):

    f1: p01 p06 p11 p16 p21 p26        f4: p04 p09 p14 p19 p24 p29
    f2: p02 p07 p12 p17 p22 p27        f5: p05 p10 p15 p20 p25 p30
    f3: p03 p08 p13 p18 p23 p28

(recognition.json lists each fold's people). Either way the models are fitted on the
other subjects' repetitions (their subjects calibrate the reject thresholds,
leave-one-subject-out inside the training set); nothing is tuned on the test people.
One placement with K = k_max per fold and variant gives every k through
`PrimitiveModel.at_k` (the k-subsets of `Primitives.times_per_k`). Accuracy is pooled
over the folds: correct answers of the nearest class over all test repetitions.
Rejection ("none of these") is reported separately: the fraction of true gestures of
known classes rejected, and (open set) the fraction of a class left out of training
that is rejected. With fewer than two subjects (a saved dataset without subjects),
`folds` folds by repetition index replace the subjects (``"loso"`` only).

Per sequence. A sequence is one recording file's repetitions of one gesture (an
MSRC-12 file: its repetitions' sources are ``file[start:stop]``; where the sources
name no file, each repetition is its own sequence). Its answer is the majority vote of
its repetitions' answers (nearest class, no rejection); a tie between classes with as
many votes is broken by the smallest distance summed over all the sequence's
repetitions (`Recognition.scores`, the DTW distance to the nearest training repetition
for DTW), then by the class order (`_sequence_vote`). A repetition's answer comes from
the fold that holds it; with folds by subject every sequence lies in one fold.
Accuracy per sequence is pooled over the folds like that per repetition, and both
have a confusion matrix (truth in rows).

Angles. The models and the DTW baseline wrap the periodic angles of every limb: the
periods are `ARM_PERIODS` (elevation, azimuth, twist, flexion) repeated per limb, for
legs as for arms (`angle_periods`).

Resume. `run_recognition` keeps each fold's outputs in ``OUT/.checkpoints/recognition/``
(a `Checkpoints` store) the moment the fold is finished, before its progress line, keyed
by everything the fold reads: its training and test repetitions (labels, subjects, raw
segments where DTW is on, the held-out subject's whole recordings where the streaming
check is on), the ``[recognition]`` settings, the resampling and the package version. A
run killed, failed or repeated, run again into the same OUT, takes every fold whose key
it finds from the store ("fold s3: up to date") and computes only the others: those not
reached, and those whose data or settings changed (a recording fixed, broken or deleted
changes every fold's training set, so those are computed again; nothing stale is
served). The DTW distances over all repetitions are a unit of their own, keyed by the
raw segments and the band, and are read or computed only when some fold is to be
computed. recognition.json (written last, atomically) has the same numbers either way;
the seconds of a fold from the store are those it took when it was computed.
"""

import time
from pathlib import Path

from .._config import Config
from .._files import Checkpoints, remove_stale_temporaries, write_bytes_atomic, write_json_atomic
from .._pipeline import provenance
from .._progress import Progress
from .._validate import check_path
from ._data import load_labelled
from ._evaluate import evaluate
from ._rconfig import RecognitionConfig, _check_cfg, _check_rcfg, recognition_toml
from ._report import accuracy_figure, report_markdown


def run_recognition(
    cfg: Config,
    rcfg: RecognitionConfig,
    out: Path,
    title: str | None = None,
    command: str = "",
    log=print,
    progress: Progress | None = None,
) -> dict:
    """Load, evaluate, write `out/recognition.json`, `recognition.md`, `recognition.png` and
    the resolved `config.toml`; returns the results. Each fold (and the DTW matrix) is
    kept in `out/.checkpoints/recognition/` as soon as it is computed, so a run killed
    or failed midway, run again, computes only the folds it lacks or whose data or
    settings changed (see `evaluate`; `progress` counts the folds finished)."""
    _check_cfg(cfg)
    _check_rcfg(rcfg)
    out = Path(check_path("out", out))
    out.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(
        out, ("config.toml", "recognition.json", "recognition.md", "recognition.png")
    )
    store = out / ".checkpoints" / "recognition"
    if store.is_dir():  # a checkpoint's temporary left by a killed run (one writer here)
        for tmp in store.glob(".*.tmp"):
            if tmp.is_file() and not tmp.is_symlink():
                tmp.unlink(missing_ok=True)
    wall = {}
    t0 = time.perf_counter()
    data = load_labelled(cfg, out)
    wall["data"] = time.perf_counter() - t0
    log(
        f"{data.description}: {len(data.labels)} repetitions, {len(data.classes)} classes"
        + (f"; {data.usage}" if data.usage else "")
    )
    t1 = time.perf_counter()
    res = evaluate(
        data,
        rcfg,
        spacing=cfg.resampling.spacing,
        boundary=cfg.resampling.boundary,
        log=log,
        checkpoints=Checkpoints(store),
        progress=progress,
    )
    wall["evaluation"] = time.perf_counter() - t1
    title = title or cfg.dataset.source
    res["dataset"] = data.description
    res["skipped"] = [{"input": path, "reason": why} for path, why in data.skipped]
    res["notes"] = [{"input": path, "note": note} for path, note in data.notes]
    res["usage"] = data.usage
    res["config"] = cfg.source_file
    res["command"] = command
    figure_note = ""
    if rcfg.figure:
        t2 = time.perf_counter()
        try:
            accuracy_figure(res, out / "recognition.png", title)
        except ImportError:
            figure_note = "matplotlib is not installed: pip install 'gesture-prims[plots]'"
        wall["figure"] = time.perf_counter() - t2
    wall["total"] = time.perf_counter() - t0
    res["wall_seconds"] = wall
    if figure_note:
        res["figure_note"] = figure_note
    res["provenance"] = provenance()
    # written once everything is computed, the json last: a run that fails or is killed
    # leaves the previous run's outputs (only recognition.png may already be new)
    write_bytes_atomic(out / "recognition.md", report_markdown(res, title, command).encode())
    write_bytes_atomic(out / "config.toml", recognition_toml(cfg, rcfg).encode())
    write_json_atomic(out / "recognition.json", res)
    return res
