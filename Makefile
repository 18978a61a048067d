# Two entry points for a fresh Linux machine with python3: `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip

.PHONY: run test test-fast screenshot browser-deps clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q torch==2.13.0     # the CPU build on local disk; must come before the project
	$(PIP) install -q -e .
	touch $@

$(VENV)/.installed-test: $(VENV)/.installed
	$(PIP) install -q -e '.[test,openvino]'
	touch $@

run: $(VENV)/.installed
	$(PY) app.py $(ARGS)

# Chromium from Debian for the browser tests (never `playwright install`).
browser-deps:
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq chromium chromium-driver; \
	  else sudo apt-get update -qq && sudo apt-get install -y -qq chromium chromium-driver; fi; }

# One pytest process per test folder, and one for the top-level modules. A single process for the
# whole suite died with SIGSEGV in poll() while waiting on a subprocess after about 850 tests, wherever
# that point fell (with and without the app's mallopt); not root-caused yet, see the README's known limits.
test: $(VENV)/.installed-test browser-deps
	@set -e; for part in $(sort $(dir $(wildcard tests/*/test_*.py tests/*/*/test_*.py))); do \
	  echo "== $$part"; $(PY) -m pytest -q $$part $(PYTEST_ARGS); done; \
	echo "== tests/test_*.py"; $(PY) -m pytest -q $(wildcard tests/test_*.py) $(PYTEST_ARGS)

test-fast: $(VENV)/.installed-test
	$(PY) -m pytest -q -m "not slow and not browser" $(PYTEST_ARGS)

# The README's picture: the browser test takes it into test-artifacts/ (ignored); only this target
# copies it over the tracked docs/screenshot.png. Tests never write tracked files.
screenshot: $(VENV)/.installed-test browser-deps
	$(PY) -m pytest -q -p no:cacheprovider "tests/browser/test_app_view.py::test_default_view_screenshot" $(PYTEST_ARGS)
	cp test-artifacts/default_view.png docs/screenshot.png
	@echo "docs/screenshot.png refreshed; review it and commit it"

clean:
	rm -rf $(VENV) .pytest_cache sessions/*/cache
