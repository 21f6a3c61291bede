"""The integer codes that particles carry and that the kernels, the parallel layer and the
host code compare against: particle kinds (`kind`), free-surface categories (`cat`) and
why a fluid particle was removed (`lost_reason`). A module of constants only, imported
by every layer and importing nothing.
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
