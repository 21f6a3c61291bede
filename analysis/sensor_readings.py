"""SPHERIC Test 10, Sensor 1 read every way a run records it, side by side: the raw point
probe and each sensor-modelled or peer-style probe at the same place (docs/theory.md §11.1;
runs/spheric10.toml has four), each also as an output every DT s would show it (the
reference code and the DualSPHysics examples write every 10 ms).

    python analysis/sensor_readings.py OUT [OUT ...] -o FIGDIR [--sensor sensor1]
        [--every 0.01] [--experiment runs/data/SPHERIC10_lateral_water_pressure_sorted.csv]

Writes FIGDIR/sensor_readings.md (per run, reading and impact: peak time and value, the
ratio to the experiment's representative run, for impact 1 the distance from the 100-run
mean in standard deviations, and the pressure impulses over 40 and 140 ms against the
experiment's) and FIGDIR/sensor_readings.png (each impact, every reading of the first run).
"""
from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from parsph.analysis import (IMPULSE_LEAD, IMPULSE_WINDOWS, NOT_REACHED,
                             SPHERIC10_FIRST_PEAK_SCATTER, SPHERIC10_IMPACTS, impact_summary,
                             number, open_run, read_pressure_csv, sample_rows)  # noqa: E402
from parsph.io.state import StateFileError  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
EXPERIMENT = ROOT / "runs" / "data" / "SPHERIC10_lateral_water_pressure_sorted.csv"


def describe(probe):
    """A short account of how a probe reads the field (its sensor-model keys)."""
    parts = []
    if probe.get("diameter", 0.0) > 0.0:
        parts.append(f"{1e3 * probe['diameter']:g} mm face")
    if probe.get("offset_h", 0.0) > 0.0:
        parts.append(f"{probe['offset_h']:g} h from the wall")
    parts.append("fluid only" if probe.get("fluid_only", False) else "fluid + walls")
    if probe.get("window", 0.0) > 0.0:
        parts.append(f"{1e3 * probe['window']:g} ms mean")
    return ", ".join(parts)


def readings(out, sensor):
    """[(column, description)] of the run's probes named `sensor` or `sensor_*`."""
    probes = tomllib.loads((Path(out) / "run.toml").read_text()).get("probes", [])
    return [(f"pressure_{p['name']}", f"{p['name']}: {describe(p)}") for p in probes
            if p["name"] == sensor or p["name"].startswith(sensor + "_")]


def rows_of(name, what, t, p, t_exp, p_exp):
    mean, sd = SPHERIC10_FIRST_PEAK_SCATTER
    out = []
    for k, (tr, pr, ratio, impulses) in enumerate(impact_summary(t, p, t_exp, p_exp), 1):
        sigmas = number((pr - mean) / sd, "+.1f") if k == 1 else ""
        out.append(f"| {name} | {what} | {k} | {number(tr, '.3f', NOT_REACHED)} | "
                   f"{number(pr / 1e3, '.2f')} | {number(ratio, '.2f')} | {sigmas} | "
                   + " | ".join(number(x, ".2f") for x in impulses) + " |")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="run output directories")
    ap.add_argument("-o", "--out", required=True, help="directory for the figure and table")
    ap.add_argument("--sensor", default="sensor1", help="the probe whose readings to compare "
                    "(default sensor1: sensor1 and every sensor1_* probe)")
    ap.add_argument("--every", type=float, default=0.01, metavar="DT",
                    help="also each reading as an output every DT s shows it (default 0.01)")
    ap.add_argument("--experiment", default=str(EXPERIMENT), help="t,p CSV of the experiment")
    args = ap.parse_args(argv)
    if not args.every > 0:
        print("sensor_readings: error: --every must be positive", file=sys.stderr)
        return 2
    try:
        runs = [(r, open_run(r), readings(r, args.sensor)) for r in args.runs]
        t_exp, p_exp = read_pressure_csv(args.experiment)
    except (StateFileError, OSError, tomllib.TOMLDecodeError) as e:
        print(f"sensor_readings: error: {e}", file=sys.stderr)
        return 2
    for r, ds, cols in runs:
        missing = [c for c, _ in cols if c not in ds]
        if not cols or missing:
            print(f"sensor_readings: error: {r}: no probe {args.sensor!r} in the time series"
                  if not cols else f"sensor_readings: error: {r}: {missing[0]} is not in "
                  f"the time series", file=sys.stderr)
            return 2
    heads = " | ".join(f"impulse {1e3 * w:.0f} ms / exp" for w in IMPULSE_WINDOWS)
    lines = [f"Sensor 1 read every way the run records it; 'every {args.every:g} s': the "
             "same reading as an output at that interval would show it (phase 0). "
             f"Impulses from {1e3 * IMPULSE_LEAD:.0f} ms before each experimental peak.", "",
             f"| run | reading | impact | t peak [s] | p peak [kPa] | p / p exp | impact 1: "
             f"(p - 100-run mean) / sd | {heads} |",
             "|---|---|---|---|---|---|---|" + "---|" * len(IMPULSE_WINDOWS)]
    for r, ds, cols in runs:
        name = f"{ds.attrs.get('label', '?')} ({Path(r).name})"
        t = ds.time.values
        for col, what in cols:
            p = ds[col].values
            lines += rows_of(name, what, t, p, t_exp, p_exp)
            idx = sample_rows(t, args.every)
            lines += rows_of(name, f"{what}, every {args.every:g} s", t[idx], p[idx],
                             t_exp, p_exp)
    table = "\n".join(lines) + "\n"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sensor_readings.md").write_text(table)
    print(table, end="")
    r, ds, cols = runs[0]
    fig, axes = plt.subplots(1, len(SPHERIC10_IMPACTS), figsize=(12, 3.6), sharey=True)
    for k, (ax, (te, pe)) in enumerate(zip(axes, SPHERIC10_IMPACTS)):
        near = (t_exp > te - 0.1) & (t_exp < te + 0.15)
        ax.plot(t_exp[near], p_exp[near] / 1e3, color="0.6", lw=0.8, label="experiment")
        t = ds.time.values
        m = (t > te - 0.1) & (t < te + 0.15)
        for col, what in cols:
            ax.plot(t[m], ds[col].values[m] / 1e3, lw=0.9, label=what)
        ax.plot(te, pe / 1e3, "kv", ms=5)
        ax.set_title(f"impact {k + 1}", fontsize=9)
        ax.set_xlabel("t [s]")
    axes[0].set_ylabel("p [kPa]")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=7, frameon=False)
    fig.suptitle(f"Sensor 1 readings of {ds.attrs.get('label', '?')} ({Path(r).name}); "
                 "curves that coincide hide each other", fontsize=10)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    fig.savefig(out / "sensor_readings.png", dpi=150)
    print(f"wrote {out / 'sensor_readings.md'}, {out / 'sensor_readings.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
