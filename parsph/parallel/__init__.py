"""Domain decomposition. `SerialDomain` is the one-rank implementation of the interface
the step uses; the MPI domain (the only importer of mpi4py) implements the same methods."""
from .serial import SerialDomain

__all__ = ["SerialDomain"]
