"""Particle-field maps (the paper's Fig. 3 and 4): ⟨∇·u⟩ or the kernel-sum density ratio
ρ̃/ρref of several runs side by side at chosen times, in the tank frame, on one colour scale.

    python analysis/fields.py OUT [OUT ...] -o FIGDIR --field divu --times 2.8 6.7 9.5
    python analysis/fields.py OUT [OUT ...] -o FIGDIR --field kernel_density --times 1.5 7.4

Each panel is the field snapshot nearest to the asked time (its time is in the title; a run
must have been made with output.fields_every > 0). Writes FIGDIR/fields_<field>.png. A 3-D
run is shown in the x-z plane as a slice one particle spacing thick (tank frame), at
`--slice-y` (default: the middle of the tank's breadth).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import h5py
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from parsph.analysis import open_fields  # noqa: E402
from parsph.case_setup import build_motion  # noqa: E402
from parsph.config import load_case  # noqa: E402
from parsph.schema import CaseError  # noqa: E402
from parsph.io.state import StateFileError  # noqa: E402
from parsph.codes import FLUID, FREE_SURFACE  # noqa: E402

LABELS = {"divu": ("⟨∇·u⟩ [1/s]", "RdBu_r"), "kernel_density": ("ρ̃ / ρref", "viridis")}


def snapshot(out, t, slice_y=None):
    """(time, tank-frame (x, z) positions, field arrays, categories) of the fluid in the
    snapshot nearest t; the fields are the mapped ones (LABELS) and the continuity density
    rho. 3-D: the particles within dp/2 of y = slice_y (default: mid-breadth)."""
    entries = open_fields(out)
    ts, path = min(entries, key=lambda e: abs(e[0] - t))
    with h5py.File(path, "r") as f:
        data = {k: f[k][()] for k in ("pos", "kind", "category", "divu", "kernel_density",
                                      "rho")}
    case = load_case(Path(out) / "run.toml")
    motion = build_motion(case)
    fluid = data["kind"] == FLUID
    pos = data["pos"][fluid]
    if motion.is_moving:
        pos = motion.to_tank_frame(pos, ts)
    keep = np.ones(len(pos), dtype=bool)
    if pos.shape[1] == 3:
        y = slice_y if slice_y is not None else case.tank.y_front + 0.5 * case.tank.breadth
        keep = np.abs(pos[:, 1] - y) <= 0.5 * case.particles.dp
        if not keep.any():
            raise CaseError(f"--slice-y {y:g}: no fluid particle within dp/2 of it at "
                            f"t = {ts:g} s in {out}")
        pos = pos[keep][:, [0, 2]]
    fields = {k: v[fluid][keep] for k, v in data.items() if k in (*LABELS, "rho")}
    return ts, pos, fields, data["category"][fluid][keep]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="run output directories")
    ap.add_argument("-o", "--out", required=True, help="directory for the figure")
    ap.add_argument("--field", choices=sorted(LABELS), default="divu")
    ap.add_argument("--times", type=float, nargs="+", required=True, help="times [s]")
    ap.add_argument("--slice-y", type=float, help="3-D runs: y of the x-z slice shown "
                    "(tank frame, default: the middle of the breadth)")
    ap.add_argument("--range", type=float, nargs=2, metavar=("MIN", "MAX"),
                    help="colour scale (default: symmetric 99th percentile for divu, "
                    "1st-99th percentile for kernel_density, over all panels, without the "
                    "free-surface and splash particles, whose truncated kernels would set it)")
    args = ap.parse_args(argv)
    try:
        panels = [[(r, *snapshot(r, t, args.slice_y)) for t in args.times] for r in args.runs]
    except (StateFileError, CaseError, OSError) as e:
        print(f"fields: error: {e}", file=sys.stderr)
        return 2
    values = np.concatenate([p[3][args.field][p[4] > FREE_SURFACE] for row in panels for p in row])
    if args.range:
        lo, hi = args.range
    elif args.field == "divu":
        hi = float(np.percentile(np.abs(values), 99))
        lo = -hi
    else:
        lo, hi = (float(x) for x in np.percentile(values, [1, 99]))
    label, cmap = LABELS[args.field]
    nr, nt = len(panels), len(args.times)
    every = np.concatenate([p[2] for row in panels for p in row])
    low, high = every.min(axis=0), every.max(axis=0)
    pad = 0.03 * (high - low)
    span = high - low + 2 * pad
    aspect = float(span[1] / span[0]) if span[0] > 0 else 1.0
    width = 3.6
    fig, axes = plt.subplots(nr, nt, figsize=(width * nt + 1.2, (width * aspect + 0.5) * nr),
                             squeeze=False, constrained_layout=True)
    # a marker about one particle spacing across, whatever the resolution (in points^2)
    count = max(len(p[2]) for row in panels for p in row)
    size = (0.7 * width * 72 * np.sqrt(aspect / max(count, 1))) ** 2
    for i, row in enumerate(panels):
        for j, (run, ts, pos, fields, _) in enumerate(row):
            ax = axes[i, j]
            sc = ax.scatter(pos[:, 0], pos[:, 1], c=fields[args.field], s=size, cmap=cmap,
                            vmin=lo, vmax=hi, linewidths=0)
            ax.set_xlim(low[0] - pad[0], high[0] + pad[0])
            ax.set_ylim(low[1] - pad[1], high[1] + pad[1])
            ax.set_aspect("equal")
            ax.set_title(f"{Path(run).name}, t = {ts:.2f} s", fontsize=8)
            ax.tick_params(labelsize=6)
    fig.colorbar(sc, ax=axes, label=label, shrink=0.8)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"fields_{args.field}.png"
    fig.savefig(path, dpi=150)
    print(f"wrote {path} (colour scale {lo:.4g} .. {hi:.4g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
