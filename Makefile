# Thin front door: every target does its own set-up (the venv is built once, then reused).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
CLI    := $(BIN)/delta-study

.PHONY: setup test run bench clean

setup: $(STAMP)

# Re-install only when the project's metadata changes (editable install: code edits need no reinstall).
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $(STAMP)

test: setup
	$(BIN)/python -m pytest -q

run: setup
	$(CLI) table

bench: setup
	$(CLI) bench

clean:
	rm -rf results/sweep results/run report/figures .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
