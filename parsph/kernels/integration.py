"""Symplectic position-Verlet predictor-corrector (DualSPHysics StepAlgorithm 2;
docs/theory.md §10.2), fluid particles only.

    predictor:  rho^{n+1/2} = rho^n + dt/2 drho^n,   psi^{n+1/2} = psi^n + dt/2 dpsi^n
                u^{n+1/2} = u^n + dt/2 (a^n + g),    x^{n+1/2} = x^n + dt/2 u^n
    corrector:  eps = -(drho^{n+1/2} / rho^{n+1/2}) dt,  rho^{n+1} = rho^n (2 - eps)/(2 + eps)
                psi^{n+1} = psi^n + dt dpsi^{n+1/2}
                u^{n+1} = u^n + dt (a^{n+1/2} + g)
                x^{n+1} = x^n + dt/2 (u^n + u^{n+1}) + shift
    with a^{n+1/2} including the capped VEM acceleration in the corrector only.
"""
import math

import numba
from numba import prange

from . import FLUID, LOST

LOST_DENSITY = 1
LOST_MOVED = 2
LOST_DOMAIN = 3
LOST_NAN = 4


@numba.njit(parallel=True, cache=True)
def predictor_update(kind, pos, vel, rho, psi, pos_n, vel_n, rho_n, psi_n, acc, drho, dpsi,
                     gx, gz, dt):
    half = 0.5 * dt
    for i in prange(pos.shape[0]):
        if kind[i] != FLUID:
            continue
        rho[i] = rho_n[i] + half * drho[i]
        psi[i] = psi_n[i] + half * dpsi[i]
        vel[i, 0] = vel_n[i, 0] + half * (acc[i, 0] + gx)
        vel[i, 1] = vel_n[i, 1] + half * (acc[i, 1] + gz)
        pos[i, 0] = pos_n[i, 0] + half * vel_n[i, 0]
        pos[i, 1] = pos_n[i, 1] + half * vel_n[i, 1]


@numba.njit(parallel=True, cache=True)
def corrector_update(kind, pos, vel, rho, psi, pos_n, vel_n, rho_n, psi_n, acc, acc_vem,
                     vem_cap, drho, dpsi, shift, gx, gz, dt, rho_min, rho_max, move_limit, lo_x, lo_z, hi_x, hi_z,
                     lost_reason):
    """Full-step update. acc_vem, the VEM/VEM+ acceleration, is added to acc with its
    magnitude capped at vem_cap * |acc| (docs/theory.md §5.3; vem_cap = 0: no cap; vem_cap < 0:
    VEM off). shift is added to the position (VCS + OPS). Flags particles that must be removed (kind -> LOST, with the
    reason in lost_reason: density out of [rho_min, rho_max], a displacement component
    above move_limit in one step, outside the domain box, or a non-finite value)."""
    for i in prange(pos.shape[0]):
        lost_reason[i] = 0
        if kind[i] != FLUID:
            continue
        eps = -(drho[i] / rho[i]) * dt
        r = rho_n[i] * (2.0 - eps) / (2.0 + eps)
        rho[i] = r
        psi[i] = psi_n[i] + dt * dpsi[i]
        ax = acc[i, 0]
        az = acc[i, 1]
        if vem_cap >= 0.0:
            vx = acc_vem[i, 0]
            vz = acc_vem[i, 1]
            mag = math.sqrt(vx * vx + vz * vz)
            amax = vem_cap * math.sqrt(ax * ax + az * az)
            if vem_cap > 0.0 and mag > amax:
                ax += amax * vx / mag
                az += amax * vz / mag
            else:
                ax += vx
                az += vz
        ux = vel_n[i, 0] + dt * (ax + gx)
        uz = vel_n[i, 1] + dt * (az + gz)
        x = pos_n[i, 0] + 0.5 * dt * (vel_n[i, 0] + ux) + shift[i, 0]
        z = pos_n[i, 1] + 0.5 * dt * (vel_n[i, 1] + uz) + shift[i, 1]
        vel[i, 0] = ux
        vel[i, 1] = uz
        pos[i, 0] = x
        pos[i, 1] = z
        reason = 0
        if not (r == r and ux == ux and uz == uz and x == x and z == z):
            reason = LOST_NAN
        elif r < rho_min or r > rho_max:
            reason = LOST_DENSITY
        elif abs(x - pos_n[i, 0]) > move_limit or abs(z - pos_n[i, 1]) > move_limit:
            reason = LOST_MOVED
        elif not (lo_x < x < hi_x and lo_z < z < hi_z):
            reason = LOST_DOMAIN
        if reason != 0:
            lost_reason[i] = reason
            kind[i] = LOST
