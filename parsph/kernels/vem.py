"""Velocity-divergence error mitigation, VEM (Khayyer et al. 2023; schemes.md §5) and the
acceleration of the VEM+ pressure (the paper's eq. 2-4; schemes.md §12).

Computed once per step from the state at t^n (positions, velocities, densities) with the
dt of the step being taken; the acceleration enters the corrector only (§5.3).
"""
import math

import numba
from numba import prange

from . import FLUID
from .wendland import wendland_f


@numba.njit(parallel=True, cache=True)
def vem_pressure(pos, vel, rho, mass, kind, nb_start, nb_index, inv_h, f_coef, support2,
                 c0, dt, divu_fluid, p_vem):
    """Eq. (3) of the paper, fluid neighbours only (§5.1):

        <div u>^F_i = -sum_{j in F} (m_j/rho_j) u_ij . grad_i W_ij        [1/s]
        p_VEM,i     = -rho_i c0^2 dt <div u>^F_i                          [Pa]
    """
    c2dt = c0 * c0 * dt
    for i in prange(pos.shape[0]):
        if kind[i] != FLUID:
            divu_fluid[i] = 0.0
            p_vem[i] = 0.0
            continue
        xi = pos[i, 0]
        zi = pos[i, 1]
        uxi = vel[i, 0]
        uzi = vel[i, 1]
        dv = 0.0
        for k in range(nb_start[i], nb_start[i + 1]):
            j = nb_index[k]
            if kind[j] != FLUID:
                continue
            dx = xi - pos[j, 0]
            dz = zi - pos[j, 1]
            r2 = dx * dx + dz * dz
            if r2 > support2 or r2 < 1e-18:
                continue
            fr = wendland_f(math.sqrt(r2), inv_h, f_coef)
            dv -= mass[j] / rho[j] * fr * ((uxi - vel[j, 0]) * dx + (uzi - vel[j, 1]) * dz)
        divu_fluid[i] = dv
        p_vem[i] = -rho[i] * c2dt * dv


@numba.njit(parallel=True, cache=True)
def vem_acceleration(pos, rho, mass, kind, cat, nb_start, nb_index, inv_h, f_coef, support2,
                     press, acc_vem):
    """Acceleration of a corrective pressure P over fluid neighbours (§5.2):

        a_i = -sum_{j in F} m_j (P_i + P_j)/(rho_i rho_j) grad_i W_ij
        a_i = -sum_{j in F} m_j (P_j - P_i)/(rho_i rho_j) grad_i W_ij   if P_i <= 0, cat_i = 3
    P = p_VEM for VEM, p_VEM + p_VEM-II for VEM+.
    """
    for i in prange(pos.shape[0]):
        acc_vem[i, 0] = 0.0
        acc_vem[i, 1] = 0.0
        if kind[i] != FLUID:
            continue
        xi = pos[i, 0]
        zi = pos[i, 1]
        pi_ = press[i]
        tic = pi_ <= 0.0 and cat[i] == 3
        rhoi = rho[i]
        ax = 0.0
        az = 0.0
        for k in range(nb_start[i], nb_start[i + 1]):
            j = nb_index[k]
            if kind[j] != FLUID:
                continue
            dx = xi - pos[j, 0]
            dz = zi - pos[j, 1]
            r2 = dx * dx + dz * dz
            if r2 > support2 or r2 < 1e-18:
                continue
            fr = wendland_f(math.sqrt(r2), inv_h, f_coef)
            pp = press[j] - pi_ if tic else pi_ + press[j]
            c = -mass[j] * pp / (rhoi * rho[j]) * fr
            ax += c * dx
            az += c * dz
        acc_vem[i, 0] = ax
        acc_vem[i, 1] = az
