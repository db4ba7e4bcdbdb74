"""The recognition experiment: leave-one-subject-out accuracy against the number of primitives.

    load_labelled(cfg, workdir)          a config's dataset as labelled repetitions, with the
                                         raw segments (for DTW) and whole streams
    evaluate(data, rcfg)                 every variant and baseline, every fold -> results
    run_recognition(cfg, rcfg, out)      the above, written to OUT (json, md, png)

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
legs as for arms (`limb_periods`).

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

import csv
import dataclasses
import json
import math
import re
import time
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._config import (
    Config,
    ConfigError,
    DatasetConfig,
    _coerce,
    check_config,
    config_to_toml,
    merge_config,
    merge_overrides,
    override_origin,
    parse_overrides,
    read_config_file,
    resolve_path,
)
from .._errors import InputError
from .._files import (
    Checkpoints,
    content_key,
    remove_stale_temporaries,
    write_bytes_atomic,
    write_json_atomic,
)
from .._progress import Progress
from .._validate import check_int, check_path
from ._dtw import dtw_distances, nearest_neighbour_scores
from ._learn import STARTS, Learned
from ._model import (
    DENSITIES,
    METHODS,
    METRICS,
    fit,
    fit_trajectory,
    limb_periods,
    recognition_from_scores,
)
from ._selection import select_neighbours
from ._stream import StreamRecogniser, _recording_stream, recognise_stream

SCHEMA = "gesture-prims recognition v1"


@dataclass(frozen=True)
class RecognitionConfig:
    """The ``[recognition]`` table of a config (every key optional).

    - `k_max`: primitives per class, k = 1..k_max evaluated.
    - `methods`, `densities`: the placement variants (every combination).
    - `uniform`: also evaluate k evenly spaced times (a placement control).
    - `tolerance`, `n_offsets`, `shrinkage`, `min_std`, `reject_quantile`, `reject_scale`,
      `n_starts`: as for `fit`.
    - `trajectory`: the full-trajectory Mahalanobis baseline (without a time tolerance, and
      with `tolerance`).
    - `dtw`, `dtw_band`: the 1-NN DTW baseline on the raw segments; band NaN = none.
    - `dtw_step`: DTW on every `dtw_step`-th frame of the raw segments (1: every frame;
      2 halves Kinect's 30 Hz and costs a quarter).
    - `learn_start`: the placement ``"learned"`` starts from (`Learned.start`).
    - `learn_max_steps`: its BFGS iterations per k after the coordinate search
      (`Learned.max_steps`; 0: the coordinate search only, which on 16 angles avoids a
      BFGS compile of many minutes).
    - `neighbours`: how each placement's models score (`fit`'s `neighbours`): 0 the
      Gaussian class model, n >= 1 the n nearest training repetitions; every entry is a
      variant (``uniform 1-NN``).
    - `metric`: the metric of the nearest-repetition distance (`fit`'s `metric`):
      ``"pooled"`` (the within-class covariance pooled over the classes) or ``"class"``.
    - `select_neighbours`, `select_shrinkage`, `select_folds`: where `select_neighbours`
      is not empty, each placement is also scored by the nearest repetitions with the
      count (one of `select_neighbours`) and the metric's shrinkage (one of
      `select_shrinkage`) chosen in each fold by `select_neighbours` over
      `select_folds` groups of its training subjects, at `table_k`, and used at every k
      (``... selected-NN``; the test people never take part in the choice).
    - `table_k`: the k of the confusion matrices, open-set and streaming checks.
    - `open_set`: leave each class out of training in turn and count its rejections.
    - `stream`, `stream_method`, `stream_density`, `stream_hop_s`: run the held-out
      subjects' whole recordings through a `StreamRecogniser`.
    - `folds`: folds by repetition when there are fewer than two subjects.
    - `protocol`: ``"loso"`` (leave one subject out) or ``"person_folds"``
      (`n_person_folds` folds of people, fixed by their sorted ids: `person_folds`).
    - `n_person_folds`: the folds of ``"person_folds"`` (5 in Lehrmann et al. 2014).
    - `figure`: draw recognition.png (matplotlib).
    """

    k_max: int = 10
    methods: tuple[str, ...] = ("greedy", "local", "gradient")
    densities: tuple[str, ...] = ("none", "det")
    uniform: bool = True
    tolerance: float = 0.05
    n_offsets: int = 11
    shrinkage: float = 0.1
    min_std: float = 1.0
    reject_quantile: float = 0.99
    reject_scale: float = 1.5
    n_starts: int = 8
    learn_start: str = "local"
    learn_max_steps: int = 16
    neighbours: tuple[int, ...] = (0,)
    metric: str = "pooled"
    select_neighbours: tuple[int, ...] = ()
    select_shrinkage: tuple[float, ...] = (0.1, 0.5, 0.9, 1.0)
    select_folds: int = 5
    trajectory: bool = True
    dtw: bool = True
    dtw_band: float = math.nan
    dtw_step: int = 1
    table_k: int = 6
    open_set: bool = True
    stream: bool = True
    stream_method: str = "local"
    stream_density: str = "det"
    stream_hop_s: float = 0.5
    folds: int = 3
    protocol: str = "loso"
    n_person_folds: int = 5
    figure: bool = True

    def __post_init__(self):
        # the count every table and fit is sized by: a positive integer, not a bool; the
        # values together are checked by `check_recognition`
        check_int("k_max", self.k_max, 1, 50)


# uniform times are the `uniform` switch, not a method of the list
_CHOICES = {
    "methods": tuple(m for m in METHODS if m != "uniform"),
    "densities": DENSITIES,
    "stream_method": METHODS,
    "stream_density": DENSITIES,
    "protocol": ("loso", "person_folds"),
    "learn_start": STARTS,
    "metric": METRICS,
}


def merge_recognition(
    raw: dict, origin: str, base: RecognitionConfig | None = None
) -> RecognitionConfig:
    """`base` with a ``[recognition]`` mapping applied, each key and its type checked (errors
    name `origin`); `check_recognition` checks the values together."""
    base = base or RecognitionConfig()
    hints = typing.get_type_hints(RecognitionConfig)
    values = {}
    for key, value in raw.items():
        where = f"{origin}: [recognition] {key}"
        if key not in hints:
            raise ConfigError(f"{where}: unknown key; expected one of {sorted(hints)}")
        value = _coerce(value, hints[key], where)
        for v in value if isinstance(value, tuple) else (value,):
            if key in _CHOICES and v not in _CHOICES[key]:
                raise ConfigError(f"{where}: expected one of {_CHOICES[key]}, got {v!r}")
        values[key] = value
    try:
        return dataclasses.replace(base, **values)
    except InputError as err:
        raise ConfigError(f"{origin}: [recognition] {err} (1 <= table_k <= k_max <= 50)") from None


def check_recognition(rc: RecognitionConfig, origin: str) -> RecognitionConfig:
    """`rc` if its values fit together, else a `ConfigError` naming `origin`."""
    if not 1 <= rc.k_max <= 50 or not 1 <= rc.table_k <= rc.k_max:
        raise ConfigError(
            f"{origin}: [recognition] expected 1 <= table_k <= k_max <= 50, got "
            f"table_k = {rc.table_k}, k_max = {rc.k_max}"
        )
    if not 0 <= rc.tolerance < 0.5 or rc.n_offsets < 1 or rc.n_starts < 1 or rc.folds < 2:
        raise ConfigError(
            f"{origin}: [recognition] expected 0 <= tolerance < 0.5, n_offsets, "
            "n_starts >= 1 and folds >= 2"
        )
    if (
        not 0 <= rc.shrinkage <= 1
        or rc.min_std < 0
        or not 0 < rc.reject_quantile <= 1
        or not rc.reject_scale > 0
    ):
        raise ConfigError(
            f"{origin}: [recognition] expected shrinkage in [0, 1], min_std >= 0, "
            "reject_quantile in (0, 1], reject_scale > 0"
        )
    if rc.protocol not in _CHOICES["protocol"]:
        raise ConfigError(
            f"{origin}: [recognition] protocol: expected one of "
            f"{_CHOICES['protocol']}, got {rc.protocol!r}"
        )
    if not 1 <= rc.dtw_step <= 100:
        raise ConfigError(
            f"{origin}: [recognition] dtw_step: expected 1..100 (every n-th "
            f"frame), got {rc.dtw_step}"
        )
    if (
        not rc.neighbours
        or len(set(rc.neighbours)) != len(rc.neighbours)
        or any(isinstance(n, bool) or not 0 <= n <= 1000 for n in rc.neighbours)
    ):
        raise ConfigError(
            f"{origin}: [recognition] neighbours: expected distinct integers "
            f"0..1000 (0: the Gaussian model), got {list(rc.neighbours)}"
        )
    if len(set(rc.select_neighbours)) != len(rc.select_neighbours) or any(
        isinstance(n, bool) or not 1 <= n <= 1000 for n in rc.select_neighbours
    ):
        raise ConfigError(
            f"{origin}: [recognition] select_neighbours: expected distinct "
            f"integers 1..1000 to choose from, got {list(rc.select_neighbours)}"
        )
    if not rc.select_shrinkage or any(not 0 <= s <= 1 for s in rc.select_shrinkage):
        raise ConfigError(
            f"{origin}: [recognition] select_shrinkage: expected values in "
            f"[0, 1] to choose from, got {list(rc.select_shrinkage)}"
        )
    if isinstance(rc.select_folds, bool) or not 2 <= rc.select_folds <= 1000:
        raise ConfigError(
            f"{origin}: [recognition] select_folds: expected 2..1000 groups "
            f"of training subjects, got {rc.select_folds}"
        )
    if isinstance(rc.learn_max_steps, bool) or not 0 <= rc.learn_max_steps <= 10000:
        raise ConfigError(
            f"{origin}: [recognition] learn_max_steps: expected 0..10000 BFGS "
            f"iterations, got {rc.learn_max_steps}"
        )
    if not 2 <= rc.n_person_folds <= 1000:
        raise ConfigError(
            f"{origin}: [recognition] n_person_folds: expected 2..1000 folds "
            f"of people, got {rc.n_person_folds}"
        )
    return rc


def recognition_config(
    raw: dict, origin: str, base: RecognitionConfig | None = None
) -> RecognitionConfig:
    """A validated `RecognitionConfig` from a ``[recognition]`` mapping."""
    return check_recognition(merge_recognition(raw, origin, base), origin)


def load_recognition_config(
    path, overrides=(), check: bool = True
) -> tuple[Config, RecognitionConfig]:
    """Read a TOML config: the experiment tables of `gesture_prims._config` plus an
    optional ``[recognition]`` table; ``table.key=value`` overrides, ``recognition.*``
    included, are applied together with the file and the result is checked as a whole
    (`check` False: not yet, for more overrides; see `check_recognition_configs`)."""
    path = Path(path)
    raw = read_config_file(path)
    rec_raw = raw.pop("recognition", {})
    if not isinstance(rec_raw, dict):
        raise ConfigError(f"{path}: recognition: expected a table [recognition]")
    cfg = dataclasses.replace(merge_config(raw, str(path)), source_file=str(path.resolve()))
    rcfg = merge_recognition(rec_raw, str(path))
    cfg, rcfg = apply_recognition_overrides(cfg, rcfg, overrides, check=False)
    if check:
        return check_recognition_configs(cfg, rcfg, override_origin(overrides, str(path)))
    return cfg, rcfg


def check_recognition_configs(
    cfg: Config, rcfg: RecognitionConfig, origin: str
) -> tuple[Config, RecognitionConfig]:
    """Both configs checked as a whole, errors naming `origin`."""
    return check_config(cfg, origin), check_recognition(rcfg, origin)


def _recognition_schema(table: str, key: str):
    """`(type, default)` of ``recognition.key`` for the override errors
    (`parse_overrides`), None for a key it does not have."""
    hints = typing.get_type_hints(RecognitionConfig)
    if table != "recognition" or key not in hints:
        return None
    return hints[key], getattr(RecognitionConfig(), key)


def apply_recognition_overrides(
    cfg: Config, rcfg: RecognitionConfig, overrides, check: bool = True
) -> tuple[Config, RecognitionConfig]:
    """Split ``recognition.key=value`` overrides from the others and apply them all
    together; then (`check`) the result is checked as a whole, so
    ``recognition.k_max=3 recognition.table_k=3`` is one consistent change."""
    rest, mine = [], []
    for item in overrides:
        (mine if item.strip().startswith("recognition.") else rest).append(item)
    raw = parse_overrides(mine, schema=_recognition_schema).get("recognition", {})
    if raw:
        rcfg = merge_recognition(raw, override_origin(mine), base=rcfg)
    cfg = merge_overrides(cfg, rest)
    if check and overrides:
        return check_recognition_configs(cfg, rcfg, override_origin(overrides))
    return cfg, rcfg


def config_for_data(path: Path) -> Config:
    """A default config reading the data folder `path`: a saved dataset (dataset.npz), a
    recordings folder (manifest.csv) or an MSRC-12 folder (.csv + .tagstream)."""
    path = Path(path).resolve()
    if not path.is_dir():
        raise InputError(f"{path}: expected a TOML config file or a data folder")
    if (path / "dataset.npz").is_file():  # gesture_prims.io.save_dataset
        source = "dataset"
    elif (path / "manifest.csv").is_file():
        source = "recordings"
    elif any(path.glob("*.tagstream")):
        source = "msrc12"
    else:
        raise InputError(
            f"{path}: not a data folder; expected a recordings folder with "
            "manifest.csv, MSRC-12 .csv/.tagstream files or a saved dataset "
            "(dataset.npz)"
        )
    return Config(dataset=DatasetConfig(source=source, path=str(path)), source_file="")


def recognition_toml(cfg: Config, rcfg: RecognitionConfig) -> str:
    """The resolved config, the ``[recognition]`` table included."""
    from .._config import _toml_value

    lines = [config_to_toml(cfg).rstrip("\n"), "", "[recognition]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in dataclasses.asdict(rcfg).items()]
    return "\n".join(lines) + "\n"


# --- data ---------------------------------------------------------------------------------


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


def _manifest_truth(folder: Path) -> dict[str, list]:
    """`(gesture, start, stop)` frames per recording source, from a recordings manifest."""
    path = folder / "manifest.csv"
    if not path.is_file():
        return {}
    out: dict[str, list] = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if row.get("start", "") not in ("", None) and row.get("stop", "") not in ("", None):
                out.setdefault(row["source"], []).append(
                    (row["gesture"], int(row["start"]), int(row["stop"]))
                )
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
    files = list(dict.fromkeys(m["file"] for m in parsed))
    loaded: dict[str, tuple] = {}
    streams, failed = [], {}
    truth = _manifest_truth(folder) if cfg.dataset.source != "msrc12" else {}
    for f in files:
        try:
            if cfg.dataset.source in ("simulated", "recordings"):
                times, angles = _recording_stream(folder / f)
                index = np.arange(len(times))
                subject = next(s for s, m in zip(subjects, parsed, strict=True) if m["file"] == f)
                stream = Stream(subject, f, times, angles, truth=truth.get(f, []))
            else:
                from ..io import load_msrc12

                rec = load_msrc12(folder / f, limbs=cfg.dataset.limbs, outside_tags="drop")
                times, angles, index = rec.times, rec.angles, np.asarray(rec.frames)
                label = next(lab for lab, m in zip(labels, parsed, strict=True) if m["file"] == f)
                stream = Stream(
                    rec.subject, f, times, angles, tags=[(label, int(t)) for t in rec.tag_frames]
                )
        except Exception as err:  # noqa: BLE001 - changed since it was read: left out
            from .._pipeline import describe_error

            failed[f] = (
                "could not be read again for the raw segments and the stream "
                f"({describe_error(err).replace(f'{folder / f}: ', '')})"
            )
            continue
        loaded[f] = (times, angles, index)
        streams.append(stream)
    raw = []
    for m in parsed:
        if m["file"] in failed:
            continue
        times, angles, index = loaded[m["file"]]
        a = int(np.searchsorted(index, int(m["start"])))
        b = int(np.searchsorted(index, int(m["stop"])))
        if b - a < 2:
            return None, streams, failed
        raw.append(angles[a:b])
    return raw, streams, failed


def _check_cfg(cfg) -> None:
    if not isinstance(cfg, Config):
        raise InputError(
            f"cfg: expected a Config (from load_config or "
            f"load_recognition_config), got {type(cfg).__name__}"
        )


def _check_rcfg(rcfg) -> None:
    if not isinstance(rcfg, RecognitionConfig):
        raise InputError(
            f"rcfg: expected a RecognitionConfig (from "
            f"load_recognition_config), got {type(rcfg).__name__}"
        )


def load_labelled(cfg: Config, workdir: Path) -> LabelledData:
    """The config's dataset as labelled repetitions, exactly as
    `gesture_prims._pipeline.load_repetitions` segments and resamples them, plus the raw
    segments (read back from the recordings their sources name) and the whole
    recordings. The simulated dataset is written to `workdir/data` first.

    Recordings and files that cannot be used are named in `skipped` and left out (also
    one that changes between the two reads); `InputError` when none is usable. A
    recording cut short is used, with a note in `notes`."""
    from .._pipeline import load_repetitions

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
        keep = np.array([_SOURCE.match(s)["file"] not in failed for s in sources])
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


# --- evaluation ---------------------------------------------------------------------------


def _person_order(person: str) -> tuple:
    """Sort key of a person id: its number where it has one (``p2`` before ``p10``)."""
    digits = re.findall(r"\d+", person)
    return (0, int(digits[-1]), person) if digits else (1, 0, person)


def person_folds(persons, n_folds: int) -> list[list[str]]:
    """The fixed assignment of people to `n_folds` folds of the ``"person_folds"``
    protocol: the distinct ids sorted by their number (then by name), fold f (0-based)
    the ids at positions f, f + n, f + 2n, ... For MSRC-12's p01..p30 and 5 folds:
    fold 0 = p01 p06 p11 p16 p21 p26, fold 1 = p02 p07 ... p27, ..., fold 4 = p05 p10
    ... p30 (6 people each). Raises `InputError` with fewer people than folds."""
    if isinstance(persons, str):
        raise InputError(f"persons: expected a sequence of person ids, got the string {persons!r}")
    n_folds = check_int("n_folds", n_folds, 2)
    ids = sorted({str(p) for p in persons}, key=_person_order)
    if len(ids) < n_folds:
        raise InputError(
            f"n_person_folds: expected at most as many folds as people, got "
            f"{n_folds} folds for {len(ids)} people ({', '.join(ids)})"
        )
    return [ids[f::n_folds] for f in range(n_folds)]


def _folds(
    data: LabelledData, rcfg: RecognitionConfig
) -> tuple[str, list[tuple[str, np.ndarray]], list[list[str]]]:
    """The protocol's name, its folds `(name, test mask)` and each fold's test people
    (empty for folds by repetition)."""
    subjects = list(dict.fromkeys(data.subjects.tolist()))
    by_subject = len(subjects) >= 2 and "?" not in subjects
    if rcfg.protocol == "person_folds":
        if not by_subject:
            raise InputError(
                f'rcfg.protocol: "person_folds" needs the subject of every '
                f"repetition, got subjects {subjects[:5]}"
            )
        groups = person_folds(subjects, rcfg.n_person_folds)
        name = (
            f"{rcfg.n_person_folds} folds of people (person ids sorted, fold f holds "
            f"every {rcfg.n_person_folds}-th from the f-th)"
        )
        return (
            name,
            [(f"f{f + 1}", np.isin(data.subjects, g)) for f, g in enumerate(groups)],
            groups,
        )
    if rcfg.protocol != "loso":
        raise InputError(f'rcfg.protocol: expected "loso" or "person_folds", got {rcfg.protocol!r}')
    if by_subject:
        return (
            "leave-one-subject-out",
            [(s, data.subjects == s) for s in subjects],
            [[s] for s in subjects],
        )
    n_folds = rcfg.folds
    index = np.zeros(len(data.labels), int)
    for c in data.classes:
        idx = np.flatnonzero(data.labels == c)
        index[idx] = np.arange(len(idx)) % n_folds
    return (
        f"{n_folds}-fold by repetition",
        [(f"fold {f}", index == f) for f in range(n_folds)],
        [[] for _ in range(n_folds)],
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


def _sequence_vote(
    pred: np.ndarray, scores: np.ndarray, classes: list, seq: np.ndarray
) -> tuple[list[str], np.ndarray]:
    """The answer per sequence: the majority vote of its repetitions' answers `pred`
    `(M,)`; a tie broken by the smallest distance summed over the sequence's
    repetitions (`scores` `(M, C)`, columns `classes`), then by the class order.
    Returns the sequences in order of first appearance and their answers."""
    names = list(dict.fromkeys(seq.tolist()))
    pos = {c: i for i, c in enumerate(classes)}
    votes = np.zeros((len(names), len(classes)), np.int64)
    dist = np.zeros((len(names), len(classes)))
    index = {n: i for i, n in enumerate(names)}
    rows = np.array([index[s] for s in seq.tolist()], np.int64)
    cols = np.array([pos.get(p, -1) for p in pred.tolist()], np.int64)
    ok = cols >= 0
    np.add.at(votes, (rows[ok], cols[ok]), 1)
    np.add.at(dist, rows, np.asarray(scores, float))
    top = votes == votes.max(axis=1, keepdims=True)
    best = np.where(top, dist, np.inf).min(axis=1, keepdims=True)
    answer = np.argmax(top & (dist == best), axis=1)  # the first of the nearest tied
    return names, np.asarray(classes, dtype=object)[answer]


def _confusion(truth: np.ndarray, pred: np.ndarray, classes: list) -> list:
    pos = {c: i for i, c in enumerate(classes)}
    m = np.zeros((len(classes), len(classes)), int)
    for t, p in zip(truth, pred, strict=True):
        if p in pos:
            m[pos[t], pos[p]] += 1
    return m.tolist()


def _errors(truth: np.ndarray, pred: np.ndarray) -> dict:
    """Misclassifications as ``{"truth -> answer": count}``, most frequent first."""
    pairs: dict[str, int] = {}
    for t, p in zip(truth, pred, strict=True):
        if t != p:
            key = f"{t} -> {p}"
            pairs[key] = pairs.get(key, 0) + 1
    return dict(sorted(pairs.items(), key=lambda kv: -kv[1]))


def _fit_kwargs(rcfg: RecognitionConfig) -> dict:
    return dict(
        tolerance=rcfg.tolerance,
        n_offsets=rcfg.n_offsets,
        shrinkage=rcfg.shrinkage,
        min_std=rcfg.min_std,
        reject_quantile=rcfg.reject_quantile,
        reject_scale=rcfg.reject_scale,
    )


def _match_events(events, stream: Stream) -> dict:
    """Events against the truth: intervals (max overlap) or action-point tags."""
    if stream.truth:
        truth = [(lab, s, e) for lab, s, e in stream.truth]
    else:
        truth = [(lab, f, f + 1) for lab, f in stream.tags]
    hit = np.zeros(len(truth), bool)
    out = {
        "truth": len(truth),
        "events": len(events),
        "correct": 0,
        "wrong": 0,
        "none": 0,
        "spurious": 0,
        "spurious_none": 0,
        "duplicates": 0,
    }
    for ev in events:
        a, b = ev.frames
        inter = [max(0, min(b, e) - max(a, s)) for _, s, e in truth]
        j = int(np.argmax(inter)) if truth else -1
        if j < 0 or inter[j] == 0:
            out["spurious"] += 1
            out["spurious_none"] += not ev.accepted
            continue
        if hit[j]:
            out["duplicates"] += 1
            continue
        hit[j] = True
        if ev.label == truth[j][0]:
            out["correct"] += 1
        elif not ev.accepted:
            out["none"] += 1
        else:
            out["wrong"] += 1
    out["missed"] = int((~hit).sum())
    return out


def _variants(rcfg: RecognitionConfig) -> tuple[list[tuple[str, str, int]], list[str]]:
    """The variants `(method, density, neighbours)` and their names: every placement
    scored by every entry of `neighbours` (0: the Gaussian model; n: the n nearest
    training repetitions, named ``... n-NN``) and, with `select_neighbours`, by the
    nearest repetitions as the training subjects choose (neighbours -1, ``...
    selected-NN``). ``"learned"`` starts from `learn_start`
    placed with each density (``learned/det``: learnt from local/det), or, from uniform
    times, which no density changes, is one placement (``learned:uniform``) after
    ``uniform``."""
    from_uniform = rcfg.learn_start == "uniform"
    places = [
        (m, dens)
        for dens in rcfg.densities
        for m in rcfg.methods
        if not (m == "learned" and from_uniform)
    ]
    if rcfg.uniform:
        places.append(("uniform", "none"))
    if from_uniform and "learned" in rcfg.methods:
        places.append(("learned", "none"))
    variants, names = [], []
    for m, dens in places:
        base = (
            m
            if m == "uniform"
            else "learned:uniform"
            if m == "learned" and from_uniform
            else f"{m}/{dens}"
        )
        for n in rcfg.neighbours:
            variants.append((m, dens, n))
            names.append(base if n == 0 else f"{base} {n}-NN")
        if rcfg.select_neighbours:
            variants.append((m, dens, SELECTED))
            names.append(f"{base} selected-NN")
    return variants, names


SELECTED = -1
"""The `neighbours` of a variant whose count and shrinkage `select_neighbours` chooses."""


def _method(rcfg: RecognitionConfig, method: str):
    """What `fit` is given for a variant's method: `Learned` from `learn_start`."""
    return (
        Learned(start=rcfg.learn_start, max_steps=rcfg.learn_max_steps)
        if method == "learned"
        else method
    )


_TRAJECTORIES = ("trajectory", "trajectory+tolerance")
_FOLD_FORMAT = "fold outputs v4: scores per class, thresholds at table_k only, selections"


def _dtw_band(rcfg: RecognitionConfig) -> float | None:
    return None if math.isnan(rcfg.dtw_band) else rcfg.dtw_band


def _dtw_raw(data: LabelledData, rcfg: RecognitionConfig) -> list:
    """The raw segments the DTW baseline compares: every `dtw_step`-th frame (the last
    frame too where the step skips it, so a segment keeps its span and 2 frames)."""
    step = rcfg.dtw_step
    if step == 1:
        return list(data.raw)
    return [r[np.unique(np.r_[np.arange(0, len(r), step), len(r) - 1])] for r in data.raw]


def _fold_key(
    data: LabelledData,
    rcfg: RecognitionConfig,
    name: str,
    test: np.ndarray,
    n_folds: int,
    spacing: str,
    boundary: str,
    people=None,
) -> str:
    """The `content_key` of fold `name`: everything `_evaluate_fold` reads. The package
    version and float mode, the fold's output format, the settings (but `figure`), the
    resampling, the fold's name and count (`near_ends` is divided by it), the class
    order, the angles' periods, the training and test repetitions with their labels and
    subjects, their raw segments where DTW is on, and the held-out people's whole
    recordings (`people`, default ``[name]``) where the streaming check is on."""
    import jax

    from .._version import __version__

    train = ~test
    people = [name] if people is None else list(people)
    settings = {k: v for k, v in dataclasses.asdict(rcfg).items() if k != "figure"}
    raw = None
    if rcfg.dtw and data.raw is not None:
        raw = (
            [data.raw[i] for i in np.flatnonzero(train)],
            [data.raw[i] for i in np.flatnonzero(test)],
        )
    streams = None
    if rcfg.stream:
        streams = (
            bool(data.streams),
            [
                (
                    st.name,
                    st.subject,
                    np.asarray(st.times),
                    np.asarray(st.angles),
                    [list(t) for t in st.truth],
                    [list(t) for t in st.tags],
                )
                for st in data.streams
                if st.subject in people
            ],
        )
    return content_key(
        "recognition fold",
        SCHEMA,
        _FOLD_FORMAT,
        __version__,
        bool(jax.config.jax_enable_x64),
        settings,
        spacing,
        boundary,
        name,
        n_folds,
        list(data.classes),
        limb_periods(data.x.shape[-1]),
        np.asarray(data.x[train]),
        data.labels[train].tolist(),
        data.subjects[train].tolist(),
        np.asarray(data.x[test]),
        data.labels[test].tolist(),
        data.subjects[test].tolist(),
        raw,
        streams,
    )


def _dtw_groups(folds, m: int) -> np.ndarray | None:
    """`(m,)` the fold holding each repetition where every one is tested in exactly one
    fold (folds of people, leave-one-subject-out): DTW then skips the pairs within a
    fold, which no fold reads. None otherwise."""
    count = np.zeros(m, int)
    group = np.zeros(m, int)
    for f, (_, test) in enumerate(folds):
        count += test
        group[test] = f
    return group if np.all(count == 1) else None


def _dtw_key(data: LabelledData, rcfg: RecognitionConfig, groups=None) -> str:
    """The `content_key` of the DTW distance matrix: the raw segments, the band, the
    angles' periods and the groups whose inner pairs are skipped."""
    import jax

    from .._version import __version__

    step = () if rcfg.dtw_step == 1 else ("step", rcfg.dtw_step)  # step 1: the key as before
    return content_key(
        "recognition dtw",
        __version__,
        bool(jax.config.jax_enable_x64),
        list(data.raw),
        _dtw_band(rcfg),
        limb_periods(data.x.shape[-1]),
        *step,
        *(() if groups is None else ("groups", groups)),
    )


def _strings(rows) -> np.ndarray:
    """Strings (nested lists of arrays of them) as one fixed-width unicode array."""
    return np.asarray(rows, dtype=str)


def _aligned(scores: np.ndarray, have, classes: list) -> np.ndarray:
    """`(M, C)` scores with columns `have` placed in the columns of `classes`, inf for a
    class the fold's models lack."""
    out = np.full((np.shape(scores)[0], len(classes)), np.inf)
    pos = {c: i for i, c in enumerate(classes)}
    out[:, [pos[str(c)] for c in have]] = np.asarray(scores, float)
    return out


def _evaluate_fold(
    data: LabelledData,
    rcfg: RecognitionConfig,
    name: str,
    test: np.ndarray,
    n_folds: int,
    dist: np.ndarray | None,
    spacing: str,
    boundary: str,
    people=None,
) -> dict[str, np.ndarray]:
    """One fold: every variant and baseline fitted on the repetitions outside `test`, and
    asked about those in it. Returns plain arrays (no objects, so the fold can be kept in
    a `Checkpoints` store); `evaluate` merges the folds. Per variant `i` (`_variants`
    order): ``pred_i``, ``accepted_i`` `(k_max, n_test)`, ``scores_i`` `(k_max, n_test, C)`
    (the distance to each of `data.classes`, inf for a class not in training),
    ``near_ends_i`` `(k_max,)` this fold's share, ``times_i`` `(C, K)` and
    ``times_classes_i`` `(C,)` at `table_k`, ``seconds_i``, ``selected_i`` `(2,)` the chosen
    count and shrinkage of a ``selected-NN`` variant; per trajectory baseline `j`:
    ``traj_pred_j``, ``traj_acc_j``, ``traj_scores_j``, ``traj_seconds_j``; ``dtw_pred``
    and ``dtw_scores`` where `dist` is given; the open set's ``open_*`` and ``ratios_*``
    where it ran; ``stream_counts`` (JSON) and ``stream_seconds`` where the held-out
    `people`'s (default ``[name]``) streams were run; ``log``, the fold's progress
    line."""
    variants, names = _variants(rcfg)
    kmax, y, kw = rcfg.k_max, data.labels, _fit_kwargs(rcfg)
    people = [name] if people is None else list(people)
    kw["periods"] = limb_periods(data.x.shape[-1])
    classes = list(data.classes)
    train = ~test
    xtr, ytr, gtr, xte = data.x[train], y[train], data.subjects[train], data.x[test]
    present = [c for c in data.classes if c in set(ytr)]
    out: dict[str, np.ndarray] = {}
    # one placement, and its model at each k, serve every entry of `neighbours`
    placed: dict[tuple[str, str], tuple[float, dict]] = {}
    for i, (method, dens, neighbours) in enumerate(variants):
        t0 = time.perf_counter()
        if (method, dens) not in placed:
            model = fit(
                xtr,
                ytr,
                n_primitives=kmax,
                method=_method(rcfg, method),
                density=dens,
                groups=gtr,
                n_starts=rcfg.n_starts,
                calibrate=False,
                **kw,
            )
            # the reject thresholds (most of the cost) only where the report shows them
            placed[method, dens] = (
                time.perf_counter() - t0,
                {k: model.at_k(k, calibrate=k == rcfg.table_k) for k in range(1, kmax + 1)},
            )
            t0 = time.perf_counter()
        fit_seconds, at_k = placed[method, dens]
        pred, acc, near, scores = [], [], np.zeros(kmax), []
        count, shrink = neighbours, None
        if neighbours == SELECTED:  # chosen on this fold's training subjects, at table_k
            _, sel = select_neighbours(
                at_k[rcfg.table_k],
                rcfg.select_neighbours,
                rcfg.select_shrinkage,
                rcfg.select_folds,
                metric=rcfg.metric,
                calibrate=False,
            )
            count, shrink = sel.neighbours, sel.shrinkage
            out[f"selected_{i}"] = np.asarray([count, shrink], float)
        for k in range(1, kmax + 1):
            mk = at_k[k]
            if count:
                mk = mk.with_neighbours(
                    count, calibrate=k == rcfg.table_k, metric=rcfg.metric, shrinkage=shrink
                )
            t_k = np.asarray(mk.times)[np.asarray(mk.mask)]
            near[k - 1] += np.mean((t_k < 0.1) | (t_k > 0.9)) / n_folds
            rec = mk.classify(xte)
            pred.append(rec.best)
            acc.append(rec.accepted)
            scores.append(_aligned(rec.scores, mk.classes, classes))
            if k == rcfg.table_k:
                out[f"times_{i}"] = np.asarray(mk.times)
                out[f"times_classes_{i}"] = _strings(list(mk.classes))
        out[f"seconds_{i}"] = np.asarray(time.perf_counter() - t0 + fit_seconds)
        out[f"pred_{i}"] = _strings(pred).reshape(kmax, len(xte))
        out[f"accepted_{i}"] = np.asarray(acc, dtype=bool).reshape(kmax, len(xte))
        out[f"scores_{i}"] = np.asarray(scores, float).reshape(kmax, len(xte), len(classes))
        out[f"near_ends_{i}"] = near
    if rcfg.trajectory:
        for j, tol in enumerate((0.0, rcfg.tolerance)):
            t0 = time.perf_counter()
            tm = fit_trajectory(xtr, ytr, groups=gtr, **{**kw, "tolerance": tol})
            rec = tm.classify(xte)
            out[f"traj_pred_{j}"] = _strings(rec.best)
            out[f"traj_acc_{j}"] = np.asarray(rec.accepted, dtype=bool)
            out[f"traj_scores_{j}"] = _aligned(rec.scores, tm.classes, classes)
            out[f"traj_seconds_{j}"] = np.asarray(time.perf_counter() - t0)
    if dist is not None:
        sc = nearest_neighbour_scores(dist[np.ix_(test, train)], ytr, present)
        out["dtw_pred"] = _strings(recognition_from_scores(sc, present).best)
        out["dtw_scores"] = _aligned(sc, present, classes)
    sm = None
    if (rcfg.open_set and len(present) >= 3) or (rcfg.stream and data.streams):
        sm = fit(
            xtr,
            ytr,
            n_primitives=rcfg.table_k,
            method=rcfg.stream_method,
            density=rcfg.stream_density,
            groups=gtr,
            n_starts=rcfg.n_starts,
            **kw,
        )
    if rcfg.open_set and len(present) >= 3:
        t0 = time.perf_counter()
        known = sm.classify(xte)
        base = np.asarray(sm.threshold) / rcfg.reject_scale
        best = np.array([sm.classes.index(b) for b in known.best])
        ratios_known = (known.scores[np.arange(len(best)), best] / base[best]).tolist()
        ratios_unknown, rejected, of, per_class = [], 0, 0, {}
        for c in present:
            keep = ytr != c
            om = fit(
                xtr[keep],
                ytr[keep],
                n_primitives=rcfg.table_k,
                method=rcfg.stream_method,
                density=rcfg.stream_density,
                groups=gtr[keep],
                n_starts=rcfg.n_starts,
                **kw,
            )
            unknown = test & (y == c)
            if unknown.any():
                rec = om.classify(data.x[unknown])
                rej = ~rec.accepted
                ob = np.asarray(om.threshold) / rcfg.reject_scale
                bi = np.array([om.classes.index(b) for b in rec.best])
                ratios_unknown += (rec.scores[np.arange(len(bi)), bi] / ob[bi]).tolist()
                rejected += int(rej.sum())
                of += int(rej.size)
                per_class[c] = [int(rej.sum()), int(rej.size)]
        out["open_rejected"], out["open_of"] = np.asarray(rejected), np.asarray(of)
        out["open_classes"] = _strings(list(per_class))
        out["open_counts"] = np.asarray(list(per_class.values()), dtype=np.int64).reshape(-1, 2)
        out["ratios_known"] = np.asarray(ratios_known, dtype=float)
        out["ratios_unknown"] = np.asarray(ratios_unknown, dtype=float)
        out["open_seconds"] = np.asarray(time.perf_counter() - t0)
    if rcfg.stream and data.streams:
        t0 = time.perf_counter()
        stream_counts = []
        for st in data.streams:
            if st.subject not in people:
                continue
            rec = StreamRecogniser(sm, hop_s=rcfg.stream_hop_s, spacing=spacing, boundary=boundary)
            events = recognise_stream(rec, st.times, st.angles)
            counts = _match_events(events, st)
            counts["stream"] = st.name
            stream_counts.append(counts)
        out["stream_counts"] = np.asarray(json.dumps(stream_counts))
        out["stream_seconds"] = np.asarray(time.perf_counter() - t0)
    yte = y[test]
    out["log"] = np.asarray(
        ", ".join(
            [
                f"{n} {np.mean(out[f'pred_{i}'][rcfg.table_k - 1] == yte):.2f}"
                for i, n in enumerate(names)
            ]
            + [
                f"{b} {np.mean(out[f'traj_pred_{j}'] == yte):.2f}"
                for j, b in enumerate(_TRAJECTORIES)
                if f"traj_pred_{j}" in out
            ]
            + ([f"dtw {np.mean(out['dtw_pred'] == yte):.2f}"] if "dtw_pred" in out else [])
        )
    )
    return out


def _keep(checkpoints: Checkpoints, unit: str, key: str, arrays: dict, log) -> None:
    """Save a unit; a store that cannot be written costs the resume, not the run."""
    try:
        checkpoints.save(unit, key, arrays)
    except OSError as err:
        log(f"  {unit}: not kept for a resume ({err})")


def _fold_unit(name: str) -> str:
    """A fold's name in the `Checkpoints` store."""
    return f"recognition fold {name}"


def evaluate(
    data: LabelledData,
    rcfg: RecognitionConfig,
    spacing: str = "time",
    boundary: str = "not-a-knot",
    log=print,
    checkpoints: Checkpoints | None = None,
    progress: Progress | None = None,
) -> dict:
    """Every variant and baseline over every fold; returns the results dict (schema v1).
    `spacing`, `boundary`: how `data.x` was resampled (for the streaming check).

    The folds are `rcfg.protocol`'s (module doc: leave one subject out, or the fixed
    folds of people of `person_folds`); accuracy is given per repetition and per
    sequence (the vote of a file's repetitions, `_sequence_vote`), each with its
    confusion matrix; ``repetitions`` and ``sequences`` name what the answers
    (``answers_table_k``, ``sequence_answers_table_k``; ``answers`` and
    ``sequence_answers`` for the baselines) are aligned to.

    Each fold is `_evaluate_fold`; the folds are merged in order. `checkpoints`, if
    given, keeps each fold's outputs as soon as it is computed (before its progress
    line), keyed by everything the fold reads (`_fold_key`: its training and test data,
    raw segments and streams, the settings, the resampling, the package version); a fold
    found there with its key is not computed again ("fold s3: up to date"), so a run
    killed after some folds, resumed, computes only the rest, and a fold whose data or
    settings changed is computed again, never served stale. The DTW distances (over all
    repetitions, before the folds) are a unit of their own, keyed by the raw segments
    and the band: read from the store, or computed and kept, only when some fold is to
    be computed. A fold from the store brings its stored seconds (the wall times it took
    when it was computed), and so does the DTW matrix; when no fold needed the matrix,
    the DTW seconds are those the first fold stored. The results are the same as
    without `checkpoints`. `progress`, if given, counts the folds finished (computed or
    from the store) of those to run, as it goes (for the line of an interrupted
    command)."""
    if not isinstance(data, LabelledData):
        raise InputError(
            f"data: expected a LabelledData (from load_labelled), got {type(data).__name__}"
        )
    _check_rcfg(rcfg)
    if checkpoints is not None and not isinstance(checkpoints, Checkpoints):
        raise InputError(
            f"checkpoints: expected a Checkpoints store or None, got {type(checkpoints).__name__}"
        )
    protocol, folds, fold_people = _folds(data, rcfg)
    people_of = {name: g for (name, _), g in zip(folds, fold_people, strict=True)}
    classes, kmax = data.classes, rcfg.k_max
    y = data.labels
    variants, names = _variants(rcfg)
    pred = {n: np.full((kmax, len(y)), "", dtype=object) for n in names}
    accepted = {n: np.zeros((kmax, len(y)), bool) for n in names}
    scores = {n: np.full((kmax, len(y), len(classes)), np.inf) for n in names}
    base_scores: dict[str, np.ndarray] = {}
    times_at = {n: [] for n in names}
    chosen: dict[str, list] = {n: [] for n in names}  # selected-NN: per fold
    near_ends = {n: np.zeros(kmax) for n in names}  # primitives with t < 0.1 or t > 0.9
    base_pred: dict[str, np.ndarray] = {}
    base_acc: dict[str, np.ndarray] = {}
    seconds: dict[str, float] = {n: 0.0 for n in names}
    if rcfg.trajectory:
        for b in _TRAJECTORIES:
            base_pred[b] = np.full(len(y), "", dtype=object)
            base_acc[b] = np.zeros(len(y), bool)
            base_scores[b] = np.full((len(y), len(classes)), np.inf)
            seconds[b] = 0.0
    use_dtw = rcfg.dtw and data.raw is not None
    if use_dtw:
        seconds["dtw"] = 0.0
        base_pred["dtw"] = np.full(len(y), "", dtype=object)
        base_acc["dtw"] = np.ones(len(y), bool)
        base_scores["dtw"] = np.full((len(y), len(classes)), np.inf)
    run = [(name, test) for name, test in folds if test.any() and (~test).any()]
    progress = progress or Progress("folds")
    progress.total = len(run)
    keys, stored = {}, {}
    if checkpoints is not None:
        for name, test in run:
            keys[name] = _fold_key(
                data, rcfg, name, test, len(folds), spacing, boundary, people_of[name]
            )
            stored[name] = checkpoints.load(_fold_unit(name), keys[name])
    dist = None
    if use_dtw and (checkpoints is None or any(stored[name] is None for name, _ in run)):
        kept = None
        groups = _dtw_groups(folds, len(y))
        if checkpoints is not None:
            dkey = _dtw_key(data, rcfg, groups)
            kept = checkpoints.load("recognition dtw", dkey)
        if (
            kept is not None
            and kept.get("dist") is not None
            and kept["dist"].shape == (len(y), len(y))
        ):
            dist, seconds["dtw"] = kept["dist"], float(kept["seconds"])
            log(f"  DTW, {len(y)} x {len(y)} distances: up to date")
        else:
            t0 = time.perf_counter()
            dist = dtw_distances(
                _dtw_raw(data, rcfg),
                band=_dtw_band(rcfg),
                periods=limb_periods(data.x.shape[-1]),
                groups=groups,
            )
            seconds["dtw"] = time.perf_counter() - t0
            if checkpoints is not None:
                _keep(
                    checkpoints,
                    "recognition dtw",
                    dkey,
                    {"dist": dist, "seconds": np.asarray(seconds["dtw"])},
                    log,
                )
            log(f"  DTW, {len(y)} x {len(y)} distances: {seconds['dtw']:.1f} s")
    open_set = {"rejected": 0, "of": 0, "per_class": {}}
    ratios: dict[str, list] = {"known": [], "unknown": []}  # d_best / (99 % quantile)
    stream_counts: list[dict] = []
    fold_info = []
    for name, test in run:
        train = ~test
        fold_info.append(
            {
                "test": name,
                "n_train": int(train.sum()),
                "n_test": int(test.sum()),
                "test_subjects": sorted(set(data.subjects[test].tolist()), key=_person_order),
            }
        )
        r = stored.get(name)
        if r is not None:
            progress.done += 1  # counted before its line: a Ctrl-C after the line counts it
            log(f"  fold {name}: up to date ({r['log']})")
        else:
            r = _evaluate_fold(
                data, rcfg, name, test, len(folds), dist, spacing, boundary, people_of[name]
            )
            if use_dtw:
                r["dtw_seconds"] = np.asarray(seconds["dtw"])
            if checkpoints is not None:
                _keep(checkpoints, _fold_unit(name), keys[name], r, log)
            progress.done += 1
            log(f"  fold {name}: {r['log']}")
        for i, vname in enumerate(names):
            pred[vname][:, test] = r[f"pred_{i}"]
            accepted[vname][:, test] = r[f"accepted_{i}"]
            scores[vname][:, test] = r[f"scores_{i}"]
            near_ends[vname] += r[f"near_ends_{i}"]
            times_at[vname].append(
                {
                    str(c): row.tolist()
                    for c, row in zip(r[f"times_classes_{i}"], r[f"times_{i}"], strict=True)
                }
            )
            seconds[vname] += float(r[f"seconds_{i}"])
            if f"selected_{i}" in r:
                n_sel, s_sel = (float(v) for v in r[f"selected_{i}"])
                chosen[vname].append({"test": name, "neighbours": int(n_sel), "shrinkage": s_sel})
        for j, b in enumerate(_TRAJECTORIES):
            if b in base_pred:
                base_pred[b][test], base_acc[b][test] = r[f"traj_pred_{j}"], r[f"traj_acc_{j}"]
                base_scores[b][test] = r[f"traj_scores_{j}"]
                seconds[b] += float(r[f"traj_seconds_{j}"])
        if use_dtw:
            base_pred["dtw"][test] = r["dtw_pred"]
            base_scores["dtw"][test] = r["dtw_scores"]
            if dist is None and name == run[0][0]:
                seconds["dtw"] = float(r["dtw_seconds"])
        if "open_of" in r:
            ratios["known"] += r["ratios_known"].tolist()
            ratios["unknown"] += r["ratios_unknown"].tolist()
            open_set["rejected"] += int(r["open_rejected"])
            open_set["of"] += int(r["open_of"])
            for c, (a, b) in zip(
                r["open_classes"].tolist(), r["open_counts"].tolist(), strict=True
            ):
                pc = open_set["per_class"].setdefault(c, [0, 0])
                pc[0] += a
                pc[1] += b
            seconds["open_set"] = seconds.get("open_set", 0.0) + float(r["open_seconds"])
        if "stream_counts" in r:
            stream_counts += json.loads(str(r["stream_counts"]))
            seconds["stream"] = seconds.get("stream", 0.0) + float(r["stream_seconds"])

    def per_fold(p):
        return [float(np.mean(p[test] == y[test])) for _, test in folds if test.any()]

    # per sequence: a file's repetitions of one gesture, by majority vote (_sequence_vote)
    seq = _sequences(data)
    seq_names = list(dict.fromkeys(seq.tolist()))
    first = {s: i for i, s in reversed(list(enumerate(seq.tolist())))}
    seq_truth = np.asarray([y[first[s]] for s in seq_names], dtype=object)
    seq_ran = np.zeros(len(y), bool)
    for _, test in run:
        seq_ran |= test
    seq_mask = np.asarray([bool(seq_ran[seq == s].all()) for s in seq_names])
    seq_fold = [
        np.asarray([bool(test[first[s]]) for s in seq_names]) for _, test in folds if test.any()
    ]

    def by_sequence(p, sc) -> dict:
        _, answer = _sequence_vote(p, sc, list(classes), seq)
        hit = (answer == seq_truth)[seq_mask]
        return {
            "accuracy": float(np.mean(hit)) if hit.size else math.nan,
            "accuracy_per_fold": [
                float(np.mean((answer == seq_truth)[f & seq_mask]))
                for f in seq_fold
                if (f & seq_mask).any()
            ],
            "confusion": _confusion(seq_truth[seq_mask], answer[seq_mask], classes),
            "answers": [str(a) if m else "" for a, m in zip(answer, seq_mask, strict=True)],
        }

    out_variants = {}
    for (method, dens, neighbours), vname in zip(variants, names, strict=True):
        p = pred[vname]
        per_seq = [by_sequence(p[k], scores[vname][k]) for k in range(kmax)]
        out_variants[vname] = {
            "kind": "primitives",
            "method": method,
            "density": dens,
            "neighbours": "selected" if neighbours == SELECTED else neighbours,
            **(
                {
                    "selected": chosen[vname],
                    "select_neighbours": list(rcfg.select_neighbours),
                    "select_shrinkage": list(rcfg.select_shrinkage),
                }
                if neighbours == SELECTED
                else {}
            ),
            **(
                {"start": rcfg.learn_start, "max_steps": rcfg.learn_max_steps}
                if method == "learned"
                else {}
            ),
            "accuracy": [float(np.mean(p[k] == y)) for k in range(kmax)],
            "accuracy_per_fold": [per_fold(p[k]) for k in range(kmax)],
            # calibrated at table_k only (None elsewhere: no thresholds were fitted)
            "rejected": [
                float(np.mean(~accepted[vname][k])) if k == rcfg.table_k - 1 else None
                for k in range(kmax)
            ],
            "accuracy_with_reject": [
                float(np.mean((p[k] == y) & accepted[vname][k])) if k == rcfg.table_k - 1 else None
                for k in range(kmax)
            ],
            "confusion_table_k": _confusion(y, p[rcfg.table_k - 1], classes),
            "sequence_accuracy": [q["accuracy"] for q in per_seq],
            "sequence_accuracy_per_fold": [q["accuracy_per_fold"] for q in per_seq],
            "sequence_confusion_table_k": per_seq[rcfg.table_k - 1]["confusion"],
            "answers_table_k": [str(a) for a in p[rcfg.table_k - 1]],
            "sequence_answers_table_k": per_seq[rcfg.table_k - 1]["answers"],
            "errors_per_k": [_errors(y, p[k]) for k in range(kmax)],
            "primitive_times_table_k": times_at[vname],
            "near_ends": near_ends[vname].tolist(),
            "seconds": seconds[vname],
        }
    for b, p in base_pred.items():
        q = by_sequence(p, base_scores[b])
        out_variants[b] = {
            "kind": "baseline",
            "accuracy": float(np.mean(p == y)),
            "accuracy_per_fold": per_fold(p),
            "rejected": float(np.mean(~base_acc[b])),
            "confusion": _confusion(y, p, classes),
            "sequence_accuracy": q["accuracy"],
            "sequence_accuracy_per_fold": q["accuracy_per_fold"],
            "sequence_confusion": q["confusion"],
            "answers": [str(a) for a in p],
            "sequence_answers": q["answers"],
            "seconds": seconds[b],
        }
    result = {
        "schema": SCHEMA,
        "protocol": protocol,
        "folds": fold_info,
        "classes": classes,
        "counts": {c: int(np.sum(y == c)) for c in classes},
        "subjects": sorted(set(data.subjects.tolist())),
        "N": int(data.x.shape[1]),
        "k": list(range(1, kmax + 1)),
        "variants": out_variants,
        "repetitions": {
            "source": [str(v) for v in data.sources],
            "label": [str(v) for v in y],
            "subject": data.subjects.tolist(),
            "sequence": seq.tolist(),
        },
        "sequences": {
            "names": seq_names,
            "label": [str(v) for v in seq_truth],
            "count": int(seq_mask.sum()),
            "per_class": {c: int(np.sum(seq_truth[seq_mask] == c)) for c in classes},
            "rule": "a recording file's repetitions of one gesture; the majority vote of "
            "their answers, a tie broken by the smallest summed distance, then by "
            "the class order",
        },
        "settings": {
            k: (None if isinstance(v, float) and math.isnan(v) else v)
            for k, v in dataclasses.asdict(rcfg).items()
        },
    }
    if open_set["of"]:
        scales = [0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0]
        kn, un = np.asarray(ratios["known"]), np.asarray(ratios["unknown"])
        open_set["threshold_sweep"] = [
            {
                "reject_scale": sc,
                "known_rejected": float(np.mean(kn > sc)),
                "unknown_rejected": float(np.mean(un > sc)),
            }
            for sc in scales
        ]
        result["open_set"] = {
            **open_set,
            "rate": open_set["rejected"] / open_set["of"],
            "variant": f"{rcfg.stream_method}/{rcfg.stream_density}",
            "k": rcfg.table_k,
        }
    if stream_counts:
        total = {k: sum(c[k] for c in stream_counts) for k in stream_counts[0] if k != "stream"}
        result["stream"] = {
            "variant": f"{rcfg.stream_method}/{rcfg.stream_density}",
            "k": rcfg.table_k,
            "total": total,
            "per_stream": stream_counts,
        }
    result["seconds"] = seconds
    return result


# --- outputs ------------------------------------------------------------------------------


def _pct(v: float) -> str:
    return f"{100 * v:.1f}"


def best_variant(res: dict, k: int, measure: str = "accuracy", controls: bool = True) -> str | None:
    """The primitives variant of `res` with the highest `measure` (``"accuracy"``, per
    repetition, or ``"sequence_accuracy"``) at `k` (the first of a tie, in the table's
    order); without `controls`, not the uniform-times control. None without one (or
    without the measure)."""
    names = [
        n
        for n, v in res["variants"].items()
        if v["kind"] == "primitives"
        and measure in v
        and np.isfinite(v[measure][k - 1])
        and (controls or v.get("method") != "uniform")
    ]
    return max(names, key=lambda n: res["variants"][n][measure][k - 1], default=None)


def summary_lines(res: dict) -> list[str]:
    """The run's summary, each phrase exactly as in recognition.md's tables (the same
    variant, k, measure and rounding): the most accurate primitives variant at
    ``table_k`` per repetition (and its per-sequence accuracy), the most accurate per
    sequence if another, the best (variant, k) over every k per repetition, and each
    baseline. `recognise` prints them joined by "; ", recognition.md lists them."""
    tk = res["settings"]["table_k"]
    out = []
    best = best_variant(res, tk)
    if best is not None:
        v = res["variants"][best]
        seq = (
            f" ({_pct(v['sequence_accuracy'][tk - 1])} % per sequence)"
            if "sequence_accuracy" in v
            else ""
        )
        out.append(
            f"most accurate at k = {tk} (table_k), per repetition: {best} "
            f"{_pct(v['accuracy'][tk - 1])} %{seq}"
        )
        placed = best_variant(res, tk, controls=False)
        if placed is not None and placed != best:
            w = res["variants"][placed]
            seq = (
                f" ({_pct(w['sequence_accuracy'][tk - 1])} % per sequence)"
                if "sequence_accuracy" in w
                else ""
            )
            out.append(
                f"most accurate placement (not the uniform control) at k = {tk}, "
                f"per repetition: {placed} {_pct(w['accuracy'][tk - 1])} %{seq}"
            )
        seq_best = best_variant(res, tk, "sequence_accuracy")
        if seq_best is not None and seq_best != best:
            s = res["variants"][seq_best]["sequence_accuracy"][tk - 1]
            if s > v["sequence_accuracy"][tk - 1]:
                out.append(f"most accurate at k = {tk}, per sequence: {seq_best} {_pct(s)} %")
        top = max(
            (
                (n, k)
                for n, w in res["variants"].items()
                if w["kind"] == "primitives"
                for k in res["k"]
                if np.isfinite(w["accuracy"][k - 1])
            ),
            key=lambda nk: res["variants"][nk[0]]["accuracy"][nk[1] - 1],
        )
        if top != (best, tk):
            a = res["variants"][top[0]]["accuracy"][top[1] - 1]
            out.append(
                f"most accurate over every k, per repetition: {top[0]} at k = {top[1]} {_pct(a)} %"
            )
    for b in ("trajectory", "trajectory+tolerance", "dtw"):
        if b in res["variants"]:
            v = res["variants"][b]
            seq = (
                f" ({_pct(v['sequence_accuracy'])} % per sequence)"
                if "sequence_accuracy" in v
                else ""
            )
            out.append(f"{b} baseline, per repetition: {_pct(v['accuracy'])} %{seq}")
    return out


def report_markdown(res: dict, title: str, commands: str = "") -> str:
    """recognition.md: the accuracy table and what the run measured."""
    ks = res["k"]
    tk = res["settings"]["table_k"]
    n = sum(res["counts"].values())
    lines = [
        f"# Recognition: {title}",
        "",
        f"{res['protocol']}; {len(res['classes'])} classes, {n} repetitions "
        f"({', '.join(f'{c}: {v}' for c, v in res['counts'].items())}), subjects "
        f"{', '.join(res['subjects'])}; N = {res['N']}.",
        "",
    ]
    if commands:
        lines += ["Command:", "", "```", commands, "```", ""]
    if "folds of people" in res["protocol"]:
        lines += ["Folds (test people; the others train):", ""]
        lines += [
            f"- {f['test']}: {' '.join(f['test_subjects'])} ({f['n_test']} test, "
            f"{f['n_train']} training repetitions)"
            for f in res["folds"]
        ] + [""]
    seqs = res.get("sequences")
    if seqs:
        per_class = ", ".join(f"{c}: {v}" for c, v in seqs["per_class"].items())
        lines += [f"{seqs['count']} sequences ({per_class}); a sequence is {seqs['rule']}.", ""]
    if res.get("skipped"):
        lines += [f"## Inputs skipped ({len(res['skipped'])})", ""]
        lines += [f"{res['usage'][0].upper()}{res['usage'][1:]}.", ""] if res.get("usage") else []
        lines += [f"- `{s['input']}`: {s['reason']}" for s in res["skipped"]] + [""]
    if res.get("notes"):
        lines += [f"## Notes ({len(res['notes'])})", ""]
        lines += [f"- `{n['input']}`: {n['note']}" for n in res["notes"]] + [""]
    summary = summary_lines(res)
    if summary:
        lines += ["## Summary", "", "Accuracy pooled over the folds (the tables below):", ""]
        lines += [f"- {line}." for line in summary] + [""]
    lines += [
        "## Accuracy (%) against the number of primitives k",
        "",
        "Pooled over the folds, nearest class (no rejection).",
        "",
        "| variant | " + " | ".join(f"k={k}" for k in ks) + " | seconds |",
        "|---" * (len(ks) + 2) + "|",
    ]
    for name, v in res["variants"].items():
        if v["kind"] == "primitives":
            lines.append(
                f"| {name} | "
                + " | ".join(_pct(a) for a in v["accuracy"])
                + f" | {v['seconds']:.1f} |"
            )
    has_seq = all("sequence_accuracy" in v for v in res["variants"].values())
    if has_seq:
        lines += [
            "",
            "Per sequence (the vote of its repetitions):",
            "",
            "| variant | " + " | ".join(f"k={k}" for k in ks) + " |",
            "|---" * (len(ks) + 1) + "|",
        ]
        lines += [
            f"| {name} | " + " | ".join(_pct(a) for a in v["sequence_accuracy"]) + " |"
            for name, v in res["variants"].items()
            if v["kind"] == "primitives"
        ]
    for name, v in res["variants"].items():
        if v.get("neighbours") == "selected" and v.get("selected"):
            picks = [(c["neighbours"], c["shrinkage"]) for c in v["selected"]]
            counts = ", ".join(
                f"{n} nearest and shrinkage {s:g} in {picks.count((n, s))}"
                for n, s in sorted(set(picks))
            )
            lines += [
                "",
                f"{name}: in each fold the count (of {v['select_neighbours']}) "
                f"and the metric's shrinkage (of {v['select_shrinkage']}) chosen by "
                f"cross-validation over its training subjects at k = {tk}: {counts} "
                f"of {len(picks)} folds.",
            ]
    seq_head = " per sequence (%) | per fold, per sequence (%) |" if has_seq else ""
    lines += [
        "",
        f"| baseline | per repetition (%) | per fold (%) |{seq_head} seconds |",
        "|---|---|---|" + ("---|---|" if has_seq else "") + "---|",
    ]
    for name, v in res["variants"].items():
        if v["kind"] == "baseline":
            seq_cells = (
                f" {_pct(v['sequence_accuracy'])} | "
                f"{' / '.join(_pct(a) for a in v['sequence_accuracy_per_fold'])} |"
                if has_seq
                else ""
            )
            lines.append(
                f"| {name} | {_pct(v['accuracy'])} | "
                f"{' / '.join(_pct(a) for a in v['accuracy_per_fold'])} |{seq_cells} "
                f"{v['seconds']:.1f} |"
            )
    lines += [
        "",
        f"## At k = {tk}",
        "",
        "| variant | per repetition (%) | per fold (%) |"
        + (" per sequence (%) |" if has_seq else "")
        + " known gestures rejected (%) | correct and accepted (%) | primitives "
        "within 0.1 of an end (%) |",
        "|---|---|---|" + ("---|" if has_seq else "") + "---|---|---|",
    ]
    for name, v in res["variants"].items():
        if v["kind"] == "primitives":
            seq_cell = f" {_pct(v['sequence_accuracy'][tk - 1])} |" if has_seq else ""
            lines.append(
                f"| {name} | {_pct(v['accuracy'][tk - 1])} | "
                f"{' / '.join(_pct(a) for a in v['accuracy_per_fold'][tk - 1])} |"
                f"{seq_cell} {_pct(v['rejected'][tk - 1])} | "
                f"{_pct(v['accuracy_with_reject'][tk - 1])} | "
                f"{_pct(v['near_ends'][tk - 1])} |"
            )
        else:
            seq_cell = f" {_pct(v['sequence_accuracy'])} |" if has_seq else ""
            lines.append(
                f"| {name} | {_pct(v['accuracy'])} | "
                f"{' / '.join(_pct(a) for a in v['accuracy_per_fold'])} |{seq_cell} "
                f"{_pct(v['rejected']) if 'dtw' not in name else '-'} | - | - |"
            )
    if "open_set" in res:
        o = res["open_set"]
        lines += [
            "",
            f"Open set ({o['variant']}, k = {o['k']}): each class left out of "
            f'training in turn, its held-out repetitions answered "none": '
            f"{o['rejected']} of {o['of']} ({_pct(o['rate'])} %); per class: "
            + ", ".join(f"{c} {a}/{b}" for c, (a, b) in o["per_class"].items())
            + ".",
            "",
            "Threshold sweep (the threshold is `reject_scale` x the 99 % quantile of "
            "held-out own-class distances):",
            "",
            "| reject_scale | known gestures rejected (%) | unknown class rejected (%) |",
            "|---|---|---|",
        ]
        lines += [
            f"| {r['reject_scale']:g} | {_pct(r['known_rejected'])} | "
            f"{_pct(r['unknown_rejected'])} |"
            for r in o["threshold_sweep"]
        ]
    if "stream" in res:
        s = res["stream"]["total"]
        lines += [
            "",
            f"Streaming ({res['stream']['variant']}, k = {res['stream']['k']}, the "
            "held-out subject's whole recordings through `StreamRecogniser`): "
            f"{s['truth']} true gestures, {s['events']} events: {s['correct']} correct, "
            f"{s['wrong']} wrong class, {s['none']} answered none, {s['missed']} missed, "
            f"{s['duplicates']} duplicates, {s['spurious']} spurious "
            f"({s['spurious_none']} of them answered none).",
        ]
    lines += ["", "## Confusion", ""]
    name = best_variant(res, tk)
    shown = []
    if name is not None:
        best = res["variants"][name]
        shown.append(
            (
                f"{name} at k = {tk} (the most accurate there per repetition), per repetition",
                best["confusion_table_k"],
            )
        )
        if "sequence_confusion_table_k" in best:
            shown.append((f"{name} at k = {tk}, per sequence", best["sequence_confusion_table_k"]))
    for b in ("trajectory", "dtw"):
        if b in res["variants"]:
            shown.append((f"{b}, per repetition", res["variants"][b]["confusion"]))
            if "sequence_confusion" in res["variants"][b]:
                shown.append((f"{b}, per sequence", res["variants"][b]["sequence_confusion"]))
    for label, m in shown:
        lines += [
            f"{label} (rows: truth, columns: answer):",
            "",
            "| | " + " | ".join(res["classes"]) + " |",
            "|---" * (len(res["classes"]) + 1) + "|",
        ]
        lines += [
            f"| {c} | " + " | ".join(str(v) for v in row) + " |"
            for c, row in zip(res["classes"], m, strict=True)
        ]
        lines.append("")
    lines += [
        "Accuracy per variant against k: `recognition.png`; every number: `recognition.json`.",
        "",
        "Wall time: " + ", ".join(f"{k} {v:.1f} s" for k, v in res["wall_seconds"].items()) + ".",
        "",
    ]
    return "\n".join(lines)


def _accuracy_style(v: dict, colours: dict) -> dict:
    """A primitives variant's line in recognition.png: colour by method (darker for a
    density other than none), dash and marker shape by the classifier (nearest class:
    long dashes, circles; 1-NN: dots, triangles; other counts: dash-dot, diamonds;
    selected-NN: solid, squares), marker filled for density none, open otherwise. Two
    variants differ in two of these at least."""
    from matplotlib.colors import to_rgb

    nb = v.get("neighbours", 0)
    dash, marker = {0: ((0, (6, 2.5)), "o"), 1: ((0, (1.2, 1.8)), "^"), "selected": ("-", "s")}.get(
        nb, ((0, (6, 2, 1.5, 2)), "D")
    )
    colour = np.asarray(to_rgb(colours.get(v["method"], "k")))
    if v.get("density", "none") != "none":
        colour = 0.6 * colour
    return {
        "color": tuple(colour),
        "ls": dash,
        "marker": marker,
        "ms": 5,
        "lw": 1.5,
        "mfc": None if v.get("density", "none") == "none" else "white",
    }


def accuracy_figure(res: dict, path: Path | None, title: str):
    """recognition.png: accuracy against k, a line per variant (`_accuracy_style`; a curve
    equal to one drawn before says so in its label), baselines horizontal, the legend
    under the axes. Written to `path` (returned); `path` None: the Figure, not saved."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .._poses_figure import LEGEND_HANDLE, METHOD_COLOURS

    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    ks = res["k"]
    drawn: dict[str, list] = {}
    for name, v in res["variants"].items():
        if v["kind"] != "primitives":
            continue
        label = (
            name if v["method"] != "uniform" else name.replace("uniform", "uniform times (control)")
        )
        same = [n for n, acc in drawn.items() if acc == list(v["accuracy"])]
        if same:  # drawn over an equal curve: said, not hidden
            label += f" (the same as {same[0]})"
        drawn[name] = list(v["accuracy"])
        ax.plot(
            ks, 100 * np.asarray(v["accuracy"]), **_accuracy_style(v, METHOD_COLOURS), label=label
        )
    base_style = {
        "trajectory": ("k", (0, (8, 3, 2, 3))),
        "trajectory+tolerance": ("0.45", (0, (2, 2))),
        "dtw": ("C3", (0, (8, 3, 2, 3))),
    }
    for name, v in res["variants"].items():
        if v["kind"] == "baseline":
            colour, style = base_style.get(name, ("k", (0, (2, 2))))
            ax.axhline(
                100 * v["accuracy"],
                color=colour,
                ls=style,
                lw=1.4,
                label=f"{name} ({_pct(v['accuracy'])} %)",
            )
    ax.axhline(100 / len(res["classes"]), color="0.7", lw=0.8, label="chance")
    ax.set_xlabel("primitives per gesture, k")
    ax.set_ylabel("accuracy, %")
    ax.set_xticks(ks)
    ax.set_title(f"{title}: {res['protocol']}")
    # under the axes: a legend inside would hide the low curves
    ax.legend(
        fontsize=7,
        ncol=2,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.13),
        handlelength=LEGEND_HANDLE,
        frameon=False,
    )
    ax.grid(alpha=0.3)
    if path is None:
        return fig
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return write_bytes_atomic(path, buf.getvalue())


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
    from .._pipeline import provenance

    res["provenance"] = provenance()
    # written once everything is computed, the json last: a run that fails or is killed
    # leaves the previous run's outputs (only recognition.png may already be new)
    write_bytes_atomic(out / "recognition.md", report_markdown(res, title, command).encode())
    write_bytes_atomic(out / "config.toml", recognition_toml(cfg, rcfg).encode())
    write_json_atomic(out / "recognition.json", res)
    return res
