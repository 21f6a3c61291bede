"""Slabs against recursive coordinate bisection: per rank the owned and halo particles, the
neighbour ranks, messages and bytes per step (counts), checked against real MPI runs
(validate); and times per step on 1 and 2 ranks of this machine (timings).

    python benchmarks/scaling.py counts [--ranks 2 4 8 16 32]
    python benchmarks/scaling.py validate [--ranks 2 4 8] [--steps N]
    python benchmarks/scaling.py timings [--steps N] [--rounds R] [--dp 0.002] [--dp3d 0.03]

counts: for the 3-D SPHERIC Test 2 dam break (runs/dambreak3d.toml, dp 0.04 m, 43,656
particles) and 2-D SPHERIC Test 10 (runs/spheric10.toml, dp 2 mm, 26,396 particles) at
t = 0, each decomposition is cut by parsph.parallel.decomposition (the code the MPI domain
runs) for P ranks, and the halo traffic of a step follows from the refreshes a step makes
(counted on one rank, benchmarks/traffic.py): each refresh sends one message to every
neighbour rank, with every halo particle's refreshed fields. Prints, per case, method and
P: owned and halo particles per rank (mean and max), halo/owned, neighbour ranks (mean,
max), messages and kB per step of the busiest rank, and the work imbalance.

validate: the same figures measured on P real ranks (oversubscribed: counts, not timings)
for the 2-D case at dp 4 mm and the 3-D dam break at dp 0.08 m (10,424 particles): each rank's halo and neighbours after the first sort and its
messages and bytes over N steps, against the prediction; prints `match` or the difference.

timings: strong scaling 1 -> 2 ranks (and 1 rank x 2 numba threads) for SPHERIC Test 10
at dp, the developed 2-D dam break (~25,000 particles, continued from its state at
t = 0.3 s, a re-sort every few steps), and the 3-D dam break at dp3d; a weak pair (0.9 m
tank on 1 rank, 1.8 m on 2). Beside them, two independent one-rank runs at once (one per
core): their efficiency (one-rank time alone over the time of each when both run) is what
the machine's two cores give work that never communicates, the ceiling of the 2-rank
figure. The configurations of a case run alternated, R rounds, and the fastest run of
each counts. Prints ms per step, particle-steps/s per core, the parallel
efficiency against 1 rank, and the halo and sort time per step.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

COUNT_CASES = (("3-D SPHERIC Test 2 dam break", ROOT / "runs" / "dambreak3d.toml",
                ["particles.dp=0.04"]),
               ("2-D SPHERIC Test 10", ROOT / "runs" / "spheric10.toml",
                ["particles.dp=0.002"]))


def predicted(case, ranks, method, traffic):
    """Per-rank figures of `ranks` ranks by `method` at t = 0, with `traffic`
    (benchmarks/traffic.StepTraffic) for the messages and bytes of a step."""
    from traffic import initial_cells, layout
    grid, coords, work = initial_cells(case)
    blocks, lc = layout(grid, coords, work, ranks, method)
    peers = np.array([len(q) for q in lc.neighbours])
    return {"owned": lc.owned, "halo": lc.halo, "peers": peers,
            "messages": traffic.refreshes * peers,
            "bytes": traffic.halo_bytes * lc.sent, "imbalance": lc.imbalance,
            "neighbours": lc.neighbours}


def cmd_counts(args):
    from traffic import step_traffic

    from parsph.config import load_case
    print(f"{'case / method':38s} {'P':>4s} {'owned mean':>10s} {'max':>7s} {'halo mean':>9s} "
          f"{'max':>7s} {'halo/own':>8s} {'nbrs':>5s} {'max':>4s} {'msg/step':>8s} "
          f"{'kB/step':>8s} {'imbal':>6s}")
    for title, path, ov in COUNT_CASES:
        case = load_case(path, ov)
        tr = step_traffic(case, steps=10)
        print(f"# {title}: {tr.particles} particles; per step {tr.refreshes:g} halo "
              f"refreshes ({tr.halo_bytes:g} bytes per halo particle), {tr.reductions:g} "
              f"reductions, {tr.sorts:.2f} sorts (a halo rebuild sends {tr.row_bytes} bytes "
              f"per particle)", flush=True)
        for method in ("slabs", "rcb"):
            for P in args.ranks:
                try:
                    f = predicted(case, P, method, tr)
                except ValueError as e:
                    print(f"{title[:28] + ' / ' + method:38s} {P:4d} {e}")
                    continue
                print(f"{title[:28] + ' / ' + method:38s} {P:4d} {f['owned'].mean():10.0f} "
                      f"{f['owned'].max():7d} {f['halo'].mean():9.0f} {f['halo'].max():7d} "
                      f"{f['halo'].sum() / f['owned'].sum():8.3f} {f['peers'].mean():5.2f} "
                      f"{f['peers'].max():4d} {f['messages'].max():8.0f} "
                      f"{f['bytes'].max() / 1e3:8.1f} {f['imbalance']:6.3f}", flush=True)


VALIDATE_CASES = ((ROOT / "runs" / "spheric10.toml", ["particles.dp=0.004"]),
                  (ROOT / "runs" / "dambreak3d.toml", ["particles.dp=0.08"]))

VALIDATE_WORKER = r'''
import sys
import numpy as np
from parsph.config import load_case
from parsph.simulation import build_solver
steps = int(sys.argv[2])
s = build_solver(load_case(sys.argv[1], sys.argv[3:]))
d = s.domain
owned = int(d.owned_mask.sum())
row = (d.rank, owned, s.p.n - owned, ",".join(map(str, d.peers)))
m0, b0, sorts0 = d.messages_sent, d.bytes_sent, s.n_sorts
for _ in range(steps):
    s.step()
rows = d.allgather(row + (d.messages_sent - m0, d.bytes_sent - b0, s.n_sorts - sorts0))
if d.rank == 0:
    for r in rows:
        print("RANK", *r)
'''


def mpi_env(threads=1):
    return dict(os.environ, NUMBA_NUM_THREADS=str(threads), OMPI_ALLOW_RUN_AS_ROOT="1",
                OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMPI_MCA_rmaps_base_oversubscribe="1",
                OMPI_MCA_mpi_yield_when_idle="1")


def cmd_validate(args):
    from traffic import step_traffic

    from parsph.config import load_case
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as f:
        f.write(VALIDATE_WORKER)
    ok = True
    for path, ov in VALIDATE_CASES:
        tr = step_traffic(load_case(path, ov), steps=args.steps)
        print(f"# {path.name} {' '.join(ov)}", flush=True)
        for method, P in [(m, P) for m in ("slabs", "rcb") for P in args.ranks]:
            sets = ov + [f'parallel.decomposition="{method}"']
            cmd = ["mpiexec", "-n", str(P), sys.executable, "-m", "mpi4py", f.name, str(path),
                   str(args.steps)] + sets
            out = subprocess.run(cmd, capture_output=True, text=True, env=mpi_env())
            rows = [x.split()[1:] for x in out.stdout.splitlines() if x.startswith("RANK")]
            if len(rows) != P:
                raise SystemExit(out.stdout[-2000:] + out.stderr[-2000:])
            want = predicted(load_case(path, sets), P, method, tr)
            for r, n_owned, n_halo, peers, msgs, nbytes, sorts in rows:
                r = int(r)
                got_peers = [int(q) for q in peers.split(",") if q]
                same = (int(n_owned) == want["owned"][r] and int(n_halo) == want["halo"][r]
                        and got_peers == want["neighbours"][r])
                per_step_msgs = int(msgs) / args.steps
                per_step_bytes = int(nbytes) / args.steps
                traffic_same = (abs(per_step_msgs - want["messages"][r]) < 1e-9
                                and abs(per_step_bytes - want["bytes"][r])
                                <= 1e-3 * max(want["bytes"][r], 1))
                verdict = "match" if same and traffic_same and sorts == "0" else "DIFFERS"
                ok &= verdict == "match"
                print(f"{method:5s} P={P} rank {r}: owned {n_owned} ({want['owned'][r]}), "
                      f"halo {n_halo} ({want['halo'][r]}), neighbours {got_peers} "
                      f"({want['neighbours'][r]}), messages/step {per_step_msgs:g} "
                      f"({want['messages'][r]:g}), bytes/step {per_step_bytes:.0f} "
                      f"({want['bytes'][r]:.0f}), sorts {sorts}: {verdict}", flush=True)
    print("validate: every rank matches the prediction" if ok else
          "validate: some ranks differ (above)")
    return 0 if ok else 1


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


def run(nranks, threads, case, steps, overrides, copies=1):
    """(particles, s per step, refresh s, sort s, re-cuts, sorts per step) of `steps` steps
    on nranks ranks x threads numba threads. copies = 2: two independent one-rank runs at
    once, one pinned to each core, and the slower one's figures (what this machine's two
    cores give two jobs that never communicate: the ceiling of any 2-rank efficiency)."""
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as f:
        f.write(WORKER)
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads), OMPI_ALLOW_RUN_AS_ROOT="1",
               OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMPI_MCA_rmaps_base_oversubscribe="1")
    cmd = [sys.executable, f.name, str(case), str(steps)] + overrides
    if nranks > 1:
        cmd = ["mpiexec", "-n", str(nranks), "--bind-to", "core", sys.executable, "-m",
               "mpi4py"] + cmd[1:]
    cmds = [cmd] if copies == 1 else [["taskset", "-c", str(k)] + cmd for k in range(copies)]
    procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env=env) for c in cmds]
    results = []
    for proc in procs:
        stdout, stderr = proc.communicate(timeout=3600)
        line = next((x for x in stdout.splitlines() if x.startswith("RESULT")), None)
        if line is None:
            raise SystemExit(stdout[-2000:] + stderr[-2000:])
        n, step_s, refresh_s, sort_s, recuts, sorts = line.split()[1:]
        results.append((int(n), float(step_s), float(refresh_s), float(sort_s), int(recuts),
                        float(sorts)))
    return max(results, key=lambda r: r[1])



def fastest(rounds, runs):
    """{key: the fastest of `rounds` results of run(*runs[key])}, the runs alternated in
    each round (this machine's speed drifts by tens of per cent within minutes)."""
    best = {}
    for _ in range(rounds):
        for key, run_args in runs.items():
            result = run(*run_args)
            if key not in best or result[1] < best[key][1]:
                best[key] = result
    return best


def cmd_timings(args):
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
                         (f"dambreak dp={args.dambreak_dp:g} t=0.3", developed, []),
                         (f"dambreak3d dp={args.dp3d:g}", ROOT / "runs" / "dambreak3d.toml",
                          [f"particles.dp={args.dp3d}"])):
        configurations = (("1 rank x 1 thread", 1, 1, 1), ("2 ranks x 1 thread", 2, 1, 1),
                          ("1 rank x 2 threads", 1, 2, 1),
                          ("2 one-rank runs at once", 1, 1, 2))
        best = fastest(args.rounds, {label: (nr, th, c, args.steps, ov, copies)
                                     for label, nr, th, copies in configurations})
        one = best[configurations[0][0]][1]
        for label, nr, th, copies in configurations:
            n, st, rf, so, _, sorts = best[label]
            cores = nr * th
            # two separate runs: each did the one-rank work, so t1 / t is the efficiency
            eff = one / st if copies > 1 else one / (st * cores)
            print(f"{'strong ' + title + ': ' + label:40s} {n:9d} {st * 1e3:8.2f} "
                  f"{n / st / cores:15.4g} {eff:5.2f} {rf * 1e3:8.2f} {so * 1e3:8.2f} "
                  f"{sorts:10.2f}", flush=True)
    # weak: the same particles per rank, 1 rank with the 0.9 m tank against 2 ranks with a
    # tank twice as long (1.8 m) at the same dp
    weak = fastest(args.rounds, {1: (1, 1, case, args.steps, base),
                                 2: (2, 1, case, args.steps, base + ["tank.length=1.8"])})
    n1, st1, *_ = weak[1]
    n2, st2, rf, so, _, sorts = weak[2]
    print(f"{'weak: 1 rank, 0.9 m tank':40s} {n1:9d} {st1 * 1e3:8.2f} {n1 / st1:15.4g}")
    print(f"{'weak: 2 ranks, 1.8 m tank':40s} {n2:9d} {st2 * 1e3:8.2f} {n2 / st2 / 2:15.4g} "
          f"{st1 / st2 * (n2 / 2) / n1:5.2f} {rf * 1e3:8.2f} {so * 1e3:8.2f} {sorts:10.2f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    c = sub.add_parser("counts", help="owned/halo particles, neighbours, traffic per rank")
    c.add_argument("--ranks", type=int, nargs="+", default=[2, 4, 8, 16, 32])
    v = sub.add_parser("validate", help="the counts against real MPI runs")
    v.add_argument("--ranks", type=int, nargs="+", default=[2, 4, 8])
    v.add_argument("--steps", type=int, default=20)
    t = sub.add_parser("timings", help="1 and 2 ranks on this machine")
    t.add_argument("--steps", type=int, default=200)
    t.add_argument("--rounds", type=int, default=3,
                   help="alternated rounds of the configurations; the fastest run of each "
                        "is kept (this machine's speed drifts by tens of per cent)")
    t.add_argument("--dp", type=float, default=0.002)
    t.add_argument("--dambreak-dp", type=float, default=0.01,
                   help="dam-break resolution (0.01 m: ~25,000 particles)")
    t.add_argument("--dp3d", type=float, default=0.03,
                   help="3-D dam break resolution (0.03 m: ~80,000 particles)")
    args = ap.parse_args()
    return {"counts": cmd_counts, "validate": cmd_validate, "timings": cmd_timings}[
        args.command](args)


if __name__ == "__main__":
    sys.exit(main())
