"""Primitives as poses: stick figures of the whole body at each primitive time.

One PNG per gesture, `figures/poses_<gesture>.png`: on the left the gesture's own Fig. 7
curve (RMS reconstruction error in degrees against k, every variant present); on the
right, one column per primitive (sorted in time) with the body posed from the mean
angles at that time, seen in two projections that share one set of axis limits (metres):

- top, frontal view: horizontal = the body's right (+y), vertical = up (-z), i.e. seen
  from behind, so the right arm is drawn on the right;
- bottom, side view from the body's right: horizontal = forward (+x), vertical = up.

The body is a canonical one in the torso frame (+x forward, +y right, +z down, pelvis at
the origin). Each limb of the set is posed with `kinematics.arm_positions` (identity
torso, mirrored for left limbs) and drawn in its colour with the path of its end
(wrist, ankle) over the whole mean trajectory; limbs outside the set hang straight in
light grey. The limits are the same in every stick panel of every gesture's figure.

The geometry (`Body`, `limb_joints`, `body_points`, `project`, `pose_at`, `pose_limits`)
is NumPy only; the drawing needs matplotlib.
"""

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._errors import InputError
from .kinematics import arm_positions

LIMBS = ("right_arm", "left_arm", "right_leg", "left_leg")
LIMB_COLOURS = {"right_arm": "C3", "left_arm": "C0", "right_leg": "C2", "left_leg": "C1"}
NEUTRAL = np.array([-90.0, 0.0, 0.0, 0.0])  # hanging / standing straight
VIEWS = ("front", "side")
POSE_K = 6  # primitives drawn at most


def _plt():
    """matplotlib's pyplot on the Agg backend, imported on the first drawing (the
    package's optional dependency: the geometry here and the reports need none)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@dataclass(frozen=True)
class Body:
    """A canonical body, metres, in the torso frame (+x forward, +y right, +z down),
    pelvis at the origin: shoulders `shoulder_half` either side of the neck, which is
    `spine` above the pelvis; hips `hip_half` either side of the pelvis; the head a
    circle of `head_radius` whose centre is `head` above the neck."""

    spine: float = 0.5
    shoulder_half: float = 0.2
    hip_half: float = 0.1
    head: float = 0.2
    head_radius: float = 0.1
    upper_arm: float = 0.3
    forearm: float = 0.27
    thigh: float = 0.45
    shank: float = 0.43


def _check_limb(limb: str) -> None:
    if limb not in LIMBS:
        raise InputError(f"limb: expected one of {LIMBS}, got {limb!r}")


def limb_root(limb: str, body: Body = Body()) -> np.ndarray:
    """The shoulder or hip of `limb`, `(3,)` metres in the torso frame."""
    _check_limb(limb)
    side = 1.0 if limb.startswith("right") else -1.0
    if limb.endswith("arm"):
        return np.array([0.0, side * body.shoulder_half, -body.spine])
    return np.array([0.0, side * body.hip_half, 0.0])


def limb_lengths(limb: str, body: Body = Body()) -> tuple[float, float]:
    """Upper and lower segment lengths of `limb` (upper arm, forearm or thigh, shank), m."""
    _check_limb(limb)
    if limb.endswith("arm"):
        return body.upper_arm, body.forearm
    return body.thigh, body.shank


def limb_joints(angles, limb: str, body: Body = Body()) -> np.ndarray:
    """Joint positions of one limb posed by its four angles.

    - `angles`: `(T, 4)` or `(4,)` elevation, azimuth, twist, flexion, degrees, in the
      package's limb convention (left limbs mirrored).
    - `limb`: one of `LIMBS`.

    **Returns:** `(T, 3, 3)` (or `(3, 3)`): root (shoulder / hip), middle (elbow / knee),
    end (wrist / ankle), metres in the torso frame.
    """
    a = np.asarray(angles, dtype=float)
    flat = a.reshape(-1, 4)
    root = np.broadcast_to(limb_root(limb, body), (flat.shape[0], 3))
    upper, lower = limb_lengths(limb, body)
    mid, end = arm_positions(flat, np.eye(3), root, upper, lower, mirror=limb.startswith("left"))
    out = np.stack([root, mid, end], axis=-2)
    return out.reshape(a.shape[:-1] + (3, 3))


def body_points(angles, limbs: tuple[str, ...], body: Body = Body()) -> dict:
    """Every limb's joints for poses given by the limb set's angles.

    - `angles`: `(T, 4 L)` degrees, the limbs' angles concatenated in the order of
      `limbs` (L names from `LIMBS`).

    **Returns:** limb name -> `(T, 3, 3)` metres (see `limb_joints`) for all four limbs;
    those not in `limbs` are in the neutral pose (hanging or standing straight).
    """
    a = np.asarray(angles, dtype=float)
    if a.ndim != 2 or a.shape[1] != 4 * len(limbs):
        raise InputError(
            f"angles: expected shape (T, {4 * len(limbs)}) for limbs {limbs}, got {a.shape}"
        )
    out = {}
    for limb in LIMBS:
        if limb in limbs:
            i = limbs.index(limb)
            out[limb] = limb_joints(a[:, 4 * i : 4 * i + 4], limb, body)
        else:
            out[limb] = limb_joints(np.broadcast_to(NEUTRAL, (a.shape[0], 4)), limb, body)
    return out


def trunk_lines(body: Body = Body()) -> list[np.ndarray]:
    """The fixed trunk as polylines, each `(P, 3)` metres: shoulder girdle, spine and neck,
    pelvis."""
    neck = np.array([0.0, 0.0, -body.spine])
    chin = neck - np.array([0.0, 0.0, body.head - body.head_radius])
    return [
        np.array([limb_root("left_arm", body), neck, limb_root("right_arm", body)]),
        np.array([[0.0, 0.0, 0.0], neck, chin]),
        np.array([limb_root("left_leg", body), limb_root("right_leg", body)]),
    ]


def head_centre(body: Body = Body()) -> np.ndarray:
    """Centre of the head circle, `(3,)` metres in the torso frame."""
    return np.array([0.0, 0.0, -body.spine - body.head])


def project(points, view: str) -> np.ndarray:
    """2-D coordinates `(..., 2)` metres of torso-frame points `(..., 3)`: ``"front"``
    (body right, up) or ``"side"`` (forward, up)."""
    p = np.asarray(points, dtype=float)
    horizontal = {"front": 1, "side": 0}[view]
    return np.stack([p[..., horizontal], -p[..., 2]], axis=-1)


def pose_at(mean, times) -> np.ndarray:
    """The mean angles at `times`, linearly interpolated on the grid `t_j = j/(N-1)`.

    - `mean`: `(N, D)` degrees; `times`: `(k,)` in [0, 1].

    **Returns:** `(k, D)` degrees.
    """
    mean = np.asarray(mean, dtype=float)
    t = np.clip(np.asarray(times, dtype=float), 0.0, 1.0)
    grid = np.linspace(0.0, 1.0, mean.shape[0])
    return np.stack([np.interp(t, grid, mean[:, i]) for i in range(mean.shape[1])], -1)


def pose_limits(
    means, limbs: tuple[str, ...], body: Body = Body(), margin: float = 0.1
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Axis limits, metres, that hold every pose of every mean trajectory in both views.

    - `means`: `(G, N, 4 L)` degrees, every sample of every gesture.

    **Returns:** `((x_min, x_max), (y_min, y_max))`, the same for both views.
    """
    means = np.asarray(means, dtype=float)
    pts = [np.concatenate(trunk_lines(body))]
    hc = head_centre(body)
    pts.append(
        hc + body.head_radius * np.array([[0, 1, 0], [0, -1, 0], [1, 0, 0], [-1, 0, 0], [0, 0, -1]])
    )
    joints = body_points(means.reshape(-1, means.shape[-1]), limbs, body)
    pts += [j.reshape(-1, 3) for j in joints.values()]
    pts = np.concatenate(pts)
    xy = np.concatenate([project(pts, v) for v in VIEWS])
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


def gesture_slug(name: str) -> str:
    """A file-name part for gesture `name`: lower case, runs of other characters as `_`."""
    return re.sub(r"[^a-z0-9]+", "_", name.lower()).strip("_") or "gesture"


def pose_variant(analysis) -> str:
    """The variant whose primitives are drawn: local/det if present, else the first."""
    return "local/det" if "local/det" in analysis.variants else next(iter(analysis.variants))


def pose_times(analysis, g: int, variant: str, k_max: int = POSE_K) -> np.ndarray:
    """Gesture `g`'s primitive times `(k,)` in (0, 1), sorted, for `variant` at
    `k = min(k_max, K, n_used)`; primitives not placed (NaN) are dropped."""
    v = analysis.variants[variant]
    k = min(k_max, v.times_per_k.shape[1])
    k = min(k, int(np.asarray(v.n_used)[g]))
    if k < 1:
        return np.zeros(0)
    times = np.asarray(v.times_per_k[g, k - 1, :k], dtype=float)
    return np.sort(times[np.isfinite(times)])


# --- drawing (matplotlib) -------------------------------------------------------------

METHOD_COLOURS = {
    "greedy": "C0",
    "local": "C1",
    "gradient": "C2",
    "exhaustive": "C3",
    "uniform": "C7",
    "learned": "C5",
}
METHOD_MARKERS = {
    "greedy": "o",
    "local": "s",
    "gradient": "^",
    "exhaustive": "D",
    "uniform": "v",
    "learned": "P",
}
# dash patterns (offset, (on, off, ...)) in points, long enough to show in a legend
DENSITY_DASHES = {
    "none": "-",
    "det": (0, (6, 2.5)),
    "diag": (0, (1.5, 2.0)),
    "var": (0, (6, 2, 1.5, 2)),
}
LEGEND_HANDLE = 4.0  # legend line length, font sizes: room for two dash periods


def _variant_style(v) -> dict:
    """Line style of a variant `v` (a `_pipeline.Variant`: its `method` and `density`),
    the same in every figure: colour and marker shape by method, dash and marker fill by
    density (filled for ``"none"``, open otherwise), so two variants differ in two of
    them at least."""
    method, density = v.method, v.density
    return {
        "color": METHOD_COLOURS.get(method, "k"),
        "marker": METHOD_MARKERS.get(method, "x"),
        "ls": DENSITY_DASHES.get(density, (0, (3, 1.5))),
        "ms": 4,
        "lw": 1.4,
        "mfc": None if density == "none" else "white",
    }


def plain_log_labels(ax) -> None:
    """Label a log y axis with plain numbers (1, 2, 3, 5, 10, 20, ...) instead of powers;
    the other minor ticks stay unlabelled."""
    from matplotlib.ticker import FuncFormatter

    def minor(y, _):
        lead = round(y / 10 ** np.floor(np.log10(y))) if y > 0 else 0
        return f"{y:g}" if lead in (2, 3, 5) else ""

    ax.yaxis.set_major_formatter(FuncFormatter(lambda y, _: f"{y:g}"))
    ax.yaxis.set_minor_formatter(FuncFormatter(minor))
    ax.tick_params(axis="y", which="minor", labelsize=8)


def draw_curve(ax, analysis, g: int, chosen: str, k: int) -> None:
    """Gesture `g`'s RMS error (degrees) against k for every variant, log y; the drawn
    variant's point at `k` ringed."""
    for name, v in analysis.variants.items():
        rms = np.asarray(v.rms[g], dtype=float)
        ks = np.arange(rms.shape[0])
        y = np.where(rms > 0, rms, np.nan)
        ax.plot(ks[1:], y[1:], label=name, **_variant_style(v))
    rms = np.asarray(analysis.variants[chosen].rms[g], dtype=float)
    if 0 < k < rms.shape[0] and rms[k] > 0:
        ax.plot(
            [k],
            [rms[k]],
            "o",
            ms=10,
            mfc="none",
            mec="k",
            mew=1.2,
            label=f"drawn: {chosen}, k = {k}",
        )
    from matplotlib.ticker import MaxNLocator

    ax.set_yscale("log")
    plain_log_labels(ax)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("number of primitives k")
    ax.set_ylabel("RMS reconstruction error (deg)")
    ax.set_title("this gesture's Fig. 7", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper right", handlelength=LEGEND_HANDLE)


def draw_stick(
    ax,
    joints: dict,
    limbs: tuple[str, ...],
    view: str,
    paths: dict | None = None,
    body: Body = Body(),
) -> None:
    """One stick figure: `joints` limb -> `(3, 3)` metres (one pose of `body_points`);
    `paths` limb -> `(N, 3)` end positions over the gesture, drawn faint."""
    from matplotlib.patches import Circle

    def order(limb):  # far side first: in the side view the left limbs are behind
        return (0 if limb.startswith("left") else 1) if view == "side" else 0

    for line in trunk_lines(body):
        xy = project(line, view)
        ax.plot(xy[:, 0], xy[:, 1], "-", color="0.35", lw=2.2, solid_capstyle="round")
    hc = project(head_centre(body), view)
    ax.add_patch(Circle(tuple(hc), body.head_radius, fill=False, ec="0.35", lw=1.8))
    for limb in sorted(LIMBS, key=lambda name: (name in limbs, order(name))):
        xy = project(joints[limb], view)
        used = limb in limbs
        colour = LIMB_COLOURS[limb] if used else "0.78"
        alpha = 0.55 if used and view == "side" and limb.startswith("left") else 1.0
        if used and paths is not None:
            p = project(paths[limb], view)
            ax.plot(p[:, 0], p[:, 1], "-", color=colour, lw=0.8, alpha=0.35)
        ax.plot(
            xy[:, 0],
            xy[:, 1],
            "-",
            color=colour,
            lw=2.6 if used else 1.8,
            alpha=alpha,
            solid_capstyle="round",
            zorder=3 if used else 2,
        )
        if used:
            ax.plot(xy[1:, 0], xy[1:, 1], "o", color=colour, ms=3.5, alpha=alpha, zorder=4)


def _style_stick_axes(ax, limits, body: Body) -> None:
    (x0, x1), (y0, y1) = limits
    ax.axhline(-(body.thigh + body.shank), color="0.6", lw=0.8, zorder=0)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xticks([])
    ax.set_yticks([])
    for spine in ax.spines.values():
        spine.set_color("0.8")


def pose_figure(
    analysis,
    g: int,
    limbs: tuple[str, ...],
    limits,
    variant: str | None = None,
    k_max: int = POSE_K,
    body: Body = Body(),
):
    """The poses figure of gesture `g` (a matplotlib Figure, not saved).

    - `analysis`: a `_pipeline.Analysis` whose `mean` is `(G, N, 4 L)` degrees.
    - `limbs`: the L limb names of the angles, in order.
    - `limits`: `((x0, x1), (y0, y1))` metres for every stick panel (`pose_limits`).
    - `variant`: whose primitives (default `pose_variant`); `k_max`: at most this many.
    """
    from matplotlib.lines import Line2D

    plt = _plt()

    variant = variant or pose_variant(analysis)
    times = pose_times(analysis, g, variant, k_max)
    k = times.shape[0]
    mean = np.asarray(analysis.mean[g], dtype=float)
    poses = body_points(pose_at(mean, times) if k else mean[:1], limbs, body)
    paths = {limb: j[:, 2] for limb, j in body_points(mean, limbs, body).items()}
    cols = max(k, 1)
    lay = _layout(cols, limits)
    fig = plt.figure(figsize=(lay["width"], lay["height"]))
    draw_curve(fig.add_axes(lay["curve"]), analysis, g, variant, k)
    first = None
    for row, view in enumerate(VIEWS):
        for c in range(cols):
            ax = fig.add_axes(lay["panel"](row, c), sharex=first, sharey=first)
            first = first or ax
            draw_stick(ax, {limb: j[c] for limb, j in poses.items()}, limbs, view, paths, body)
            _style_stick_axes(ax, limits, body)
            if row == 0:
                label = f"p{c + 1}: t = {times[c]:.2f}" if k else "no primitives (t = 0)"
                ax.set_title(label, fontsize=9)
            if c == 0:
                ax.set_ylabel("front view" if view == "front" else "side view", fontsize=9)
    handles = [Line2D([], [], color=LIMB_COLOURS[limb], lw=2.6, label=limb) for limb in limbs]
    if len(set(limbs)) < len(LIMBS):
        handles.append(Line2D([], [], color="0.78", lw=1.8, label="not in the limb set (neutral)"))
    fig.legend(
        handles=handles,
        loc="upper left",
        ncol=len(handles),
        fontsize=8,
        frameon=False,
        bbox_to_anchor=lay["legend"],
    )
    x, y = lay["caption"]
    fig.text(x, y, pose_caption(lay["width"]), fontsize=7.5, ha="left", va="top", color="0.25")
    what = {
        0: f"{variant} placed no primitives; the mean pose at t = 0",
        1: f"the primitive of {variant} as a pose of the mean trajectory",
    }.get(k, f"the {k} primitives of {variant} as poses of the mean trajectory, sorted in time")
    fig.suptitle(f"{analysis.names[g]}: {what}", fontsize=11, y=lay["title"])
    return fig


def _layout(cols: int, limits, panel_h: float = 2.5) -> dict:
    """Figure size (inches) and axes rectangles (figure fractions) for `cols` primitives:
    the curve on the left, the stick panels (equal aspect for `limits`) on the right."""
    (x0, x1), (y0, y1) = limits
    panel_w = panel_h * (x1 - x0) / (y1 - y0)
    gap, left, curve_w, curve_gap, right = 0.08, 0.75, 3.8, 0.75, 0.1
    top, bottom = 0.75, 1.25
    sticks_w = cols * panel_w + (cols - 1) * gap
    width = max(left + curve_w + curve_gap + sticks_w + right, 9.0)
    height = top + 2 * panel_h + gap + bottom
    x_sticks = left + curve_w + curve_gap

    def rect(x, y, w, h):
        return [x / width, y / height, w / width, h / height]

    def panel(row, c):
        y = bottom + (1 - row) * (panel_h + gap)
        return rect(x_sticks + c * (panel_w + gap), y, panel_w, panel_h)

    return {
        "width": width,
        "height": height,
        "panel": panel,
        "curve": rect(left, bottom, curve_w, 2 * panel_h + gap),
        "legend": (x_sticks / width, (bottom - 0.12) / height),
        "caption": (left / width, (bottom - 0.62) / height),
        "title": 1 - 0.2 / height,
    }


def pose_caption(width: float = 0.0) -> str:
    """What the stick panels show (the figure's caption text), wrapped to about `width`
    inches of 7.5 pt text (0: one line)."""
    import textwrap

    text = (
        "Top: front view (the body's right to the right, as seen from behind); bottom: "
        "side view from the body's right (forward to the right; the left limbs, behind, "
        "lighter). Same scale in every panel. Coloured: the limbs analysed, posed from "
        "the mean angles at each primitive time; faint line: the path of their wrist / "
        "ankle over the whole gesture; grey horizontal line: the floor under the standing "
        "body."
    )
    return textwrap.fill(text, int(width * 16)) if width else text


def poses_figures(analysis, folder: Path, limbs: tuple[str, ...], save) -> list[Path]:
    """`folder/poses_<gesture>.png` for every gesture; `save(fig, path)` writes one.
    Returns the paths written; none if the angles do not match the limb set."""
    d = analysis.mean.shape[-1]
    if not analysis.variants or d != 4 * len(limbs) or any(x not in LIMBS for x in limbs):
        return []
    limits = pose_limits(analysis.mean, limbs)
    out, seen = [], set()
    for g, name in enumerate(analysis.names):
        slug = gesture_slug(name)
        if slug in seen:
            slug = f"{slug}_{g}"
        seen.add(slug)
        out.append(save(pose_figure(analysis, g, limbs, limits), folder / f"poses_{slug}.png"))
    return out
