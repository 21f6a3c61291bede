# parsph: `make demo` runs the sloshing demo under mpirun, `make test` runs the test suite.
# Both provision the machine first (scripts/setup: idempotent, seconds when done).
SHELL := /bin/bash
VENV ?= $(CURDIR)/.venv
PY := $(VENV)/bin/python
NP ?= 2
ENV := source scripts/env.sh &&

.PHONY: setup demo test bench docs clean

setup:
	@bash scripts/setup

demo: setup
	$(ENV) NUMBA_NUM_THREADS=1 scripts/mpirun-graceful -n $(NP) $(PY) -m mpi4py -m parsph.cli run runs/demo.toml -o out/demo --overwrite
	$(ENV) $(PY) analysis/plot_timeseries.py out/demo -o out/demo/plots

test: setup
	$(ENV) $(PY) -m pytest -q --color=no --durations=25 tests

bench: setup
	$(ENV) NUMBA_NUM_THREADS=1 $(PY) benchmarks/throughput.py

docs:
	$(PY) -m parsph.config > docs/case-file.md

clean:
	rm -rf out
