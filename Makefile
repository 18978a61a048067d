# Two entry points for a fresh Linux machine with python3: `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip

.PHONY: run lint test test-fast gpu-check screenshot browser-deps clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q torch==2.13.0     # the CPU build on local disk; must come before the project
	$(PIP) install -q -e .
	touch $@

$(VENV)/.installed-test: $(VENV)/.installed
	$(PIP) install -q -e '.[test,openvino,foxglove,ray]'
	touch $@

run: $(VENV)/.installed
	$(PY) app.py $(ARGS)

# Chromium from Debian for the browser tests (never `playwright install`).
browser-deps:
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq chromium chromium-driver; \
	  else sudo apt-get update -qq && sudo apt-get install -y -qq chromium chromium-driver; fi; }

# The lint step: ruff over the tree, the import-linter layer contracts (pyproject.toml), mypy over core/.
MYPY_ARGS ?= core
lint: $(VENV)/.installed-test
	$(PY) -m ruff check .
	$(VENV)/bin/lint-imports
	$(PY) -m mypy $(MYPY_ARGS)

# Lint first, then the whole suite in one pytest process (the 20 slowest tests printed at the end).
# tests/leaks.py fails any test that leaves a thread or a child process behind. The SIGSEGV that once
# made this one process per folder was OpenVINO's signal stack left dangling (README, "Tests").
test: lint browser-deps
	$(PY) -m pytest -q --durations=20 $(PYTEST_ARGS)

test-fast: $(VENV)/.installed-test
	$(PY) -m pytest -q -m "not slow and not browser" $(PYTEST_ARGS)

# The GPU check (tests/gpu/check.py): the gpu-marked tests and `radarviz bench gpu` as one table; exits 0
# saying so where there is no CUDA device. On a GPU machine without this venv: GPU_PYTHON=python3 with the
# wheels of tests/gpu/wheels.sh on PYTHONPATH (docs/evaluation.md, "On a GPU").
GPU_PYTHON ?= $(PY)
gpu-check: $(if $(filter $(PY),$(GPU_PYTHON)),$(VENV)/.installed-test)
	PYTHONPATH="$(CURDIR)$${PYTHONPATH:+:$$PYTHONPATH}" $(GPU_PYTHON) tests/gpu/check.py $(GPU_ARGS)

# The README's picture: the browser test takes it into test-artifacts/ (ignored); only this target
# copies it over the tracked docs/screenshot.png. Tests never write tracked files.
screenshot: $(VENV)/.installed-test browser-deps
	$(PY) -m pytest -q -p no:cacheprovider "tests/browser/test_app_view.py::test_default_view_screenshot" $(PYTEST_ARGS)
	cp test-artifacts/default_view.png docs/screenshot.png
	@echo "docs/screenshot.png refreshed; review it and commit it"

clean:
	rm -rf $(VENV) .pytest_cache sessions/*/cache
