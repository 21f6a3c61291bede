"""Global cell grid and the (cell, global id) ordering of particles, in 2-D and 3-D.

The grid's origin and cell size are fixed by the case (not by a rank), and particles are
ordered by (global cell index, global id); so every particle meets its neighbours in the
same order whatever the decomposition (docs/design.md property 2). Cells are numbered with
x fastest: c = row * ncx + cx, row = cz * ncy + cy (ncy = 1, cy = 0 in 2-D). The three cells
cx-1 .. cx+1 of a row are one contiguous range of the sorted arrays, and a particle's
neighbourhood is 3 such rows in 2-D, 9 in 3-D.

The ranges of the cells are held for one box of the grid only (CellTable), the box a rank's
particles can occupy, so that no rank holds an array the size of the whole grid (8 B a
cell: 8.3 GB for the 1.04e9 cells of the 3-D dam break at dp = 0.5 mm). The cell of a
point is still computed from the global origin and cell size; only its integer
coordinates are offset into the box. Within a box, the order of cells by local (z, y, x)
coordinates is their global order, so the sorted arrays and every neighbourhood come out
as with a table of the whole grid; a neighbour cell the box leaves out holds no particle
of the rank.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from .kernels.cells import appender, fill_cell_table, scanner

KEY_BITS = 63   # a sort key packs a cell and a gid into one non-negative int64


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
        order = sort_by_cell_and_gid(cell, gid, self.n_cells)
        return order, cell[order]

    def whole_box(self):
        """(lo, hi) of the box of every cell of the grid, as Blocks.halo_box gives a box."""
        return np.zeros(self.dim, np.int64), np.asarray(self.counts, np.int64)

    def as_3d(self, cells, fill):
        """A per-axis int64 vector of length D as (x, y, z), with y = fill in 2-D."""
        cells = np.asarray(cells, np.int64)
        return cells if self.dim == 3 else np.array([cells[0], fill, cells[1]], np.int64)


def sort_by_cell_and_gid(cell, gid, n_cells):
    """Permutation that orders particles by (cell, gid), cell in [0, n_cells), gid >= 0.
    One key cell << b | gid, b the bits of the largest gid, is a single sort when it fits
    in 63 bits (with gids below 1e9, grids of up to 8.6e9 cells); beyond, the two keys
    are sorted together. Both give the one (cell, gid) order, so neither the rank count
    nor the grid's size changes which particle comes where."""
    gid_bits = int(gid.max()).bit_length() if len(gid) else 0
    if (int(n_cells) - 1).bit_length() + gid_bits <= KEY_BITS:
        order = np.argsort((cell << gid_bits) | gid, kind="stable")
    else:
        order = np.lexsort((gid, cell))
    return order


@dataclass(frozen=True)
class CellTable:
    """The range of each cell of a box of the grid in the sorted arrays: the particles of
    the cell at local coordinates (x, y, z) are start[c] .. start[c + 1] - 1 with
    c = (z * ny + y) * nx + x, for the global cell lo + (x, y, z). Only the box's cells have
    an entry (8 B each): the kernels skip the neighbour cells outside it, so the box must
    hold every cell with a particle in the sorted arrays (table_of_sorted checks)."""
    lo: np.ndarray       # (3,) int64: the box's first global cell (cx, cy, cz), cy = 0 in 2-D
    shape: np.ndarray    # (3,) int64: the box's cells (nx, ny, nz), ny = 1 in 2-D
    start: np.ndarray    # (nx ny nz + 1,) int64


def table_of_sorted(grid, sorted_cell, lo, hi):
    """(CellTable of the box lo <= cell < hi (one int per axis, as Blocks.halo_box gives
    it), cell_x, cell_row): the table of the particles whose sorted global cells are
    `sorted_cell`, and their cell columns and rows in the box, what the neighbour kernels
    take with the table. A particle outside the box or out of cell order is a broken
    invariant of the caller (a rank holds only particles of its box grown by one layer,
    sorted): an error, not a silent read beyond the table or a wrong range."""
    lo3 = grid.as_3d(lo, 0)
    shape3 = grid.as_3d(np.asarray(hi, np.int64) - np.asarray(lo, np.int64), 1)
    start = np.zeros(int(np.prod(shape3)) + 1, np.int64)
    n = len(sorted_cell)
    cell_x = np.empty(n, np.int64)
    cell_row = np.empty(n, np.int64)
    bad = fill_cell_table(np.ascontiguousarray(sorted_cell, dtype=np.int64), grid.ncx,
                          grid.ncy, lo3, shape3, cell_x, cell_row, start)
    if bad >= 0:
        raise ValueError(f"particle {bad} of {n} (global cell {int(sorted_cell[bad])}) is "
                         f"outside the cell box {[int(v) for v in lo]} .. "
                         f"{[int(v) for v in hi]} or out of order")
    return CellTable(lo3, shape3, start), cell_x, cell_row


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
            scan = scanner(pos.shape[1])
            index = np.empty(0, dtype=np.uint32)
            scan(pos, rows, cell_x, cell_row, cell_start, shape, r2, start, index, False)
            np.cumsum(start, out=start)
            index = np.empty(int(start[-1]), dtype=np.uint32)
            scan(pos, rows, cell_x, cell_row, cell_start, shape, r2, start, index, True)
        self.previous_entries = len(index)
        return start, index

    def _append(self, pos, rows, cell_x, cell_row, cell_start, shape, r2, start):
        append = appender(pos.shape[1])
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


def index_sorted(grid, builder, particles, sorted_cell, listed, box,
                 from_sorted_positions=False):
    """After particles were put in (cell, gid) order: the positions the sort was made from
    (pos_sorted: the current positions, or, when `from_sorted_positions`, the stored ones
    of an earlier sort being rebuilt), the CellTable of the cells of `box` ((lo, hi), which
    holds every particle's cell) and the neighbour list, built from those positions for
    the rows `listed`."""
    if not from_sorted_positions:
        particles.pos_sorted[:] = particles.pos
    table, cell_x, cell_row = table_of_sorted(grid, sorted_cell, *box)
    nb_start, nb_index = builder.build(particles.pos_sorted, listed, cell_x, cell_row,
                                       table.start, table.shape, grid.cell)
    return table, nb_start, nb_index
