"""Correction matrix, kernel sums, fluid normals and free-surface categories (docs/theory.md
§8.1–8.3, §11), computed at the start of every step from the state at t^n.

Categories: 0 splash, 1 free surface, 2 free-surface vicinity, 3 inner, 4 wall vicinity;
wall particles get 4. Three gather passes; between them the caller refreshes halo copies
of the fields the next pass reads (C, then the categories) and reduces N0.
"""
import math

import numba
from numba import prange

from . import FLUID, WALL
from .wendland import wendland_f, wendland_w

COS45 = math.sqrt(0.5)


@numba.njit(parallel=True, cache=True)
def surface_pass_a(pos, vel, rho, mass, kind, nb_start, nb_index,
                   inv_h, w_a, f_coef, support2, mass_fluid, include_walls,
                   corr, conc, posdiv, n_fluid_nb, wall_dist, kernel_sum, divu):
    """Per particle i, over fluid and wall neighbours j with V_j = m_j/rho_j:

      M_i = -sum_j V_j F(r_ij) r_ij (x) r_ij,  corr_i = M_i^-1 (row-major 2x2; 0 if det = 0)
      C_i = sum_j V_j W_ij + W(0) m_F/rho_i             (fluid; walls keep C = 0, §8.3 quirk)
      posdiv_i = -sum_j V_j r_ij . grad W_ij            (~2 inside the fluid in 2-D)
      n_fluid_nb_i = number of fluid neighbours,  wall_dist_i = distance to the nearest wall
      kernel_sum_i = sum_j m_j W_ij + m_F W(0)          [kg/m^3]  (Rho_Rho0 * rhoref)
      divu_i = <div u>_i = -sum_j V_j u_ij . grad W_ij  [1/s]
    corr, conc, posdiv, n_fluid_nb and wall_dist for fluid particles; kernel_sum and divu
    for fluid particles, and for wall particles too when include_walls (output only).
    """
    n = pos.shape[0]
    w0 = w_a
    for i in prange(n):
        ki = kind[i]
        if ki != FLUID:
            conc[i] = 0.0   # walls count as C = 0 in the fluid normals (§8.3 quirk)
            if not (include_walls and ki == WALL):
                continue
        xi = pos[i, 0]
        zi = pos[i, 1]
        uxi = vel[i, 0]
        uzi = vel[i, 1]
        m11 = 0.0
        m12 = 0.0
        m22 = 0.0
        c = 0.0
        pd = 0.0
        nf = 0
        wd = 1e30
        ks = 0.0
        dv = 0.0
        for k in range(nb_start[i], nb_start[i + 1]):
            j = nb_index[k]
            kj = kind[j]
            if kj != FLUID and kj != WALL:
                continue
            dx = xi - pos[j, 0]
            dz = zi - pos[j, 1]
            r2 = dx * dx + dz * dz
            if r2 > support2 or r2 < 1e-18:
                continue
            r = math.sqrt(r2)
            w = wendland_w(r, inv_h, w_a)
            fr = wendland_f(r, inv_h, f_coef)
            vj = mass[j] / rho[j]
            ks += mass[j] * w
            dv -= vj * fr * ((uxi - vel[j, 0]) * dx + (uzi - vel[j, 1]) * dz)
            if ki == FLUID:
                m11 -= vj * fr * dx * dx
                m12 -= vj * fr * dx * dz
                m22 -= vj * fr * dz * dz
                c += vj * w
                pd -= vj * fr * r2
                if kj == FLUID:
                    nf += 1
                elif r < wd:
                    wd = r
        kernel_sum[i] = ks + mass_fluid * w0
        divu[i] = dv
        if ki == FLUID:
            det = m11 * m22 - m12 * m12
            if det != 0.0:
                inv = 1.0 / det
                corr[i, 0] = m22 * inv
                corr[i, 1] = -m12 * inv
                corr[i, 2] = -m12 * inv
                corr[i, 3] = m11 * inv
            else:
                corr[i, 0] = 0.0
                corr[i, 1] = 0.0
                corr[i, 2] = 0.0
                corr[i, 3] = 0.0
            conc[i] = c + w0 * mass_fluid / rho[i]
            posdiv[i] = pd
            n_fluid_nb[i] = nf
            wall_dist[i] = wd


@numba.njit(parallel=True, cache=True)
def surface_pass_b(pos, rho, mass, kind, conc, corr, posdiv, n_fluid_nb, n0,
                   nb_start, nb_index, h, inv_h, f_coef, support2,
                   normal, cat):
    """Fluid normals n_i = -grad C_i / |grad C_i|, grad C_i = sum_j (C_j - C_i) V_j L_i grad W
    (0 where |grad C| = 0), then free-surface detection steps 1-2 (§8.2):
      posdiv < 0.4 and N_i < 0.4 N0 -> 0;  0.4 <= posdiv < 1.75 -> candidate;  else -> 3;
      a candidate becomes 3 if a fluid neighbour j lies in the 45° cone around n_i, or
      r_ij >= sqrt(2) h and |r_j - (r_i + h n_i)| < h; otherwise it is 1.
    Wall particles get cat 4 and keep their (geometric) normal.
    """
    n = pos.shape[0]
    sqrt2h = math.sqrt(2.0) * h
    h2 = h * h
    for i in prange(n):
        if kind[i] == WALL:
            cat[i] = 4
            continue
        if kind[i] != FLUID:
            continue
        xi = pos[i, 0]
        zi = pos[i, 1]
        ci = conc[i]
        gx = 0.0
        gz = 0.0
        for k in range(nb_start[i], nb_start[i + 1]):
            j = nb_index[k]
            kj = kind[j]
            if kj != FLUID and kj != WALL:
                continue
            dx = xi - pos[j, 0]
            dz = zi - pos[j, 1]
            r2 = dx * dx + dz * dz
            if r2 > support2 or r2 < 1e-18:
                continue
            fr = wendland_f(math.sqrt(r2), inv_h, f_coef)
            s = (conc[j] - ci) * mass[j] / rho[j] * fr
            gx += s * dx
            gz += s * dz
        ngx = corr[i, 0] * gx + corr[i, 1] * gz
        ngz = corr[i, 2] * gx + corr[i, 3] * gz
        norm = math.sqrt(ngx * ngx + ngz * ngz)
        if norm > 0.0:
            nx = -ngx / norm
            nz = -ngz / norm
        else:
            nx = 0.0
            nz = 0.0
        normal[i, 0] = nx
        normal[i, 1] = nz
        pd = posdiv[i]
        if pd < 0.4 and n_fluid_nb[i] < 0.4 * n0:
            cat[i] = 0
            continue
        if not (0.4 <= pd < 1.75):
            cat[i] = 3
            continue
        inner = False
        tx = xi + h * nx
        tz = zi + h * nz
        for k in range(nb_start[i], nb_start[i + 1]):
            j = nb_index[k]
            if kind[j] != FLUID:
                continue
            dx = pos[j, 0] - xi
            dz = pos[j, 1] - zi
            r2 = dx * dx + dz * dz
            if r2 > support2 or r2 < 1e-18:
                continue
            r = math.sqrt(r2)
            if (dx * nx + dz * nz) / r > COS45:
                inner = True
                break
            ex = pos[j, 0] - tx
            ez = pos[j, 1] - tz
            if r >= sqrt2h and ex * ex + ez * ez < h2:
                inner = True
                break
        cat[i] = 3 if inner else 1


@numba.njit(parallel=True, cache=True)
def surface_pass_c(pos, kind, cat, wall_dist, nb_start, nb_index,
                   support, dp, cat_out):
    """Steps 3-4 of §8.2: an inner particle closer than 2h - dp/2 to a free-surface particle
    becomes 2 (vicinity); a particle of category 1 or 2 closer than 1.8 dp to a wall
    becomes 4. Reads `cat` of the neighbours, writes `cat_out`."""
    n = pos.shape[0]
    lim = support - 0.5 * dp
    lim2 = lim * lim
    for i in prange(n):
        c = cat[i]
        if kind[i] != FLUID:
            cat_out[i] = c
            continue
        if c == 3:
            xi = pos[i, 0]
            zi = pos[i, 1]
            near = False
            for k in range(nb_start[i], nb_start[i + 1]):
                j = nb_index[k]
                if kind[j] != FLUID or cat[j] != 1:
                    continue
                dx = xi - pos[j, 0]
                dz = zi - pos[j, 1]
                if dx * dx + dz * dz < lim2:
                    near = True
                    break
            if near:
                c = 2
        if (c == 1 or c == 2) and wall_dist[i] < 1.8 * dp:
            c = 4
        cat_out[i] = c
