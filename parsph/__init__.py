"""parsph: MPI-parallel weakly-compressible SPH for long-duration liquid sloshing."""
__version__ = "0.1.0"
