"""The pipeline's typed records: the data stage's parameters resolved once from a config
(`DataParams`), and each variant's primitives (`Variant`) sliced by gesture."""

import dataclasses

import numpy as np
import pytest

from gesture_prims._config import Config
from gesture_prims._pipeline import Analysis, DataParams, Variant, data_params
from gesture_prims._segment import SegmentParams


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
