"""Kernel interpolation at arbitrary points (probes, gauges; docs/theory.md §11).

    S(x) = sum_j V_j W(x - x_j),    f(x) = sum_j f_j V_j W(x - x_j) / S(x)   (Shepard)

over the selected particle kinds within 2h. `build(dim)` returns it for D = 2 or 3.
"""
import functools
import math
from types import SimpleNamespace

import numba

from .cells import neighbour_row_bounds, row_range, table_cell_of
from ..codes import FLUID, WALL
from .space import load, separation
from .wendland import wendland_w


@functools.cache
def build(dim):
    @numba.njit(cache=True)
    def shepard_at_points(points, P, values, include_walls, origin, inv_cell, shape,
                          box_lo, box_shape, cell_start, kc, out_value, out_sum):
        """out_sum[k] = S(points[k]) and out_value[k] = sum_j values_j V_j W there (the
        caller divides, after summing over ranks). Fluid particles always count; wall
        particles when include_walls. origin, inv_cell, shape: the global cell grid's
        lower corner, 1 / cell size and cell counts (CellGrid.origin3, shape3); box_lo,
        box_shape, cell_start: the CellTable of P's cells (lo, shape, start). A point
        outside the grid, or whose neighbour cells are all outside the table's box, has
        no particle: zero sums."""
        pos = P.pos
        rho = P.rho
        mass = P.mass
        kind = P.kind
        for k in range(points.shape[0]):
            px, py, pz = load(points, k, dim)
            reach, cx, cy, cz = table_cell_of(px, py, pz, origin, inv_cell, shape, box_lo,
                                              box_shape, dim)
            s = 0.0
            sv = 0.0
            if reach:
                z0, z1, y0, y1 = neighbour_row_bounds(cy, cz, box_shape)
                for rz in range(z0, z1):
                    for ry in range(y0, y1):
                        j0, j1 = row_range(cell_start, box_shape[0], cx,
                                           rz * box_shape[1] + ry)
                        for j in range(j0, j1):
                            kj = kind[j]
                            if not (kj == FLUID or (include_walls and kj == WALL)):
                                continue
                            r2 = separation(pos, px, py, pz, j, dim)[3]
                            if r2 > kc.support2:
                                continue
                            vw = mass[j] / rho[j] * wendland_w(math.sqrt(r2), kc.inv_h,
                                                                kc.w_a)
                            s += vw
                            sv += values[j] * vw
            out_sum[k] = s
            out_value[k] = sv

    return SimpleNamespace(shepard_at_points=shepard_at_points)
