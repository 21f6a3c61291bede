"""Rank-count invariance and failure handling under mpiexec (design.md property 2).

Each run is a subprocess `mpiexec -n N python -m mpi4py -m parsph.cli run ...` with a
timeout; 4 ranks on this 2-core machine are oversubscribed on purpose.
"""
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from parsph.analysis import open_run
from parsph.io.state import diff_states, read_state

ROOT = Path(__file__).resolve().parent.parent
RUNS = ROOT / "runs"
MPIEXEC = shutil.which("mpiexec") or "mpiexec"   # installed by scripts/setup
ALL_ON = ['scheme.divergence="vem+"', "scheme.hpdc=true", "scheme.vcs=true",
          'scheme.shifting="ops"']

def mpi_env():
    env = dict(os.environ)
    env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1", NUMBA_NUM_THREADS="1")
    return env


def run_parsph(n, case, out, overrides, timeout=600):
    cmd = [MPIEXEC, "-n", str(n), sys.executable, "-m", "mpi4py", "-m", "parsph.cli", "run",
           str(case), "-o", str(out)]
    for o in overrides:
        cmd += ["--set", o]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=mpi_env())
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    with h5py.File(out / "final.h5") as f:
        assert int(f.attrs["ranks"]) == n   # catches silent singletons
    return out


def assert_identical(a, b):
    diffs = diff_states(a / "final.h5", b / "final.h5")
    bad = [d for d in diffs if not d.identical]
    assert not bad, "\n".join(f"{d.name}: max|d|={d.max_abs_diff:g} n={d.n_differing}"
                              for d in bad)


# Diagnostics that are float sums over particles: summed per rank, then across ranks, so
# their last bits depend on the rank count (never fed back into the dynamics).
FLOAT_SUMS = ("mass", "volume", "kernel_density_mean", "potential_energy", "kinetic_energy",
              "divu_rms", "divu_rms_inner", "divu_rms_surface", "cog_x", "cog_z")


def assert_timeseries_match(a, b):
    ta, tb = open_run(a), open_run(b)
    assert np.array_equal(ta["time"], tb["time"])
    for v in ta.data_vars:
        x, y = ta[v].values, tb[v].values
        if v in FLOAT_SUMS or v.startswith("pressure_") or v.startswith("elevation_"):
            np.testing.assert_allclose(x, y, rtol=1e-11, atol=1e-12, err_msg=v)
        else:   # step, dt, n_fluid, n_lost, n_dt_min: exact
            assert np.array_equal(x, y, equal_nan=True), v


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
    the right-most slab of 4 holds only wall particles at the start."""
    base = tmp_path_factory.mktemp("dambreak")
    ov = ALL_ON + ["particles.dp=0.04", "time.t_end=0.35", "output.timeseries_every=0.01",
                   "output.fields_every=0.1"]
    return {n: run_parsph(n, RUNS / "dambreak.toml", base / f"n{n}", ov) for n in (1, 3, 4)}


@pytest.mark.parametrize("n", [3, 4])
def test_dambreak_migration_and_rebalancing(dambreak_runs, n):
    assert_identical(dambreak_runs[1], dambreak_runs[n])
    assert_timeseries_match(dambreak_runs[1], dambreak_runs[n])
    _, attrs = read_state(dambreak_runs[n] / "final.h5", fields=["gid"])
    assert attrs["n_migrated"] > 0      # particles changed rank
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
    t0 = time.monotonic()
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=mpi_env())
    elapsed = time.monotonic() - t0
    assert res.returncode != 0, res.stdout + res.stderr
    if code is not None:
        assert res.returncode == code
        assert res.stdout.count("run stopped") == 2    # both ranks saw it
    else:
        assert "injected failure on rank 1" in res.stderr
    assert elapsed < 90, f"took {elapsed:.0f} s to stop"
