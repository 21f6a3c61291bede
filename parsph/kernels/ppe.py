"""One explicit Jacobi sweep per time step of a weakly-compressible pressure Poisson
equation, shared by VCS (schemes.md §7.2) and VEM+ (§12, option B):

    sum_j a_ij (p_j - p_i) - d p_i = -s_i,
    a_ij = 8 m_j / (rho_i + rho_j)^2 (-r_ij . grad_i W_ij) / r_ij^2     (Morris/Cummins form)

    p_i^{k+1} = (sum_j a_ij p_j^k + s_i) / (sum_j a_ij + d)               (fluid, F and B)

VCS:  s_i = -(rhoref - rho~_i)/(rhoref dt^2),  d = 1/(rhoref c0^2 dt^2)  (rho~: kernel sum)
VEM+: s_i = -<div u>_i / dt,                   d = 1/(rho0 c0^2 dt^2)
k is the time-step index: p^k is the persistent array of the previous step.

Boundary conditions on the new values (§7.3): 0 for splash, free-surface and wall-vicinity
particles (categories 0, 1, 4); free-surface vicinity (2): the value of the nearest inner
neighbour k* times (2h - d*)/(2h), 0 if there is none (the reference code leaves that case
undefined); wall particles: the Shepard average of the fluid's old values p^k (0 if none).
Units (2-D, per metre of span): p in Pa, a_ij and d in m/kg, s_i in 1/s^2.
"""
import math

import numba
from numba import prange

from . import FLUID, WALL
from .wendland import wendland_f, wendland_w


@numba.njit(parallel=True, cache=True)
def ppe_jacobi(pos, rho, mass, kind, cat, nb_start, nb_index, inv_h, w_a, f_coef, support2,
               p_old, source, diag, p_new):
    """The sweep and the Dirichlet/Shepard conditions (categories 0, 1, 4; walls). The
    vicinity condition (category 2) needs the new inner values: `ppe_vicinity`."""
    for i in prange(pos.shape[0]):
        ki = kind[i]
        if ki == WALL:
            sw = 0.0
            sp = 0.0
            xi = pos[i, 0]
            zi = pos[i, 1]
            for k in range(nb_start[i], nb_start[i + 1]):
                j = nb_index[k]
                if kind[j] != FLUID:
                    continue
                dx = xi - pos[j, 0]
                dz = zi - pos[j, 1]
                r2 = dx * dx + dz * dz
                if r2 > support2:
                    continue
                w = wendland_w(math.sqrt(r2), inv_h, w_a)
                sw += w
                sp += p_old[j] * w
            p_new[i] = sp / sw if sw > 0.0 else 0.0
            continue
        if ki != FLUID:
            p_new[i] = 0.0
            continue
        c = cat[i]
        if c == 0 or c == 1 or c == 4:
            p_new[i] = 0.0
            continue
        xi = pos[i, 0]
        zi = pos[i, 1]
        rhoi = rho[i]
        a_sum = 0.0
        pa = 0.0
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
            rs = rhoi + rho[j]
            a = 8.0 * mass[j] / (rs * rs) * (-fr)      # (-r.gradW)/r^2 = -F
            a_sum += a
            pa += a * p_old[j]
        p_new[i] = (pa + source[i]) / (a_sum + diag)


@numba.njit(parallel=True, cache=True)
def ppe_vicinity(pos, kind, cat, nb_start, nb_index, support, p_new, p_out):
    """Category-2 particles take the new value of the nearest inner (cat 3) neighbour
    scaled by (2h - d*)/(2h); everything else is copied."""
    for i in prange(pos.shape[0]):
        if kind[i] != FLUID or cat[i] != 2:
            p_out[i] = p_new[i]
            continue
        xi = pos[i, 0]
        zi = pos[i, 1]
        best = 1e300
        best_j = -1
        for k in range(nb_start[i], nb_start[i + 1]):
            j = nb_index[k]
            if kind[j] != FLUID or cat[j] != 3:
                continue
            dx = xi - pos[j, 0]
            dz = zi - pos[j, 1]
            r2 = dx * dx + dz * dz
            if r2 < best and r2 <= support * support:
                best = r2
                best_j = j
        if best_j < 0:
            p_out[i] = 0.0
        else:
            p_out[i] = p_new[best_j] * (support - math.sqrt(best)) / support
