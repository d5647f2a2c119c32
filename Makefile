# Two entry points: `make run` (the main job) and `make test` (the whole suite).
# Each creates or refreshes the local virtualenv from pyproject.toml first.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint bench clean venv chromium firmware-tools

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[all,dev]'
	touch $(STAMP)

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
