"""Driver for the failure tests (run under mpiexec): a fault on rank 1 only.

    python -m mpi4py tests/mpi/fault.py nan|raise CASE OUT
nan:   a NaN in one fluid particle's density on rank 1 after 5 steps; the run must stop
       on every rank (the lost-particle limit is 0 for this test).
raise: an exception on rank 1 after 5 steps; `python -m mpi4py` must abort every rank.
"""
import sys

import numpy as np

from parsph.config import load_case
from parsph.integrator import RunStopped
from parsph.codes import FLUID
from parsph.parallel import world
from parsph.simulation import Run

mode, case_path, out = sys.argv[1:4]
case = load_case(case_path, ["limits.max_lost_fraction=0.0", "time.max_steps=200"])
run = Run(case, out, echo=False)
solver = run.solver
rank = world()[0]
step = solver.step


def faulty_step(*args):
    agreed = step(*args)
    if rank == 1 and solver.step_count == 5:
        if mode == "raise":
            raise RuntimeError("injected failure on rank 1")
        own = np.flatnonzero(solver.domain.owned(solver.p) & (solver.p.kind == FLUID))
        solver.p.rho[own[len(own) // 2]] = np.nan
    return agreed


solver.step = faulty_step
try:
    run.run()
except RunStopped as e:
    print(f"rank {rank}: run stopped: {e}", flush=True)
    sys.exit(3)
print(f"rank {rank}: finished without noticing the fault", flush=True)
sys.exit(0)
