# swarmdeck — the project's commands. `make test` is what CI runs (.ci/run).
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-dev

.PHONY: test serve lint typecheck pytest bench-env bench-train reproduce docs clean frontend chromium

# Create the virtualenv and install the project with its dev extras (re-run when pyproject changes).
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

SERVE_STAMP := $(VENV)/.installed-serve

$(SERVE_STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[server]'
	touch $(SERVE_STAMP)

## The dashboard (frontend/dist, served by the backend): npm ci when the lockfile changes, a
## build when a source does; the stamps keep both from rerunning otherwise.
FRONTEND_DEPS := frontend/node_modules/.installed
FRONTEND_STAMP := frontend/dist/.built
FRONTEND_SOURCES := $(shell find frontend/src -type f 2>/dev/null) frontend/index.html \
	frontend/openapi.json frontend/tsconfig.json frontend/vite.config.ts frontend/package.json

$(FRONTEND_DEPS): frontend/package-lock.json frontend/package.json
	cd frontend && npm ci --no-audit --no-fund --loglevel=error
	touch $(FRONTEND_DEPS)

$(FRONTEND_STAMP): $(FRONTEND_DEPS) $(FRONTEND_SOURCES)
	cd frontend && npm run --silent build
	touch $(FRONTEND_STAMP)

frontend: $(FRONTEND_STAMP)

## Debian's Chromium for the browser tests (Playwright drives it; no downloaded browser), and
## Debian's docker-compose, whose parser validates docker-compose.yml (no engine is needed).
chromium:
	test -x /usr/bin/chromium || (apt-get update && apt-get install -y chromium)
	test -x /usr/bin/docker-compose || (apt-get update && apt-get install -y docker-compose)

## The experiment server on http://127.0.0.1:8000 with SQLite under ./data and a local worker.
serve: $(SERVE_STAMP) $(FRONTEND_STAMP)
	$(BIN)/swarmdeck serve

## The whole suite: lint, types, tests. Exits non-zero on any failure. One torch thread per
## process: the suite runs training subprocesses beside each other on 2 cores, where
## multi-threaded torch slows down many-fold. Two pytest processes, each given whole files
## (a file's module fixtures, such as its Ray cluster or its browser, are set up once): most
## tests wait on servers and subprocesses, so two share the 2 cores well.
test: $(STAMP) chromium frontend lint typecheck pytest

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check swarmdeck backend db workers tests bench

typecheck: $(STAMP)
	$(BIN)/mypy

## schemathesis's tests call nothing under pytest-xdist (the file refuses to run there).
SERIAL_TESTS := tests/backend/test_schemathesis.py

pytest: $(STAMP)
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q -n 2 --dist loadfile --ignore=$(SERIAL_TESTS)
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q $(SERIAL_TESTS)

## Benchmarks (not tests): install the peers and print the figures.
bench-env: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[bench]'
	$(BIN)/python bench/env_throughput.py

## The trainer's throughput beside AgileRL's MADDPG, which lives in its own venv (.venv-peer)
## so that the project's torch is never replaced; the constraints pin torch to 2.13.0.
PEER_VENV := .venv-peer
bench-train: $(STAMP)
	test -x $(PEER_VENV)/bin/python || $(PYTHON) -m venv $(PEER_VENV)
	$(PEER_VENV)/bin/python -m pip install --quiet -c bench/peer-constraints.txt torch agilerl peft
	$(BIN)/python bench/train_throughput.py

## The paper's comparison (Table 1 budget, 5 seeds, every scenario) -> docs/results.md. Days
## on 2 cores; it resumes from checkpoints and skips every run already recorded under
## docs/data/results/, so it can be stopped and started again.
reproduce: $(STAMP)
	OMP_NUM_THREADS=1 $(BIN)/swarmdeck reproduce --resume --jobs $(or $(JOBS),2)
	$(BIN)/swarmdeck summary

## Regenerate the reference pages (docs/config.md, docs/metrics.md) from the code.
docs: $(STAMP)
	$(BIN)/python -m swarmdeck.docs docs

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
