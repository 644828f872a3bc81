# Thin front door: every target does its own set-up (the venv is built once, then reused).
# Bytecode is written for every target (PYTHONDONTWRITEBYTECODE unset): the packages are installed
# --no-compile, and where the environment sets it every interpreter a target starts (each step of the
# report, the sweeps' and the tests' workers, the notebook's kernel) compiled numpy, scipy, pandas and numba
# from source again, ~1-4 s each; written once, they are read from .venv's __pycache__ from then on.
unexport PYTHONDONTWRITEBYTECODE
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
TEST_STAMP := $(VENV)/.installed-test-stamp
CLI    := $(BIN)/delta-study
JOBS   ?= 2
# The tests solve small systems: one BLAS thread each (two made the suite 96 s instead of 53 s on 2 cores).
ONE_THREAD := OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

.PHONY: setup setup-test compile test property run bench sweep store maps report report-check html html-check regress baseline clean

setup: $(STAMP)
setup-test: $(TEST_STAMP)

# Re-install only when the project's metadata changes (editable install: code edits need no reinstall).
# The study needs its core and the HTML renderer; the tests add pytest, hypothesis, dask and the notebook
# kernel (~15 s more of a fresh install). --no-compile: the packages' bytecode is compiled on first import
# instead, for the modules used only (a fresh install took 78 s with it, 54 s without).
PIP = $(BIN)/python -m pip install --quiet --no-compile --disable-pip-version-check
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(PIP) -e '.[docs]'
	touch $(STAMP)

$(TEST_STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(PIP) -e '.[test,dask,docs]'
	touch $(STAMP) $(TEST_STAMP)

# The numba kernels compiled once, their groups side by side (study.experiments.warm: a fresh clone's
# workers each compiled them anew, ~45 s apiece), before every target that runs them; numba caches them
# beside their modules, keyed by their source, and the stamp follows the same files.
KERNELS  := study/pipelines/simplified/compiled.py study/pipelines/simplified/forward.py study/delta/forward.py
COMPILED := $(VENV)/.compiled-stamp
compile: $(COMPILED)
$(COMPILED): $(STAMP) $(KERNELS)
	$(CLI) compile --jobs $(JOBS)
	touch $@

# The suite in two pytest-xdist workers (one per core; --dist loadgroup keeps the tests that share an expensive
# fixture in one worker: tests/conftest.py).
TEST_JOBS ?= 2
test: setup-test compile
	$(ONE_THREAD) $(BIN)/python -m pytest -q -n $(TEST_JOBS) --dist loadgroup

# The long property run (hypothesis profile 'long'): random geometries and paths, every exact pipeline.
property: setup-test compile
	$(ONE_THREAD) $(BIN)/python -m pytest -q tests/pipelines/test_properties.py --hypothesis-profile=long

# The paper's path through every pipeline: a per-chain table against the loop closure.
run: setup
	$(CLI) table

bench: setup compile
	$(CLI) bench --out results/bench.json

# The default study grid (cached: a rerun with the same inputs does no work). Cases the committed case
# store (results/store, keyed by inputs and code) holds are taken from it, STORE_CHECK of them (at least
# one per pipeline and variant) recomputed and compared first; the store is rewritten with the grid's cases
# (commit it with the report). The report's other computing steps (maps, paper, convergence, design,
# forward) take their files from results/store/steps when the code and inputs they were computed by are
# this checkout's (study.experiments.step_store), else compute them and store them there. `make store`
# recomputes every case and step and rewrites the store deliberately (REFRESH=1 does it for one target).
STORE       := results/store
STORE_CHECK ?= 0.05
# The stored steps (study.experiments.step_store.STEPS; a test checks that the two lists agree). RECOMPUTE
# names steps to compute anew although the store holds them (their stored copy is rewritten); REFRESH=1
# recomputes all of them.
STORED_STEPS := maps paper convergence design forward
RECOMPUTE   ?=
step_store   = --store $(STORE) $(if $(or $(REFRESH),$(filter $(1),$(RECOMPUTE))),--refresh-store)
sweep: setup compile
	$(CLI) sweep --preset report --jobs $(JOBS) --store $(STORE) $(if $(REFRESH),--refresh-store,--store-check $(STORE_CHECK))

store: setup compile
	$(MAKE) report REFRESH=1

# The workspace maps of the D3S-800 and the RL5-1450 (results/maps/).
maps: setup compile
	$(CLI) maps --robot d3s800 --robot rl5_1450 --jobs $(JOBS) $(call step_store,maps)

# The whole study: sweep, paper-path data, maps, dt convergence, one bench run, figures, report, HTML page.
# Steps that are one process each and write folders of their own run two at a time (two cores; Ctrl-C or
# a failure stops both: a background job ignores SIGINT, so the trap sends it SIGTERM); the bench runs
# alone (its timings), and reads no cold-compile time here (that subprocess is ~50 s).
BESIDE = b=$$!; trap 'kill $$b 2>/dev/null; exit 130' INT TERM;
BOTH_DONE = f=$$?; test $$f -eq 0 || kill $$b 2>/dev/null; wait $$b && test $$f -eq 0
# Each step records its wall and CPU seconds in results/timing (the report's provenance shows them); a
# target-specific export reaches the prerequisites (sweep, maps) too.
report: export DELTA_STUDY_TIMING = $(CURDIR)/results/timing
# design and report take --jobs: their independent items (closed loops, figures) go to worker processes,
# the tables and figures do not depend on it; beside a one-process step the two share the cores. The paper
# step stays in one process: run in a worker, its rank-deficient choices' results moved by rounding (the
# 3-1-3 angles' condition estimates, the azimuth FLARM's non-finite samples).
report: sweep maps
	$(CLI) paper $(call step_store,paper) & $(BESIDE) $(CLI) convergence $(call step_store,convergence); $(BOTH_DONE)
	$(CLI) bench --no-cold-compile $(BENCH_FLAGS) --out results/bench.json
	$(CLI) design --jobs $(JOBS) $(call step_store,design) & $(BESIDE) $(CLI) forward $(call step_store,forward); $(BOTH_DONE)
	$(CLI) report --jobs $(JOBS)
	$(CLI) html

html: setup
	$(CLI) html

# CI: the committed report is what the code produces (every number, within the tolerance of its kind;
# timings and provenance excluded): regenerate it and compare with the committed copy. No timing is
# compared, so its bench times each thing once (every part runs, ~15 s instead of ~40 s); the report it
# regenerates is for the comparison, not for committing (make report writes that one). The stores are
# taken by key; besides the sweep's share of recomputed cases, one stored step is recomputed on this
# machine, SPOT_STEP: the commit's turn of STORED_STEPS (its hash modulo their number), so that successive
# commits re-derive every step's numbers on CI's CPU (16-50 s each here).
SPOT_STEP ?= $(word $(shell h=$$(git rev-parse --short=7 HEAD 2>/dev/null) && echo $$(( 0x$$h % $(words $(STORED_STEPS)) + 1 )) || echo 1),$(STORED_STEPS))
report-check: setup
	@echo "report-check: the $(SPOT_STEP) step recomputed on this machine, the other stored steps taken by key"
	@committed=$$(mktemp) && cp report/report.md $$committed && \
		$(MAKE) report BENCH_FLAGS="--repeats 1 --rounds 1" RECOMPUTE="$(RECOMPUTE) $(SPOT_STEP)" && \
		$(CLI) stale --committed $$committed

# The report rendered in a real browser (headless Chromium, installed here if missing).
html-check: setup-test
	command -v chromium >/dev/null || (apt-get update && apt-get install -y chromium)
	$(BIN)/python -m pytest -q tests/report/test_html.py

regress: setup compile
	$(CLI) regress --jobs $(JOBS)

# Rewrite the committed baseline deliberately: make baseline REASON="why"
baseline: setup compile
	@test -n "$(REASON)" || { echo "error: say why: make baseline REASON='...'" >&2; exit 2; }
	$(CLI) baseline --jobs $(JOBS) --reason "$(REASON)"

clean:
	rm -rf $(COMPILED) results/sweep results/paper results/maps results/convergence results/design results/forward results/regress results/timing \
		results/regress-* results/bench.json report/figures/*.svg report/index.html .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
