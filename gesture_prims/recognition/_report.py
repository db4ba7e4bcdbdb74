"""The recognition experiment's outputs from its results dict: the summary
(`summary_lines`), recognition.md (`report_markdown`) and recognition.png
(`accuracy_figure`)."""

from pathlib import Path

import numpy as np

from .._files import write_bytes_atomic


def _pct(v: float) -> str:
    return f"{100 * v:.1f}"


def best_variant(res: dict, k: int, measure: str = "accuracy", controls: bool = True) -> str | None:
    """The primitives variant of `res` with the highest `measure` (``"accuracy"``, per
    repetition, or ``"sequence_accuracy"``) at `k` (the first of a tie, in the table's
    order); without `controls`, not the uniform-times control. None without one (or
    without the measure)."""
    names = [
        n
        for n, v in res["variants"].items()
        if v["kind"] == "primitives"
        and measure in v
        and np.isfinite(v[measure][k - 1])
        and (controls or v.get("method") != "uniform")
    ]
    return max(names, key=lambda n: res["variants"][n][measure][k - 1], default=None)


def summary_lines(res: dict) -> list[str]:
    """The run's summary, each phrase exactly as in recognition.md's tables (the same
    variant, k, measure and rounding): the most accurate primitives variant at
    ``table_k`` per repetition (and its per-sequence accuracy), the most accurate per
    sequence if another, the best (variant, k) over every k per repetition, and each
    baseline. `recognise` prints them joined by "; ", recognition.md lists them."""
    tk = res["settings"]["table_k"]
    out = []
    best = best_variant(res, tk)
    if best is not None:
        v = res["variants"][best]
        seq = (
            f" ({_pct(v['sequence_accuracy'][tk - 1])} % per sequence)"
            if "sequence_accuracy" in v
            else ""
        )
        out.append(
            f"most accurate at k = {tk} (table_k), per repetition: {best} "
            f"{_pct(v['accuracy'][tk - 1])} %{seq}"
        )
        placed = best_variant(res, tk, controls=False)
        if placed is not None and placed != best:
            w = res["variants"][placed]
            seq = (
                f" ({_pct(w['sequence_accuracy'][tk - 1])} % per sequence)"
                if "sequence_accuracy" in w
                else ""
            )
            out.append(
                f"most accurate placement (not the uniform control) at k = {tk}, "
                f"per repetition: {placed} {_pct(w['accuracy'][tk - 1])} %{seq}"
            )
        seq_best = best_variant(res, tk, "sequence_accuracy")
        if seq_best is not None and seq_best != best:
            s = res["variants"][seq_best]["sequence_accuracy"][tk - 1]
            if s > v["sequence_accuracy"][tk - 1]:
                out.append(f"most accurate at k = {tk}, per sequence: {seq_best} {_pct(s)} %")
        top = max(
            (
                (n, k)
                for n, w in res["variants"].items()
                if w["kind"] == "primitives"
                for k in res["k"]
                if np.isfinite(w["accuracy"][k - 1])
            ),
            key=lambda nk: res["variants"][nk[0]]["accuracy"][nk[1] - 1],
        )
        if top != (best, tk):
            a = res["variants"][top[0]]["accuracy"][top[1] - 1]
            out.append(
                f"most accurate over every k, per repetition: {top[0]} at k = {top[1]} {_pct(a)} %"
            )
    for b in ("trajectory", "trajectory+tolerance", "dtw"):
        if b in res["variants"]:
            v = res["variants"][b]
            seq = (
                f" ({_pct(v['sequence_accuracy'])} % per sequence)"
                if "sequence_accuracy" in v
                else ""
            )
            out.append(f"{b} baseline, per repetition: {_pct(v['accuracy'])} %{seq}")
    return out


def _heading(res: dict, title: str, commands: str) -> list[str]:
    """The title, what was run on what, the command, the folds of people and the sequences."""
    n = sum(res["counts"].values())
    lines = [
        f"# Recognition: {title}",
        "",
        f"{res['protocol']}; {len(res['classes'])} classes, {n} repetitions "
        f"({', '.join(f'{c}: {v}' for c, v in res['counts'].items())}), subjects "
        f"{', '.join(res['subjects'])}; N = {res['N']}.",
        "",
    ]
    if commands:
        lines += ["Command:", "", "```", commands, "```", ""]
    if "folds of people" in res["protocol"]:
        lines += ["Folds (test people; the others train):", ""]
        lines += [
            f"- {f['test']}: {' '.join(f['test_subjects'])} ({f['n_test']} test, "
            f"{f['n_train']} training repetitions)"
            for f in res["folds"]
        ] + [""]
    seqs = res.get("sequences")
    if seqs:
        per_class = ", ".join(f"{c}: {v}" for c, v in seqs["per_class"].items())
        lines += [f"{seqs['count']} sequences ({per_class}); a sequence is {seqs['rule']}.", ""]
    return lines


def _inputs(res: dict) -> list[str]:
    """The inputs skipped and the notes, where there are some."""
    lines: list[str] = []
    if res.get("skipped"):
        lines += [f"## Inputs skipped ({len(res['skipped'])})", ""]
        lines += [f"{res['usage'][0].upper()}{res['usage'][1:]}.", ""] if res.get("usage") else []
        lines += [f"- `{s['input']}`: {s['reason']}" for s in res["skipped"]] + [""]
    if res.get("notes"):
        lines += [f"## Notes ({len(res['notes'])})", ""]
        lines += [f"- `{n['input']}`: {n['note']}" for n in res["notes"]] + [""]
    return lines


def _accuracy_tables(res: dict, has_seq: bool) -> list[str]:
    """Accuracy against k per repetition (and per sequence) of every primitives variant."""
    ks = res["k"]
    lines: list[str] = []
    lines += [
        "## Accuracy (%) against the number of primitives k",
        "",
        "Pooled over the folds, nearest class (no rejection).",
        "",
        "| variant | " + " | ".join(f"k={k}" for k in ks) + " | seconds |",
        "|---" * (len(ks) + 2) + "|",
    ]
    for name, v in res["variants"].items():
        if v["kind"] == "primitives":
            lines.append(
                f"| {name} | "
                + " | ".join(_pct(a) for a in v["accuracy"])
                + f" | {v['seconds']:.1f} |"
            )
    if has_seq:
        lines += [
            "",
            "Per sequence (the vote of its repetitions):",
            "",
            "| variant | " + " | ".join(f"k={k}" for k in ks) + " |",
            "|---" * (len(ks) + 1) + "|",
        ]
        lines += [
            f"| {name} | " + " | ".join(_pct(a) for a in v["sequence_accuracy"]) + " |"
            for name, v in res["variants"].items()
            if v["kind"] == "primitives"
        ]
    return lines


def _selections(res: dict) -> list[str]:
    """What the ``selected-NN`` variants chose in the folds."""
    tk = res["settings"]["table_k"]
    lines: list[str] = []
    for name, v in res["variants"].items():
        if v.get("neighbours") == "selected" and v.get("selected"):
            picks = [(c["neighbours"], c["shrinkage"]) for c in v["selected"]]
            counts = ", ".join(
                f"{n} nearest and shrinkage {s:g} in {picks.count((n, s))}"
                for n, s in sorted(set(picks))
            )
            lines += [
                "",
                f"{name}: in each fold the count (of {v['select_neighbours']}) "
                f"and the metric's shrinkage (of {v['select_shrinkage']}) chosen by "
                f"cross-validation over its training subjects at k = {tk}: {counts} "
                f"of {len(picks)} folds.",
            ]
    return lines


def _baselines(res: dict, has_seq: bool) -> list[str]:
    """The baselines' accuracy per repetition, per fold (and per sequence)."""
    lines: list[str] = []
    seq_head = " per sequence (%) | per fold, per sequence (%) |" if has_seq else ""
    lines += [
        "",
        f"| baseline | per repetition (%) | per fold (%) |{seq_head} seconds |",
        "|---|---|---|" + ("---|---|" if has_seq else "") + "---|",
    ]
    for name, v in res["variants"].items():
        if v["kind"] == "baseline":
            seq_cells = (
                f" {_pct(v['sequence_accuracy'])} | "
                f"{' / '.join(_pct(a) for a in v['sequence_accuracy_per_fold'])} |"
                if has_seq
                else ""
            )
            lines.append(
                f"| {name} | {_pct(v['accuracy'])} | "
                f"{' / '.join(_pct(a) for a in v['accuracy_per_fold'])} |{seq_cells} "
                f"{v['seconds']:.1f} |"
            )
    return lines


def _at_table_k(res: dict, has_seq: bool) -> list[str]:
    """Every variant at ``table_k``: accuracy, rejection, primitives near the ends."""
    tk = res["settings"]["table_k"]
    lines: list[str] = []
    lines += [
        "",
        f"## At k = {tk}",
        "",
        "| variant | per repetition (%) | per fold (%) |"
        + (" per sequence (%) |" if has_seq else "")
        + " known gestures rejected (%) | correct and accepted (%) | primitives "
        "within 0.1 of an end (%) |",
        "|---|---|---|" + ("---|" if has_seq else "") + "---|---|---|",
    ]
    for name, v in res["variants"].items():
        if v["kind"] == "primitives":
            seq_cell = f" {_pct(v['sequence_accuracy'][tk - 1])} |" if has_seq else ""
            lines.append(
                f"| {name} | {_pct(v['accuracy'][tk - 1])} | "
                f"{' / '.join(_pct(a) for a in v['accuracy_per_fold'][tk - 1])} |"
                f"{seq_cell} {_pct(v['rejected'][tk - 1])} | "
                f"{_pct(v['accuracy_with_reject'][tk - 1])} | "
                f"{_pct(v['near_ends'][tk - 1])} |"
            )
        else:
            seq_cell = f" {_pct(v['sequence_accuracy'])} |" if has_seq else ""
            lines.append(
                f"| {name} | {_pct(v['accuracy'])} | "
                f"{' / '.join(_pct(a) for a in v['accuracy_per_fold'])} |{seq_cell} "
                f"{_pct(v['rejected']) if 'dtw' not in name else '-'} | - | - |"
            )
    return lines


def _checks(res: dict) -> list[str]:
    """The open set (with its threshold sweep) and the streams, where they ran."""
    lines: list[str] = []
    if "open_set" in res:
        o = res["open_set"]
        lines += [
            "",
            f"Open set ({o['variant']}, k = {o['k']}): each class left out of "
            f'training in turn, its held-out repetitions answered "none": '
            f"{o['rejected']} of {o['of']} ({_pct(o['rate'])} %); per class: "
            + ", ".join(f"{c} {a}/{b}" for c, (a, b) in o["per_class"].items())
            + ".",
            "",
            "Threshold sweep (the threshold is `reject_scale` x the 99 % quantile of "
            "held-out own-class distances):",
            "",
            "| reject_scale | known gestures rejected (%) | unknown class rejected (%) |",
            "|---|---|---|",
        ]
        lines += [
            f"| {r['reject_scale']:g} | {_pct(r['known_rejected'])} | "
            f"{_pct(r['unknown_rejected'])} |"
            for r in o["threshold_sweep"]
        ]
    if "stream" in res:
        s = res["stream"]["total"]
        lines += [
            "",
            f"Streaming ({res['stream']['variant']}, k = {res['stream']['k']}, the "
            "held-out subject's whole recordings through `StreamRecogniser`): "
            f"{s['truth']} true gestures, {s['events']} events: {s['correct']} correct, "
            f"{s['wrong']} wrong class, {s['none']} answered none, {s['missed']} missed, "
            f"{s['duplicates']} duplicates, {s['spurious']} spurious "
            f"({s['spurious_none']} of them answered none).",
        ]
    return lines


def _confusions(res: dict) -> list[str]:
    """The confusion matrices of the best variant at ``table_k`` and of the baselines."""
    tk = res["settings"]["table_k"]
    lines: list[str] = []
    lines += ["", "## Confusion", ""]
    name = best_variant(res, tk)
    shown = []
    if name is not None:
        best = res["variants"][name]
        shown.append(
            (
                f"{name} at k = {tk} (the most accurate there per repetition), per repetition",
                best["confusion_table_k"],
            )
        )
        if "sequence_confusion_table_k" in best:
            shown.append((f"{name} at k = {tk}, per sequence", best["sequence_confusion_table_k"]))
    for b in ("trajectory", "dtw"):
        if b in res["variants"]:
            shown.append((f"{b}, per repetition", res["variants"][b]["confusion"]))
            if "sequence_confusion" in res["variants"][b]:
                shown.append((f"{b}, per sequence", res["variants"][b]["sequence_confusion"]))
    for label, m in shown:
        lines += [
            f"{label} (rows: truth, columns: answer):",
            "",
            "| | " + " | ".join(res["classes"]) + " |",
            "|---" * (len(res["classes"]) + 1) + "|",
        ]
        lines += [
            f"| {c} | " + " | ".join(str(v) for v in row) + " |"
            for c, row in zip(res["classes"], m, strict=True)
        ]
        lines.append("")
    return lines


def report_markdown(res: dict, title: str, commands: str = "") -> str:
    """recognition.md: the accuracy table and what the run measured."""
    lines = _heading(res, title, commands) + _inputs(res)
    summary = summary_lines(res)
    if summary:
        lines += ["## Summary", "", "Accuracy pooled over the folds (the tables below):", ""]
        lines += [f"- {line}." for line in summary] + [""]
    has_seq = all("sequence_accuracy" in v for v in res["variants"].values())
    lines += _accuracy_tables(res, has_seq) + _selections(res) + _baselines(res, has_seq)
    lines += _at_table_k(res, has_seq) + _checks(res) + _confusions(res)
    lines += [
        "Accuracy per variant against k: `recognition.png`; every number: `recognition.json`.",
        "",
        "Wall time: " + ", ".join(f"{k} {v:.1f} s" for k, v in res["wall_seconds"].items()) + ".",
        "",
    ]
    return "\n".join(lines)


def _accuracy_style(v: dict, colours: dict) -> dict:
    """A primitives variant's line in recognition.png: colour by method (darker for a
    density other than none), dash and marker shape by the classifier (nearest class:
    long dashes, circles; 1-NN: dots, triangles; other counts: dash-dot, diamonds;
    selected-NN: solid, squares), marker filled for density none, open otherwise. Two
    variants differ in two of these at least."""
    from matplotlib.colors import to_rgb

    nb = v.get("neighbours", 0)
    dash, marker = {0: ((0, (6, 2.5)), "o"), 1: ((0, (1.2, 1.8)), "^"), "selected": ("-", "s")}.get(
        nb, ((0, (6, 2, 1.5, 2)), "D")
    )
    colour = np.asarray(to_rgb(colours.get(v["method"], "k")))
    if v.get("density", "none") != "none":
        colour = 0.6 * colour
    return {
        "color": tuple(colour),
        "ls": dash,
        "marker": marker,
        "ms": 5,
        "lw": 1.5,
        "mfc": None if v.get("density", "none") == "none" else "white",
    }


def accuracy_figure(res: dict, path: Path | None, title: str):
    """recognition.png: accuracy against k, a line per variant (`_accuracy_style`; a curve
    equal to one drawn before says so in its label), baselines horizontal, the legend
    under the axes. Written to `path` (returned); `path` None: the Figure, not saved."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .._poses_figure import LEGEND_HANDLE, METHOD_COLOURS

    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    ks = res["k"]
    drawn: dict[str, list] = {}
    for name, v in res["variants"].items():
        if v["kind"] != "primitives":
            continue
        label = (
            name if v["method"] != "uniform" else name.replace("uniform", "uniform times (control)")
        )
        same = [n for n, acc in drawn.items() if acc == list(v["accuracy"])]
        if same:  # drawn over an equal curve: said, not hidden
            label += f" (the same as {same[0]})"
        drawn[name] = list(v["accuracy"])
        ax.plot(
            ks, 100 * np.asarray(v["accuracy"]), **_accuracy_style(v, METHOD_COLOURS), label=label
        )
    base_style = {
        "trajectory": ("k", (0, (8, 3, 2, 3))),
        "trajectory+tolerance": ("0.45", (0, (2, 2))),
        "dtw": ("C3", (0, (8, 3, 2, 3))),
    }
    for name, v in res["variants"].items():
        if v["kind"] == "baseline":
            colour, style = base_style.get(name, ("k", (0, (2, 2))))
            ax.axhline(
                100 * v["accuracy"],
                color=colour,
                ls=style,
                lw=1.4,
                label=f"{name} ({_pct(v['accuracy'])} %)",
            )
    ax.axhline(100 / len(res["classes"]), color="0.7", lw=0.8, label="chance")
    ax.set_xlabel("primitives per gesture, k")
    ax.set_ylabel("accuracy, %")
    ax.set_xticks(ks)
    ax.set_title(f"{title}: {res['protocol']}")
    # under the axes: a legend inside would hide the low curves
    ax.legend(
        fontsize=7,
        ncol=2,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.13),
        handlelength=LEGEND_HANDLE,
        frameon=False,
    )
    ax.grid(alpha=0.3)
    if path is None:
        return fig
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return write_bytes_atomic(path, buf.getvalue())
