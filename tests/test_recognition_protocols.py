"""The recognition protocols of issue 16: the fixed folds of people (Lehrmann, Gehler &
Nowozin, CVPR 2014: 5 folds of 6 of the 30 MSRC-12 people), accuracy per sequence by
the vote of a file's repetitions, the MSRC-12 gesture selection (``dataset.gestures``)
and the validation of the new keys; one small real run on the shared MSRC-12 subset
(3 people, 3 folds of people, two of the six iconic gestures)."""

import collections
import json

import numpy as np
import pytest
from _cli_runs import small_msrc12_recognise
from conftest import MSRC12, needs_msrc12

from gesture_prims import InputError
from gesture_prims._config import Config, ConfigError, load_config
from gesture_prims.recognition import LabelledData, RecognitionConfig, evaluate
from gesture_prims.recognition import _experiment as ex
from gesture_prims.recognition._data import _sequences
from gesture_prims.recognition._evaluate import _sequence_vote
from gesture_prims.recognition._protocol import _dtw_raw, _folds, _method, person_folds
from gesture_prims.recognition._rconfig import (
    apply_recognition_overrides,
    load_recognition_config,
)

PEOPLE = [f"p{i:02d}" for i in range(1, 31)]
TABLE = {  # the module docstring's table: the assignment for MSRC-12's 30 people
    "f1": "p01 p06 p11 p16 p21 p26",
    "f2": "p02 p07 p12 p17 p22 p27",
    "f3": "p03 p08 p13 p18 p23 p28",
    "f4": "p04 p09 p14 p19 p24 p29",
    "f5": "p05 p10 p15 p20 p25 p30",
}


# -- the folds of people ----------------------------------------------------------------------


def test_person_folds_are_fixed_and_documented():
    rng = np.random.default_rng(0)
    shuffled = list(rng.permutation(PEOPLE)) * 3  # order and repeats do not matter
    folds = person_folds(shuffled, 5)
    assert [" ".join(f) for f in folds] == list(TABLE.values())
    assert all(len(f) == 6 for f in folds)
    assert sorted(p for f in folds for p in f) == PEOPLE  # each person in exactly one fold
    for name, row in TABLE.items():  # the table is written in the module docstring
        assert f"{name}: {row}" in ex.__doc__
    # by the number in the id, not as text: p2 before p10
    assert person_folds(["p10", "p2", "p1", "p3"], 2) == [["p1", "p3"], ["p2", "p10"]]
    with pytest.raises(InputError, match=r"n_person_folds: .* 5 folds for 3 people"):
        person_folds(["p1", "p2", "p3"], 5)
    with pytest.raises(InputError, match="n_folds"):
        person_folds(PEOPLE, 1)


def _data(subjects: list[str], per: int = 2, classes=("a", "b")) -> LabelledData:
    """Repetitions `(M, 8, 4)` of every class for every subject, one file per subject
    and class, `per` repetitions per file."""
    rows = [(s, c, r) for s in subjects for c in classes for r in range(per)]
    x = np.zeros((len(rows), 8, 4))
    return LabelledData(
        "t",
        x,
        np.asarray([c for _, c, _ in rows]),
        np.asarray([s for s, _, _ in rows]),
        None,
        [f"{s}_{c}.csv[{10 * r}:{10 * r + 9}]" for s, c, r in rows],
        list(classes),
        [],
    )


def test_folds_of_people_cover_every_repetition_once():
    data = _data(PEOPLE)
    protocol, folds, people = _folds(data, RecognitionConfig(protocol="person_folds"))
    assert "5 folds of people" in protocol
    assert [n for n, _ in folds] == list(TABLE)
    assert [" ".join(p) for p in people] == list(TABLE.values())
    cover = np.sum([t for _, t in folds], axis=0)
    assert np.all(cover == 1)
    for (_, test), group in zip(folds, people, strict=True):
        assert set(data.subjects[test]) == set(group) and test.sum() == 6 * 2 * 2
    protocol, folds, people = _folds(data, RecognitionConfig())  # loso
    assert protocol == "leave-one-subject-out" and len(folds) == 30
    assert people == [[p] for p in PEOPLE]


def test_person_folds_need_subjects_and_a_known_protocol():
    data = _data(["?"])
    with pytest.raises(InputError, match="person_folds.*subject"):
        _folds(data, RecognitionConfig(protocol="person_folds"))
    with pytest.raises(InputError, match="rcfg.protocol"):
        evaluate(_data(PEOPLE[:3]), RecognitionConfig(protocol="lopo"))


# -- the vote per sequence --------------------------------------------------------------------


def _plain_vote(pred, scores, classes, seq):
    """The rule in words: most votes; a tie -> the smallest summed distance over all the
    sequence's repetitions; then the first class."""
    out = {}
    for s in dict.fromkeys(seq):
        idx = [i for i, t in enumerate(seq) if t == s]
        votes = collections.Counter(pred[i] for i in idx)
        top = max(votes.values())
        tied = [c for c in classes if votes.get(c, 0) == top]
        summed = {c: sum(scores[i][classes.index(c)] for i in idx) for c in tied}
        best = min(summed.values())
        out[s] = next(c for c in tied if summed[c] == best)
    return out


def test_sequence_vote_equals_a_plain_python_vote():
    rng = np.random.default_rng(3)
    classes = ["a", "b", "c", "d"]
    for trial in range(200):
        m = int(rng.integers(1, 40))
        seq = [f"s{v}" for v in rng.integers(0, 8, m)]
        pred = [classes[v] for v in rng.integers(0, 4, m)]
        # small integers: many ties in votes and in summed distances
        scores = rng.integers(0, 3, (m, 4)).astype(float)
        if trial % 7 == 0:
            scores[:, 2] = np.inf  # a class the fold's models lack
        names, got = _sequence_vote(np.asarray(pred), scores, classes, np.asarray(seq))
        ref = _plain_vote(pred, scores.tolist(), classes, seq)
        assert names == list(ref) and list(got) == list(ref.values()), trial


def test_sequence_vote_examples():
    classes = ["a", "b"]
    seq = np.asarray(["x"] * 4 + ["y"] * 3)
    pred = np.asarray(["a", "b", "a", "b", "b", "b", "a"])
    scores = np.array([[1, 2], [1, 2], [1, 2], [1, 2.0], [5, 1], [5, 1], [0, 9]])
    names, got = _sequence_vote(pred, scores, classes, seq)
    assert names == ["x", "y"]
    assert list(got) == ["a", "b"]  # x: 2-2, a nearer in sum (4 < 8); y: b by 2 votes to 1


def test_dtw_step_keeps_every_nth_frame_and_the_last():
    data = _data(["p1"], per=1)
    data.raw = [np.arange(20.0).reshape(5, 4), np.arange(8.0).reshape(2, 4)]
    raw = _dtw_raw(data, RecognitionConfig(dtw_step=3))
    assert raw[0][:, 0].tolist() == [0, 12, 16] and raw[1].shape == (2, 4)
    assert _dtw_raw(data, RecognitionConfig()) == data.raw


def test_sequences_are_files_and_labels():
    data = _data(["p1", "p2"], per=3)
    seq = _sequences(data)
    assert len(set(seq.tolist())) == 4 and seq[0] == "p1_a.csv|a"
    no_files = LabelledData(
        "t", data.x, data.labels, data.subjects, None, [""] * len(data.labels), data.classes, []
    )
    assert len(set(_sequences(no_files).tolist())) == len(data.labels)


# -- configuration ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("override", "words"),
    [
        ("recognition.protocol=lopo", r"\[recognition\] protocol: expected one of"),
        ("recognition.protocol=3", r"\[recognition\] protocol: expected a string"),
        ("recognition.n_person_folds=1", r"\[recognition\] n_person_folds: expected 2\.\.1000"),
        ("recognition.n_person_folds=2.5", r"\[recognition\] n_person_folds: expected an integer"),
        ("recognition.n_person_folds=true", r"\[recognition\] n_person_folds: expected an integer"),
        ("recognition.dtw_step=0", r"\[recognition\] dtw_step: expected 1\.\.100"),
        ("recognition.dtw_step=1.5", r"\[recognition\] dtw_step: expected an integer"),
        (
            "recognition.select_neighbours=[0, 3]",
            r"\[recognition\] select_neighbours: expected distinct integers 1\.\.1000",
        ),
        ("recognition.select_neighbours=[3, 3]", r"\[recognition\] select_neighbours: expected"),
        ("recognition.select_neighbours=3", r"\[recognition\] select_neighbours: expected a list"),
        (
            "recognition.select_shrinkage=[0.5, 2]",
            r"\[recognition\] select_shrinkage: expected values in \[0, 1\]",
        ),
        ("recognition.select_shrinkage=[]", r"\[recognition\] select_shrinkage: expected values"),
        ("recognition.select_folds=1", r"\[recognition\] select_folds: expected 2\.\.1000"),
    ],
)
def test_recognition_keys_are_checked(override, words):
    with pytest.raises(ConfigError, match=words):
        apply_recognition_overrides(Config(), RecognitionConfig(), [override])


def test_new_recognition_keys_from_a_file(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[recognition]\nprotocol = "person_folds"\nn_person_folds = 3\n')
    _, rc = load_recognition_config(path)
    assert (rc.protocol, rc.n_person_folds) == ("person_folds", 3)
    path.write_text('[recognition]\nprotocol = "folds"\n')
    with pytest.raises(ConfigError, match=r"c\.toml: \[recognition\] protocol"):
        load_recognition_config(path)
    path.write_text('[recognition]\nlearn_max_steps = 0\nmetric = "class"\n')
    _, rc = load_recognition_config(path)
    assert (rc.learn_max_steps, rc.metric) == (0, "class")
    assert _method(rc, "learned").max_steps == 0 and _method(rc, "greedy") == "greedy"
    for bad, words in (
        ("learn_max_steps = -1", r"learn_max_steps: expected 0\.\.10000"),
        ('metric = "own"', r"metric: expected one of"),
    ):
        path.write_text(f"[recognition]\n{bad}\n")
        with pytest.raises(ConfigError, match=words):
            load_recognition_config(path)


@pytest.mark.parametrize(
    ("overrides", "words"),
    [
        (["dataset.gestures=[2, 4]"], r"\[dataset\] gestures: .* with source 'simulated'"),
        (
            ["dataset.source=msrc12", "dataset.path=x", "dataset.gestures=[0]"],
            r"\[dataset\] gestures: expected distinct MSRC-12 gesture ids in 1\.\.12",
        ),
        (
            ["dataset.source=msrc12", "dataset.path=x", "dataset.gestures=[13]"],
            r"\[dataset\] gestures",
        ),
        (
            ["dataset.source=msrc12", "dataset.path=x", "dataset.gestures=[2, 2]"],
            r"\[dataset\] gestures",
        ),
        (
            ["dataset.source=msrc12", "dataset.path=x", "dataset.gestures=[true]"],
            r"\[dataset\] gestures: expected an integer",
        ),
        (
            ["dataset.source=msrc12", "dataset.path=x", "dataset.gestures=2"],
            r"\[dataset\] gestures: expected a list",
        ),
    ],
)
def test_dataset_gestures_are_checked(tmp_path, overrides, words):
    path = tmp_path / "c.toml"
    path.write_text("")
    with pytest.raises(ConfigError, match=words):
        load_config(path, overrides)


def test_the_configs_read():
    for name, protocol, gestures, cut in (
        ("msrc12_iconic", "person_folds", (2, 4, 6, 8, 10, 12), "motion"),
        ("msrc12_all", "loso", (), "tags"),
    ):
        cfg, rc = load_recognition_config(f"configs/{name}.toml")
        assert cfg.dataset.source == "msrc12" and cfg.dataset.gestures == gestures
        assert cfg.dataset.segmentation == cut
        assert rc.protocol == protocol and rc.n_person_folds == 5 and rc.metric == "pooled"
        assert rc.learn_start == "uniform" and rc.learn_max_steps == 0
        assert rc.select_neighbours == (1, 3, 5) and rc.select_folds == 5


def test_iconic_gesture_ids_are_the_names():
    from gesture_prims.io._msrc12 import GESTURE_NAMES

    iconic = {GESTURE_NAMES[g] for g in (2, 4, 6, 8, 10, 12)}
    assert iconic == {"Duck", "Goggles", "Shoot", "Throw", "Change weapon", "Kick"}


# -- the gesture selection on the shared MSRC-12 subset ---------------------------------------


def test_folder_loader_gesture_selection_bad_values():
    from gesture_prims.io._msrc12 import _gesture_ids

    assert _gesture_ids(None) is None and _gesture_ids(3) == {3}
    assert _gesture_ids([2, 4, np.int64(6)]) == {2, 4, 6}
    for bad, words in (
        ([], "empty"),
        ([0], r"gesture\[0\]"),
        (True, "gesture"),
        ([2, True], r"gesture\[1\]"),
        ("3", "gesture"),
        (13, "1 to 12"),
    ):
        with pytest.raises(InputError, match=words):
            _gesture_ids(bad)


@needs_msrc12
def test_folder_loader_keeps_the_selected_gestures():
    from gesture_prims.io import load_msrc12_folder

    found = load_msrc12_folder(MSRC12, gesture=[8, 10])
    assert {r.gesture for r in found} == {8, 10} and len(found) == 6
    with pytest.raises(InputError, match="no recording of gesture"):
        load_msrc12_folder(MSRC12, gesture=[2])  # not in the subset


@pytest.mark.slow
@needs_msrc12
def test_small_real_run_person_folds(tmp_path_factory):
    """configs/msrc12_iconic.toml on the shared subset (3 people; its iconic gestures are
    G8 and G10): 3 folds of people, per repetition and per sequence. Small and with few
    programs to compile (one placement variant, k <= 3, N = 40, no trajectory baseline:
    its per-sequence path is the DTW baseline's): about 1.5 minutes, most of it compiling,
    the run shared with tests/test_reports.py (tests/_cli_runs.py)."""
    run = small_msrc12_recognise(tmp_path_factory, MSRC12)
    assert run.rc == 0, run.stderr
    out = run.out
    res = json.loads((out / "recognition.json").read_text())
    assert [c.split()[0] for c in res["classes"]] == ["G8", "G10"]
    assert "3 folds of people" in res["protocol"]
    assert [f["test"] for f in res["folds"]] == ["f1", "f2", "f3"]
    assert [f["test_subjects"] for f in res["folds"]] == [["p05"], ["p09"], ["p25"]]
    reps = res["repetitions"]
    n = len(reps["label"])
    assert res["sequences"]["count"] == 6 == len(set(reps["sequence"]))
    assert set(res["variants"]) == {
        "greedy/det",
        "greedy/det 1-NN",
        "greedy/det selected-NN",
        "uniform",
        "uniform 1-NN",
        "uniform selected-NN",
        "dtw",
    }  # each placement scored three ways
    assert res["variants"]["uniform 1-NN"]["neighbours"] == 1
    sel = res["variants"]["uniform selected-NN"]
    assert sel["neighbours"] == "selected" and [c["test"] for c in sel["selected"]] == [
        "f1",
        "f2",
        "f3",
    ]
    for c in sel["selected"]:  # chosen from the config's grid, on the training people
        assert c["neighbours"] in (1, 3, 5) and c["shrinkage"] in (0.1, 0.5, 0.9, 1.0)
    for name, v in res["variants"].items():
        rep_conf = v["confusion_table_k"] if v["kind"] == "primitives" else v["confusion"]
        seq_conf = (
            v["sequence_confusion_table_k"]
            if v["kind"] == "primitives"
            else v["sequence_confusion"]
        )
        assert np.sum(rep_conf) == n and np.sum(seq_conf) == 6, name
        answers = v["answers_table_k"] if v["kind"] == "primitives" else v["answers"]
        seq_answers = (
            v["sequence_answers_table_k"] if v["kind"] == "primitives" else v["sequence_answers"]
        )
        acc = v["accuracy"][1] if v["kind"] == "primitives" else v["accuracy"]
        assert acc == pytest.approx(np.mean(np.asarray(answers) == reps["label"]))
        # the vote over the json's own answers (a tie: the answer is one of the tied)
        for s, label, got in zip(
            res["sequences"]["names"], res["sequences"]["label"], seq_answers, strict=True
        ):
            votes = collections.Counter(
                a for a, q in zip(answers, reps["sequence"], strict=True) if q == s
            )
            top = max(votes.values())
            assert votes[got] == top, (name, s)
            assert label == s.split("|")[1]
        seq_acc = v["sequence_accuracy"][1] if v["kind"] == "primitives" else v["sequence_accuracy"]
        assert seq_acc == pytest.approx(
            np.mean(np.asarray(seq_answers) == res["sequences"]["label"])
        )
    text = (out / "recognition.md").read_text()
    assert "per sequence" in text and "f1: p05" in text
    assert "uniform selected-NN: in each fold the count" in text
    assert "per sequence" in run.stdout


def test_data_folder_option_is_checked(tmp_path, capsys):
    """``--data`` names a folder relative to the current one; a missing folder is one line
    naming it, exit 2, and nothing is written."""
    from gesture_prims._cli import main

    out = tmp_path / "out"
    rc = main(
        [
            "recognise",
            "configs/msrc12_iconic.toml",
            "--data",
            str(tmp_path / "nope"),
            "--out",
            str(out),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--data" in err[0] and "nope" in err[0]
    assert not out.exists()


def test_one_config_reader_for_the_experiment_and_recognition(tmp_path):
    from gesture_prims._config import read_config
    from gesture_prims.recognition._rconfig import RECOGNITION_TABLE

    path = tmp_path / "c.toml"
    path.write_text("[primitives]\nk_max = 4\n\n[recognition]\nk_max = 3\ntable_k = 3\n")
    # the experiment's loader knows no [recognition] table: only `recognise` reads it
    with pytest.raises(ConfigError, match=r"c\.toml: \[recognition\]: unknown table"):
        load_config(path)
    overrides = ["primitives.k_max=5", "recognition.table_k=2"]
    cfg, tables = read_config(path, overrides, {"recognition": RECOGNITION_TABLE})
    assert cfg.primitives.k_max == 5 and cfg.source_file == str(path.resolve())
    assert (tables["recognition"].k_max, tables["recognition"].table_k) == (3, 2)
    assert (cfg, tables["recognition"]) == load_recognition_config(path, overrides)
    # the file and its overrides checked as a whole, the error naming both
    with pytest.raises(ConfigError, match=r"c\.toml with override 'recognition\.table_k=9'"):
        read_config(path, ["recognition.table_k=9"], {"recognition": RECOGNITION_TABLE})
    _, tables = read_config(
        path, ["recognition.table_k=9"], {"recognition": RECOGNITION_TABLE}, check=False
    )
    assert tables["recognition"].table_k == 9


def test_one_definition_of_the_angles_periods():
    from gesture_prims.kinematics import AZIMUTH_PERIOD, TWIST_PERIOD, limb_periods
    from gesture_prims.recognition._model import ARM_PERIODS, angle_periods

    # the trajectory statistics wrap the twist only; recognition and DTW the azimuth too
    assert limb_periods("right_arm") == (None, None, TWIST_PERIOD, None)
    both = limb_periods(["right_arm", "left_leg"], azimuth=True)
    assert both == (None, AZIMUTH_PERIOD, TWIST_PERIOD, None) * 2
    assert ARM_PERIODS == (0.0, 360.0, 360.0, 0.0)
    assert angle_periods(8) == ARM_PERIODS * 2
    assert angle_periods(6) == (0.0,) * 6  # not whole limbs: none periodic
