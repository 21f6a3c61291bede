"""Optimized particle shifting, OPS (Khayyer et al. 2017 as coded in DualSPHysics+;
docs/theory.md §8.4), evaluated in the corrector on the predicted state with the categories
and normals of the step's start:

    w_ij = 0.2 (W_ij / W(dp))^4                                   (anti-clumping weight)
    inner (3):          S_i = sum_j V_j grad_i W_ij (1 + w_ij)
    free surface (1):   S_i = (I - n_i n_i^T) sum_j V_j grad_i W_ij w_ij, and S_i = 0 if the
                        normals of the free-surface neighbours turn by more than pi/6
    vicinity (2):       S_i = phi_i sum_j V_j grad_i W_ij w_ij,
                        phi_i = max(0, (r_k - r_i).n_k / |r_k - r_i|), k the nearest
                        free-surface neighbour (phi = 0 if none)
    splash (0), wall vicinity (4): S_i = 0
    dr_i = -0.5 h^2 dt / (c_ad dt_i) S_i,  c_ad = 0.1,  |dr_i| <= h/20        [m]

dt_i is the per-particle time scale of the corrector interaction (§4.4).
"""
import math

import numba
from numba import prange

from . import FLUID, WALL
from .wendland import wendland_f, wendland_w

C_AD = 0.1
COS30 = math.cos(math.pi / 6.0)


@numba.njit(parallel=True, cache=True)
def ops_shift(pos, rho, mass, kind, cat, normal, ops_dt, nb_start, nb_index, h, inv_h, w_a,
              f_coef, support2, w_dp, dt, cap, shift):
    coef = -0.5 * h * h * dt / C_AD
    for i in prange(pos.shape[0]):
        shift[i, 0] = 0.0
        shift[i, 1] = 0.0
        if kind[i] != FLUID:
            continue
        ci = cat[i]
        if ci == 0 or ci == 4:
            continue
        xi = pos[i, 0]
        zi = pos[i, 1]
        nxi = normal[i, 0]
        nzi = normal[i, 1]
        sx = 0.0
        sz = 0.0
        turned = False
        best = 1e300
        phi = 0.0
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
            q = wendland_w(r, inv_h, w_a) / w_dp
            q2 = q * q
            w = 0.2 * q2 * q2
            fr = wendland_f(r, inv_h, f_coef) * mass[j] / rho[j]
            weight = 1.0 + w if ci == 3 else w
            sx += fr * dx * weight
            sz += fr * dz * weight
            if kj == FLUID and cat[j] == 1:
                if ci == 1 and nxi * normal[j, 0] + nzi * normal[j, 1] < COS30:
                    turned = True
                if ci == 2 and r2 < best:
                    best = r2
                    p = (-dx * normal[j, 0] - dz * normal[j, 1]) / r
                    phi = p if p > 0.0 else 0.0
        if ci == 1:
            if turned:
                continue
            dot = sx * nxi + sz * nzi
            sx -= dot * nxi
            sz -= dot * nzi
        elif ci == 2:
            sx *= phi
            sz *= phi
        f = coef / ops_dt[i]
        sx *= f
        sz *= f
        norm = math.sqrt(sx * sx + sz * sz)
        if norm > cap:
            sx *= cap / norm
            sz *= cap / norm
        shift[i, 0] = sx
        shift[i, 1] = sz
