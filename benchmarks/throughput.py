"""Throughput of one rank: full symplectic steps and the main fluid interaction.

    NUMBA_NUM_THREADS=1 python benchmarks/throughput.py [CASE.toml] [--steps N] [--set k=v]

Prints particle-steps/s per core for the full step and pair evaluations/s per core for
the fluid interaction (the pass that dominates the step). Numba compilation (or loading
from the cache) is timed separately and excluded from both figures.
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numba
import numpy as np

from parsph.config import load_case
from parsph.kernels import FLUID, WALL
from parsph.simulation import build_solver

ROOT = Path(__file__).resolve().parent.parent


def pairs_in_support(s):
    p = s.p
    cs = s.domain.cell_start
    g = s.grid
    return _count(p.pos, p.kind, p.cell_x, p.cell_z, cs, g.ncx, g.ncz, s.support2)


@numba.njit(cache=True)
def _count(pos, kind, cell_x, cell_z, cell_start, ncx, ncz, support2):
    total = 0
    for i in range(pos.shape[0]):
        if kind[i] != FLUID:
            continue
        cx = cell_x[i]
        cz = cell_z[i]
        for row in range(max(cz - 1, 0), min(cz + 2, ncz)):
            lo = cx - 1 if cx > 0 else 0
            hi = cx + 1 if cx < ncx - 1 else ncx - 1
            for j in range(cell_start[row * ncx + lo], cell_start[row * ncx + hi + 1]):
                if kind[j] != FLUID and kind[j] != WALL:
                    continue
                dx = pos[i, 0] - pos[j, 0]
                dz = pos[i, 1] - pos[j, 1]
                r2 = dx * dx + dz * dz
                if r2 <= support2 and r2 >= 1e-18:
                    total += 1
    return total


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", nargs="?", default=str(ROOT / "runs" / "spheric10.toml"))
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args()
    threads = numba.get_num_threads()
    case = load_case(args.case, args.set)

    t0 = time.perf_counter()
    s = build_solver(case)
    s.step()
    compile_s = time.perf_counter() - t0
    n = s.p.n
    n_fluid = int((s.p.kind == FLUID).sum())

    t0 = time.perf_counter()
    for _ in range(args.steps):
        s.step()
    step_s = time.perf_counter() - t0

    pairs = pairs_in_support(s)
    reps = max(10, args.steps // 4)
    s.stage_interaction()
    t0 = time.perf_counter()
    for _ in range(reps):
        s.stage_interaction()
    inter_s = time.perf_counter() - t0
    # stage_interaction = Tait pressure + dummy walls + fluid interaction + dt reduction;
    # time the parts that are not the pair loop and subtract them
    p, d, ph = s.p, s.d, case.physics
    from parsph.kernels.eos import tait_pressure
    from parsph.kernels.fluid import dummy_wall_pressure
    t0 = time.perf_counter()
    for _ in range(reps):
        tait_pressure(p.rho, ph.rho0, d.B, ph.gamma, p.press)
        dummy_wall_pressure(p.pos, p.rho, p.press, p.kind, p.wall_acc, *s.cells(), s.inv_h,
                            s.w_a, s.support2, s.gx, s.gz, ph.rho0, d.B, 1.0 / ph.gamma)
        s.cfl_dt()
    other_s = time.perf_counter() - t0
    pair_s = max(inter_s - other_s, 1e-12)

    print(f"case: {case.case.name}  particles: {n} ({n_fluid} fluid)  "
          f"numba threads: {threads}  steps: {args.steps}")
    print(f"compile/cache load + set-up + first step: {compile_s:.2f} s (excluded)")
    print(f"full step: {step_s / args.steps * 1e3:.2f} ms")
    print(f"particle-steps/s per core: {n * args.steps / step_s / threads:.4g}")
    print(f"fluid-particle-steps/s per core: {n_fluid * args.steps / step_s / threads:.4g}")
    print(f"fluid interaction: {pair_s / reps * 1e3:.2f} ms, {pairs} pairs "
          f"({pairs / n_fluid:.1f} per fluid particle)")
    print(f"pair evaluations/s per core: {pairs * reps / pair_s / threads:.4g}")
    if os.environ.get("NUMBA_NUM_THREADS") != "1":
        print("note: set NUMBA_NUM_THREADS=1 for the per-core reference figures")


if __name__ == "__main__":
    main()
