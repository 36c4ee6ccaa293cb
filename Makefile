# Set-up and everyday commands. `make demo` and `make test` each create .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install test test-slow demo lint bench docs clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade --quiet pip
	# torch first and pinned: 2.13.0 is the CPU build on this project's machines;
	# an unpinned torch would pull a CUDA build of several GB.
	$(BIN)/python -m pip install --quiet torch==2.13.0
	# dev: the test and docs tools and the extras the demo and tests use (see pyproject.toml)
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest

test-slow: $(STAMP)
	$(BIN)/python -m pytest -m slow

demo: $(STAMP)
	$(BIN)/highway-crosswalk demo

lint: $(STAMP)
	$(BIN)/ruff format --check highway_crosswalk tests benchmarks examples tools research docs/hooks
	$(BIN)/ruff check highway_crosswalk tests benchmarks examples tools research docs/hooks
	$(BIN)/mypy
	$(BIN)/python -m pytest -q -p no:cacheprovider tests/test_code_budget.py

bench: $(STAMP)
	$(BIN)/python benchmarks/env_speed.py
	$(BIN)/python benchmarks/vector_env_speed.py
	$(BIN)/python benchmarks/evaluation_speed.py
	$(BIN)/python benchmarks/train_speed.py
	$(BIN)/python benchmarks/fleet_arithmetic.py
	$(BIN)/python benchmarks/fleet_breakdown.py
	$(BIN)/python benchmarks/fleet_speed.py --quick

docs: $(STAMP)
	$(BIN)/mkdocs build --strict

clean:
	rm -rf $(VENV) demo-output site .pytest_cache .mypy_cache .ruff_cache
