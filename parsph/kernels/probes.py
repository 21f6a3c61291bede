"""Kernel interpolation at arbitrary points (probes, gauges; docs/theory.md §11).

    S(x) = sum_j V_j W(x - x_j),    f(x) = sum_j f_j V_j W(x - x_j) / S(x)   (Shepard)

over the selected particle kinds within 2h.
"""
import math

import numba

from ..neighbors import row_range
from . import FLUID, WALL
from .wendland import wendland_w


@numba.njit(cache=True)
def shepard_at_points(points, pos, rho, mass, kind, values, include_walls,
                      x0, z0, inv_cell, cell_start, ncx, ncz, inv_h, w_a, support2,
                      out_value, out_sum):
    """out_sum[k] = S(points[k]) and out_value[k] = sum_j values_j V_j W there (the caller
    divides, after summing over ranks). Fluid particles always count; wall particles when
    include_walls."""
    for k in range(points.shape[0]):
        px = points[k, 0]
        pz = points[k, 1]
        cx = int(math.floor((px - x0) * inv_cell))
        cz = int(math.floor((pz - z0) * inv_cell))
        s = 0.0
        sv = 0.0
        if 0 <= cx < ncx and 0 <= cz < ncz:
            for row in range(max(cz - 1, 0), min(cz + 2, ncz)):
                j0, j1 = row_range(cell_start, ncx, cx, row)
                for j in range(j0, j1):
                    kj = kind[j]
                    if not (kj == FLUID or (include_walls and kj == WALL)):
                        continue
                    dx = px - pos[j, 0]
                    dz = pz - pos[j, 1]
                    r2 = dx * dx + dz * dz
                    if r2 > support2:
                        continue
                    vw = mass[j] / rho[j] * wendland_w(math.sqrt(r2), inv_h, w_a)
                    s += vw
                    sv += values[j] * vw
        out_sum[k] = s
        out_value[k] = sv
