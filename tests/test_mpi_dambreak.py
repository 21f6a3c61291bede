"""Rank-count invariance of a 2-D dam break under mpiexec (docs/design.md property 2): the
fluid crosses the ranks' boxes, particles migrate and the cuts move, on 1, 2, 3, 5 and 8
ranks, on 8 slabs, and restarted from 3 ranks on 5 and 8. Each run is a subprocess `mpiexec -n N
python -m mpi4py -m parsph.cli run ...`, waited on for as long as it advances; 8 ranks
share the 2 cores of this machine, oversubscribed on purpose.
"""
import os
import re
import shutil
import subprocess
import sys

import h5py
import pytest
from mpitools import ALL_ON, RUNS, assert_identical, assert_timeseries_match, run_parsph

from parsph.io.checkpoint import list_checkpoints
from parsph.io.state import read_state

DAMBREAK_RANKS = (1, 2, 3, 5, 8)
DAMBREAK = ALL_ON + ["particles.dp=0.04", "time.t_end=0.2", "output.timeseries_every=0.01",
                     "output.fields_every=0.1", "checkpoint.every_sim_time=0.05"]


def run_cli(*args):
    """`parsph args...` in a subprocess (one rank), its exit code and output captured."""
    return subprocess.run([sys.executable, "-m", "parsph.cli", *map(str, args)],
                          capture_output=True, text=True)


@pytest.fixture(scope="module")
def dambreak_runs(tmp_path_factory):
    """A dam break moves the fluid across the ranks' boxes (recursive bisection, the
    default): particles migrate and the cuts move. On 1, 2, 3, 5 and 8 ranks, 8 sharing
    the 2 cores of this machine. (The converged VEM+, a halo refresh and exact dot products
    every iteration, is checked on 1, 2 and 3 ranks in tests/test_restart.py and
    tests/test_vem_plus_solve.py: on 4 ranks sharing 2 cores its hundreds of
    synchronisations per step would dominate the suite.)"""
    base = tmp_path_factory.mktemp("dambreak")
    return {n: run_parsph(n, RUNS / "dambreak.toml", base / f"n{n}", DAMBREAK)
            for n in DAMBREAK_RANKS}


@pytest.mark.parametrize("n", DAMBREAK_RANKS[1:])
def test_dambreak_migration_and_rebalancing(dambreak_runs, n):
    assert_identical(dambreak_runs[1], dambreak_runs[n])
    assert_timeseries_match(dambreak_runs[1], dambreak_runs[n])
    _, attrs = read_state(dambreak_runs[n] / "final.h5", fields=["gid"])
    assert attrs["n_migrated"] > 0      # particles changed rank
    if n > 2:
        assert attrs["n_rebalances"] > 0    # the cuts moved


def test_rcb_boxes_touch_at_edges_and_corners(dambreak_runs):
    """On 8 ranks the bisection cuts across both axes: some rank exchanges halos with more
    than the two neighbours a slab has (a box touching others at corners)."""
    log = (dambreak_runs[8] / "log.txt").read_text()
    line = next(x for x in log.splitlines() if x.startswith("decomposition rcb"))
    peers = [int(c) for c in line.split("neighbour ranks per rank")[-1].split()]
    assert len(peers) == 8 and max(peers) >= 3


def test_checkpoints_of_any_rank_count_are_identical(dambreak_runs):
    """`parsph diff` of two checkpoints: the 1-rank and the 8-rank run's at the same step
    are the same state (rows in another order, matched by gid); two steps apart differ."""
    one, eight = (dict(list_checkpoints(dambreak_runs[n])) for n in (1, 8))
    steps = sorted(set(one) & set(eight))
    assert len(steps) >= 3
    for step in steps:
        r = run_cli("diff", one[step], eight[step])
        assert r.returncode == 0 and r.stdout.endswith("bit-identical\n"), r.stdout + r.stderr
    r = run_cli("diff", one[steps[0]], eight[steps[1]])
    assert r.returncode == 1 and re.search(r"^@step +DIFFERENT", r.stdout, re.M), r.stdout


@pytest.mark.parametrize("n", [5, 8])
def test_restart_from_three_ranks_on_more(dambreak_runs, tmp_path, n):
    """The 3-rank run's checkpoint at t = 0.15 s, continued on 5 and on 8 ranks, ends in the
    state and time series of the run on one rank in one go."""
    out = tmp_path / "out"
    shutil.copytree(dambreak_runs[3], out)
    for _, ckpt in list_checkpoints(out):     # the one after t ~ 0.15 s: at the end, 0.2 s
        with h5py.File(ckpt) as f:
            later = float(f.attrs["time"]) > 0.17
            assert int(f.attrs["ranks"]) == 3
        if later:
            os.unlink(ckpt)
    (out / "final.h5").unlink()
    run_parsph(n, None, out, [], command="restart")
    log = (out / "log.txt").read_text()
    assert "restart from" in log
    with h5py.File(out / "final.h5") as f:
        assert int(f.attrs["ranks"]) == n
    assert_identical(dambreak_runs[1], out)
    assert_timeseries_match(dambreak_runs[1], out)


@pytest.fixture(scope="module")
def slab_run(tmp_path_factory):
    """The same dam break on 8 slabs (parallel.decomposition = "slabs")."""
    out = tmp_path_factory.mktemp("slabs") / "n8"
    return run_parsph(8, RUNS / "dambreak.toml", out,
                      DAMBREAK + ['parallel.decomposition="slabs"'])


def test_slabs_match_one_rank(dambreak_runs, slab_run):
    assert_identical(dambreak_runs[1], slab_run)
    assert_timeseries_match(dambreak_runs[1], slab_run)
    log = (slab_run / "log.txt").read_text()
    line = next(x for x in log.splitlines() if x.startswith("decomposition slabs"))
    peers = [int(c) for c in line.split("neighbour ranks per rank")[-1].split()]
    assert peers == [1, 2, 2, 2, 2, 2, 2, 1]    # a slab touches only the slabs beside it


def test_a_rank_may_own_only_walls(slab_run):
    """At t = 0 the water column fills x < 1 m of the 4 m tank: of 8 slabs balanced by
    work the right-most holds walls only; the run still matches the serial one (above)."""
    log = (slab_run / "log.txt").read_text()
    line = next(x for x in log.splitlines() if x.startswith("fluid particles per rank"))
    counts = [int(c) for c in line.split(":")[-1].split()]
    assert len(counts) == 8 and counts[-1] == 0 and sum(counts) == 25 * 50
