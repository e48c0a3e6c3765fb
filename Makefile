# The README's two commands: `make demo` and `make test`. Each builds .venv from nothing
# (pinned versions from pyproject.toml) when it is missing or older than pyproject.toml.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: test test-all test-scenarios test-compose demo bench venv clean lint sweep-courses

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[full,study,test,cluster]'
	touch $(STAMP)

# Lint (ruff, the rule set in pyproject.toml) and the type check of shared/ (mypy): seconds.
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

# Representative suite: lint first, then everything but the tests marked slow (a short local
# sweep and a sweep on a two-node Ray cluster on loopback among them).
test: $(STAMP) lint
	$(PY) -m pytest -m "not slow" tests

# Everything, the long runs (every scenario, soaks) included.
test-all: $(STAMP) lint
	$(PY) -m pytest tests

bench: $(STAMP)
	$(VENV)/bin/hexapod bench --json

# The main job: the paper's scenario, headless, every service a process over Zenoh; progress,
# a Rerun recording (out/demo.rrd) and a table of results (services/sim/demo.py).
# ARGS passes options on: make demo ARGS="--scenario drake_model/scenarios/clutter.toml".
demo: $(STAMP)
	$(PY) -m services.sim.demo $(ARGS)

# Every shipped scenario end to end against issue 6's acceptance (also part of test-all).
test-scenarios: $(STAMP)
	$(PY) -m pytest -m slow tests/sim/test_closed_loop.py -k every_shipped_scenario

# A sweep of generated courses (README "Courses and sweeps"): SEED, COUNT and JOBS may be set,
# e.g. make sweep-courses SEED=15 COUNT=100 JOBS=2; the summary is out/sweep/sSEED/summary.json.
SEED  ?= 15
COUNT ?= 100
JOBS  ?= 1
sweep-courses: $(STAMP)
	$(VENV)/bin/hexapod courses --seed $(SEED) --count $(COUNT) --out out/courses/s$(SEED)
	$(VENV)/bin/hexapod sweep out/courses/s$(SEED) --jobs $(JOBS) --out out/sweep/s$(SEED)

# The stack in real containers (tests/compose, and the compose file's own checks): on a machine
# with no Docker engine, installs one from Debian's packages and starts it (root), makes the
# local base image once (no Docker Hub needed; HEXAPOD_BASE=python:3.11-slim uses the public
# one instead), builds the images (cached layers are reused), then runs the tests. The README's
# "Containers" has each step.
HEXAPOD_BASE ?= hexapod-base:bookworm
test-compose: $(STAMP)
	deploy/docker/engine.sh
	if [ "$(HEXAPOD_BASE)" = hexapod-base:bookworm ]; then deploy/docker/base-image.sh $(HEXAPOD_BASE); fi
	HEXAPOD_BASE=$(HEXAPOD_BASE) deploy/docker/build-images.sh
	HEXAPOD_BASE=$(HEXAPOD_BASE) $(PY) -m pytest -rP tests/compose tests/integration/test_compose.py

clean:
	rm -rf $(VENV) .pytest_cache
