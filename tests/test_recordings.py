"""One reader of recording sets (`gesture_prims._recordings`): the manifest as typed rows,
and a recording's arm angles from stations 1-4 alone, for the pipeline and the
recogniser both."""

import numpy as np
import pytest

from gesture_prims import InputError
from gesture_prims._recordings import ManifestRow, arm_frames, read_manifest, recording_angles
from gesture_prims.ingest import attitude_angles, encode_frames, load_recording
from gesture_prims.ingest._recording import RecordingWriter, recording_meta
from gesture_prims.simulate import simulate_dataset
from gesture_prims.simulate._write import START_UNIX, STATUS_RECORD


@pytest.fixture(scope="module")
def recording_set(tmp_path_factory):
    folder = tmp_path_factory.mktemp("set") / "data"
    simulate_dataset(folder, subjects=1, reps=1, seed=3)
    return folder


def _write(out, times, frames, stations):
    """A complete recording of `frames` (bytes each) sent at `times`, one read each."""
    meta = recording_meta(
        port="test",
        baud=115200,
        stations=stations,
        items=(2, 4, 1),
        units="cm",
        format="ascii",
        status_record=STATUS_RECORD,
        start_unix=START_UNIX,
    )
    writer = RecordingWriter(out, meta)
    writer.append_many(np.asarray(times) + 0.004, [len(f) for f in frames], b"".join(frames))
    writer.close({"complete": True, "stop_reason": "duration", "error": None})
    return out


def test_manifest_rows_are_typed(recording_set):
    rows = read_manifest(recording_set)
    assert rows and all(isinstance(r, ManifestRow) for r in rows)
    first = rows[0]
    assert first.source == "recordings/s1"
    assert isinstance(first.start, int) and isinstance(first.stop, int)
    assert 0 <= first.start < first.stop
    assert first.repetition == "1"
    assert {r.subject for r in rows} == {"s1"}


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("gesture,source\nwave,r1\n", r"missing column\(s\) \['subject'\]"),
        ("", r"missing column\(s\) \['subject', 'gesture', 'source'\]"),
        (
            "subject,gesture,source,start,stop\na,wave,r1,3,x\n",
            r"line 2: stop: expected a frame index .* got 'x'",
        ),
        (
            "subject,gesture,source,start,stop\na,wave,r1,-1,4\n",
            r"line 2: start: expected a frame index",
        ),
        (
            "subject,gesture,source,start,stop\na,wave,r1,3,4\na,wave,r1,5,\n",
            r"line 3: expected both start and stop frames or neither",
        ),
    ],
)
def test_bad_manifest_named(tmp_path, text, match):
    (tmp_path / "manifest.csv").write_text(text)
    with pytest.raises(InputError, match=match):
        read_manifest(tmp_path)


def test_no_manifest(tmp_path):
    with pytest.raises(InputError, match="no manifest.csv"):
        read_manifest(tmp_path)


def test_manifest_without_frames(tmp_path):
    (tmp_path / "manifest.csv").write_text("subject,gesture,source\na,wave,r1\n")
    assert read_manifest(tmp_path) == [ManifestRow("a", "wave", "r1")]


def test_other_stations_never_drop_an_arm_frame():
    """Stations picked by number (any column order); a NaN in another station (a fifth
    sensor) leaves the frame in, a NaN in one of the arm's four takes it out."""
    rng = np.random.default_rng(0)
    pos, rot = rng.normal(size=(6, 5, 3)), rng.normal(size=(6, 5, 3, 3))
    pos[0, 0] = np.nan  # station 7: not the arm's
    rot[1, 0] = np.nan
    pos[2, 3] = np.nan  # station 3, the elbow
    rot[3, 1, 0, 0] = np.nan  # station 1, the torso
    complete, p4, r4 = arm_frames([7, 1, 4, 3, 2], pos, rot)
    np.testing.assert_array_equal(complete, [True, True, False, False, True, True])
    np.testing.assert_array_equal(p4[4], pos[4, [1, 4, 3, 2]])
    np.testing.assert_array_equal(r4[5], rot[5, [1, 4, 3, 2]])
    with pytest.raises(InputError, match=r"expected stations 1-4 .* got stations \[1, 2, 4\]"):
        arm_frames([1, 2, 4], pos[:, :3], rot[:, :3])


def test_a_frame_missing_an_arm_station_is_left_out(recording_set, tmp_path):
    """The wrist's record missing in every other frame: those frames are left out, the
    others give the angles of the complete recording."""
    rec = load_recording(recording_set / "recordings" / "s1")
    pos, rot = rec.poses()
    assert rot is not None
    full = ~np.isnan(pos).any(axis=(1, 2)) & ~np.isnan(rot).any(axis=(1, 2, 3))
    pos, rot, t = pos[full][:200], rot[full][:200], rec.times[full][:200]
    att = attitude_angles(rot)
    arm = encode_frames((1, 2, 3), pos[:, :3], att[:, :3])
    wrist = encode_frames((4,), pos[:, 3:], att[:, 3:])
    frames = [a + (w if i % 2 else b"") for i, (a, w) in enumerate(zip(arm, wrist, strict=True))]
    gaps = _write(tmp_path / "gaps", t, frames, (1, 2, 3, 4))
    whole = _write(tmp_path / "whole", t, encode_frames((1, 2, 3, 4), pos, att), (1, 2, 3, 4))

    assert np.isnan(load_recording(gaps).positions[::2, 3]).all()
    t_gaps, a_gaps = recording_angles(gaps)
    t_whole, a_whole = recording_angles(whole)
    assert a_gaps.shape == (100, 4) and a_whole.shape == (200, 4)
    np.testing.assert_array_equal(a_gaps, a_whole[1::2])
    assert np.all(np.diff(t_gaps) > 0)


def test_missing_arm_station_is_an_error(recording_set, tmp_path):
    rec = load_recording(recording_set / "recordings" / "s1")
    pos, rot = rec.poses()
    assert rot is not None
    att = attitude_angles(rot[:50])
    frames = encode_frames((1, 2, 3), pos[:50, :3], att[:, :3])
    three = _write(tmp_path / "three", rec.times[:50], frames, (1, 2, 3))
    with pytest.raises(
        InputError, match=r"three: expected stations 1-4 .* got stations \[1, 2, 3\]"
    ):
        recording_angles(three)


def test_too_few_complete_frames(recording_set, tmp_path):
    rec = load_recording(recording_set / "recordings" / "s1")
    pos, rot = rec.poses()
    assert rot is not None
    frames = encode_frames((1, 2, 3, 4), pos[:5], attitude_angles(rot[:5]))
    short = _write(tmp_path / "short", rec.times[:5], frames, (1, 2, 3, 4))
    assert recording_angles(short)[1].shape == (5, 4)
    with pytest.raises(InputError, match=r"5 complete frame\(s\) .* expected at least 10"):
        recording_angles(short, min_frames=10)
