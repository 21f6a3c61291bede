"""Memory per particle of one rank: peak resident set size over the particle count, and
where the bytes go.

    python benchmarks/memory.py [CASE.toml] [--dp DP] [--steps N] [--set k=v ...]

Default: the 3-D dam break (`runs/dambreak3d.toml`) at dp = 1.1 cm, about 0.95e6
particles. The kernels are compiled (or loaded from numba's cache) on the case at its own
dp first, so that what the large case adds can be told from what the interpreter, numba and
LLVM hold whatever the particle count. Prints, each on a labelled line:

    particles:                          the particle count of the large case
    baseline RSS:                       resident set after the compiling run [MB]
    peak RSS:                           the process's high-water mark (VmHWM) [MB]
    bytes per particle:                 peak RSS / particles
    bytes per particle above baseline:  (peak RSS - baseline RSS) / particles
    particle fields / neighbour list / cell table:
                                        bytes per particle of each, from the arrays

Linux only (reads /proc/self/status).
"""
from __future__ import annotations

import argparse
import gc
import sys
from pathlib import Path

from parsph.config import load_case
from parsph.simulation import build_solver

ROOT = Path(__file__).resolve().parent.parent


def status_kib(key):
    """A VmRSS / VmHWM line of /proc/self/status, in bytes."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    raise RuntimeError(f"{key} not in /proc/self/status")


def print_by_rank(domain, line):
    """Every rank's `line`, printed by rank 0 in rank order (collective)."""
    for text in domain.allgather(line):
        if domain.rank == 0:
            print(text)
    sys.stdout.flush()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", nargs="?", default=str(ROOT / "runs" / "dambreak3d.toml"))
    ap.add_argument("--dp", type=float, default=0.011, help="spacing of the large case [m]")
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args()

    small = build_solver(load_case(args.case, args.set))
    small.step()
    del small
    gc.collect()
    baseline = status_kib("VmRSS")

    s = build_solver(load_case(args.case, args.set + [f"particles.dp={args.dp}"]))
    for _ in range(args.steps):
        s.step()
    peak = status_kib("VmHWM")
    n = s.p.n
    fields = sum(a.nbytes for a in s.p.arrays.values())
    nb = s.cells()
    nb_bytes = nb.start.nbytes + nb.index.nbytes
    cells = s.domain.cell_table.start.nbytes
    print(f"particles: {n}")
    print(f"neighbour-list entries per particle: {len(nb.index) / n:.1f}")
    print(f"baseline RSS: {baseline / 2**20:.1f} MB")
    print(f"peak RSS: {peak / 2**20:.1f} MB")
    print(f"bytes per particle: {peak / n:.0f}")
    print(f"bytes per particle above baseline: {(peak - baseline) / n:.0f}")
    print(f"particle fields: {fields / n:.0f} bytes per particle "
          f"({len(s.p.arrays)} arrays)")
    print(f"neighbour list: {nb_bytes / n:.0f} bytes per particle")
    print(f"cell table: {cells / n:.0f} bytes per particle")


if __name__ == "__main__":
    main()
