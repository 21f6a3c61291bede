"""Memory of one rank at set-up and while stepping: the figures behind
parsph/memory_model.py.

    python benchmarks/setup_memory.py CASE.toml --dp DP [--steps N] [--set k=v ...]
    scripts/mpirun-graceful -n 2 python -m mpi4py benchmarks/setup_memory.py CASE --dp DP

Each rank first compiles the kernels on the case at its own dp (one step), so that the
interpreter + numba + LLVM baseline can be told from what the large case adds (with
`--no-warm-up` it does not: the figures are then those of a plain run, the kernels loaded
from numba's cache or compiled in its first step, and the baseline is the resident set
after the imports). Then it
builds the large case as `parsph run` does (simulation.build_solver): each of P ranks
builds 1/P of the initial particles' global ids (parsph.lattice), and the first sort
cuts the boxes and migrates every particle to its owner. The set-up peak is the
high-water mark (VmHWM) from the start of that build to the start of the first sort;
the high-water mark is then reset (/proc/self/clear_refs) and the stepping peak measured
over the first sort (the migration, halos, neighbour list) and `--steps` steps. One
line per rank:

    rank R/P: N total, n local (owned + halo), n built (the rank's 1/P of the gids),
    baseline MB, set-up peak MB, stepping peak MB, set-up bytes per particle built,
    stepping bytes per local particle,
    neighbour-list entries per owned particle; then the address space (VmSize at the
    baseline, VmPeak at the set-up mark and at the end), which RLIMIT_AS (`ulimit -v`)
    limits: numpy's zero-filled arrays hold address space before they hold memory

Linux only (reads /proc/self/status, writes /proc/self/clear_refs).
"""
from __future__ import annotations

import argparse
import gc
import sys
from pathlib import Path

from parsph.config import load_case
from parsph.parallel import make_domain
from parsph.simulation import build_solver

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
from memory import print_by_rank  # noqa: E402  (benchmarks/memory.py)
from memory import status_kib as status_bytes  # noqa: E402


def reset_peak():
    """Set VmHWM back to the current RSS (Linux >= 4.0)."""
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", nargs="?", default=str(ROOT / "runs" / "dambreak3d.toml"))
    ap.add_argument("--dp", type=float, required=True, help="spacing of the large case [m]")
    ap.add_argument("--steps", type=int, default=2)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--no-warm-up", action="store_true", help="no compiling run first")
    args = ap.parse_args()

    if not args.no_warm_up:
        small = build_solver(load_case(args.case, args.set), make_domain())
        small.step()
        del small
        gc.collect()
    baseline = status_bytes("VmRSS")
    baseline_vm = status_bytes("VmSize")

    domain = make_domain()
    marks = {}
    first_sort = domain.sort

    def mark_then_sort(particles, *a, **k):
        if "setup" not in marks:
            marks["setup"] = status_bytes("VmHWM")
            marks["setup_vm"] = status_bytes("VmPeak")
            marks["share"] = particles.n     # the rank's share of the gids, as built
            reset_peak()
        return first_sort(particles, *a, **k)
    domain.sort = mark_then_sort
    case = load_case(args.case, args.set + [f"particles.dp={args.dp}"])
    reset_peak()
    s = build_solver(case, domain)
    for _ in range(args.steps):
        s.step()
    step_peak = status_bytes("VmHWM")
    end_vm = status_bytes("VmPeak")
    n_local = s.p.n
    n_owned = len(s.p.kind[s.domain.owned(s.p)])   # (one rank: a slice, all of them)
    n_total = s.domain.allsum(n_owned)
    entries = len(s.domain.nb_index) / max(n_owned, 1)
    mb = 2 ** 20
    share = f"n built {marks['share']}, "
    line = (f"rank {s.domain.rank}/{s.domain.size}: N {n_total}, n local {n_local}, {share}"
            f"baseline {baseline / mb:.0f} MB, set-up peak {marks['setup'] / mb:.0f} MB, "
            f"stepping peak {step_peak / mb:.0f} MB, "
            f"set-up {(marks['setup'] - baseline) / marks['share']:.0f} "
            f"B per particle built, stepping {(step_peak - baseline) / n_local:.0f} B per local "
            f"particle, {entries:.1f} neighbour entries per owned particle; address space "
            f"{baseline_vm / mb:.0f} MB at the baseline, peak {marks['setup_vm'] / mb:.0f} MB "
            f"at set-up, {end_vm / mb:.0f} MB at the end")
    print_by_rank(s.domain, line)


if __name__ == "__main__":
    main()
