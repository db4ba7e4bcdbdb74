"""Recognition from primitives: the model against a plain NumPy/SciPy loop, held-out
subject accuracy, the time tolerance, "none of these", streaming, DTW, the experiment and
the command line. Simulated subjects from `gesture_prims.simulate.perform` (true angles
plus 0.5 degree noise), trained on two subjects and tested on the third."""

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import MSRC12, needs_msrc12
from scipy.interpolate import CubicSpline

import gesture_prims as gp
from gesture_prims import InputError
from gesture_prims._cli import main as recognise_main
from gesture_prims.recognition import (
    ARM_PERIODS,
    LabelledData,
    RecognitionConfig,
    Stream,
    StreamRecogniser,
    dtw_distances,
    evaluate,
    fit,
    fit_dtw,
    fit_trajectory,
    recognise_stream,
)
from gesture_prims.simulate import GESTURE_NAMES, make_subjects, perform

REPS = 4
RATE = 25.0


def _repetitions(session, rng):
    angles = session.angles + rng.normal(scale=0.5, size=session.angles.shape)
    segs = session.segments
    raw = [angles[a:b] for _, a, b in segs]
    x = np.asarray(gp.resample_many([session.times[a:b] for _, a, b in segs], raw))
    labels = np.array([GESTURE_NAMES[g] for g, _, _ in segs])
    return x, labels, raw, angles


@pytest.fixture(scope="module")
def sim():
    """Three subjects x 8 gestures x 4 repetitions; model data of s1, s2; test data s3."""
    rng = np.random.default_rng(7)
    subjects = make_subjects(3, rng)
    sessions = [perform(s, list(range(8)), REPS, rng, rate=RATE) for s in subjects]
    parts = [_repetitions(s, rng) for s in sessions]
    x = np.concatenate([p[0] for p in parts])
    labels = np.concatenate([p[1] for p in parts])
    groups = np.repeat([s.name for s in subjects], 8 * REPS)
    train = groups != "s3"
    return {
        "x": x,
        "labels": labels,
        "groups": groups,
        "train": train,
        "raw": sum((p[2] for p in parts), []),
        "sessions": sessions,
        "stream_angles": [p[3] for p in parts],
        "rng": rng,
    }


# The placement of every model of the module (and of the command-line runs below): the
# method is not the point here, and one method compiles one selection program (greedy's
# in a few seconds, local's in 10-15 s), shared by every fit of 8 classes, N = 100, K = 6
METHOD = "greedy"


@pytest.fixture(scope="module")
def model(sim):
    """The model of subjects s1 and s2: greedy/det, K = 6."""
    tr = sim["train"]
    return fit(
        sim["x"][tr],
        sim["labels"][tr],
        n_primitives=6,
        method=METHOD,
        density="det",
        groups=sim["groups"][tr],
    )


def test_fit_predict_scores_shapes_and_labels(sim, model):
    test = ~sim["train"]
    x = sim["x"][test]
    assert model.classes == GESTURE_NAMES
    assert model.times.shape == (8, 6) and bool(np.all(model.mask))
    times = np.asarray(model.times)
    assert np.all((times > 0) & (times < 1))
    scores = model.scores(x)
    assert scores.shape == (len(x), 8) and np.all(scores >= 0)
    labels = model.predict(x)
    assert labels.shape == (len(x),) and set(labels) <= set(GESTURE_NAMES)
    assert np.array_equal(labels, np.asarray(GESTURE_NAMES)[scores.argmin(1)])
    rec = model.classify(x)
    assert rec.confidence.shape == (len(x),) and np.all(
        (rec.confidence >= 0) & (rec.confidence <= 1)
    )
    np.testing.assert_allclose(model.scores(x[0]), scores[0])  # one (N, D) repetition
    three = model.at_k(3)
    assert three.mask.sum(axis=1).tolist() == [3] * 8
    np.testing.assert_array_equal(
        np.asarray(three.times)[:, :3], np.asarray(model.times_per_k)[:, 2, :3]
    )
    with pytest.raises(InputError, match="k: expected"):
        model.at_k(7)
    with pytest.raises(InputError, match=r"X: expected repetitions of shape \(M, 100, 4\)"):
        model.scores(x[:, :50])


def test_held_out_subject_accuracy(sim, model):
    # Measured (seed 7): 100 % for greedy/det at k = 6 (local/det: 100 % too) and for the
    # full trajectory, 90.6 % at k = 1 (local: 87.5 %); eight classes, chance 12.5 %. The
    # margins leave room for other platforms.
    test = ~sim["train"]
    truth = sim["labels"][test]
    assert np.mean(model.predict(sim["x"][test]) == truth) >= 0.9
    assert np.mean(model.at_k(1).predict(sim["x"][test]) == truth) >= 0.6
    tr = sim["train"]
    traj = fit_trajectory(sim["x"][tr], sim["labels"][tr], groups=sim["groups"][tr])
    assert np.mean(traj.predict(sim["x"][test]) == truth) >= 0.9
    accepted = model.classify(sim["x"][test]).accepted
    assert accepted.mean() >= 0.85  # measured 100 %: few true gestures answered "none"


def _wrap(d, period):
    return np.where(period > 0, d - period * np.floor(d / np.where(period > 0, period, 1) + 0.5), d)


def _reference_scores(
    x_train, y_train, x, classes, times, tolerance, n_offsets, shrinkage, min_std, period
):
    """The distance of the module docstring as a plain loop: SciPy natural splines,
    circular means, wrapped deviations, regularised covariances, min over the offsets."""
    n = x.shape[1]
    grid = np.linspace(0.0, 1.0, n)
    offsets = np.linspace(-tolerance, tolerance, n_offsets) if tolerance else np.zeros(1)
    out = np.zeros((len(x), len(classes)))
    for c, name in enumerate(classes):
        reps = x_train[y_train == name]
        total = np.zeros(len(x))
        for t in times[c]:
            vals = np.array([CubicSpline(grid, r, bc_type="natural")(t) for r in reps])
            scale = 2 * np.pi / np.where(period > 0, period, 1.0)
            circ = np.arctan2(np.sin(vals * scale).mean(0), np.cos(vals * scale).mean(0))
            mean = np.where(period > 0, circ / scale, vals.mean(0))
            dev = _wrap(vals - mean, period)
            cov = dev.T @ dev / (len(reps) - 1)
            reg = (1 - shrinkage) * cov + shrinkage * np.diag(np.diag(cov)) + min_std**2 * np.eye(4)
            prec = np.linalg.inv(reg)
            for m, rep in enumerate(x):
                spline = CubicSpline(grid, rep, bc_type="natural")
                best = np.inf
                for o in offsets:
                    d = _wrap(spline(np.clip(t + o, 0.0, 1.0)) - mean, period)
                    best = min(best, d @ prec @ d)
                total[m] += best
        out[:, c] = total / len(times[c])
    return out


def test_scores_equal_a_plain_numpy_loop(sim, model):
    tr, test = sim["train"], ~sim["train"]
    x = sim["x"][test][::4]
    x = x.copy()
    x[0, :, 2] += 360.0  # a whole turn of twist: wrapped away
    ref = _reference_scores(
        sim["x"][tr],
        sim["labels"][tr],
        x,
        model.classes,
        np.asarray(model.times),
        0.05,
        11,
        0.1,
        1.0,
        np.asarray(ARM_PERIODS),
    )
    np.testing.assert_allclose(model.scores(x), ref, rtol=1e-8)


def test_periodic_angles_are_wrapped(sim, model):
    """A 360-degree offset of azimuth or twist (the kinematics unwraps them over a whole
    recording) changes neither the model nor the scores."""
    tr, test = sim["train"], ~sim["train"]
    xtr = sim["x"][tr].copy()
    xtr[::3, :, 2] += 360.0
    xtr[1::5, :, 1] -= 360.0
    shifted = fit(
        xtr,
        sim["labels"][tr],
        n_primitives=6,
        method=METHOD,
        density="det",
        groups=sim["groups"][tr],
    )
    np.testing.assert_allclose(np.asarray(shifted.times), np.asarray(model.times))
    xte = sim["x"][test].copy()
    xte[::2, :, 2] -= 720.0
    np.testing.assert_allclose(shifted.scores(xte), model.scores(sim["x"][test]), rtol=1e-7)
    linear = fit(
        xtr,
        sim["labels"][tr],
        n_primitives=6,
        method=METHOD,
        groups=sim["groups"][tr],
        periods=(0, 0, 0, 0),
    )
    assert np.mean(linear.predict(xte) == sim["labels"][test]) < 0.9  # without: lost


def test_time_tolerance_helps_on_speed_warped_repetitions(sim, model):
    """A repetition performed faster in its first half and slower in its second (or the
    reverse): without the tolerance its distance to its own class grows; the tolerance
    takes most of that back. Measured medians (seed 7, warp 0.05): 0.44 of the distance
    without tolerance (0.50 with local/det)."""
    test = ~sim["train"]
    x, truth = sim["x"][test], sim["labels"][test]
    t = np.linspace(0.0, 1.0, x.shape[1])
    warped = np.stack(
        [
            np.asarray(gp.cubic_spline(t, rep, t + (0.05 if i % 2 else -0.05) * np.sin(np.pi * t)))
            for i, rep in enumerate(x)
        ]
    )
    strict = model.with_tolerance(0.0)
    own = np.array([model.classes.index(c) for c in truth])
    rows = np.arange(len(truth))
    d_tol = model.scores(warped)[rows, own]
    d_strict = strict.scores(warped)[rows, own]
    assert np.all(d_tol <= d_strict + 1e-9)  # the window holds dt = 0
    assert np.median(d_tol / d_strict) < 0.7
    # warping hurts the strict distance more than the tolerant one
    grow_strict = np.median(d_strict / strict.scores(x)[rows, own])
    grow_tol = np.median(d_tol / model.scores(x)[rows, own])
    assert grow_tol < grow_strict
    assert np.mean(model.predict(warped) == truth) >= np.mean(strict.predict(warped) == truth)


def _excursion(rest: np.ndarray, rng, seconds: float = 4.0) -> np.ndarray:
    """A made-up motion unlike the eight gestures: the arm swung out to the side and back
    with the elbow flexing and extending (waving), then back to rest."""
    tt = np.arange(int(seconds * RATE)) / RATE
    s = np.sin(np.pi * tt / seconds) ** 2
    out = np.tile(rest, (len(tt), 1)).astype(float)
    out[:, 0] = rest[0] + s * (30.0 - rest[0])
    out[:, 1] = rest[1] + s * (-70.0 - rest[1])
    out[:, 3] = rest[3] + s * (60.0 + 50.0 * np.sin(2 * np.pi * 1.5 * tt) - rest[3])
    return out + rng.normal(scale=0.3, size=out.shape)


def test_none_of_these_for_a_motion_unlike_every_model(sim, model):
    rng = np.random.default_rng(3)
    rest = sim["stream_angles"][2][-1]
    motion = _excursion(rest, rng)
    x = np.asarray(gp.resample(np.arange(len(motion)) / RATE, motion))
    rec = model.classify(x[None])
    assert rec.labels[0] == "none" and not rec.accepted[0]
    assert rec.best[0] in GESTURE_NAMES  # the nearest class is still reported
    assert model.predict(x[None], reject=True)[0] == "none"
    never = fit(
        sim["x"][sim["train"]],
        sim["labels"][sim["train"]],
        n_primitives=6,
        method=METHOD,
        reject_scale=np.inf,
    )
    assert never.classify(x[None]).accepted[0]


def test_stream_recogniser_events(sim, model):
    """The held-out subject's whole session, then the made-up motion: every gesture
    reported once as it ends, most correct, the made-up motion answered none."""
    rng = np.random.default_rng(5)
    session, angles = sim["sessions"][2], sim["stream_angles"][2]
    motion = _excursion(angles[-1], rng)
    tail = np.tile(angles[-1], (40, 1)) + rng.normal(scale=0.2, size=(40, 4))
    stream = np.concatenate([angles, motion, tail])
    times = np.arange(len(stream)) / RATE
    truth = [(GESTURE_NAMES[g], a, b) for g, a, b in session.segments]
    truth.append(("made-up", len(angles), len(angles) + len(motion)))
    rec = StreamRecogniser(model)
    events = recognise_stream(rec, times, stream, chunk_s=0.4)
    assert events == rec.events
    matched = []
    for ev in events:
        inter = [max(0, min(ev.frames[1], b) - max(ev.frames[0], a)) for _, a, b in truth]
        matched.append(int(np.argmax(inter)) if max(inter) > 0 else -1)
    assert -1 not in matched  # nothing spurious
    assert len(set(matched)) == len(matched) == len(truth)  # each gesture once, none missed
    labels = [ev.label for ev in events]
    correct = [labels[i] == truth[j][0] for i, j in enumerate(matched[:-1])]
    assert np.mean(correct) >= 0.9  # measured: all 32
    assert labels[-1] == "none" and not events[-1].accepted
    starts = [ev.start for ev in events]
    assert starts == sorted(starts) and all(
        a.end < b.start for a, b in zip(events, events[1:], strict=False)
    )
    # frame by frame (a live source) gives the same gestures
    live = StreamRecogniser(model)
    cut = truth[4][1]  # the first four gestures
    found = []
    for i in range(cut):
        found += live.push(times[i], stream[i])
    found += live.flush()
    assert [ev.label for ev in found] == labels[:4]
    assert all(abs(a.frames[0] - b.frames[0]) <= 3 for a, b in zip(found, events, strict=False))
    with pytest.raises(InputError, match="strictly increasing"):
        live.push(times[:2], stream[:2])


def test_stream_recogniser_refuses_frames_of_another_d(model):
    rec = StreamRecogniser(model)
    assert rec.n_angles == model.n_angles == 4
    with pytest.raises(InputError, match=r"expected shape \(3, 4\).*4 angles, got \(3, 6\)"):
        rec.push(np.arange(3.0), np.zeros((3, 6)))
    assert rec.push(0.0, np.zeros(4)) == []  # one frame as a (D,) row


@pytest.mark.slow
def test_stream_recogniser_takes_d_from_the_model(sim):
    """A model of two limbs' angles (8: the four and a scaled copy) streams (T, 8) frames
    and finds the held-out session's gestures; four-angle frames are refused."""
    tr = sim["train"]
    extra = lambda a: np.concatenate([a, 0.5 * a], axis=-1)  # noqa: E731
    model8 = fit(
        extra(sim["x"][tr]),
        sim["labels"][tr],
        n_primitives=6,
        method="greedy",
        density="det",
        groups=sim["groups"][tr],
    )
    assert model8.n_angles == 8
    session, angles = sim["sessions"][2], sim["stream_angles"][2]
    truth = [GESTURE_NAMES[g] for g, _, _ in session.segments]
    events = recognise_stream(
        StreamRecogniser(model8), np.arange(len(angles)) / RATE, extra(angles), chunk_s=0.4
    )
    assert len(events) == len(truth)
    assert np.mean([ev.label == t for ev, t in zip(events, truth, strict=True)]) >= 0.9
    with pytest.raises(InputError, match=r"expected shape \(3, 8\).*8 angles, got \(3, 4\)"):
        StreamRecogniser(model8).push(np.arange(3.0), angles[:3])


def _dtw_reference(a, b, band=None, period=None):
    la, lb = len(a), len(b)
    acc = np.full((la, lb), np.inf)
    w = None if band is None else max(band, 1 / (min(la, lb) - 1))
    period = np.zeros(a.shape[1]) if period is None else np.asarray(period)
    for i in range(la):
        for j in range(lb):
            if w is not None and abs(i / (la - 1) - j / (lb - 1)) > w + 1e-9:
                continue
            cost = np.linalg.norm(_wrap(a[i] - b[j], period))
            prev = (
                0.0
                if i == j == 0
                else min(
                    acc[i - 1, j - 1] if i and j else np.inf,
                    acc[i - 1, j] if i else np.inf,
                    acc[i, j - 1] if j else np.inf,
                )
            )
            acc[i, j] = cost + prev
    return acc[-1, -1] / (la + lb)


def test_dtw_matches_the_textbook_recursion():
    rng = np.random.default_rng(0)
    seqs = [np.cumsum(rng.normal(scale=40, size=(rng.integers(5, 30), 4)), 0) for _ in range(5)]
    for band in (None, 0.15):
        got = dtw_distances(seqs, band=band)
        ref = np.array([[_dtw_reference(a, b, band, ARM_PERIODS) for b in seqs] for a in seqs])
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
    plain = dtw_distances(seqs[:2], seqs[2:], periods=(0, 0, 0, 0))
    ref = np.array([[_dtw_reference(a, b) for b in seqs[2:]] for a in seqs[:2]])
    np.testing.assert_allclose(plain, ref, rtol=1e-12)


def test_dtw_groups_skip_the_pairs_within_a_group():
    """With groups, the pairs across groups are the full matrix's, those within NaN (the
    diagonal 0); bad groups are named."""
    rng = np.random.default_rng(1)
    seqs = [np.cumsum(rng.normal(scale=40, size=(rng.integers(5, 30), 4)), 0) for _ in range(6)]
    groups = np.array(["f1", "f2", "f1", "f3", "f2", "f1"])
    full = dtw_distances(seqs)
    got = dtw_distances(seqs, groups=groups)
    within = groups[:, None] == groups[None, :]
    np.testing.assert_array_equal(got[~within], full[~within])
    assert np.all(np.isnan(got[within & ~np.eye(6, dtype=bool)]))
    assert np.all(np.diag(got) == 0)
    with pytest.raises(InputError, match=r"^groups: expected one group per trajectory"):
        dtw_distances(seqs, groups=groups[:3])
    with pytest.raises(InputError, match=r"b given"):
        dtw_distances(seqs[:3], seqs[3:], groups=groups[:3])


def test_dtw_baseline_on_held_out_subject(sim):
    tr = sim["train"]
    raw = sim["raw"]
    clf = fit_dtw([r for r, t in zip(raw, tr, strict=True) if t], sim["labels"][tr])
    test = [r for r, t in zip(raw, tr, strict=True) if not t]
    assert np.mean(clf.predict(test) == sim["labels"][~tr]) >= 0.9  # measured 100 %


@pytest.mark.slow
def test_evaluate_leave_one_subject_out(sim):
    data = LabelledData(
        "test",
        sim["x"],
        sim["labels"],
        sim["groups"],
        sim["raw"],
        [""] * len(sim["labels"]),
        list(GESTURE_NAMES),
        [
            Stream(
                "s3",
                "s3",
                np.arange(len(a)) / RATE,
                a,
                truth=[(GESTURE_NAMES[g], s, e) for g, s, e in sim["sessions"][2].segments],
            )
            for a in sim["stream_angles"][2:]
        ],
    )
    # the model fixture's shapes (8 classes, 8 repetitions each, K = 6), so little compiles
    rcfg = RecognitionConfig(
        k_max=6,
        table_k=6,
        methods=(METHOD,),
        densities=("det",),
        open_set=True,
        stream_method=METHOD,
    )
    res = evaluate(data, rcfg, log=lambda *a: None)
    assert res["protocol"] == "leave-one-subject-out" and len(res["folds"]) == 3
    v = res["variants"]
    placed = f"{METHOD}/det"
    assert set(v) == {placed, "uniform", "trajectory", "trajectory+tolerance", "dtw"}
    assert len(v[placed]["accuracy"]) == 6
    assert v[placed]["accuracy"][5] >= 0.9 and v["dtw"]["accuracy"] >= 0.9
    assert np.sum(v["trajectory"]["confusion"]) == len(sim["labels"])
    assert res["open_set"]["of"] == len(sim["labels"]) and res["open_set"]["rate"] >= 0.8
    s = res["stream"]["total"]
    assert s["truth"] == 8 * REPS and s["duplicates"] == 0 and s["correct"] >= 0.9 * s["truth"]


def test_recognise_command_on_a_saved_dataset(sim, tmp_path):
    """A dataset folder through the command: the json, the table and the figure. The
    placement of the `model` fixture (its folds train on two subjects as it does), so the
    command compiles little of its own."""
    from gesture_prims.io import ManifestRow, save_dataset

    x, labels, groups = sim["x"], sim["labels"], sim["groups"]
    stacked = np.stack([x[labels == g] for g in GESTURE_NAMES])
    rows = [
        ManifestRow(g, i, str(s))
        for gi, g in enumerate(GESTURE_NAMES)
        for i, s in enumerate(groups[labels == g])
    ]
    save_dataset(tmp_path / "data", stacked, GESTURE_NAMES, rows)
    out = tmp_path / "out"
    rc = recognise_main(
        [
            "recognise",
            str(tmp_path / "data"),
            "recognition.open_set=false",
            "recognition.trajectory=false",  # tested above, and two programs of their own
            "--out",
            str(out),
            "--k-max",
            "6",
            "--methods",
            METHOD,
            "--densities",
            "det",
            "--quiet",
        ]
    )
    assert rc == 0
    res = json.loads((out / "recognition.json").read_text())
    assert res["schema"] == "gesture-prims recognition v1"
    assert "dtw" not in res["variants"]  # no raw segments in a saved dataset
    assert set(res["variants"]) == {f"{METHOD}/det", "uniform"}
    assert res["variants"]["greedy/det"]["accuracy"][5] >= 0.9
    text = (out / "recognition.md").read_text()
    assert "| greedy/det |" in text and "--k-max 6" in text
    pytest.importorskip("matplotlib")
    assert (out / "recognition.png").stat().st_size > 1000


@pytest.mark.parametrize(
    "args,words",
    [
        (["no/such/config.toml", "--out", "OUT"], "no such file or folder"),
        (
            ["configs/recognition.toml", "recognition.k_max=zero", "--out", "OUT"],
            "[recognition] k_max: expected an integer",
        ),
        (["configs/recognition.toml", "recognition.methodz=[]", "--out", "OUT"], "unknown key"),
        (["configs/recognition.toml", "--out", "OUT", "--k-max", "0"], "k_max <= 50"),
        (["EMPTY", "--out", "OUT"], "not a data folder"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, words):
    (tmp_path / "empty").mkdir()
    args = [
        a.replace("OUT", str(tmp_path / "out")).replace("EMPTY", str(tmp_path / "empty"))
        for a in args
    ]
    assert recognise_main(["recognise", *args]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gesture-prims recognise: error:")
    assert words in lines[0]


def test_cli_bad_input_no_traceback(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "gesture_prims",
            "recognise",
            "configs/recognition.toml",
            "recognition.tolerance=0.9",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "gesture-prims recognise: error: configs/recognition.toml with override "
        "'recognition.tolerance=0.9': [recognition] "
        "expected 0 <= tolerance < 0.5, n_offsets, n_starts >= 1 and folds >= 2"
    ]


def test_overrides_are_applied_together_then_checked(tmp_path):
    """Overrides only valid together (k_max below the file's table_k, and table_k with
    it) are one change; the result, not each override, is checked."""
    from gesture_prims._config import Config, ConfigError
    from gesture_prims.recognition import load_recognition_config
    from gesture_prims.recognition._rconfig import apply_recognition_overrides

    _, rc = load_recognition_config(
        "configs/recognition.toml", ["recognition.k_max=3", "recognition.table_k=3"]
    )
    assert (rc.k_max, rc.table_k) == (3, 3)
    _, rc = apply_recognition_overrides(
        Config(), RecognitionConfig(), ["recognition.table_k=12", "recognition.k_max=12"]
    )
    assert (rc.k_max, rc.table_k) == (12, 12)
    with pytest.raises(
        ConfigError,
        match=r"override 'recognition.k_max=3': \[recognition\] "
        r"expected 1 <= table_k <= k_max",
    ):
        apply_recognition_overrides(Config(), RecognitionConfig(), ["recognition.k_max=3"])
    # a file that is only consistent with its overrides
    path = tmp_path / "r.toml"
    path.write_text("[recognition]\nk_max = 4\ntable_k = 6\n")
    _, rc = load_recognition_config(path, ["recognition.k_max=8"])
    assert (rc.k_max, rc.table_k) == (8, 6)
    with pytest.raises(ConfigError, match=f"{path} with override 'resampling.n=30'"):
        load_recognition_config(path, ["resampling.n=30"])


def test_main_entry_point_has_recognise(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "gesture_prims",
            "recognise",
            "no/such.toml",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1


@needs_msrc12
def test_msrc12_raw_segments_match_the_repetitions(tmp_path):
    """The experiment's loader reads the raw segments back from the recordings their
    sources name: resampled, they are the pipeline's repetitions."""
    from gesture_prims.recognition import load_recognition_config
    from gesture_prims.recognition._data import load_labelled

    cfg, _ = load_recognition_config(
        "configs/recognition.toml", ["dataset.source=msrc12", f"dataset.path={MSRC12}"]
    )
    data = load_labelled(cfg, tmp_path)
    assert len(data.raw) == len(data.labels) >= 100 and len(data.streams) == 12
    assert len(set(data.subjects)) == 3 and len(data.classes) == 4
    stream = {s.name: s for s in data.streams}
    for i in (0, 40, 90):
        name = data.sources[i].split("[")[0]
        s = stream[name]
        start = next(
            j
            for j in range(len(s.angles))
            if np.array_equal(s.angles[j : j + len(data.raw[i])], data.raw[i])
        )
        x = gp.resample(s.times[start : start + len(data.raw[i])], data.raw[i], n=data.x.shape[1])
        np.testing.assert_allclose(np.asarray(x), data.x[i], atol=1e-9)


def test_bad_training_input():
    x = np.zeros((4, 20, 4)) + np.arange(20)[None, :, None]
    with pytest.raises(InputError, match="one label per repetition"):
        fit(x, ["a", "a", "b"])
    with pytest.raises(InputError, match="class 'b' has 1 repetition"):
        fit(x, ["a", "a", "a", "b"])
    with pytest.raises(InputError, match="method: expected one of"):
        fit(x, ["a", "a", "b", "b"], method="simplex")
    with pytest.raises(InputError, match="none_label"):
        fit(x, ["none", "none", "b", "b"])
    with pytest.raises(InputError, match="tolerance"):
        fit(x, ["a", "a", "b", "b"], tolerance=0.7)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A new simulated subject's FASTRAK recording: the eight gestures once each."""
    from gesture_prims.simulate import simulate_dataset

    out = tmp_path_factory.mktemp("rec")
    ds = simulate_dataset(out, subjects=1, reps=1, seed=11)
    return ds.recordings[0], ds.sessions[0]


def test_recognise_recording_replay_and_follow(model, recording):
    from gesture_prims.recognition import recognise_recording

    path, session = recording
    truth = [GESTURE_NAMES[g] for g, _, _ in session.segments]
    seen = []
    events = recognise_recording(path, model, on_event=seen.append)
    assert [ev.label for ev in events] == truth  # measured: all eight, in order
    assert seen == events
    # follow mode on a recording that no longer grows: the same events, then it stops
    followed = recognise_recording(path, model, follow=True, poll_s=0.05, idle_s=0.3)
    assert [ev.label for ev in followed] == truth


def test_recognise_command_streams_a_recording(sim, recording, tmp_path, capsys):
    """The command fits the stream's model on a saved dataset (the `model` fixture's
    subjects s1 and s2 and placement, so it compiles nothing of its own) and replays the
    recording."""
    from gesture_prims.io import ManifestRow, save_dataset

    tr = sim["train"]
    x, labels, groups = sim["x"][tr], sim["labels"][tr], sim["groups"][tr]
    stacked = np.stack([x[labels == g] for g in GESTURE_NAMES])
    rows = [
        ManifestRow(g, i, str(s)) for g in GESTURE_NAMES for i, s in enumerate(groups[labels == g])
    ]
    save_dataset(tmp_path / "data", stacked, GESTURE_NAMES, rows)
    rc = recognise_main(
        [
            "recognise",
            str(tmp_path / "data"),
            "--out",
            str(tmp_path / "out"),
            "--stream",
            str(recording[0]),
            f"recognition.stream_method={METHOD}",
        ]
    )
    assert rc == 0
    printed = capsys.readouterr().out.strip().splitlines()
    assert len(printed) == 9 and "confidence" in printed[0]
    events = json.loads((tmp_path / "out" / "events.json").read_text())["events"]
    assert [e["label"] for e in events] == [GESTURE_NAMES[g] for g, _, _ in recording[1].segments]


@pytest.mark.unchecked  # a NumPy integer for an int on purpose: the package's own checks
def test_k_max_out_of_range_names_the_override_and_the_key():
    """k_max = 0 (or True) is no count: the RecognitionConfig itself refuses it, and from
    an override the ConfigError names the override and the key."""
    from gesture_prims._config import Config, ConfigError
    from gesture_prims.recognition._rconfig import apply_recognition_overrides

    with pytest.raises(
        ConfigError,
        match=r"^override 'recognition.k_max=0': \[recognition\] "
        r"k_max: expected an integer from 1 to 50, got 0",
    ):
        apply_recognition_overrides(Config(), RecognitionConfig(), ["recognition.k_max=0"])
    with pytest.raises(InputError, match=r"^k_max: expected an integer from 1 to 50, got 51"):
        RecognitionConfig(k_max=51)
    assert RecognitionConfig(k_max=np.int64(4)).k_max == 4


@pytest.mark.unchecked
def test_fit_refuses_a_bool_count_before_any_work(monkeypatch):
    """n_primitives=True was read as 1 and ran a whole fit; now an InputError before the
    moments (the first JAX call) are computed."""
    import gesture_prims.recognition._model as model_module

    def no_work(*args, **kwargs):
        raise AssertionError("the fit started")

    monkeypatch.setattr(model_module, "_moments", no_work)
    x = np.cumsum(np.random.default_rng(0).normal(size=(6, 12, 4)), axis=1)
    for bad in (True, np.True_, 2.0, "2"):
        with pytest.raises(
            InputError,
            match=r"^n_primitives: expected an integer from 1 to "
            r"10, got",
        ):
            gp.recognition.fit(x, ["a"] * 6, n_primitives=bad)
    with pytest.raises(AssertionError, match="the fit started"):  # a valid count gets there
        gp.recognition.fit(x, ["a"] * 6, n_primitives=2)
