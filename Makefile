# Two commands do all the set-up (see README):
#   make paper   - venv, install, build the FMUs, reproduce the paper, write report/
#   make test    - venv, install, build the FMUs, run the test suite (all of it: what CI runs)
#   make test-fast - the in-process unit tests of every module (< 1 min; no processes, no browser)
#   make docs    - the documentation site from docs/ into docs/_build/html (warnings are errors)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: setup fmus paper test test-fast lint bench clean browser docs

# The install is uv's (`uv pip install`, into the venv, which keeps its pip): it fetches and unpacks
# the packages in parallel, 11 s against pip's 82 s for the same 84 packages and versions on a fresh
# clone here (no cache either way).  Where uv cannot be had, pip does the same install.  uv's lines
# (Resolved, Prepared, Installed, + package==version) are the feedback of the first install.
# --compile-bytecode: uv, unlike pip, leaves the packages' .pyc to the first import, and where
# PYTHONDONTWRITEBYTECODE is set (as on these CI machines) every process compiled pandas, scipy,
# python-control and matplotlib from source again: importing those four took 4.4 s, 2.2 s compiled.
UV_INSTALL = $(BIN)/uv pip install --compile-bytecode --python $(BIN)/python
$(STAMP): pyproject.toml
	@echo "make: creating the virtual environment $(VENV) and installing jitter-cosim with its test tools"
	@echo "make: (a first install downloads numpy, scipy, fmpy, pyarrow, ...: under a minute; later runs skip this)"
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip && { $(BIN)/pip install -q uv || true; }
	$(UV_INSTALL) -e '.[test]' || $(BIN)/pip install --progress-bar off -e '.[test]'
	$(BIN)/python -c "import cosim" && touch $(STAMP)

setup: $(STAMP)

fmus: setup
	@echo "make: building the FMUs into fmus/_build (content-keyed: only what changed is compiled)"
	@$(BIN)/python -m cosim.fmus build --quiet
	@$(BIN)/python -m compileall -q -j 0 cosim controller fmus >/dev/null  # our own .pyc, as above (incremental)

paper: fmus
	$(BIN)/cosim paper --out report

# chromium + chromium-driver for tests/test_report_browser.py, where we may install them (root and
# apt-get); elsewhere that test skips and says why
browser:
	@command -v chromedriver >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 \
	  && apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver \
	  >/dev/null; } || echo "make: chromium/chromium-driver not installed; the headless-browser test will skip"

# pytest-xdist: TEST_JOBS workers (auto: one per core), each test file on one worker (its module
# fixtures run once); TEST_JOBS=0 runs in this process.  Measured in pyproject.toml's test extra.
TEST_JOBS ?= auto
test: fmus browser
	$(BIN)/python -m pytest -q -n $(TEST_JOBS) --dist loadfile

# every module's unit tests, in this one process (tests/tier_guard.py refuses process starts here;
# 2 workers gave no gain: 24-29 s against 28-30 s, at 1.3-1.6x the CPU)
test-fast: fmus
	COSIM_TEST_TIER=fast $(BIN)/python -m pytest -q -m "not slow and not process and not browser"

DOCS_STAMP := $(VENV)/.docs-installed
$(DOCS_STAMP): $(STAMP)
	$(UV_INSTALL) -q -e '.[test,docs]' || $(BIN)/pip install -q -e '.[test,docs]'
	touch $(DOCS_STAMP)

# -W: every warning fails the build; -n: every cross reference must resolve; -E: read every page
# afresh (the notebook is executed on every build, see docs/conf.py)
docs: fmus $(DOCS_STAMP)
	rm -rf docs/_build docs/jupyter_execute
	$(BIN)/python -m sphinx -W -n -E --keep-going -q -b html docs docs/_build/html
	@echo "docs: docs/_build/html/index.html"

lint: setup
	$(BIN)/ruff check .

bench: fmus
	$(BIN)/python -m benchmarks

clean:
	rm -rf fmus/_build runs report docs/_build docs/jupyter_execute
