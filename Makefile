# Everything runs from a virtual environment that the first target needing it creates.
VENV ?= .venv
PYTHON ?= python3
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
RUN_STAMP := $(VENV)/.installed-run

# two layers: what the product runs (the demo, the experiments, the benchmarks: the `all` extra), then the
# test and docs tools on top (`dev`). pip does not compile every installed module to bytecode
# (--no-compile): Python compiles what a process imports, once, on first import (PYTHONDONTWRITEBYTECODE
# is unexported below), which on this machine took the set-up from 77 s to 37 s for `all` (2026-12-25)
$(RUN_STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	# torch first and pinned: the CPU build of this exact version is what this machine provides
	$(BIN)/pip install --quiet --no-compile "torch==2.13.0"
	$(BIN)/pip install --quiet --no-compile -e ".[all]"
	touch $(RUN_STAMP)

$(STAMP): $(RUN_STAMP)
	$(BIN)/pip install --quiet --no-compile -e ".[dev]"
	touch $(STAMP)

# venv-run: the product's environment only (make demo needs no test tools); venv: everything
venv-run: $(RUN_STAMP)
venv: $(STAMP)

# Python's bytecode caches stay on even where the environment turns them off: pytest keeps each test
# module's assertion-rewritten code there, which it otherwise redoes in every process of every run
unexport PYTHONDONTWRITEBYTECODE

lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

system-deps:
	scripts/system-deps.sh

# both tiers run on two processes, a test file to each in turn (pytest-xdist; tests/conftest.py), in the
# order conftest gives (pytest-xdist 3.9 otherwise sorts the files by their number of tests, which put the
# longest file, the paper smoke with two tests, 16 minutes late on the critical path)
PYTEST_PARALLEL ?= -n 2 --dist loadfile --no-loadscope-reorder

# the fast tier: lint and the unit tests (no services, no slow experiments)
check: lint
	$(BIN)/python -m pytest $(PYTEST_PARALLEL) -m "unit and not slow" -q

# PostgreSQL and Redis run on loopback in a temporary folder for the length of the test run
test: lint system-deps
	@set -e; svc=$$(mktemp -d /tmp/fil-services.XXXXXX); \
	urls=$$(scripts/services.sh start $$svc); eval "$$urls"; \
	trap 'scripts/services.sh stop '"$$svc" EXIT; \
	$(BIN)/python -m pytest $(PYTEST_PARALLEL) --durations=25

# the documentation site (build/site): the reference pages generated from the code, then MkDocs with --strict,
# so a broken link or anchor fails
docs: venv
	$(BIN)/python scripts/docs_pages.py
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

# docker compose up for real: the whole docker-compose.yml in containers, built from Debian's packages on a
# Docker daemon of its own (scripts/docker-local.sh, as root), checked from the host, then down
compose-test: venv
	scripts/docker-local.sh compose-test $(COMPOSE_ARGS)

# the whole offline FIL pipeline: cloud (web + worker) and three robots, as processes talking HTTP
demo: venv-run
	$(BIN)/fil-demo --out results/demo $(DEMO_ARGS)

sim-demo: venv-run
	$(BIN)/fil-sim demo --out results/sim-demo

# the system's figures beside their baselines, in one run (sim, learning core, cloud with PostgreSQL + Redis)
bench: venv-run system-deps
	$(BIN)/fil-bench --out results/bench

# the paper's Table 1, Table 2 and Fig. 10 over eight seeds with competent robots, the baselines and paired
# intervals, in parts: make experiment EXPERIMENT_ARGS=--seeds=1,2 then 3,4 ... (two seeds at a time on two
# cores). reports/full-fine holds 4 seeds of --size full-2026-12-17b (rgb `fine` at 64x64), reports/full 4 of
# full-2026-12-17, reports/fil 4 of full-2026-12-16, reports/paper 8 of paper-2026-12. The seeds finished in
# reports/full-fine lend their depth and segmentation robots' local, FedAvg and oracle policies and
# evaluations, which neither the database nor rgb's preset touch; rgb's are trained afresh with `fine96` on
# 96x96 frames (--reuse, experiments/reuse.py). reports/full-fine's models have left the tree: restore them
# first (the command in reports/full-fine/models/index.json), or the reused seeds train those policies again.
experiment: venv-run
	$(BIN)/fil-experiment paper --out reports/full-96 --reuse reports/full-fine $(EXPERIMENT_ARGS)

# which recipe makes the robots' own policies competent, chosen on the validation family
imitation: venv-run
	$(BIN)/fil-experiment imitation --out reports/imitation $(IMITATION_ARGS)

# the test bed on drawn worlds (issue 35): its gate on validation draws, two seeds at a time on two cores:
# make testbed TESTBED_ARGS=--seeds=1,2 then 3,4 ... (the sealed exam: TESTBED_ARGS="--split test --sealed")
testbed: venv-run
	$(BIN)/fil-experiment testbed --out reports/testbed-gate-4 $(TESTBED_ARGS)

experiment-quick: venv-run
	$(BIN)/fil-experiment paper --quick --out results/paper-quick $(EXPERIMENT_ARGS)

clean:
	rm -rf $(VENV) results .pytest_cache .ruff_cache
