"""Symplectic position-Verlet predictor-corrector (DualSPHysics StepAlgorithm 2;
docs/theory.md §10.2), fluid particles only.

    predictor:  rho^{n+1/2} = rho^n + dt/2 drho^n,   psi^{n+1/2} = psi^n + dt/2 dpsi^n
                u^{n+1/2} = u^n + dt/2 (a^n + g),    x^{n+1/2} = x^n + dt/2 u^n
    corrector:  eps = -(drho^{n+1/2} / rho^{n+1/2}) dt,  rho^{n+1} = rho^n (2 - eps)/(2 + eps)
                psi^{n+1} = psi^n + dt dpsi^{n+1/2}
                u^{n+1} = u^n + dt (a^{n+1/2} + g)
                x^{n+1} = x^n + dt/2 (u^n + u^{n+1}) + shift
    with a^{n+1/2} including the capped VEM acceleration in the corrector only.
`build(dim)` returns the updates for D = 2 or 3.
"""
import functools
import math
from types import SimpleNamespace

import numba
from numba import prange

from ..codes import FLUID, LOST, LOST_DENSITY, LOST_DOMAIN, LOST_MOVED, LOST_NAN
from .space import dot, load, store


@functools.cache
def build(dim):
    @numba.njit(parallel=True, cache=True)
    def predictor_update(P, rows, start, rates, kc, dt):
        """The half step of the fluid particles of `rows` from the state at t^n (`start`,
        a kernels.record.StepStart) with `rates` into P.pos, P.vel, P.rho, P.psi."""
        kind = P.kind
        pos = P.pos
        vel = P.vel
        rho = P.rho
        psi = P.psi
        pos_n = start.pos
        vel_n = start.vel
        rho_n = start.rho
        psi_n = start.psi
        acc = rates.acc
        drho = rates.drho
        dpsi = rates.dpsi
        half = 0.5 * dt
        for row in prange(rows.shape[0]):
            i = rows[row]
            if kind[i] != FLUID:
                continue
            rho[i] = rho_n[i] + half * drho[i]
            psi[i] = psi_n[i] + half * dpsi[i]
            ax, ay, az = load(acc, i, dim)
            ux, uy, uz = load(vel_n, i, dim)
            x, y, z = load(pos_n, i, dim)
            store(vel, i, ux + half * (ax + kc.gx), uy + half * (ay + kc.gy),
                  uz + half * (az + kc.gz), dim)
            store(pos, i, x + half * ux, y + half * uy, z + half * uz, dim)

    @numba.njit(parallel=True, cache=True)
    def corrector_update(P, rows, start, rates, acc_vem, vem_cap, shift, kc, dt, box_lo,
                         box_hi, lost_reason):
        """Full-step update of the fluid particles of `rows` from `start` with `rates`,
        into P.pos, P.vel, P.rho, P.psi (lost_reason is 0 outside `rows`).
        acc_vem, the VEM/VEM+ acceleration, is added to rates.acc with its magnitude
        capped at vem_cap * |acc| (docs/theory.md §5.3; vem_cap = 0: no cap; vem_cap < 0:
        VEM off). shift is added to the position (VCS + OPS). Flags particles that must be
        removed (P.kind -> LOST, with the reason in lost_reason: density out of
        [kc.rho_min, kc.rho_max], a displacement component above kc.move_limit in one
        step, outside the domain box [box_lo, box_hi] (length-D arrays), or a non-finite
        value)."""
        kind = P.kind
        pos = P.pos
        vel = P.vel
        rho = P.rho
        psi = P.psi
        pos_n = start.pos
        vel_n = start.vel
        rho_n = start.rho
        psi_n = start.psi
        acc = rates.acc
        drho = rates.drho
        dpsi = rates.dpsi
        rho_min = kc.rho_min
        rho_max = kc.rho_max
        move_limit = kc.move_limit
        lost_reason[:] = 0
        for row in prange(rows.shape[0]):
            i = rows[row]
            if kind[i] != FLUID:
                continue
            eps = -(drho[i] / rho[i]) * dt
            r = rho_n[i] * (2.0 - eps) / (2.0 + eps)
            rho[i] = r
            psi[i] = psi_n[i] + dt * dpsi[i]
            ax, ay, az = load(acc, i, dim)
            if vem_cap >= 0.0:
                vx, vy, vz = load(acc_vem, i, dim)
                mag = math.sqrt(dot(vx, vy, vz, vx, vy, vz, dim))
                amax = vem_cap * math.sqrt(dot(ax, ay, az, ax, ay, az, dim))
                if vem_cap > 0.0 and mag > amax:
                    ax += amax * vx / mag
                    ay += amax * vy / mag
                    az += amax * vz / mag
                else:
                    ax += vx
                    ay += vy
                    az += vz
            unx, uny, unz = load(vel_n, i, dim)
            xn, yn, zn = load(pos_n, i, dim)
            sx, sy, sz = load(shift, i, dim)
            ux = unx + dt * (ax + kc.gx)
            uy = uny + dt * (ay + kc.gy)
            uz = unz + dt * (az + kc.gz)
            x = xn + 0.5 * dt * (unx + ux) + sx
            y = yn + 0.5 * dt * (uny + uy) + sy
            z = zn + 0.5 * dt * (unz + uz) + sz
            store(vel, i, ux, uy, uz, dim)
            store(pos, i, x, y, z, dim)
            reason = 0
            finite = r == r and ux == ux and uz == uz and x == x and z == z
            if dim == 3:
                finite = finite and uy == uy and y == y
            if not finite:
                reason = LOST_NAN
            elif r < rho_min or r > rho_max:
                reason = LOST_DENSITY
            elif abs(x - xn) > move_limit or abs(z - zn) > move_limit or (
                    dim == 3 and abs(y - yn) > move_limit):
                reason = LOST_MOVED
            elif not (box_lo[0] < x < box_hi[0] and box_lo[dim - 1] < z < box_hi[dim - 1]
                      and (dim == 2 or box_lo[1] < y < box_hi[1])):
                reason = LOST_DOMAIN
            if reason != 0:
                lost_reason[i] = reason
                kind[i] = LOST

    return SimpleNamespace(predictor_update=predictor_update,
                           corrector_update=corrector_update)
