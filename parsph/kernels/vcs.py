"""The corrections that follow from the step's pressures (docs/theory.md §5.2, §7.4), in one
pass over the neighbours:

VEM / VEM+ acceleration of a corrective pressure P (p_VEM, or p_VEM + p_VEM-II), fluid
neighbours only:
    a_i = -sum_{j in F} m_j (P_i + P_j)/(rho_i rho_j) grad_i W_ij
    a_i = -sum_{j in F} m_j (P_j - P_i)/(rho_i rho_j) grad_i W_ij    if P_i <= 0, i INNER
or, with `corrected_gradient` (VEM+ with scheme.vem_plus_gradient = "corrected"), the
L-corrected difference gradient, exact for a linear P and zero for a constant one:
    a_i = -(1/rho_i) L_i sum_{j in F} (m_j/rho_j) (P_j - P_i) grad_i W_ij        [m/s^2]
(wall neighbours left out: the homogeneous Neumann wall P_w = P_i of the converged VEM+
solve adds nothing to a difference form).

VCS shift (Khayyer et al. 2022) from the L-corrected gradient of p_VCS, fluid and walls:
    dr_i = -(dt^2 / rho_i) sum_j (p_j - p_i) (m_j/rho_j) L_i grad_i W_ij        [m]
    0 for SPLASH particles, |dr| capped at h/20 keeping the direction.
"""
import functools
import math
from types import SimpleNamespace

import numba
import numpy as np
from numba import prange

from ..codes import FLUID, INNER, SPLASH
from .space import FLUID_OR_WALL, apply_matrix, dot, load, pair, particle_volume, store
from .wendland import wendland_f


@functools.cache
def build(dim):
    @numba.njit(parallel=True, cache=True, fastmath={"contract"})
    def corrective_terms(P, nb, kc, with_vem, p_corr, corrected_gradient, with_vcs, p_vcs,
                         dt, acc_vem, shift):
        """acc_vem of the corrective pressure p_corr (with_vem) and the VCS shift of p_vcs
        (with_vcs), the formulas above; both 0 for walls. V_j is formed once per particle,
        and a * b + c contracted into fused multiply-adds (docs/theory.md §4.5)."""
        pos = P.pos
        rho = P.rho
        mass = P.mass
        kind = P.kind
        cat = P.cat
        corr = P.corr
        nb_start = nb.start
        nb_index = nb.index
        cap = kc.shift_cap
        volume = np.empty(pos.shape[0])
        for j in prange(pos.shape[0]):
            volume[j] = particle_volume(mass, rho, kind, j, True)
        for i in prange(pos.shape[0]):
            store(acc_vem, i, 0.0, 0.0, 0.0, dim)
            store(shift, i, 0.0, 0.0, 0.0, dim)
            if kind[i] != FLUID:
                continue
            xi, yi, zi = load(pos, i, dim)
            rhoi = rho[i]
            pc = p_corr[i]
            tic = pc <= 0.0 and cat[i] == INNER
            pv = p_vcs[i]
            ax = 0.0
            ay = 0.0
            az = 0.0
            gx = 0.0
            gy = 0.0
            gz = 0.0
            for k in range(nb_start[i], nb_start[i + 1]):
                ok, j, dx, dy, dz, r2 = pair(pos, kind, nb_index, k, xi, yi, zi, kc.support2,
                                             FLUID_OR_WALL, dim)
                if not ok:
                    continue
                kj = kind[j]
                fr = wendland_f(math.sqrt(r2), kc.inv_h, kc.f_coef)
                vj = volume[j]
                if with_vem and kj == FLUID:
                    pp = p_corr[j] - pc if (tic or corrected_gradient) else pc + p_corr[j]
                    c = -vj * pp / rhoi * fr
                    ax += c * dx
                    ay += c * dy
                    az += c * dz
                if with_vcs:
                    c = (p_vcs[j] - pv) * vj * fr
                    gx += c * dx
                    gy += c * dy
                    gz += c * dz
            if corrected_gradient:
                cx, cy, cz = apply_matrix(corr, i, ax, ay, az, dim)
                store(acc_vem, i, cx, cy, cz, dim)
            else:
                store(acc_vem, i, ax, ay, az, dim)
            if with_vcs and cat[i] != SPLASH:
                f = -dt * dt / rhoi
                lx, ly, lz = apply_matrix(corr, i, gx, gy, gz, dim)
                sx = f * lx
                sy = f * ly
                sz = f * lz
                norm = math.sqrt(dot(sx, sy, sz, sx, sy, sz, dim))
                if norm > cap:
                    sx *= cap / norm
                    sy *= cap / norm
                    sz *= cap / norm
                store(shift, i, sx, sy, sz, dim)

    return SimpleNamespace(corrective_terms=corrective_terms)
