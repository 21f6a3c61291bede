"""Global cell grid and the (cell, global id) ordering of particles, in 2-D and 3-D.

The grid's origin and cell size are fixed by the case (not by a rank), and particles are
ordered by (global cell index, global id); so every particle meets its neighbours in the
same order whatever the decomposition (docs/design.md property 2). Cells are numbered with
x fastest: c = row * ncx + cx, row = cz * ncy + cy (ncy = 1, cy = 0 in 2-D). The three cells
cx-1 .. cx+1 of a row are one contiguous range of the sorted arrays, and a particle's
neighbourhood is 3 such rows in 2-D, 9 in 3-D.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np

from .kernels.space import load, separation

GID_BITS = 40   # sort key = cell << 40 | gid: up to 1e12 particles, 8e6 cells


@dataclass(frozen=True)
class CellGrid:
    origin: tuple       # lower corner, (x0, z0) or (x0, y0, z0) [m]
    cell: float         # cell size [m]
    counts: tuple       # cells along each axis, (ncx, ncz) or (ncx, ncy, ncz)

    @classmethod
    def covering(cls, lo, hi, cell):
        counts = tuple(max(1, int(math.ceil((h - l) / cell))) for l, h in zip(lo, hi))
        return cls(tuple(float(v) for v in lo), float(cell), counts)

    @property
    def dim(self):
        return len(self.counts)

    @property
    def x0(self):
        return self.origin[0]

    @property
    def z0(self):
        return self.origin[-1]

    @property
    def ncx(self):
        return self.counts[0]

    @property
    def ncy(self):
        return self.counts[1] if self.dim == 3 else 1

    @property
    def ncz(self):
        return self.counts[-1]

    @property
    def shape3(self):
        """(ncx, ncy, ncz) with ncy = 1 in 2-D: the form the kernels take."""
        return np.array([self.ncx, self.ncy, self.ncz], dtype=np.int64)

    @property
    def origin3(self):
        """(x0, y0, z0) with y0 = 0 in 2-D."""
        y0 = self.origin[1] if self.dim == 3 else 0.0
        return np.array([self.x0, y0, self.z0])

    @property
    def n_cells(self):
        return self.ncx * self.ncy * self.ncz

    @property
    def upper(self):
        return tuple(o + n * self.cell for o, n in zip(self.origin, self.counts))

    def inside(self, pos):
        """Boolean mask of positions strictly inside the grid."""
        mask = np.ones(len(pos), dtype=bool)
        for d, (lo, hi) in enumerate(zip(self.origin, self.upper)):
            mask &= (pos[:, d] > lo) & (pos[:, d] < hi)
        return mask

    def cell_coords(self, pos):
        """Integer cell coordinates per axis (clipped to the grid), one array per axis."""
        out = []
        for d, (o, n) in enumerate(zip(self.origin, self.counts)):
            c = np.floor((pos[:, d] - o) / self.cell).astype(np.int64)
            np.clip(c, 0, n - 1, out=c)
            out.append(c)
        return out

    def cell_index(self, pos):
        coords = self.cell_coords(pos)
        row = coords[-1] * self.ncy + (coords[1] if self.dim == 3 else 0)
        return row * self.ncx + coords[0]

    def sort_order(self, pos, gid):
        """Permutation that orders particles by (cell, gid), and the sorted cell indices."""
        cell = self.cell_index(pos)
        order = np.argsort((cell << GID_BITS) | gid, kind="stable")
        return order, cell[order]

    def cell_start(self, sorted_cell):
        """cell_start[c] .. cell_start[c+1] is the range of cell c in the sorted arrays."""
        return np.searchsorted(sorted_cell, np.arange(self.n_cells + 1)).astype(np.int64)


@numba.njit(cache=True, inline="always")
def row_range(cell_start, ncx, cx, row):
    """Index range of the cells (cx-1 .. cx+1) of `row` in the sorted arrays."""
    lo = cx - 1 if cx > 0 else 0
    hi = cx + 1 if cx < ncx - 1 else ncx - 1
    base = row * ncx
    return cell_start[base + lo], cell_start[base + hi + 1]


@numba.njit(cache=True, inline="always")
def neighbour_row_bounds(cy, cz, shape):
    """The rows around cell row (cy, cz), as ranges z0 <= z < z1, y0 <= y < y1 of
    row = z * ncy + y: visited z-major, they come in ascending (cell) order."""
    return (max(cz - 1, 0), min(cz + 2, shape[2]), max(cy - 1, 0), min(cy + 2, shape[1]))


@numba.njit(cache=True, inline="always")
def cell_of(px, py, pz, origin, inv_cell, shape, dim):
    """(inside the grid, cx, cy, cz) of the point (px, py, pz)."""
    cx = int(math.floor((px - origin[0]) * inv_cell))
    cz = int(math.floor((pz - origin[2]) * inv_cell))
    cy = int(math.floor((py - origin[1]) * inv_cell)) if dim == 3 else 0
    inside = 0 <= cx < shape[0] and 0 <= cy < shape[1] and 0 <= cz < shape[2]
    return inside, cx, cy, cz


@functools.cache
def _lister(dim):
    @numba.njit(cache=True, inline="always")
    def list_neighbours(pos, i, cell_x, cell_row, cell_start, shape, radius2, index, k,
                        end):
        """The number of particles within sqrt(radius2) of particle i (i excluded), found
        in (cell, gid) order in the 3^D cells around its own; as many as fit are written
        to index[k:end] in that order (end = k: only counted)."""
        ncx = shape[0]
        ncy = shape[1]
        xi, yi, zi = load(pos, i, dim)
        c = 0
        cx = cell_x[i]
        z0, z1, y0, y1 = neighbour_row_bounds(cell_row[i] % ncy, cell_row[i] // ncy, shape)
        for rz in range(z0, z1):
            for ry in range(y0, y1):
                j0, j1 = row_range(cell_start, ncx, cx, rz * ncy + ry)
                for j in range(j0, j1):
                    if separation(pos, xi, yi, zi, j, dim)[3] <= radius2 and j != i:
                        if k + c < end:
                            index[k + c] = j
                        c += 1
        return c
    return list_neighbours


@functools.cache
def _scanner(dim):
    list_neighbours = _lister(dim)

    @numba.njit(parallel=True, cache=True)
    def scan_neighbours(pos, rows, cell_x, cell_row, cell_start, shape, radius2, start,
                        index, fill):
        """The neighbours within sqrt(radius2) of every particle i in `rows`, in (cell,
        gid) order: without `fill`, their number into start[i + 1]; with it, the neighbours
        themselves into index[start[i]:start[i + 1]] (start the running sum of the counts).
        The other particles keep start[i + 1] = 0: an empty list."""
        for row in numba.prange(rows.shape[0]):
            i = rows[row]
            if fill:
                list_neighbours(pos, i, cell_x, cell_row, cell_start, shape, radius2, index,
                                np.int64(start[i]), np.int64(start[i + 1]))
            else:
                start[i + 1] = list_neighbours(pos, i, cell_x, cell_row, cell_start, shape,
                                               radius2, index, 0, 0)
    return scan_neighbours


@functools.cache
def _appender(dim):
    list_neighbours = _lister(dim)

    @numba.njit(cache=True)
    def append_neighbours(pos, rows, cell_x, cell_row, cell_start, shape, radius2, start,
                          index, row0, k0):
        """One scan, in the order of `rows` (ascending): from rows[row0] on, the
        neighbours within sqrt(radius2) of each particle i are appended to index from
        position k0, in (cell, gid) order, and their number goes into start[i + 1]. Stops
        at the first particle whose list does not fit in `index`; returns (the row it
        stopped at, or len(rows), entries used), so the caller can grow `index` and go on
        from there. The same lists as `scan_neighbours`, with one scan instead of two."""
        capacity = index.shape[0]
        k = k0
        for row in range(row0, rows.shape[0]):
            i = rows[row]
            c = list_neighbours(pos, i, cell_x, cell_row, cell_start, shape, radius2, index,
                                k, capacity)
            if k + c > capacity:
                return row, k
            start[i + 1] = c
            k += c
        return rows.shape[0], k
    return append_neighbours


#: room for this many times the previous list's entries when a single-pass build starts;
#: a list that outgrows it doubles its room and goes on
LIST_ROOM = 1.05


class NeighbourListBuilder:
    """Verlet list in CSR form: the neighbours of i within `radius` (2h + skin) are
    index[start[i]:start[i+1]], in (cell, gid) order. Built once per sort and used by every
    pass of the step; valid while no particle has moved more than skin/2 since the sort.
    Only the particles of `rows` get a list: a rank lists its owned particles, whose sums
    are its results, and leaves its halo copies (whose neighbourhoods it holds only in
    part) with none. The list is built in place, with no buffer of fixed-width rows, in
    one of two ways that give the same list:
    - with several numba threads, two parallel scans of the 3^D cells: the first counts
      each particle's neighbours, the second writes them where the running sum of the
      counts puts them;
    - on one thread (a rank of an MPI run), one scan that appends each list to the last,
      into room for LIST_ROOM times the previous build's entries (the first build takes
      the two scans), trimmed in place at the end. The neighbour scans are most of a
      sort, and a violent flow sorts every few steps: one scan instead of two takes a
      quarter off a sort (docs/performance.md)."""

    def __init__(self):
        self.previous_entries = 0

    def build(self, pos, rows, cell_x, cell_row, cell_start, shape, radius):
        n = pos.shape[0]
        start = np.zeros(n + 1, dtype=np.uint64)
        r2 = radius * radius
        ascending = rows.shape[0] < 2 or bool(np.all(rows[1:] > rows[:-1]))
        if numba.get_num_threads() == 1 and self.previous_entries and ascending:
            index = self._append(pos, rows, cell_x, cell_row, cell_start, shape, r2, start)
        else:
            scan = _scanner(pos.shape[1])
            index = np.empty(0, dtype=np.uint32)
            scan(pos, rows, cell_x, cell_row, cell_start, shape, r2, start, index, False)
            np.cumsum(start, out=start)
            index = np.empty(int(start[-1]), dtype=np.uint32)
            scan(pos, rows, cell_x, cell_row, cell_start, shape, r2, start, index, True)
        self.previous_entries = len(index)
        return start, index

    def _append(self, pos, rows, cell_x, cell_row, cell_start, shape, r2, start):
        append = _appender(pos.shape[1])
        index = np.empty(int(LIST_ROOM * self.previous_entries) + 64, dtype=np.uint32)
        row, used = 0, 0
        while True:
            row, used = append(pos, rows, cell_x, cell_row, cell_start, shape, r2, start,
                               index, row, used)
            if row == rows.shape[0]:
                break
            grown = np.empty(2 * len(index), dtype=np.uint32)
            grown[:used] = index[:used]
            index = grown
        np.cumsum(start, out=start)
        index.resize(used, refcheck=False)   # in place: the room beyond is given back
        return index


def index_sorted(grid, builder, particles, sorted_cell, listed, from_sorted_positions=False):
    """After particles were put in (cell, gid) order: their cell column and row, the
    positions the sort was made from (pos_sorted: the current positions, or, when
    `from_sorted_positions`, the stored ones of an earlier sort being rebuilt), the cell
    ranges and the neighbour list, built from those positions for the rows `listed`."""
    if not from_sorted_positions:
        particles.pos_sorted[:] = particles.pos
    cell_start = grid.cell_start(sorted_cell)
    nb_start, nb_index = builder.build(particles.pos_sorted, listed, sorted_cell % grid.ncx,
                                       sorted_cell // grid.ncx, cell_start, grid.shape3,
                                       grid.cell)
    return cell_start, nb_start, nb_index
