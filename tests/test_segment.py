"""Tests of `segment_gestures`: synthetic continuous streams and the MSRC-12 recordings."""

import dataclasses

import numpy as np
import pytest
from conftest import MSRC12, needs_msrc12

from gesture_prims._errors import InputError
from gesture_prims._resample import resample
from gesture_prims._segment import (
    SegmentParams,
    segment_gestures,
    segment_overlap,
    segment_signals,
    split_repetitions,
)

# --- a synthetic continuous stream ---------------------------------------------------------


def _min_jerk(tau):
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10 - 15 * tau + 6 * tau**2)


def make_stream(
    rng, rate, n_gestures=6, noise=0.8, rest=None, between=None, stop=(0.2, 0.5), glitches=0
):
    """A continuous recording: rest, then gestures separated by rest.

    Rest: the arm hanging (elevation -85..-90, flexion 5..15) with slow drift and
    tracker noise (`noise` degrees, white). A gesture rises from the rest pose to one or
    two key poses, stops at each for `stop` seconds (uniform), and returns, every move a
    minimum-jerk profile of 0.5-1.0 s. `between` (default: the rest pose) is the pose
    held between repetitions. Frame times jitter by +-25 % around 1/rate. `glitches`
    elbow spikes of 1-2 frames to 150-170 degrees are added, as Kinect v1 does.

    Returns `times (T,)`, `angles (T, 4)`, true `[start, stop)` frames `(M, 2)`.
    """
    if rest is None:
        rest = np.array(
            [rng.uniform(-90, -85), rng.uniform(0, 10), rng.uniform(-20, 20), rng.uniform(5, 15)]
        )
    between = rest if between is None else between
    t = rng.uniform(1.0, 2.0)
    way = [(0.0, rest), (t, rest)]
    home = rest
    truth = []
    for _ in range(n_gestures):
        start = t
        for k in range(rng.integers(1, 3)):
            key = np.array(
                [
                    rng.uniform(-30, 70) if k == 0 else rng.uniform(-50, 70),
                    rng.uniform(-30, 80),
                    rng.uniform(-60, 60),
                    rng.uniform(10, 110),
                ]
            )
            t += rng.uniform(0.5, 1.0)
            way.append((t, key))
            t += rng.uniform(*stop)
            way.append((t, key))
        home = between
        t += rng.uniform(0.5, 1.0)
        way.append((t, home))
        truth.append((start, t))
        t += rng.uniform(1.0, 2.5)
        way.append((t, home))
    total = t
    dt = (1 + rng.uniform(-0.25, 0.25, int(total * rate) + 10)) / rate
    times = np.cumsum(dt) - dt[0]
    times = times[times < total]
    wt = np.array([w[0] for w in way])
    wp = np.array([w[1] for w in way])
    i = np.clip(np.searchsorted(wt, times, side="right") - 1, 0, len(wt) - 2)
    s = _min_jerk((times - wt[i]) / (wt[i + 1] - wt[i]))[:, None]
    angles = wp[i] + s * (wp[i + 1] - wp[i])
    period = rng.uniform(8, 20, 4)
    phase = rng.uniform(0, 2 * np.pi, 4)
    angles = angles + 2.0 * np.sin(2 * np.pi * times[:, None] / period + phase)  # slow drift
    angles = angles + rng.normal(0.0, noise, angles.shape)
    for _ in range(glitches):
        j = int(rng.integers(5, len(times) - 5))
        angles[j : j + int(rng.integers(1, 3)), 3] = rng.uniform(150, 170)
    frames = np.array(
        [(np.searchsorted(times, a), np.searchsorted(times, b, side="right")) for a, b in truth]
    )
    return times, angles, frames


def _check_segments(seg, t):
    assert seg.dtype == np.int64 and seg.ndim == 2 and seg.shape[1] == 2
    assert np.all(seg[:, 0] >= 0) and np.all(seg[:, 1] <= t) and np.all(seg[:, 1] > seg[:, 0])
    assert np.all(seg[1:, 0] >= seg[:-1, 1])  # in time order, not overlapping


# --- acceptance on synthetic streams --------------------------------------------------------


@pytest.mark.parametrize("rate", [25.0, 30.0])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_every_gesture_found_with_iou_and_no_extra(rate, seed):
    rng = np.random.default_rng([seed, int(rate)])
    times, angles, truth = make_stream(rng, rate, noise=[0.5, 1.0][seed % 2])
    seg = segment_gestures(times, angles)
    _check_segments(seg, len(times))
    iou = segment_overlap(seg, truth)
    assert len(seg) == len(truth), (seg, truth)
    assert iou.min() >= 0.8, iou


def test_long_stop_at_a_key_pose_does_not_split():
    rng = np.random.default_rng(5)
    times, angles, truth = make_stream(rng, 25.0, stop=(1.0, 2.0))
    seg = segment_gestures(times, angles)
    assert len(seg) == len(truth)
    assert segment_overlap(seg, truth).min() >= 0.8


def test_elbow_glitches_make_no_segment():
    rng = np.random.default_rng(11)
    times, angles, truth = make_stream(rng, 30.0, glitches=8)
    assert np.sum(angles[:, 3] > 145) >= 8  # the glitches are there
    seg = segment_gestures(times, angles)
    assert len(seg) == len(truth)
    assert segment_overlap(seg, truth).min() >= 0.8


def test_no_gesture_spans_a_gap_in_the_frames():
    """Frames the tracker dropped (Kinect lost the skeleton): the frames of the middle of
    one gesture are missing; no segment may bridge the gap, the others stay as they are."""
    rng = np.random.default_rng(7)
    times, angles, truth = make_stream(rng, 30.0)
    a, b = truth[2]
    hole = np.arange(a + (b - a) // 3, a + 2 * (b - a) // 3)
    keep = np.setdiff1d(np.arange(len(times)), hole)
    t2, a2 = times[keep], angles[keep]
    gap = times[hole[-1] + 1] - times[hole[0] - 1]
    assert gap > SegmentParams().max_gap_s
    seg = segment_gestures(t2, a2)
    cut = int(np.searchsorted(t2, times[hole[-1] + 1]))  # first frame after the gap
    assert not np.any((seg[:, 0] < cut) & (seg[:, 1] > cut)), seg
    # bridging it (a gap limit longer than the gap) gives one segment across it
    bridged = segment_gestures(t2, a2, max_gap_s=gap + 1.0)
    assert np.any((bridged[:, 0] < cut) & (bridged[:, 1] > cut))


def test_bent_elbow_between_repetitions_still_separates():
    """MSRC-12 'change weapon': the upper arm comes down, the elbow stays bent at 60."""
    rng = np.random.default_rng(3)
    between = np.array([-88.0, 15.0, 0.0, 60.0])
    times, angles, truth = make_stream(rng, 30.0, between=between)
    seg = segment_gestures(times, angles)
    assert len(seg) == len(truth)
    assert segment_overlap(seg, truth).min() >= 0.8
    # the rest estimate is the recording's own: most rest frames have the bent elbow
    sig = segment_signals(times, angles)
    assert sig.rest_pose.shape == (1, 3) and abs(sig.rest_pose[0, 2] - 60.0) < 10.0


def test_plain_threshold_splits_at_the_key_pose_stop():
    """The rest awareness is what keeps a gesture whole: with it turned off (every pose
    counts as near rest), a long stop at a key pose splits the gesture."""
    rng = np.random.default_rng(5)
    times, angles, truth = make_stream(rng, 25.0, stop=(1.0, 2.0))
    seg = segment_gestures(times, angles, rest_distance=1e6, valley_prominence=1e6)
    assert len(seg) > len(truth)


def test_rest_only_gives_no_segment():
    rng = np.random.default_rng(2)
    times = np.cumsum(rng.uniform(0.03, 0.05, 500))
    angles = np.array([-88.0, 5.0, 0.0, 10.0]) + rng.normal(0, 1.0, (500, 4))
    angles[:, 2] += rng.normal(0, 20.0, 500)  # the twist of a straight arm is noise
    seg = segment_gestures(times, angles)
    assert seg.shape == (0, 2) and seg.dtype == np.int64


def test_the_twist_of_a_straight_arm_is_not_speed():
    rng = np.random.default_rng(4)
    times = np.cumsum(rng.uniform(0.03, 0.045, 400))
    angles = np.tile([-89.0, 3.0, 0.0, 2.0], (400, 1))
    angles[:, 2] = np.cumsum(rng.normal(0, 15.0, 400))  # twist wanders wildly
    on = segment_signals(times, angles).speed
    off = segment_signals(times, angles, twist_by_flexion=False).speed
    assert on.max() < 20.0 < off.max()


def test_gesture_cut_by_the_recording_start_is_kept_and_by_the_end_dropped():
    rng = np.random.default_rng(8)
    times, angles, truth = make_stream(rng, 30.0)
    a = (truth[0, 0] + truth[0, 1]) // 2
    b = (truth[-1, 0] + truth[-1, 1]) // 2
    cut_times = times[a:b] - times[a]
    seg = segment_gestures(cut_times, angles[a:b])
    assert len(seg) == len(truth) - 1
    # the first segment is what the recording kept of the first gesture
    cut_stop = truth[0, 1] - a
    assert seg[0, 0] < cut_stop and abs(cut_times[seg[0, 1] - 1] - cut_times[cut_stop - 1]) < 0.2
    kept = segment_overlap(seg[1:], truth[1:-1] - a)
    assert kept.min() >= 0.8
    seg_all = segment_gestures(cut_times, angles[a:b], drop_cut_end=False)
    assert len(seg_all) == len(truth)


# --- several limbs (D = 4 x L) -----------------------------------------------------------------

HANGING_ARM = np.array([-88.0, 5.0, 0.0, 10.0])
STANDING_LEG = np.array([-95.0, 5.0, 0.0, 5.0])


def still_limb(rng, t, pose, noise=0.8):
    """`(t, 4)` angles of a limb held at `pose` with tracker noise (a straight limb's twist
    is noise, as with position-only trackers)."""
    angles = pose + rng.normal(0.0, noise, (t, 4))
    angles[:, 2] += rng.normal(0.0, 15.0, t)
    return angles


def noisy_kinect_leg(rng, t, jitter=3.0, glitches=8):
    """`(t, 4)` angles of a standing leg as an occluded Kinect sees it: jitter of
    `jitter` degrees on every angle, a wild twist, and `glitches` jumps of 20-40 degrees
    in every angle that last 3-7 frames."""
    angles = STANDING_LEG + rng.normal(0.0, jitter, (t, 4))
    angles[:, 2] += rng.normal(0.0, 30.0, t)
    for _ in range(glitches):
        j, n = int(rng.integers(0, t - 10)), int(rng.integers(3, 8))
        angles[j : j + n] += rng.uniform(20, 40) * rng.choice([-1.0, 1.0], 4)
    return angles


@pytest.mark.parametrize("n_limbs", [2, 4])
def test_still_limbs_change_nothing(n_limbs):
    """D = 8 and D = 16: the moving arm's block, wherever it lies among still limbs, gives
    exactly the segments of that arm alone (D = 4), and only that limb counts."""
    rng = np.random.default_rng(n_limbs)
    times, arm, truth = make_stream(rng, 30.0)
    alone = segment_gestures(times, arm)
    assert len(alone) == len(truth)
    for k in range(n_limbs):
        blocks = [
            still_limb(rng, len(times), HANGING_ARM if j % 2 else STANDING_LEG)
            for j in range(n_limbs - 1)
        ]
        blocks.insert(k, arm)
        angles = np.concatenate(blocks, axis=1)
        assert angles.shape == (len(times), 4 * n_limbs)
        seg = segment_gestures(times, angles)
        _check_segments(seg, len(times))
        np.testing.assert_array_equal(seg, alone)
        sig = segment_signals(times, angles)
        assert sig.limb_speed.shape == (len(times), n_limbs)
        assert sig.rest_pose.shape == (n_limbs, 3)
        assert sig.limb_distance.shape == (len(times), n_limbs)
        assert sig.smoothed.shape == angles.shape and sig.speed.shape == (len(times),)
        np.testing.assert_array_equal(sig.moving, np.arange(n_limbs) == k)
        np.testing.assert_array_equal(sig.speed, sig.limb_speed[:, k])


def test_both_arms_moving_count_both():
    """Two arms making the same gestures (the other slightly delayed): both count, and the
    segments match the gestures."""
    rng = np.random.default_rng(7)
    times, right, truth = make_stream(rng, 30.0)
    left = np.roll(right, 3, axis=0) + rng.normal(0.0, 0.8, right.shape)
    sig = segment_signals(times, np.concatenate([right, left], 1))
    assert sig.moving.tolist() == [True, True]
    seg = segment_gestures(times, np.concatenate([right, left], 1))
    assert len(seg) == len(truth)
    assert segment_overlap(seg, truth).min() >= 0.8


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_leg_motion_is_found_with_all_limbs(seed):
    """A kick-like motion made only with the left leg (block 4 of 4), both arms and the
    other leg still: found when all limbs are passed; the right arm alone finds nothing."""
    rng = np.random.default_rng([seed, 12])
    times, leg, truth = make_stream(rng, 30.0, rest=STANDING_LEG.copy())
    t = len(times)
    angles = np.concatenate(
        [
            still_limb(rng, t, HANGING_ARM),
            still_limb(rng, t, HANGING_ARM),
            still_limb(rng, t, STANDING_LEG),
            leg,
        ],
        axis=1,
    )
    seg = segment_gestures(times, angles)
    _check_segments(seg, t)
    assert len(seg) == len(truth), (seg, truth)
    assert segment_overlap(seg, truth).min() >= 0.8
    assert segment_signals(times, angles).moving.tolist() == [False, False, False, True]
    assert len(segment_gestures(times, angles[:, :4])) == 0


def test_a_bow_moves_both_legs():
    """Both thighs rise together (a bow, seen in the torso frame), the arms hang: the legs
    count, the arms do not, and every bow is found."""
    rng = np.random.default_rng(21)
    times, right_leg, truth = make_stream(rng, 30.0, rest=STANDING_LEG.copy())
    left_leg = right_leg + rng.normal(0.0, 1.0, right_leg.shape)
    t = len(times)
    angles = np.concatenate(
        [still_limb(rng, t, HANGING_ARM), still_limb(rng, t, HANGING_ARM), right_leg, left_leg],
        axis=1,
    )
    assert segment_signals(times, angles).moving.tolist() == [False, False, True, True]
    seg = segment_gestures(times, angles)
    assert len(seg) == len(truth)
    assert segment_overlap(seg, truth).min() >= 0.8


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_noisy_kinect_legs_make_no_segment(seed):
    """Arm gestures with both legs jittering and glitching (occlusion): the legs do not
    count and the segments are those of the arm alone. Without the sustained activity
    (`sustain_s=0`) the glitches make the legs look active."""
    rng = np.random.default_rng([seed, 16])
    times, arm, truth = make_stream(rng, 30.0)
    t = len(times)
    angles = np.concatenate(
        [arm, still_limb(rng, t, HANGING_ARM), noisy_kinect_leg(rng, t), noisy_kinect_leg(rng, t)],
        axis=1,
    )
    sig = segment_signals(times, angles)
    assert sig.moving.tolist() == [True, False, False, False]
    assert np.all(sig.activity[2:] < SegmentParams().start_speed)
    seg = segment_gestures(times, angles)
    np.testing.assert_array_equal(seg, segment_gestures(times, arm))
    assert len(seg) == len(truth)
    raw = segment_signals(times, angles, sustain_s=0.0)
    assert np.all(raw.activity[2:] > 2 * SegmentParams().start_speed)


def test_no_limb_moving_gives_no_segment():
    rng = np.random.default_rng(9)
    times = np.cumsum(rng.uniform(0.03, 0.04, 600))
    angles = np.concatenate(
        [
            still_limb(rng, 600, HANGING_ARM),
            still_limb(rng, 600, HANGING_ARM),
            noisy_kinect_leg(rng, 600),
            noisy_kinect_leg(rng, 600),
        ],
        axis=1,
    )
    sig = segment_signals(times, angles)
    assert not sig.moving.any()
    assert np.all(sig.speed == 0) and np.all(sig.rest_distance == 0)
    assert segment_gestures(times, angles).shape == (0, 2)
    # a limb passed alone always counts, glitches and all
    assert segment_signals(times, angles[:, 8:12]).moving.tolist() == [True]


# --- parameters -------------------------------------------------------------------------------


def test_params_are_plain_fields_with_defaults():
    p = SegmentParams()
    for f in dataclasses.fields(p):
        assert type(getattr(p, f.name)) in (float, bool), f.name
    assert p.stop_speed < p.start_speed
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.start_speed = 1.0  # type: ignore[misc]


def test_overrides_and_params_agree():
    rng = np.random.default_rng(0)
    times, angles, _ = make_stream(rng, 25.0, n_gestures=3)
    a = segment_gestures(times, angles, start_speed=60.0, min_rest_s=0.3)
    b = segment_gestures(times, angles, SegmentParams(start_speed=60.0, min_rest_s=0.3))
    c = segment_gestures(times, angles, SegmentParams(start_speed=60.0), min_rest_s=0.3)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"no_such": 1.0}, "unknown parameter"),
        ({"stop_speed": 50.0, "start_speed": 40.0}, "stop_speed"),
        ({"smooth_s": 0.0}, "smooth_s"),
        ({"pad_s": -1.0}, "pad_s"),
        ({"rest_distance": float("nan")}, "rest_distance"),
        ({"min_rest_s": "0.2"}, "min_rest_s"),
        ({"drop_cut_end": 1}, "drop_cut_end"),
        ({"activity_quantile": 1.5}, "activity_quantile"),
    ],
)
@pytest.mark.unchecked
def test_bad_params_raise(kwargs, match):
    times = np.arange(50) / 25.0
    angles = np.zeros((50, 4))
    with pytest.raises(InputError, match=match):
        segment_gestures(times, angles, **kwargs)


@pytest.mark.parametrize(
    "times, angles, match",
    [
        (np.arange(10.0), np.zeros((10, 3)), "angles"),
        (np.arange(10.0), np.zeros((10, 6)), r"4 x L"),
        (np.arange(10.0), np.zeros((9, 4)), "angles"),
        (np.zeros((10, 1)), np.zeros((10, 4)), "times"),
        (np.r_[0.0, 1.0, 1.0, 2.0], np.zeros((4, 4)), "increasing"),
        (np.arange(4.0), np.r_[np.zeros((3, 4)), [[0, np.nan, 0, 0]]], "NaN"),
    ],
)
@pytest.mark.unchecked
def test_bad_input_raises(times, angles, match):
    with pytest.raises(InputError, match=match):
        segment_gestures(times, angles)


@pytest.mark.unchecked
def test_params_type_is_checked():
    with pytest.raises(InputError, match="params"):
        segment_gestures(np.arange(5.0), np.zeros((5, 4)), params={"start_speed": 3})


# --- helpers ----------------------------------------------------------------------------------


def test_segment_overlap_by_hand():
    truth = np.array([[0, 10], [20, 30], [40, 50]])
    found = np.array([[0, 8], [22, 34]])
    iou = segment_overlap(found, truth)
    np.testing.assert_allclose(iou, [8 / 10, 8 / 14, 0.0])
    np.testing.assert_array_equal(segment_overlap(np.zeros((0, 2)), truth), [0, 0, 0])


def test_split_repetitions_resamples_each_segment():
    rng = np.random.default_rng(1)
    times, angles, _ = make_stream(rng, 25.0, n_gestures=3)
    x, seg = split_repetitions(times, angles, n=50)
    np.testing.assert_array_equal(seg, segment_gestures(times, angles))
    assert x.shape == (len(seg), 50, 4)
    for k, (a, b) in enumerate(seg):
        np.testing.assert_allclose(
            x[k], np.asarray(resample(times[a:b], angles[a:b], n=50)), atol=1e-9
        )
    with pytest.raises(InputError, match="segments"):
        split_repetitions(times, angles, segments=[[5, 6]])
    with pytest.raises(InputError, match="no gesture"):
        split_repetitions(times, angles, segments=np.zeros((0, 2), int))


# --- acceptance on MSRC-12 ------------------------------------------------------------------


def _msrc_files():
    if not MSRC12.is_dir():
        return []
    return sorted(p.stem for p in MSRC12.glob("P*.csv"))


@needs_msrc12
@pytest.mark.parametrize("name", _msrc_files() or ["none"])
def test_msrc12_tags_fall_in_their_own_segment(name):
    from gesture_prims.io import load_msrc12

    rec = load_msrc12(MSRC12 / f"{name}.csv")
    seg = segment_gestures(rec.times, rec.angles)
    _check_segments(seg, len(rec.times))
    tags = rec.tag_frames
    assert len(tags) >= 8
    per_segment = np.array([np.sum((tags >= a) & (tags < b)) for a, b in seg])
    own = 0
    for k in tags:
        inside = np.flatnonzero((seg[:, 0] <= k) & (k < seg[:, 1]))
        own += int(inside.size == 1 and per_segment[inside[0]] == 1)
    extra = int(np.sum(per_segment == 0))
    assert own / len(tags) >= 0.95, f"{name}: {own}/{len(tags)} tags in their own segment"
    assert extra / len(tags) < 0.05, f"{name}: {extra} segments without a tag"


LIMB_SETS = [
    ("right_arm",),
    ("right_arm", "left_arm"),
    ("right_arm", "left_arm", "right_leg", "left_leg"),
]


@needs_msrc12
@pytest.mark.parametrize("name", _msrc_files() or ["none"])
def test_msrc12_every_limb_set_keeps_the_tags_in_their_own_segments(name):
    """The same acceptance for the right arm alone, both arms and all four limbs (what
    the dataset builder passes, `Recording.motion`): the legs and the idle arm of these
    arm gestures add no segment."""
    from gesture_prims.io import load_msrc12
    from gesture_prims.kinematics import LIMBS

    rec = load_msrc12(MSRC12 / f"{name}.csv", limbs=LIMBS)
    assert rec.angles.shape == (len(rec.times), 16)
    tags = rec.tag_frames
    for limbs in LIMB_SETS:
        cols = np.concatenate(
            [np.arange(4 * LIMBS.index(x), 4 * LIMBS.index(x) + 4) for x in limbs]
        )
        seg = segment_gestures(rec.times, rec.angles[:, cols])
        _check_segments(seg, len(rec.times))
        per_segment = np.array([np.sum((tags >= a) & (tags < b)) for a, b in seg])
        own = sum(
            int(
                np.sum((seg[:, 0] <= k) & (k < seg[:, 1])) == 1
                and per_segment[np.argmax((seg[:, 0] <= k) & (k < seg[:, 1]))] == 1
            )
            for k in tags
        )
        extra = int(np.sum(per_segment == 0))
        assert own / len(tags) >= 0.95, f"{name} {limbs}: {own}/{len(tags)} tags own"
        assert extra / len(tags) <= 0.1, f"{name} {limbs}: {extra} segments without a tag"
