"""Global cell grid and the (cell, global id) ordering of particles.

The grid's origin and cell size are fixed by the case (not by a rank), and particles are
ordered by (global cell index, global id); so every particle meets its neighbours in the
same order whatever the decomposition (design.md property 2). Cells are numbered row by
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
