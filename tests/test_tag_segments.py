"""Repetitions cut at the MSRC-12 action points (`io.tag_segments`,
``dataset.segmentation = "tags"``) against a plain loop over the tags, and on the
shared MSRC-12 recordings."""

import numpy as np
import pytest
from conftest import MSRC12, needs_msrc12

from gesture_prims import InputError, msrc12_dataset
from gesture_prims._config import ConfigError, build_config
from gesture_prims.io import load_msrc12_folder, tag_segments


def _loop(tags, t):
    """The rule written out: repetition i from the first frame at or past the midpoint
    with tag i - 1 to the first at or past the midpoint with tag i + 1; the ends
    mirrored about their tag."""
    tags = sorted(int(f) for f in tags)
    if len(tags) == 1:
        return [(0, t)]
    cut = [int(np.ceil((a + b) / 2)) for a, b in zip(tags[:-1], tags[1:], strict=True)]
    out = []
    for i, f in enumerate(tags):
        start = cut[i - 1] if i > 0 else max(0, f - (cut[0] - f))
        stop = cut[i] if i < len(tags) - 1 else min(t, f + (f - cut[-1]) + 1)
        if stop - start >= 2:
            out.append((start, stop))
    return out


@pytest.mark.parametrize("seed", range(6))
def test_tag_segments_follow_the_midpoint_rule(seed):
    rng = np.random.default_rng(seed)
    t = int(rng.integers(50, 400))
    tags = rng.choice(t, size=int(rng.integers(1, 12)), replace=False)
    if seed == 5:
        tags = np.array([0, 1, 2, t - 1])  # crowded tags and tags on the first/last frame
    got = tag_segments(rng.permutation(tags), t)
    assert got.tolist() == [list(s) for s in _loop(tags, t)]
    assert np.all((got[:, 0] >= 0) & (got[:, 1] <= t) & (got[:, 1] - got[:, 0] >= 2))
    assert np.all(got[1:, 0] == got[:-1, 1])  # adjacent: every frame between the tags once


def test_tag_segments_are_checked():
    with pytest.raises(InputError, match=r"^tag_frames: no tag in the recording's frames"):
        tag_segments(np.array([], np.int64), 100)
    with pytest.raises(InputError, match=r"^tag_frames: expected frame indices in \[0, 100\)"):
        tag_segments(np.array([5, 100]), 100)
    with pytest.raises(InputError, match=r"^tag_frames: expected frame indices"):
        tag_segments(np.array([5.5, 20.0]), 100)


def test_tags_need_msrc12_in_the_config():
    with pytest.raises(ConfigError, match=r'segmentation: "tags" needs source "msrc12"'):
        build_config({"dataset": {"segmentation": "tags"}})
    with pytest.raises(ConfigError, match="segmentation"):
        build_config({"dataset": {"source": "msrc12", "path": "x", "segmentation": "beats"}})


@needs_msrc12
def test_msrc12_by_tags_gives_one_repetition_per_action_point():
    # n: the canonical test size (conftest.CANON_N); the cuts do not depend on it
    ds = msrc12_dataset(MSRC12, segmentation="tags", gesture=[1, 10], n=30)
    recs = {r.path.name: r for r in load_msrc12_folder(MSRC12, gesture=[1, 10])}
    rows = {}
    for row in ds.manifest:
        rows.setdefault(row.source, []).append(row)
    assert set(rows) == set(recs)
    for name, rec in recs.items():
        frames = np.asarray(rec.frames)
        want = _loop(rec.tag_frames, len(rec.times))
        got = [(r.start, r.stop) for r in rows[name]]
        # the manifest's start/stop are csv lines: the frames' numbers at the segment ends
        assert got == [(int(frames[a]), int(frames[b - 1]) + 1) for a, b in want]
        for (a, b), tag in zip(want, sorted(rec.tag_frames), strict=True):
            assert a <= tag < b
    motion = msrc12_dataset(MSRC12, gesture=[1, 10], n=30)
    assert ds.X.shape[1:] == motion.X.shape[1:] and ds.names == motion.names
