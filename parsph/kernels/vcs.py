"""The corrections that follow from the step's pressures (docs/theory.md §5.2, §7.4), in one
pass over the neighbours:

VEM / VEM+ acceleration of a corrective pressure P (p_VEM, or p_VEM + p_VEM-II), fluid
neighbours only:
    a_i = -sum_{j in F} m_j (P_i + P_j)/(rho_i rho_j) grad_i W_ij
    a_i = -sum_{j in F} m_j (P_j - P_i)/(rho_i rho_j) grad_i W_ij    if P_i <= 0, cat_i = 3
or, with `corrected_gradient` (VEM+ with scheme.vem_plus_gradient = "corrected"), the
L-corrected difference gradient, exact for a linear P and zero for a constant one:
    a_i = -(1/rho_i) L_i sum_{j in F} (m_j/rho_j) (P_j - P_i) grad_i W_ij        [m/s^2]
(wall neighbours left out: the homogeneous Neumann wall P_w = P_i of the converged VEM+
solve adds nothing to a difference form).

VCS shift (Khayyer et al. 2022) from the L-corrected gradient of p_VCS, fluid and walls:
    dr_i = -(dt^2 / rho_i) sum_j (p_j - p_i) (m_j/rho_j) L_i grad_i W_ij        [m]
    0 for splash particles (category 0), |dr| capped at h/20 keeping the direction.
"""
import math

import numba
from numba import prange

from . import FLUID, WALL
from .wendland import wendland_f


@numba.njit(parallel=True, cache=True)
def corrective_terms(pos, rho, mass, kind, cat, corr, nb_start, nb_index, inv_h, f_coef,
                     support2, with_vem, p_corr, corrected_gradient, with_vcs, p_vcs, dt, cap,
                     acc_vem, shift):
    for i in prange(pos.shape[0]):
        acc_vem[i, 0] = 0.0
        acc_vem[i, 1] = 0.0
        shift[i, 0] = 0.0
        shift[i, 1] = 0.0
        if kind[i] != FLUID:
            continue
        xi = pos[i, 0]
        zi = pos[i, 1]
        rhoi = rho[i]
        pc = p_corr[i]
        tic = pc <= 0.0 and cat[i] == 3
        pv = p_vcs[i]
        ax = 0.0
        az = 0.0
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
            vj = mass[j] / rho[j]
            if with_vem and kj == FLUID:
                pp = p_corr[j] - pc if (tic or corrected_gradient) else pc + p_corr[j]
                c = -vj * pp / rhoi * fr
                ax += c * dx
                az += c * dz
            if with_vcs:
                c = (p_vcs[j] - pv) * vj * fr
                gx += c * dx
                gz += c * dz
        if corrected_gradient:
            acc_vem[i, 0] = corr[i, 0] * ax + corr[i, 1] * az
            acc_vem[i, 1] = corr[i, 2] * ax + corr[i, 3] * az
        else:
            acc_vem[i, 0] = ax
            acc_vem[i, 1] = az
        if with_vcs and cat[i] != 0:
            f = -dt * dt / rhoi
            sx = f * (corr[i, 0] * gx + corr[i, 1] * gz)
            sz = f * (corr[i, 2] * gx + corr[i, 3] * gz)
            norm = math.sqrt(sx * sx + sz * sz)
            if norm > cap:
                sx *= cap / norm
                sz *= cap / norm
            shift[i, 0] = sx
            shift[i, 1] = sz
