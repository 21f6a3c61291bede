"""Optimized particle shifting, OPS (Khayyer et al. 2017 as coded in DualSPHysics+;
docs/theory.md §8.4), evaluated in the corrector on the predicted state with the categories
and normals of the step's start:

    w_ij = 0.2 (W_ij / W(dp))^4                                   (anti-clumping weight)
    INNER:              S_i = sum_j V_j grad_i W_ij (1 + w_ij)
    FREE_SURFACE:       S_i = (I - n_i n_i^T) sum_j V_j grad_i W_ij w_ij (tangential to the
                        surface, in 3-D its tangent plane), and S_i = 0 if the normals of
                        the free-surface neighbours turn by more than pi/6
    SURFACE_VICINITY:   S_i = phi_i sum_j V_j grad_i W_ij w_ij,
                        phi_i = max(0, (r_k - r_i).n_k / |r_k - r_i|), k the nearest
                        free-surface neighbour (phi = 0 if none)
    SPLASH, WALL_VICINITY: S_i = 0
    dr_i = -0.5 h^2 dt / (c_ad dt_i) S_i,  c_ad = 0.1,  |dr_i| <= h/20        [m]

dt_i is the per-particle time scale of the corrector interaction (§4.4).
"""
import functools
import math
from types import SimpleNamespace

import numba
import numpy as np
from numba import prange

from ..codes import FLUID, FREE_SURFACE, INNER, SPLASH, SURFACE_VICINITY, WALL_VICINITY
from .space import FLUID_OR_WALL, dot, load, pair, particle_volume, store
from .wendland import wendland_f, wendland_w

C_AD = 0.1
COS30 = math.cos(math.pi / 6.0)


@functools.cache
def build(dim):
    @numba.njit(parallel=True, cache=True, fastmath={"contract"})
    def ops_shift(P, ops_dt, nb, kc, dt, shift):
        """shift_i = dr_i of OPS above, from P (its categories and normals) and the time
        scales ops_dt; 0 for walls. V_j is formed once per particle, and a * b + c
        contracted into fused multiply-adds (docs/theory.md §4.5)."""
        pos = P.pos
        rho = P.rho
        mass = P.mass
        kind = P.kind
        cat = P.cat
        normal = P.normal
        nb_start = nb.start
        nb_index = nb.index
        h = kc.h
        cap = kc.shift_cap
        coef = -0.5 * h * h * dt / C_AD
        inv_w_dp = 1.0 / kc.w_dp
        volume = np.empty(pos.shape[0])
        for j in prange(pos.shape[0]):
            volume[j] = particle_volume(mass, rho, kind, j, True)
        for i in prange(pos.shape[0]):
            store(shift, i, 0.0, 0.0, 0.0, dim)
            if kind[i] != FLUID:
                continue
            ci = cat[i]
            if ci == SPLASH or ci == WALL_VICINITY:
                continue
            xi, yi, zi = load(pos, i, dim)
            nxi, nyi, nzi = load(normal, i, dim)
            sx = 0.0
            sy = 0.0
            sz = 0.0
            turned = False
            best = 1e300
            phi = 0.0
            for k in range(nb_start[i], nb_start[i + 1]):
                ok, j, dx, dy, dz, r2 = pair(pos, kind, nb_index, k, xi, yi, zi, kc.support2,
                                             FLUID_OR_WALL, dim)
                if not ok:
                    continue
                kj = kind[j]
                r = math.sqrt(r2)
                q = wendland_w(r, kc.inv_h, kc.w_a) * inv_w_dp
                q2 = q * q
                w = 0.2 * q2 * q2
                fr = wendland_f(r, kc.inv_h, kc.f_coef) * volume[j]
                weight = 1.0 + w if ci == INNER else w
                sx += fr * dx * weight
                sy += fr * dy * weight
                sz += fr * dz * weight
                if kj == FLUID and cat[j] == FREE_SURFACE:
                    nxj, nyj, nzj = load(normal, j, dim)
                    if ci == FREE_SURFACE and dot(nxi, nyi, nzi, nxj, nyj, nzj, dim) < COS30:
                        turned = True
                    if ci == SURFACE_VICINITY and r2 < best:
                        best = r2
                        p = -dot(dx, dy, dz, nxj, nyj, nzj, dim) / r
                        phi = p if p > 0.0 else 0.0
            if ci == FREE_SURFACE:
                if turned:
                    continue
                proj = dot(sx, sy, sz, nxi, nyi, nzi, dim)
                sx -= proj * nxi
                sy -= proj * nyi
                sz -= proj * nzi
            elif ci == SURFACE_VICINITY:
                sx *= phi
                sy *= phi
                sz *= phi
            f = coef / ops_dt[i]
            sx *= f
            sy *= f
            sz *= f
            norm = math.sqrt(dot(sx, sy, sz, sx, sy, sz, dim))
            if norm > cap:
                sx *= cap / norm
                sy *= cap / norm
                sz *= cap / norm
            store(shift, i, sx, sy, sz, dim)

    return SimpleNamespace(ops_shift=ops_shift)
