# parsph: `make demo` runs the sloshing demo under mpirun, `make test` runs the test suite.
# Both provision the machine first (scripts/setup: idempotent, seconds when done).
SHELL := /bin/bash
VENV ?= $(CURDIR)/.venv
PY := $(VENV)/bin/python
NP ?= 2
ENV := source scripts/env.sh &&

.PHONY: setup demo test test-long bench docs clean

setup:
	@bash scripts/setup

demo: setup
	$(ENV) NUMBA_NUM_THREADS=1 scripts/mpirun-graceful -n $(NP) $(PY) -m mpi4py -m parsph.cli run runs/demo.toml -o out/demo --overwrite
	$(ENV) $(PY) analysis/plot_timeseries.py out/demo -o out/demo-plots

# two pytest workers of one numba thread each, one test file each at a time (the machine
# has 2 cores, and a test on its own keeps one of them busy most of the time); the Slurm
# chain runs alone after them: it times its jobs by a step rate it measures first, which a
# neighbouring test would change under it
test: setup
	$(ENV) NUMBA_NUM_THREADS=1 $(PY) -m pytest -q --color=no --durations=25 -n 2 --dist loadfile \
	  -m "not alone and not long" tests
	$(ENV) $(PY) -m pytest -q --color=no --durations=5 -m alone tests

# the physics runs that do not fit CI's 30 minutes (tests marked long: the 10^4-step run of
# every scheme, about 5 min on one core)
test-long: setup
	$(ENV) NUMBA_NUM_THREADS=1 $(PY) -m pytest -q --color=no --durations=5 -m long tests

bench: setup
	$(ENV) NUMBA_NUM_THREADS=1 $(PY) benchmarks/throughput.py

docs:
	$(PY) -m parsph.casedoc > docs/case-file.md

clean:
	rm -rf out
