"""Long-run drift (the paper's Fig. 5): volume, kernel-sum density mean, potential energy
E_p/E_p(0), kinetic energy and the centre elevation of several runs against time, on one
figure, a table of the drift at the end of each run, and a table of means over
consecutive windows (the sloshing makes E_p oscillate, so end points alone mislead).

    python analysis/drift.py OUT [OUT ...] -o FIGDIR [--gauge centre] [--late 5] [--window 5]

Writes FIGDIR/drift.png, FIGDIR/drift.md and FIGDIR/drift_windows.md.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from parsph.analysis import drift, open_run, window_stats  # noqa: E402
from parsph.io.state import StateFileError  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="run output directories")
    ap.add_argument("-o", "--out", required=True, help="directory for the figure and table")
    ap.add_argument("--gauge", default="centre", help="gauge for the elevation panel")
    ap.add_argument("--late", type=float, default=5.0, metavar="SECONDS",
                    help="window at the end of each run for the mean drift columns "
                    "(default 5 s, about 7 forcing periods of the circular tank)")
    ap.add_argument("--window", type=float, default=5.0, metavar="SECONDS",
                    help="length of the consecutive windows of drift_windows.md (default 5 s)")
    args = ap.parse_args(argv)
    if args.window <= 0 or args.late <= 0:
        print("drift: error: --window and --late must be positive", file=sys.stderr)
        return 2
    try:
        runs = [(f"{(ds := open_run(r)).attrs.get('label', '?')} ({Path(r).name})", ds)
                for r in args.runs]
    except StateFileError as e:
        print(f"drift: error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    elev = f"elevation_{args.gauge}"
    panels = [("volume", "V / V(0)", lambda ds: ds.volume / ds.volume[0]),
              ("kernel_density_mean", "mean ρ̃ / ρref (inner)", lambda ds: ds.kernel_density_mean),
              ("potential_energy", "E_p / E_p(0)", lambda ds: ds.potential_energy / ds.potential_energy[0]),
              ("kinetic_energy", "E_k / E_p(0)", lambda ds: ds.kinetic_energy / ds.potential_energy[0])]
    if all(elev in ds for _, ds in runs):
        panels.append((elev, f"elevation at gauge {args.gauge} [m]", lambda ds: ds[elev]))
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 2.1 * len(panels)), sharex=True)
    for ax, (_, ylabel, f) in zip(axes, panels):
        for name, ds in runs:
            ax.plot(ds.time, f(ds), lw=0.8, label=name)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(out / "drift.png", dpi=150)
    lines = ["| run | t_end [s] | ΔV/V(0) | Δρ̃/ρ̃(0) | ΔE_p/E_p(0) | E_k/E_p(0) | "
             f"Δρ̃/ρ̃(0), last {args.late:g} s mean | ΔE_p/E_p(0), last {args.late:g} s mean |",
             "|---|---|---|---|---|---|---|---|"]
    for name, ds in runs:
        d = drift(ds, args.late)
        lines.append(f"| {name} | {d['t_end']:.2f} | {d['volume']:+.3e} | "
                     f"{d['kernel_density']:+.3e} | {d['potential_energy']:+.3e} | "
                     f"{d['kinetic_energy_over_ep0']:.3e} | {d['kernel_density_late']:+.3e} | "
                     f"{d['potential_energy_late']:+.3e} |")
    table = "\n".join(lines) + "\n"
    (out / "drift.md").write_text(table)
    print(table, end="")
    (out / "drift_windows.md").write_text(windows_table(runs, args.window))
    print(f"wrote {out / 'drift.png'}, {out / 'drift.md'} and {out / 'drift_windows.md'}")
    return 0


def windows_table(runs, window):
    lines = ["| run | window [s] | mean ρ̃/ρref | min ρ̃/ρref | max ρ̃/ρref | mean E_p/E_p(0) | "
             "mean centre elevation [m] | mean rms ⟨∇·u⟩ inner [1/s] | "
             "mean rms ⟨∇·u⟩ surface [1/s] |", "|---|---|---|---|---|---|---|---|---|"]
    for name, ds in runs:
        for w in window_stats(ds, window):
            lines.append(f"| {name} | {w['start']:.2f}-{w['end']:.2f} | "
                         f"{w['kernel_density_mean']:.5f} | {w['kernel_density_min']:.5f} | "
                         f"{w['kernel_density_max']:.5f} | {w['potential_energy_mean']:.4f} | "
                         f"{w['elevation_centre_mean']:.4f} | {w['divu_rms_inner_mean']:.5f} | "
                         f"{w['divu_rms_surface_mean']:.5f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
