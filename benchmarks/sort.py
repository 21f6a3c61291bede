"""What a sort costs, one rank: the (cell, gid) reordering and the neighbour list build that
a step does whenever a particle has moved past half the skin (in a violent flow every few
steps), for this checkout and, with --ref, a reference checkout in the same invocation.

    NUMBA_NUM_THREADS=1 python benchmarks/sort.py [CASE.toml [--set k=v ...] |
                                                  --checkpoint CKPT.h5] [--sorts N]
                                                  [--rounds R] [--ref REF]

Default case: the 3-D SPHERIC Test 10 tank at dp = 6 mm (runs/spheric10_3d.toml with
particles.dp=0.006: 122,136 particles) at t = 0; --checkpoint times the sorts of a run's
state instead (e.g. at an impact, where the particles have left their lattice). Prints,
per checkout, the medians over the rounds of

    sort: ... ms                                 mean of N sorts, after one that compiles
    neighbour list entries per particle: ...
    sort peak RSS above the state's: ... B per particle
                                                 the high-water mark over those sorts
                                                 above the resident set before them

and with --ref also `sort, this / REF: ... x` (below 1 is faster). Each round runs REF
and this checkout in their own processes (PYTHONPATH = the checkout), alternated so that
a busy machine slows both alike. Linux only (reads and resets /proc/self's RSS marks).
"""
from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FIGURE = re.compile(r"^(?P<label>[^:]+): (?P<value>[-+0-9.eE]+)(?P<unit>.*)$")


def build(args):
    """The Solver of the case at t = 0 or of the checkpoint's state (serial domain)."""
    from parsph.parallel import SerialDomain
    from parsph.simulation import build_solver
    if args.checkpoint:
        from parsph.io.checkpoint import read_checkpoint
        from parsph.restart import case_from_checkpoint
        fields, attrs = read_checkpoint(args.checkpoint, SerialDomain(None))
        _, case = case_from_checkpoint(attrs, [], ROOT / "runs")
        return build_solver(case, SerialDomain(None), (fields, attrs))
    from parsph.config import load_case
    return build_solver(load_case(args.case, args.set), SerialDomain(None))


def measure(args):
    """Print this process's figures: the mean of --sorts sorts after one warm-up sort."""
    from memory import status_kib as rss_bytes   # benchmarks/memory.py's /proc reader
    s = build(args)
    s.sort(between_steps=True)      # compiles (or loads) the kernels
    Path("/proc/self/clear_refs").write_text("5")     # the high-water mark starts again
    before = rss_bytes("VmRSS")
    t0 = time.perf_counter()
    for _ in range(args.sorts):
        s.sort(between_steps=True)
    ms = (time.perf_counter() - t0) / args.sorts * 1e3
    print(f"sort: {ms:.2f} ms")
    print(f"neighbour list entries per particle: {len(s.domain.nb_index) / s.p.n:.1f}")
    print(f"sort peak RSS above the state's: {(rss_bytes('VmHWM') - before) / s.p.n:.0f} "
          f"B per particle")


def figures_of(checkout, argv):
    env = dict(os.environ, PYTHONPATH=str(checkout))
    done = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--measure",
                           *argv], env=env, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"sort: the measurement in {checkout} failed:\n{done.stderr[-2000:]}")
    return {m["label"]: (float(m["value"]), m["unit"]) for line in done.stdout.splitlines()
            if (m := FIGURE.match(line.strip()))}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", nargs="?", default=str(ROOT / "runs" / "spheric10_3d.toml"))
    ap.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                    help="case overrides (default for the default case: particles.dp=0.006)")
    ap.add_argument("--checkpoint", help="time the sorts of this checkpoint's state")
    ap.add_argument("--sorts", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--ref", help="a reference parsph checkout to compare with")
    ap.add_argument("--measure", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.sorts < 1 or args.rounds < 1:
        sys.exit("sort: --sorts and --rounds must be at least 1")
    if args.set is None:
        args.set = ["particles.dp=0.006"] if args.case == ap.get_default("case") else []
    if args.measure:
        return measure(args)
    argv = [args.case, "--sorts", str(args.sorts), *(f"--set={kv}" for kv in args.set)]
    if args.checkpoint:
        argv += ["--checkpoint", str(Path(args.checkpoint).resolve())]
    checkouts = {"this": ROOT} | ({"REF": Path(args.ref).resolve()} if args.ref else {})
    rounds = {name: [] for name in checkouts}
    for _ in range(args.rounds):
        for name in reversed(checkouts):     # REF first, then this checkout
            rounds[name].append(figures_of(checkouts[name], argv))
    medians = {name: {label: statistics.median(r[label][0] for r in got)
                      for label in got[0]} for name, got in rounds.items()}
    for name, got in medians.items():
        print(f"[{name}: {checkouts[name]}]")
        for label, value in got.items():
            print(f"{label}: {value:g}{rounds[name][0][label][1]}")
    if args.ref:
        print(f"sort, this / REF: {medians['this']['sort'] / medians['REF']['sort']:.3f} x")


if __name__ == "__main__":
    main()
