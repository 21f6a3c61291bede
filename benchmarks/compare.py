"""Side-by-side throughput of this checkout and a reference checkout, in one invocation.

    NUMBA_NUM_THREADS=1 python benchmarks/compare.py REF [--rounds N] [-- THROUGHPUT ARGS]

REF is another parsph checkout (e.g. `git worktree add /tmp/ref main`). Each round runs
REF's and then this checkout's `benchmarks/throughput.py` (each in its own process, with
PYTHONPATH pointing at its checkout, so each imports its own parsph and numba cache), the
two alternated so that a busy machine slows both alike. Every labelled figure the
benchmark prints (`full step: 20.6 ms`, `3-D pair evaluations/s per core: 3.1e+07`, ...)
is collected per section ([δR-SPH, ...], [3-D, ...]) and printed with the median over the
rounds for REF and for this checkout and their ratio, this / REF. For a rate a ratio
above 1 is faster; for the step time, below 1.
"""
from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FIGURE = re.compile(r"^(?P<label>[^:\[\]]+): (?P<value>[-+0-9.eE]+)(?: ms| x)?$")


def run_throughput(checkout, args):
    """{(section, label): value} of one run of checkout's benchmarks/throughput.py."""
    env = dict(os.environ, PYTHONPATH=str(checkout))
    script = Path(checkout) / "benchmarks" / "throughput.py"
    done = subprocess.run([sys.executable, str(script), *args], env=env, cwd=checkout,
                          capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"compare: {script} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    figures, section = {}, ""
    for line in done.stdout.splitlines():
        line = line.strip()
        if line.startswith("["):
            section = line.split("]")[0] + "]"
            continue
        m = FIGURE.match(line)
        if m and "excluded" not in line:
            figures[(section, m["label"])] = float(m["value"])
    return figures


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ref", help="the reference checkout (its benchmarks/throughput.py runs)")
    ap.add_argument("--rounds", type=int, default=2)
    argv = sys.argv[1:] if argv is None else list(argv)
    # everything after "--" goes to benchmarks/throughput.py
    cut = argv.index("--") if "--" in argv else len(argv)
    args = ap.parse_args(argv[:cut])
    extra = argv[cut + 1:]
    ref = Path(args.ref).resolve()
    if not (ref / "benchmarks" / "throughput.py").is_file():
        sys.exit(f"compare: {ref} is not a parsph checkout (no benchmarks/throughput.py)")
    if args.rounds < 1:
        sys.exit("compare: --rounds must be at least 1")
    samples = {"ref": [], "this": []}
    for k in range(args.rounds):
        for name, checkout in (("ref", ref), ("this", ROOT)):
            print(f"round {k + 1}/{args.rounds}: {name} ({checkout})", flush=True)
            samples[name].append(run_throughput(checkout, extra))
    keys = [key for key in samples["this"][0] if all(key in s for s in samples["ref"])]
    print(f"\nmedian of {args.rounds} round(s); ratio = this / ref")
    for section in dict.fromkeys(s for s, _ in keys):
        print(f"\n{section}")
        for s, label in keys:
            if s != section:
                continue
            a = statistics.median(r[(s, label)] for r in samples["ref"])
            b = statistics.median(r[(s, label)] for r in samples["this"])
            ratio = b / a if a else float("nan")
            print(f"  {label}: ref {a:.4g}  this {b:.4g}  ratio {ratio:.3f}")


if __name__ == "__main__":
    main()
