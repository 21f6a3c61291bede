"""Rank-count invariance and failure handling under mpiexec (docs/design.md property 2).

Each run is a subprocess `mpiexec -n N python -m mpi4py -m parsph.cli run ...`, waited on
for as long as it advances; 4 ranks on this 2-core machine are oversubscribed on purpose.
"""
import sys

import pytest
from faults import run_watched
from mpitools import (ALL_ON, MPIEXEC, ROOT, RUNS, assert_identical, assert_timeseries_match,
                      mpi_env, run_parsph)

from parsph.io.state import read_state


@pytest.fixture(scope="module")
def spheric_runs(tmp_path_factory):
    """SPHERIC Test 10 (dp = 4 mm, 8055 particles), all schemes on, 200 steps, on 1-4
    ranks."""
    base = tmp_path_factory.mktemp("spheric")
    ov = ALL_ON + ["time.max_steps=200", "output.timeseries_every=0.002",
                   "output.fields_every=0"]
    return {n: run_parsph(n, RUNS / "spheric10.toml", base / f"n{n}", ov) for n in (1, 2, 3, 4)}


@pytest.mark.parametrize("n", [2, 3, 4])
def test_spheric10_all_schemes_bit_identical(spheric_runs, n):
    assert_identical(spheric_runs[1], spheric_runs[n])
    assert_timeseries_match(spheric_runs[1], spheric_runs[n])


@pytest.fixture(scope="module")
def dambreak_runs(tmp_path_factory):
    """A dam break moves the fluid across the slabs: particles migrate, the cuts move, and
    the right-most slab of 4 holds only wall particles at the start. (The converged VEM+,
    a halo refresh and exact dot products every iteration, is checked on 1, 2 and 3
    ranks in tests/test_restart.py and tests/test_vem_plus_solve.py: on 4 ranks sharing
    2 cores its hundreds of synchronisations per step would dominate the suite.)"""
    base = tmp_path_factory.mktemp("dambreak")
    ov = ALL_ON + ["particles.dp=0.04", "time.t_end=0.35",
                   "output.timeseries_every=0.01", "output.fields_every=0.1"]
    return {n: run_parsph(n, RUNS / "dambreak.toml", base / f"n{n}", ov)
            for n in (1, 2, 3, 4)}


@pytest.mark.parametrize("n", [2, 3, 4])
def test_dambreak_migration_and_rebalancing(dambreak_runs, n):
    assert_identical(dambreak_runs[1], dambreak_runs[n])
    assert_timeseries_match(dambreak_runs[1], dambreak_runs[n])
    _, attrs = read_state(dambreak_runs[n] / "final.h5", fields=["gid"])
    assert attrs["n_migrated"] > 0      # particles changed rank
    if n > 2:
        assert attrs["n_rebalances"] > 0    # the cuts moved


def test_a_rank_may_own_only_walls(dambreak_runs):
    """At t = 0 the water column fills x < 1 m of the 4 m tank: with 4 slabs balanced by
    particle count the right-most slab holds walls only; the run still matches the serial
    one (test above)."""
    log = (dambreak_runs[4] / "log.txt").read_text()
    line = next(x for x in log.splitlines() if x.startswith("fluid particles per rank"))
    counts = [int(c) for c in line.split(":")[-1].split()]
    assert len(counts) == 4 and counts[-1] == 0 and sum(counts) == 25 * 50


@pytest.mark.parametrize("mode, code", [("nan", 3), ("raise", None)])
def test_failure_on_one_rank_stops_every_rank(tmp_path, mode, code):
    cmd = [MPIEXEC, "-n", "2", sys.executable, "-m", "mpi4py",
           str(ROOT / "tests" / "mpi" / "fault.py"), mode, str(RUNS / "hydrostatic.toml"),
           str(tmp_path / "out")]
    # a rank left waiting for the failed one would spin silently: run_watched fails it
    # as hung once nothing has advanced for faults.STALL_S
    res = run_watched(cmd, env=mpi_env())
    assert res.returncode != 0, res.stdout + res.stderr
    if code is not None:
        assert res.returncode == code
        assert res.stdout.count("run stopped") == 2    # both ranks saw it
    else:
        assert "injected failure on rank 1" in res.stderr
