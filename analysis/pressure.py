"""SPHERIC Test 10, Sensor 1: the lateral impact pressure of one or more runs against the
experiment (the paper's Fig. 2), with each impact's peak time and value.

    python analysis/pressure.py OUT [OUT ...] -o FIGDIR [--probe sensor1]
        [--experiment runs/data/SPHERIC10_lateral_water_pressure_sorted.csv]
        [--sample-every 0.01]

Writes FIGDIR/pressure.png and FIGDIR/pressure_peaks.md (a Markdown table: for each run and
each of the four impacts, the peak time, its offset from the experiment's and whether it is
within ±0.05 s, and the peak value against the experiment's representative run; for the
first impact also its distance from the mean of the experiment's 100 repetitions, in their
standard deviations), FIGDIR/pressure_impulses.md (each impact's pressure impulse over 40
and 140 ms from its onset, run against experiment) and
FIGDIR/pressure_ringing.md (the rms and period of the pressure oscillation from 0.05 to
0.30 s after each impact, run and experiment, the slow sloshing load taken out). With
--sample-every DT also FIGDIR/pressure_peaks_sampled.md: the peak values the run's record
would show if it had been written only every DT s, at four sampling phases (0, DT/4, DT/2,
3DT/4): an impact pulse of a few milliseconds is caught or missed by a coarse output.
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
                             SPHERIC10_FIRST_PEAK_SCATTER, SPHERIC10_IMPACTS, impact_peaks,
                             impulse, number, open_run, read_pressure_csv, ringing,
                             sample_rows)  # noqa: E402
from parsph.io.state import StateFileError  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
#: the issue's acceptance window for an impact's peak time against the experiment's [s]
TIME_TOLERANCE = 0.05
EXPERIMENT = ROOT / "runs" / "data" / "SPHERIC10_lateral_water_pressure_sorted.csv"


def label_of(ds, out):
    return f"{ds.attrs.get('label', '?')} ({Path(out).name})"


def peaks_table(rows):
    mean, sd = SPHERIC10_FIRST_PEAK_SCATTER
    lines = ["| run | impact | t exp [s] | t run [s] | Δt [s] | within ±0.05 s | p exp [kPa] | "
             "p run [kPa] | p run / p exp | impact 1: (p run - 100-run mean) / sd |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, peaks in rows:
        for k, ((te, pe), (tr, pr)) in enumerate(zip(SPHERIC10_IMPACTS, peaks), 1):
            within = "" if math.isnan(tr) else "yes" if abs(tr - te) <= TIME_TOLERANCE else "no"
            sigmas = number((pr - mean) / sd, "+.1f") if k == 1 else ""
            lines.append(f"| {name} | {k} | {te:.3f} | {number(tr, '.3f', NOT_REACHED)} | "
                         f"{number(tr - te, '+.3f')} | {within} | {pe / 1e3:.2f} | "
                         f"{number(pr / 1e3, '.2f')} | {number(pr / pe, '.2f')} | {sigmas} |")
    return "\n".join(lines) + "\n"


def impulse_table(runs, var, t_exp, p_exp):
    """Each impact's pressure impulse over IMPULSE_WINDOWS from IMPULSE_LEAD s before the
    experiment's peak time, run against experiment (the experiment's record keeps the
    minimum and maximum of each 5 ms window, so its impulse is approximate)."""
    heads = " | ".join(f"{1e3 * w:.0f} ms: exp [Pa s] | run [Pa s] | run / exp"
                       for w in IMPULSE_WINDOWS)
    lines = [f"Pressure impulse from {1e3 * IMPULSE_LEAD:.0f} ms before each impact's "
             "experimental peak time:", "", f"| run | impact | {heads} |",
             "|---|---|" + "---|" * (3 * len(IMPULSE_WINDOWS))]
    for r, ds in runs:
        t, p = ds.time.values, ds[var].values
        for k, (te, _) in enumerate(SPHERIC10_IMPACTS, 1):
            cells = []
            for w in IMPULSE_WINDOWS:
                a, b = te - IMPULSE_LEAD, te - IMPULSE_LEAD + w
                ie, ir = impulse(t_exp, p_exp, a, b), impulse(t, p, a, b)
                cells.append(f"{ie:.1f} | {number(ir, '.1f', NOT_REACHED)} | "
                             f"{number(ir / ie, '.2f')}")
            lines.append(f"| {label_of(ds, r)} | {k} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


#: the window after each impact's experimental time in which the ringing is measured [s]
RINGING_WINDOW = (0.05, 0.30)
PHASES = (0.0, 0.25, 0.5, 0.75)      # sampling phases, in units of the coarse interval


def ringing_table(runs, var, t_exp, p_exp):
    a, b = RINGING_WINDOW
    lines = [f"Pressure oscillation {a:g}-{b:g} s after each impact (rms about a cubic fit in "
             "time; dominant period of its spectrum):", "",
             "| run | impact | rms [kPa] | period [ms] |", "|---|---|---|---|"]
    series = [("experiment", t_exp, p_exp)] + [(label_of(ds, r), ds.time.values,
                                                 ds[var].values) for r, ds in runs]
    for name, t, p in series:
        for k, (te, _) in enumerate(SPHERIC10_IMPACTS, 1):
            rms, period = ringing(t, p, te + a, te + b)
            lines.append(f"| {name} | {k} | {number(rms / 1e3, '.2f', NOT_REACHED)} | "
                         f"{number(period * 1e3, '.1f')} |")
    return "\n".join(lines) + "\n"


def sampled_peaks_table(runs, var, every):
    impacts = [te for te, _ in SPHERIC10_IMPACTS]
    head = " | ".join(f"phase {f:g}·Δ" for f in PHASES)
    lines = [f"Peak / experiment's peak with the record sampled every Δ = {every:g} s:", "",
             f"| run | impact | p exp [kPa] | {head} | min-max |",
             "|---|---|---|" + "---|" * len(PHASES) + "---|"]
    for r, ds in runs:
        t, p = ds.time.values, ds[var].values
        ratios = []
        for f in PHASES:
            idx = sample_rows(t, every, f * every)
            ratios.append([pk / pe for (_, pk), (_, pe)
                           in zip(impact_peaks(t[idx], p[idx], impacts), SPHERIC10_IMPACTS)])
        for k, (_, pe) in enumerate(SPHERIC10_IMPACTS):
            row = [ratio[k] for ratio in ratios]
            spread = "" if any(math.isnan(x) for x in row) else f"{min(row):.2f}-{max(row):.2f}"
            lines.append(f"| {label_of(ds, r)} | {k + 1} | {pe / 1e3:.2f} | "
                         + " | ".join(number(x, ".2f", NOT_REACHED) for x in row)
                         + f" | {spread} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="run output directories")
    ap.add_argument("-o", "--out", required=True, help="directory for the figure and table")
    ap.add_argument("--probe", default="sensor1", help="probe name in the case (default "
                    "sensor1: pressure_sensor1 in the time series)")
    ap.add_argument("--experiment", default=str(EXPERIMENT), help="t,p CSV of the experiment")
    ap.add_argument("--sample-every", type=float, metavar="DT",
                    help="also tabulate the peaks of the record sampled every DT s "
                    "(e.g. 0.01, the reference code's output interval)")
    args = ap.parse_args(argv)
    if args.sample_every is not None and args.sample_every <= 0:
        print("pressure: error: --sample-every must be positive", file=sys.stderr)
        return 2
    try:
        runs = [(r, open_run(r)) for r in args.runs]
        t_exp, p_exp = read_pressure_csv(args.experiment)
    except (StateFileError, OSError) as e:
        print(f"pressure: error: {e}", file=sys.stderr)
        return 2
    var = f"pressure_{args.probe}"
    for r, ds in runs:
        if var not in ds:
            print(f"pressure: error: {r}: no {var} in the time series (probes: "
                  f"{[v[9:] for v in ds.data_vars if v.startswith('pressure_')]})",
                  file=sys.stderr)
            return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    # the whole record on top, and each impact zoomed below it: the peaks last a few ms
    fig = plt.figure(figsize=(11, 6.5))
    grid = fig.add_gridspec(2, len(SPHERIC10_IMPACTS), height_ratios=(1.2, 1))
    ax = fig.add_subplot(grid[0, :])
    zooms = [fig.add_subplot(grid[1, k]) for k in range(len(SPHERIC10_IMPACTS))]
    rows = []
    for axis in (ax, *zooms):
        axis.plot(t_exp, p_exp / 1e3, color="0.6", lw=0.8,
                  label="experiment (representative run)")
    for r, ds in runs:
        t, p = ds.time.values, ds[var].values
        for axis in (ax, *zooms):
            axis.plot(t, p / 1e3, lw=0.9, label=label_of(ds, r))
        rows.append((label_of(ds, r), impact_peaks(t, p, [te for te, _ in SPHERIC10_IMPACTS])))
    for k, (te, pe) in enumerate(SPHERIC10_IMPACTS):
        for axis in (ax, zooms[k]):
            axis.plot(te, pe / 1e3, "kv", ms=5)
        zooms[k].axvspan(te - TIME_TOLERANCE, te + TIME_TOLERANCE, color="0.9", zorder=0)
        zooms[k].set_xlim(te - 0.3, te + 0.3)
        zooms[k].set_title(f"impact {k + 1}", fontsize=9)
        zooms[k].set_xlabel("t [s]")
    zooms[0].set_ylabel("p [kPa]")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("p [kPa]")
    ax.set_xlim(0, max(float(ds.time[-1]) for _, ds in runs))
    ax.legend(fontsize=8)
    ax.set_title("SPHERIC Test 10, Sensor 1 (left wall, z = 0.093 m); below: each impact, "
                 "grey band ±0.05 s")
    fig.tight_layout()
    fig.savefig(out / "pressure.png", dpi=150)
    table = peaks_table(rows)
    (out / "pressure_peaks.md").write_text(table)
    print(table, end="")
    impulses = impulse_table(runs, var, t_exp, p_exp)
    (out / "pressure_impulses.md").write_text(impulses)
    print(impulses, end="")
    rings = ringing_table(runs, var, t_exp, p_exp)
    (out / "pressure_ringing.md").write_text(rings)
    print(rings, end="")
    if args.sample_every is not None:
        sampled = sampled_peaks_table(runs, var, args.sample_every)
        (out / "pressure_peaks_sampled.md").write_text(sampled)
        print(sampled, end="")
    written = ["pressure.png", "pressure_peaks.md", "pressure_impulses.md", "pressure_ringing.md"]
    written += ["pressure_peaks_sampled.md"] if args.sample_every is not None else []
    print(f"wrote {', '.join(str(out / name) for name in written)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
