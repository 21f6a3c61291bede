"""Strong and weak scaling on this machine (MPI ranks of one numba thread each, and one
rank with two numba threads for comparison), with the time spent in halo exchange and
re-cutting per step.

    python benchmarks/scaling.py [--steps N] [--dp 0.002]

Strong: runs/spheric10.toml at dp (default 2 mm, ~30,000 particles) on 1 and 2 ranks,
and runs/dambreak.toml (~25,000 particles), whose fast flow needs a re-sort (migration,
halo rebuild, neighbour list) nearly every step, where SPHERIC Test 10 at rest needs few.
Weak: the 0.9 m tank on 1 rank against a 1.8 m tank (twice the particles) on 2 ranks.
Prints, per configuration, the time per step, particle-steps/s per core and the parallel
efficiency against 1 rank.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

WORKER = r'''
import sys, time
import numpy as np
from parsph.config import load_case
from parsph.simulation import build_solver
from parsph.parallel import world
steps = int(sys.argv[2])
if sys.argv[1].endswith(".toml"):
    s = build_solver(load_case(sys.argv[1], sys.argv[3:]))
else:   # a run directory: continue from its newest checkpoint (a developed flow)
    from parsph.parallel import make_domain
    from parsph.restart import case_from_checkpoint, newest_valid_checkpoint
    domain = make_domain()
    _, rows, attrs = newest_valid_checkpoint(sys.argv[1], domain, print)
    _, case = case_from_checkpoint(attrs, [], sys.argv[1])
    s = build_solver(case, domain, (rows, attrs))
dom = s.domain
comm_time = {"t": 0.0}
for name in ("refresh", "sort"):
    if hasattr(dom, name):
        f = getattr(dom, name)
        def timed(*a, _f=f, _n=name, **k):
            t = time.perf_counter(); r = _f(*a, **k); comm_time[_n] = comm_time.get(_n, 0.0) + time.perf_counter() - t; return r
        setattr(dom, name, timed)
s.step()
for k in list(comm_time): comm_time[k] = 0.0
sorts0 = s.n_sorts
t0 = time.perf_counter()
for _ in range(steps):
    s.step()
el = time.perf_counter() - t0
n = dom.allsum(int(s.p.kind[dom.owned(s.p)].size))
el = dom.allmax(el)
ref = dom.allmax(comm_time.get("refresh", 0.0))
srt = dom.allmax(comm_time.get("sort", 0.0))
if world()[0] == 0:
    print(f"RESULT {n} {el / steps:.6e} {ref / steps:.6e} {srt / steps:.6e} {dom.n_rebalances} "
          f"{(s.n_sorts - sorts0) / steps:.4f}")
'''


def run(nranks, threads, case, steps, overrides):
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as f:
        f.write(WORKER)
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads), OMPI_ALLOW_RUN_AS_ROOT="1",
               OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMPI_MCA_rmaps_base_oversubscribe="1")
    cmd = [sys.executable, f.name, str(case), str(steps)] + overrides
    if nranks > 1:
        cmd = ["mpiexec", "-n", str(nranks), "--bind-to", "core", sys.executable, "-m",
               "mpi4py"] + cmd[1:]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=3600)
    line = next((x for x in out.stdout.splitlines() if x.startswith("RESULT")), None)
    if line is None:
        raise SystemExit(out.stdout[-2000:] + out.stderr[-2000:])
    n, step_s, refresh_s, sort_s, recuts, sorts = line.split()[1:]
    return int(n), float(step_s), float(refresh_s), float(sort_s), int(recuts), float(sorts)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--dp", type=float, default=0.002)
    ap.add_argument("--dambreak-dp", type=float, default=0.01,
                    help="dam-break resolution (0.01 m: ~25,000 particles)")
    args = ap.parse_args()
    case = ROOT / "runs" / "spheric10.toml"
    base = [f"particles.dp={args.dp}"]
    print(f"{'configuration':40s} {'particles':>9s} {'ms/step':>8s} {'p-steps/s/core':>15s} "
          f"{'eff':>5s} {'halo ms':>8s} {'sort ms':>8s} {'sorts/step':>10s}")
    # the dam break at t = 0.3 s (restarted from a checkpoint made here) moves fast: a
    # re-sort every step or two, where SPHERIC Test 10 starting from rest needs almost none
    developed = ROOT / "benchmarks" / ".cache" / f"dambreak-{args.dambreak_dp:g}"
    if not list((developed / "checkpoints").glob("ckpt_*.h5")):
        print(f"(preparing the developed dam break in {developed}: 0.3 s on 2 ranks)",
              flush=True)
        env = dict(os.environ, NUMBA_NUM_THREADS="1", OMPI_ALLOW_RUN_AS_ROOT="1",
                   OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
        subprocess.run(["mpiexec", "-n", "2", sys.executable, "-m", "mpi4py", "-m",
                        "parsph.cli", "run", str(ROOT / "runs" / "dambreak.toml"), "-o",
                        str(developed), "--set", f"particles.dp={args.dambreak_dp}",
                        "--set", "time.t_end=0.3", "--set", "output.fields_every=0"],
                       check=True, env=env, capture_output=True)
    for title, c, ov in ((f"spheric10 dp={args.dp:g}", case, base),
                         (f"dambreak dp={args.dambreak_dp:g} t=0.3", developed, [])):
        one = None
        for label, nr, th in (("1 rank x 1 thread", 1, 1), ("2 ranks x 1 thread", 2, 1),
                              ("1 rank x 2 threads", 1, 2)):
            n, st, rf, so, _, sorts = run(nr, th, c, args.steps, ov)
            cores = nr * th
            one = one or st
            eff = one / (st * cores)
            print(f"{'strong ' + title + ': ' + label:40s} {n:9d} {st * 1e3:8.2f} "
                  f"{n / st / cores:15.4g} {eff:5.2f} {rf * 1e3:8.2f} {so * 1e3:8.2f} "
                  f"{sorts:10.2f}", flush=True)
    # weak: the same particles per rank, 1 rank with the 0.9 m tank against 2 ranks with a
    # tank twice as long (1.8 m) at the same dp
    n1, st1, *_ = run(1, 1, case, args.steps, base)
    n2, st2, rf, so, _, sorts = run(2, 1, case, args.steps, base + ["tank.length=1.8"])
    print(f"{'weak: 1 rank, 0.9 m tank':40s} {n1:9d} {st1 * 1e3:8.2f} {n1 / st1:15.4g}")
    print(f"{'weak: 2 ranks, 1.8 m tank':40s} {n2:9d} {st2 * 1e3:8.2f} {n2 / st2 / 2:15.4g} "
          f"{st1 / st2 * (n2 / 2) / n1:5.2f} {rf * 1e3:8.2f} {so * 1e3:8.2f} {sorts:10.2f}")


if __name__ == "__main__":
    main()
