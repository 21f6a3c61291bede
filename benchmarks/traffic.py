"""What a step sends between ranks, for benchmarks/scaling.py and benchmarks/scaling_model.py:
the halo refreshes and reductions of a step (counted on one rank by wrapping the Domain's
methods), and the owned and halo particles of each rank of a decomposition at t = 0
(parsph.parallel.decomposition, the code the MPI domain runs).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from parsph.derivation import derive
from parsph.codes import FLUID, WALL
from parsph.parallel.decomposition import (CellCensus, bisect, layout_counts, local_layer_work,
                                          particle_work)
from parsph.simulation import build_solver

REDUCTIONS = ("allmax", "allmax_each", "allmin", "allsum", "exact_sums", "from_owners",
              "allgather")


@dataclass(frozen=True)
class StepTraffic:
    refreshes: float            # halo refreshes per step (each: one message per peer)
    halo_bytes: float           # bytes sent per halo particle per step (all refreshes)
    reductions: float           # collective reductions per step
    sorts: float                # re-sorts per step (migration + halo rebuild + list)
    row_bytes: int              # bytes of one particle's fields (a halo rebuild sends them)
    step_s: float               # one-rank step time [s]
    particles: int


def step_traffic(case, steps=30, warmup=3):
    """StepTraffic of `case` on one rank, averaged over `steps` steps after `warmup`."""
    import time
    s = build_solver(case)
    for _ in range(warmup):
        s.step()
    d = s.domain
    tally = {"refreshes": 0, "bytes": 0, "reductions": 0}

    def refresh(particles, *names):
        tally["refreshes"] += 1
        tally["bytes"] += sum(particles.arrays[n][:1].nbytes for n in names)

    def refresh_arrays(*arrays):
        tally["refreshes"] += 1
        tally["bytes"] += sum(a[:1].nbytes for a in arrays)

    def counted(fn):
        def wrapper(*a, **k):
            tally["reductions"] += 1
            return fn(*a, **k)
        return wrapper
    d.refresh, d.refresh_arrays = refresh, refresh_arrays
    for name in REDUCTIONS:
        setattr(d, name, counted(getattr(d, name)))
    sorts0 = s.n_sorts
    t0 = time.perf_counter()
    for _ in range(steps):
        s.step()
    step_s = (time.perf_counter() - t0) / steps
    row = sum(a[:1].nbytes for a in s.p.arrays.values())
    return StepTraffic(tally["refreshes"] / steps, tally["bytes"] / steps,
                       tally["reductions"] / steps, (s.n_sorts - sorts0) / steps, row,
                       step_s, s.p.n)


def initial_cells(case):
    """(grid, cell coordinates, work) of the particles of `case` at t = 0."""
    from parsph import case_setup
    walls, _, fluid = case_setup.tank_geometry(case)
    motion = case_setup.build_motion(case)
    grid = case_setup.build_grid(case, derive(case), motion)
    kind = np.concatenate([np.full(len(fluid), FLUID, np.int8),
                           np.full(len(walls), WALL, np.int8)])
    coords = grid.cell_coords(motion.place(np.concatenate([fluid, walls]), 0.0)[0])
    return grid, coords, particle_work(kind, grid.dim)


def layout(grid, coords, work, ranks, method):
    """(blocks, LayoutCounts) of `ranks` ranks by `method`."""
    blocks = bisect(grid.counts, ranks, local_layer_work(coords, work), method)
    return blocks, layout_counts(blocks, grid.counts, CellCensus.of_particles(coords, work))
