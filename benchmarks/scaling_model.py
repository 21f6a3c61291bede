"""A calibrated model of the time per step on P ranks, slabs against recursive coordinate
bisection, validated on this machine and extrapolated to 4,096 ranks.

    python benchmarks/scaling_model.py [--figure docs/scaling_model.png] [--no-validate]

Model, per step of the busiest rank (every figure per rank from the decomposition that
parsph.parallel.decomposition makes, the code the MPI domain runs):

    compute    = (owned + f_halo * halo) * t_particle
    exchange   = refreshes * neighbour_ranks * latency + refreshed bytes / bandwidth
                 + sorts * (halo * row_bytes) / bandwidth       (halo rebuilds)
    reductions = reductions * log2(P) * latency

t_particle is the one-rank step time per particle of the case, measured here (it is
particles x neighbours / the pair rate of every pass, the fluid interaction's included);
for the liquid cube, the time per fluid particle by the balancing's work units (3-D: a
fluid particle 23 units, a wall 1);
the refreshes, bytes per halo particle, reductions and sorts per step are counted on one
rank (benchmarks/traffic.py). Only owned particles have a neighbour list and are computed
(halo copies are overwritten by the owners' values at each refresh), so f_halo = 0 is the
code as it stands (a halo row still costs its share of the per-particle passes, the Tait
pressure, the wall placement, a few per cent of a particle's step, which the model
neglects); f_halo = 1 is the code before that, which computed its halo copies as well,
kept for comparison. Networks: 100 Gb/s with 1.5 us latency (an InfiniBand-class cluster), and this
machine's shared memory as measured by a ping-pong of two ranks here.

Validation (unless --no-validate): the 3-D dam break (43,656 particles) and the 2-D
SPHERIC Test 10 (dp 2 mm) on 2 ranks here, measured against predicted.

Predictions: a cube filled with liquid (the best case for balance: a real tank adds the
imbalance that benchmarks/scaling.py counts), cell = 3.15 dp as in the 3-D cases (h =
1.5 dp), at 1e7 and 1e8 particles: strong scaling from 64 ranks and weak scaling at 1e5
particles per rank, P = 64, 256, 1,024, 4,096.
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

CLUSTER = ("100 Gb/s, 1.5 us", 1.5e-6, 100e9 / 8)
RANKS = (64, 256, 1024, 4096)
SIZES = (1e7, 1e8)
WEAK_PER_RANK = 1e5

PINGPONG = r'''
import time
import numpy as np
from mpi4py import MPI
comm = MPI.COMM_WORLD
other = 1 - comm.rank
def pingpong(nbytes, reps):
    buf = np.zeros(max(nbytes, 1), np.uint8)
    comm.Barrier()
    t0 = time.perf_counter()
    for _ in range(reps):
        if comm.rank == 0:
            comm.Send(buf, dest=other); comm.Recv(buf, source=other)
        else:
            comm.Recv(buf, source=other); comm.Send(buf, dest=other)
    return (time.perf_counter() - t0) / (2 * reps)
pingpong(8, 100)
lat = min(pingpong(8, 2000) for _ in range(3))
big = 8 << 20
t_big = min(pingpong(big, 20) for _ in range(3))
if comm.rank == 0:
    print("NET", lat, big / (t_big - lat))
'''


@dataclass(frozen=True)
class Calibration:
    t_particle: float       # one-rank step time per particle [s]
    refreshes: float        # per step
    halo_bytes: float       # bytes per halo particle per step
    reductions: float       # per step
    sorts: float            # per step
    row_bytes: int          # bytes per particle in a halo rebuild


def calibrate(case, per="particle"):
    """Calibration from one-rank steps of `case`: t_particle the step time per particle
    (per="particle"), or per fluid particle by the work units the balancing uses
    (per="fluid": the step time over the case's work units, times a fluid particle's)."""
    from traffic import initial_cells, step_traffic

    from parsph.parallel.decomposition import PARTICLE_WORK
    tr = step_traffic(case, steps=20)
    t = tr.step_s / tr.particles
    if per == "fluid":
        grid, _, work = initial_cells(case)
        t = tr.step_s / int(work.sum()) * PARTICLE_WORK[grid.dim][0]
    return Calibration(t, tr.refreshes, tr.halo_bytes, tr.reductions, tr.sorts,
                       tr.row_bytes), tr


def step_time(cal, owned, halo, peers, ranks, net, f_halo=1.0):
    """(compute, exchange, reductions) [s] of one step of a rank with these counts."""
    _, latency, bandwidth = net
    compute = (owned + f_halo * halo) * cal.t_particle
    exchange = (cal.refreshes * peers * latency + cal.halo_bytes * halo / bandwidth
                + cal.sorts * halo * cal.row_bytes / bandwidth)
    reductions = cal.reductions * math.log2(ranks) * latency if ranks > 1 else 0.0
    return compute, exchange, reductions


def measure_network(env):
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as f:
        f.write(PINGPONG)
    out = subprocess.run(["mpiexec", "-n", "2", sys.executable, "-m", "mpi4py", f.name],
                         capture_output=True, text=True, env=env)
    line = next((x for x in out.stdout.splitlines() if x.startswith("NET")), None)
    if line is None:
        raise SystemExit(out.stdout[-2000:] + out.stderr[-2000:])
    lat, bw = map(float, line.split()[1:])
    return ("this machine, shared memory", lat, bw)


# ---- a cube filled with liquid, at any size ----------------------------------------------

def cube_layout(n_particles, ranks, method, cell_over_dp):
    """(per-rank owned, halo, neighbour ranks) of a liquid cube of n_particles on `ranks`
    ranks: the real bisection (parsph.parallel.decomposition) over uniform cells."""
    from parsph.parallel.decomposition import PARTICLE_WORK, bisect
    side = n_particles ** (1 / 3)
    cells = max(1, int(round(side / cell_over_dp)))
    per_cell = n_particles / cells ** 3
    counts = (cells, cells, cells)

    def layer_work(requests):
        return [np.full(int(hi[a] - lo[a]),
                        int(np.prod(hi - lo) // (hi[a] - lo[a])) * PARTICLE_WORK[3][0],
                        np.int64)
                for lo, hi, a in requests]
    blocks = bisect(counts, ranks, layer_work, method)
    size = blocks.hi - blocks.lo
    grown = np.minimum(blocks.hi + 1, cells) - np.maximum(blocks.lo - 1, 0)
    owned = np.prod(size, axis=1) * per_cell
    halo = (np.prod(grown, axis=1) - np.prod(size, axis=1)) * per_cell
    peers = np.array([len(blocks.neighbours(r, counts)) for r in range(ranks)])
    return owned, halo, peers


def busiest(cal, owned, halo, peers, ranks, net, f_halo):
    times = [sum(step_time(cal, o, h, q, ranks, net, f_halo)) for o, h, q in
             zip(owned, halo, peers)]
    k = int(np.argmax(times))
    return times[k], step_time(cal, owned[k], halo[k], peers[k], ranks, net, f_halo), k


def predictions(cal, cell_over_dp, net, f_halo):
    """Rows (kind, N, method, P, owned, halo/owned, peers, step ms, efficiency, shares)."""
    rows = []
    for method in ("slabs", "rcb"):
        for n in SIZES:     # strong, from 64 ranks
            base = None
            for P in RANKS:
                try:
                    o, h, q = cube_layout(n, P, method, cell_over_dp)
                except ValueError as e:
                    rows.append(("strong", n, method, P, None, str(e)))
                    continue
                t, parts, k = busiest(cal, o, h, q, P, net, f_halo)
                if base is None and P == RANKS[0]:
                    base = t * P
                eff = base / (t * P) if base else float("nan")
                rows.append(("strong", n, method, P, (o[k], h[k] / o[k], q[k], t, eff, parts)))
        one = cal.t_particle * WEAK_PER_RANK      # one rank, no halo
        for P in RANKS:     # weak, 1e5 per rank
            n = WEAK_PER_RANK * P
            try:
                o, h, q = cube_layout(n, P, method, cell_over_dp)
            except ValueError as e:
                rows.append(("weak", n, method, P, None, str(e)))
                continue
            t, parts, k = busiest(cal, o, h, q, P, net, f_halo)
            rows.append(("weak", n, method, P, (o[k], h[k] / o[k], q[k], t, one / t, parts)))
    return rows


def print_predictions(rows, title):
    print(f"\n## {title}")
    print(f"{'scaling':7s} {'N':>7s} {'method':6s} {'P':>5s} {'owned':>9s} {'halo/own':>8s} "
          f"{'nbrs':>4s} {'ms/step':>9s} {'eff':>6s} {'compute':>8s} {'exch':>7s} {'reduce':>7s}")
    for kind, n, method, P, fig, *why in rows:
        if fig is None:
            print(f"{kind:7s} {n:7.0e} {method:6s} {P:5d} —  {why[0]}")
            continue
        o, ho, q, t, eff, (c, e, r) = fig
        print(f"{kind:7s} {n:7.0e} {method:6s} {P:5d} {o:9.0f} {ho:8.3f} {q:4d} "
              f"{t * 1e3:9.2f} {eff:6.3f} {c / t:8.3f} {e / t:7.3f} {r / t:7.3f}")


def validate(cal2, cal3, case2, case3, net):
    """Measured 1- and 2-rank step times here against the model's."""
    from scaling import run
    from traffic import initial_cells, layout
    print("\n## validation on this machine (2 ranks, one numba thread each)")
    for title, cal, (path, ov) in (("3-D dam break", cal3, case3),
                                   ("2-D SPHERIC Test 10", cal2, case2)):
        from parsph.config import load_case
        grid, coords, work = initial_cells(load_case(path, ov))
        _, lc = layout(grid, coords, work, 2, "rcb")
        peers = [len(q) for q in lc.neighbours]
        t1 = run(1, 1, path, 100, ov)[1]
        n, t2, refresh_s, *_ = run(2, 1, path, 100, ov)
        for f_halo in (1.0, 0.0):
            pred = max(sum(step_time(cal, o, h, q, 2, net, f_halo))
                       for o, h, q in zip(lc.owned, lc.halo, peers))
            print(f"{title}: 1 rank {t1 * 1e3:.2f} ms (model {cal.t_particle * n * 1e3:.2f}), "
                  f"2 ranks {t2 * 1e3:.2f} ms measured, {pred * 1e3:.2f} ms predicted with "
                  f"f_halo = {f_halo:g} (ratio {t2 / pred:.3f}); halo {lc.halo.tolist()}, "
                  f"measured halo refresh {refresh_s * 1e3:.2f} ms/step", flush=True)


def figure(rows_by_net, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, kind in zip(axes, ("strong", "weak")):
        for (label, rows), style in zip(rows_by_net.items(), ("-", "--", ":", "-.")):
            for method, marker in (("rcb", "o"), ("slabs", "s")):
                for n in (SIZES if kind == "strong" else (None,)):
                    pts = [(P, fig[4]) for k, nn, m, P, fig, *_ in rows if k == kind and
                           m == method and fig is not None and (n is None or nn == n)]
                    if not pts:
                        continue
                    P, e = zip(*pts)
                    tag = f"{method}, {label}" + (f", N={n:.0e}" if n else "")
                    ax.plot(P, e, style, marker=marker, label=tag)
        ax.set_xscale("log", base=2)
        ax.set_xlabel("ranks P")
        ax.axhline(0.9, color="grey", lw=0.8)
        ax.set_title(f"{kind} scaling" + (" from 64 ranks" if kind == "strong"
                                          else f", {WEAK_PER_RANK:.0e} particles per rank"))
        ax.legend(fontsize=6)
    axes[0].set_ylabel("predicted parallel efficiency")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"\nfigure: {path}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figure", default=str(ROOT / "docs" / "scaling_model.png"))
    ap.add_argument("--no-validate", action="store_true")
    args = ap.parse_args()
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    from scaling import mpi_env

    from parsph.config import load_case
    from parsph.derivation import derive
    case3 = (ROOT / "runs" / "dambreak3d.toml", ["particles.dp=0.04"])
    case2 = (ROOT / "runs" / "spheric10.toml", ["particles.dp=0.002"])
    c3 = load_case(*case3)
    cal3, tr3 = calibrate(c3)
    cube, _ = calibrate(c3, per="fluid")     # the liquid cube: every particle fluid
    cal2, tr2 = calibrate(load_case(*case2))
    d3 = derive(c3)
    cell_over_dp = d3.cell_size / c3.particles.dp
    shm = measure_network(mpi_env())
    print(f"calibration (3-D dam break, {tr3.particles} particles, one rank): "
          f"t_particle = {cal3.t_particle * 1e6:.3f} us ({1 / cal3.t_particle:.3g} "
          f"particle-steps/s); per step {cal3.refreshes:g} refreshes, {cal3.halo_bytes:g} "
          f"bytes per halo particle, {cal3.reductions:g} reductions, {cal3.sorts:.3f} sorts; "
          f"cell = {cell_over_dp:.3f} dp; per fluid particle (work units) "
          f"{cube.t_particle * 1e6:.3f} us, used for the liquid cube")
    print(f"calibration (2-D SPHERIC Test 10, {tr2.particles} particles): t_particle = "
          f"{cal2.t_particle * 1e6:.3f} us")
    print(f"network: {CLUSTER[0]}; {shm[0]}: latency {shm[1] * 1e6:.2f} us, bandwidth "
          f"{shm[2] / 1e9:.2f} GB/s (ping-pong, 2 ranks)")
    if not args.no_validate:
        validate(cal2, cal3, case2, case3, shm)
    rows_by_net = {}
    for net in (CLUSTER, shm):
        for f_halo in (1.0, 0.0):
            rows = predictions(cube, cell_over_dp, net, f_halo)
            label = f"{net[0]}, f_halo={f_halo:g}"
            print_predictions(rows, f"3-D liquid cube, {label}")
            if net is CLUSTER:
                rows_by_net[f"f_halo={f_halo:g}"] = rows
    figure(rows_by_net, args.figure)


if __name__ == "__main__":
    main()
