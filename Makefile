# COLA artifact. `make figures` regenerates paper_figures/ from real runs; `make test` runs the test suite.
# Both set up .venv from environment.lock first. PRESET selects the scale: smoke | default | paper.

PRESET ?= default
# Stages run at the same time by `make figures` (each stage's evaluation has its own 2 worker processes).
JOBS ?= 2
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
NOTEBOOKS := $(basename $(notdir $(wildcard notebooks/[0-9][0-9]_*.ipynb)))
SMOKE_NBS := $(NOTEBOOKS:%=results/smoke/nbval/%.ipynb)
NBVAL := --nbval-lax --nbval-current-env --nbval-sanitize-with tests/nbval_sanitize.cfg

# One thread per process (parallelism comes from processes); headless plotting.
export OMP_NUM_THREADS := 1
export MKL_NUM_THREADS := 1
export MPLBACKEND := Agg
export PYDEVD_DISABLE_FILE_VALIDATION := 1

.PHONY: setup test unit figures reproduce status plan progress lab lint bench lock reference clean distclean

setup: $(STAMP)

# The lock is installed by uv when the registry has it (parallel downloads and installs: 2.3x faster than pip from an
# empty cache, the two venvs' files identical: benchmarks/setup_install.py), else by pip; both install exactly the
# pinned versions. uv does not read pip's configuration, so pip's find-links (where a machine keeps
# local wheels, e.g. the CPU build of torch) is passed on. uv itself is a tool in the venv, not a locked package.
UV_VERSION := 0.13.15
FIND_LINKS ?= $(shell $(PYTHON) -m pip config get global.find-links 2>/dev/null || echo $$PIP_FIND_LINKS)
PIP_INSTALL := $(PY) -m pip install --quiet --disable-pip-version-check

$(STAMP): environment.lock pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@if $(PIP_INSTALL) uv==$(UV_VERSION) 2>/dev/null && $(VENV)/bin/uv pip install --quiet --python $(PY) \
	  --compile-bytecode $(addprefix --find-links ,$(FIND_LINKS)) -r environment.lock; \
	then echo "installed environment.lock with uv $(UV_VERSION)"; \
	else echo "uv unavailable: installing environment.lock with pip"; $(PIP_INSTALL) -r environment.lock; fi
	$(PIP_INSTALL) --no-deps --no-build-isolation -e .
	$(PY) -m ipykernel install --sys-prefix --name colalib --display-name "Python (colalib)" >/dev/null
	@touch $@

# `make figures` runs the stages (notebooks/NN_*.ipynb) in dependency order with papermill; a stage reruns only
# when its input key (notebook code, the colalib modules it imports, the preset, environment.lock, upstream keys)
# or one of its outputs' sha256 no longer matches its record (colalib/pipeline/stages.py). Executed copies go to
# results/<preset>/notebooks/.
figures: setup
	$(PY) -m colalib.report.plan run --preset $(PRESET) --jobs $(JOBS) $(if $(CONFIRM),--confirm,)
	$(PY) tools/update_readme.py
	@echo "figures for preset $(PRESET) are in $(if $(filter default paper,$(PRESET)),paper_figures,results/$(PRESET)/figures)/"

# Every stage again from scratch, trained models included. Both this and `figures` print the plan and stop when it is
# predicted (each stage's cold cost from the cost table, results/benchmarks/cost_table.json, else its last recorded
# time) to take over 30 minutes, or holds a stage with no prediction, unless CONFIRM=1
# (colalib.pipeline.runner.CONFIRM_MINUTES).
reproduce: setup
	$(PY) -m colalib.report.plan reproduce --preset $(PRESET) --jobs $(JOBS) $(if $(CONFIRM),--confirm,)
	$(PY) tools/update_readme.py

status: setup
	$(PY) -m colalib.pipeline status --preset $(PRESET)

# What `make figures` would run, in its order, as <run>/<stage> (training-seed runs included), each with its predicted
# time (cold, from the cost table: colalib.report.cost; else the stage's last recorded wall time) and the total;
# runs nothing.
plan: setup
	$(PY) -m colalib.report.plan plan --preset $(PRESET)

# Where each executing stage of $(PRESET) and its training-seed runs is: its cell, the heading above it, the cell's
# last printed line (papermill shows a notebook's output only when the stage ends). Another shell, while figures runs.
progress: setup
	$(PY) -m colalib.pipeline progress --preset $(PRESET)

# The smoke stages, with the tests that do not need their results running beside them (niced, so they take the
# cores the stages leave idle), then the tests that do and nbval (`-m after_smoke`: tests/conftest.py), in
# TEST_WORKERS pytest-xdist processes (each test file, and each notebook, on one of them, but each case of a test
# marked `spread` on either). nbval re-executes each smoke notebook loading the smoke run's results and compares its
# NBVAL_CHECK_OUTPUT cells with the committed reference (tests/reference/smoke.json, tools/smoke_reference.py), and
# the digest of results/smoke/ with the one before it ran. The stages' log is printed when they end. --durations
# lists the slowest tests and -rs why each skipped test skipped (a stale shipped default stage), so every CI log says
# where its time went and what it did not check.
TEST_WORKERS ?= 2
PYTEST := $(PY) -m pytest -n $(TEST_WORKERS) --dist loadgroup --durations=15 -rs
test: setup
	@start=$$(date +%s); log=$$(mktemp); commit=$$(git describe --always --dirty --abbrev=12 2>/dev/null || echo unknown); \
	( $(PY) -m colalib.pipeline run --preset smoke --jobs $(JOBS) --confirm && $(PY) tools/smoke_reference.py prepare ) \
		> $$log 2>&1 & smoke=$$!; \
	nice -n 10 $(PYTEST) -m "not after_smoke" tests; beside=$$?; \
	wait $$smoke; made=$$?; cat $$log; rm -f $$log; \
	[ $$made -eq 0 ] && [ $$beside -eq 0 ] && \
	COLA_REQUIRE_SMOKE=1 $(PYTEST) -m after_smoke tests $(SMOKE_NBS) $(NBVAL) && \
	mkdir -p results/benchmarks && \
	echo "{\"make_test_seconds\": $$(( $$(date +%s) - start )), \"commit\": \"$$commit\", \"cpus\": $$(getconf _NPROCESSORS_ONLN)}" \
		> results/benchmarks/make_test.json

unit: setup
	$(PYTEST) tests

# JupyterLab refuses to run as root unless told; these machines run as root.
lab: setup
	env -u MPLBACKEND $(VENV)/bin/jupyter lab --notebook-dir=notebooks $(if $(filter 0,$(shell id -u)),--allow-root,)

# ruff over the library, tests, tools and the notebooks' jupytext pairs (notebooks/NN_*.py); every pair must match
# its .ipynb (edit either in JupyterLab with jupytext, or run `.venv/bin/jupytext --sync notebooks/*.ipynb`).
lint: setup
	$(VENV)/bin/ruff check colalib tests benchmarks tools notebooks
	$(PY) tools/check_pairs.py

bench: setup
	$(PY) benchmarks/env_throughput.py
	$(PY) benchmarks/classifier_latency.py
	$(PY) benchmarks/cola_step.py
	$(PY) benchmarks/eval_scaling.py
	$(PY) benchmarks/eval_lockstep.py
	$(PY) benchmarks/eval_arms_lockstep.py
	$(PY) benchmarks/train_throughput.py
	$(PY) benchmarks/setup_install.py
	$(PY) benchmarks/stage_keys.py
	$(PY) benchmarks/clone_cost.py
	$(PY) benchmarks/cost_table.py
	$(PY) tools/update_readme.py

# Regenerate environment.lock from requirements.in in a throw-away venv.
lock:
	rm -rf /tmp/cola-lock-venv && $(PYTHON) -m venv /tmp/cola-lock-venv
	/tmp/cola-lock-venv/bin/pip install --quiet --disable-pip-version-check -r requirements.in
	{ echo "# Generated by 'make lock' from requirements.in on Python $$($(PYTHON) -c 'import platform; print(platform.python_version())'). Do not edit."; \
	  /tmp/cola-lock-venv/bin/pip freeze --all --exclude-editable | grep -v '^pip==' | sed 's/^torch==\(.*\)+cpu$$/torch==\1/'; } > environment.lock

# Check a smoke run of committed code against the one smoke reference (tests/reference/smoke.json): on the same code,
# add this CPU kind to the kinds it holds for, or say which outputs differ; on other code (or REPLACE=1), record a new
# reference from this run. Commit it with the change.
reference: setup
	$(PY) -m colalib.pipeline run --preset smoke --jobs $(JOBS) --confirm
	$(PY) tools/smoke_reference.py record $(if $(REPLACE),--replace,)

clean:
	rm -rf results/smoke .pytest_cache
	find . -name __pycache__ -not -path './.venv/*' -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
