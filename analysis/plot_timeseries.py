"""Plot the diagnostics of one or more runs: probe pressures, free-surface elevations, the
force and moment of the liquid on the tank, energies, volume and kernel-sum density,
velocity divergence (2-D runs: per metre of span).

    python analysis/plot_timeseries.py OUT [OUT ...] -o FIGDIR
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
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.0 * len(panels)), sharex=True)
    for ax, (var, unit) in zip(axes, panels):
        for name, ds in runs:
            if var in ds:
                ax.plot(ds["time"], ds[var], lw=0.8, label=f"{name} ({ds.attrs.get('label', '')})")
        ax.set_ylabel(unit)
        ax.set_title(var, fontsize=9, loc="left")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    path = out / "timeseries.png"
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
