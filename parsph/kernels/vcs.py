"""Volume-conservation shifting, VCS (Khayyer et al. 2022; schemes.md §7.4): the shift
from the gradient of the VCS pressure, with the correction matrix L_i:

    dr_i = -(dt^2 / rho_i) sum_{j in F u B} (p_j - p_i) (m_j/rho_j) L_i grad_i W_ij   [m]

0 for splash particles (category 0), |dr| capped at h/20 keeping the direction.
"""
import math

import numba
from numba import prange

from . import FLUID, WALL
from .wendland import wendland_f


@numba.njit(parallel=True, cache=True)
def vcs_shift(pos, rho, mass, kind, cat, corr, nb_start, nb_index, inv_h, f_coef, support2,
              p_vcs, dt, cap, shift):
    for i in prange(pos.shape[0]):
        shift[i, 0] = 0.0
        shift[i, 1] = 0.0
        if kind[i] != FLUID or cat[i] == 0:
            continue
        xi = pos[i, 0]
        zi = pos[i, 1]
        pi_ = p_vcs[i]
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
            c = (p_vcs[j] - pi_) * mass[j] / rho[j] * fr
            gx += c * dx
            gz += c * dz
        f = -dt * dt / rho[i]
        sx = f * (corr[i, 0] * gx + corr[i, 1] * gz)
        sz = f * (corr[i, 2] * gx + corr[i, 3] * gz)
        norm = math.sqrt(sx * sx + sz * sz)
        if norm > cap:
            sx *= cap / norm
            sz *= cap / norm
        shift[i, 0] = sx
        shift[i, 1] = sz
