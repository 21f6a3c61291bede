"""Helpers shared by the tests that launch parsph under mpiexec."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

from parsph.analysis import open_run
from parsph.io.state import diff_states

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


def parsph_command(n, *args):
    """`mpiexec -n n python -m mpi4py -m parsph.cli args...` as an argument list."""
    return [MPIEXEC, "-n", str(n), sys.executable, "-m", "mpi4py", "-m", "parsph.cli",
            *map(str, args)]


def sets(overrides):
    return [x for o in overrides for x in ("--set", o)]


def run_parsph(n, case, out, overrides, timeout=600, command="run"):
    """`parsph run case -o out` (or `parsph restart out`) on n ranks; asserts success and
    that the run really had n ranks."""
    args = ("run", case, "-o", out) if command == "run" else ("restart", out)
    res = subprocess.run(parsph_command(n, *args, *sets(overrides)), capture_output=True,
                         text=True, timeout=timeout, env=mpi_env())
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


