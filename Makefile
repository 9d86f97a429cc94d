# Quick start:  make run   (sets up .venv, reproduces the paper's study)
#               make test  (sets up .venv, runs make lint, then the test suite)
#               make lint  (ruff on all the code, mypy on the core packages)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= results/paper

.PHONY: run test lint bench venv clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "hyperftc needs Python 3.11 or newer")'
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e ".[test]"
	@touch $(STAMP)

run: $(STAMP)
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 $(BIN)/hyperftc reproduce --out $(OUT)

test: $(STAMP) lint
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q -n 2 --dist loadfile

# ruff: lint and import order (pyproject.toml [tool.ruff]); mypy: the core packages
# (pyproject.toml [tool.mypy], incremental cache in .mypy_cache)
lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/mypy

# BEFORE: the commit the closed loop and simulate() are timed against (the tree before the
# run description, declared layouts and the composed loop: docs/simulation.md)
BEFORE ?= fed09a7

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_simulation.py
	$(BIN)/python benchmarks/bench_batched.py
	$(BIN)/python benchmarks/bench_campaign.py --runs 1000
	rm -rf .bench-before && mkdir .bench-before && git archive $(BEFORE) src | tar -x -C .bench-before
	$(BIN)/python benchmarks/bench_loop_ab.py .bench-before/src --repeat 3 --rounds 5

clean:
	rm -rf $(VENV) results .pytest_cache .mypy_cache .ruff_cache .bench-before
