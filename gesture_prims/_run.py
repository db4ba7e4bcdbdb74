"""`gesture-prims run`: one config through the whole chain into an output folder.

OUT/config.toml    the resolved config (every key)
OUT/results.json   per gesture and variant: error curve, RMS error, primitive times;
                   provenance and wall times
OUT/figures/       the paper's Figs. 7, 5-6 and 2, and per gesture its primitives
                   as poses (poses_<gesture>.png), with matplotlib
OUT/report.md      tables and what the figures show
OUT/data/          the simulated dataset's recordings (simulated source only)
OUT/.checkpoints/run/  each (variant, gesture)'s primitives as soon as placed, keyed
                   by what they were made from: a run killed, or rerun after an
                   input was fixed, places only what it lacks
"""

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ._config import Config, config_to_toml
from ._figures import draw_figures, figure_gesture_choice, figure_lines
from ._files import (
    Checkpoints,
    remove_stale_temporaries,
    write_bytes_atomic,
    write_json_atomic,
)
from ._pipeline import (
    Analysis,
    Variant,
    analyse,
    provenance_line,
    read_repetitions,
    results_dict,
    running_best,
)
from ._stages import OutputParams, stage_params


def _comparison_table(analysis: Analysis, density: str) -> list[str]:
    """Greedy, local, gradient and exhaustive E, median over gestures, with the median
    gap to the exhaustive optimum where it exists."""
    methods = [
        m
        for m in ("greedy", "local", "gradient", "exhaustive")
        if f"{m}/{density}" in analysis.variants
    ]
    if not methods:
        return []
    opt = analysis.variants.get(f"exhaustive/{density}")
    k_max = analysis.variants[f"{methods[0]}/{density}"].error_curve.shape[1] - 1
    lines = [f"| k | {' | '.join(methods)} |", "|---" * (len(methods) + 1) + "|"]
    for k in range(1, k_max + 1):
        cells = []
        for m in methods:
            curve = analysis.variants[f"{m}/{density}"].error_curve
            if k >= curve.shape[1]:
                cells.append("-")
                continue
            cell = f"{np.nanmedian(curve[:, k]):.4g}"
            if opt is not None and k < opt.error_curve.shape[1] and m != "exhaustive":
                gap = curve[:, k] / opt.error_curve[:, k] - 1
                cell += f" ({np.nanmedian(gap):+.1%})"
            cells.append(cell)
        lines.append(f"| {k} | {' | '.join(cells)} |")
    return lines


RISING_WHY = (
    "Why an error curve can rise with k: the greedy and local sets for k and "
    "k + 1 are not nested optima (each adds to or moves the previous set), and a "
    "spline through more knots is not always closer; the curve is kept as "
    "computed (E, or RMS error, with exactly k primitives) and the row or value "
    "'best with at most k' is its running minimum over k' <= k, with the k' it "
    "comes from."
)


def mean_rms(v: Variant) -> np.ndarray:
    """A variant's RMS error (degrees) for k = 0..K, mean over gestures: `(K+1,)`."""
    return np.nanmean(v.rms, axis=0)


def timing(v: Variant) -> tuple[float, float]:
    """A variant's compile and run seconds (`analyse`)."""
    return float(v.compile_seconds), float(v.run_seconds)


def rises_with_k(curve, rtol: float = 1e-9) -> list[int]:
    """The k >= 1 of `curve` `(K+1,)` (k = 0..K) where the error at k + 1 exceeds the
    error at k by more than `rtol` (relative): where the curve rises."""
    c = np.asarray(curve, dtype=float)
    return [
        k
        for k in range(1, c.shape[0] - 1)
        if np.isfinite(c[k]) and np.isfinite(c[k + 1]) and c[k + 1] > c[k] * (1 + rtol)
    ]


def rising_sentence(name: str, measure: str, curve, rises: list[int], fmt: str) -> str:
    """One sentence naming where `name`'s `measure` `curve` `(K+1,)` rises (`rises`, the
    k of `rises_with_k`), with the values (formatted with `fmt`, as in the table) and the
    best with at most k + 1 primitives."""
    best, k_from = running_best(curve)
    parts = [
        f"from k = {k} to {k + 1} ({curve[k]:{fmt}} -> {curve[k + 1]:{fmt}}; the best "
        f"with at most {k + 1} is {best[k + 1]:{fmt}}, from k' = {k_from[k + 1]})"
        for k in rises
    ]
    return f"- {name}: the {measure} rises with k " + ", ".join(parts) + "."


def _rms_table(analysis: Analysis, k_max: int) -> tuple[list[str], list[str]]:
    """The table of every variant's mean RMS error at a few k (and at each k + 1 where a
    curve rises, with a row 'best with at most k' below it), its note on the seconds,
    and a sentence per variant whose curve rises (`rising_sentence`)."""
    ks = [k for k in (1, 2, 4, 6, 8, 10) if k <= k_max]
    # the k at which a curve rises are shown too
    ks = sorted(
        set(ks) | {k + 1 for v in analysis.variants.values() for k in rises_with_k(mean_rms(v))}
    )
    lines = [
        "| variant | " + " | ".join(f"k={k}" for k in ks) + " | compile s | run s | seconds |",
        "|---" * (len(ks) + 4) + "|",
    ]
    rising = []
    for name, v in analysis.variants.items():
        rms = mean_rms(v)
        cells = [f"{rms[k]:.3g}" if k < rms.shape[0] else "-" for k in ks]
        compile_s, run_s = timing(v)
        lines.append(
            f"| {name} | "
            + " | ".join(cells)
            + f" | {compile_s:.2f} | {run_s:.2f} | {v.seconds:.2f} |"
        )
        rises = rises_with_k(rms)
        if rises:
            best, k_from = running_best(rms)
            cells = [f"{best[k]:.3g} (k'={k_from[k]})" if k < rms.shape[0] else "-" for k in ks]
            lines.append(f"| {name}, best with at most k | " + " | ".join(cells) + " | | | |")
            rising.append(rising_sentence(name, "mean RMS error", rms, rises, ".3g"))
    lines += [
        "",
        "Seconds per variant: compile is the tracing and XLA compilation met while "
        "placing (the first call of each shape in this process, or a load from the "
        "compilation cache), run the rest; they sum to seconds. Gestures kept from "
        "checkpoints cost nothing.",
    ]
    return lines, rising


def _median_rising(analysis: Analysis, density: str) -> list[str]:
    """A sentence per method whose median E (density `density`) rises with k."""
    rising = []
    for m in ("greedy", "local", "gradient", "exhaustive"):
        v = analysis.variants.get(f"{m}/{density}")
        if v is not None:
            median = np.nanmedian(v.error_curve, axis=0)
            if rises := rises_with_k(median):
                rising.append(rising_sentence(m, "median E", median, rises, ".4g"))
    return rising


def _comparisons(analysis: Analysis, densities, why_said: bool) -> list[str]:
    """Per density kind of `densities` the methods compared (`_comparison_table`), with
    the sentences naming where a median E rises; `RISING_WHY` once, unless `why_said`."""
    lines = []
    for density in densities:
        table = _comparison_table(analysis, density)
        if not table:
            continue
        lines += [
            "",
            f"## Placement methods compared (E, density {density})",
            "",
            "Median over gestures; in brackets the median gap to the exhaustive optimum.",
            "",
        ] + table
        rising = _median_rising(analysis, density)
        if rising:
            lines += [""] + rising + ([] if why_said else ["", RISING_WHY])
            why_said = True
    return lines


def _figures_section(
    analysis: Analysis, output: OutputParams, figures: list[Path], note: str
) -> list[str]:
    """The figures drawn, each with what it shows, and the warning of a figure gesture
    not in the data; or why none was drawn (`note`)."""
    lines = ["", "## Figures", ""]
    if not figures:
        return lines + ["- none drawn (" + (note or "output.figures = false") + ")"]
    lines += figure_lines(figures)
    if any(p.stem == "fig5_6_reconstruction" for p in figures):
        _, warning = figure_gesture_choice(analysis, output.figure_gesture)
        lines += [f"- Warning: {warning}."] if warning else []
    return lines


def _inputs_sections(skipped, usage: str, notes) -> list[str]:
    """The inputs skipped (with how many of the input's members were used) and the notes
    of members used with something missing; nothing where there are none."""
    lines = []
    if skipped:
        lines += ["", f"## Inputs skipped ({len(skipped)})", ""]
        lines += [f"{usage[0].upper()}{usage[1:]}.", ""] if usage else []
        lines += [f"- `{path}`: {why}" for path, why in skipped]
    if notes:
        lines += ["", f"## Notes ({len(notes)})", ""]
        lines += [f"- `{path}`: {text}" for path, text in notes]
    return lines


def report_text(
    analysis: Analysis,
    output: OutputParams,
    figures: list[Path],
    wall: dict,
    note: str = "",
    skipped=(),
    usage: str = "",
    notes=(),
    origin: dict | None = None,
) -> str:
    """The output stage's report.md: the tables, the figures and what they show, the
    inputs skipped (`skipped`: `(path, reason)` pairs; `usage`: how many of an input's
    recordings or files were used, e.g. "2 of 3 recordings used"), the `notes` (`(path,
    note)`: used with something missing) and the wall times; `origin` the input read
    (`Repetitions.origin`, named with its SHA-256 on the first line). Each variant's
    seconds are split into compile and run (`analyse`); an error curve that rises with k
    gets a sentence naming the variant and the ks and a row 'best with at most k' (its
    running minimum over k' <= k, `running_best`). `output`: the run's config file,
    k_max, density kinds and figure gesture."""
    n = analysis.mean.shape[1]
    lines = [
        "# gesture-prims run",
        "",
        f"{provenance_line(output, origin)}; {len(analysis.names)} gestures, "
        f"{sum(analysis.counts)} repetitions, N = {n}; "
        f"limbs {', '.join(analysis.limbs)} (D = {analysis.mean.shape[-1]}).",
        "",
        "Measures: `E` is the paper's criterion summed over the samples (density-weighted, "
        "so its scale differs between density kinds); the comparable measure across all "
        "variants, used in Fig. 7, is the RMS reconstruction error in degrees "
        "(mean minus spline over samples and angles).",
        "",
        "## RMS reconstruction error (degrees), mean over gestures",
        "",
    ]
    table, rising = _rms_table(analysis, output.k_max)
    lines += table
    if rising:
        lines += [""] + rising + ["", RISING_WHY]
    lines += _comparisons(analysis, output.densities, why_said=bool(rising))
    lines += _figures_section(analysis, output, figures, note)
    lines += _inputs_sections(skipped, usage, notes)
    lines += ["", f"Wall time: {', '.join(f'{k} {v:.1f} s' for k, v in wall.items())}.", ""]
    return "\n".join(lines)


def run_experiment(
    cfg: Config, out: Path, progress: Callable[[str, float], None] | None = None
) -> dict:
    """Run `cfg` into `out` (created); returns the results.json content.

    The command's entry: `cfg` is resolved here once into each stage's parameters
    (`stage_params`), and each stage gets its own. Recordings, files and gestures that
    could not be used are in its ``skipped`` (and report.md). The outputs are written
    only once everything is computed, each atomically, results.json last: a run that
    fails or is killed leaves the previous run's outputs whole (only figures/ may
    already be new). Each (variant, gesture)'s primitives are kept in
    ``out/.checkpoints/run`` as soon as placed, so the next run into `out` places only
    the variants and gestures whose inputs or settings changed or that were not reached
    (a variant's seconds count only what it placed).

    `progress`, if given, is called with the name and seconds of each step as it ends:
    "data", each variant ("greedy/none", ...), "figures"."""
    params = stage_params(cfg)
    out.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out, ("config.toml", "results.json", "report.md"))
    wall = {}
    t0 = time.perf_counter()
    reps = read_repetitions(params.data, out, params.stats)
    wall["data"] = time.perf_counter() - t0
    if progress is not None:
        progress("data", wall["data"])
    t1 = time.perf_counter()
    analysis = analyse(
        reps,
        params.stats,
        params.placement,
        progress=progress,
        checkpoints=Checkpoints(out / ".checkpoints" / "run"),
    )
    wall["analysis"] = time.perf_counter() - t1
    figures, note = [], ""
    if params.output.figures:
        t2 = time.perf_counter()
        try:
            figures = draw_figures(analysis, params.output, out / "figures")
        except ImportError:  # matplotlib, imported by the figures as they are drawn
            note = "matplotlib is not installed: pip install 'gesture-prims[plots]'"
        wall["figures"] = time.perf_counter() - t2
        if progress is not None:
            progress("figures", wall["figures"])
    wall["total"] = time.perf_counter() - t0
    results = results_dict(analysis, reps, params.output, wall)
    write_bytes_atomic(
        out / "report.md",
        report_text(
            analysis,
            params.output,
            figures,
            wall,
            note,
            reps.skipped,
            reps.usage(),
            reps.notes,
            reps.origin,
        ).encode(),
    )
    write_bytes_atomic(out / "config.toml", config_to_toml(cfg).encode())
    write_json_atomic(out / "results.json", results)
    return results
