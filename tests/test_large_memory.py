"""No rank holds the whole case: a run of the 3-D dam break (717,324 particles) on 8 ranks,
each rank's address space capped (RLIMIT_AS, tests/mpi/capped.py) at its baseline plus the
fixed overhead of a run plus 60 % of what building the whole initial particle set adds,
starts, writes field snapshots, checkpoints, writes final.h5 and restarts.

The three quantities are measured here, not assumed: the whole set's build in a process
of its own (and the same cap makes that build fail: the cap binds), and the overhead of a
run (kernels, MPI buffers, malloc arenas) by the same 8-rank run of a small case without a
cap. A rank that built the whole case (the set-up before parsph.lattice) or gathered a
field snapshot or the final state (the writers before the collective ones) needs more
than the cap allows; a rank of this run needs its share, about 1/8 of the particles and
its halo."""
from __future__ import annotations

import json
import subprocess
import sys

import h5py
import pytest
from faults import run_watched
from mpitools import MPIEXEC, ROOT, RUNS, mpi_env, sets

RANKS = 8
CAPPED = ROOT / "tests" / "mpi" / "capped.py"
BIG = ["particles.dp=0.012"]
SMALL = ["particles.dp=0.04"]
SHARE_OF_WHOLE = 0.6
# a few steps, a snapshot at t = 0 and at the end, a checkpoint at the end
RUN = ["time.max_steps=3", "output.fields_every=1e9", "checkpoint.at_end=true",
       "output.progress_every=1"]

WHOLE_BUILD = """
import resource, sys
from pathlib import Path
def vm(key):
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) * 1024
import parsph.simulation
from parsph.case_setup import build_particles
from parsph.config import load_case
from parsph.derivation import derive
case = load_case(sys.argv[1], sys.argv[3:])
allowance = int(sys.argv[2])
base = vm("VmSize")
if allowance:
    resource.setrlimit(resource.RLIMIT_AS, (base + allowance, base + allowance))
try:
    build_particles(case, derive(case))
except MemoryError:
    print("MemoryError")
    sys.exit(3)
print(vm("VmPeak") - base)
"""


def whole_build(allowance):
    res = subprocess.run([sys.executable, "-c", WHOLE_BUILD, str(RUNS / "dambreak3d.toml"),
                          str(allowance), *BIG], capture_output=True, text=True)
    return res.returncode, res.stdout.strip().splitlines()[-1]


def capped_run(tmp_path, name, allowance, overrides, command="run"):
    out, report = tmp_path / name, tmp_path / f"{name}-report"
    args = (["run", str(RUNS / "dambreak3d.toml"), "-o", str(out)] if command == "run"
            else ["restart", str(out)])
    res = run_watched([MPIEXEC, "-n", str(RANKS), sys.executable, str(CAPPED),
                       str(allowance), str(report), *args, *sets(overrides)],
                      log=out / "log.txt", watch=[out / "timeseries.h5"], env=mpi_env())
    missing = [r for r in range(RANKS) if not (report / f"rank{r}.json").is_file()]
    assert not missing, (f"ranks {missing} ended without a report (killed?): "
                         + res.stdout[-3000:] + res.stderr[-3000:])
    ranks = [json.loads((report / f"rank{r}.json").read_text()) for r in range(RANKS)]
    for f in report.glob("*.json"):
        f.unlink()
    return res, out, ranks


@pytest.fixture(scope="module")
def allowance(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("overhead")
    code, whole = whole_build(0)
    assert code == 0
    whole = int(whole)
    res, _, ranks = capped_run(tmp, "small", 0, SMALL + RUN)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    overhead = max(r["peak"] - r["baseline"] for r in ranks)
    return overhead + int(SHARE_OF_WHOLE * whole), overhead, whole


def test_the_cap_is_below_what_the_whole_case_needs(allowance):
    room, overhead, whole = allowance
    print(f"\nwhole initial set: {whole / 2**20:.0f} MiB of address space; run overhead "
          f"{overhead / 2**20:.0f} MiB; cap {room / 2**20:.0f} MiB above each baseline")
    # the whole set alone, with none of the run's overhead, does not fit the share
    code, said = whole_build(int(SHARE_OF_WHOLE * whole))
    assert code == 3 and said == "MemoryError"


def test_a_capped_run_starts_writes_checkpoints_and_restarts(allowance, tmp_path):
    room, overhead, whole = allowance
    res, out, ranks = capped_run(tmp_path, "big", room, BIG + RUN)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    used = max(r["peak"] - r["baseline"] for r in ranks)
    print(f"\nlargest rank above its baseline: {used / 2**20:.0f} MiB of the cap's "
          f"{room / 2**20:.0f}")
    with h5py.File(out / "final.h5") as f:
        n = int(f.attrs["n_particles"])
        assert n == 717324 and int(f.attrs["ranks"]) == RANKS
    snapshots = sorted((out / "fields").glob("fields_*.h5"))
    assert len(snapshots) == 2            # t = 0 and the end
    for path in snapshots:
        with h5py.File(path) as f:
            assert int(f.attrs["n_particles"]) == n
    assert list((out / "checkpoints").glob("*.h5"))
    res, out, ranks = capped_run(tmp_path, "big", room, ["time.max_steps=5"],
                                 command="restart")
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    with h5py.File(out / "final.h5") as f:
        assert int(f.attrs["step"]) == 5 and int(f.attrs["n_particles"]) == n
