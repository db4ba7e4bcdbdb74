"""The whole chain for an experiment: data -> repetitions -> statistics -> primitives ->
results. I/O and orchestration only; every number comes from the package's functions.

    read_repetitions(data, workdir, stats)    recordings / MSRC-12 / dataset -> Repetitions
    analyse(reps, stats, placement)           all gestures batched per variant -> Analysis
    results_dict(analysis, reps, output, ...) the results.json content

Each stage takes its own parameters (`_stages`: `DataParams`, `StatsParams`,
`PlacementParams`, `OutputParams`), resolved once from the config at the command's
entry (`stage_params`); `load_repetitions(cfg, ...)` is such an entry, for the callers
that hold a `Config`. Each variant's primitives are a `Variant`; a recording set is
read by `_recordings`.
"""

import dataclasses
import json
import math
import shutil
import subprocess
import time
import typing
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.monitoring as mon
import numpy as np

from ._config import Config
from ._criterion import reconstruct
from ._datasets import bvh_dataset, csv_dataset, msrc12_dataset
from ._errors import InputError
from ._files import Checkpoints, content_key, describe_input
from ._methods import Gradient, MethodName
from ._parallel import find_primitives_sharded
from ._primitives import find_primitives
from ._recordings import ManifestRow, read_manifest, recording_angles
from ._segment import segment_gestures, split_repetitions
from ._stages import (
    DataParams,
    OutputParams,
    PlacementParams,
    StatsParams,
    stage_params,
)
from ._stats import density_weights, trajectory_stats
from ._validate import Boundary
from ._version import __version__
from .io import load_dataset
from .kinematics import limb_periods
from .simulate import simulate_dataset


@dataclass
class Repetitions:
    """Resampled repetitions grouped by gesture.

    - `names`: `G` gesture names.
    - `x`: per gesture an array `(R_g, N, D)` degrees, `D = 4 x L`.
    - `subjects`: per gesture the subject of each repetition.
    - `sources`: per gesture where each repetition came from (file, frames).
    - `limbs`: the limb set of the `D` angles.
    - `skipped`: inputs that could not be used, `(path, reason)` each: a recording of a
      set, a file of a folder, a gesture with too few repetitions.
    - `members`: `(used, total, what)` for an input made of several recordings or
      files, e.g. `(2, 3, "recordings")`; None for one that is not (a saved dataset).
    - `notes`: `(path, note)` of members used with something missing, e.g. a recording
      shorter than its meta.json says (cut short: the frames it has are used).
    - `origin`: where they were read from (`describe_input`): the data ``source``
      actually used, the input's ``path`` and ``sha256``; None when unknown.
    """

    names: list[str]
    x: list[np.ndarray]
    subjects: list[list[str]]
    sources: list[list[str]]
    limbs: tuple[str, ...] = ("right_arm",)
    skipped: list[tuple[str, str]] = dataclasses.field(default_factory=list)
    members: tuple[int, int, str] | None = None
    notes: list[tuple[str, str]] = dataclasses.field(default_factory=list)
    origin: dict | None = None

    def usage(self) -> str:
        """``"2 of 3 recordings used"``, or "" when there are no members."""
        if self.members is None:
            return ""
        used, total, what = self.members
        return f"{used} of {total} {what} used"


def describe_error(err: BaseException) -> str:
    """One line for an error met reading one input: the package's own errors as they
    are, anything else with its type (a corrupt file can raise nearly anything)."""
    if isinstance(err, InputError):
        return str(err)
    if isinstance(err, OSError) and err.strerror:
        where = f"{err.filename}: " if err.filename else ""
        return f"{where}cannot read ({err.strerror})"
    text = " ".join(str(err).split()) or "no message"
    return f"unreadable ({type(err).__name__}: {text})"


def _label_segments(
    found: np.ndarray, rows: list[ManifestRow]
) -> list[tuple[ManifestRow, int, int]]:
    """Match found segments to one recording's manifest rows: by overlap where the rows
    give frames, else every segment takes the recording's one gesture."""
    framed = [r.start is not None for r in rows]
    if any(framed):
        if not all(framed):
            raise InputError(
                f"{rows[0].source}: some manifest rows give start/stop frames and some "
                "do not; expected frames in every row of a recording or in none"
            )
        truth = np.array([[r.start, r.stop] for r in rows])
        out = []
        for s, e in found:
            inter = np.clip(np.minimum(e, truth[:, 1]) - np.maximum(s, truth[:, 0]), 0, None)
            j = int(np.argmax(inter))
            if inter[j] > 0:
                out.append((rows[j], int(s), int(e)))
        return out
    gestures = {r.gesture for r in rows}
    if len(gestures) != 1:
        raise InputError(
            f"{rows[0].source}: several gestures in one recording need "
            "start/stop frames in the manifest"
        )
    return [(rows[0], int(s), int(e)) for s, e in found]


def reps_from_dataset_object(ds) -> Repetitions:
    """`Repetitions` from a `gesture_prims.io.Dataset` (loaded or built in memory)."""
    names = [str(n) for n in ds.names]
    rows = {
        name: sorted((r for r in ds.manifest if r.gesture == name), key=lambda r: r.index)
        for name in names
    }
    x = [np.asarray(ds.repetitions(g)) for g in range(len(names))]
    subjects = [
        [r.subject or "?" for r in rows[n]] or ["?"] * len(x[g]) for g, n in enumerate(names)
    ]
    sources = [
        [f"{r.source}[{r.start}:{r.stop}]" for r in rows[n]] or [""] * len(x[g])
        for g, n in enumerate(names)
    ]
    skipped = [(str(s.path), s.reason) for s in ds.skipped]
    members = None
    if ds.meta.get("extra", {}).get("source") in ("MSRC-12", "BVH", "CSV") or ds.skipped:
        used = len({r.source for r in ds.manifest})
        members = (used, used + len({p for p, _ in skipped}), "files")
    return Repetitions(names, x, subjects, sources, ds.limbs, skipped, members)


def min_repetitions(stats: StatsParams | None, d: int) -> int:
    """The fewest repetitions a gesture of `d` angles needs under `stats`: `d + 1` for the
    ``"det"`` density (a full-rank covariance; fewer give a determinant of 0 and a density
    set by eps alone), unless `stats.allow_singular`; 2 otherwise (ddof = 1), and 2 for
    `stats` None."""
    if stats is None or stats.allow_singular or "det" not in stats.densities:
        return 2
    return d + 1


def _too_few(r: int, d: int, need: int) -> str:
    if need <= 2:
        return f"{r} repetition(s); at least 2 are needed for a covariance"
    return (
        f'{r} repetition(s) of {d} angles; the "det" density needs at least {need} '
        "(fewer give a singular covariance, whose density is set by eps alone); "
        "primitives.allow_singular = true uses them anyway"
    )


def drop_unusable(reps: Repetitions, stats: StatsParams | None = None) -> Repetitions:
    """`reps` without the gestures of too few repetitions, each named in `skipped` (e.g.
    one MSRC-12 subject who did a gesture once): fewer than 2 (no covariance), or, with
    `stats`, fewer than `min_repetitions(stats, D)` (the ``"det"`` density's `D + 1`)."""
    d = reps.x[0].shape[-1] if reps.x else 0
    need = min_repetitions(stats, d)
    keep = [g for g, x in enumerate(reps.x) if x.shape[0] >= need]
    skipped = reps.skipped + [
        (f"gesture {name!r}", _too_few(x.shape[0], d, need))
        for name, x in zip(reps.names, reps.x, strict=True)
        if x.shape[0] < need
    ]
    if not keep:
        why = f" ({skipped[-1][0]}: {skipped[-1][1]})" if skipped else ""
        raise InputError(f"no gesture has {need} or more repetitions (of {len(reps.names)}){why}")
    return dataclasses.replace(
        reps,
        names=[reps.names[g] for g in keep],
        x=[reps.x[g] for g in keep],
        subjects=[reps.subjects[g] for g in keep],
        sources=[reps.sources[g] for g in keep],
        skipped=skipped,
    )


def _cut_short(folder: Path) -> str:
    """A note when a recording's raw.bin holds fewer bytes than its finished meta.json
    records, else ""."""
    try:
        meta = json.loads((folder / "meta.json").read_text())
        expected = int(meta["n_bytes"])
        size = (folder / "raw.bin").stat().st_size
    except (OSError, ValueError, KeyError, TypeError):
        return ""
    if size >= expected:
        return ""
    return (
        f"raw.bin holds {size} of the {expected} bytes meta.json records (cut short); "
        f"the frames it holds are used"
    )


def _recording_repetitions(folder: Path, source: str, rows: list[ManifestRow], data: DataParams):
    """The labelled, resampled repetitions of one recording of a set: `(row, start,
    stop, x)` each."""
    times, angles = recording_angles(folder / source, min_frames=10)
    found = segment_gestures(times, angles, data.segmentation)
    labelled = _label_segments(found, rows)
    if not labelled:
        raise InputError(
            f"{folder / source}: no gesture segment matches the manifest's rows "
            f"({len(found)} segment(s) found)"
        )
    segs = np.array([[s, e] for _, s, e in labelled])
    x, _ = split_repetitions(
        times, angles, segs, n=data.n, spacing=data.spacing, boundary=data.boundary
    )
    return [(row, s, e, rep) for (row, s, e), rep in zip(labelled, x, strict=True)]


def reps_from_recordings(folder: Path, data: DataParams) -> Repetitions:
    """Every recording named in `folder/manifest.csv`: angles, segments, labels (by
    overlap with the manifest's frames where it has them), resampled.

    A recording that cannot be used (missing, corrupt, empty, no gesture found) is named
    in `skipped` with the reason and the others are used (`members` says how many);
    `InputError` only when the manifest is unusable or no recording is."""
    if data.limbs != ("right_arm",):
        raise InputError(
            f"{folder}: FASTRAK recordings hold one arm (torso, shoulder, elbow, "
            f'wrist); expected dataset.limbs = ["right_arm"], got '
            f"{list(data.limbs)}"
        )
    by_source: dict[str, list[ManifestRow]] = {}
    for row in read_manifest(folder):
        by_source.setdefault(row.source, []).append(row)
    groups: dict[str, tuple[list, list, list]] = {}
    skipped: list[tuple[str, str]] = []
    notes: list[tuple[str, str]] = []
    for source, source_rows in by_source.items():
        try:
            found = _recording_repetitions(folder, source, source_rows, data)
        except Exception as err:  # noqa: BLE001 - one recording never stops the set
            why = describe_error(err).replace(f"{folder / source}: ", "")
            skipped.append((str(folder / source), why))
            continue
        if note := _cut_short(folder / source):
            notes.append((str(folder / source), note))
        for row, s, e, rep in found:
            xs, subjects, sources = groups.setdefault(row.gesture, ([], [], []))
            xs.append(rep)
            subjects.append(row.subject)
            sources.append(f"{source}[{s}:{e}]")
    if not groups:
        why = f" ({skipped[0][0]}: {skipped[0][1]})" if skipped else ""
        raise InputError(
            f"{folder}: none of the {len(by_source)} recording(s) in "
            f"manifest.csv could be used{why}"
        )
    names = list(groups)
    used = len(by_source) - len(skipped)
    return Repetitions(
        names,
        [np.stack(groups[n][0]) for n in names],
        [groups[n][1] for n in names],
        [groups[n][2] for n in names],
        skipped=skipped,
        members=(used, len(by_source), "recordings"),
        notes=notes,
    )


def reps_from_msrc12(folder: Path, data: DataParams) -> Repetitions:
    """MSRC-12 recordings, one gesture per MSRC gesture id (and subject, with
    `per_subject`), only the gesture ids of `gestures` (all when empty), bad files
    skipped and named (`msrc12_dataset`)."""
    return reps_from_dataset_object(
        msrc12_dataset(
            folder,
            n=data.n,
            limbs=data.limbs,
            spacing=data.spacing,
            params=data.segmentation,
            per_subject=data.per_subject,
            gesture=list(data.gestures) or None,
            segmentation=data.cut,
        )
    )


def reps_from_bvh(path: Path, data: DataParams) -> Repetitions:
    """BVH motion capture (`bvh_dataset`): a folder with a manifest, or one file."""
    return reps_from_dataset_object(
        bvh_dataset(
            path, n=data.n, limbs=data.limbs, spacing=data.spacing, params=data.segmentation
        )
    )


def reps_from_csv(folder: Path, data: DataParams) -> Repetitions:
    """A folder of CSV angle files with its manifest (`csv_dataset`), the config's
    limbs, bad files skipped and named."""
    return reps_from_dataset_object(
        csv_dataset(
            folder,
            n=data.n,
            limbs=data.limbs,
            spacing=data.spacing,
            params=data.segmentation,
            skip_bad=True,
        )
    )


def reps_from_dataset(folder: Path) -> Repetitions:
    return reps_from_dataset_object(load_dataset(folder))


def load_repetitions(cfg: Config, workdir: Path, density_rule: bool = True) -> Repetitions:
    """The config's dataset as resampled repetitions: an entry for the callers that hold
    a `Config`, resolved here once (`stage_params`) and read by `read_repetitions`, with
    the density rule of the config's statistics where `density_rule`, else 2 or more
    repetitions a gesture."""
    params = stage_params(cfg)
    return read_repetitions(params.data, workdir, params.stats if density_rule else None)


def read_repetitions(
    data: DataParams, workdir: Path, stats: StatsParams | None = None
) -> Repetitions:
    """The data stage: `data`'s input as resampled repetitions; the simulated one is
    written to `workdir/data` first (recordings in the recorder's format, the whole chain
    runs).

    Recordings and files that cannot be used, and gestures of too few repetitions (fewer
    than 2, or with `stats` fewer than its densities need, `min_repetitions`), are named
    in `skipped` and left out. Their `origin` names the input (`describe_input`)."""
    reps = _load_repetitions(data, workdir)
    # the simulated source is written to workdir/data; every other has its path (checked
    # by `_load_repetitions`)
    path = workdir / "data" if data.path is None else data.path
    reps = dataclasses.replace(reps, origin=describe_input(data.source, path))
    return drop_unusable(reps, stats)


def _simulate_whole(data: Path, simulate: Callable[[Path], object]) -> None:
    """`simulate(folder)` into a fresh ``.data.partial`` beside `data`, then renamed to
    `data`: a run interrupted or failing while simulating leaves no half dataset that
    the next run would refuse (the partial folder is removed; one left by a kill, or a
    `data` left half made by an older version, holding only the simulator's recordings/
    and truth/ and no manifest.csv, is removed first)."""
    partial = data.with_name(".data.partial")
    shutil.rmtree(partial, ignore_errors=True)
    if data.is_dir() and {p.name for p in data.iterdir()} <= {"recordings", "truth"}:
        shutil.rmtree(data)
    try:
        simulate(partial)
    except BaseException:  # Ctrl-C included: nothing half made is left
        shutil.rmtree(partial, ignore_errors=True)
        raise
    partial.rename(data)


def _load_repetitions(data: DataParams, workdir: Path) -> Repetitions:
    if data.source == "simulated":
        simulated = workdir / "data"
        if not (simulated / "manifest.csv").exists():
            _simulate_whole(
                simulated,
                lambda folder: simulate_dataset(
                    folder, subjects=data.subjects, reps=data.reps, seed=data.seed, rate=data.rate
                ),
            )
        return reps_from_recordings(simulated, data)
    path = data.path
    if path is None:
        raise InputError(f"dataset.path: source {data.source!r} needs a path")
    if data.source == "bvh" and path.is_file():
        return reps_from_bvh(path, data)
    if not path.is_dir():
        raise InputError(f"dataset.path: {path} is not a folder")
    if data.source == "bvh":
        return reps_from_bvh(path, data)
    if data.source == "recordings":
        return reps_from_recordings(path, data)
    if data.source == "msrc12":
        return reps_from_msrc12(path, data)
    return reps_from_dataset(path)


GESTURE_FIELDS = ("error_curve", "rms", "times_per_k", "n_used", "kept_start")


@dataclass(frozen=True)
class Variant:
    """One variant's primitives (a method with a density kind) for every gesture; the
    arrays have the gesture axis first.

    - `method`, `density`: e.g. ``"local"``, ``"det"``.
    - `error_curve`: `(G, K+1)` the criterion E for k = 0..K (NaN where not computed).
    - `rms`: `(G, K+1)` RMS reconstruction error, degrees (`rms_curve`).
    - `times_per_k`: `(G, K, K)` the primitive times in (0, 1) of the set of k, row
      `k - 1`, columns `:k` (NaN after).
    - `n_used`: `(G,)` the largest k placed; `kept_start`: `(G, K)`, whether the set of
      k keeps the start point (`Primitives.kept_start`).
    - `seconds`: wall seconds placing them, `compile_seconds` of it tracing and
      compiling (`CompileClock`), `run_seconds` the rest; `compilations`: XLA
      compilations met.
    """

    method: str
    density: str
    error_curve: np.ndarray
    rms: np.ndarray
    times_per_k: np.ndarray
    n_used: np.ndarray
    kept_start: np.ndarray
    seconds: float = 0.0
    compile_seconds: float = 0.0
    run_seconds: float = 0.0
    compilations: int = 0

    def gestures(self, lo: int, hi: int) -> "Variant":
        """The same variant for gestures `lo:hi` only (the timings are the batch's)."""
        return dataclasses.replace(self, **{f: getattr(self, f)[lo:hi] for f in GESTURE_FIELDS})


@dataclass
class Analysis:
    """Everything `analyse` computed; arrays have the gesture axis first.

    - `mean` `(G, N, D)`, `var` `(G, N, D)` (per-angle variance), `beta` per density
      kind `(G, N, D)`;
    - `limbs`: the limb set of the `D = 4 x L` angles;
    - `variants`: name ``"method/density"`` -> its `Variant`;
    - `seconds`: wall seconds of the ``"statistics"`` and the ``"primitives"``.
    """

    names: list[str]
    counts: list[int]
    mean: np.ndarray
    var: np.ndarray
    beta: dict[str, np.ndarray]
    variants: dict[str, Variant]
    seconds: dict[str, float]
    limbs: tuple[str, ...] = ("right_arm",)

    def gestures(self, lo: int, hi: int, names: list[str] | None = None) -> "Analysis":
        """The analysis of gestures `lo:hi` only, named `names` (default: theirs)."""
        return Analysis(
            self.names[lo:hi] if names is None else names,
            self.counts[lo:hi],
            self.mean[lo:hi],
            self.var[lo:hi],
            {k: b[lo:hi] for k, b in self.beta.items()},
            {k: v.gestures(lo, hi) for k, v in self.variants.items()},
            self.seconds,
            self.limbs,
        )


def _stats(reps: Repetitions, stats: StatsParams):
    """The statistics stage: mean `(G, N, D)` and covariance `(G, N, D, D)` of every
    gesture (degrees, squared degrees), each repetition's periodic angles shifted by
    whole turns (`trajectory_stats`); too few repetitions for `stats`
    (`min_repetitions`) an `InputError` naming the gesture."""
    period = limb_periods(reps.limbs)
    need = min_repetitions(stats, reps.x[0].shape[-1])
    for name, x in zip(reps.names, reps.x, strict=True):
        if x.shape[0] < need:
            raise InputError(f"gesture {name!r}: {_too_few(x.shape[0], x.shape[-1], need)}")
    means, covs = [], []
    for x in reps.x:
        # the det density's rank rule is checked above: a singular covariance is only
        # passed on where the config allows it or no density uses the determinant
        # NumPy in, as the core accepts ; cast for the Array annotation
        st = trajectory_stats(typing.cast(jax.Array, x), period=period, allow_singular=True)
        means.append(np.asarray(st.mean))
        covs.append(np.asarray(st.cov))
    return np.stack(means), np.stack(covs)


def rms_curve(mean: np.ndarray, times_per_k: np.ndarray, boundary: Boundary) -> np.ndarray:
    """RMS reconstruction error, degrees, for k = 0..K: `(G, K + 1)`, in one batched call
    (`mean` `(G, N, D)` degrees, `times_per_k` `(G, K, K)` as `Variant`'s)."""
    g, k, _ = times_per_k.shape
    times = np.concatenate([np.full((g, 1, k), np.nan), times_per_k], axis=1)  # k = 0 first
    rep = np.repeat(mean[:, None], k + 1, axis=1).reshape(g * (k + 1), *mean.shape[1:])
    recon = np.asarray(reconstruct(rep, times.reshape(g * (k + 1), k), boundary))
    err = (rep - recon).reshape(g, k + 1, -1)
    return np.sqrt(np.mean(err**2, axis=-1))


COMPILE_EVENTS = (
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)


class CompileClock:
    """Seconds spent compiling inside a `with` block: tracing, lowering to MLIR and XLA
    compilation (or loading from the persistent cache), as JAX reports them
    (`jax.monitoring` time spans of `COMPILE_EVENTS`). Nested spans (a jit traced inside
    another's trace) count once: `seconds` is the length of the union of the spans.
    `count` is the number of XLA compilations (backend compile events). Measures what
    the work did anyway: nothing is run twice. A JAX without time spans gives durations
    only: then lowering and XLA compilation are summed (tracing, which can nest, left
    out)."""

    def __init__(self):
        self.spans: list[tuple[float, float]] = []
        self.count = 0
        self._spans_api = False
        self._open = False

    def _listen(self, event: str, start_time: float, end_time: float, **_) -> None:
        if self._open and event in COMPILE_EVENTS:
            self.spans.append((start_time, end_time))
            self.count += event == COMPILE_EVENTS[-1]

    def _listen_duration(self, event: str, duration_secs: float, **_) -> None:
        # a JAX without time spans: durations only; the trace event is left out there,
        # as it can nest (a jit traced inside another's trace)
        if self._open and event in COMPILE_EVENTS[1:]:
            end = (self.spans[-1][1] if self.spans else 0.0) + duration_secs
            self.spans.append((end - duration_secs, end))
            self.count += event == COMPILE_EVENTS[-1]

    def __enter__(self):
        self._spans_api = hasattr(mon, "register_event_time_span_listener")
        self._open = True
        if self._spans_api:
            mon.register_event_time_span_listener(self._listen)
        else:
            mon.register_event_duration_secs_listener(self._listen_duration)
        return self

    def __exit__(self, *exc):
        self._open = False  # records nothing more, even where it cannot be unregistered
        if self._spans_api:
            mon.unregister_event_time_span_listener(self._listen)
        elif hasattr(mon, "unregister_event_duration_listener"):
            mon.unregister_event_duration_listener(self._listen_duration)
        return False

    @property
    def seconds(self) -> float:
        total, reach = 0.0, -math.inf
        for start, end in sorted(self.spans):
            if end > reach:
                total += end - max(start, reach)
                reach = end
        return total


def running_best(curve) -> tuple[np.ndarray, np.ndarray]:
    """The best set with at most k primitives: for an error curve `curve` `(..., K+1)`
    (k = 0..K; NaN where not computed) the running minimum over k' <= k and the k' it
    comes from (the smallest such k'; -1 where every value so far is NaN). The
    greedy/local sets for k and k+1 are not nested optima, so the curve itself may rise.

    **Returns:** `(best (..., K+1), k_from (..., K+1) int)`."""
    c = np.asarray(curve, dtype=float)
    best = np.fmin.accumulate(c, axis=-1)
    ks = np.arange(c.shape[-1])
    # hit[..., k, k']: k' <= k holds the running minimum at k; the first one is taken
    hit = (c[..., None, :] == best[..., :, None]) & (ks[None, :] <= ks[:, None])
    k_from = np.where(np.isnan(best), -1, np.argmax(hit, axis=-1))
    return best, k_from.astype(int)


PLACEMENT_FIELDS = ("error_curve", "times_per_k", "n_used", "kept_start")


def placement_key(settings: dict, mean: np.ndarray, beta: np.ndarray) -> str:
    """The `content_key` of one gesture's placement: the package version, the float
    mode, the placement `settings` and the gesture's mean `(N, D)` and density `(N, D)`."""
    return content_key(
        "placement",
        __version__,
        bool(jax.config.read("jax_enable_x64")),
        settings,
        np.asarray(mean, np.float64),
        np.asarray(beta, np.float64),
    )


def _placement_settings(method: MethodName, kind: str, k: int, placement: PlacementParams):
    """Every setting one variant's placement reads, as `placement_key` keys it."""
    settings = {
        "method": method,
        "density": kind,
        "k": k,
        "boundary": placement.boundary,
        "weights": list(placement.weights),
        "threshold": placement.threshold,
    }
    if method == "gradient":
        settings.update(solver=placement.solver, n_starts=placement.n_starts)
    return settings


def _how(method: MethodName, placement: PlacementParams) -> Gradient | MethodName:
    """The `find_primitives` method of `method`: the gradient one with `placement`'s
    solver and starts, the others by name."""
    if method == "gradient":
        return Gradient(solver=placement.solver, n_starts=placement.n_starts)
    return method


def _progress_label(name: str, placed: int, total: int) -> str:
    """What `analyse`'s `progress` says of a variant that placed `placed` of `total`
    gestures (the others kept from checkpoints)."""
    if placed == total:
        return name
    if not placed:
        return f"{name} (up to date)"
    return f"{name} ({placed} of {total} gestures placed, the others kept)"


def analyse(
    reps: Repetitions,
    stats: StatsParams,
    placement: PlacementParams,
    progress: Callable[[str, float], None] | None = None,
    checkpoints: Checkpoints | None = None,
) -> Analysis:
    """The statistics and placement stages: statistics and every variant's primitives,
    all gestures batched per call.

    The variants are `placement.plan`'s (`_config.variant_plan`): every method of
    ``primitives.methods`` (``"exhaustive"`` included, up to k_max) per density kind,
    then the exhaustive optimum up to ``primitives.exhaustive_k`` where the methods have
    no exhaustive.

    A gesture of too few repetitions for `stats` (`min_repetitions`) is an `InputError`
    naming it and its count; `stats.allow_singular` accepts 2 or more. `progress`, if
    given, is called after each variant with its name ("greedy/none", ...;
    "greedy/none (up to date)" when `checkpoints` had every gesture) and its seconds.

    `checkpoints`, if given, keeps each (variant, gesture)'s primitives as soon as its
    variant is computed, keyed by the gesture's mean and density and every setting the
    placement reads (`placement_key`); a gesture found there is not placed again. A
    resumed run (killed, or with an input fixed) so places only what it lacks: the
    variants not reached and the gestures whose data changed. A variant's seconds are
    those of the gestures it placed (0 when none), split into `compile_seconds` (tracing
    and XLA compilation met on the way, `CompileClock`: the first call of a shape) and
    `run_seconds` (the rest); the two sum to `seconds`."""
    t0 = time.perf_counter()
    if not reps.x:
        raise InputError("repetitions: expected at least one gesture, got none")
    mean, cov = _stats(reps, stats)
    seconds = {"statistics": time.perf_counter() - t0}
    var = np.diagonal(cov, axis1=-2, axis2=-1)
    beta, variants = {}, {}
    for method, kind, k in placement.plan:
        if kind not in beta:
            # NumPy `cov` is what the core accepts, cast for its Array annotation
            beta[kind] = np.asarray(density_weights(typing.cast(jax.Array, cov), kind))
        start = time.perf_counter()
        name = f"{method}/{kind}"
        settings = _placement_settings(method, kind, k, placement)
        keys = [placement_key(settings, mean[g], beta[kind][g]) for g in range(len(mean))]
        units = [f"{name} {g}" for g in reps.names]
        found = [
            checkpoints.load(u, key) if checkpoints is not None else None
            for u, key in zip(units, keys, strict=True)
        ]
        todo = [g for g, f in enumerate(found) if f is None]
        clock = CompileClock()  # 0 seconds, 0 compilations where nothing is placed
        if todo:
            # with several local devices the gestures are split over them (same numbers);
            # the exhaustive search runs its subset loop on the host and stays on one device
            solve = (
                find_primitives_sharded
                if jax.local_device_count() > 1 and method != "exhaustive"
                else find_primitives
            )
            with clock:
                res = solve(
                    typing.cast(jax.Array, mean[todo]),  # NumPy, as the core accepts
                    beta[kind][todo],
                    n_primitives=k,
                    method=_how(method, placement),
                    boundary=placement.boundary,
                    weights=placement.weights or None,
                    threshold=placement.threshold,
                )
                jax.block_until_ready(res)
            for i, g in enumerate(todo):
                found[g] = arrays = {f: np.asarray(getattr(res, f))[i] for f in PLACEMENT_FIELDS}
                if checkpoints is not None:
                    checkpoints.save(units[g], keys[g], arrays)
        placed = {f: np.stack([u[f] for u in found if u is not None]) for f in PLACEMENT_FIELDS}
        elapsed = time.perf_counter() - start if todo else 0.0
        compiled = min(clock.seconds, elapsed)
        variants[name] = Variant(
            method,
            kind,
            error_curve=placed["error_curve"],
            rms=rms_curve(mean, placed["times_per_k"], placement.boundary),
            times_per_k=placed["times_per_k"],
            n_used=placed["n_used"],
            kept_start=placed["kept_start"],
            seconds=elapsed,
            compile_seconds=compiled,
            run_seconds=elapsed - compiled,
            compilations=clock.count,
        )
        if progress is not None:
            progress(_progress_label(name, len(todo), len(mean)), elapsed)
    seconds["primitives"] = time.perf_counter() - t0 - seconds["statistics"]
    return Analysis(
        reps.names,
        [x.shape[0] for x in reps.x],
        mean,
        var,
        beta,
        variants,
        seconds,
        tuple(reps.limbs),
    )


def provenance() -> dict:
    """Package version, git commit, jax version and devices."""
    try:
        commit = (
            subprocess.run(
                ["git", "rev-parse", "HEAD"],
                capture_output=True,
                text=True,
                timeout=5,
                cwd=Path(__file__).parent,
            ).stdout.strip()
            or None
        )
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {
        "package_version": __version__,
        "git_commit": commit,
        "jax_version": jax.__version__,
        "jax_backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "x64": bool(jax.config.read("jax_enable_x64")),
    }


def provenance_line(output: OutputParams, origin: dict | None) -> str:
    """The report's line naming the config file and the input (`describe_input`; None:
    the dataset source only)."""
    config = f"Config: `{output.config}`"
    if origin is None:
        return f"{config}; dataset source `{output.dataset_source}`"
    return (
        f"{config}; data source `{origin['source']}`, input `{origin['path']}` "
        f"(SHA-256 `{origin['sha256']}`)"
    )


def _list(a) -> list:
    return np.asarray(a, dtype=float).tolist()


def results_dict(analysis: Analysis, reps: Repetitions, output: OutputParams, wall: dict) -> dict:
    """The output stage's results.json content (schema version 1); ``config`` is the
    config file (or ``"defaults"``, `output.config`), ``data`` the input read
    (`Repetitions.origin`: source, path, sha256), ``primitives_config`` the config's
    ``[primitives]`` table; `wall` the wall seconds of each step."""
    gestures = []
    for g, name in enumerate(analysis.names):
        entry = {
            "name": name,
            "repetitions": analysis.counts[g],
            "subjects": sorted(set(reps.subjects[g])),
            "variants": {},
        }
        for vname, v in analysis.variants.items():
            k = v.times_per_k.shape[1]
            best_e, from_e = running_best(v.error_curve[g])
            best_r, from_r = running_best(v.rms[g])
            entry["variants"][vname] = {
                "error_curve": _list(v.error_curve[g]),
                "rms_degrees": _list(v.rms[g]),
                # the best set with at most k primitives (the curve may rise with k)
                "error_curve_best_at_most_k": _list(best_e),
                "error_curve_best_from_k": from_e.tolist(),
                "rms_degrees_best_at_most_k": _list(best_r),
                "rms_degrees_best_from_k": from_r.tolist(),
                "primitive_times": [_list(v.times_per_k[g, i, : i + 1]) for i in range(k)],
                "n_used": int(v.n_used[g]),
            }
        gestures.append(entry)
    return {
        "schema": "gesture-prims results v1",
        "config": output.config,
        "data": reps.origin,
        "measure": {
            "error_curve": "E, the density-weighted criterion summed over samples "
            "(its units depend on the density kind)",
            "*_best_at_most_k": "the running minimum over k' <= k of the curve: the "
            "best set with at most k primitives; *_best_from_k: that k'",
            "compile_seconds": "tracing and XLA compilation met while placing "
            "(first call of each shape); run_seconds the rest; they sum to seconds",
            "rms_degrees": "RMS over samples and angles of mean minus reconstruction, "
            "degrees: one measure for every variant",
        },
        "N": int(analysis.mean.shape[1]),
        "limbs": list(analysis.limbs),
        "skipped": [{"input": path, "reason": why} for path, why in reps.skipped],
        "members": (
            None
            if reps.members is None
            else dict(zip(("used", "total", "what"), reps.members, strict=True))
        ),
        "notes": [{"input": path, "note": note} for path, note in reps.notes],
        "variants": {
            k: {
                "method": v.method,
                "density": v.density,
                "seconds": v.seconds,
                "compile_seconds": v.compile_seconds,
                "run_seconds": v.run_seconds,
                "compilations": v.compilations,
            }
            for k, v in analysis.variants.items()
        },
        "gestures": gestures,
        "provenance": {**provenance(), "wall_seconds": wall},
        "primitives_config": dict(output.primitives_table),
    }
