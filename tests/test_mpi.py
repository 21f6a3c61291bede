"""Rank-count invariance and failure handling under mpiexec (docs/design.md property 2).
The dam break that moves particles across the ranks' boxes is in tests/test_mpi_dambreak.py.

Each run is a subprocess `mpiexec -n N python -m mpi4py -m parsph.cli run ...`, waited on
for as long as it advances; up to 8 ranks on this 2-core machine, oversubscribed on purpose.
"""
import sys

import pytest
from faults import run_watched
from mpitools import (ALL_ON, MPIEXEC, ROOT, RUNS, assert_identical, assert_timeseries_match,
                      mpi_env, run_parsph)

VISCOUS = ["physics.nu=1e-6", "physics.no_slip=true"]


@pytest.fixture(scope="module")
def spheric_runs(tmp_path_factory):
    """SPHERIC Test 10 (dp = 4 mm, 8055 particles), all schemes on, with the viscosity of
    water and no-slip walls (whose wall velocities travel in the halo refresh), 200 steps,
    on 1-4 ranks."""
    base = tmp_path_factory.mktemp("spheric")
    ov = ALL_ON + VISCOUS + ["time.max_steps=200", "output.timeseries_every=0.002",
                   "output.fields_every=0"]
    return {n: run_parsph(n, RUNS / "spheric10.toml", base / f"n{n}", ov) for n in (1, 2, 3, 4)}


@pytest.mark.parametrize("n", [2, 3, 4])
def test_spheric10_all_schemes_bit_identical(spheric_runs, n):
    assert_identical(spheric_runs[1], spheric_runs[n])
    assert_timeseries_match(spheric_runs[1], spheric_runs[n])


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
