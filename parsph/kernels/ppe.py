"""The pressures of VEM, VEM+ and VCS, computed together once per step from the state at
t^n with the dt of the step being taken (docs/theory.md §5.1, §7.1-7.3, §12).

VEM (the paper's eq. 3), fluid neighbours only:
    <div u>^F_i = -sum_{j in F} (m_j/rho_j) u_ij . grad_i W_ij,   p_VEM,i = -rho_i c0^2 dt <div u>^F_i

VCS and VEM+ each take one explicit Jacobi sweep per time step of a weakly-compressible
pressure Poisson equation with the same operator (Morris/Cummins Laplacian):
    sum_j a_ij (p_j - p_i) - d p_i = -s_i,
    a_ij = 8 m_j / (rho_i + rho_j)^2 (-r_ij . grad_i W_ij) / r_ij^2            (F and B)
    p_i^{k+1} = (sum_j a_ij p_j^k + s_i) / (sum_j a_ij + d)
  VCS:  s_i = (rho~_i - rhoref)/(rhoref dt^2), d = 1/(rhoref c0^2 dt^2), rho~ the kernel sum
  VEM+: s_i = -<div u>^F_i / dt,               d = 1/(rho0 c0^2 dt^2)   (eq. 4, §12 option B)
k is the time-step index: p^k is the persistent array of the previous step.
The VEM+ design choices §12 leaves open are arguments (case keys scheme.vem_plus_*):
vem2_source_all takes s_i from the fluid-and-wall divergence divu_all instead of <div u>^F,
vem2_diagonal multiplies d (1 = option B, 0 = option A, the literal PPE), and
vem2_solve_wall_vicinity solves category 4 instead of holding it at 0.

Boundary conditions on the new values (§7.3): 0 for splash, free-surface and wall-vicinity
particles (categories 0, 1, 4); free-surface vicinity (2): the new value of the nearest inner
neighbour k* times (2h - d*)/(2h), 0 if there is none (the reference code leaves that case
undefined); wall particles: the Shepard average of the fluid's old values p^k (0 if none),
an approximation of a homogeneous Neumann condition.
Units: p in Pa, a_ij and d in m^(4-D)/kg (m/kg in 2-D, per metre of span; 1/kg in 3-D),
s_i in 1/s^2. `build(dim)` returns the kernels for D = 2 or 3.
"""
import functools
import math
from types import SimpleNamespace

import numba
import numpy as np
from numba import prange

from ..codes import FLUID, FREE_SURFACE, INNER, SPLASH, SURFACE_VICINITY, WALL, WALL_VICINITY
from .space import (FLUID_ONLY, FLUID_OR_WALL, dot, load, pair, particle_volume, separation,
                    store)
from .wendland import wendland_f, wendland_w


@functools.cache
def build(dim):
    @numba.njit(parallel=True, cache=True, fastmath={"contract"})
    def pressure_sweep(P, nb, kc, dt, rhoref, S, switch, X):
        """<div u>^F and p_VEM for every fluid particle (into X.divu_fluid, X.p_vem; X a
        kernels.record.SchemePressures); when switch.with_vcs / switch.with_vem2 (a
        kernels.record.SweepSwitches) the Jacobi sweep of p_VCS / p_VEM-II from the
        previous step's X.p_vcs / X.p_vem2 into X.vcs_new / X.vem2_new, with the Dirichlet
        (SPLASH, FREE_SURFACE, WALL_VICINITY; for p_VEM-II WALL_VICINITY only unless
        switch.solve_wall_vicinity) and wall conditions; a particle without neighbours
        under option A (zero diagonal) keeps p_VEM-II = 0. S: the kernel sum and the
        fluid-and-wall divergence of the surface pass. The vicinity condition
        (SURFACE_VICINITY) needs the new inner values: `ppe_vicinity`. V_j is formed once
        per particle, and a * b + c contracted into fused multiply-adds (docs/theory.md
        §4.5; the coefficients of `ppe_coefficients`, which must be symmetric bit for bit,
        are not)."""
        pos = P.pos
        vel = P.vel
        rho = P.rho
        mass = P.mass
        kind = P.kind
        cat = P.cat
        nb_start = nb.start
        nb_index = nb.index
        kernel_sum = S.kernel_sum
        divu_all = S.divu
        with_vcs = switch.with_vcs
        with_vem2 = switch.with_vem2
        vem2_source_all = switch.source_all
        vem2_solve_wall_vicinity = switch.solve_wall_vicinity
        vem2_diagonal = switch.diagonal
        divu_fluid = X.divu_fluid
        p_vem = X.p_vem
        p_vcs_old = X.p_vcs
        p_vem2_old = X.p_vem2
        p_vcs_new = X.vcs_new
        p_vem2_new = X.vem2_new
        c0 = kc.c0
        d_vcs = 1.0 / (rhoref * c0 * c0 * dt * dt)
        d_vem2 = vem2_diagonal / (kc.rho0 * c0 * c0 * dt * dt)
        c2dt = c0 * c0 * dt
        volume = np.empty(pos.shape[0])
        for j in prange(pos.shape[0]):
            volume[j] = particle_volume(mass, rho, kind, j, False)
        for i in prange(pos.shape[0]):
            ki = kind[i]
            xi, yi, zi = load(pos, i, dim)
            if ki == WALL:
                divu_fluid[i] = 0.0
                p_vem[i] = 0.0
                sw = 0.0
                s1 = 0.0
                s2 = 0.0
                for k in range(nb_start[i], nb_start[i + 1]):
                    j = nb_index[k]
                    if kind[j] != FLUID:
                        continue
                    r2 = separation(pos, xi, yi, zi, j, dim)[3]
                    if r2 > kc.support2:
                        continue
                    w = wendland_w(math.sqrt(r2), kc.inv_h, kc.w_a)
                    sw += w
                    s1 += p_vcs_old[j] * w
                    s2 += p_vem2_old[j] * w
                p_vcs_new[i] = s1 / sw if sw > 0.0 and with_vcs else 0.0
                p_vem2_new[i] = s2 / sw if sw > 0.0 and with_vem2 else 0.0
                continue
            if ki != FLUID:
                continue
            uxi, uyi, uzi = load(vel, i, dim)
            rhoi = rho[i]
            dv = 0.0
            a_sum = 0.0
            pa1 = 0.0
            pa2 = 0.0
            for k in range(nb_start[i], nb_start[i + 1]):
                ok, j, dx, dy, dz, r2 = pair(pos, kind, nb_index, k, xi, yi, zi, kc.support2,
                                             FLUID_OR_WALL, dim)
                if not ok:
                    continue
                kj = kind[j]
                fr = wendland_f(math.sqrt(r2), kc.inv_h, kc.f_coef)
                if kj == FLUID:
                    uxj, uyj, uzj = load(vel, j, dim)
                    dv -= volume[j] * fr * dot(uxi - uxj, uyi - uyj, uzi - uzj, dx, dy, dz,
                                               dim)
                rs = rhoi + rho[j]
                a = 8.0 * mass[j] / (rs * rs) * (-fr)      # (-r . grad W)/r^2 = -F
                a_sum += a
                pa1 += a * p_vcs_old[j]
                pa2 += a * p_vem2_old[j]
            divu_fluid[i] = dv
            p_vem[i] = -rhoi * c2dt * dv
            c = cat[i]
            dirichlet = c == SPLASH or c == FREE_SURFACE or c == WALL_VICINITY
            if with_vcs and not dirichlet:
                src = (kernel_sum[i] - rhoref) / (rhoref * dt * dt)
                p_vcs_new[i] = (pa1 + src) / (a_sum + d_vcs)
            else:
                p_vcs_new[i] = 0.0
            dirichlet2 = c == SPLASH or c == FREE_SURFACE or (
                c == WALL_VICINITY and not vem2_solve_wall_vicinity)
            if with_vem2 and not dirichlet2 and a_sum + d_vem2 > 0.0:
                src2 = divu_all[i] if vem2_source_all else dv
                p_vem2_new[i] = (pa2 - src2 / dt) / (a_sum + d_vem2)
            else:
                p_vem2_new[i] = 0.0

    @numba.njit(parallel=True, cache=True)
    def ppe_vicinity(P, nb, kc, X):
        """SURFACE_VICINITY particles take the new values (X.vcs_new, X.vem2_new) of the
        nearest INNER neighbour scaled by (2h - d*)/(2h) (0 if none); every other particle
        copies its new values. Writes the persistent arrays X.p_vcs, X.p_vem2."""
        pos = P.pos
        kind = P.kind
        cat = P.cat
        nb_start = nb.start
        nb_index = nb.index
        p_vcs = X.p_vcs
        p_vem2 = X.p_vem2
        p_vcs_new = X.vcs_new
        p_vem2_new = X.vem2_new
        support = kc.support
        for i in prange(pos.shape[0]):
            if kind[i] != FLUID or cat[i] != SURFACE_VICINITY:
                p_vcs[i] = p_vcs_new[i]
                p_vem2[i] = p_vem2_new[i]
                continue
            xi, yi, zi = load(pos, i, dim)
            best = 1e300
            best_j = -1
            for k in range(nb_start[i], nb_start[i + 1]):
                j = nb_index[k]
                if kind[j] != FLUID or cat[j] != INNER:
                    continue
                r2 = separation(pos, xi, yi, zi, j, dim)[3]
                if r2 < best and r2 <= support * support:
                    best = r2
                    best_j = j
            if best_j < 0:
                p_vcs[i] = 0.0
                p_vem2[i] = 0.0
            else:
                f = (support - math.sqrt(best)) / support
                p_vcs[i] = p_vcs_new[best_j] * f
                p_vem2[i] = p_vem2_new[best_j] * f

    # ------------------------------------------------------------------------------------------
    # The converged VEM+ solve (scheme.vem_plus_solver = "cg"): the paper's eq. 4,
    #     { div(grad p_II / rho) }_i = <div u>_i / dt,
    # as the symmetric positive definite system  (A + d) p = b  over the unknown particles U
    # (fluid, not Dirichlet), with
    #     (A p)_i = sum_{j in F} a_ij (p_i - p_j),   a_ij = 8 m_j/(rho_i + rho_j)^2 (-F_ij),
    #     b_i = -<div u>_i / dt,                    d = diagonal / (rho0 c0^2 dt^2)  (0: eq. 4)
    # p_j = 0 for the Dirichlet particles (free surface, splash and, by choice, wall vicinity);
    # wall neighbours are left out of the sum, which is the homogeneous Neumann condition
    # p_w = p_i pair by pair (no flux through the wall). a_ij = a_ji exactly (equal fluid
    # masses), so A is symmetric; with a Dirichlet particle in reach of every connected set of
    # unknowns it is positive definite. Units: a_ij, A in m^(4-D)/kg, p in
    # Pa, b in 1/s^2.
    # ------------------------------------------------------------------------------------------

    @numba.njit(parallel=True, cache=True)
    def ppe_coefficients(P, nb, kc, coef, diag):
        """coef[k] = a_ij of the neighbour-list entry k (i's row, j = nb.index[k]) for a fluid
        pair within 2h, 0 otherwise; diag[i] = sum_k coef[k] (0 for walls)."""
        pos = P.pos
        rho = P.rho
        mass = P.mass
        kind = P.kind
        nb_start = nb.start
        nb_index = nb.index
        for i in prange(pos.shape[0]):
            s = 0.0
            fluid_i = kind[i] == FLUID
            xi, yi, zi = load(pos, i, dim)
            for k in range(nb_start[i], nb_start[i + 1]):
                coef[k] = 0.0
                if not fluid_i:
                    continue
                ok, j, _, _, _, r2 = pair(pos, kind, nb_index, k, xi, yi, zi, kc.support2,
                                          FLUID_ONLY, dim)
                if not ok:
                    continue
                fr = wendland_f(math.sqrt(r2), kc.inv_h, kc.f_coef)
                rs = rho[i] + rho[j]
                a = 8.0 * mass[j] / (rs * rs) * (-fr)
                coef[k] = a
                s += a
            diag[i] = s


    # ------------------------------------------------------------------------------------------
    # The nested operator (scheme.vem_plus_laplacian = "nested"): eq. 4's div(grad p / rho)
    # written with parsph's own SPH divergence and gradient, so that one converged solve
    # removes the discrete divergence it starts from:
    #     D_i u = sum_{j in F+B} V_j (u_j - u_i) . grad_i W_ij       (the <div u> of §11; walls
    #                                                                  move with the tank)
    #     G_i p = sum_{j in F+B} V_j (p_i + p_j) grad_i W_ij,  p = 0 on walls,
    # G = -D^T in the inner product sum_i V_i (.)(.) (summation by parts), so
    #     K p = -D(G p / rho)  is symmetric positive semi-definite in that inner product,
    # and K p = -<div u>/dt makes D(u - dt G p / rho) = 0 on the unknown particles. The
    # acceleration is a_II = -G p / rho. Units: G p / rho in m/s^2 per Pa... G p in Pa/m.
    # ------------------------------------------------------------------------------------------

    @numba.njit(parallel=True, cache=True)
    def nested_gradient(P, nb, kc, p, out):
        """out_i = G_i p / rho_i [m/s^2 for p in Pa] for fluid i (p read on fluid neighbours
        only, walls count with p = 0); 0 for walls."""
        pos = P.pos
        rho = P.rho
        mass = P.mass
        kind = P.kind
        nb_start = nb.start
        nb_index = nb.index
        for i in prange(pos.shape[0]):
            store(out, i, 0.0, 0.0, 0.0, dim)
            if kind[i] != FLUID:
                continue
            xi, yi, zi = load(pos, i, dim)
            gx = 0.0
            gy = 0.0
            gz = 0.0
            pi = p[i]
            for k in range(nb_start[i], nb_start[i + 1]):
                ok, j, dx, dy, dz, r2 = pair(pos, kind, nb_index, k, xi, yi, zi, kc.support2,
                                             FLUID_OR_WALL, dim)
                if not ok:
                    continue
                kj = kind[j]
                fr = wendland_f(math.sqrt(r2), kc.inv_h, kc.f_coef)
                c = mass[j] / rho[j] * (pi + (p[j] if kj == FLUID else 0.0)) * fr
                gx += c * dx
                gy += c * dy
                gz += c * dz
            store(out, i, gx / rho[i], gy / rho[i], gz / rho[i], dim)

    @numba.njit(parallel=True, cache=True)
    def nested_product(P, unknown, nb, kc, g, out):
        """out_i = -V_i D_i g for unknown i (g on fluid neighbours, 0 on walls), 0 elsewhere:
        the V-weighted product of K with the p that gave g = G p / rho."""
        pos = P.pos
        rho = P.rho
        mass = P.mass
        kind = P.kind
        nb_start = nb.start
        nb_index = nb.index
        for i in prange(pos.shape[0]):
            if not unknown[i]:
                out[i] = 0.0
                continue
            xi, yi, zi = load(pos, i, dim)
            s = 0.0
            gxi, gyi, gzi = load(g, i, dim)
            for k in range(nb_start[i], nb_start[i + 1]):
                ok, j, dx, dy, dz, r2 = pair(pos, kind, nb_index, k, xi, yi, zi, kc.support2,
                                             FLUID_OR_WALL, dim)
                if not ok:
                    continue
                kj = kind[j]
                fr = wendland_f(math.sqrt(r2), kc.inv_h, kc.f_coef)
                if kj == FLUID:
                    gx, gy, gz = load(g, j, dim)
                else:
                    gx = 0.0
                    gy = 0.0
                    gz = 0.0
                s += mass[j] / rho[j] * fr * dot(gx - gxi, gy - gyi, gz - gzi, dx, dy, dz, dim)
            out[i] = -mass[i] / rho[i] * s

    return SimpleNamespace(pressure_sweep=pressure_sweep, ppe_vicinity=ppe_vicinity,
                           ppe_coefficients=ppe_coefficients, nested_gradient=nested_gradient,
                           nested_product=nested_product)


@numba.njit(parallel=True, cache=True)
def ppe_matvec(nb, coef, diag, d, unknown, p, out):
    """out_i = (diag_i + d) p_i - sum_k coef[k] p_j for unknown i, 0 elsewhere (p holds 0
    on every particle that is not unknown, halo rows up to date). Dimension-free."""
    nb_start = nb.start
    nb_index = nb.index
    for i in prange(p.shape[0]):
        if not unknown[i]:
            out[i] = 0.0
            continue
        s = (diag[i] + d) * p[i]
        for k in range(nb_start[i], nb_start[i + 1]):
            s -= coef[k] * p[nb_index[k]]
        out[i] = s
