"""The run's figures (matplotlib, the optional ``plots`` extra), after the paper:

- `fig7_error.png`: RMS reconstruction error (degrees, one measure for every variant)
  against the number of primitives, log scale, mean over gestures (Fig. 7);
- `fig5_6_reconstruction.png`: the figure gesture's D = 4 x L angles (one row each) with
  2, 4 and 8 primitives, without (greedy) and with the optimisation (local): mean, spline,
  one-standard-deviation band, the k primitives (circles) and the two endpoints t = 0 and
  t = 1 (grey squares: knots of every spline, not primitives) (Figs. 5 and 6); a
  `figure_gesture` not in the data draws the first gesture, with a warning
  (`figure_gesture_choice`);
- `fig2_density.png`: the density `|C|^(-1/2)` along each gesture's mean trajectory,
  one log scale (the same limits) in every panel, with the primitives of the local method
  at k = 4 (Fig. 2);
- `poses_<gesture>.png`: per gesture its own Fig. 7 curve and stick figures of the whole
  body at each primitive time (see `_poses_figure`).

Panels that draw the same quantity side by side share its axis scale; lines that share
a legend differ in colour and marker as well as dash (dashes long enough to show).
"""

import io
import sys
from pathlib import Path

import numpy as np

from ._criterion import reconstruct
from ._files import write_bytes_atomic
from ._poses_figure import LEGEND_HANDLE, _plt, _variant_style, plain_log_labels, poses_figures
from ._stages import OutputParams
from ._validate import Boundary
from .kinematics import ANGLE_NAMES

CAPTIONS = {
    "fig7_error": "RMS reconstruction error (degrees) against the number of primitives, "
    "mean over gestures, every variant (paper Fig. 7); each point is the set "
    "with exactly k primitives, so a curve may rise with k (the tables name "
    "where, with the best set with at most k).",
    "fig5_6_reconstruction": "the figure gesture's angles (one row per angle) with the "
    "spline through k primitives for each k of output.figure_k, "
    "greedy and optimised (paper Figs. 5 and 6); each panel "
    "titled by its k shows k primitives (circles) and, in "
    "addition, the two endpoints t = 0 and t = 1 (grey squares), "
    "knots of every spline but not primitives.",
    "fig2_density": "the density |C|^(-1/2) along each gesture's mean trajectory, one log "
    "scale (the same limits) in every panel, with the local primitives at "
    "k = 4 (paper Fig. 2).",
    "poses": "primitives as poses, one file per gesture: the gesture's own Fig. 7 curve "
    "and a stick figure of the whole body (front view from behind and side view "
    "from the right, one scale for all) at each primitive time (local/det, or the "
    "first variant, at k = min(k_max, 6)), posed from the mean angles; the limbs "
    "analysed in colour with their wrist / ankle path, the others hanging in grey.",
}


def angle_labels(d: int, limbs: tuple[str, ...] = ("right_arm",)) -> list[str]:
    """Row labels for `d` angles: the angle names for one limb, ``"<limb> <angle>"`` for
    several, ``"angle i"`` when `d` is not 4 x len(limbs)."""
    if d != 4 * len(limbs):
        return [f"angle {i}" for i in range(d)]
    if len(limbs) == 1:
        return list(ANGLE_NAMES)
    return [f"{limb} {a}" for limb in limbs for a in ANGLE_NAMES]


def figure_lines(paths: list[Path]) -> list[str]:
    """Markdown bullets naming each figure file with what it shows; the per-gesture
    poses files in one bullet."""
    lines, poses = [], []
    for p in paths:
        if p.name.startswith("poses_"):
            poses.append(p)
            continue
        caption = CAPTIONS.get(p.stem)
        lines.append(f"- `figures/{p.name}`" + (f": {caption}" if caption else ""))
    if poses:
        names = ", ".join(f"`figures/{p.name}`" for p in poses)
        lines.append(f"- {names}: {CAPTIONS['poses']}")
    return lines


def _save(fig, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return write_bytes_atomic(path, buf.getvalue())


def error_figure(analysis, path: Path | None):
    """Fig. 7: every variant's RMS error (degrees, `rms` `(G, K+1)`) against k, mean over
    gestures, log scale. Written to `path` (returned); `path` None: the matplotlib Figure,
    not saved (as for every figure here)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for v in analysis.variants.values():
        rms = np.nanmean(v.rms, axis=0)
        k = np.arange(rms.shape[0])
        ax.plot(
            k[1:],
            rms[1:],
            label=f"{v.method}, density {v.density}",
            **{**_variant_style(v), "ms": 6},
        )
    from matplotlib.ticker import MaxNLocator

    ax.set_yscale("log")
    plain_log_labels(ax)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("number of primitives k")
    ax.set_ylabel("RMS reconstruction error (degrees, mean over gestures)")
    ax.set_title("Error vs number of primitives (paper Fig. 7)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, handlelength=LEGEND_HANDLE)
    return fig if path is None else _save(fig, path)


ENDPOINT_STYLE = {"marker": "s", "ls": "none", "color": "0.45", "ms": 5}
PRIMITIVE_STYLE = {"marker": "o", "ls": "none", "mfc": "none", "color": "C0", "ms": 6, "mew": 1.3}


def _nearest(times, n: int):
    """The nearest samples `(k,)` of `times` `(k,)` in [0, 1] on the grid of `n`."""
    return np.clip(np.rint(np.asarray(times) * (n - 1)).astype(int), 0, n - 1)


def _draw_angle(ax, t, mean, sd, recon, times) -> None:
    """One angle's panel: `t` `(N,)`, `mean`, `sd`, `recon` `(N,)` degrees; `times` the
    `k` primitive times `(k,)`. The endpoints t = 0 and t = 1 (knots of every spline,
    not primitives) are drawn apart from the primitives, as grey squares."""
    n = t.shape[0]
    ax.fill_between(t, mean - sd, mean + sd, color="0.85", label="mean +- 1 sd")
    ax.plot(t, mean, "k-", lw=1.2, label="mean")
    ax.plot(t, recon, "C3", ls=(0, (5, 2)), lw=1.3, label="spline")
    ax.plot(
        [0.0, 1.0],
        recon[[0, n - 1]],
        label="endpoints t = 0, 1 (knots, not primitives)",
        clip_on=False,
        zorder=4,
        **ENDPOINT_STYLE,
    )
    ax.plot(times, recon[_nearest(times, n)], label="the k primitives", zorder=5, **PRIMITIVE_STYLE)


def figure_gesture_choice(analysis, wanted: str) -> tuple[str | None, str]:
    """The gesture of the reconstruction figure and a warning (one line, "" if none):
    `wanted` (``output.figure_gesture``) if the data has it, else the first gesture,
    the warning naming the gestures one can choose. `(None, "")` without gestures."""
    names = list(analysis.names)
    if not names:
        return None, ""
    if wanted in names:
        return wanted, ""
    shown = ", ".join(repr(n) for n in names[:12]) + (", ..." if len(names) > 12 else "")
    return names[0], (
        f"output.figure_gesture = {wanted!r} is not in the data; the "
        f"reconstruction figure shows the first gesture, {names[0]!r} "
        f"(the data has {shown})"
    )


def reconstruction_figure(
    analysis,
    gesture: str,
    ks,
    boundary: Boundary,
    density: str,
    path: Path | None,
    limbs: tuple[str, ...] = ("right_arm",),
):
    """Figs. 5 and 6: gesture `gesture`'s D angles (rows; `analysis.mean` `(G, N, D)`
    degrees) reconstructed with each k of `ks` (columns), greedy and local; the rows share
    their y scale across the columns. Each column is titled by its number of primitives
    k and draws those k as circles; the endpoints t = 0 and t = 1 (always knots of the
    spline) as grey squares, named in the legend as not primitives. None if the gesture
    or both methods are missing (`draw_figures` picks a gesture that exists,
    `figure_gesture_choice`)."""
    if gesture not in analysis.names:
        return None
    methods = [m for m in ("greedy", "local") if f"{m}/{density}" in analysis.variants]
    if not methods:
        return None
    g = analysis.names.index(gesture)
    k_avail = analysis.variants[f"{methods[0]}/{density}"].times_per_k.shape[1]
    ks = [k for k in ks if 1 <= k <= k_avail]
    if not ks:
        return None
    n, d = analysis.mean.shape[1:]
    labels = angle_labels(d, limbs)
    cols = len(ks) * len(methods)
    plt = _plt()
    height = 2.25 * d + 0.6
    fig, axes = plt.subplots(
        d, cols, figsize=(3.2 * cols, height), sharex=True, sharey="row", squeeze=False
    )
    t = np.arange(n) / (n - 1)
    mean, sd = analysis.mean[g], np.sqrt(analysis.var[g])
    col = 0
    for method in methods:
        v = analysis.variants[f"{method}/{density}"]
        for k in ks:
            times = v.times_per_k[g, k - 1, :k]
            times = times[np.isfinite(times)]
            recon = np.asarray(reconstruct(mean, times, boundary))
            for i in range(d):
                _draw_angle(axes[i, col], t, mean[:, i], sd[:, i], recon[:, i], np.sort(times))
            label = "optimised (local)" if method == "local" else "greedy"
            axes[0, col].set_title(
                f"{label}, k = {len(times)} primitive{'s' if len(times) != 1 else ''}", fontsize=9
            )
            axes[-1, col].set_xlabel("t")
            col += 1
    for i in range(d):
        axes[i, 0].set_ylabel(f"{labels[i]} (deg)", fontsize=9 if d <= 4 else 8)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(
        handles,
        labels,
        loc="lower center",
        ncol=len(labels),
        fontsize=8,
        handlelength=3.0,
        frameon=False,
    )
    fig.suptitle(
        f"{gesture}: reconstruction from k primitives (circles; the endpoints "
        f"t = 0, 1, grey squares, are extra knots), density {density} "
        "(paper Figs. 5 and 6)"
    )
    fig.tight_layout(rect=(0, 0.35 / height, 1, 1 - 0.4 / height))
    return fig if path is None else _save(fig, path)


def density_figure(analysis, path: Path | None, k: int = 4):
    """Fig. 2: the det density (`analysis.beta["det"]` `(G, N, D)`, equal for every angle)
    along each gesture's mean, log scale, one panel per gesture; every panel has the same
    axis limits (those of all gestures together, `density_limits`), the scale labelled
    once; the local/det primitives at `k` dashed. None without the det
    density."""
    if "det" not in analysis.beta:
        return None
    plt = _plt()
    g_count = len(analysis.names)
    cols = min(4, g_count)
    rows = int(np.ceil(g_count / cols))
    height = 2.6 * rows + 0.4
    fig, axes = plt.subplots(
        rows, cols, figsize=(3.4 * cols, height), squeeze=False, sharex=True, sharey=True
    )
    n = analysis.mean.shape[1]
    t = np.arange(n) / (n - 1)
    local = analysis.variants.get("local/det")
    for g, name in enumerate(analysis.names):
        ax = axes[g // cols, g % cols]
        beta = analysis.beta["det"][g, :, 0]
        ax.plot(t, beta, "C1-")
        if local is not None and local.times_per_k.shape[1] >= k:
            for tk in local.times_per_k[g, k - 1, :k]:
                ax.axvline(tk, color="C0", lw=0.8, ls="--")
        ax.set_title(name, fontsize=9)
    lo, hi = density_limits(analysis.beta["det"][..., 0])
    for ax in axes.flat:  # one scale: set explicitly, not left to autoscaling
        ax.set_yscale("log")
        ax.set_ylim(lo, hi)
    for j in range(g_count, rows * cols):
        axes[j // cols, j % cols].axis("off")
    for c in range(cols):  # the x axis labelled under the lowest panel of each column
        last = max(r for r in range(rows) if r * cols + c < g_count)
        axes[last, c].set_xlabel("t")
        axes[last, c].xaxis.set_tick_params(labelbottom=True)
    fig.supylabel("density |C|^(-1/2), log scale (the same in every panel)", fontsize=10)
    fig.suptitle(
        f"Density along each mean trajectory; dashed: local primitives at k = {k} (paper Fig. 2)"
    )
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.35 / height))
    return fig if path is None else _save(fig, path)


def density_limits(beta) -> tuple[float, float]:
    """The shared y limits of the density panels: the smallest and largest positive finite
    value of `beta` `(G, N)` over all gestures, widened by 10 % on the log scale."""
    b = np.asarray(beta, dtype=float)
    b = b[np.isfinite(b) & (b > 0)]
    if b.size == 0:
        return 0.1, 10.0
    lo, hi = np.log10(b.min()), np.log10(b.max())
    pad = 0.1 * max(hi - lo, 0.1)
    return float(10 ** (lo - pad)), float(10 ** (hi + pad))


def draw_figures(
    analysis, output: OutputParams, folder: Path, limbs: tuple[str, ...] | None = None
) -> list[Path]:
    """Every figure into `folder`; returns the paths written.

    - `analysis`: a `_pipeline.Analysis`, angles `(G, N, D)` with D = 4 x len(limbs).
    - `output`: the output stage's parameters (`_stages.OutputParams`: the density
      kinds, the spline's boundary, the figure gesture and its k, the limbs).
    - `limbs`: the limb set of the angles; default `output.limbs`.

    An `output.figure_gesture` not in the data: one line on stderr (``warning: ...``,
    naming the gestures one can choose) and the reconstruction figure of the first
    gesture, so a figure is drawn and the report says which (`figure_gesture_choice`).
    """
    if limbs is None:
        limbs = output.limbs
    error = error_figure(analysis, folder / "fig7_error.png")
    density = "det" if "det" in output.densities else output.densities[0]
    gesture, warning = figure_gesture_choice(analysis, output.figure_gesture)
    if warning:
        print(f"warning: {warning}", file=sys.stderr, flush=True)
    rec = (
        None
        if gesture is None
        else reconstruction_figure(
            analysis,
            gesture,
            output.figure_k,
            output.boundary,
            density,
            folder / "fig5_6_reconstruction.png",
            limbs=limbs,
        )
    )
    dens = density_figure(analysis, folder / "fig2_density.png")
    # each a Path, given one; None where not drawn
    out = [p for p in (error, rec, dens) if isinstance(p, Path)]
    return out + poses_figures(analysis, folder, limbs, _save)
