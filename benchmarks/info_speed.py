"""Wall time and peak memory of `parsph info CASE --ranks P`, whose layout comes from the
census of the particles at t = 0: by lattice arithmetic (parsph.census.lattice_census)
against the census built from the particles block by block (census.streaming_census),
the latter where it is feasible.

    python benchmarks/info_speed.py [--ranks 1024] [--streaming-up-to 2e7] [--dp DP ...]

Default: runs/dambreak3d.toml at particles.dp = 0.005 (7.26e6 particles), 0.001
(7.21e8) and 0.0005 (5.59e9). Each measurement is a child process running parsph.cli's
main (with the streaming census patched in for "streaming"); its wall time, its peak
resident set (ru_maxrss of the waited child) and, from the child, the time of the census
and of the cut and the layout figures (case_setup.plan_layout). Where both run, the
layout lines of the two outputs are compared. Prints one labelled line a measurement:

    dp, particles, census (arithmetic | streaming), wall [s], peak RSS [MiB],
    census [s], cut + layout [s]

and "layout lines identical: yes | NO" after a pair. Linux (wait4's ru_maxrss).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import sys, time
from parsph import case_setup, census
mode, *argv = sys.argv[1:]
if mode == "streaming":
    census.lattice_census = census.streaming_census
spent = {}
def timed(name, fn):
    def run(*a, **k):
        t = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            spent[name] = time.perf_counter() - t
    return run
census.lattice_census = timed("census", census.lattice_census)
case_setup.plan_layout = timed("layout", case_setup.plan_layout)
from parsph.cli import main
code = main(argv)
print(f"census {spent.get('census', 0):.3f} layout {spent.get('layout', 0):.3f}",
      file=sys.stderr)
sys.exit(code)
"""


def run_child(mode, case, dp, ranks):
    """(stdout, wall s, peak resident bytes, census s, cut + layout s) of one child."""
    cmd = [sys.executable, "-c", CHILD, mode, "info", str(case), "--set",
           f"particles.dp={dp!r}", "--ranks", str(ranks)]
    t = time.perf_counter()
    with open(os.devnull, "rb") as nothing:
        p = subprocess.Popen(cmd, cwd=ROOT, stdin=nothing, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
        out, err = p.stdout.read(), p.stderr.read()
        _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t
    code = os.waitstatus_to_exitcode(status)
    if code != 0:
        raise SystemExit(f"{mode} dp={dp}: exit {code}\n{err[-2000:]}")
    words = err.split()
    return (out, wall, usage.ru_maxrss * 1024, float(words[words.index("census") + 1]),
            float(words[words.index("layout") + 1]))


def layout_lines(out):
    return [x for x in out.splitlines() if x.startswith(("# decomposition", "#   "))]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default=str(ROOT / "runs" / "dambreak3d.toml"))
    ap.add_argument("--dp", type=float, nargs="+", default=[0.005, 0.001, 0.0005])
    ap.add_argument("--ranks", type=int, default=1024)
    ap.add_argument("--streaming-up-to", type=float, default=2e7, metavar="N",
                    help="measure the streaming census too up to N particles (it builds "
                    "every particle, O(N) time)")
    args = ap.parse_args()

    from parsph.config import load_case
    from parsph.counting import count_particles
    mib = 2 ** 20
    for dp in args.dp:
        n = count_particles(load_case(args.case, [f"particles.dp={dp!r}"])).total
        modes = ["arithmetic"] + (["streaming"] if n <= args.streaming_up_to else [])
        outs = []
        for mode in modes:
            out, wall, peak, census_s, layout_s = run_child(mode, args.case, dp, args.ranks)
            outs.append(out)
            print(f"dp {dp:g} m, {n:.3e} particles, {args.ranks} ranks, census {mode}: "
                  f"wall {wall:.2f} s, peak RSS {peak / mib:.0f} MiB, census {census_s:.2f} s, "
                  f"cut + layout {layout_s:.2f} s", flush=True)
        if len(outs) == 2:
            same = layout_lines(outs[0]) == layout_lines(outs[1]) and layout_lines(outs[0])
            print(f"dp {dp:g} m: layout lines identical: {'yes' if same else 'NO'}",
                  flush=True)


if __name__ == "__main__":
    main()
