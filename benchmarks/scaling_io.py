"""Memory per rank at set-up, stepping and output, and the I/O time of snapshots and
checkpoints, at 1e8-1e9 particles on 1,024-4,096 ranks: the terms docs/scaling.md's model
adds for large runs.

    python benchmarks/scaling_io.py [--fs-bandwidth 50e9] [--rank-bandwidth 1e9]

The case is SPHERIC Test 2 (runs/dambreak3d.toml) at the spacing that gives each
particle count (counts exact, parsph.counting); the memory per rank is parsph.memory_model's
estimate (fitted on this machine, docs/performance.md) and, for the outputs, the rank's
share of the file times the factors measured on 4 ranks (tests/test_collective_output.py,
benchmarks/output_memory.py: a snapshot allocates 1.7 shares, final.h5 1.3, a checkpoint
copies its owned rows once). File sizes: 169 B a particle for a checkpoint or final.h5,
114 B for a snapshot (3-D; measured 1.23 GB and 828 MB at 7.26 M particles). The write
time of a collective file is its size over the smaller of the file system's aggregate
bandwidth and the ranks' (P x --rank-bandwidth), plus the gid-order exchange of a
snapshot (its bytes over the network's P x 12.5 GB/s / ranks-per-node, 32 ranks a node,
100 Gb/s links), against the step time of docs/scaling.md's weak-scaling rows (1.05 s a
step at 1e5 particles a rank, proportional to the particles a rank owns).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from parsph.config import load_case
from parsph.counting import count_particles
from parsph.memory_model import estimate

ROOT = Path(__file__).resolve().parent.parent
CHECKPOINT_B, SNAPSHOT_B = 169, 114          # bytes per particle (3-D)
SNAPSHOT_COPIES, FINAL_COPIES = 1.7, 1.3     # shares a rank allocates while writing
STEP_S_PER_PARTICLE = 1.05 / 1e5             # s per owned particle a step (weak rows)
RANKS_PER_NODE, LINK_BYTES_S = 32, 12.5e9


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fs-bandwidth", type=float, default=50e9, help="aggregate B/s")
    ap.add_argument("--rank-bandwidth", type=float, default=1e9, help="B/s a rank writes")
    args = ap.parse_args()
    plain = load_case(ROOT / "runs" / "dambreak3d.toml")
    base, dp0 = count_particles(plain).total, plain.particles.dp
    print(f"# file system {args.fs_bandwidth / 1e9:g} GB/s aggregate, "
          f"{args.rank_bandwidth / 1e9:g} GB/s a rank; GiB per rank; seconds")
    print("| N | P | set-up | stepping | snapshot | checkpoint | step | snapshot write | "
          "checkpoint write | checkpoint / step |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    gib = 2 ** 30
    for target in (1e8, 1e9):
        dp, total = dp0, base
        for _ in range(6):      # walls grow as dp^-2, the fluid as dp^-3: iterate
            dp *= (total / target) ** (1 / 3)
            case = load_case(ROOT / "runs" / "dambreak3d.toml", [f"particles.dp={dp!r}"])
            counts = count_particles(case)
            total = counts.total
        for ranks in (1024, 4096):
            est = estimate(case, counts, ranks)
            share = counts.total / ranks
            snap_mem = est.stepping + SNAPSHOT_COPIES * SNAPSHOT_B * share
            ckpt_mem = est.stepping + CHECKPOINT_B * share
            write_bw = min(args.fs_bandwidth, ranks * args.rank_bandwidth)
            network = ranks / RANKS_PER_NODE * LINK_BYTES_S
            snap_t = counts.total * SNAPSHOT_B * (1 / write_bw + 1 / network)
            ckpt_t = counts.total * CHECKPOINT_B / write_bw
            step = STEP_S_PER_PARTICLE * est.n_share
            print(f"| {counts.total:.3g} | {ranks} | {est.setup / gib:.2f} | "
                  f"{est.stepping / gib:.2f} | {snap_mem / gib:.2f} | {ckpt_mem / gib:.2f} | "
                  f"{step:.2f} | {snap_t:.2f} | {ckpt_t:.2f} | {ckpt_t / step:.2f} |")


if __name__ == "__main__":
    main()
