"""The pipeline's typed records: each stage's parameters resolved once from a config
(`_stages.stage_params`: `DataParams`, `StatsParams`, `PlacementParams`, `OutputParams`),
no stage below a command's entry taking the config, and each variant's primitives
(`Variant`) sliced by gesture."""

import dataclasses
import inspect
import math
import typing

import numpy as np
import pytest

from gesture_prims import (
    _cli,
    _config,
    _figures,
    _pipeline,
    _poses_figure,
    _reprocess,
    _run,
    _stages,
)
from gesture_prims._config import Config, apply_overrides, load_config, variant_plan
from gesture_prims._pipeline import Analysis, Variant
from gesture_prims._segment import SegmentParams
from gesture_prims._stages import (
    DataParams,
    OutputParams,
    PlacementParams,
    StageParams,
    StatsParams,
    data_params,
    stage_params,
)


def test_data_params_read_every_setting_of_the_data_stage():
    cfg = Config()
    cfg = dataclasses.replace(
        cfg,
        segmentation={"start_speed": 50.0, "min_rest_s": 0.2},
        resampling=dataclasses.replace(cfg.resampling, n=37, spacing="arclength"),
        dataset=dataclasses.replace(
            cfg.dataset, limbs=("right_arm", "left_leg"), per_subject=True, gestures=(3, 8)
        ),
    )
    data = data_params(cfg)
    assert isinstance(data, DataParams)
    assert data.segmentation == SegmentParams(start_speed=50.0, min_rest_s=0.2)
    assert (data.n, data.spacing, data.boundary) == (37, "arclength", cfg.resampling.boundary)
    assert data.limbs == ("right_arm", "left_leg")
    assert (data.per_subject, data.gestures, data.cut) == (True, (3, 8), "motion")
    assert data_params(Config()).segmentation == SegmentParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        data.n = 5  # type: ignore[misc]


# the commands' entries: the only functions of the chain that take a config
ENTRIES = {
    "gesture_prims._pipeline.load_repetitions",
    "gesture_prims._run.run_experiment",
    "gesture_prims._reprocess.reprocess",
    "gesture_prims._stages.data_params",
    "gesture_prims._stages.stage_params",
}
CONFIG_TYPES = (
    Config,
    _config.DatasetConfig,
    _config.ResamplingConfig,
    _config.PrimitivesConfig,
    _config.OutputConfig,
)
STAGE_MODULES = (_pipeline, _run, _reprocess, _figures, _poses_figure, _stages)


def _mentions(hint, kinds) -> bool:
    """Whether the annotation `hint` is, or holds (a union, a tuple, ...), one of
    `kinds`."""
    if isinstance(hint, type) and issubclass(hint, kinds):
        return True
    return any(_mentions(arg, kinds) for arg in typing.get_args(hint))


def _functions(module):
    """Every function defined in `module`, its classes' methods included, by qualified
    name."""
    for name, obj in vars(module).items():
        if getattr(obj, "__module__", None) != module.__name__:
            continue
        if inspect.isfunction(obj):
            yield f"{module.__name__}.{name}", obj
        elif inspect.isclass(obj):
            for attr, member in vars(obj).items():
                if inspect.isfunction(member):
                    yield f"{module.__name__}.{name}.{attr}", member


def test_no_stage_below_the_entries_takes_the_config():
    seen, takers = [], set()
    for module in STAGE_MODULES:
        for name, fn in _functions(module):
            seen.append(name)
            hints = typing.get_type_hints(fn)
            if any(_mentions(h, CONFIG_TYPES) for h in hints.values()):
                takers.add(name)
            # an unannotated parameter could carry the config unseen: every parameter
            # of a stage that reads settings is annotated
            if name.rsplit(".", 1)[-1] in ("analyse", "results_dict", "report_text"):
                params = inspect.signature(fn).parameters
                assert "output" in params or "placement" in params, name
    assert takers == ENTRIES
    # the stages are among those looked at (the test sees what it claims to)
    for stage in (
        "_pipeline.read_repetitions",
        "_pipeline.analyse",
        "_pipeline._stats",
        "_pipeline.drop_unusable",
        "_pipeline.min_repetitions",
        "_pipeline.results_dict",
        "_pipeline.provenance_line",
        "_run.report_text",
        "_figures.draw_figures",
        "_reprocess._load",
        "_reprocess._analyse_group",
        "_reprocess._write_outputs",
        "_reprocess.input_key",
    ):
        assert f"gesture_prims.{stage}" in seen
    # the records hold no config either, only resolved values
    for record in (DataParams, StatsParams, PlacementParams, OutputParams):
        fields = typing.get_type_hints(record)
        assert not any(_mentions(h, CONFIG_TYPES) for h in fields.values()), record
    assert typing.get_type_hints(StageParams) == {
        "data": DataParams,
        "stats": StatsParams,
        "placement": PlacementParams,
        "output": OutputParams,
    }


def test_the_stage_functions_take_their_records():
    def hints(fn):
        return typing.get_type_hints(fn)

    assert hints(_pipeline.read_repetitions)["data"] is DataParams
    assert hints(_pipeline.analyse)["stats"] is StatsParams
    assert hints(_pipeline.analyse)["placement"] is PlacementParams
    for fn in (_pipeline.results_dict, _pipeline.provenance_line, _run.report_text):
        assert hints(fn)["output"] is OutputParams, fn
    assert hints(_figures.draw_figures)["output"] is OutputParams
    assert hints(_reprocess._write_outputs)["output"] is OutputParams
    # the command line's own reader takes a path
    assert "cfg" not in inspect.signature(_cli._load_repetitions).parameters


def test_stage_params_equal_what_the_config_says(tmp_path):
    overrides = [
        "dataset.source=msrc12",
        "dataset.path=data/msrc",
        'dataset.limbs=["left_arm", "right_leg"]',
        "dataset.per_subject=true",
        "dataset.gestures=[2, 4]",
        "dataset.segmentation=tags",
        "segmentation.start_speed=42.0",
        "resampling.n=40",
        "resampling.spacing=arclength",
        "resampling.boundary=natural",
        "primitives.k_max=5",
        'primitives.densities=["diag"]',
        'primitives.methods=["local", "gradient"]',
        "primitives.boundary=not-a-knot",
        "primitives.weights=[0.25, 0.25, 0.0, 0.0, 0.125, 0.125, 0.125, 0.125]",
        "primitives.threshold=0.5",
        "primitives.exhaustive_k=2",
        "primitives.n_starts=3",
        "primitives.solver=bfgs",
        "primitives.allow_singular=true",
        "output.figures=false",
        "output.figure_gesture=kick",
        "output.figure_k=[1, 3]",
    ]
    path = tmp_path / "conf" / "exp.toml"
    path.parent.mkdir()
    path.write_text("[resampling]\nn = 60\n")
    cfg = load_config(path, overrides)
    params = stage_params(cfg)
    assert isinstance(params, StageParams)
    data, stats, placement, output = params
    assert data == DataParams(
        SegmentParams(start_speed=42.0),
        n=40,
        spacing="arclength",
        boundary="natural",
        limbs=("left_arm", "right_leg"),
        per_subject=True,
        gestures=(2, 4),
        cut="tags",
        source="msrc12",
        path=tmp_path / "conf" / "data" / "msrc",  # relative to the config file
        subjects=3,
        reps=10,
        seed=0,
        rate=25.0,
    )
    assert stats == StatsParams(densities=("diag",), allow_singular=True)
    assert placement == PlacementParams(
        plan=(("local", "diag", 5), ("gradient", "diag", 5), ("exhaustive", "diag", 2)),
        boundary="not-a-knot",
        weights=(0.25, 0.25, 0.0, 0.0, 0.125, 0.125, 0.125, 0.125),
        threshold=0.5,
        solver="bfgs",
        n_starts=3,
    )
    assert placement.plan == tuple(variant_plan(cfg))
    assert output == OutputParams(
        config=str(path.resolve()),
        dataset_source="msrc12",
        primitives_table=tuple(dataclasses.asdict(cfg.primitives).items()),
        k_max=5,
        densities=("diag",),
        boundary="not-a-knot",
        figures=False,
        figure_gesture="kick",
        figure_k=(1, 3),
        limbs=("left_arm", "right_leg"),
    )
    assert dict(output.primitives_table)["solver"] == "bfgs"
    for record in params:
        with pytest.raises(dataclasses.FrozenInstanceError):
            record.limbs = ()  # type: ignore[misc]


def test_stage_params_of_the_defaults():
    data, stats, placement, output = stage_params(Config())
    # the simulated source: its simulator's settings, no path
    assert (data.source, data.path) == ("simulated", None)
    assert (data.subjects, data.reps, data.seed, data.rate) == (3, 10, 0, 25.0)
    assert stats == StatsParams(densities=("none", "det"), allow_singular=False)
    # NaN in the config: no threshold
    assert math.isnan(Config().primitives.threshold) and placement.threshold is None
    assert placement.weights == () and placement.plan[0] == ("greedy", "none", 10)
    assert (output.config, output.figures, output.figure_k) == ("defaults", True, (2, 4, 8))
    # the simulator's overrides reach the data stage only
    over = stage_params(apply_overrides(Config(), ["dataset.seed=7", "dataset.reps=4"]))
    assert (over.data.seed, over.data.reps) == (7, 4)
    assert over[1:] == (stats, placement, output)


def test_the_data_stage_names_a_source_without_a_path(tmp_path):
    from gesture_prims._errors import InputError

    data = DataParams(SegmentParams(), source="msrc12", path=None)
    with pytest.raises(InputError, match=r"dataset.path: source 'msrc12' needs a path"):
        _pipeline.read_repetitions(data, tmp_path)
    data = dataclasses.replace(data, path=tmp_path / "missing")
    with pytest.raises(InputError, match=r"dataset.path: .*missing is not a folder"):
        _pipeline.read_repetitions(data, tmp_path)


def _variant(g: int, k: int) -> Variant:
    rng = np.random.default_rng(g * 10 + k)
    return Variant(
        "local",
        "det",
        error_curve=rng.random((g, k + 1)),
        rms=rng.random((g, k + 1)),
        times_per_k=rng.random((g, k, k)),
        n_used=np.arange(g),
        kept_start=rng.random((g, k)) > 0.5,
        seconds=3.0,
        compile_seconds=2.0,
        run_seconds=1.0,
        compilations=4,
    )


def test_a_variant_sliced_by_gesture_keeps_its_timings():
    v = _variant(5, 3)
    part = v.gestures(1, 3)
    for field in ("error_curve", "rms", "times_per_k", "n_used", "kept_start"):
        np.testing.assert_array_equal(getattr(part, field), getattr(v, field)[1:3])
    assert (part.method, part.density) == ("local", "det")
    assert (part.seconds, part.compile_seconds, part.run_seconds, part.compilations) == (
        3.0,
        2.0,
        1.0,
        4,
    )


def test_an_analysis_sliced_by_gesture():
    g, n, d = 4, 6, 4
    mean = np.arange(g * n * d, dtype=float).reshape(g, n, d)
    a = Analysis(
        ["a", "b", "c", "d"],
        [5, 6, 7, 8],
        mean,
        mean + 1,
        {"det": mean + 2, "none": mean + 3},
        {"local/det": _variant(g, 2)},
        {"statistics": 0.5},
    )
    part = a.gestures(2, 4, ["x::c", "x::d"])
    assert part.names == ["x::c", "x::d"] and part.counts == [7, 8]
    np.testing.assert_array_equal(part.mean, mean[2:])
    np.testing.assert_array_equal(part.var, mean[2:] + 1)
    np.testing.assert_array_equal(part.beta["none"], mean[2:] + 3)
    np.testing.assert_array_equal(
        part.variants["local/det"].times_per_k, a.variants["local/det"].times_per_k[2:]
    )
    assert a.gestures(0, 1).names == ["a"]
