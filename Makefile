# Two commands do all the set-up (see README):
#   make paper   - venv, install, build the FMUs, reproduce the paper, write report/
#   make test    - venv, install, build the FMUs, run the test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: setup fmus paper test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

fmus: setup
	$(BIN)/python -m fmus build

paper: fmus
	$(BIN)/cosim paper --out report

test: fmus
	$(BIN)/python -m pytest -q

lint: setup
	$(BIN)/ruff check .

bench: fmus
	$(BIN)/python -m benchmarks

clean:
	rm -rf fmus/_build runs report
