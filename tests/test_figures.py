"""The run's figures: the pose geometry (NumPy), every figure for D = 4 and D = 8, shared
axis limits of the stick panels, the report's figure list."""

import dataclasses
import struct
import types

import numpy as np
import pytest
from conftest import CANON_N

from gesture_prims import InputError
from gesture_prims import _poses_figure as pf
from gesture_prims._config import Config
from gesture_prims._figures import angle_labels, figure_lines
from gesture_prims._pipeline import Analysis, Variant
from gesture_prims._stages import stage_params

BODY = pf.Body()
ARM = BODY.upper_arm + BODY.forearm
LEG = BODY.thigh + BODY.shank


# --- geometry -------------------------------------------------------------------------


def test_hanging_arm_wrist_below_shoulder_by_both_lengths():
    for limb in ("right_arm", "left_arm"):
        root, elbow, wrist = pf.limb_joints([-90.0, 0.0, 0.0, 0.0], limb)
        np.testing.assert_allclose(elbow - root, [0, 0, BODY.upper_arm], atol=1e-12)
        np.testing.assert_allclose(wrist - root, [0, 0, ARM], atol=1e-12)  # +z is down


def test_arm_forward_overhead_and_to_the_side():
    root = pf.limb_root("right_arm")
    _, _, wrist = pf.limb_joints([0.0, 0.0, 0.0, 0.0], "right_arm")
    np.testing.assert_allclose(wrist - root, [ARM, 0, 0], atol=1e-12)  # in front
    _, _, wrist = pf.limb_joints([90.0, 0.0, 0.0, 0.0], "right_arm")
    np.testing.assert_allclose(wrist - root, [0, 0, -ARM], atol=1e-12)  # overhead
    _, _, wrist = pf.limb_joints([0.0, 90.0, 0.0, 0.0], "right_arm")
    np.testing.assert_allclose(wrist - root, [0, ARM, 0], atol=1e-12)  # to the right
    # the left arm is mirrored: azimuth +90 points away from the body, to the left
    left = pf.limb_root("left_arm")
    _, _, wrist = pf.limb_joints([0.0, 90.0, 0.0, 0.0], "left_arm")
    np.testing.assert_allclose(wrist - left, [0, -ARM, 0], atol=1e-12)
    assert root[1] > 0 > left[1] and root[2] == left[2] == -BODY.spine


def test_flexed_hanging_arm_forearm_points_forward():
    _, elbow, wrist = pf.limb_joints([-90.0, 0.0, 0.0, 90.0], "right_arm")
    np.testing.assert_allclose(wrist - elbow, [BODY.forearm, 0, 0], atol=1e-12)


def test_standing_legs_reach_the_floor_under_the_hips():
    for limb, side in (("right_leg", 1), ("left_leg", -1)):
        root, knee, ankle = pf.limb_joints(pf.NEUTRAL, limb)
        np.testing.assert_allclose(root, [0, side * BODY.hip_half, 0])
        np.testing.assert_allclose(knee, [0, side * BODY.hip_half, BODY.thigh], atol=1e-12)
        np.testing.assert_allclose(ankle, [0, side * BODY.hip_half, LEG], atol=1e-12)


def test_body_points_poses_the_set_and_leaves_the_rest_neutral():
    angles = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]])  # both forward
    pts = pf.body_points(angles, ("left_arm", "right_leg"))
    assert set(pts) == set(pf.LIMBS) and all(p.shape == (1, 3, 3) for p in pts.values())
    np.testing.assert_allclose(
        pts["left_arm"][0, 2] - pts["left_arm"][0, 0], [ARM, 0, 0], atol=1e-12
    )
    np.testing.assert_allclose(
        pts["right_leg"][0, 2] - pts["right_leg"][0, 0], [LEG, 0, 0], atol=1e-12
    )
    for limb, length in (("right_arm", ARM), ("left_leg", LEG)):  # not in the set: hanging
        np.testing.assert_allclose(pts[limb][0, 2] - pts[limb][0, 0], [0, 0, length], atol=1e-12)
    with pytest.raises(InputError, match="angles"):
        pf.body_points(angles, ("right_arm",))
    with pytest.raises(InputError, match="limb"):
        pf.limb_joints(pf.NEUTRAL, "tail")


def test_projections_put_right_and_forward_to_the_right_and_up_up():
    p = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    np.testing.assert_allclose(pf.project(p, "front"), [[1, 0], [0, 0], [0, 1]])
    np.testing.assert_allclose(pf.project(p, "side"), [[0, 0], [1, 0], [0, 1]])


def test_pose_at_interpolates_the_mean_on_the_grid():
    n = 11
    t = np.linspace(0, 1, n)
    mean = np.stack([10 * t, -5 * t + 3, t**0, 100 * t], -1)
    got = pf.pose_at(mean, [0.0, 0.25, 0.3, 1.0])
    np.testing.assert_allclose(got[:, 0], [0, 2.5, 3.0, 10], atol=1e-12)
    np.testing.assert_allclose(got[:, 3], [0, 25, 30, 100], atol=1e-12)
    assert got.shape == (4, 4)


def test_pose_limits_hold_every_pose_in_both_views():
    t = np.linspace(0, 1, 21)
    mean = np.stack([-90 + 180 * t, 60 * np.sin(np.pi * t), 0 * t, 120 * np.sin(np.pi * t)], -1)[
        None
    ]  # straight overhead at t = 1
    (x0, x1), (y0, y1) = pf.pose_limits(mean, ("right_arm",), margin=0.0)
    pts = pf.body_points(mean[0], ("right_arm",))
    for view in pf.VIEWS:
        for j in pts.values():
            xy = pf.project(j, view).reshape(-1, 2)
            assert np.all((xy[:, 0] >= x0 - 1e-12) & (xy[:, 0] <= x1 + 1e-12))
            assert np.all((xy[:, 1] >= y0 - 1e-12) & (xy[:, 1] <= y1 + 1e-12))
    assert y1 >= BODY.spine + ARM - 1e-9 and y0 <= -LEG + 1e-9  # overhead hand, feet


def test_gesture_slug():
    assert pf.gesture_slug("move_left") == "move_left"
    assert pf.gesture_slug("G3 Lift outstretched arms!") == "g3_lift_outstretched_arms"
    assert pf.gesture_slug("***") == "gesture"


# --- a synthetic analysis -------------------------------------------------------------

NAMES = ["move_left", "Raise Hand!", "kick"]
K = 4


def _analysis(d: int, n: int = CANON_N) -> Analysis:
    """Three gestures of `d` angles, greedy and local with the det density, K = 4, on `n`
    samples (the canonical test size: the figures' reconstructions compile the programs
    other tests of the worker use)."""
    g = len(NAMES)
    t = np.linspace(0, 1, n)
    base = np.stack(
        [
            -90 + 100 * np.sin(np.pi * t),
            60 * np.sin(2 * np.pi * t),
            20 * np.cos(np.pi * t),
            90 * np.sin(np.pi * t) ** 2,
        ],
        -1,
    )
    mean = np.stack([np.tile(base * (1 - 0.2 * i), (1, d // 4)) for i in range(g)])
    var = np.full((g, n, d), 4.0) + t[None, :, None]
    beta = {"det": np.broadcast_to(1 / (1 + t[None, :, None]), (g, n, d)).copy()}
    order = np.array([0.5, 0.2, 0.8, 0.35])  # selection order, not sorted
    times = np.full((g, K, K), np.nan)
    for k in range(1, K + 1):
        times[:, k - 1, :k] = order[:k]
    variants = {}
    for scale, method in ((1.0, "greedy"), (0.7, "local")):
        rms = scale * 30.0 / (1 + np.arange(K + 1))[None] * np.ones((g, 1))
        variants[f"{method}/det"] = Variant(
            method,
            "det",
            error_curve=rms**2,
            rms=rms,
            times_per_k=times,
            n_used=np.full(g, K),
            kept_start=np.ones((g, K), bool),
            seconds=0.1,
        )
    return Analysis(list(NAMES), [5] * g, mean, var, beta, variants, {"statistics": 0.0})


def test_pose_times_sorted_and_limited_by_n_used():
    a = _analysis(4)
    np.testing.assert_allclose(pf.pose_times(a, 0, "local/det"), [0.2, 0.35, 0.5, 0.8])
    np.testing.assert_allclose(pf.pose_times(a, 0, "local/det", k_max=2), [0.2, 0.5])
    a.variants["local/det"] = dataclasses.replace(
        a.variants["local/det"], n_used=np.array([3, 0, 4])
    )
    np.testing.assert_allclose(pf.pose_times(a, 0, "local/det"), [0.2, 0.5, 0.8])
    assert pf.pose_times(a, 1, "local/det").shape == (0,)
    assert pf.pose_variant(a) == "local/det"
    del a.variants["local/det"]
    assert pf.pose_variant(a) == "greedy/det"


def test_angle_labels_name_the_limb_when_there_are_several():
    assert angle_labels(4) == ["elevation", "azimuth", "twist", "flexion"]
    labels = angle_labels(8, ("right_arm", "right_leg"))
    assert labels[0] == "right_arm elevation" and labels[7] == "right_leg flexion"
    assert angle_labels(6, ("right_arm",))[5] == "angle 5"


def test_figure_lines_describe_every_figure():
    from pathlib import Path

    paths = [Path("f/fig7_error.png"), Path("f/poses_a.png"), Path("f/poses_b.png")]
    lines = figure_lines(paths)
    assert len(lines) == 2 and "Fig. 7" in lines[0]
    assert "`figures/poses_a.png`" in lines[1] and "`figures/poses_b.png`" in lines[1]
    assert "stick figure" in lines[1]


# --- figures (matplotlib) -------------------------------------------------------------


@pytest.fixture
def mpl():
    return pytest.importorskip("matplotlib", reason="the figures need matplotlib (plots extra)")


def _png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


@pytest.mark.parametrize("limbs", [("right_arm",), ("right_arm", "left_leg")])
def test_draw_figures_writes_every_png(mpl, tmp_path, limbs):
    from gesture_prims._figures import draw_figures

    a = _analysis(4 * len(limbs))
    output = dataclasses.replace(stage_params(Config()).output, limbs=limbs)
    paths = draw_figures(a, output, tmp_path / "figures")
    names = sorted(p.name for p in paths)
    assert names == sorted(
        [
            "fig7_error.png",
            "fig5_6_reconstruction.png",
            "fig2_density.png",
            "poses_move_left.png",
            "poses_raise_hand.png",
            "poses_kick.png",
        ]
    )
    for p in paths:
        assert p.parent == tmp_path / "figures"
        w, h = _png_size(p)
        assert 300 < w < 6000 and 200 < h < 6000, (p.name, w, h)
    # one row per angle: the reconstruction figure grows with D
    w, h = _png_size(tmp_path / "figures" / "fig5_6_reconstruction.png")
    assert h > 150 * 4 * len(limbs)
    # no stray temporary files from the atomic writes
    assert sorted(x.name for x in (tmp_path / "figures").iterdir()) == names


def test_draw_figures_takes_the_limbs_argument_over_the_config(mpl, tmp_path):
    from gesture_prims._figures import draw_figures

    paths = draw_figures(
        _analysis(8), stage_params(Config()).output, tmp_path, limbs=("right_arm", "right_leg")
    )
    assert any(p.name == "poses_kick.png" for p in paths)
    # angles that do not match the limb set: the paper's figures, no poses
    paths = draw_figures(
        _analysis(8), stage_params(Config()).output, tmp_path / "b", limbs=("right_arm",)
    )
    assert not any(p.name.startswith("poses_") for p in paths) and len(paths) == 3


def test_stick_panels_share_limits_and_draw_the_mean_pose(mpl):
    from matplotlib.colors import to_rgba

    limbs = ("right_arm", "left_leg")
    a = _analysis(8)
    limits = pf.pose_limits(a.mean, limbs)
    fig = pf.pose_figure(a, 1, limbs, limits)
    try:
        sticks = fig.axes[1:]
        assert len(sticks) == 2 * K  # front and side view per primitive
        for ax in sticks:
            np.testing.assert_allclose(ax.get_xlim(), limits[0])
            np.testing.assert_allclose(ax.get_ylim(), limits[1])
            assert ax.get_aspect() == 1.0
        assert fig.axes[0].get_yscale() == "log"
        # the first front panel's right arm is the mean pose at the earliest primitive
        times = pf.pose_times(a, 1, "local/det")
        pose = pf.pose_at(a.mean[1], times[:1])
        want = pf.project(pf.limb_joints(pose[:, :4], "right_arm")[0], "front")
        red = to_rgba(pf.LIMB_COLOURS["right_arm"])
        lines = [
            ln
            for ln in sticks[0].get_lines()
            if to_rgba(ln.get_color()) == red and ln.get_linewidth() > 2
        ]
        assert len(lines) == 1
        np.testing.assert_allclose(np.asarray(lines[0].get_xydata()), want, atol=1e-12)
        assert sticks[0].get_title() == f"p1: t = {times[0]:.2f}"
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


def test_report_lists_the_poses_figures(mpl, tmp_path):
    from gesture_prims._figures import draw_figures
    from gesture_prims._run import report_text

    a = _analysis(4)
    output = stage_params(Config()).output
    paths = draw_figures(a, output, tmp_path)
    text = report_text(a, output, paths, {"total": 1.0})
    assert "`figures/poses_kick.png`" in text and "primitives as poses" in text
    assert "`figures/fig7_error.png`: RMS reconstruction error" in text
    assert "none drawn (output.figures = false)" in report_text(a, output, [], {"total": 1.0})


# --- what the figures say (issue 17) --------------------------------------------------


def _close(fig):
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_reconstruction_panels_title_k_and_draw_the_endpoints_apart(mpl):
    from gesture_prims._figures import reconstruction_figure

    a = _analysis(4)
    ks = (2, 4)  # the shapes of the other figure tests: nothing new to compile
    fig = reconstruction_figure(a, "kick", ks, "natural", "det", None)
    try:
        top = [ax for ax in fig.axes if ax.get_title()]
        assert [ax.get_title() for ax in top] == [
            f"{m}, k = {k} primitive{'s' if k > 1 else ''}"
            for m in ("greedy", "optimised (local)")
            for k in ks
        ]
        order = np.array([0.5, 0.2, 0.8, 0.35])  # _analysis's primitive times
        cols = len(top)
        for i, ax in enumerate(fig.axes):  # every panel (rows: angles), its column's k
            k = ks[(i % cols) % len(ks)]
            lines = {ln.get_label(): ln for ln in ax.get_lines()}
            prims = lines["the k primitives"]
            ends = lines["endpoints t = 0, 1 (knots, not primitives)"]
            spline = lines["spline"]
            np.testing.assert_allclose(prims.get_xdata(), np.sort(order[:k]))
            assert len(prims.get_xdata()) == k  # k circles in the panel titled k
            np.testing.assert_allclose(ends.get_xdata(), [0.0, 1.0])
            y = np.asarray(spline.get_ydata())
            np.testing.assert_allclose(ends.get_ydata(), [y[0], y[-1]])
            assert prims.get_marker() == "o" and ends.get_marker() == "s"
            assert prims.get_color() != ends.get_color()
        labels = [t.get_text() for t in fig.legends[0].get_texts()]
        assert "the k primitives" in labels
        assert "endpoints t = 0, 1 (knots, not primitives)" in labels
        assert "endpoints" in fig.get_suptitle() and "extra knots" in fig.get_suptitle()
    finally:
        _close(fig)
    from gesture_prims._figures import CAPTIONS

    assert "not primitives" in CAPTIONS["fig5_6_reconstruction"]


def test_a_figure_gesture_not_in_the_data_warns_and_draws_the_first(mpl, tmp_path, capsys):
    import dataclasses

    from gesture_prims._figures import draw_figures, figure_gesture_choice
    from gesture_prims._run import report_text

    a = _analysis(4)
    assert figure_gesture_choice(a, "kick") == ("kick", "")
    cfg = Config()
    cfg = dataclasses.replace(cfg, output=dataclasses.replace(cfg.output, figure_gesture="wave"))
    gesture, warning = figure_gesture_choice(a, "wave")
    assert gesture == "move_left"
    for name in NAMES:
        assert repr(name) in warning
    # limbs that do not match the angles: the paper's three figures only (no poses, fast)
    paths = draw_figures(a, stage_params(cfg).output, tmp_path, limbs=("right_arm", "left_arm"))
    assert len(paths) == 3
    err = capsys.readouterr().err.splitlines()
    assert err == [f"warning: {warning}"]
    assert "'wave' is not in the data" in err[0] and "'move_left'" in err[0]
    assert (tmp_path / "fig5_6_reconstruction.png") in paths
    text = report_text(a, stage_params(cfg).output, paths, {"total": 1.0})
    assert f"- Warning: {warning}." in text
    # a gesture that is there: no warning, none in the report
    ok = dataclasses.replace(cfg, output=dataclasses.replace(cfg.output, figure_gesture="kick"))
    assert "Warning" not in report_text(a, stage_params(ok).output, paths, {"total": 1.0})


def test_density_panels_share_one_log_scale(mpl):
    from gesture_prims._figures import density_figure, density_limits

    a = _analysis(4)
    a.beta["det"][1] *= 100.0  # gestures far apart: autoscaling would differ
    a.beta["det"][2] *= 0.01
    fig = density_figure(a, None)
    try:
        panels = [ax for ax in fig.axes if ax.get_visible() and ax.axison]
        assert len(panels) == len(NAMES)
        lo, hi = density_limits(a.beta["det"][..., 0])
        b = a.beta["det"][..., 0]
        assert lo < b.min() and hi > b.max()
        for ax in panels:
            assert ax.get_yscale() == "log"
            np.testing.assert_allclose(ax.get_ylim(), (lo, hi))
            assert ax.get_ylabel() == ""  # the scale is labelled once, for the figure
        assert "same in every panel" in fig.get_supylabel()
    finally:
        _close(fig)


def _styles_differ_twice(styles: list[dict]) -> None:
    keys = ("color", "marker", "ls", "mfc")
    for i in range(len(styles)):
        for j in range(i + 1, len(styles)):
            diff = sum(str(styles[i].get(k)) != str(styles[j].get(k)) for k in keys)
            assert diff >= 2, (styles[i], styles[j])


def test_every_variant_line_differs_in_two_of_colour_marker_dash(mpl):
    from gesture_prims._figures import error_figure

    variants = [
        types.SimpleNamespace(method=m, density=d)
        for m in ("greedy", "local", "gradient", "exhaustive")
        for d in ("none", "det")
    ]
    _styles_differ_twice([pf._variant_style(v) for v in variants])
    for v in variants:  # a dash period fits twice into the legend's line
        ls = pf._variant_style(v)["ls"]
        if ls != "-":
            assert 2 * sum(ls[1]) <= pf.LEGEND_HANDLE * 7 and min(ls[1]) >= 1.5
    a = _analysis(4)
    fig = error_figure(a, None)
    try:
        leg = fig.axes[0].get_legend()
        assert leg.handlelength == pf.LEGEND_HANDLE
        handles = leg.legend_handles
        assert {h.get_marker() for h in handles} == {"o", "s"}  # greedy, local
    finally:
        _close(fig)
