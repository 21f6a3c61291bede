"""One Markdown report for a set of runs: what each run is and the pieces it was stepped
in, the drift figure and table, the Sensor 1 pressure figure and peak table (runs that
have the probe), and field maps.

    python analysis/report.py OUT [OUT ...] -o REPORTDIR [--divu-times 2.8 6.7 9.5]
        [--density-times 1.5 7.4 11.3] [--window 5] [--sample-every 0.01]

Writes REPORTDIR/report.md with its figures next to it.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import drift  # noqa: E402
import fields  # noqa: E402
import pressure  # noqa: E402

from parsph.analysis import open_fields, open_run  # noqa: E402
from parsph.io.state import StateFileError  # noqa: E402
from parsph.runlog import pieces_table, read_pieces  # noqa: E402


def run_line(out):
    ds = open_run(out)
    log = Path(out, "log.txt").read_text().splitlines() if Path(out, "log.txt").exists() else []
    done = next((l for l in reversed(log) if l.startswith(("done:", "stopped on"))), "")
    return (f"| `{out}` | {ds.attrs.get('label', '?')} | {float(ds.time[-1]):.3f} | "
            f"{int(ds.step[-1])} | {done[:90]} |"), ds


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="run output directories")
    ap.add_argument("-o", "--out", required=True, help="directory for report.md and figures")
    ap.add_argument("--divu-times", type=float, nargs="*", default=[])
    ap.add_argument("--density-times", type=float, nargs="*", default=[])
    ap.add_argument("--window", type=float, default=5.0, metavar="SECONDS",
                    help="passed to drift.py: length of the consecutive windows (default 5 s)")
    ap.add_argument("--sample-every", type=float, metavar="DT",
                    help="passed to pressure.py: peaks of the record sampled every DT s")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        lines = [run_line(r) for r in args.runs]
    except (StateFileError, OSError) as e:
        print(f"report: error: {e}", file=sys.stderr)
        return 2
    doc = ["# parsph report", "", "| run | scheme | t_end [s] | steps | last log line |",
           "|---|---|---|---|---|", *[l for l, _ in lines], ""]
    doc += ["## How each run was stepped", "", "The pieces of each run (`parsph status OUT "
            "--pieces`, from its log.txt): each run or restart until a signal, a failure, a "
            "kill or the end. A restart continues the run bit for bit, on any rank count, unless its "
            "row says that it computed with other software than its checkpoint was written "
            "with.", ""]
    for r in args.runs:
        doc += [f"`{r}`:", "", pieces_table(read_pieces(r))]
    if drift.main([*args.runs, "-o", str(out), "--window", str(args.window)]) != 0:
        return 2
    doc += ["## Drift", "", "![drift](drift.png)", "", (out / "drift.md").read_text(), "",
            f"Means over consecutive {args.window:g} s windows:", "",
            (out / "drift_windows.md").read_text(), ""]
    with_probe = [r for r, (_, ds) in zip(args.runs, lines) if "pressure_sensor1" in ds]
    if with_probe:
        sampling = [] if args.sample_every is None else ["--sample-every",
                                                         str(args.sample_every)]
        if pressure.main([*with_probe, "-o", str(out), *sampling]) != 0:
            return 2
        doc += ["## Sensor 1 pressure", "", "![pressure](pressure.png)", "",
                (out / "pressure_peaks.md").read_text(), "",
                (out / "pressure_ringing.md").read_text(), ""]
        if sampling:
            doc += [(out / "pressure_peaks_sampled.md").read_text(), ""]
    with_fields = [r for r in args.runs if _has_fields(r)]
    for field, times in (("divu", args.divu_times), ("kernel_density", args.density_times)):
        if times and with_fields:
            if fields.main([*with_fields, "-o", str(out), "--field", field,
                            "--times", *map(str, times)]) != 0:
                return 2
            doc += [f"## {field} maps", "", f"![{field}](fields_{field}.png)", ""]
    (out / "report.md").write_text("\n".join(doc))
    print(f"wrote {out / 'report.md'}")
    return 0


def _has_fields(out):
    try:
        return bool(open_fields(out))
    except StateFileError:
        return False


if __name__ == "__main__":
    sys.exit(main())
