# rolldeck: `make demo` and `make test` set everything up themselves.
SHELL := /bin/bash
PYTHON ?= python3.11
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.rolldeck-installed
VIEW ?= 1
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
export RERUN_ANALYTICS ?= off

.PHONY: demo test install clean-venv fixtures bench

install: $(STAMP)

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null || { echo "make: $(PYTHON) not found (rolldeck needs Python 3.11)"; exit 1; }
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev,ray]'
	@touch $(STAMP)

demo: $(STAMP)
	$(PY) -m pipelines.demo --out runs/demo --view $(VIEW)

test: $(STAMP)
	$(PY) -m pytest -q

fixtures: $(STAMP)
	$(PY) recordings/regenerate.py --force
	$(PY) -m pipelines.cli regress --update recordings/

bench: $(STAMP)
	$(PY) bench/sim_bench.py
	$(PY) bench/recorder_bench.py
	$(PY) bench/models_bench.py
	$(PY) bench/report_bench.py
	$(PY) bench/viewer_bench.py

clean-venv:
	rm -rf $(VENV)
