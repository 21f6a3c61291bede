"""Throughput of one rank, for δR-SPH, for all schemes on (VEM+ by one Jacobi sweep and by
conjugate gradients) and for VEM+-HPDC by conjugate gradients: full symplectic steps and
the main fluid interaction.

    NUMBA_NUM_THREADS=1 python benchmarks/throughput.py [CASE.toml] [--steps N] [--set k=v]
                                                        [--case3d CASE3D.toml] [--only3d]

Prints particle-steps/s per core for the full step and pair evaluations/s per core for
the fluid interaction (the pass that dominates the step), for the 2-D case and then, as
"3-D ...", for the 3-D dam break (δR-SPH). Numba compilation (or loading
from the cache) is timed separately and excluded from both figures.
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numba

from parsph.config import load_case
from parsph.codes import FLUID, WALL
from parsph.schemes import scheme_label
from parsph.simulation import build_solver

ROOT = Path(__file__).resolve().parent.parent


def pairs_in_support(s):
    """Fluid-particle pairs the fluid interaction evaluates: fluid or wall neighbours
    within 2h (from the neighbour list, any dimension)."""
    p = s.p
    return _count(p.pos, p.kind, *s.cells()[:2], s.kc.support2)


@numba.njit(cache=True)
def _count(pos, kind, nb_start, nb_index, support2):
    total = 0
    for i in range(pos.shape[0]):
        if kind[i] != FLUID:
            continue
        for k in range(nb_start[i], nb_start[i + 1]):
            j = nb_index[k]
            if kind[j] != FLUID and kind[j] != WALL:
                continue
            r2 = 0.0
            for c in range(pos.shape[1]):
                r2 += (pos[i, c] - pos[j, c]) ** 2
            if r2 <= support2 and r2 >= 1e-18:
                total += 1
    return total


ALL_ON = ['scheme.divergence="vem+"', "scheme.hpdc=true", "scheme.vcs=true",
          'scheme.shifting="ops"']
CONVERGED = ['scheme.vem_plus_solver="cg"']
# δR-SPH first: the others are reported relative to it
VARIANTS = {"δR-SPH": [], "all schemes": ALL_ON,
            "all schemes, VEM+ solved by CG": ALL_ON + CONVERGED,
            "VEM+-HPDC solved by CG": ['scheme.divergence="vem+"', "scheme.hpdc=true",
                                        *CONVERGED]}


def measure(case_path, overrides, steps):
    """(case, full-step seconds per step, particles, fluid particles, pair evaluations/s,
    pairs, set-up + compile seconds, CG iterations per step)."""
    case = load_case(case_path, overrides)
    t0 = time.perf_counter()
    s = build_solver(case)
    s.step()
    compile_s = time.perf_counter() - t0
    iterations0 = s.ppe_iterations_total
    t0 = time.perf_counter()
    for _ in range(steps):
        s.step()
    step_s = (time.perf_counter() - t0) / steps
    cg_per_step = (s.ppe_iterations_total - iterations0) / steps
    n = s.p.n
    n_fluid = int((s.p.kind == FLUID).sum())

    pairs = pairs_in_support(s)
    reps = max(10, steps // 4)
    s.stage_interaction()
    t0 = time.perf_counter()
    for _ in range(reps):
        s.stage_interaction()
    inter_s = time.perf_counter() - t0
    # stage_interaction = Tait pressure + dummy walls + fluid interaction + dt reduction:
    # time the parts that are not the pair loop and subtract them
    p = s.p
    t0 = time.perf_counter()
    for _ in range(reps):
        s.wall_pressure(p.rho, p.press)
        s.cfl_dt()
    other_s = time.perf_counter() - t0
    pair_rate = pairs * reps / max(inter_s - other_s, 1e-12)
    return case, step_s, n, n_fluid, pair_rate, pairs, compile_s, cg_per_step


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", nargs="?", default=str(ROOT / "runs" / "spheric10.toml"))
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--case3d", default=str(ROOT / "runs" / "dambreak3d.toml"),
                    help="the 3-D case (default: the SPHERIC Test 2 dam break, ~44,000 "
                    "particles); 'none' to skip it")
    ap.add_argument("--steps3d", type=int, default=60)
    ap.add_argument("--only3d", action="store_true", help="measure the 3-D case only")
    args = ap.parse_args()
    threads = numba.get_num_threads()
    print(f"numba threads: {threads}  steps per variant: {args.steps}")
    base_step = None
    for name, extra in ({} if args.only3d else VARIANTS).items():
        case, step_s, n, n_fluid, pair_rate, pairs, compile_s, cg_per_step = measure(
            args.case, args.set + extra, args.steps)
        print(f"\n[{scheme_label(case)}, {name}] {case.case.name}: {n} particles ({n_fluid} "
              f"fluid), {pairs / n_fluid:.1f} neighbours per fluid particle")
        if case.scheme.divergence == "vem+" and case.scheme.vem_plus_solver == "cg":
            print(f"conjugate-gradient iterations per step: {cg_per_step:.1f}")
        print(f"compile/cache load + set-up + first step: {compile_s:.2f} s (excluded)")
        print(f"full step: {step_s * 1e3:.2f} ms")
        print(f"particle-steps/s per core: {n / step_s / threads:.4g}")
        print(f"fluid-particle-steps/s per core: {n_fluid / step_s / threads:.4g}")
        print(f"pair evaluations/s per core: {pair_rate / threads:.4g}")
        if base_step is None:
            base_step = step_s
        else:
            print(f"cost relative to δR-SPH: {step_s / base_step:.2f} x")
    if args.case3d != "none":
        case, step_s, n, n_fluid, pair_rate, pairs, compile_s, _ = measure(
            args.case3d, [], args.steps3d)
        print(f"\n[3-D, {scheme_label(case)}] {case.case.name}: {n} particles ({n_fluid} "
              f"fluid), {pairs / n_fluid:.1f} neighbours per fluid particle (h = "
              f"{case.particles.hdp:g} dp)")
        print(f"compile/cache load + set-up + first step: {compile_s:.2f} s (excluded)")
        print(f"full step: {step_s * 1e3:.2f} ms")
        print(f"3-D particle-steps/s per core: {n / step_s / threads:.4g}")
        print(f"3-D pair evaluations/s per core: {pair_rate / threads:.4g}")
    if os.environ.get("NUMBA_NUM_THREADS") != "1":
        print("note: set NUMBA_NUM_THREADS=1 for the per-core reference figures")


if __name__ == "__main__":
    main()
