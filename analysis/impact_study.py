"""SPHERIC Test 10, Sensor 1: the resolution, dimension and viscosity study of the four
impacts in one table and one figure, one row per run.

    python analysis/impact_study.py OUT [OUT ...] -o FIGDIR [--probe sensor1]
        [--experiment runs/data/SPHERIC10_lateral_water_pressure_sorted.csv]

For each run, the case it ran (dimension, dp, h, the viscosity and wall condition, the
artificial viscosity α) and for each of the four impacts the peak time and value, the
peak against the experiment's representative run, and the pressure impulse over 40 and
140 ms from 15 ms before the experiment's peak against the experiment's (the impulse of
an impact the run has not reached is left empty). For impact 1 also the peak's distance
from the mean of the experiment's 100 repetitions, in standard deviations.
Writes FIGDIR/impact_study.md and FIGDIR/impact_study.png (peak and 140 ms impulse
against dp, per impact; 2-D and 3-D, inviscid and viscous, apart; the grey band of
impact 1 is the 100 repetitions' mean ± one standard deviation).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from parsph.analysis import (IMPULSE_LEAD, IMPULSE_WINDOWS, NOT_REACHED,
                             SPHERIC10_FIRST_PEAK_SCATTER, SPHERIC10_IMPACTS, impact_summary,
                             open_run, read_pressure_csv)  # noqa: E402
from parsph.config import load_case  # noqa: E402
from parsph.schema import CaseError, case_dim  # noqa: E402
from parsph.io.state import StateFileError  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
EXPERIMENT = ROOT / "runs" / "data" / "SPHERIC10_lateral_water_pressure_sorted.csv"


def describe(out):
    """(dim, dp [m], h [m], physics label) of the case a run directory ran."""
    case = load_case(Path(out) / "run.toml")
    ph = case.physics
    dim = case_dim(case)
    parts = []
    if ph.nu > 0:
        parts.append(f"ν = {ph.nu:g} m²/s" + (", no-slip" if ph.no_slip else ", free-slip"))
    if ph.alpha > 0:
        parts.append(f"α = {ph.alpha:g}")
    return dim, case.particles.dp, case.particles.hdp * case.particles.dp, \
        "; ".join(parts) or "inviscid, free-slip"


def cell(row):
    tr, pr, ratio, impulses = row
    if math.isnan(pr):
        return NOT_REACHED
    text = f"{tr:.3f} s, {pr / 1e3:.2f} ({ratio:.2f})"
    if not any(math.isnan(x) for x in impulses):
        text += "; " + ", ".join(f"{x:.2f}" for x in impulses)
    return text


def table(study):
    mean, sd = SPHERIC10_FIRST_PEAK_SCATTER
    windows = " and ".join(f"{1e3 * w:.0f}" for w in IMPULSE_WINDOWS)
    exp = "; ".join(f"{te:.3f} s, {pe / 1e3:.2f} kPa" for te, pe in SPHERIC10_IMPACTS)
    lines = [f"Per impact: peak time, peak [kPa] (/ the representative run's); impulse over "
             f"{windows} ms from {1e3 * IMPULSE_LEAD:.0f} ms before the experiment's peak "
             f"/ the experiment's. Experiment: {exp}; impact 1 over 100 repetitions "
             f"{mean / 1e3:.2f} ± {sd / 1e3:.2f} kPa.", "",
             "| run | dim | dp [mm] | h [mm] | physics | impact 1 | (p − mean) / sd | "
             "impact 2 | impact 3 | impact 4 |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name, (dim, dp, h, physics), rows in study:
        sigmas = "" if math.isnan(rows[0][1]) else f"{(rows[0][1] - mean) / sd:+.1f}"
        lines.append(f"| {name} | {dim}-D | {1e3 * dp:g} | {1e3 * h:g} | {physics} | "
                     f"{cell(rows[0])} | {sigmas} | "
                     + " | ".join(cell(r) for r in rows[1:]) + " |")
    return "\n".join(lines) + "\n"


def figure(study, path):
    n = len(SPHERIC10_IMPACTS)
    fig, axes = plt.subplots(2, n, figsize=(3.0 * n, 5.6), sharex=True)
    mean, sd = SPHERIC10_FIRST_PEAK_SCATTER
    rep = SPHERIC10_IMPACTS[0][1]
    axes[0, 0].axhspan((mean - sd) / rep, (mean + sd) / rep, color="0.88", zorder=0)
    groups = {}
    for _, (dim, dp, _h, physics), rows in study:
        groups.setdefault((dim, physics), []).append((dp, rows))
    for (dim, physics), members in sorted(groups.items()):
        members.sort()
        dps = [1e3 * dp for dp, _ in members]
        style = dict(marker="o" if dim == 2 else "s", lw=1.0,
                     ls="-" if physics.startswith("inviscid") else "--",
                     label=f"{dim}-D, {physics}")
        for k in range(n):
            axes[0, k].plot(dps, [rows[k][2] for _, rows in members], **style)
            axes[1, k].plot(dps, [rows[k][3][-1] for _, rows in members], **style)
    for k in range(n):
        axes[0, k].set_title(f"impact {k + 1}", fontsize=9)
        axes[1, k].set_xlabel("dp [mm]")
        for row in (0, 1):
            axes[row, k].axhline(1.0, color="k", lw=0.6)
    axes[0, 0].invert_xaxis()     # shared by all panels: finer resolution to the right
    axes[0, 0].set_ylabel("peak / experiment")
    axes[1, 0].set_ylabel(f"impulse {1e3 * IMPULSE_WINDOWS[-1]:.0f} ms / experiment")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("SPHERIC Test 10, Sensor 1: impacts against resolution (finer to the "
                 "right); grey: impact 1 over 100 repetitions, mean ± sd", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=150)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="run output directories")
    ap.add_argument("-o", "--out", required=True, help="directory for the table and figure")
    ap.add_argument("--probe", default="sensor1", help="probe name in the case (default "
                    "sensor1: pressure_sensor1 in the time series)")
    ap.add_argument("--experiment", default=str(EXPERIMENT), help="t,p CSV of the experiment")
    args = ap.parse_args(argv)
    var = f"pressure_{args.probe}"
    study = []
    try:
        t_exp, p_exp = read_pressure_csv(args.experiment)
        for r in args.runs:
            ds = open_run(r)
            if var not in ds:
                print(f"impact_study: error: {r}: no {var} in the time series",
                      file=sys.stderr)
                return 2
            study.append((Path(r).name, describe(r),
                          impact_summary(ds.time.values, ds[var].values, t_exp, p_exp)))
    except (StateFileError, CaseError, OSError) as e:
        print(f"impact_study: error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    text = table(study)
    (out / "impact_study.md").write_text(text)
    print(text, end="")
    figure(study, out / "impact_study.png")
    print(f"wrote {out / 'impact_study.md'}, {out / 'impact_study.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
