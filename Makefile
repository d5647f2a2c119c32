# Two entry points: `make run` (the main job) and `make test` (the whole suite).
# Each creates or refreshes the local virtualenv from pyproject.toml first.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# The versions CI last passed with (pip-compile from pyproject.toml; `make lock` refreshes
# it). `pip install cathsense` itself keeps the version ranges of pyproject.toml.
LOCK := requirements.lock

.PHONY: run test lint bench clean venv chromium firmware-tools lock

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

# Cortex-M cross compiler and QEMU for tests/glove/test_firmware_qemu.py (same pattern).
firmware-tools:
	@{ command -v arm-none-eabi-gcc && command -v qemu-system-arm; } >/dev/null 2>&1 || \
	  { [ "$$(id -u)" = 0 ] && (apt-get update -qq && \
	  apt-get install -y -qq gcc-arm-none-eabi qemu-system-arm >/dev/null) || \
	  echo "gcc-arm-none-eabi/qemu-system-arm not installed: QEMU firmware test skipped"; }

test: $(STAMP) chromium firmware-tools
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/mypy
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

clean:
	rm -rf $(VENV) build *.egg-info
