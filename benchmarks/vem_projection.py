"""Does one VEM+ projection remove the divergence it is computed from?

    python benchmarks/vem_projection.py [--case circular|dambreak] [--dp 0.01] [--t 1.5]

Runs the case with δR-SPH-VEM+-HPDC, VEM+ solved to convergence (scheme.vem_plus_solver =
"cg", p_VEM-II alone), to time t; then, on that state, solves the paper's eq. 4 and applies
the velocity change of the projection, u' = u + dt a_II with a_II = -(1/rho) grad p_VEM-II,
in full (no cap), and measures the divergence again with the same operator. A projection
that works takes the divergence towards zero; the table gives rms <div u>' / rms <div u>
over the inner (category 3) and the surface particles (categories 1, 2, 4), for both
divergence operators (fluid neighbours only, the PPE source; fluid and walls, the
diagnostic) and both gradients (VEM's symmetric / TIC form; the L-corrected difference).
Also: the same velocity change scaled by s in (0.25, 0.5, 1, 2), to see whether a smaller
step would do better, and, for reference, VEM's own correction dt a_VEM(p_VEM).
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from parsph.config import load_case  # noqa: E402
from parsph.codes import FLUID, INNER  # noqa: E402
from parsph.simulation import build_solver  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CASES = {"circular": (ROOT / "runs" / "circular_tank.toml", 0.01, 1.5),
         "dambreak": (ROOT / "runs" / "dambreak.toml", 0.04, 0.7)}
BASE = ['scheme.divergence="vem+"', "scheme.hpdc=true", 'scheme.vem_plus_solver="cg"',
        'scheme.vem_plus_pressure="secondary"', "output.fields_every=0.0"]


def rms_by_category(s, values):
    p = s.p
    fluid = p.kind == FLUID
    inner = fluid & (p.cat == INNER)
    surface = fluid & np.isin(p.cat, (1, 2, 4))
    return (float(np.sqrt(np.mean(values[inner] ** 2))),
            float(np.sqrt(np.mean(values[surface] ** 2))))


def divergences(s):
    """(fluid-neighbour divergence, fluid-and-wall divergence) of the current velocities."""
    s.preinteraction()
    s.scheme_preinteraction(s.dt)        # <div u>^F (and a new p_VEM-II: not used here)
    return s.p.divu_fluid.copy(), s.p.divu.copy()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=sorted(CASES), default="circular")
    ap.add_argument("--dp", type=float)
    ap.add_argument("--t", type=float)
    args = ap.parse_args(argv)
    path, dp, t = CASES[args.case]
    dp, t = args.dp or dp, args.t or t
    case = load_case(path, [f"particles.dp={dp}", f"time.t_end={t}", *BASE])
    s = build_solver(case)
    while s.time < t:
        s.step()
    p = s.p
    fluid = p.kind == FLUID
    vel0 = p.vel.copy()
    div_f0, div_all0 = divergences(s)
    base = rms_by_category(s, div_f0), rms_by_category(s, div_all0)
    print(f"{args.case}, dp = {dp} m, t = {s.time:.4f} s, step {s.step_count}, dt = "
          f"{s.dt:.3e} s; CG iterations {s.ppe_iterations}, residual {s.ppe_residual:.1e}")
    print(f"rms <div u> before: fluid-only {base[0][0]:.5f} | {base[0][1]:.5f}, "
          f"fluid+walls {base[1][0]:.5f} | {base[1][1]:.5f} 1/s (inner | surface)")
    print("| correction | scale | fluid-only inner | fluid-only surface | fluid+walls inner "
          "| fluid+walls surface | max |dt a| [m/s] |")
    print("|---|---|---|---|---|---|---|")
    nb = s.cells()
    corrections = {}
    for name, pressure, corrected in (("VEM+ Morris, VEM gradient", "p_vem2", False),
                                      ("VEM+ Morris, corrected gradient", "p_vem2", True),
                                      ("VEM p_VEM, VEM gradient", "p_vem", False)):
        p.vel[:] = vel0
        divergences(s)                   # p_VEM-II and p_VEM of this state
        p.p_corr[:] = getattr(p, pressure)
        s.corrective_terms(True, p.p_corr, corrected, False, s.dt)
        corrections[name] = s.dt * p.acc_vem.copy()
    # the nested operator -D(G p / rho) with its own gradient (scheme.vem_plus_laplacian)
    p.vel[:] = vel0
    s.nested = s.vem2_source_all = True
    divergences(s)
    corrections["VEM+ nested, its gradient"] = s.dt * p.acc_vem2.copy()
    print(f"nested solve: {s.ppe_iterations} iterations, residual {s.ppe_residual:.1e}")
    for name, du in corrections.items():
        for scale in (0.25, 0.5, 1.0, 2.0):
            p.vel[:] = vel0
            p.vel[fluid] += scale * du[fluid]
            div_f, div_all = divergences(s)
            a, b = rms_by_category(s, div_f), rms_by_category(s, div_all)
            cells = [a[0] / base[0][0], a[1] / base[0][1], b[0] / base[1][0],
                     b[1] / base[1][1]]
            print(f"| {name} | {scale:g} | " + " | ".join(f"{c:.3f}" for c in cells)
                  + f" | {scale * np.abs(du[fluid]).max():.2e} |", flush=True)


if __name__ == "__main__":
    main()
