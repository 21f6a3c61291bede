"""Helpers shared by the tests that launch parsph under mpiexec."""
import os
import shutil
import sys
from pathlib import Path

import h5py
import numpy as np
from faults import run_watched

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
               OMPI_MCA_rmaps_base_oversubscribe="1", NUMBA_NUM_THREADS="1",
               # the tests oversubscribe the cores on purpose: a rank that waits must yield
               # its core, not spin (3 ranks of a conjugate-gradient run sharing one busy
               # core: 252 s spinning, 100 s yielding, measured; not in the Slurm tests,
               # whose 2 ranks run on 2 cores and whose chain is timed as its jobs run)
               OMPI_MCA_mpi_yield_when_idle="1")
    return env


def parsph_command(n, *args):
    """`mpiexec -n n python -m mpi4py -m parsph.cli args...` as an argument list."""
    return [MPIEXEC, "-n", str(n), sys.executable, "-m", "mpi4py", "-m", "parsph.cli",
            *map(str, args)]


def sets(overrides):
    return [x for o in overrides for x in ("--set", o)]


def run_parsph(n, case, out, overrides, command="run"):
    """`parsph run case -o out` (or `parsph restart out`) on n ranks, for as long as its
    log advances; asserts success and that the run really had n ranks."""
    args = ("run", case, "-o", out) if command == "run" else ("restart", out)
    # progress: the log, and the time series (a run may be told not to print progress)
    res = run_watched(parsph_command(n, *args, *sets(overrides)), log=Path(out) / "log.txt",
                      watch=[Path(out) / "timeseries.h5"], env=mpi_env())
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    with h5py.File(out / "final.h5") as f:
        assert int(f.attrs["ranks"]) == n   # catches silent singletons
    return out


def assert_identical(a, b):
    diffs = diff_states(a / "final.h5", b / "final.h5")
    bad = [d for d in diffs if not d.identical]
    assert not bad, "\n".join(f"{d.name}: max|d|={d.max_abs_diff:g} n={d.n_differing}"
                              for d in bad)


def assert_timeseries_match(a, b):
    """The time series of two runs are equal to the last bit, every variable and every row
    (the diagnostics sum exactly and probes are summed by one rank: parsph promises the
    same answer on any rank count)."""
    ta, tb = open_run(a), open_run(b)
    assert np.array_equal(ta["time"], tb["time"])
    assert set(ta.data_vars) == set(tb.data_vars)
    for v in ta.data_vars:
        x, y = ta[v].values, tb[v].values
        same = np.array_equal(x.view(np.uint64), y.view(np.uint64))
        assert same, (f"{v}: {np.count_nonzero(x.view(np.uint64) != y.view(np.uint64))} "
                      f"of {x.size} rows differ, max |d| = {np.nanmax(np.abs(x - y)):g}")
