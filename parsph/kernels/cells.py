"""The cell kernels of the neighbour search: a particle's or a point's cell, the ranges of
the 3^D cells around it in a cell table, the table filled from the sorted cells, and the
scans that list every particle's neighbours within a radius in (cell, gid) order
(parsph.neighbors builds the grid, the tables and the lists from them). Cells are
numbered x fastest: c = row * ncx + cx, row = cz * ncy + cy (ncy = 1, cy = 0 in 2-D).
"""
import functools
import math

import numba
import numpy as np

from .space import load, separation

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
def lister(dim):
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
def scanner(dim):
    list_neighbours = lister(dim)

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
def appender(dim):
    list_neighbours = lister(dim)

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
