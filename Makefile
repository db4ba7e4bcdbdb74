# Quick start: `make demo` and `make test`. Both build .venv from nothing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv test test-slow lint demo bench bench-quick clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,plots]'
	touch $(STAMP)

venv: $(STAMP)

# pyright in basic mode over gesture_prims/ (pyproject [tool.basedpyright]), against the
# venv's packages: without --pythonpath, jax and jaxtyping are unresolved and every shape
# string reads as an undefined name; -p: this config, never a pyrightconfig.json that pyright
# would otherwise pick up from a folder above the clone
lint: $(STAMP)
	$(BIN)/ruff check gesture_prims tests experiments
	$(BIN)/ruff format --check gesture_prims tests experiments
	$(BIN)/basedpyright -p pyproject.toml --pythonpath $(BIN)/python

# two pytest workers (one per core; each file's tests stay on one worker, so module
# fixtures run once and a program compiled for the canonical test size, tests/conftest.py,
# serves every later test of that worker). Most of the time is XLA compilation (the
# local search compiles in 10-20 s per shape, the gradient queue in 10-15 s); the tests
# that still need minutes are marked slow. PYTEST_WORKERS=0 runs in-process. The
# compilation cache is off in the tests (tests/conftest.py).
PYTEST_WORKERS ?= 2

# jaxtyping's run-time checks of every annotated function of the package (shapes and
# dtypes, by beartype; an int is a float, PEP 484's tower, as pyright reads them), which
# also make NumPy-style dtype promotion strict (tests/conftest.py); tests marked
# `unchecked` feed wrong types on purpose or drive the emulator in real time. On in
# `make test` and `make test-slow`; CHECKS= turns them off.
CHECKS ?= --jaxtyping-packages="gesture_prims,beartype.beartype(conf=beartype.BeartypeConf(is_pep484_tower=True))"

test: lint
	$(BIN)/python -m pytest -q -n $(PYTEST_WORKERS) --dist loadfile -m "not slow" $(CHECKS)

# the tests marked `slow` (47): the command-line kill-and-resume runs, the MSRC-12 and
# BVH folders end to end, four devices, the gradient on every density and boundary, the
# D = 8 and 16 limb sets: 12 min here on 2 cores, so not in .ci/run (its 10-min budget)
test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -n $(PYTEST_WORKERS) --dist loadfile -m slow $(CHECKS)

demo: $(STAMP)
	$(BIN)/gesture-prims run configs/paper.toml --out runs/paper
	@echo "Outputs: runs/paper/report.md, runs/paper/results.json, runs/paper/figures/"

# benchmarks against a plain SciPy loop: figures and ratios in runs/benchmarks/
bench: $(STAMP)
	$(BIN)/python experiments/benchmarks/run_benchmarks.py --out runs/benchmarks

bench-quick: $(STAMP)
	$(BIN)/python experiments/benchmarks/run_benchmarks.py --quick --out runs/benchmarks

clean:
	rm -rf $(VENV) build *.egg-info
