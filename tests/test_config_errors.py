"""Config errors and usage: what each sub-command without arguments says is required,
override errors that show the TOML to write, and every placement method of
`find_primitives` (the exhaustive one included) accepted in a config and run by `run`."""

import json
import re

import numpy as np
import pytest
from conftest import random_gestures

import gesture_prims as gp
from gesture_prims._cli import build_parser, main
from gesture_prims._config import (
    CHOICES,
    Config,
    ConfigError,
    apply_overrides,
    load_config,
    merge_overrides,
    variant_plan,
)
from gesture_prims._primitives import METHODS
from gesture_prims.io import save_dataset
from gesture_prims.kinematics import limb_periods
from gesture_prims.recognition._rconfig import (
    RecognitionConfig,
    apply_recognition_overrides,
)

# -- usage: only what is required ----------------------------------------------------------


@pytest.mark.parametrize(
    ("command", "required"),
    [
        ("run", "config"),
        ("reprocess", "input, --out"),
        ("recognise", "CONFIG_OR_DATA, --out"),
        ("primitives", "input, --out"),
        ("simulate", "--out"),
        ("record", "--port, --out"),
    ],
)
def test_a_command_without_arguments_names_only_what_is_required(command, required, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command])
    assert exit_.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last == (
        f"gesture-prims {command}: error: the following arguments are required: {required}"
    )


def test_overrides_stay_optional_and_go_before_or_after_the_options():
    parser = build_parser()
    assert parser.parse_args(["run", "c.toml"]).overrides == []
    assert parser.parse_args(["reprocess", "in", "--out", "o"]).overrides == []
    assert parser.parse_args(["recognise", "c.toml", "--out", "o"]).overrides == []
    assert parser.parse_args(["run", "c.toml", "a.b=1", "c.d=2"]).overrides == ["a.b=1", "c.d=2"]


# -- override errors: the key's type and the TOML to write ---------------------------------


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ("primitives.methods=greedy,local", 'primitives.methods=["greedy","local"]'),
        ("primitives.methods=[greedy]", 'primitives.methods=["greedy"]'),
        ("primitives.methods=greedy", 'primitives.methods=["greedy"]'),
        ("dataset.limbs=right_arm,left_arm", 'dataset.limbs=["right_arm","left_arm"]'),
        ("dataset.gestures=2,4", "dataset.gestures=[2,4]"),
        ("primitives.weights=0.5", "primitives.weights=[0.5]"),
    ],
)
def test_a_list_override_not_in_toml_shows_the_toml(override, expected):
    with pytest.raises(ConfigError) as err:
        apply_overrides(Config(), [override])
    text = str(err.value)
    key = override.split("=")[0]
    table, name = key.split(".")
    assert text.startswith(f"override {override!r}: [{table}] {name}: expected a list of ")
    assert f"{key} is a list of" in text  # the key's type
    assert f"{expected} (quote it in the shell: '{expected}')" in text
    # what it shows is TOML of the key's type
    assert getattr(getattr(merge_overrides(Config(), [expected]), table), name)


@pytest.mark.parametrize(
    ("override", "words", "expected"),
    [
        ("primitives.k_max=six", "an integer", "primitives.k_max=10"),
        ("output.figures=yes", "true or false", "output.figures=true"),
        ("primitives.threshold=low", "a number", "primitives.threshold=0.5"),
        ("dataset.source=3", "a string", 'dataset.source="3"'),
    ],
)
def test_a_scalar_override_of_the_wrong_type_shows_its_type(override, words, expected):
    with pytest.raises(ConfigError) as err:
        apply_overrides(Config(), [override])
    key = override.split("=")[0]
    assert f"{key} is {words}, written in TOML: {expected}" in str(err.value)


def test_an_override_without_its_table_names_the_table():
    with pytest.raises(ConfigError) as err:
        apply_overrides(Config(), ["methods=[greedy]"])
    text = str(err.value)
    assert "expected table.key=value" in text
    assert "methods is a key of [primitives]" in text
    assert """'primitives.methods=["greedy"]'""" in text


def test_the_toml_shown_is_accepted():
    cfg = apply_overrides(
        Config(),
        [
            'primitives.methods=["greedy","local"]',
            "dataset.gestures=[2,4]",
            "dataset.source=msrc12",
            "dataset.path=x",
        ],
    )
    assert cfg.primitives.methods == ("greedy", "local") and cfg.dataset.gestures == (2, 4)


def test_recognition_overrides_show_the_toml_too():
    with pytest.raises(ConfigError) as err:
        apply_recognition_overrides(
            Config(), RecognitionConfig(), ["recognition.methods=greedy,local"]
        )
    text = str(err.value)
    assert text.startswith(
        "override 'recognition.methods=greedy,local': [recognition] "
        "methods: expected a list of strings"
    )
    assert """'recognition.methods=["greedy","local"]'""" in text
    with pytest.raises(
        ConfigError,
        match=r"recognition\.dtw is true or false, written in "
        r"TOML: recognition\.dtw=true",
    ):
        apply_recognition_overrides(Config(), RecognitionConfig(), ["recognition.dtw=no"])


def test_the_cli_prints_the_override_error_on_one_line(capsys):
    assert main(["run", "configs/paper.toml", "primitives.methods=greedy,local"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(
        "gesture-prims run: error: override 'primitives.methods=greedy,local': "
        "[primitives] methods: expected a list of strings"
    )
    assert """'primitives.methods=["greedy","local"]'""" in err


# -- every method of find_primitives in a config ---------------------------------------------


def test_every_method_of_find_primitives_is_accepted(tmp_path):
    assert CHOICES[("primitives", "methods")] == METHODS
    path = tmp_path / "c.toml"
    path.write_text(
        "[resampling]\nn = 20\n[primitives]\nk_max = 3\n"
        'methods = ["greedy", "local", "gradient", "exhaustive"]\n'
    )
    cfg = load_config(path)
    assert cfg.primitives.methods == METHODS
    # "exhaustive" in the methods places it up to k_max; exhaustive_k adds no second one
    plan = variant_plan(cfg)
    assert [m for m, d, k in plan if d == "det"] == list(METHODS)
    assert {k for *_, k in plan} == {3}
    without = load_config(path, ['primitives.methods=["greedy"]', "primitives.exhaustive_k=2"])
    assert variant_plan(without) == [
        ("greedy", "none", 3),
        ("greedy", "det", 3),
        ("exhaustive", "none", 2),
        ("exhaustive", "det", 2),
    ]


def test_exhaustive_over_its_limit_is_refused_naming_the_limit(capsys):
    from gesture_prims._exhaustive import MAX_SUBSETS, subset_count

    # N = 100: k <= 4 is 3,769,227 subsets, k <= 5 is 71,680,091 (the limit is 5,000,000)
    assert subset_count(100, 4) <= MAX_SUBSETS < subset_count(100, 5)
    with pytest.raises(ConfigError) as err:
        apply_overrides(Config(), ['primitives.methods=["exhaustive"]', "primitives.k_max=5"])
    text = str(err.value)
    assert f"{subset_count(100, 5):,} subsets" in text and f"limit of {MAX_SUBSETS:,}" in text
    assert "k_max <= 4 fits at N = 100" in text
    assert (
        apply_overrides(
            Config(), ['primitives.methods=["exhaustive"]', "primitives.k_max=4"]
        ).primitives.k_max
        == 4
    )
    assert main(["run", "configs/paper.toml", 'primitives.methods=["exhaustive"]']) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "k_max <= 4 fits at N = 100" in err


def test_run_places_the_exhaustive_optimum_as_find_primitives_does(tmp_path, rng, capsys):
    x = random_gestures(rng, 2, 6, 20)
    data = save_dataset(tmp_path / "data", x, ["one", "two"])
    config = tmp_path / "c.toml"
    config.write_text(
        f'[dataset]\nsource = "dataset"\npath = "{data}"\n'
        '[primitives]\nk_max = 3\nmethods = ["exhaustive"]\n'
        'densities = ["det"]\n[output]\nfigures = false\n'
    )
    out = tmp_path / "out"
    assert main(["run", str(config), "--out", str(out)]) == 0, capsys.readouterr().err
    res = json.loads((out / "results.json").read_text())
    assert list(res["variants"]) == ["exhaustive/det"]
    st = gp.trajectory_stats(x, period=limb_periods("right_arm"))
    want = gp.find_primitives(
        st.mean, gp.density_weights(st.cov, "det"), n_primitives=3, method="exhaustive"
    )
    for g, entry in enumerate(res["gestures"]):
        got = entry["variants"]["exhaustive/det"]
        np.testing.assert_allclose(got["error_curve"], np.asarray(want.error_curve[g]), rtol=1e-10)
        for k in range(1, 4):
            np.testing.assert_allclose(
                got["primitive_times"][k - 1],
                np.asarray(want.times_per_k[g, k - 1, :k]),
                rtol=1e-12,
            )
    report = (out / "report.md").read_text()
    assert "| exhaustive/det |" in report
    assert re.search(r"Placement methods compared \(E, density det\)", report)
