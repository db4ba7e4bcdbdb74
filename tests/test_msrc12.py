"""Tests of the MSRC-12 reader: the real recordings (when ../shared is there) and small
files written here with known content."""

import numpy as np
import pytest
from conftest import MSRC12, needs_msrc12

from gesture_prims._errors import InputError
from gesture_prims.io import (
    JOINT_NAMES,
    KINECT_MIN_FLEXION,
    LIMB_JOINTS,
    list_msrc12,
    load_msrc12,
    load_msrc12_folder,
    read_msrc12_csv,
    read_msrc12_tags,
)
from gesture_prims.kinematics import LIMBS

# --- small files with known content ---------------------------------------------------------

# A subject 2.8 m from the sensor, facing it: camera x = the subject's right, y up.
_STANDING = {
    "HIP_CENTER": (0.0, 0.0, 2.8),
    "SPINE": (0.0, 0.1, 2.8),
    "SHOULDER_CENTER": (0.0, 0.5, 2.8),
    "HEAD": (0.0, 0.7, 2.8),
    "SHOULDER_LEFT": (-0.2, 0.45, 2.8),
    "ELBOW_LEFT": (-0.2, 0.15, 2.8),
    "WRIST_LEFT": (-0.2, -0.1, 2.8),
    "HAND_LEFT": (-0.2, -0.18, 2.8),
    "SHOULDER_RIGHT": (0.2, 0.45, 2.8),
    "ELBOW_RIGHT": (0.2, 0.15, 2.8),
    "WRIST_RIGHT": (0.2, -0.1, 2.8),
    "HAND_RIGHT": (0.2, -0.18, 2.8),
    "HIP_LEFT": (-0.1, -0.05, 2.8),
    "KNEE_LEFT": (-0.1, -0.5, 2.8),
    "ANKLE_LEFT": (-0.1, -0.9, 2.8),
    "FOOT_LEFT": (-0.1, -0.95, 2.7),
    "HIP_RIGHT": (0.1, -0.05, 2.8),
    "KNEE_RIGHT": (0.1, -0.5, 2.8),
    "ANKLE_RIGHT": (0.1, -0.9, 2.8),
    "FOOT_RIGHT": (0.1, -0.95, 2.7),
}


def _skeleton(n, rng):
    """`(n, 20, 3)`: the standing subject, right arm pointing forward (towards the sensor,
    -z) in every second frame, left arm out to the left in every third; 0.5 mm noise."""
    base = np.array([_STANDING[j] for j in JOINT_NAMES])
    joints = np.repeat(base[None], n, 0) + rng.normal(0, 0.0005, (n, 20, 3))
    fwd = np.arange(n) % 2 == 1
    joints[fwd, 9] = joints[fwd, 8] + [0.0, 0.0, -0.3]
    joints[fwd, 10] = joints[fwd, 8] + [0.0, 0.0, -0.55]
    side = np.arange(n) % 3 == 2
    joints[side, 5] = joints[side, 4] + [-0.3, 0.0, 0.0]
    joints[side, 6] = joints[side, 4] + [-0.55, 0.0, 0.0]
    return joints, fwd, side


def _write(folder, name, stamps, joints, zeros_before=0, zeros_after=0, tags=()):
    lines = []
    for k in range(zeros_before):
        lines.append(" ".join([str(stamps[0] - 33000 * (zeros_before - k))] + ["0"] * 80))
    for s, j in zip(stamps, joints, strict=True):
        xyzw = np.concatenate([j, np.ones((20, 1))], 1).ravel()
        lines.append(" ".join([str(int(s))] + [f"{v:.6f}" for v in xyzw]))
    for k in range(zeros_after):
        lines.append(" ".join([str(stamps[-1] + 33000 * (k + 1))] + ["0"] * 80))
    csv = folder / f"{name}.csv"
    csv.write_text("\n".join(lines) + "\n")
    tag_lines = ["XQPCTick;Tag"] + [f"{t};G3  Push right" for t in tags]
    (folder / f"{name}.tagstream").write_text("\n".join(tag_lines) + "\n")
    return csv


def _ticks(t_us):
    """A tagstream tick that the README's formula maps to `t_us`."""
    return (int(t_us) * 49875) // 1000


@pytest.fixture
def small(tmp_path):
    rng = np.random.default_rng(0)
    n = 40
    stamps = 5_000_000 + np.cumsum(rng.integers(30000, 36000, n))
    joints, fwd, side = _skeleton(n, rng)
    tag_us = [stamps[10] + 4000, stamps[25] - 12000]
    csv = _write(
        tmp_path,
        "P1_2_3_p07",
        stamps,
        joints,
        zeros_before=3,
        zeros_after=2,
        tags=[_ticks(t) for t in tag_us],
    )
    return csv, stamps, joints, fwd, side, tag_us


def test_small_file_round_trip(small):
    csv, stamps, joints, fwd, side, tag_us = small
    rec = load_msrc12(csv)
    assert rec.gesture == 3 and rec.subject == "p07" and rec.instruction == "1_2"
    assert rec.gesture_name == "Push right" and rec.name == "P1_2_3_p07"
    np.testing.assert_array_equal(rec.timestamps, stamps)  # zero frames dropped
    np.testing.assert_array_equal(rec.frames, np.arange(3, 3 + len(stamps)))
    np.testing.assert_allclose(rec.times, (stamps - stamps[0]) / 1e6)
    np.testing.assert_allclose(rec.joints, joints, atol=1e-6)
    assert rec.angles.shape == (len(stamps), 4)
    # right arm: hanging -> elevation -90, forward (towards the sensor) -> elevation 0
    np.testing.assert_allclose(rec.angles[~fwd, 0], -90.0, atol=2.0)
    np.testing.assert_allclose(rec.angles[fwd, :2], 0.0, atol=2.0)
    np.testing.assert_allclose(rec.angles[:, 3], 0.0, atol=2.0)
    # tags: the README's formula, then the nearest frame
    assert rec.tag_names == ("G3  Push right",) * 2
    for k, t in enumerate(tag_us):
        tick = _ticks(t)
        t_us = (tick * 1000 + 49875 // 2) // 49875
        assert abs(t_us - t) <= 1
        assert rec.tag_times[k] == pytest.approx((t_us - stamps[0]) / 1e6)
        assert rec.tag_frames[k] == int(np.argmin(np.abs(stamps - t_us)))
    assert list(rec.tag_frames) == [10, 25]


def test_left_side_is_mirrored(small):
    csv, _, joints, _, side, _ = small
    rec = load_msrc12(csv, limbs="left_arm")
    # the left arm out to the subject's left reads like a right arm pointing right
    np.testing.assert_allclose(rec.angles[side, 1], 90.0, atol=2.0)
    np.testing.assert_allclose(rec.angles[side, 0], 0.0, atol=2.0)
    np.testing.assert_allclose(rec.angles[~side, 0], -90.0, atol=2.0)


def test_tags_can_be_skipped(small, tmp_path):
    csv = small[0]
    (tmp_path / "P1_2_3_p07.tagstream").unlink()
    with pytest.raises(InputError, match="tagstream"):
        load_msrc12(csv)
    rec = load_msrc12(csv, tags=False)
    assert rec.tag_frames.shape == (0,) and rec.tag_names == ()


def test_folder_listing(small, tmp_path):
    rng = np.random.default_rng(1)
    stamps = 1_000_000 + 33000 * np.arange(10)
    _write(tmp_path, "P1_1_1_p02", stamps, _skeleton(10, rng)[0])
    (tmp_path / "notes.csv").write_text("not a recording\n")
    assert [p.name for p in list_msrc12(tmp_path)] == ["P1_1_1_p02.csv", "P1_2_3_p07.csv"]
    recs = load_msrc12_folder(tmp_path)
    assert [r.name for r in recs] == ["P1_1_1_p02", "P1_2_3_p07"]
    assert recs.skipped == () and recs.report() == ""
    assert [r.name for r in load_msrc12_folder(tmp_path, gesture=3)] == ["P1_2_3_p07"]
    with pytest.raises(InputError, match="no recording of gesture 5"):
        load_msrc12_folder(tmp_path, gesture=5)
    with pytest.raises(InputError, match="not found"):
        load_msrc12_folder(tmp_path / "missing")


def _bad_csv(tmp_path, text, name="P1_1_1_p01"):
    path = tmp_path / f"{name}.csv"
    path.write_text(text)
    (tmp_path / f"{name}.tagstream").write_text("XQPCTick;Tag\n")
    return path


def _row(stamp, value="0.5"):
    return " ".join([str(stamp)] + [value] * 80)


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "no frames"),
        (_row(1) + "\n" + " ".join(["2"] + ["0.5"] * 79) + "\n", "line 2 has 80 values"),
        (_row(1) + "\n" + _row(2, "abc") + "\n", "line 2, column 2: 'abc' is not a number"),
        (_row(1) + "\n" + _row("2.5") + "\n", "line 2: timestamp '2.5'"),
        (_row(1) + "\n" + _row(2, "nan") + "\n", "line 2: NaN"),
        (_row(0, "0") + "\n" + _row(1, "0") + "\n", "0 frame"),
        (_row(5) + "\n" + _row(5) + "\n", "does not increase"),
    ],
)
def test_bad_csv_names_the_file(tmp_path, text, match):
    path = _bad_csv(tmp_path, text)
    with pytest.raises(InputError, match=match) as err:
        load_msrc12(path)
    assert str(path) in str(err.value)


def test_bad_names_and_sides(tmp_path, small):
    with pytest.raises(InputError, match="not found"):
        load_msrc12(tmp_path / "P1_1_1_p99.csv")
    path = _bad_csv(tmp_path, _row(1) + "\n", name="recording")
    with pytest.raises(InputError, match="P<A>_<B>_<C>A_p<D>"):
        load_msrc12(path)
    with pytest.raises(InputError, match="unknown limb"):
        load_msrc12(small[0], limbs=("right_arm", "tail"))


def test_coinciding_joints_name_the_file(tmp_path):
    rng = np.random.default_rng(2)
    joints, _, _ = _skeleton(5, rng)
    joints[2, 9] = joints[2, 8]  # elbow on the shoulder
    csv = _write(tmp_path, "P1_1_1_p03", 1000 + 33000 * np.arange(5), joints)
    with pytest.raises(InputError, match="zero-length") as err:
        load_msrc12(csv)
    assert "P1_1_1_p03.csv" in str(err.value)


@pytest.mark.parametrize(
    "text, match",
    [
        ("Tick;Name\n", "header"),
        ("XQPCTick;Tag\nabc;G1\n", "line 2"),
        ("XQPCTick;Tag\n123\n", "line 2"),
    ],
)
def test_bad_tagstream(tmp_path, text, match):
    path = tmp_path / "x.tagstream"
    path.write_text(text)
    with pytest.raises(InputError, match=match):
        read_msrc12_tags(path)


def test_tag_outside_the_recording(tmp_path, small):
    csv, stamps = small[0], small[1]
    far = _ticks(stamps[-1] + 5_000_000)
    (tmp_path / "P1_2_3_p07.tagstream").write_text(f"XQPCTick;Tag\n{far};G3  Push right\n")
    with pytest.raises(InputError, match="outside the recording"):
        load_msrc12(csv)


# --- the real recordings --------------------------------------------------------------------


def _plain_limb_angles(joints, a, b, c, mirror, min_flexion):
    """DESIGN.md's four angles of the limb with joints a, b, c (e.g. shoulder, elbow,
    wrist), frame by frame in plain NumPy, independent of `gesture_prims.kinematics`:
    the torso frame (forward, right, down) from the spine, shoulder centre and shoulders;
    elevation and azimuth the rotation vector (0, el, az) of the smallest rotation taking
    the forward axis to the upper segment (Rodrigues); twist the forearm's angle in that
    rotation's frame (from its up and right axes); flexion the angle between the
    segments. `(T, 4)` degrees; twist NaN where flexion < min_flexion (undefined)."""
    out = np.empty((len(joints), 4))
    flip = np.array([1.0, -1.0, 1.0]) if mirror else np.ones(3)
    for f, jt in enumerate(joints):
        down = -(jt[2] - jt[1]) / np.linalg.norm(jt[2] - jt[1])
        right = jt[8] - jt[4]
        right = right - right.dot(down) * down
        right /= np.linalg.norm(right)
        torso = np.column_stack([np.cross(right, down), right, down])
        u = torso.T @ (jt[b] - jt[a]) * flip
        v = torso.T @ (jt[c] - jt[b]) * flip
        u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
        theta = np.arccos(np.clip(u[0], -1.0, 1.0))
        axis = np.cross([1.0, 0.0, 0.0], u)
        axis = axis / np.linalg.norm(axis)
        cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        swing = np.eye(3) + np.sin(theta) * cross + (1 - np.cos(theta)) * cross @ cross
        flexion = np.degrees(np.arccos(np.clip(u.dot(v), -1.0, 1.0)))
        twist = np.degrees(np.arctan2(v.dot(swing[:, 1]), v.dot(-swing[:, 2])))
        out[f] = (
            np.degrees(theta * axis[1]),
            np.degrees(theta * axis[2]),
            twist if flexion >= min_flexion else np.nan,
            flexion,
        )
    return out


def _assert_angles(got, want):
    """`got` equals `want` (`_plain_limb_angles`); the twist up to whole turns, where
    defined."""
    np.testing.assert_allclose(got[:, [0, 1, 3]], want[:, [0, 1, 3]], atol=1e-7)
    defined = ~np.isnan(want[:, 2])
    turn = (got[defined, 2] - want[defined, 2] + 180.0) % 360.0 - 180.0
    np.testing.assert_allclose(turn, 0.0, atol=1e-6)


@needs_msrc12
def test_every_real_file_loads():
    recs = load_msrc12_folder(MSRC12)
    assert len(recs) == len(list(MSRC12.glob("P*.csv"))) >= 1
    assert [r.name for r in recs] == sorted(r.name for r in recs)
    for rec in recs:
        stamps, raw = read_msrc12_csv(rec.path)
        skeleton = np.abs(raw).sum(axis=(1, 2)) > 0
        lead = int(np.argmax(skeleton))
        assert lead >= 1  # the README: leading frames without a skeleton
        assert rec.frames[0] == lead and np.all(skeleton[rec.frames])
        assert np.count_nonzero(skeleton) == len(rec.times)
        assert rec.times[0] == 0.0 and np.all(np.diff(rec.times) > 0)
        assert 25.0 < rec.rate < 35.0  # ~30 Hz
        assert rec.joints.shape == (len(rec.times), 20, 3)
        assert 1.5 < np.median(rec.joints[:, 1, 2]) < 4.0  # metres from the sensor
        # right shoulder at the larger x, shoulder centre above the spine (y up)
        assert np.median(rec.joints[:, 8, 0] - rec.joints[:, 4, 0]) > 0.2
        assert np.median(rec.joints[:, 2, 1] - rec.joints[:, 1, 1]) > 0.1
        want = _plain_limb_angles(rec.joints, 8, 9, 10, False, KINECT_MIN_FLEXION)
        _assert_angles(rec.angles, want)
        assert np.mean(~np.isnan(want[:, 2])) > 0.5  # the twist is mostly defined
        # tags: one per tagstream line, the formula, the nearest kept frame
        ticks = [
            int(line.split(";")[0])
            for line in rec.path.with_suffix(".tagstream").read_text().splitlines()[1:]
            if line
        ]
        t_us = np.array([(t * 1000 + 49875 // 2) // 49875 for t in ticks])
        assert len(rec.tag_frames) == len(ticks) >= 8
        nearest = np.argmin(np.abs(rec.timestamps[None, :] - t_us[:, None]), axis=1)
        np.testing.assert_array_equal(rec.tag_frames, nearest)
        np.testing.assert_allclose(rec.tag_times, (t_us - rec.timestamps[0]) / 1e6)
        assert np.all(np.abs(rec.times[rec.tag_frames] - rec.tag_times) < 0.05)
        assert rec.tag_names[0].startswith(f"G{rec.gesture} ")


@needs_msrc12
def test_real_arm_comes_back_to_hanging():
    """The README: between repetitions the arms go back to (nearly) hanging."""
    for rec in load_msrc12_folder(MSRC12):
        assert np.percentile(rec.angles[:, 0], 10) < -75, rec.name  # elevation
        assert np.percentile(rec.angles[:, 0], 90) > -60, rec.name  # and it does gesture


@needs_msrc12
def test_real_left_side_uses_the_left_joints():
    rec = load_msrc12_folder(MSRC12, gesture=1)[0]  # "lift outstretched arms": both arms
    left = load_msrc12(rec.path, limbs="left_arm")
    _assert_angles(left.angles, _plain_limb_angles(left.joints, 4, 5, 6, True, KINECT_MIN_FLEXION))
    # both arms rise together: the elevations correlate
    assert np.corrcoef(rec.angles[:, 0], left.angles[:, 0])[0, 1] > 0.8


# --- file names, limbs and the folder report -------------------------------------------------


def test_both_file_name_forms_and_a_lower_case_tagstream(tmp_path):
    """The published names: P<A>_<B>_<C>_p<D> and P<A>_<B>_<C>A_p<D> (two instructions);
    one tagstream of the dataset is spelt with a lower-case p."""
    rng = np.random.default_rng(3)
    stamps = 1_000_000 + 33000 * np.arange(12)
    _write(tmp_path, "P1_1_1A_p19", stamps, _skeleton(12, rng)[0], tags=[_ticks(stamps[4])])
    _write(tmp_path, "P2_1_2A_p12", stamps, _skeleton(12, rng)[0], tags=[_ticks(stamps[6])])
    (tmp_path / "P2_1_2A_p12.tagstream").rename(tmp_path / "p2_1_2A_p12.tagstream")
    _write(tmp_path, "P3_2_10_p05", stamps, _skeleton(12, rng)[0], tags=[_ticks(stamps[2])])
    a = load_msrc12(tmp_path / "P1_1_1A_p19.csv")
    assert (a.gesture, a.subject, a.instruction) == (1, "p19", "1_1A")
    b = load_msrc12(tmp_path / "P2_1_2A_p12")
    assert (b.gesture, b.instruction) == (2, "2_1A")
    assert b.tag_path.name == "p2_1_2A_p12.tagstream" and list(b.tag_frames) == [6]
    c = load_msrc12(tmp_path / "P3_2_10_p05.csv")
    assert (c.gesture, c.instruction) == (10, "3_2")
    found = load_msrc12_folder(tmp_path)
    assert [r.name for r in found] == ["P1_1_1A_p19", "P2_1_2A_p12", "P3_2_10_p05"]
    assert found.skipped == ()
    assert [n.reason for n in found.notes] == ["tagstream found as p2_1_2A_p12.tagstream"]
    assert [r.name for r in load_msrc12_folder(tmp_path, subjects=["p05"])] == ["P3_2_10_p05"]


def test_folder_names_and_steps_over_every_failure_kind(tmp_path):
    """Each kind the published dataset has: no skeleton, a tagstream without its csv (the
    missing blob), a csv without a tagstream, tags outside the recording, plus a malformed
    line. The good files load; each bad one is named with its reason."""
    rng = np.random.default_rng(4)
    stamps = 1_000_000 + 33000 * np.arange(12)
    good = _write(tmp_path, "P1_1_3_p01", stamps, _skeleton(12, rng)[0], tags=[_ticks(stamps[3])])
    _write(tmp_path, "P1_1_3_p02", stamps, np.zeros((12, 20, 3)), tags=[_ticks(stamps[3])])
    _write(tmp_path, "P1_1_3_p03", stamps, _skeleton(12, rng)[0]).unlink()  # tagstream only
    _write(tmp_path, "P1_1_3_p04", stamps, _skeleton(12, rng)[0])
    (tmp_path / "P1_1_3_p04.tagstream").unlink()  # csv only
    _write(
        tmp_path,
        "P1_1_3_p05",
        stamps,
        _skeleton(12, rng)[0],
        tags=[_ticks(stamps[0] - 700_000), _ticks(stamps[5]), _ticks(stamps[8])],
    )
    bad = _write(tmp_path, "P1_1_3_p06", stamps, _skeleton(12, rng)[0])
    bad.write_text(bad.read_text().replace("\n", "\n1 2 3\n", 1))
    found = load_msrc12_folder(tmp_path, limbs=LIMBS)
    assert [r.name for r in found] == ["P1_1_3_p01", "P1_1_3_p05"]
    assert found.recordings[0].path == good and found.recordings[0].angles.shape == (12, 16)
    reasons = {s.path.name: s.reason for s in found.skipped}
    assert set(reasons) == {
        "P1_1_3_p02.csv",
        "P1_1_3_p03.tagstream",
        "P1_1_3_p04.csv",
        "P1_1_3_p06.csv",
    }
    assert "0 frame(s) with a skeleton" in reasons["P1_1_3_p02.csv"]
    assert "no csv" in reasons["P1_1_3_p03.tagstream"]
    assert "tagstream file not found" in reasons["P1_1_3_p04.csv"]
    assert "line 2 has 3 values" in reasons["P1_1_3_p06.csv"]
    # the early tag is dropped (and noted), the other two kept
    late = found.recordings[1]
    assert list(late.tag_frames) == [5, 8] and list(late.dropped_tags) == [2]
    assert [n.path.name for n in found.notes] == ["P1_1_3_p05.csv"]
    report = found.report().splitlines()
    assert len(report) == 5 and report[0].startswith("skipped P1_1_3_p02.csv: ")
    # a single file stays strict unless told to drop
    with pytest.raises(InputError, match="outside the recording"):
        load_msrc12(tmp_path / "P1_1_3_p05.csv")


def test_limb_sets_concatenate_each_limbs_angles(small):
    csv, _, joints, fwd, side, _ = small
    every = load_msrc12(csv, limbs=LIMBS)
    assert every.limbs == LIMBS and every.angles.shape == (len(joints), 16)
    for i, limb in enumerate(LIMBS):
        one = load_msrc12(csv, limbs=limb)
        np.testing.assert_allclose(every.angles[:, 4 * i : 4 * i + 4], one.angles)
        a, b, c = LIMB_JOINTS[limb]
        _assert_angles(
            one.angles,
            _plain_limb_angles(one.joints, a, b, c, limb.startswith("left"), KINECT_MIN_FLEXION),
        )
    # the standing legs hang straight down, like a hanging arm
    np.testing.assert_allclose(every.angles[:, [8, 12]], -90.0, atol=2.0)
    np.testing.assert_allclose(every.angles[:, [11, 15]], 0.0, atol=2.0)
