"""The VEM / VEM+ design experiment: how much each divergence scheme, and each
design choice of VEM+ left open by docs/theory.md §12, lowers the velocity divergence of the
inner particles (category 3) and of the free-surface / wall-vicinity particles
(categories 1, 2, 4), against δR-SPH.

    python benchmarks/vem_variants.py circular [--dp 0.01] [--t-end 2]
    python benchmarks/vem_variants.py dambreak [--dp 0.04] [--t-end 1.5]
    ... [--variants "δR-SPH,VEM-HPDC,VEM+-HPDC"]

Variants: "VEM+ F+B" takes the PPE source from the fluid-and-wall divergence
(scheme.vem_plus_source = "all"), "cat4-solved" solves the wall-vicinity particles instead
of holding p_VEM-II = 0 there (vem_plus_wall_vicinity = "solve"), "A" is docs/theory.md §12
option A (vem_plus_diagonal = "none"), "no-cap" sets vem_threshold = 0, "secondary-only"
accelerates with p_VEM-II alone (vem_plus_pressure = "secondary"); "cg" solves the paper's
eq. 4 to convergence each step (vem_plus_solver = "cg", docs/theory.md §12) instead of one
Jacobi sweep, and its rows give the mean conjugate-gradient iterations per step.

Prints one Markdown row per variant: the mean of divu_rms_inner and divu_rms_surface
over time windows (circular: the second half of the run, after the start-up transient;
dam break: 0-0.5 s collapse, 0.5-1.0 s impact on the far wall, 1.0 s to the end), and for
VEM+ variants how p_VEM-II compares with p_VEM-I over the inner particles at the last step
(least-squares ratio and correlation).
Each run is a real parsph run in a temporary directory; about 30 s (circular tank,
dp = 0.01, 2 s) or 90 s (dam break, dp = 0.04, 1.5 s) each on one idle core.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

# runs of ~750 particles gain nothing from threads; one thread unless the caller says
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from parsph.analysis import open_run  # noqa: E402
from parsph.config import load_case  # noqa: E402
from parsph.schema import CaseError  # noqa: E402
from parsph.integrator import RunStopped  # noqa: E402
from parsph.codes import FLUID, INNER  # noqa: E402
from parsph.simulation import Run  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CASES = {"circular": (ROOT / "runs" / "circular_tank.toml", 0.01, 2.0),
         "dambreak": (ROOT / "runs" / "dambreak.toml", 0.04, 1.5)}

HPDC = ["scheme.hpdc=true"]
VEMP = ['scheme.divergence="vem+"', *HPDC]
CG = ['scheme.vem_plus_solver="cg"']
NESTED = [*CG, 'scheme.vem_plus_laplacian="nested"']
VARIANTS = {
    "δR-SPH": [],
    "HPDC": HPDC,
    "VEM-HPDC": ['scheme.divergence="vem"', *HPDC],
    "VEM-HPDC no-cap": ['scheme.divergence="vem"', *HPDC, "scheme.vem_threshold=0"],
    "VEM+-HPDC": VEMP,
    "VEM+-HPDC no-cap": [*VEMP, "scheme.vem_threshold=0"],
    "VEM+ F+B": [*VEMP, 'scheme.vem_plus_source="all"'],
    "VEM+ cat4-solved": [*VEMP, 'scheme.vem_plus_wall_vicinity="solve"'],
    "VEM+ F+B cat4-solved": [*VEMP, 'scheme.vem_plus_source="all"',
                             'scheme.vem_plus_wall_vicinity="solve"'],
    "VEM+ A": [*VEMP, 'scheme.vem_plus_diagonal="none"'],
    "VEM+ A no-cap": [*VEMP, 'scheme.vem_plus_diagonal="none"', "scheme.vem_threshold=0"],
    "VEM+ A F+B cat4-solved": [*VEMP, 'scheme.vem_plus_diagonal="none"',
                               'scheme.vem_plus_source="all"',
                               'scheme.vem_plus_wall_vicinity="solve"'],
    "VEM+ secondary-only": [*VEMP, 'scheme.vem_plus_pressure="secondary"'],
    # the paper's eq. 4 solved to convergence (vem_plus_solver = "cg"), p = p_VEM + p_VEM-II
    # or p_VEM-II alone, with and without the 5 % cap
    "VEM+ cg": [*VEMP, *CG],
    "VEM+ cg no-cap": [*VEMP, *CG, "scheme.vem_threshold=0"],
    "VEM+ cg secondary": [*VEMP, *CG, 'scheme.vem_plus_pressure="secondary"'],
    "VEM+ cg secondary no-cap": [*VEMP, *CG, 'scheme.vem_plus_pressure="secondary"',
                                 "scheme.vem_threshold=0"],
    "VEM+ cg F+B cat4-solved": [*VEMP, *CG, 'scheme.vem_plus_source="all"',
                                'scheme.vem_plus_wall_vicinity="solve"'],
    "VEM+ cg corrected": [*VEMP, *CG, 'scheme.vem_plus_gradient="corrected"'],
    "VEM+ cg corrected no-cap": [*VEMP, *CG, 'scheme.vem_plus_gradient="corrected"',
                                 "scheme.vem_threshold=0"],
    "VEM+ cg corrected secondary": [*VEMP, *CG, 'scheme.vem_plus_gradient="corrected"',
                                    'scheme.vem_plus_pressure="secondary"'],
    "VEM+ cg corrected F+B cat4-solved": [*VEMP, *CG, 'scheme.vem_plus_gradient="corrected"',
                                          'scheme.vem_plus_source="all"',
                                          'scheme.vem_plus_wall_vicinity="solve"'],
    # eq. 4 with parsph's own divergence of its gradient (vem_plus_laplacian = "nested"):
    # a converged, uncapped solve removes the fluid-and-wall divergence of the unknowns
    "VEM+ nested": [*VEMP, *NESTED],
    "VEM+ nested no-cap": [*VEMP, *NESTED, "scheme.vem_threshold=0"],
    "VEM+ nested secondary": [*VEMP, *NESTED, 'scheme.vem_plus_pressure="secondary"'],
    "VEM+ nested secondary no-cap": [*VEMP, *NESTED, 'scheme.vem_plus_pressure="secondary"',
                                     "scheme.vem_threshold=0"],
    "VEM+ nested secondary no-cap cat4-solved": [*VEMP, *NESTED,
                                                 'scheme.vem_plus_pressure="secondary"',
                                                 "scheme.vem_threshold=0",
                                                 'scheme.vem_plus_wall_vicinity="solve"'],
}


def windows(case_name, t_end):
    """[(label, rows(t) -> mask)] of the averaging windows. The circular tank's is the
    second half of the rows, t >= t[-1] / 2, exactly as in tests/test_schemes.py."""
    if case_name == "circular":
        return [(f"{0.5 * t_end:g}-{t_end:g} s", lambda t: t >= 0.5 * t[-1])]
    return [(f"{lo:g}-{hi:g} s", lambda t, lo=lo, hi=hi: (t >= lo) & (t <= hi))
            for lo, hi in ((0.0, 0.5), (0.5, 1.0), (1.0, t_end))]


def secondary_against_primary(solver):
    """(least-squares ratio p_VEM-II / p_VEM-I, their correlation) over the inner fluid
    particles (category 3) of the last step: how far VEM+'s second pressure is just a
    rescaled copy of VEM's (docs/theory.md §12, option B)."""
    p = solver.p
    own = solver.domain.owned(p)
    inner = (p.kind[own] == FLUID) & (p.cat[own] == INNER)
    a, b = p.p_vem[own][inner], p.p_vem2[own][inner]
    return float(a @ b / (a @ a)), float(np.corrcoef(a, b)[0, 1])


def run_variant(case_path, dp, t_end, switches, work):
    case = load_case(case_path, [f"particles.dp={dp}", f"time.t_end={t_end}",
                                 "output.fields_every=0.0", "output.progress_every=1e9",
                                 *switches])
    run = Run(case, work, echo=False)
    run.run()
    return open_run(work), run.solver


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("case", choices=sorted(CASES))
    ap.add_argument("--dp", type=float)
    ap.add_argument("--t-end", type=float)
    ap.add_argument("--variants", help="comma-separated names (default: all): "
                    + ", ".join(VARIANTS))
    args = ap.parse_args(argv)
    case_path, dp, t_end = CASES[args.case]
    dp = args.dp or dp
    t_end = args.t_end or t_end
    names = args.variants.split(",") if args.variants else list(VARIANTS)
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        sys.exit(f"vem_variants: unknown variant(s) {', '.join(unknown)}")
    wins = windows(args.case, t_end)
    head = " | ".join(f"inner {label} | surface {label}" for label, _ in wins)
    print(f"{args.case}, dp = {dp} m, {t_end} s: mean divu_rms [1/s] (categories 3 | 1, 2, 4)")
    print(f"| variant | {head} | p_VEM-II / p_VEM-I | correlation | CG it/step | lost | "
          f"wall s |")
    print("|---|" + "---|" * (2 * len(wins) + 5))
    for name in names:
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            try:
                ds, solver = run_variant(case_path, dp, t_end, VARIANTS[name],
                                         Path(tmp) / "run")
            except CaseError as e:
                sys.exit(f"vem_variants: {e}")
            except RunStopped as e:        # e.g. too many particles lost
                print(f"| {name} | stopped: {e} |", flush=True)
                continue
            t = ds.time.values
            cells = []
            for _, rows in wins:
                m = rows(t)
                cells += [f"{float(np.mean(ds[k].values[m])):.5f}"
                          for k in ("divu_rms_inner", "divu_rms_surface")]
            lost = int(ds.n_lost.values[-1])
            secondary = (" | {:.3f} | {:.4f}".format(*secondary_against_primary(solver))
                         if solver.case.scheme.divergence == "vem+" else " | - | -")
            iterations = (f"{ds.vem_plus_iterations_total.values[-1] / ds.step.values[-1]:.1f}"
                          if "vem_plus_iterations_total" in ds else "-")
        print(f"| {name} | " + " | ".join(cells) + secondary
              + f" | {iterations} | {lost} | {time.perf_counter() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()
