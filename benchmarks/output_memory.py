"""Memory and time per rank of a run's end outputs: the last field snapshot and final.h5.

    python benchmarks/output_memory.py OUT [CASE.toml] --dp DP [--set k=v ...]
    NUMBA_NUM_THREADS=1 scripts/mpirun-graceful -n 2 python -m mpi4py \\
        benchmarks/output_memory.py OUT --dp 0.011

Runs CASE (default runs/dambreak3d.toml, at dp = 1.1 cm about 0.95e6 particles) for one
step into the new directory OUT, with no output but the end's: one time-series row, the
final snapshot and final.h5 (no checkpoint). For each of the two writes, on every rank:
the resident set before it (VmRSS), the high-water mark while it is written (VmHWM, reset
first through /proc/self/clear_refs) and what that adds to the resident set (less than
the write allocates when it reuses memory the step freed), the peak of what the write
allocates (tracemalloc, numpy arrays included), and its wall time (from a barrier to a
barrier: the slowest rank's). The snapshot is Run.write_snapshot;
final.h5 is from the start of Run.final_state to the end of the run (the write and the
last log line). The script only wraps parsph.simulation.Run: run from outside the
repository with PYTHONPATH set to another checkout, it measures that checkout's code.
One line per rank, MiB (2^20 B). Linux only (reads /proc/self/status).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import tracemalloc
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
from memory import print_by_rank, status_kib  # noqa: E402  (benchmarks/memory.py)
from setup_memory import reset_peak  # noqa: E402

QUIET = ["time.max_steps=1", "output.fields_every=0", "output.timeseries_every=1e9",
         "output.progress_every=1e9", "checkpoint.every_sim_time=0",
         "checkpoint.at_end=false"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", help="a new run directory")
    ap.add_argument("case", nargs="?", default=str(ROOT / "runs" / "dambreak3d.toml"))
    ap.add_argument("--dp", type=float, default=0.011, help="particle spacing [m]")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    args = ap.parse_args()

    from parsph import simulation
    from parsph.config import load_case
    marks = {}

    def start(run, what):
        run.solver.domain.barrier()
        marks[what] = [status_kib("VmRSS"), time.perf_counter()]
        reset_peak()
        tracemalloc.start()

    def stop(run, what):
        allocated = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        run.solver.domain.barrier()
        rss, t0 = marks[what]
        marks[what] = (rss, status_kib("VmHWM"), allocated, time.perf_counter() - t0)

    write_snapshot = simulation.Run.write_snapshot
    final_state = simulation.Run.final_state

    def measured_snapshot(run):
        start(run, "snapshot")
        write_snapshot(run)
        stop(run, "snapshot")

    def measured_final_state(run):
        start(run, "final.h5")
        return final_state(run)

    simulation.Run.write_snapshot = measured_snapshot
    simulation.Run.final_state = measured_final_state
    case = load_case(args.case, QUIET + args.set + [f"particles.dp={args.dp}"])
    run = simulation.Run(case, args.out, echo=False)
    run.run()
    stop(run, "final.h5")
    s = run.solver
    n = s.domain.allsum(int(s.p.kind[s.domain.owned(s.p)].size))
    mib = 2 ** 20
    parts = []
    for what, path in [("snapshot", Path(args.out) / "fields" / "fields_000000.h5"),
                       ("final.h5", Path(args.out) / "final.h5")]:
        rss, peak, allocated, seconds = marks[what]
        parts.append(f"{what} ({os.path.getsize(path) / mib:.0f} MiB): RSS {rss / mib:.0f}, "
                     f"peak {peak / mib:.0f} (+{(peak - rss) / mib:.0f}), allocated "
                     f"{allocated / mib:.0f} MiB, {seconds:.2f} s")
    line = (f"rank {s.domain.rank}/{s.domain.size}: {n} particles; " + "; ".join(parts)
            + f" (parsph from {Path(simulation.__file__).parent})")
    print_by_rank(s.domain, line)


if __name__ == "__main__":
    main()
