"""Where the time of a step goes: each kernel and each solver piece, per step and as a
share of the step, for one rank.

    NUMBA_NUM_THREADS=1 python benchmarks/profile_step.py [CASE.toml] [--steps N]
                                                          [--set k=v ...]
    NUMBA_NUM_THREADS=1 mpiexec -n 2 python -m mpi4py benchmarks/profile_step.py ...

Default: SPHERIC Test 10 (`runs/spheric10.toml`) with its own scheme keys; `--set` turns
schemes on (e.g. `--set scheme.divergence=vem+ --set scheme.vcs=true`). The kernels are
compiled (or loaded from numba's cache) by warm-up steps first. Then every kernel of the
solver's kernel set, the fluid interaction, the Tait pressure, and the solver pieces that
run outside the kernels (wall placement, CFL maxima, skin test, sort, halo refresh, the
step's reductions) are wrapped with a timer for N steps. A piece that calls a timed kernel
is shown without that kernel's time (exclusive times), so the rows add up to the step;
"rest of the step" is what no row covers (numpy copies and masks of `Solver.step`). Prints
one labelled line per row, `name: ms per step, % of step`, largest first, and `full step:
... ms`. On
several ranks it prints one column per rank instead (the owned and halo particles, each
row's ms per step): the piece whose times differ is the one that unbalances the ranks,
and the faster rank's wait shows in "halo refresh" and "reductions".
"""
from __future__ import annotations

import argparse
import time
from collections import defaultdict
from pathlib import Path

from parsph import integrator
from parsph.config import load_case
from parsph.schemes import scheme_label
from parsph.simulation import build_solver

ROOT = Path(__file__).resolve().parent.parent
SOLVER_PIECES = ("place_walls", "local_dt_maxima", "local_move", "sort", "owned_rows",
                 "account_lost")


class Timers:
    """Exclusive wall time per name: a timed call inside another is charged to itself
    only."""

    def __init__(self):
        self.total = defaultdict(float)
        self.stack = []

    def wrap(self, name, fn):
        def timed(*args, **kwargs):
            self.stack.append(0.0)
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent = time.perf_counter() - t0
                inner = self.stack.pop()
                self.total[name] += spent - inner
                if self.stack:
                    self.stack[-1] += spent
        return timed


def instrument(solver, timers):
    """Replace the solver's kernels and pieces by timed wrappers (this process only)."""
    k = solver.k
    for name, fn in list(vars(k).items()):
        if callable(fn) and name != "fluid_interaction":
            setattr(k, name, timers.wrap(name, fn))
    solver.interaction = timers.wrap("fluid_interaction", solver.interaction)
    for name in SOLVER_PIECES:
        setattr(solver, name, timers.wrap(name, getattr(solver, name)))
    domain = solver.domain
    domain.refresh = timers.wrap("halo refresh", domain.refresh)
    # the step's folded reductions (CFL maxima, skin test, losses, stop vote)
    domain.allmax_each = timers.wrap("reductions", domain.allmax_each)
    for name in ("tait_pressure", "largest", "largest_norm", "largest_distance",
                 "place_rows", "rotate_rows", "copy_rows"):
        if hasattr(integrator, name):
            setattr(integrator, name, timers.wrap(name, getattr(integrator, name)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", nargs="?", default=str(ROOT / "runs" / "spheric10.toml"))
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args()
    if args.steps < 1:
        raise SystemExit("profile_step: --steps must be at least 1")
    case = load_case(args.case, args.set)
    s = build_solver(case)
    for _ in range(args.warmup):
        s.step()
    timers = Timers()
    instrument(s, timers)
    t0 = time.perf_counter()
    for _ in range(args.steps):
        s.step()
    step_ms = (time.perf_counter() - t0) / args.steps * 1e3
    rows = {name: t / args.steps * 1e3 for name, t in timers.total.items()}
    rows["rest of the step"] = step_ms - sum(rows.values())
    dom = s.domain
    owned = int(s.owned_all.size)
    every = dom.allgather((rows, step_ms, owned, s.p.n - owned))
    if dom.rank != 0:
        return
    if dom.size == 1:
        print(f"[{scheme_label(case)}, {s.p.n} particles, D = {s.dim}, {args.steps} steps, "
              f"{s.n_sorts} sorts]")
        for name, ms in sorted(rows.items(), key=lambda kv: -kv[1]):
            print(f"{name}: {ms:.3f} ms per step, {100 * ms / step_ms:.1f} %")
        print(f"full step: {step_ms:.2f} ms")
        return
    # several ranks: one column per rank, so an unbalanced piece stands out (a faster rank
    # waits for the slower one inside "halo refresh")
    names = sorted({n for r in every for n in r[0]}, key=lambda n: -max(r[0].get(n, 0.0)
                                                                          for r in every))
    print(f"[{scheme_label(case)}, D = {s.dim}, {dom.size} ranks, {args.steps} steps, "
          f"{s.n_sorts} sorts; ms per step per rank]")
    print(f"{'owned + halo particles':28s}" + "".join(f"{f'{o} + {h}':>16s}"
                                                      for _, _, o, h in every))
    for name in names:
        print(f"{name:28s}" + "".join(f"{r[0].get(name, 0.0):16.3f}" for r in every))
    print(f"{'full step':28s}" + "".join(f"{r[1]:16.2f}" for r in every))


if __name__ == "__main__":
    main()
