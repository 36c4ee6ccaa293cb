# Set-up and everyday commands. `make demo` and `make test` each create .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install test test-slow demo lint bench docs clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade --quiet pip
	# torch first and pinned: on this project's machines 2.13.0 resolves to a CPU build;
	# on a typical Linux machine the same command pulls the CUDA build (several GB), and
	# PyTorch's CPU wheel index gives the CPU one (README, "Install"). Both work.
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
