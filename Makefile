# Two commands do all the set-up (see README):
#   make paper   - venv, install, build the FMUs, reproduce the paper, write report/
#   make test    - venv, install, build the FMUs, run the test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: setup fmus paper test lint bench clean browser

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

fmus: setup
	$(BIN)/python -m cosim.fmus build

paper: fmus
	$(BIN)/cosim paper --out report

# chromium + chromium-driver for tests/test_report_browser.py, where we may install them (root and
# apt-get); elsewhere that test skips and says why
browser:
	@command -v chromedriver >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 \
	  && apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver \
	  >/dev/null; } || echo "make: chromium/chromium-driver not installed; the headless-browser test will skip"

test: fmus browser
	$(BIN)/python -m pytest -q

lint: setup
	$(BIN)/ruff check .

bench: fmus
	$(BIN)/python -m benchmarks

clean:
	rm -rf fmus/_build runs report
