"""Numba kernels: plain functions over structure-of-arrays, no classes, no I/O, no MPI.

Every kernel is written once for both dimensions: a module's ``build(dim)`` returns its
kernels compiled for D = 2 (columns x, z) or D = 3 (columns x, y, z), the dimension being
a constant of the compiled code (parsph.kernels.space). This module names the integer
codes the kernels and their callers compare against.
"""
# particle kinds (the `kind` array)
FLUID = 0
WALL = 1
LOST = 2          # flagged out this step, ignored by every kernel, removed at the next sort

# free-surface categories (the `cat` array; docs/theory.md §8.2)
SPLASH = 0
FREE_SURFACE = 1
SURFACE_VICINITY = 2
INNER = 3
WALL_VICINITY = 4   # also the category of every wall particle

# why the corrector removed a fluid particle (the `lost_reason` array; 0 = kept)
LOST_DENSITY = 1
LOST_MOVED = 2
LOST_DOMAIN = 3
LOST_NAN = 4
LOST_REASONS = {LOST_DENSITY: "density out of range", LOST_MOVED: "moved too far in one step",
                LOST_DOMAIN: "left the domain", LOST_NAN: "non-finite state"}
