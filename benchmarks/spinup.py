"""Viscous spin-up of a full circular tank (runs/spinup.toml) against its analytic solution
(parsph/analytic.py), per resolution and wall treatment: the table of docs/validation.md
"Viscous spin-up".

    python benchmarks/spinup.py [--dp 0.005 0.0025 0.00125] [--t-end 0.5]

Each row is a real `parsph run` in a temporary directory, read back from its final.h5:
L / L_solid of the liquid and its analytic value, and the largest miss of the ring-averaged
azimuthal velocity against the analytic profile (10 rings), with physics.no_slip true
(Adami et al. 2012 walls) and false (the walls' own velocity). R/dp = 20, 40, 80 take
about 5 s, 40 s and 5 min on one core of this machine.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from parsph.analysis import spin_up_against_analytic  # noqa: E402
from parsph.config import load_case  # noqa: E402
from parsph.io.state import read_state  # noqa: E402
from parsph.codes import FLUID  # noqa: E402

CASE = Path(__file__).resolve().parents[1] / "runs" / "spinup.toml"
OMEGA = 1.0     # rad/s: the rate of runs/data/spin_1rad_per_s.txt


def run(dp, no_slip, t_end, out):
    settings = [f"particles.dp={dp}", f"physics.no_slip={str(no_slip).lower()}",
                f"time.t_end={t_end}", "output.fields_every=0"]
    cmd = [sys.executable, "-m", "parsph.cli", "run", str(CASE), "-o", str(out)]
    for s in settings:
        cmd += ["--set", s]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    case = load_case(CASE, settings)
    a, attrs = read_state(out / "final.h5", fields=["kind", "pos", "vel", "mass"])
    t = float(attrs["time"])
    ratio, x, u, ratio_exact, u_exact = spin_up_against_analytic(
        case, a["kind"], a["pos"], a["vel"], a["mass"], t, OMEGA)
    worst = int(np.argmax(np.abs(u - u_exact)))
    return (case.tank.radius / dp, int((a["kind"] == FLUID).sum()), t, ratio, ratio_exact,
            float(abs(u - u_exact)[worst]), float(x[worst]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dp", type=float, nargs="+", default=[0.005, 0.0025, 0.00125])
    ap.add_argument("--t-end", type=float, default=0.5)
    args = ap.parse_args(argv)
    print("| walls | R/dp | fluid particles | t [s] | L/L_solid | analytic | miss | "
          "largest miss of u_theta/(Omega R) | at r/R | run [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for dp in args.dp:
            for no_slip in (True, False):
                start = time.perf_counter()
                out = Path(tmp) / f"dp{dp}-{no_slip}"
                r_dp, n, t, ratio, exact, miss, at = run(dp, no_slip, args.t_end, out)
                print(f"| {'no-slip' if no_slip else 'own velocity'} | {r_dp:.0f} | {n} | "
                      f"{t:.3f} | {ratio:.4f} | {exact:.4f} | {ratio - exact:+.4f} | "
                      f"{miss:.4f} | {at:.2f} | {time.perf_counter() - start:.0f} |",
                      flush=True)


if __name__ == "__main__":
    main()
