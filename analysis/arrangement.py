"""How the inner fluid particles are arranged: their mean, 5th-percentile and smallest
nearest-neighbour distance (in particle spacings dp), beside the mean kernel-sum density
ratio ρ̃/ρref and the mean continuity density ρ of the same particles, at chosen times.
The kernel sum mixes number density and arrangement; the nearest-neighbour distance tells
the two apart (a square lattice has 1 dp, a hexagonal one of the same number density
1.075 dp, clumped particles much less than 1 dp).

    python analysis/arrangement.py OUT [OUT ...] -o DIR --times 0 1 10 50

Writes DIR/arrangement.md (one row per run and time, from the field snapshot nearest each
time; inner = category 3, the particles whose kernel is not truncated by the surface).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import fields  # noqa: E402

from parsph.analysis import nearest_neighbour_distance  # noqa: E402
from parsph.config import load_case  # noqa: E402
from parsph.schema import CaseError  # noqa: E402
from parsph.io.state import StateFileError  # noqa: E402

INNER = 3


def rows_of(out, times):
    dp = load_case(Path(out) / "run.toml").particles.dp
    rows = []
    for t in times:
        ts, pos, data, category = fields.snapshot(out, t)
        inner = category == INNER
        nn = nearest_neighbour_distance(pos)[inner] / dp
        rows.append(f"| {Path(out).name} | {ts:.2f} | {int(inner.sum())} | {nn.mean():.4f} | "
                    f"{np.percentile(nn, 5):.4f} | {nn.min():.4f} | "
                    f"{data['kernel_density'][inner].mean():.5f} | "
                    f"{data['rho'][inner].mean():.2f} |")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="run output directories")
    ap.add_argument("-o", "--out", required=True, help="directory for arrangement.md")
    ap.add_argument("--times", type=float, nargs="+", required=True, help="times [s]")
    args = ap.parse_args(argv)
    lines = ["| run | t [s] | inner particles | mean nn / dp | 5th pct nn / dp | min nn / dp | "
             "mean ρ̃/ρref | mean ρ [kg/m³] |", "|---|---|---|---|---|---|---|---|"]
    try:
        for r in args.runs:
            lines += rows_of(r, args.times)
    except (StateFileError, CaseError, OSError) as e:
        print(f"arrangement: error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = "\n".join(lines) + "\n"
    (out / "arrangement.md").write_text(table)
    print(table, end="")
    print(f"wrote {out / 'arrangement.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
