# orl: `make reproduce` and `make test` work on a fresh machine (they install first).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
EMLOOP := $(VENV)/.em-built
JOBS ?= 2
RESULTS ?= results/paper

.PHONY: install test test-slow test-all lint format reproduce beyond calibrate calibrate-heldout online ties bench bench-online clean

install: $(STAMP) $(EMLOOP)

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip >/dev/null
	$(BIN)/pip install -e '.[dev]'
	touch $(STAMP)

# The compiled EM loop is a C extension (orl_cli/estimators/_emloop.c), built by the pip
# install above (about 5 s of CPU); rebuilt here when its sources change after that install.
# The check prints whether it is built: without a C compiler em_fit runs its NumPy loop.
EMLOOP_SRC := orl_cli/estimators/_emloop.c orl_cli/estimators/_emloop_core.h
$(EMLOOP): $(STAMP) $(EMLOOP_SRC)
	@(for f in $(EMLOOP_SRC); do test $(STAMP) -nt $$f || exit 1; done) \
		|| $(BIN)/pip install --no-deps --no-build-isolation -q -e .
	$(BIN)/python -m orl_cli.estimators.em_compiled
	touch $(EMLOOP)

# test: the default suite (slow cases left out, pyproject.toml's addopts) on TEST_JOBS
# processes (pytest-xdist, a test file to a process, so each file's tests keep their order;
# TEST_JOBS=0 runs it in this process); test-slow: only the cases marked slow (about 15 min,
# so not in `make test` nor CI); test-all: both
TEST_JOBS ?= 2
test: install
	$(BIN)/python -m pytest -n $(TEST_JOBS) --dist loadfile

test-slow: install
	$(BIN)/python -m pytest -m slow

test-all: install
	$(BIN)/python -m pytest -m 'slow or not slow'

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports --no-cache

format: install
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# The paper end to end: the world, all four experiment specs (50 runs each, resumable),
# then the tables (Markdown + LaTeX, beside the published numbers, also printed) and, on the
# other core at the same time, the figures.
reproduce: install
	$(BIN)/orl world show
	$(BIN)/orl run paper-2d paper-10d fig3a fig3b --results $(RESULTS) --jobs $(JOBS)
	@log=$$(mktemp); echo "$(BIN)/orl figures $(RESULTS) --out $(RESULTS) &"; \
	$(BIN)/orl figures $(RESULTS) --out $(RESULTS) >$$log 2>&1 & figures=$$!; \
	echo "$(BIN)/orl report $(RESULTS) --out $(RESULTS)/report.md --out $(RESULTS)/report.tex --show"; \
	$(BIN)/orl report $(RESULTS) --out $(RESULTS)/report.md --out $(RESULTS)/report.tex --show; \
	report=$$?; wait $$figures; drawn=$$?; cat $$log; rm -f $$log; \
	test $$report -eq 0 && test $$drawn -eq 0

# Beyond the paper: the three-terrain world and Gymnasium's FrozenLake 8x8 (20 runs each), and
# Gymnasium's Taxi-v4 as a tabular MDP (10 runs).
BEYOND ?= results/beyond
beyond: install
	$(BIN)/orl run terrains-3 frozenlake-8x8 taxi minigrid --results $(BEYOND) --jobs $(JOBS)
	$(BIN)/orl report $(BEYOND) --no-paper --all-methods --out $(BEYOND)/report.md

# The observation-noise calibration (issue 14): Table 1 across five stds, 50 runs each.
CALIBRATE ?= results/calibrate
calibrate: install
	$(BIN)/orl run calibrate-obs --results $(CALIBRATE) --jobs $(JOBS)
	$(BIN)/orl report $(CALIBRATE) --out $(CALIBRATE)/report.md
	$(BIN)/orl figures $(CALIBRATE) --out $(CALIBRATE)

# The observation std calibrated on held-out seeds (issue 20): base seeds 1 and 2, 25 runs each,
# disjoint from paper-2d's reporting seed; the criterion is declared in the spec files.
HELDOUT ?= results/calibrate-heldout
calibrate-heldout: install
	$(BIN)/orl run calibrate-heldout-a calibrate-heldout-b --results $(HELDOUT) --jobs $(JOBS)
	$(BIN)/orl report $(HELDOUT) --out $(HELDOUT)/report.md

# Table 2 with the seeded random tie-break (issue 13): paper-2d again, near-ties of every plan
# broken at random instead of by the lowest action index (its own store: another fingerprint).
TIES ?= results/ties
ties: install
	$(BIN)/orl run paper-2d --ties random --results $(TIES) --jobs $(JOBS)
	$(BIN)/orl report $(TIES) --out $(TIES)/report.md

# Observational RL in the loop: agents that collect their own data (about 15 min at --jobs 2
# on a shared 2-core machine; resumable like the others).
ONLINE ?= results/online
online: install
	$(BIN)/orl run online-2d online-2d-single online-2d-cadence online-2d-known1 --results $(ONLINE) --jobs $(JOBS)
	$(BIN)/orl report $(ONLINE) --out $(ONLINE)/report.md
	$(BIN)/orl figures $(ONLINE) --out $(ONLINE)

bench-online: install
	$(BIN)/python benchmarks/bench_online.py

# The estimators against straightforward implementations, EM against this machine's
# arithmetic limit (em_limit.py), the compiled EM loop against the NumPy one (em_engines.py),
# the small worlds' padded planning path against the sparse one (small_world_planning.py),
# then scale (planning against QuantEcon, Sim(CV)/Comp(CV) on 15x15 and 100x100 with peak
# memory, start-up); for the
# 200x200 cases: make bench SCALE=--full (and SCALE="--full --compare": orl compare, N = 1e6).
# Then every memory estimate against the peak it prices (memory_estimates.py: each method at
# 15x15, 100x100 and 200x200 under /usr/bin/time -v; ~15 min).
# The dask backend against loky (local cluster, external scheduler + workers, the old cluster
# per spec; ~5 min, so not in the default run): .venv/bin/python benchmarks/dask_overhead.py
SCALE ?=
bench: install
	$(BIN)/python benchmarks/bench.py
	$(BIN)/python benchmarks/em_limit.py
	$(BIN)/python benchmarks/em_engines.py
	$(BIN)/python benchmarks/single_fit_engine.py
	$(BIN)/python benchmarks/small_world_planning.py
	$(BIN)/python benchmarks/scale.py $(SCALE)
	ulimit -v 16000000; $(BIN)/python benchmarks/memory_estimates.py

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
