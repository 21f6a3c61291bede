"""Per-rank peak memory and time of every phase of a large run, on several rank counts:
the proof that no rank holds the whole case (docs/performance.md, "Large runs").

    python benchmarks/large.py [CASE.toml] --dp 0.005 --ranks 1 2 4 8 [--steps 1]

For each rank count P, one `mpirun -n P` job runs the phases of a run in order, each
rank resetting its high-water mark (/proc/self/clear_refs) before a phase and reading
VmHWM after it:

    set-up      Run(case): counts, checks, each rank builds 1/P of the initial particles,
                the first sort (cut, migration, halos, neighbour list), the first dt
    stepping    --steps steps
    snapshot    one field snapshot (OUT/fields/, collective parallel HDF5)
    checkpoint  one checkpoint (collective parallel HDF5)
    final       final.h5 (collective parallel HDF5)
and a second job on the same P ranks:
    restart     Run.restart(OUT): each rank reads its slice of the checkpoint, the first
                sort migrates the rows to their owners

Printed: one table row per P and phase with the largest and the smallest rank's peak
(MiB), the baseline (the resident set before the set-up: interpreter, numpy, h5py,
mpi4py), the largest rank's owned + halo particles, bytes per local particle above
the baseline, and the phase's wall time (rank 0, between barriers); then the file sizes.
The kernels come from numba's cache (run any case once after an install).

Linux only (reads /proc/self/status, writes /proc/self/clear_refs).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
from memory import status_kib as status_bytes  # noqa: E402  (benchmarks/memory.py)

PHASES = ("set-up", "stepping", "snapshot", "checkpoint", "final", "restart")


def reset_peak():
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")


def worker(args):
    """One rank of the measuring job: a JSON line per rank on stdout (rank 0 prints)."""
    from parsph.config import load_case
    from parsph.parallel import make_domain
    from parsph.simulation import Run

    domain = make_domain()
    out = Path(args.out)
    figures = {"baseline": status_bytes("VmRSS")}
    run = None

    def phase(name, action):
        domain.barrier()
        reset_peak()
        t0 = time.perf_counter()
        result = action()
        domain.barrier()
        figures[name] = (status_bytes("VmHWM"), time.perf_counter() - t0)
        return result

    if args.worker == "start":
        overrides = args.set + [f"particles.dp={args.dp}", "checkpoint.at_end=false",
                                "output.fields_every=1e9", "checkpoint.every_sim_time=1e9"]
        case = load_case(args.case, overrides)
        run = phase("set-up", lambda: Run(case, out, echo=False, overwrite=True,
                                          domain=domain))
        s = run.solver
        phase("stepping", lambda: [s.step() for _ in range(args.steps)])
        phase("snapshot", run.write_snapshot)
        run.fields_schedule.advance(s.time)     # (the final phase writes no other)
        phase("checkpoint", run.write_checkpoint)
        phase("final", lambda: run.run(t_end=s.time))
    else:
        run = phase("restart", lambda: Run.restart(out, echo=False))
        run.close()
    s = run.solver
    own = s.domain.owned(s.p)
    figures["local"] = int(s.p.n)
    figures["owned"] = int(len(s.p.kind[own]))
    figures["total"] = int(s.domain.allsum(figures["owned"]))
    rows = domain.allgather(figures)
    if domain.rank == 0:
        print(json.dumps(rows), flush=True)


def launch(args, ranks, which, out):
    cmd = [str(ROOT / "scripts" / "mpirun-graceful"), "-n", str(ranks), sys.executable,
           "-m", "mpi4py", __file__, args.case, "--dp", str(args.dp), "--steps",
           str(args.steps), "--worker", which, "--out", str(out)]
    for s in args.set:
        cmd += ["--set", s]
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if res.returncode != 0:
        sys.exit(f"{which} on {ranks} ranks failed:\n{res.stdout[-2000:]}{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", nargs="?", default=str(ROOT / "runs" / "dambreak3d.toml"))
    ap.add_argument("--dp", type=float, required=True)
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2, 4, 8])
    ap.add_argument("--steps", type=int, default=1)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--worker", choices=("start", "restart"), help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        return worker(args)
    mib = 2 ** 20
    print(f"# {Path(args.case).name} at particles.dp = {args.dp} m, {args.steps} step(s); "
          f"per-rank peak resident set (VmHWM) of each phase")
    print(f"{'P':>3} {'phase':<11} {'max MiB':>8} {'min MiB':>8} {'base MiB':>8} "
          f"{'local max':>10} {'B/local':>8} {'time s':>8}")
    for ranks in args.ranks:
        out = Path(tempfile.mkdtemp(prefix="parsph-large-")) / "run"
        try:
            rows = launch(args, ranks, "start", out)
            sizes = {name: max(f.stat().st_size for f in (out / sub).glob(pattern))
                     for name, sub, pattern in (("snapshot", "fields", "*.h5"),
                                                ("checkpoint", "checkpoints", "*.h5"),
                                                ("final", ".", "final.h5"))}
            rows_restart = launch(args, ranks, "restart", out)
        finally:
            shutil.rmtree(out.parent, ignore_errors=True)
        for name in PHASES:
            per_rank = rows_restart if name == "restart" else rows
            peaks = [r[name][0] for r in per_rank]
            big = max(range(ranks), key=lambda r: peaks[r])
            base = per_rank[big]["baseline"]
            local = per_rank[big]["local"]
            print(f"{ranks:>3} {name:<11} {max(peaks) / mib:>8.0f} {min(peaks) / mib:>8.0f} "
                  f"{base / mib:>8.0f} {local:>10} {(peaks[big] - base) / local:>8.0f} "
                  f"{per_rank[0][name][1]:>8.2f}")
        print(f"    N = {rows[0]['total']}; file sizes: "
              + ", ".join(f"{k} {v / 1e6:.1f} MB" for k, v in sizes.items()), flush=True)


if __name__ == "__main__":
    main()
