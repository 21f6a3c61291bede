"""Plot the diagnostics of one or more runs: probe pressures, free-surface elevations, the
force and moment of the liquid on the tank, energies, volume and kernel-sum density,
velocity divergence (2-D runs: per metre of span).

    python analysis/plot_timeseries.py OUT [OUT ...] -o FIGDIR [--grouped] [--t-max T]

--grouped draws one panel per kind of variable (all probes together, all gauges, the
forces, the moments) instead of one per variable: the form for a case with many probes
such as the 3-D dam break (runs/dambreak3d.toml).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from parsph.analysis import open_run  # noqa: E402
from parsph.io.state import StateFileError  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="run output directories")
    ap.add_argument("-o", "--out", required=True, help="directory for the figures")
    ap.add_argument("--grouped", action="store_true",
                    help="one panel per kind of variable, every variable of the kind in it")
    ap.add_argument("--t-max", type=float, help="plot up to this time [s]")
    args = ap.parse_args(argv)
    try:
        runs = [(Path(r).name, open_run(r)) for r in args.runs]
    except StateFileError as e:
        print(f"plot_timeseries: error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    first = runs[0][1]
    pressures = [v for v in first.data_vars if v.startswith("pressure_")]
    elevations = [v for v in first.data_vars if v.startswith("elevation_")]
    three_d = "cog_y" in first
    span = "" if three_d else "/m"
    loads = [(v, f"F [N{span}]") for v in first.data_vars if v.startswith("force_")] + [
        (v, f"M [N m{span}]") for v in first.data_vars if v.startswith("moment_")]
    panels = [(v, "p [Pa]") for v in pressures] + [(v, "z [m]") for v in elevations] + loads + [
        ("potential_energy", f"E_p [J{span}]"), ("kinetic_energy", f"E_k [J{span}]"),
        ("volume", "V [m^3]" if three_d else "V [m^2]"),
        ("kernel_density_mean", "<rho~>/rhoref"), ("divu_rms", "rms <div u> [1/s]")]
    if args.t_max is not None:
        runs = [(name, ds.sel(time=slice(None, args.t_max))) for name, ds in runs]
    if args.grouped:
        kinds = [("pressure_", "p [Pa]"), ("elevation_", "z [m]"), ("force_", f"F [N{span}]"),
                 ("moment_", f"M [N m{span}]")]
        panels = [([v for v, _ in panels if v.startswith(prefix)], unit)
                  for prefix, unit in kinds] + [([v], unit) for v, unit in panels
                                                if not v.startswith(tuple(k for k, _ in kinds))]
        panels = [(vs, unit) for vs, unit in panels if vs]
    else:
        panels = [([v], unit) for v, unit in panels]
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.0 * len(panels)), sharex=True,
                             squeeze=False)
    axes = axes[:, 0]
    for ax, (names, unit) in zip(axes, panels):
        for name, ds in runs:
            for var in names:
                if var in ds:
                    who = f"{name} ({ds.attrs.get('label', '')})" if len(runs) > 1 else ""
                    what = var if len(names) > 1 else ""
                    ax.plot(ds["time"], ds[var], lw=0.8,
                            label=", ".join(x for x in (who, what) if x) or None)
        ax.set_ylabel(unit)
        ax.set_title(names[0] if len(names) == 1 else names[0].split("_")[0] + "_*",
                     fontsize=9, loc="left")
        ax.grid(alpha=0.3)
        if len(names) > 1 or len(runs) > 1:
            ax.legend(fontsize=7, ncol=4)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    path = out / "timeseries.png"
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
