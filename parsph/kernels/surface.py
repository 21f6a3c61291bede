"""Correction matrix, kernel sums, fluid normals and free-surface categories (docs/theory.md
§8.1–8.3, §11), computed at the start of every step from the state at t^n.

Categories (parsph.kernels): SPLASH, FREE_SURFACE, SURFACE_VICINITY, INNER, WALL_VICINITY;
wall particles get WALL_VICINITY. Three gather passes; between them the caller refreshes
halo copies of the fields the next pass reads (C, then the categories) and reduces N0.
`build(dim)` returns the passes for D = 2 or 3.
"""
import functools
import math
from types import SimpleNamespace

import numba
import numpy as np
from numba import prange

from ..codes import FLUID, FREE_SURFACE, INNER, SPLASH, SURFACE_VICINITY, WALL_VICINITY
from .space import (FLUID_ONLY, FLUID_OR_WALL, WALL_ONLY, apply_matrix, dot, load, pair,
                    particle_volume, separation, store)
from .wendland import wendland_f, wendland_w

COS45 = math.sqrt(0.5)


@numba.njit(cache=True, inline="always")
def invert_moment_matrix(m11, m12, m13, m22, m23, m33, corr, i, dim):
    """corr[i] = M^-1 (row-major D x D) of the symmetric M; 0 where det M = 0."""
    if dim == 3:
        c11 = m22 * m33 - m23 * m23
        c12 = m13 * m23 - m12 * m33
        c13 = m12 * m23 - m13 * m22
        det = m11 * c11 + m12 * c12 + m13 * c13
        if det != 0.0:
            inv = 1.0 / det
            c22 = m11 * m33 - m13 * m13
            c23 = m12 * m13 - m11 * m23
            c33 = m11 * m22 - m12 * m12
            corr[i, 0] = c11 * inv
            corr[i, 1] = c12 * inv
            corr[i, 2] = c13 * inv
            corr[i, 3] = c12 * inv
            corr[i, 4] = c22 * inv
            corr[i, 5] = c23 * inv
            corr[i, 6] = c13 * inv
            corr[i, 7] = c23 * inv
            corr[i, 8] = c33 * inv
        else:
            for k in range(9):
                corr[i, k] = 0.0
        return
    det = m11 * m33 - m13 * m13
    if det != 0.0:
        inv = 1.0 / det
        corr[i, 0] = m33 * inv
        corr[i, 1] = -m13 * inv
        corr[i, 2] = -m13 * inv
        corr[i, 3] = m11 * inv
    else:
        corr[i, 0] = 0.0
        corr[i, 1] = 0.0
        corr[i, 2] = 0.0
        corr[i, 3] = 0.0


@numba.njit(cache=True, inline="always")
def first_pass_sums(P, volume, nb, kc, i, xi, yi, zi, uxi, uyi, uzi, sums, accept, full,
                    dim):
    """The pair sums of `surface_pass_a` for particle i over its neighbours of the kinds
    `accept` takes, added to `sums` = (m11, m12, m13, m22, m23, m33, c, pd, nf, wd, ks, dv):
    the moment matrix, C, posdiv, the fluid-neighbour count and the nearest wall (only
    when `full`, a constant: a fluid i), the kernel sum and <div u> (always)."""
    m11, m12, m13, m22, m23, m33, c, pd, nf, wd, ks, dv = sums
    pos = P.pos
    vel = P.vel
    mass = P.mass
    kind = P.kind
    nb_start = nb.start
    nb_index = nb.index
    for k in range(nb_start[i], nb_start[i + 1]):
        ok, j, dx, dy, dz, r2 = pair(pos, kind, nb_index, k, xi, yi, zi, kc.support2,
                                     accept, dim)
        if not ok:
            continue
        r = math.sqrt(r2)
        w = wendland_w(r, kc.inv_h, kc.w_a)
        vf = volume[j] * wendland_f(r, kc.inv_h, kc.f_coef)
        ks += mass[j] * w
        uxj, uyj, uzj = load(vel, j, dim)
        dv -= vf * dot(uxi - uxj, uyi - uyj, uzi - uzj, dx, dy, dz, dim)
        if full:
            # in 2-D the (x, z) matrix is held in m11, m13, m33
            m11 -= vf * dx * dx
            m13 -= vf * dx * dz
            m33 -= vf * dz * dz
            if dim == 3:
                m12 -= vf * dx * dy
                m22 -= vf * dy * dy
                m23 -= vf * dy * dz
            c += volume[j] * w
            pd -= vf * r2
            if accept == FLUID_ONLY:
                nf += 1
            elif r < wd:
                wd = r
    return m11, m12, m13, m22, m23, m33, c, pd, nf, wd, ks, dv


@functools.cache
def build(dim):
    @numba.njit(parallel=True, cache=True, fastmath={"contract"})
    def surface_pass_a(P, nb, kc, include_walls, S):
        """Per particle i, over fluid and wall neighbours j with V_j = m_j/rho_j, into P.corr
        and S (kernels.record.SurfaceFields):

          M_i = -sum_j V_j F(r_ij) r_ij (x) r_ij,  corr_i = M_i^-1 (row-major D x D; 0 if
                                                   det M_i = 0)
          C_i = sum_j V_j W_ij + W(0) m_F/rho_i       (fluid; walls keep C = 0, §8.3 quirk)
          posdiv_i = -sum_j V_j r_ij . grad W_ij      (~D inside the fluid)
          n_fluid_nb_i = number of fluid neighbours,  wall_dist_i = distance to the nearest wall
          kernel_sum_i = sum_j m_j W_ij + m_F W(0)    [kg/m^3]  (Rho_Rho0 * rhoref)
          divu_i = <div u>_i = -sum_j V_j u_ij . grad W_ij  [1/s]
        corr, conc, posdiv, n_fluid_nb and wall_dist for fluid particles; kernel_sum and
        divu for fluid particles, and for wall particles too when include_walls.

        As in the fluid interaction (docs/theory.md §4.5): V_j formed once per particle,
        V_j F once per pair, a fluid i's fluid and wall neighbours summed in two loops, and
        a * b + c contracted into fused multiply-adds. A wall i (include_walls) sums its
        neighbours in one loop, so a fluid particle's values do not depend on include_walls.
        """
        pos = P.pos
        vel = P.vel
        rho = P.rho
        mass = P.mass
        kind = P.kind
        corr = P.corr
        conc = S.conc
        posdiv = S.posdiv
        n_fluid_nb = S.n_fluid_nb
        wall_dist = S.wall_dist
        kernel_sum = S.kernel_sum
        divu = S.divu
        w0 = kc.w_a
        mass_fluid = kc.mass_fluid
        volume = np.empty(pos.shape[0])
        for j in prange(pos.shape[0]):
            volume[j] = particle_volume(mass, rho, kind, j, True)
        for i in prange(pos.shape[0]):
            if kind[i] != FLUID:
                conc[i] = 0.0   # walls count as C = 0 in the fluid normals (§8.3 quirk)
        fluid = nb.fluid
        walls = nb.wall
        n_fluid = fluid.shape[0]
        n_rows = n_fluid + (walls.shape[0] if include_walls else 0)
        for row in prange(n_rows):
            i = fluid[row] if row < n_fluid else walls[row - n_fluid]
            ki = kind[i]
            xi, yi, zi = load(pos, i, dim)
            uxi, uyi, uzi = load(vel, i, dim)
            sums = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 1e30, 0.0, 0.0)
            if ki == FLUID:
                sums = first_pass_sums(P, volume, nb, kc, i, xi, yi, zi, uxi, uyi, uzi,
                                       sums, FLUID_ONLY, True, dim)
                sums = first_pass_sums(P, volume, nb, kc, i, xi, yi, zi, uxi, uyi, uzi,
                                       sums, WALL_ONLY, True, dim)
            else:
                sums = first_pass_sums(P, volume, nb, kc, i, xi, yi, zi, uxi, uyi, uzi,
                                       sums, FLUID_OR_WALL, False, dim)
            m11, m12, m13, m22, m23, m33, c, pd, nf, wd, ks, dv = sums
            kernel_sum[i] = ks + mass_fluid * w0
            divu[i] = dv
            if ki == FLUID:
                invert_moment_matrix(m11, m12, m13, m22, m23, m33, corr, i, dim)
                conc[i] = c + w0 * mass_fluid / rho[i]
                posdiv[i] = pd
                n_fluid_nb[i] = nf
                wall_dist[i] = wd

    @numba.njit(parallel=True, cache=True, fastmath={"contract"})
    def surface_pass_b(P, S, n0, nb, kc):
        """Into P.normal and P.cat, from P.corr and S (the first pass): fluid normals
        n_i = -grad C_i / |grad C_i|, grad C_i = sum_j (C_j - C_i) V_j L_i grad W (0 where
        |grad C| = 0), then free-surface detection steps 1-2 (§8.2), with
        the position-divergence thresholds of the dimension (kc.posdiv_*):
          posdiv < splash and N_i < 0.4 N0 -> SPLASH;
          candidate_low <= posdiv < candidate_high -> candidate;  else -> INNER;
          a candidate becomes INNER if a fluid neighbour j lies in the 45° cone around n_i,
          or r_ij >= sqrt(2) h and |r_j - (r_i + h n_i)| < h; otherwise FREE_SURFACE.
        Wall particles get WALL_VICINITY and keep their (geometric) normal. V_j = m_j/rho_j
        is formed once per particle, and a * b + c contracted as in surface_pass_a.
        """
        pos = P.pos
        rho = P.rho
        mass = P.mass
        kind = P.kind
        corr = P.corr
        normal = P.normal
        cat = P.cat
        conc = S.conc
        posdiv = S.posdiv
        n_fluid_nb = S.n_fluid_nb
        nb_start = nb.start
        nb_index = nb.index
        h = kc.h
        sqrt2h = math.sqrt(2.0) * h
        h2 = h * h
        volume = np.empty(pos.shape[0])
        for j in prange(pos.shape[0]):
            volume[j] = particle_volume(mass, rho, kind, j, True)
        walls = nb.wall
        for row in prange(walls.shape[0]):
            cat[walls[row]] = WALL_VICINITY
        fluid = nb.fluid
        for row in prange(fluid.shape[0]):
            i = fluid[row]
            xi, yi, zi = load(pos, i, dim)
            ci = conc[i]
            gx = 0.0
            gy = 0.0
            gz = 0.0
            for k in range(nb_start[i], nb_start[i + 1]):
                ok, j, dx, dy, dz, r2 = pair(pos, kind, nb_index, k, xi, yi, zi, kc.support2,
                                             FLUID_OR_WALL, dim)
                if not ok:
                    continue
                fr = wendland_f(math.sqrt(r2), kc.inv_h, kc.f_coef)
                s = (conc[j] - ci) * volume[j] * fr
                gx += s * dx
                gy += s * dy
                gz += s * dz
            ngx, ngy, ngz = apply_matrix(corr, i, gx, gy, gz, dim)
            norm = math.sqrt(dot(ngx, ngy, ngz, ngx, ngy, ngz, dim))
            if norm > 0.0:
                nx = -ngx / norm
                ny = -ngy / norm
                nz = -ngz / norm
            else:
                nx = 0.0
                ny = 0.0
                nz = 0.0
            store(normal, i, nx, ny, nz, dim)
            pd = posdiv[i]
            if pd < kc.posdiv_splash and n_fluid_nb[i] < 0.4 * n0:
                cat[i] = SPLASH
                continue
            if not (kc.posdiv_candidate_low <= pd < kc.posdiv_candidate_high):
                cat[i] = INNER
                continue
            inner = False
            tx = xi + h * nx
            ty = yi + h * ny
            tz = zi + h * nz
            for k in range(nb_start[i], nb_start[i + 1]):
                ok, j, dx, dy, dz, r2 = pair(pos, kind, nb_index, k, xi, yi, zi, kc.support2,
                                             FLUID_ONLY, dim)
                if not ok:
                    continue
                r = math.sqrt(r2)
                # the neighbour's offset r_j - r_i = -(dx, dy, dz)
                if -dot(dx, dy, dz, nx, ny, nz, dim) / r > COS45:
                    inner = True
                    break
                xj, yj, zj = load(pos, j, dim)
                ex = xj - tx
                ey = yj - ty
                ez = zj - tz
                if r >= sqrt2h and dot(ex, ey, ez, ex, ey, ez, dim) < h2:
                    inner = True
                    break
            cat[i] = INNER if inner else FREE_SURFACE

    @numba.njit(parallel=True, cache=True)
    def surface_pass_c(P, wall_dist, nb, kc, cat_out):
        """Steps 3-4 of §8.2: an inner particle closer than 2h - dp/2 to a free-surface
        particle becomes SURFACE_VICINITY; a FREE_SURFACE or SURFACE_VICINITY particle
        closer than 1.8 dp to a wall becomes WALL_VICINITY. Reads P.cat of the
        neighbours, writes `cat_out`."""
        pos = P.pos
        kind = P.kind
        cat = P.cat
        nb_start = nb.start
        nb_index = nb.index
        dp = kc.dp
        lim = kc.support - 0.5 * dp
        lim2 = lim * lim
        for i in prange(pos.shape[0]):
            c = cat[i]
            if kind[i] != FLUID:
                cat_out[i] = c
                continue
            if c == INNER:
                xi, yi, zi = load(pos, i, dim)
                near = False
                for k in range(nb_start[i], nb_start[i + 1]):
                    j = nb_index[k]
                    if kind[j] != FLUID or cat[j] != FREE_SURFACE:
                        continue
                    r2 = separation(pos, xi, yi, zi, j, dim)[3]
                    if r2 < lim2:
                        near = True
                        break
                if near:
                    c = SURFACE_VICINITY
            if (c == FREE_SURFACE or c == SURFACE_VICINITY) and wall_dist[i] < 1.8 * dp:
                c = WALL_VICINITY
            cat_out[i] = c

    return SimpleNamespace(surface_pass_a=surface_pass_a, surface_pass_b=surface_pass_b,
                           surface_pass_c=surface_pass_c)
