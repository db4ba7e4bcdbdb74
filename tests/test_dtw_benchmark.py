"""The DTW benchmark (experiments/benchmarks/dtw.py) on its tiny `--quick` inputs: every
implementation it times agrees with its reference, as its printed table says (ours with
the NumPy loop and with dtaidistance's C on every pair). No timing is checked."""

import contextlib
import io

import pytest
from conftest import load_script


def _benchmark_module():
    return load_script("experiments/benchmarks/dtw.py", "dtw_benchmark")


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """(exit status, {(case, implementation): row of the printed table}, module)."""
    bench = _benchmark_module()
    out = tmp_path_factory.mktemp("dtw_benchmark")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        status = bench.main(["--quick", "--out", str(out)])
    lines = printed.getvalue().splitlines()
    header = [c.strip() for c in bench.HEADER.strip("|").split("|")]
    rows = {}
    for line in lines[lines.index(bench.HEADER) + 2 :]:
        if not line.startswith("| "):
            break
        cells = dict(zip(header, (c.strip() for c in line.strip("|").split("|")), strict=True))
        rows[cells["case"], cells["implementation"]] = cells
    assert (out / "dtw.json").is_file() and (out / "dtw.md").is_file()
    return status, rows, bench


def _cases(bench):
    cases = ["synthetic T=16", "synthetic T=32"]
    return cases + (["MSRC-12"] if bench.SHARED_MSRC12.is_dir() else [])


def test_ours_agrees_with_the_numpy_loop(quick_run):
    status, rows, bench = quick_run
    assert status == 0
    for case in _cases(bench):
        ours = rows[case, "ours"]
        assert ours["against"] == "NumPy loop"
        assert float(ours["max rel. diff"]) <= 1e-9
        assert float(ours["cells"]) > 0 and float(ours["cells/s"]) > 0
        assert float(ours["first call s"]) >= float(ours["compile s"]) >= 0
        assert int(rows[case, "NumPy loop"]["pairs"]) == 2
    if bench.SHARED_MSRC12.is_dir():
        arm = rows["MSRC-12", "ours, ARM periods"]
        assert arm["against"] == "NumPy loop (wrapped)" and float(arm["max rel. diff"]) <= 1e-9


def test_ours_agrees_with_dtaidistance(quick_run):
    pytest.importorskip("dtaidistance", reason="the benchmark's C reference (the bench extra)")
    status, rows, bench = quick_run
    for case in _cases(bench):
        pairs = rows[case, "ours"]["pairs"]
        for impl, against in [
            ("dtaidistance C", "NumPy loop"),
            ("ours / dtaidistance", "dtaidistance C"),
            ("dtaidistance C, sq. Euclidean", "NumPy loop (sq. Euclidean)"),
        ]:
            row = rows[case, impl]
            assert row["against"] == against and float(row["max rel. diff"]) <= 1e-9, row
        assert rows[case, "ours / dtaidistance"]["pairs"] == pairs
        assert float(rows[case, "dtaidistance C"]["vs dtaidistance C"]) == 1.0
