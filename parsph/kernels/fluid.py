"""The fluid interaction of one stage: δR-SPH momentum, continuity with density diffusion,
HPDC, viscosity (docs/theory.md §3, §4, §6), and the dummy-wall pressure (§9.1).

Units: positions m, velocities m/s, densities kg/m^3, pressures Pa, masses kg/m (2-D).
Every loop is a gather: particle i writes only its own outputs, so the result does not
depend on the thread count or on how the particles are split between ranks.
"""
import math

import numba
from numba import prange

from . import FLUID, WALL
from .eos import root_minus_one
from .wendland import wendland_f, wendland_w


@numba.njit(parallel=True, cache=True)
def dummy_wall_pressure(pos, rho, press, kind, wall_acc, nb_start, nb_index,
                        inv_h, w_a, support2, gx, gz, rho0, B, inv_gamma):
    """Pressure and density of every wall particle b, from its fluid neighbours f
    (Adami et al. 2012, docs/theory.md §9.1):

        p_b   = sum_f [p_f + rho_f (g - a_b).(r_b - r_f)] W_bf / sum_f W_bf   (0 if none)
        rho_b = rho0 (p_b/B + 1)^(1/gamma)

    a_b (wall_acc) is the wall's acceleration; pass zeros to reproduce DualSPHysics+,
    which uses g alone. Writes press[b] and rho[b] of wall particles only.
    """
    n = pos.shape[0]
    for b in prange(n):
        if kind[b] != WALL:
            continue
        xb = pos[b, 0]
        zb = pos[b, 1]
        gbx = gx - wall_acc[b, 0]
        gbz = gz - wall_acc[b, 1]
        sw = 0.0
        sp = 0.0
        for k in range(nb_start[b], nb_start[b + 1]):
            f = nb_index[k]
            if kind[f] != FLUID:
                continue
            dx = xb - pos[f, 0]
            dz = zb - pos[f, 1]
            r2 = dx * dx + dz * dz
            if r2 > support2:
                continue
            w = wendland_w(math.sqrt(r2), inv_h, w_a)
            sp += (press[f] + rho[f] * (gbx * dx + gbz * dz)) * w
            sw += w
        pb = sp / sw if sw > 0.0 else 0.0
        press[b] = pb
        rho[b] = rho0 * (pb / B + 1.0) ** inv_gamma


@numba.njit(parallel=True, cache=True)
def fluid_interaction(pos, vel, rho, press, mass, psi, kind, cat, normal,
                      nb_start, nb_index,
                      h, inv_h, f_coef, support2, eta2, c0, rho0, B, series, gx, gz,
                      beta0, ddt_coef, ddt_gz, alpha, nu, hpdc, hpdc_rate, want_ops_dt,
                      acc, drho, dpsi, viscdt, ops_dt):
    """Rates of change of every fluid particle i over its fluid and wall neighbours j.

    Momentum, Riemann form with the dissipation limiter (Zhang, Hu & Adams 2017 as coded
    in DualSPHysics+, docs/theory.md §4):
        a_i = - sum_j 2 m_j P*_ij / (rho_i rho_j) grad_i W_ij
        P*_ij = (p_i + p_j)/2 + phi_ij rho_bar (u_L - u_R)/2,  rho_bar = (rho_i + rho_j)/2
        phi_ij = beta0 (h / r_ij) min(max(u_L - u_R, 0), c0)
      with the tensile-instability control P* = (p_j - p_i)/2 + ... when p_i <= 0 and i is
      an inner particle (cat 3). Fluid j: u_L,R = u_i,j . e_ij, e_ij = (r_j - r_i)/r.
      Wall j (§4.3): u_L = -n_j.u_i, u_R = -u_L - 2 n_j.u_j (mirrored wall velocity), p_j the
      dummy pressure, rho_j -> rho^R = rho0 ((p_i + rho_i g.(r_j - r_i))/B + 1)^(1/gamma),
      evaluated as rho_i (1 + rho_i g.(r_j - r_i)/(p_i + B))^(1/gamma).
    Continuity with Fourtakas et al. (2019) density diffusion (§3):
        drho_i/dt = rho_i sum_j V_j u_ij.grad_i W_ij
                    - delta 2h c0 sum_{j fluid} [(rho_j - rho_i) - rho^H_ij]
                      (r_ij.grad_i W_ij)/(r_ij^2 + eta^2) V_j,
        rho^H_ij = rho0 [(1 + rho0 |g_z| (z_i - z_j)/B)^(1/gamma) - 1].
    HPDC (Fourtakas et al. 2023, §6), when `hpdc`: a_i += -sum_j (psi_j - psi_i) V_j grad W,
        dpsi_i/dt = c0^2 sum_j V_j u_ij.grad W - (pi c0/(2h)) psi_i, psi = 0 on walls.
    Artificial viscosity (Monaghan 1992) with coefficient alpha, laminar viscosity
    (Morris et al. 1997 form) with kinematic viscosity nu.
    Also returns viscdt_i = max_j max(0, u_ij.r_ij/(r^2+eta^2)) for the time step and the
    OPS time scale ops_dt_i = min(1, min_j 1/|u_ij.r_ij/(r^2+eta^2)|, h/|u_i|) (§4.4)
    when want_ops_dt.
    Gravity is not included in acc.
    """
    n = pos.shape[0]
    for i in prange(n):
        if kind[i] != FLUID:
            continue
        xi = pos[i, 0]
        zi = pos[i, 1]
        uxi = vel[i, 0]
        uzi = vel[i, 1]
        rhoi = rho[i]
        pi_ = press[i]
        psii = psi[i]
        tic = pi_ <= 0.0 and cat[i] == 3
        inv_pb = 1.0 / (pi_ + B)
        inv_rhoi = 1.0 / rhoi
        speed = math.sqrt(uxi * uxi + uzi * uzi)
        dti = 1.0
        lim = h / speed if speed > 0.0 else h / 1e-4
        if lim < dti:
            dti = lim
        ax = 0.0
        az = 0.0
        ar = 0.0
        dd = 0.0
        ap = 0.0
        vdt = 0.0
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
            inv_r = 1.0 / r
            fr = wendland_f(r, inv_h, f_coef)
            gwx = fr * dx
            gwz = fr * dz
            uxj = vel[j, 0]
            uzj = vel[j, 1]
            dvx = uxi - uxj
            dvz = uzi - uzj
            mj = mass[j]
            pj = press[j]
            if kj == FLUID:
                rhoj = rho[j]
                ul = -(uxi * dx + uzi * dz) * inv_r
                ur = -(uxj * dx + uzj * dz) * inv_r
            else:
                nx = normal[j, 0]
                nz = normal[j, 1]
                ul = -(nx * uxi + nz * uzi)
                ur = -ul - 2.0 * (nx * uxj + nz * uzj)
                y = rhoi * (-(gx * dx + gz * dz)) * inv_pb
                rhoj = rhoi * (1.0 + root_minus_one(y, series))
            inv_rhoj = 1.0 / rhoj
            du = ul - ur
            dpos = du if du > 0.0 else 0.0
            if dpos > c0:
                dpos = c0
            diss = 0.25 * beta0 * h * inv_r * dpos * (rhoi + rhoj) * du
            if tic:
                pst = 0.5 * (pj - pi_) + diss
            else:
                pst = 0.5 * (pi_ + pj) + diss
            vj = mj * inv_rhoj
            c = -2.0 * vj * pst * inv_rhoi
            ax += c * gwx
            az += c * gwz
            ugw = dvx * gwx + dvz * gwz
            ar += rhoi * vj * ugw
            if hpdc:
                psij = psi[j] if kj == FLUID else 0.0
                cp = -(psij - psii) * vj
                ax += cp * gwx
                az += cp * gwz
                ap += c0 * c0 * vj * ugw
            rgw = dx * gwx + dz * gwz
            inv_r2e = 1.0 / (r2 + eta2)
            if kj == FLUID and ddt_coef > 0.0:
                rho_h = rho0 * root_minus_one(ddt_gz * dz, series)
                dd -= ddt_coef * ((rhoj - rhoi) - rho_h) * rgw * inv_r2e * vj
            rdv = dx * dvx + dz * dvz
            s = rdv * inv_r2e
            if s > vdt:
                vdt = s
            if want_ops_dt:
                lim = 1.0 / abs(s) if s != 0.0 else 1e4
                if lim < dti:
                    dti = lim
            if alpha > 0.0 and rdv < 0.0:
                pi_visc = -alpha * c0 * h * s / (0.5 * (rhoi + rhoj))
                ax -= mj * pi_visc * gwx
                az -= mj * pi_visc * gwz
            if nu > 0.0:
                cv = 4.0 * nu * mj * rgw / (rhoi + rhoj) * inv_r2e
                ax += cv * dvx
                az += cv * dvz
        if hpdc:
            ap -= hpdc_rate * psii
        acc[i, 0] = ax
        acc[i, 1] = az
        drho[i] = ar + dd
        dpsi[i] = ap
        viscdt[i] = vdt
        ops_dt[i] = dti
