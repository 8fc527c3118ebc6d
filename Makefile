# swarmdeck — the project's commands. `make test` is what CI runs (.ci/run).
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-dev

.PHONY: test lint typecheck pytest bench-env docs clean

# Create the virtualenv and install the project with its dev extras (re-run when pyproject changes).
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

## The whole suite: lint, types, tests. Exits non-zero on any failure.
test: $(STAMP) lint typecheck pytest

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check swarmdeck tests bench

typecheck: $(STAMP)
	$(BIN)/mypy

pytest: $(STAMP)
	$(BIN)/python -m pytest -q

## Benchmarks (not tests): install the peers and print the figures.
bench-env: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[bench]'
	$(BIN)/python bench/env_throughput.py

## Regenerate the reference pages (docs/config.md, docs/metrics.md) from the code.
docs: $(STAMP)
	$(BIN)/python -m swarmdeck.docs docs

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
