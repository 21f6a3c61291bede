"""Global cell grid and the (cell, global id) ordering of particles.

The grid's origin and cell size are fixed by the case (not by a rank), and particles are
ordered by (global cell index, global id); so every particle meets its neighbours in the
same order whatever the decomposition (docs/design.md property 2). Cells are numbered row by
row (c = cz * ncx + cx), so the three cells of a row of the 3x3 neighbourhood are one
contiguous range of the sorted arrays.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

GID_BITS = 40   # sort key = cell << 40 | gid: up to 1e12 particles, 8e6 cells


@dataclass(frozen=True)
class CellGrid:
    x0: float
    z0: float
    cell: float
    ncx: int
    ncz: int

    @classmethod
    def covering(cls, lo, hi, cell):
        ncx = max(1, int(math.ceil((hi[0] - lo[0]) / cell)))
        ncz = max(1, int(math.ceil((hi[1] - lo[1]) / cell)))
        return cls(float(lo[0]), float(lo[1]), float(cell), ncx, ncz)

    @property
    def n_cells(self):
        return self.ncx * self.ncz

    @property
    def upper(self):
        return (self.x0 + self.ncx * self.cell, self.z0 + self.ncz * self.cell)

    def inside(self, pos):
        """Boolean mask of positions strictly inside the grid."""
        ux, uz = self.upper
        return ((pos[:, 0] > self.x0) & (pos[:, 0] < ux) &
                (pos[:, 1] > self.z0) & (pos[:, 1] < uz))

    def cell_coords(self, pos):
        cx = np.floor((pos[:, 0] - self.x0) / self.cell).astype(np.int64)
        cz = np.floor((pos[:, 1] - self.z0) / self.cell).astype(np.int64)
        np.clip(cx, 0, self.ncx - 1, out=cx)
        np.clip(cz, 0, self.ncz - 1, out=cz)
        return cx, cz

    def sort_order(self, pos, gid):
        """Permutation that orders particles by (cell, gid), and the sorted cell indices."""
        cx, cz = self.cell_coords(pos)
        cell = cz * self.ncx + cx
        order = np.argsort((cell << GID_BITS) | gid, kind="stable")
        return order, cell[order]

    def cell_start(self, sorted_cell):
        """cell_start[c] .. cell_start[c+1] is the range of cell c in the sorted arrays."""
        return np.searchsorted(sorted_cell, np.arange(self.n_cells + 1)).astype(np.int64)


@numba.njit(cache=True, inline="always")
def row_range(cell_start, ncx, cx, cz_row):
    """Index range of the cells (cx-1 .. cx+1, cz_row) in the sorted arrays."""
    lo = cx - 1 if cx > 0 else 0
    hi = cx + 1 if cx < ncx - 1 else ncx - 1
    base = cz_row * ncx
    return cell_start[base + lo], cell_start[base + hi + 1]


@numba.njit(parallel=True, cache=True)
def _scan_neighbours(pos, cell_x, cell_z, cell_start, ncx, ncz, radius2, cap, counts, rows):
    """rows[i, :counts[i]] = neighbours of i within sqrt(radius2), in (cell, gid) order;
    counts[i] > cap means row i overflowed (the caller retries with a larger cap)."""
    for i in numba.prange(pos.shape[0]):
        xi = pos[i, 0]
        zi = pos[i, 1]
        c = 0
        cx = cell_x[i]
        cz = cell_z[i]
        for row in range(max(cz - 1, 0), min(cz + 2, ncz)):
            j0, j1 = row_range(cell_start, ncx, cx, row)
            for j in range(j0, j1):
                dx = xi - pos[j, 0]
                dz = zi - pos[j, 1]
                if dx * dx + dz * dz <= radius2 and j != i:
                    if c < cap:
                        rows[i, c] = j
                    c += 1
        counts[i] = c


@numba.njit(parallel=True, cache=True)
def _compact_rows(rows, start, index):
    for i in numba.prange(rows.shape[0]):
        s = start[i]
        for k in range(start[i + 1] - s):
            index[s + k] = rows[i, k]


class NeighbourListBuilder:
    """Verlet list in CSR form: the neighbours of i within `radius` (2h + skin) are
    index[start[i]:start[i+1]], in (cell, gid) order. Built once per sort and used by every
    pass of the step; valid while no particle has moved more than skin/2 since the sort.
    One scan of the 3x3 cells fills fixed-width rows; the width adapts to the largest
    neighbour count seen, so an overflow (a rescan) is rare."""

    def __init__(self, cap=64):
        self.cap = cap

    def build(self, pos, cell_x, cell_z, cell_start, ncx, ncz, radius):
        n = pos.shape[0]
        counts = np.empty(n, dtype=np.int64)
        while True:
            rows = np.empty((n, self.cap), dtype=np.int32)
            _scan_neighbours(pos, cell_x, cell_z, cell_start, ncx, ncz, radius * radius,
                             self.cap, counts, rows)
            most = int(counts.max()) if n else 0
            if most <= self.cap:
                break
            self.cap = int(most * 1.25) + 8
        start = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(counts, out=start[1:])
        index = np.empty(start[-1], dtype=np.int32)
        _compact_rows(rows, start, index)
        return start, index


def index_sorted(grid, builder, particles, sorted_cell, from_sorted_positions=False):
    """After particles were put in (cell, gid) order: their cell coordinates, the positions
    the sort was made from (pos_sorted: the current positions, or, when
    `from_sorted_positions`, the stored ones of an earlier sort being rebuilt), the cell
    ranges and the neighbour list built from those positions."""
    particles.arrays["cell_x"] = sorted_cell % grid.ncx
    particles.arrays["cell_z"] = sorted_cell // grid.ncx
    if not from_sorted_positions:
        particles.pos_sorted[:] = particles.pos
    cell_start = grid.cell_start(sorted_cell)
    nb_start, nb_index = builder.build(particles.pos_sorted, particles.cell_x,
                                       particles.cell_z, cell_start, grid.ncx, grid.ncz,
                                       grid.cell)
    return cell_start, nb_start, nb_index
