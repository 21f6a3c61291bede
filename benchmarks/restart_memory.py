"""Memory of a restart per rank: the high-water mark (VmHWM) when its set-up is done (the
checkpoint read, the case's checks, the cell grid: the moment the Solver is made, before
its first sort), and at the end of the restart.

    python benchmarks/restart_memory.py OUT --set time.max_steps=N
    NUMBA_NUM_THREADS=1 scripts/mpirun-graceful -n 2 python -m mpi4py \\
        benchmarks/restart_memory.py OUT --set time.max_steps=N

OUT is a run directory with a checkpoint; it is continued (`parsph restart OUT --set
...`), so copy it first to measure again. The script only wraps parsph.simulation.Solver:
run from outside the repository with PYTHONPATH set to another checkout, it measures that
checkout's code. One line per rank, MiB (2^20 B). Linux only (reads /proc/self/status).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from memory import print_by_rank, status_kib  # noqa: E402  (benchmarks/memory.py)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", help="run directory with a checkpoint (it is continued)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    args = ap.parse_args()

    from parsph import simulation
    marks = {}
    make_solver = simulation.Solver

    def mark_then_make(*a, **k):
        marks["setup"] = status_kib("VmHWM")
        return make_solver(*a, **k)
    simulation.Solver = mark_then_make
    run = simulation.Run.restart(args.out, args.set, echo=False)
    run.run()
    end = status_kib("VmHWM")
    s = run.solver
    mib = 2 ** 20
    line = (f"rank {s.domain.rank}/{s.domain.size}: step {s.step_count}, set-up peak "
            f"{marks['setup'] / mib:.0f} MiB, restart peak {end / mib:.0f} MiB "
            f"(parsph from {Path(simulation.__file__).parent})")
    print_by_rank(s.domain, line)


if __name__ == "__main__":
    main()
