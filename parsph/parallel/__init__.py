"""Domain decomposition. `SerialDomain` is the one-rank implementation of the interface
the step uses; `parallel.mpi.MPIDomain` (the only importer of mpi4py) implements the same
methods on several ranks. `make_domain` picks one."""
from __future__ import annotations

import os
import sys

from .serial import SerialDomain

__all__ = ["SerialDomain", "make_domain", "launched_under_mpi", "abort_all", "world"]

_LAUNCHER_VARS = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK", "MPI_LOCALNRANKS")


def launched_under_mpi():
    return "mpi4py" in sys.modules or any(v in os.environ for v in _LAUNCHER_VARS)


def world():
    """(rank, size) of this process; (0, 1) outside MPI."""
    if not launched_under_mpi():
        return 0, 1
    from mpi4py import MPI
    return MPI.COMM_WORLD.rank, MPI.COMM_WORLD.size


def make_domain(grid=None, rebalance_threshold=1.05):
    """The Domain for this process's MPI world (grid None: set it later with set_grid)."""
    rank, size = world()
    if size == 1:
        return SerialDomain(grid)
    from .mpi import MPIDomain
    return MPIDomain(grid, rebalance_threshold=rebalance_threshold)


def abort_all(code):
    """End every rank of the job (used after an error on some ranks only)."""
    if world()[1] > 1:
        from mpi4py import MPI
        sys.stdout.flush()
        sys.stderr.flush()
        MPI.COMM_WORLD.Abort(code)
