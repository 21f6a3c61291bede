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

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np

from .kernels.space import load, separation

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


@numba.njit(cache=True)
def fill_cell_table(sorted_cell, ncx, ncy, lo, shape, cell_x, cell_row, start):
    """From the global cells of the sorted particles (ascending; grid rows of ncx cells,
    ncy rows a plane): each particle's cell column and row in the box of `shape` cells from
    global cell `lo` into cell_x and cell_row, the particles of each of the box's cells
    counted and summed into `start` (zeroed, one more entry than cells: start[c] is then
    the first particle of local cell c). Returns -1, or the first particle outside the box
    or out of order, leaving the table unfinished."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    c_previous = -1
    x = local_row = local = -1
    for i in range(sorted_cell.shape[0]):
        c = sorted_cell[i]
        if c != c_previous:      # the divisions once a cell, not once a particle
            row = c // ncx
            x = c - row * ncx - lo[0]
            z = row // ncy
            y = row - z * ncy - lo[1]
            z -= lo[2]
            if not (0 <= x < nx and 0 <= y < ny and 0 <= z < nz):
                return i
            local_row = z * ny + y
            if local_row * nx + x < local:
                return i
            local = local_row * nx + x
            c_previous = c
        cell_x[i] = x
        cell_row[i] = local_row
        start[local + 1] += 1
    for c in range(start.shape[0] - 1):
        start[c + 1] += start[c]
    return -1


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


@numba.njit(cache=True, inline="always")
def row_range(cell_start, ncx, cx, row):
    """Index range of the cells (cx-1 .. cx+1) of `row` in the sorted arrays, of those
    in the table's rows of ncx cells: cx may be one beyond either end of the row (-1 or
    ncx), the cells there being left out."""
    lo = cx - 1 if cx > 0 else 0
    hi = cx + 1 if cx < ncx - 1 else ncx - 1
    base = row * ncx
    return cell_start[base + lo], cell_start[base + hi + 1]


@numba.njit(cache=True, inline="always")
def neighbour_row_bounds(cy, cz, shape):
    """The rows around cell row (cy, cz), as ranges z0 <= z < z1, y0 <= y < y1 of
    row = z * ncy + y: visited z-major, they come in ascending (cell) order. Those of the
    table of `shape` cells (empty ranges for a row more than one layer beyond it)."""
    return (max(cz - 1, 0), min(cz + 2, shape[2]), max(cy - 1, 0), min(cy + 2, shape[1]))


@numba.njit(cache=True, inline="always")
def cell_of(px, py, pz, origin, inv_cell, shape, dim):
    """(inside the grid, cx, cy, cz) of the point (px, py, pz)."""
    cx = int(math.floor((px - origin[0]) * inv_cell))
    cz = int(math.floor((pz - origin[2]) * inv_cell))
    cy = int(math.floor((py - origin[1]) * inv_cell)) if dim == 3 else 0
    inside = 0 <= cx < shape[0] and 0 <= cy < shape[1] and 0 <= cz < shape[2]
    return inside, cx, cy, cz


@numba.njit(cache=True, inline="always")
def table_cell_of(px, py, pz, origin, inv_cell, shape, box_lo, box_shape, dim):
    """(reach, cx, cy, cz): the cell of the point (px, py, pz) in the global grid of
    lower corner `origin`, 1 / cell size `inv_cell` and `shape` cells (cell_of), as
    coordinates in a CellTable's box (its lo, shape); reach: the point is inside the grid
    and its cell is in the box or one layer beyond, so that some of its 3^D neighbour
    cells are in the box. row_range and neighbour_row_bounds clip those to the box; a
    point beyond reach would index outside the table and meets no particle of the box."""
    inside, cx, cy, cz = cell_of(px, py, pz, origin, inv_cell, shape, dim)
    cx -= box_lo[0]
    cy -= box_lo[1]
    cz -= box_lo[2]
    reach = (inside and -1 <= cx <= box_shape[0] and -1 <= cy <= box_shape[1]
             and -1 <= cz <= box_shape[2])
    return reach, cx, cy, cz


@functools.cache
def _lister(dim):
    @numba.njit(cache=True, inline="always")
    def list_neighbours(pos, i, cell_x, cell_row, cell_start, shape, radius2, index, k,
                        end):
        """The number of particles within sqrt(radius2) of particle i (i excluded), found
        in (cell, gid) order in the 3^D cells around its own; as many as fit are written
        to index[k:end] in that order (end = k: only counted). cell_start and shape: a
        CellTable's start and shape; cell_x, cell_row: the particles' cell columns and
        rows in its box (table_of_sorted)."""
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
