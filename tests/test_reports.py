"""Reports that tell the truth (issue 17): the report's seconds split into compile and run,
an error curve that rises with k named and shown beside its running minimum (the best set
with at most k primitives), and summary lines equal to the table entries they summarise
(run's report.md, which reprocess writes too, and recognition.md / `recognise`)."""

import dataclasses
import json
import re

import numpy as np
import pytest
from _cli_runs import small_msrc12_recognise
from conftest import MSRC12, needs_msrc12

from gesture_prims._config import Config
from gesture_prims._pipeline import (
    Analysis,
    CompileClock,
    Repetitions,
    Variant,
    analyse,
    results_dict,
    running_best,
)
from gesture_prims._run import report_text, rises_with_k
from gesture_prims._stages import stage_params
from gesture_prims.recognition._report import report_markdown, summary_lines

# --- the running minimum --------------------------------------------------------------


def _running_best_loop(curve):
    """The best value with at most k primitives and the first k' holding it, plain loops."""
    best, k_from = np.full(len(curve), np.nan), np.full(len(curve), -1)
    for k in range(len(curve)):
        for kk in range(k + 1):
            if np.isnan(curve[kk]):
                continue
            if np.isnan(best[k]) or curve[kk] < best[k]:
                best[k], k_from[k] = curve[kk], kk
    return best, k_from


def test_running_best_equals_a_loop():
    rng = np.random.default_rng(3)
    curves = rng.uniform(0, 10, (6, 9))
    curves[1, :3] = np.nan  # nothing computed yet
    curves[2, 5:] = np.nan  # stopped early (threshold)
    curves[3, 4] = curves[3, 2]  # a tie: the first k' is named
    best, k_from = running_best(curves)
    for c, b, f in zip(curves, best, k_from, strict=True):
        want_b, want_f = _running_best_loop(c)
        np.testing.assert_array_equal(b, want_b)
        np.testing.assert_array_equal(f, want_f)
    assert best.shape == k_from.shape == curves.shape


def test_rises_with_k_are_the_k_where_the_next_is_larger():
    c = np.array([50.0, 20.0, 25.0, 10.0, 10.0, 12.0, np.nan, 3.0])
    want = [k for k in range(1, len(c) - 1) if c[k + 1] > c[k]]
    assert rises_with_k(c) == want == [1, 4]


# --- a synthetic analysis whose curves rise -------------------------------------------

NAMES = ["a", "b", "c"]
K = 4
CURVES = {
    "greedy/det": [40.0, 20.0, 5.0, 9.0, 4.5],  # rises from k = 2 to 3
    "local/det": [40.0, 18.0, 10.0, 12.0, 13.0],
}  # from 2 to 3 and from 3 to 4


def _analysis() -> Analysis:
    g, n = len(NAMES), 21
    t = np.linspace(0, 1, n)
    mean = np.stack(
        [np.stack([np.sin((i + 1) * t), t, t**2, np.cos(t)], -1) * 30 for i in range(g)]
    )
    times = np.full((g, K, K), np.nan)
    for k in range(1, K + 1):
        times[:, k - 1, :k] = np.linspace(0.2, 0.8, k)
    variants = {}
    for name, row in CURVES.items():
        rms = np.asarray(row)[None] * np.array([[0.5], [1.0], [1.5]])  # mean = row
        variants[name] = Variant(
            name.split("/")[0],
            "det",
            error_curve=rms**2,
            rms=rms,
            times_per_k=times,
            n_used=np.full(g, K),
            kept_start=np.ones((g, K), bool),
            seconds=0.75,
            compile_seconds=0.5,
            run_seconds=0.25,
            compilations=2,
        )
    return Analysis(
        list(NAMES),
        [6] * g,
        mean,
        np.ones_like(mean),
        {"det": np.ones_like(mean)},
        variants,
        {"statistics": 0.0},
    )


def _cfg(**primitives) -> Config:
    cfg = Config()
    return dataclasses.replace(cfg, primitives=dataclasses.replace(cfg.primitives, **primitives))


def _table(text: str, heading: str) -> tuple[list[str], dict[str, list[str]]]:
    """The header and rows (first cell -> the others) of the first table after `heading`."""
    part = text[text.index(heading) :].splitlines()
    start = next(i for i, line in enumerate(part) if line.startswith("|"))
    rows = []
    for line in part[start:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows[0], {r[0]: r[1:] for r in rows[2:]}


def test_rising_curves_are_named_and_shown_with_their_running_minimum():
    a = _analysis()
    text = report_text(
        a, stage_params(_cfg(k_max=K, densities=("det",))).output, [], {"total": 1.0}
    )
    head, rows = _table(text, "## RMS reconstruction error")
    ks = [int(h.removeprefix("k=")) for h in head[1:] if h.startswith("k=")]
    assert ks == [1, 2, 3, 4]  # k = 3 (where the curves rise) shown with the defaults
    for name, row in CURVES.items():
        curve = np.asarray(row)
        assert rows[name][: len(ks)] == [f"{curve[k]:.3g}" for k in ks]  # the curve as is
        best, k_from = _running_best_loop(curve)
        assert rows[f"{name}, best with at most k"][: len(ks)] == [
            f"{best[k]:.3g} (k'={k_from[k]})" for k in ks
        ]
    rises = {name: [k for k in range(1, K) if row[k + 1] > row[k]] for name, row in CURVES.items()}
    assert rises == {"greedy/det": [2], "local/det": [2, 3]}
    for name, ks_up in rises.items():
        c = np.asarray(CURVES[name])
        best, k_from = _running_best_loop(c)
        parts = [
            f"from k = {k} to {k + 1} ({c[k]:.3g} -> {c[k + 1]:.3g}; the best with at "
            f"most {k + 1} is {best[k + 1]:.3g}, from k' = {k_from[k + 1]})"
            for k in ks_up
        ]
        assert f"- {name}: the mean RMS error rises with k {', '.join(parts)}." in text
    assert "not nested optima" in text and text.count("not nested optima") == 1
    # the E table's medians (E = rms^2 here): the same sentence for the method
    _, e_rows = _table(text, "## Placement methods compared (E, density det)")
    e = np.median(a.variants["greedy/det"].error_curve, axis=0)
    assert e_rows["3"][0] == f"{e[3]:.4g}"
    assert (
        f"- greedy: the median E rises with k from k = 2 to 3 ({e[2]:.4g} -> "
        f"{e[3]:.4g}; the best with at most 3 is {e[2]:.4g}, from k' = 2)."
    ) in text
    # a curve that falls everywhere: no sentence, no extra row
    for name, v in a.variants.items():
        rms = np.sort(v.rms, axis=1)[:, ::-1].copy()
        a.variants[name] = dataclasses.replace(v, rms=rms, error_curve=rms**2)
    text = report_text(
        a, stage_params(_cfg(k_max=K, densities=("det",))).output, [], {"total": 1.0}
    )
    assert "rises with k" not in text and "best with at most k" not in text


def test_the_summary_line_of_the_run_report_matches_its_data():
    a = _analysis()
    text = report_text(
        a, stage_params(_cfg(k_max=K, densities=("det",))).output, [], {"data": 0.5, "total": 1.0}
    )
    assert f"{len(NAMES)} gestures, {sum(a.counts)} repetitions, N = 21" in text
    assert "Wall time: data 0.5 s, total 1.0 s." in text


def test_results_json_carries_the_running_minimum_per_gesture():
    a = _analysis()
    reps = Repetitions(list(NAMES), [np.zeros((6, 21, 4))] * 3, [["s1"] * 6] * 3, [[""] * 6] * 3)
    res = results_dict(a, reps, stage_params(_cfg(k_max=K)).output, {"total": 1.0})
    for g, entry in enumerate(res["gestures"]):
        for name, v in a.variants.items():
            got = entry["variants"][name]
            for field, curve in (
                ("rms_degrees", v.rms[g]),
                ("error_curve", v.error_curve[g]),
            ):
                best, k_from = _running_best_loop(curve)
                np.testing.assert_allclose(got[f"{field}_best_at_most_k"], best)
                assert got[f"{field}_best_from_k"] == k_from.tolist()
                np.testing.assert_allclose(got[field], curve)  # the curve kept as defined
    for name in a.variants:
        v = res["variants"][name]
        assert (v["compile_seconds"], v["run_seconds"], v["seconds"]) == (0.5, 0.25, 0.75)


# --- compile and run seconds ----------------------------------------------------------


def test_compile_clock_counts_overlapping_spans_once():
    clock = CompileClock()
    clock.spans = [(0.0, 2.0), (1.0, 3.0), (1.5, 1.7), (5.0, 6.0)]
    assert clock.seconds == pytest.approx(4.0)
    assert CompileClock().seconds == 0.0
    # a JAX without time spans: the durations of lowering and compilation add up
    from gesture_prims._pipeline import COMPILE_EVENTS

    clock = CompileClock()
    clock._open = True
    for event, seconds in zip(COMPILE_EVENTS, (9.0, 0.25, 0.5), strict=True):
        clock._listen_duration(event, seconds)
    assert clock.seconds == pytest.approx(0.75) and clock.count == 1


def test_compile_clock_sees_a_new_compilation_and_nothing_after_it():
    import jax
    import jax.numpy as jnp

    f = jax.jit(lambda x: jnp.cumsum(x * 3.0) - 1.0)
    x = jnp.arange(7.0)
    with CompileClock() as first:
        f(x).block_until_ready()
    assert first.count >= 1 and first.spans and first.seconds > 0
    with CompileClock() as second:  # compiled: nothing to compile again
        f(x).block_until_ready()
    assert second.count == 0 and second.seconds == 0.0
    f(x + 1)  # outside a clock: not recorded anywhere
    assert second.spans == []


def test_analyse_splits_each_variant_into_compile_and_run():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 16)
    base = np.stack([60 * np.sin(np.pi * t), 30 * t, 10 * np.cos(np.pi * t), 45 * t**2], -1)
    x = [base + rng.normal(0, 2, (7, 16, 4)), 0.5 * base + rng.normal(0, 2, (7, 16, 4))]
    reps = Repetitions(["p", "q"], x, [["s"] * 7] * 2, [[""] * 7] * 2)
    cfg = _cfg(k_max=3, methods=("greedy",), densities=("none",), exhaustive_k=0)
    params = stage_params(cfg)
    a = analyse(reps, params.stats, params.placement)
    for v in a.variants.values():
        assert v.compile_seconds >= 0 and v.run_seconds >= 0
        assert v.compile_seconds + v.run_seconds == pytest.approx(v.seconds)
    text = report_text(a, params.output, [], {"total": 1.0})
    head, rows = _table(text, "## RMS reconstruction error")
    assert head[-3:] == ["compile s", "run s", "seconds"]
    for name, v in a.variants.items():
        assert rows[name][-3:] == [
            f"{v.compile_seconds:.2f}",
            f"{v.run_seconds:.2f}",
            f"{v.seconds:.2f}",
        ]
        compile_s, run_s, total = (float(c) for c in rows[name][-3:])
        assert abs(compile_s + run_s - total) <= 0.011  # sums, up to the rounding
    res = results_dict(a, reps, params.output, {"total": 1.0})
    for v in res["variants"].values():
        assert v["compile_seconds"] + v["run_seconds"] == pytest.approx(v["seconds"])
        assert isinstance(v["compilations"], int)


# --- recognition: the summary equals the tables ---------------------------------------


def _variant(acc, seq, method="greedy", density="none", neighbours=0):
    k = len(acc)
    return {
        "kind": "primitives",
        "method": method,
        "density": density,
        "neighbours": neighbours,
        "accuracy": acc,
        "accuracy_per_fold": [[a, a] for a in acc],
        "rejected": [0.05] * k,
        "accuracy_with_reject": [a - 0.01 for a in acc],
        "near_ends": [0.1] * k,
        "confusion_table_k": [[5, 1], [2, 4]],
        "sequence_accuracy": seq,
        "sequence_confusion_table_k": [[2, 0], [1, 1]],
        "seconds": 1.0,
    }


def _baseline(acc, seq):
    return {
        "kind": "baseline",
        "accuracy": acc,
        "accuracy_per_fold": [acc, acc],
        "rejected": 0.0,
        "confusion": [[5, 1], [2, 4]],
        "sequence_accuracy": seq,
        "sequence_accuracy_per_fold": [seq, seq],
        "sequence_confusion": [[2, 0], [1, 1]],
        "seconds": 2.0,
    }


def _recognition_result() -> dict:
    """The issue's case: at table_k = 2 greedy/none is best per repetition (80.2 %), another
    variant is best per sequence, and the best over every k is elsewhere (83.5 %, k = 3)."""
    return {
        "protocol": "leave one subject out",
        "classes": ["A", "B"],
        "counts": {"A": 6, "B": 6},
        "subjects": ["p1", "p2"],
        "N": 20,
        "k": [1, 2, 3],
        "settings": {"table_k": 2},
        "sequences": {"count": 4, "per_class": {"A": 2, "B": 2}, "rule": "a file's"},
        "variants": {
            "greedy/none": _variant([0.70, 0.802, 0.75], [0.75, 0.75, 1.0]),
            "greedy/det": _variant([0.65, 0.79, 0.835], [0.5, 1.0, 1.0], density="det"),
            "uniform": _variant([0.6, 0.70, 0.72], [0.5, 0.5, 0.75], method="uniform"),
            "uniform selected-NN": _variant(
                [0.8, 0.85, 0.80], [1.0, 1.0, 1.0], method="uniform", neighbours="selected"
            ),
            "trajectory": _baseline(0.781, 0.75),
            "dtw": _baseline(0.812, 1.0),
        },
        "wall_seconds": {"total": 3.0},
    }


LINE = re.compile(
    r"most accurate (?P<what>at k = (?P<k>\d+)(?: \(table_k\))?|placement \(not "
    r"the uniform control\) at k = (?P<k2>\d+)|over every k), per "
    r"(?P<measure>repetition|sequence): (?P<name>.+?)(?: at k = (?P<k3>\d+))? "
    r"(?P<value>[\d.]+) %(?: \((?P<seq>[\d.]+) % per sequence\))?$"
)
BASE = re.compile(
    r"(?P<name>\S+) baseline, per repetition: (?P<value>[\d.]+) %"
    r"(?: \((?P<seq>[\d.]+) % per sequence\))?$"
)


def _check_summary_against_tables(res: dict, text: str, lines: list[str]) -> None:
    """Every summary line names a number that is the table's, of the variant, k and
    measure it says, and that number is the most accurate one it claims."""
    head, reps = _table(text, "## Accuracy (%) against the number of primitives k")
    _, seqs = _table(text, "Per sequence (the vote of its repetitions):")
    _, base = _table(text, "| baseline |")
    ks = [int(h.removeprefix("k=")) for h in head[1:] if h.startswith("k=")]
    prim = {n: v for n, v in res["variants"].items() if v["kind"] == "primitives"}
    tk = res["settings"]["table_k"]
    summary = text[text.index("## Summary") : text.index("## Accuracy")]
    assert [ln for ln in summary.splitlines() if ln.startswith("- ")] == [
        f"- {line}." for line in lines
    ]  # recognition.md lists exactly what recognise prints
    assert lines
    for line in lines:
        if m := BASE.match(line):
            assert base[m["name"]][0] == m["value"]
            assert m["seq"] is None or base[m["name"]][2] == m["seq"]
            continue
        m = LINE.match(line)
        assert m, line
        k = int(m["k"] or m["k2"] or m["k3"])
        table = reps if m["measure"] == "repetition" else seqs
        cell = table[m["name"]][ks.index(k)]
        assert cell == m["value"], (line, cell)
        if m["seq"]:
            assert seqs[m["name"]][ks.index(k)] == m["seq"], line
        if m["what"].startswith("over every k"):
            candidates = [float(c) for n in prim for c in reps[n][: len(ks)]]
        else:
            assert k == tk
            names = [
                n for n in prim if "placement" not in m["what"] or prim[n]["method"] != "uniform"
            ]
            candidates = [float(table[n][ks.index(k)]) for n in names]
        assert float(m["value"]) == max(candidates), line


def test_recognition_summary_lines_equal_the_table_entries():
    res = _recognition_result()
    lines = summary_lines(res)
    text = report_markdown(res, "test")
    _check_summary_against_tables(res, text, lines)
    assert lines == [  # the control is the most accurate: the best placement said too
        "most accurate at k = 2 (table_k), per repetition: uniform selected-NN 85.0 % "
        "(100.0 % per sequence)",
        "most accurate placement (not the uniform control) at k = 2, per repetition: "
        "greedy/none 80.2 % (75.0 % per sequence)",
        "trajectory baseline, per repetition: 78.1 % (75.0 % per sequence)",
        "dtw baseline, per repetition: 81.2 % (100.0 % per sequence)",
    ]
    # without the control: the placement line is the first and the k = 3 maximum is named
    del res["variants"]["uniform selected-NN"], res["variants"]["uniform"]
    lines = summary_lines(res)
    _check_summary_against_tables(res, report_markdown(res, "test"), lines)
    assert lines[:3] == [
        "most accurate at k = 2 (table_k), per repetition: greedy/none 80.2 % "
        "(75.0 % per sequence)",
        "most accurate at k = 2, per sequence: greedy/det 100.0 %",
        "most accurate over every k, per repetition: greedy/det at k = 3 83.5 %",
    ]


@pytest.mark.slow
@needs_msrc12
def test_recognise_prints_the_summary_of_recognition_md(tmp_path_factory):
    """A small real `recognise` run (tests/_cli_runs.py, shared with
    tests/test_recognition_protocols.py): its printed line is recognition.md's summary,
    every number the table's. About 1.5 minutes, or nothing after the other file."""
    run = small_msrc12_recognise(tmp_path_factory, MSRC12)
    assert run.rc == 0, run.stderr
    out = run.out
    res = json.loads((out / "recognition.json").read_text())
    text = (out / "recognition.md").read_text()
    lines = summary_lines(res)
    _check_summary_against_tables(res, text, lines)
    printed = run.stdout.strip().splitlines()[-1]
    assert "; ".join(lines) in printed


def test_accuracy_figure_lines_can_be_told_apart():
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    from gesture_prims.recognition._report import accuracy_figure

    res = _recognition_result()
    res["variants"]["greedy/none 1-NN"] = _variant([0.7, 0.8, 0.9], [1.0] * 3, neighbours=1)
    res["variants"]["greedy/det 1-NN"] = _variant(
        [0.7, 0.8, 0.9], [1.0] * 3, density="det", neighbours=1
    )
    fig = accuracy_figure(res, None, "test")
    try:
        ax = fig.axes[0]
        curves = [
            ln
            for ln in ax.get_lines()
            if len(ln.get_xdata()) == len(res["k"])
            and ln.get_label() != "chance"
            and "%" not in ln.get_label()
        ]
        assert len(curves) == 6
        keys = [
            (
                ln.get_color(),
                ln.get_marker(),
                str(ln._unscaled_dash_pattern),
                str(ln.get_markerfacecolor()),
            )
            for ln in curves
        ]
        for i in range(len(keys)):
            for j in range(i + 1, len(keys)):
                assert sum(a != b for a, b in zip(keys[i], keys[j], strict=True)) >= 2, (
                    curves[i].get_label(),
                    curves[j].get_label(),
                )
        labels = [ln.get_label() for ln in curves]
        assert "greedy/det 1-NN (the same as greedy/none 1-NN)" in labels
        assert ax.get_legend().handlelength >= 4
    finally:
        plt.close(fig)
