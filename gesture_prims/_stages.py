"""The config resolved once, at a command's entry, into the typed parameters of each
stage of the chain:

    stage_params(cfg) -> StageParams(data, stats, placement, output)

    data        DataParams       inputs -> segmented, resampled repetitions
    stats       StatsParams      repetitions -> mean, covariance, densities
    placement   PlacementParams  mean, densities -> every variant's primitives
    output      OutputParams     analysis -> results.json, report.md, figures

The entries (`gesture-prims run`'s `run_experiment`, `reprocess`, `load_repetitions`)
call `stage_params` once; every stage below them receives its own record only, never
the `Config`, so the data flows down the stages and no stage reads another's settings.
The records are frozen: a stage cannot change what the next one reads.
"""

import dataclasses
import math
import typing
from dataclasses import dataclass
from pathlib import Path

from ._config import Config, resolve_path, variant_plan
from ._methods import MethodName, SolverName
from ._resample import Spacing
from ._segment import SegmentParams
from ._stats import DensityKind
from ._validate import Boundary


@dataclass(frozen=True)
class DataParams:
    """The data stage's parameters: how the inputs become resampled repetitions.

    - `segmentation`: the `SegmentParams` of `segment_gestures` (the config's
      ``[segmentation]`` over the defaults).
    - `n`, `spacing`, `boundary`: the resampling (``[resampling]``): samples per
      repetition, ``"time"`` or ``"arclength"``, the spline's end condition.
    - `limbs`: the limb set of the angles (``dataset.limbs``).
    - `per_subject`, `gestures`, `cut`: MSRC-12 only: one gesture per gesture id and
      subject, the gesture ids kept (all when empty), and how recordings are cut
      (``dataset.segmentation``: ``"motion"`` or ``"tags"``).
    - `source`, `path`: the input (``dataset.source``; ``dataset.path`` resolved
      against the config file's folder, None for the simulated source).
    - `subjects`, `reps`, `seed`, `rate`: the simulated source's subjects, repetitions
      per gesture and subject, seed and frame rate (Hz).
    """

    segmentation: SegmentParams
    n: int = 100
    spacing: Spacing = "time"
    boundary: Boundary = "not-a-knot"
    limbs: tuple[str, ...] = ("right_arm",)
    per_subject: bool = False
    gestures: tuple[int, ...] = ()
    cut: str = "motion"
    source: str = "simulated"
    path: Path | None = None
    subjects: int = 3
    reps: int = 10
    seed: int = 0
    rate: float = 25.0


@dataclass(frozen=True)
class StatsParams:
    """The statistics stage's parameters: which gestures have enough repetitions.

    - `densities`: the density kinds the placement uses (``primitives.densities``);
      ``"det"`` needs a full-rank covariance, `D + 1` repetitions of `D` angles.
    - `allow_singular`: accept 2 or more repetitions anyway (``primitives.
      allow_singular``): a singular covariance, its det density set by eps alone.
    """

    densities: tuple[DensityKind, ...] = ("none", "det")
    allow_singular: bool = False


@dataclass(frozen=True)
class PlacementParams:
    """The placement stage's parameters (``[primitives]``).

    - `plan`: the variants placed, in order, `(method, density, k)` each
      (`_config.variant_plan`: every method per density kind up to k_max, then the
      exhaustive optimum up to ``exhaustive_k``).
    - `boundary`: the reconstruction spline's end condition.
    - `weights`: one per angle summing to 1; empty for `1/D` each.
    - `threshold`: stop at the first k whose E is below it; None: place every k
      (the config's NaN).
    - `solver`, `n_starts`: the gradient method's optimistix solver and starts per k.
    """

    plan: tuple[tuple[MethodName, DensityKind, int], ...]
    boundary: Boundary = "natural"
    weights: tuple[float, ...] = ()
    threshold: float | None = None
    solver: SolverName = "levenberg-marquardt"
    n_starts: int = 8


@dataclass(frozen=True)
class OutputParams:
    """The output stage's parameters: what results.json, report.md and the figures say.

    - `config`: the config file's path, ``"defaults"`` without one.
    - `dataset_source`: ``dataset.source``, named where the input is unknown.
    - `primitives_table`: the ``[primitives]`` table, `(key, value)` in order, as
      results.json's ``primitives_config`` records it.
    - `k_max`, `densities`, `boundary`: the placement's largest k, its density kinds
      and its spline's end condition, as the tables and figures show them.
    - `figures`, `figure_gesture`, `figure_k`: ``[output]``: draw the figures, the
      gesture of Figs. 5 and 6 and their primitive counts.
    - `limbs`: the limb set of the angles, for the figures' labels and poses.
    """

    config: str = "defaults"
    dataset_source: str = "simulated"
    primitives_table: tuple[tuple[str, typing.Any], ...] = ()
    k_max: int = 10
    densities: tuple[DensityKind, ...] = ("none", "det")
    boundary: Boundary = "natural"
    figures: bool = True
    figure_gesture: str = "move_left"
    figure_k: tuple[int, ...] = (2, 4, 8)
    limbs: tuple[str, ...] = ("right_arm",)


class StageParams(typing.NamedTuple):
    """Every stage's parameters, resolved from one `Config` (`stage_params`)."""

    data: DataParams
    stats: StatsParams
    placement: PlacementParams
    output: OutputParams


def data_params(cfg: Config) -> DataParams:
    """The `DataParams` of `cfg` (checked: its choices are the `Literal` types')."""
    r, d = cfg.resampling, cfg.dataset
    return DataParams(
        SegmentParams(**cfg.segmentation),
        n=r.n,
        spacing=typing.cast(Spacing, r.spacing),
        boundary=typing.cast(Boundary, r.boundary),
        limbs=tuple(d.limbs),
        per_subject=d.per_subject,
        gestures=tuple(d.gestures),
        cut=d.segmentation,
        source=d.source,
        path=None if d.source == "simulated" else resolve_path(cfg, d.path),
        subjects=d.subjects,
        reps=d.reps,
        seed=d.seed,
        rate=d.rate,
    )


def stage_params(cfg: Config) -> StageParams:
    """Every stage's parameters of `cfg`: read from it here only, once per command.

    `cfg` has been checked (`check_config`), so its choices are those of the
    `Literal` types the records carry."""
    p, o = cfg.primitives, cfg.output
    # the choices were checked against DENSITIES, METHODS, BOUNDARIES and SOLVERS when
    # the config was read: the casts name the Literal types they belong to
    densities = typing.cast(tuple[DensityKind, ...], tuple(p.densities))
    boundary = typing.cast(Boundary, p.boundary)
    plan = typing.cast(tuple[tuple[MethodName, DensityKind, int], ...], tuple(variant_plan(cfg)))
    return StageParams(
        data=data_params(cfg),
        stats=StatsParams(densities=densities, allow_singular=p.allow_singular),
        placement=PlacementParams(
            plan=plan,
            boundary=boundary,
            weights=tuple(p.weights),
            threshold=None if math.isnan(p.threshold) else p.threshold,
            solver=typing.cast(SolverName, p.solver),
            n_starts=p.n_starts,
        ),
        output=OutputParams(
            config=cfg.source_file or "defaults",
            dataset_source=cfg.dataset.source,
            primitives_table=tuple(dataclasses.asdict(p).items()),
            k_max=p.k_max,
            densities=densities,
            boundary=boundary,
            figures=o.figures,
            figure_gesture=o.figure_gesture,
            figure_k=tuple(o.figure_k),
            limbs=tuple(cfg.dataset.limbs),
        ),
    )
