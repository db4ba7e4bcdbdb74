"""Tests of the dataset format: save/load round trips and every check on load."""

import csv
import dataclasses
import json

import numpy as np
import pytest
from conftest import MSRC12, needs_msrc12, random_gestures
from test_segment import make_stream

from gesture_prims import SegmentParams, build_dataset, msrc12_dataset
from gesture_prims._errors import InputError
from gesture_prims._segment import segment_params
from gesture_prims.io import Dataset, ManifestRow, Recording, load_dataset, save_dataset


def _data(rng, g=3, r=5, n=20, counts=(5, 3, 4)):
    x = random_gestures(rng, g, r, n) - 90.0  # degrees, hanging arm around -90
    for gi, c in enumerate(counts):
        x[gi, c:] = np.nan
    return x, [f"gesture {i}" for i in range(g)], np.array(counts)


def _manifest(names, counts):
    return [
        ManifestRow(
            names[g],
            i,
            subject=f"s{i % 2}",
            repetition=i + 1,
            source=f"recordings/{names[g]}.csv",
            start=10 * i,
            stop=10 * i + 7,
        )
        for g in range(len(names))
        for i in range(counts[g])
    ]


def test_round_trip(tmp_path, rng):
    x, names, counts = _data(rng)
    rows = _manifest(names, counts)
    folder = save_dataset(
        tmp_path / "ds", x, names, rows, counts, spacing="arclength", extra={"note": "test"}
    )
    ds = load_dataset(folder)
    assert isinstance(ds, Dataset) and ds.folder == folder
    np.testing.assert_array_equal(ds.X, x)  # NaN padding included
    assert ds.names == tuple(names)
    np.testing.assert_array_equal(ds.counts, counts)
    assert ds.manifest == tuple(rows)
    assert ds.meta["units"] == "degrees" and ds.meta["spacing"] == "arclength"
    assert ds.meta["angle_names"] == ["elevation", "azimuth", "twist", "flexion"]
    assert (ds.meta["n_gestures"], ds.meta["max_repetitions"], ds.meta["n_samples"]) == (3, 5, 20)
    assert ds.meta["extra"] == {"note": "test"} and ds.meta["package_version"]
    np.testing.assert_array_equal(ds.repetitions("gesture 1"), x[1, :3])
    np.testing.assert_array_equal(ds.repetitions(2), x[2, :4])
    # plain arrays only: readable without pickles, names are unicode
    with np.load(folder / "dataset.npz", allow_pickle=False) as npz:
        assert set(npz.files) == {"X", "names", "counts"}
        assert npz["names"].dtype.kind == "U" and npz["X"].dtype == np.float64
    assert sorted(p.name for p in folder.iterdir()) == ["dataset.npz", "manifest.csv", "meta.json"]


def test_counts_inferred_and_default_manifest(tmp_path, rng):
    x, names, counts = _data(rng)
    ds = load_dataset(save_dataset(tmp_path, x, names))
    np.testing.assert_array_equal(ds.counts, counts)
    assert [(m.gesture, m.index) for m in ds.manifest] == [
        (names[g], i) for g in range(3) for i in range(counts[g])
    ]
    assert all(m.subject == "" and m.start is None and m.repetition is None for m in ds.manifest)
    with open(tmp_path / "manifest.csv", newline="") as f:
        header = next(csv.reader(f))
    assert header == ["gesture", "index", "subject", "repetition", "source", "start", "stop"]


def test_manifest_as_mappings(tmp_path, rng):
    x, names, counts = _data(rng, counts=(5, 5, 5))
    rows = [{"gesture": names[g], "index": i, "subject": "p1"} for g in range(3) for i in range(5)]
    ds = load_dataset(save_dataset(tmp_path, x, names, rows))
    assert all(m.subject == "p1" for m in ds.manifest)


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda x, n, c, m: (x[..., :3], n, c, m), r"\(G, R, N, 4\)"),
        (lambda x, n, c, m: (np.nan_to_num(x).astype(np.int64), n, c, m), "float"),
        (lambda x, n, c, m: (x, n[:2], c, m), "expected 3 names"),
        (lambda x, n, c, m: (x, [n[0], n[0], n[2]], c, m), "unique"),
        (lambda x, n, c, m: (x, n, np.array([5, 3, 6]), m), "count 6"),
        (lambda x, n, c, m: (x, n, np.array([5, 2, 4]), m), "padding"),
        (lambda x, n, c, m: (x, n, np.array([5, 4, 4]), m), "NaN in gesture 'gesture 1'"),
        (lambda x, n, c, m: (np.deg2rad(x), n, c, m), "radians"),
        (lambda x, n, c, m: (x * 100.0, n, c, m), "3600"),
        (lambda x, n, c, m: (x, n, c, m[:-1]), "no row for 1 repetition"),
        (lambda x, n, c, m: (x, n, c, m + [m[0]]), "repeats"),
        (lambda x, n, c, m: (x, n, c, [ManifestRow("other", 0)] + m[1:]), "'other'"),
        (lambda x, n, c, m: (x, n, c, [ManifestRow(n[0], 7)] + m[1:]), "index 7"),
        (lambda x, n, c, m: (x, n, c, [ManifestRow(n[0], 0, start=5)] + m[1:]), "start 5"),
        (
            lambda x, n, c, m: (x, n, c, [ManifestRow(n[0], 0, start=5, stop=5)] + m[1:]),
            "start < stop",
        ),
        (
            lambda x, n, c, m: (x, n, c, [{"gesture": n[0], "index": 0, "when": 1}] + m[1:]),
            "unknown column",
        ),
    ],
)
def test_save_rejects_bad_input_and_writes_nothing(tmp_path, rng, change, match):
    x, names, counts = _data(rng)
    x, names, counts, rows = change(x, names, counts, _manifest(names, counts))
    with pytest.raises(InputError, match=match):
        save_dataset(tmp_path / "ds", x, names, manifest=rows, counts=counts)
    assert not (tmp_path / "ds").exists()


def test_nan_inside_a_repetition_is_an_error(tmp_path, rng):
    x, names, counts = _data(rng)
    x[0, 2, 7, 1] = np.nan
    with pytest.raises(InputError, match=r"gesture 'gesture 0' repetition 2 sample 7 \(azimuth\)"):
        save_dataset(tmp_path, x, names, counts=counts)


@pytest.fixture
def saved(tmp_path, rng):
    x, names, counts = _data(rng)
    folder = save_dataset(tmp_path / "ds", x, names, _manifest(names, counts), counts)
    return folder, x, names, counts


def _edit_json(path, **changes):
    meta = json.loads(path.read_text())
    meta.update(changes)
    path.write_text(json.dumps(meta))


def _rewrite_npz(folder, **arrays):
    with np.load(folder / "dataset.npz", allow_pickle=False) as npz:
        data = {k: npz[k] for k in npz.files}
    data.update(arrays)
    data = {k: v for k, v in data.items() if v is not None}
    np.savez(folder / "dataset.npz", **data)


@pytest.mark.parametrize(
    "tamper, match",
    [
        (lambda f: _edit_json(f / "meta.json", units="radians"), "units is 'radians'"),
        (lambda f: _edit_json(f / "meta.json", format="other"), "format"),
        (lambda f: _edit_json(f / "meta.json", format_version=9), "format_version"),
        (lambda f: _edit_json(f / "meta.json", n_samples=50), "n_samples is 50"),
        (lambda f: _edit_json(f / "meta.json", angle_names=["a", "b", "c", "d"]), "angle_names"),
        (lambda f: _edit_json(f / "meta.json", spacing="space"), "spacing"),
        (lambda f: (f / "meta.json").write_text("{not json"), "not valid JSON"),
        (lambda f: (f / "meta.json").unlink(), "meta.json: missing"),
        (lambda f: (f / "manifest.csv").unlink(), "manifest.csv: missing"),
        (lambda f: (f / "dataset.npz").unlink(), "dataset.npz: missing"),
        (lambda f: (f / "dataset.npz").write_bytes(b"not a zip"), "not an .npz"),
        (lambda f: _rewrite_npz(f, names=np.array(["a", "b", "c"], dtype=object)), "pickled"),
        (lambda f: _rewrite_npz(f, names=None), r"no array \['names'\]"),
        (lambda f: _rewrite_npz(f, names=np.arange(3)), "strings"),
        (lambda f: _rewrite_npz(f, counts=np.array([5, 3])), "counts"),
        (
            lambda f: _rewrite_npz(
                f, X=np.full((3, 5, 20, 4), -1.5, np.float32), counts=np.array([5, 5, 5])
            ),
            "radians",
        ),
        (lambda f: (f / "manifest.csv").write_text("gesture,index\ngesture 0,0\n"), "header"),
        (
            lambda f: (f / "manifest.csv").write_text(
                (f / "manifest.csv").read_text().replace("gesture 2,3,", "gesture 2,x,")
            ),
            "index",
        ),
        (
            lambda f: (f / "manifest.csv").write_text(
                "\n".join((f / "manifest.csv").read_text().splitlines()[:-1]) + "\n"
            ),
            "no row for 1 repetition",
        ),
    ],
)
def test_load_checks_and_says_what_is_wrong(saved, tamper, match):
    folder = saved[0]
    tamper(folder)
    with pytest.raises(InputError, match=match):
        load_dataset(folder)


def test_load_missing_folder(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_dataset(tmp_path / "nothing")


def test_nan_in_padding_only_is_checked_on_load(saved):
    folder, x, _, _ = saved
    bad = x.copy()
    bad[1, 4] = 1.0  # a padding row of gesture 1 holding numbers
    _rewrite_npz(folder, X=bad)
    with pytest.raises(InputError, match="padding"):
        load_dataset(folder)


def test_counts_missing_means_all_rows(tmp_path, rng):
    x, names, _ = _data(rng, counts=(5, 5, 5))
    folder = save_dataset(tmp_path, x, names)
    _rewrite_npz(folder, counts=None)
    np.testing.assert_array_equal(load_dataset(folder).counts, [5, 5, 5])


def test_build_dataset_from_continuous_recordings(tmp_path):
    recs = []
    truth = {}
    for k, (gesture, subject) in enumerate([("wave", "a"), ("wave", "b"), ("point", "a")]):
        rng = np.random.default_rng(k)
        times, angles, frames = make_stream(rng, 25.0, n_gestures=3 + k)
        recs.append(Recording(gesture, subject, f"{gesture}-{subject}.csv", times, angles))
        truth[(gesture, subject)] = frames
    ds = build_dataset(recs, n=30)
    assert ds.names == ("wave", "point")
    np.testing.assert_array_equal(ds.counts, [3 + 4, 5])
    assert ds.X.shape == (2, 7, 30, 4) and np.all(np.isnan(ds.X[1, 5:]))
    assert ds.meta["extra"]["segment_params"]["start_speed"] > 0
    wave_b = [m for m in ds.manifest if m.source == "wave-b.csv"]
    assert [m.index for m in wave_b] == [3, 4, 5, 6] and [m.repetition for m in wave_b] == [
        1,
        2,
        3,
        4,
    ]
    for m in wave_b:  # the manifest's frames are the true gestures'
        a, b = truth[("wave", "b")][m.repetition - 1]
        assert abs(m.start - a) <= 4 and abs(m.stop - b) <= 4
    loaded = load_dataset(
        save_dataset(tmp_path, ds.X, ds.names, ds.manifest, ds.counts, extra=ds.meta["extra"])
    )
    np.testing.assert_array_equal(loaded.X, ds.X)
    assert loaded.manifest == ds.manifest
    with pytest.raises(InputError, match="quiet.csv: no gesture"):
        t = np.arange(100) / 25.0
        build_dataset([Recording("x", "a", "quiet.csv", t, np.tile([-88.0, 0, 0, 10], (100, 1)))])


@pytest.mark.unchecked  # a dict on purpose, where the annotation says SegmentParams
def test_segment_params_refuse_what_is_not_segment_params():
    with pytest.raises(InputError, match="params: expected a SegmentParams or None, got dict"):
        segment_params({"start_speed": 30.0})
    with pytest.raises(InputError, match="params: expected a SegmentParams or None, got dict"):
        build_dataset([], params={"start_speed": 30.0})


def test_segment_params_resolved_once_and_recorded():
    p = SegmentParams(stop_speed=15.0)
    assert segment_params() == SegmentParams() and segment_params(p) is p
    assert segment_params(p, start_speed=30.0) == dataclasses.replace(p, start_speed=30.0)
    with pytest.raises(InputError, match=r"unknown parameter\(s\) \['start_sped'\]"):
        segment_params(p, start_sped=30.0)
    times, angles, _ = make_stream(np.random.default_rng(0), 25.0, n_gestures=3)
    ds = build_dataset(
        [Recording("wave", "a", "w.csv", times, angles)], n=20, params=p, start_speed=30.0
    )
    assert ds.meta["extra"]["segment_params"] == {
        **dataclasses.asdict(SegmentParams()),
        "stop_speed": 15.0,
        "start_speed": 30.0,
    }


@needs_msrc12
def test_msrc12_dataset(tmp_path):
    from gesture_prims.io import load_msrc12_folder

    recs = load_msrc12_folder(MSRC12)
    ds = msrc12_dataset(MSRC12, n=30)  # the canonical test size (conftest.CANON_N)
    ids = sorted({r.gesture for r in recs})
    assert ds.names == tuple(
        f"G{g} {next(r.gesture_name for r in recs if r.gesture == g)}" for g in ids
    )
    # about one repetition per tagged action point (the segmentation acceptance: one
    # untagged lift before the first tag of P2_2_1_p05 is a repetition too)
    tags = np.array([sum(len(r.tag_frames) for r in recs if r.gesture == g) for g in ids])
    assert np.all(np.abs(ds.counts - tags) <= np.ceil(0.05 * tags)), (ds.counts, tags)
    assert ds.X.shape == (len(ids), ds.counts.max(), 30, 4) and ds.skipped == ()
    for m in ds.manifest:
        assert m.source.endswith(".csv") and m.subject.startswith("p") and m.stop > m.start
    loaded = load_dataset(
        save_dataset(tmp_path, ds.X, ds.names, ds.manifest, ds.counts, extra=ds.meta["extra"])
    )
    np.testing.assert_array_equal(loaded.X, ds.X)
