"""Every kernel of one dimension, by name: `kernel_set(dim).fluid_interaction`, ...

Each kernel module's `build(dim)` compiles its kernels for D = 2 or 3 (cached on disk by
numba per dimension); this gathers them in one namespace for the solver.
"""
import functools
from types import SimpleNamespace

from . import fluid, integration, ppe, probes, shifting, surface, vcs

MODULES = (fluid, integration, ppe, probes, shifting, surface, vcs)


@functools.cache
def kernel_set(dim):
    if dim not in (2, 3):
        raise ValueError(f"dimension {dim}: 2 or 3")
    merged = {}
    for module in MODULES:
        merged.update(vars(module.build(dim)))
    return SimpleNamespace(**merged)
