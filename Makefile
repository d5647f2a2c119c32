# Two entry points: `make run` (the main job) and `make test` (the whole suite).
# Each creates or refreshes the local virtualenv from pyproject.toml first.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# The versions CI last passed with (pip-compile from pyproject.toml; `make lock` refreshes
# it). `pip install cathsense` itself keeps the version ranges of pyproject.toml.
LOCK := requirements.lock

.PHONY: run test lint bench clean venv chromium lock

$(STAMP): pyproject.toml $(LOCK)
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c $(LOCK) -e '.[all,dev]'
	touch $(STAMP)

# Re-resolve every dependency (all extras and dev) to its newest allowed version.
lock:
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q pip-tools
	$(BIN)/pip-compile -q --strip-extras --extra all --extra dev --extra dask \
	  --no-emit-index-url --no-emit-find-links --unsafe-package cathsense --output-file $(LOCK) --upgrade pyproject.toml

venv: $(STAMP)

run: $(STAMP)
	$(BIN)/cathsense demo

# Headless Chromium for the browser-view tests (Debian's package; skipped if not root).
chromium:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && \
	  (apt-get update -qq && apt-get install -y -qq chromium >/dev/null) || \
	  echo "chromium not installed: browser tests will be skipped"; }

test: $(STAMP) chromium
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/mypy
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

clean:
	rm -rf $(VENV) build *.egg-info
