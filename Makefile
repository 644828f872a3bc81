# Thin front door: every target does its own set-up (the venv is built once, then reused).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
CLI    := $(BIN)/delta-study
JOBS   ?= 2

.PHONY: setup test run bench sweep report regress baseline clean

setup: $(STAMP)

# Re-install only when the project's metadata changes (editable install: code edits need no reinstall).
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[test,dask]'
	touch $(STAMP)

test: setup
	$(BIN)/python -m pytest -q

# The paper's path through every pipeline: a per-chain table against the loop closure.
run: setup
	$(CLI) table

bench: setup
	$(CLI) bench --out results/bench.json

# The default study grid (cached: a rerun with the same inputs does no work).
sweep: setup
	$(CLI) sweep --preset report --jobs $(JOBS)

# The whole study: sweep, paper-path data, dt convergence, one bench run, figures and report.
report: sweep
	$(CLI) paper
	$(CLI) convergence
	$(CLI) bench --out results/bench.json
	$(CLI) report

regress: setup
	$(CLI) regress --jobs $(JOBS)

# Rewrite the committed baseline deliberately: make baseline REASON="why"
baseline: setup
	@test -n "$(REASON)" || { echo "error: say why: make baseline REASON='...'" >&2; exit 2; }
	$(CLI) baseline --jobs $(JOBS) --reason "$(REASON)"

clean:
	rm -rf results/sweep results/paper results/convergence results/regress results/bench.json report/figures .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
