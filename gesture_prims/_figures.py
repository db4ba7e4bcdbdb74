"""The run's figures (matplotlib, the optional ``plots`` extra), after the paper:

- `fig7_error.png`: RMS reconstruction error (degrees, one measure for every variant)
  against the number of primitives, log scale, mean over gestures (Fig. 7);
- `fig5_6_reconstruction.png`: the figure gesture's four angles with 2, 4 and 8
  primitives, without (greedy) and with the optimisation (local): mean, spline,
  one-standard-deviation band, primitives and endpoints (Figs. 5 and 6);
- `fig2_density.png`: the density `|C|^(-1/2)` along each gesture's mean trajectory,
  log scale, with the primitives of the local method at k = 4 (Fig. 2).
"""

from pathlib import Path

import numpy as np

from ._criterion import reconstruct
from .kinematics import ANGLE_NAMES


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    import io

    from ._files import write_bytes_atomic

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return write_bytes_atomic(path, buf.getvalue())


def error_figure(analysis, path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    styles = {"greedy": "-", "local": "-.", "gradient": ":", "exhaustive": "--"}
    for v in analysis.variants.values():
        rms = np.nanmean(v["rms"], axis=0)
        k = np.arange(rms.shape[0])
        color = "C0" if v["density"] == "none" else ("C1" if v["density"] == "det" else "C2")
        marker = "o" if v["method"] == "exhaustive" else None
        ax.plot(k[1:], rms[1:], styles.get(v["method"], "-"), color=color, marker=marker,
                label=f"{v['method']}, density {v['density']}")
    ax.set_yscale("log")
    ax.set_xlabel("number of primitives k")
    ax.set_ylabel("RMS reconstruction error (degrees, mean over gestures)")
    ax.set_title("Error vs number of primitives (paper Fig. 7)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def reconstruction_figure(analysis, gesture: str, ks, boundary: str, density: str,
                          path: Path) -> Path | None:
    if gesture not in analysis.names:
        return None
    g = analysis.names.index(gesture)
    plt = _plt()
    methods = [m for m in ("greedy", "local") if f"{m}/{density}" in analysis.variants]
    ks = [k for k in ks if k <= analysis.variants[f"{methods[0]}/{density}"]["times_per_k"]
          .shape[1]]
    fig, axes = plt.subplots(4, len(ks) * len(methods), figsize=(3.2 * len(ks) * len(methods),
                                                                  9), sharex=True)
    axes = np.atleast_2d(axes).reshape(4, -1)
    n = analysis.mean.shape[1]
    t = np.arange(n) / (n - 1)
    mean, sd = analysis.mean[g], np.sqrt(analysis.var[g])
    col = 0
    for method in methods:
        v = analysis.variants[f"{method}/{density}"]
        for k in ks:
            times = v["times_per_k"][g, k - 1, :k]
            recon = np.asarray(reconstruct(mean, times, boundary))
            knots = np.concatenate([[0.0], np.sort(times), [1.0]])
            idx = np.clip(np.rint(knots * (n - 1)).astype(int), 0, n - 1)
            for i in range(4):
                ax = axes[i, col]
                ax.fill_between(t, mean[:, i] - sd[:, i], mean[:, i] + sd[:, i], color="0.85",
                                label="mean +- 1 sd")
                ax.plot(t, mean[:, i], "k-", lw=1.2, label="mean")
                ax.plot(t, recon[:, i], "C3--", lw=1.2, label="spline")
                ax.plot(knots, recon[idx, i], "o", mfc="none", color="C0", label="primitives")
                if col == 0:
                    ax.set_ylabel(f"{ANGLE_NAMES[i]} (deg)")
            label = "optimised (local)" if method == "local" else "greedy"
            axes[0, col].set_title(f"{label}, k = {k}", fontsize=9)
            axes[3, col].set_xlabel("t")
            col += 1
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle(f"{gesture}: reconstruction from primitives, density {density} "
                 "(paper Figs. 5 and 6)")
    return _save(fig, path)


def density_figure(analysis, path: Path, k: int = 4) -> Path | None:
    if "det" not in analysis.beta:
        return None
    plt = _plt()
    g_count = len(analysis.names)
    cols = 4
    rows = int(np.ceil(g_count / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 2.6 * rows), squeeze=False)
    n = analysis.mean.shape[1]
    t = np.arange(n) / (n - 1)
    local = analysis.variants.get("local/det")
    for g, name in enumerate(analysis.names):
        ax = axes[g // cols, g % cols]
        beta = analysis.beta["det"][g, :, 0]
        ax.semilogy(t, beta, "C1-")
        if local is not None and local["times_per_k"].shape[1] >= k:
            for tk in local["times_per_k"][g, k - 1, :k]:
                ax.axvline(tk, color="C0", lw=0.8, ls="--")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("t")
    for j in range(g_count, rows * cols):
        axes[j // cols, j % cols].axis("off")
    axes[0, 0].set_ylabel("density |C|^(-1/2)")
    fig.suptitle(f"Density along each mean trajectory; dashed: local primitives at k = {k} "
                 "(paper Fig. 2)")
    fig.tight_layout()
    return _save(fig, path)


def draw_figures(analysis, cfg, folder: Path) -> list[Path]:
    """Every figure into `folder`; returns the paths written."""
    out = [error_figure(analysis, folder / "fig7_error.png")]
    density = "det" if "det" in cfg.primitives.densities else cfg.primitives.densities[0]
    rec = reconstruction_figure(analysis, cfg.output.figure_gesture, cfg.output.figure_k,
                                cfg.primitives.boundary, density,
                                folder / "fig5_6_reconstruction.png")
    dens = density_figure(analysis, folder / "fig2_density.png")
    return out + [p for p in (rec, dens) if p is not None]
