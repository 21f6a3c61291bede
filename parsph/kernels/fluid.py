"""The fluid interaction of one stage: δR-SPH momentum, continuity with density diffusion,
HPDC, viscosity (docs/theory.md §3, §4, §6), and the dummy-wall pressure (§9.1).

Units: positions m, velocities m/s, densities kg/m^3, pressures Pa, masses kg (3-D) or
kg/m (2-D, per metre of span). Every loop is a gather: particle i writes only its own
outputs, so the result does not depend on the thread count or on how the particles are
split between ranks. `build(dim)` returns the kernels for D = 2 or 3.
"""
import functools
import math
from types import SimpleNamespace

import numba
import numpy as np
from numba import prange

from ..codes import FLUID, INNER
from .eos import root_minus_one
from .space import FLUID_ONLY, WALL_ONLY, dot, load, pair, particle_volume, separation, store
from .wendland import wendland_f, wendland_w


@numba.njit(cache=True, inline="always")
def riemann_pressure(pi_, pj, rhoi, rhoj, du, inv_r, tic, kc):
    """P*_ij of the Riemann solver with the dissipation limiter and the tensile-instability
    control (docs/theory.md §4.1) [Pa]; du = u_L - u_R."""
    dpos = du if du > 0.0 else 0.0
    if dpos > kc.c0:
        dpos = kc.c0
    diss = 0.25 * kc.beta0 * kc.h * inv_r * dpos * (rhoi + rhoj) * du
    if tic:
        return 0.5 * (pj - pi_) + diss
    return 0.5 * (pi_ + pj) + diss


@numba.njit(cache=True, inline="always")
def wall_state(rhoi, inv_pb, uxi, uyi, uzi, uxj, uyj, uzj, nx, ny, nz, dx, dy, dz, kc, dim):
    """(u_L, u_R, rho_j) of a wall neighbour j (§4.3): the mirrored wall velocity and the
    density rho^R of the fluid's pressure carried hydrostatically to the wall."""
    ul = -dot(nx, ny, nz, uxi, uyi, uzi, dim)
    ur = -ul - 2.0 * dot(nx, ny, nz, uxj, uyj, uzj, dim)
    y = rhoi * (-dot(kc.gx, kc.gy, kc.gz, dx, dy, dz, dim)) * inv_pb
    return ul, ur, rhoi * (1.0 + root_minus_one(y, kc.series))


@numba.njit(cache=True, inline="always")
def neighbour_sums(P, volume, nb, kc, i, own, sums, accept, terms, dim):
    """The pair sums of the fluid interaction (`interaction`) of fluid particle i over its
    neighbours of one kind (accept: FLUID_ONLY or WALL_ONLY), added to `sums` =
    (sx, sy, sz, vx, vy, vz, sdiv, sddt, vdt, dti): sum_j V_j F P*_ij r_ij, the HPDC and
    viscous forces, sum_j V_j F u_ij.r_ij, the density-diffusion sum, max_j of the
    time-step rate and the OPS time scale. `own` = (x, y, z, u, v, w, rho, p, psi, tic,
    1/(p + B)) of i; `terms` the InteractionTerms as constants of the compiled code."""
    hpdc, want_ops_dt, artificial_viscosity, laminar_viscosity, no_slip = terms
    xi, yi, zi, uxi, uyi, uzi, rhoi, pi_, psii, tic, inv_pb = own
    sx, sy, sz, vx, vy, vz, sdiv, sddt, vdt, dti = sums
    pos = P.pos
    vel = P.vel
    rho = P.rho
    press = P.press
    mass = P.mass
    psi = P.psi
    kind = P.kind
    normal = P.normal
    nb_start = nb.start
    nb_index = nb.index
    h = kc.h
    c0 = kc.c0
    fluid_pairs = accept == FLUID_ONLY
    for k in range(nb_start[i], nb_start[i + 1]):
        ok, j, dx, dy, dz, r2 = pair(pos, kind, nb_index, k, xi, yi, zi, kc.support2,
                                     accept, dim)
        if not ok:
            continue
        r = math.sqrt(r2)
        inv_r = 1.0 / r
        fr = wendland_f(r, kc.inv_h, kc.f_coef)
        uxj, uyj, uzj = load(vel, j, dim)
        dvx = uxi - uxj
        dvy = uyi - uyj
        dvz = uzi - uzj
        rdv = dot(dx, dy, dz, dvx, dvy, dvz, dim)
        if fluid_pairs:
            rhoj = rho[j]
            vj = volume[j]
            du = -rdv * inv_r
        else:
            nx, ny, nz = load(normal, j, dim)
            ul, ur, rhoj = wall_state(rhoi, inv_pb, uxi, uyi, uzi, uxj, uyj, uzj,
                                      nx, ny, nz, dx, dy, dz, kc, dim)
            vj = mass[j] / rhoj
            du = ul - ur
        vf = vj * fr
        c = riemann_pressure(pi_, press[j], rhoi, rhoj, du, inv_r, tic, kc) * vf
        sx += c * dx
        sy += c * dy
        sz += c * dz
        sdiv += vf * rdv
        inv_r2e = 1.0 / (r2 + kc.eta2)
        if fluid_pairs and kc.ddt_coef > 0.0:
            rho_h = kc.rho0 * root_minus_one(kc.ddt_gz * dz, kc.series)
            sddt += ((rhoj - rhoi) - rho_h) * vf * r2 * inv_r2e
        s = rdv * inv_r2e
        if s > vdt:
            vdt = s
        if want_ops_dt:
            lim = 1.0 / abs(s) if s != 0.0 else 1e4
            if lim < dti:
                dti = lim
        if hpdc:
            cp = (psii - psi[j]) * vf if fluid_pairs else psii * vf
            vx += cp * dx
            vy += cp * dy
            vz += cp * dz
        if artificial_viscosity and rdv < 0.0:
            cv = kc.alpha * c0 * h * s / (0.5 * (rhoi + rhoj)) * mass[j] * fr
            vx += cv * dx
            vy += cv * dy
            vz += cv * dz
        if laminar_viscosity:
            cv = 4.0 * kc.nu * mass[j] * fr * r2 / (rhoi + rhoj) * inv_r2e
            if no_slip and not fluid_pairs:
                uxw, uyw, uzw = load(P.wall_vel_visc, j, dim)
                dvx = uxi - uxw
                dvy = uyi - uyw
                dvz = uzi - uzw
            vx += cv * dvx
            vy += cv * dvy
            vz += cv * dvz
    return sx, sy, sz, vx, vy, vz, sdiv, sddt, vdt, dti


@numba.njit(cache=True)
def has_fluid_neighbour(nb_start, nb_index, kind, rows):
    """Mask over `rows`: does the neighbour list of the particle hold a fluid particle?"""
    out = np.zeros(rows.shape[0], dtype=np.bool_)
    for row in range(rows.shape[0]):
        b = rows[row]
        for k in range(nb_start[b], nb_start[b + 1]):
            if kind[nb_index[k]] == FLUID:
                out[row] = True
                break
    return out


@functools.cache
def build(dim):
    @numba.njit(parallel=True, cache=True)
    def dummy_wall_pressure(P, nb, kc, no_slip):
        """Pressure and density of every wall particle b, from its fluid neighbours f
        (Adami et al. 2012, docs/theory.md §9.1):

            p_b   = sum_f [p_f + rho_f (g - a_b).(r_b - r_f)] W_bf / sum_f W_bf   (0 if none)
            rho_b = rho0 (p_b/B + 1)^(1/gamma)

        a_b (P.wall_acc) is the wall's acceleration; zeros reproduce DualSPHysics+, which
        uses g alone. With `no_slip` also the wall's velocity in the laminar viscous term
        (Adami et al. 2012, eq. 22-23, docs/theory.md §9.5), the fluid's mirrored through
        the wall:

            wall_vel_visc_b = 2 u_b - sum_f u_f W_bf / sum_f W_bf     (u_b if no f)  [m/s]

        Writes P.press[b], P.rho[b] (and P.wall_vel_visc[b]) of the walls nb.wet_wall and
        nb.dry_wall only; a dry wall (no fluid in its list) has no fluid within 2h until
        the next sort, so p_b = 0 without a look at its neighbours.
        """
        pos = P.pos
        vel = P.vel
        rho = P.rho
        press = P.press
        kind = P.kind
        wall_acc = P.wall_acc
        wall_vel_visc = P.wall_vel_visc
        nb_start = nb.start
        nb_index = nb.index
        dry = nb.dry_wall
        for row in prange(dry.shape[0]):
            b = dry[row]
            press[b] = 0.0
            rho[b] = kc.rho0 * (0.0 / kc.B + 1.0) ** kc.inv_gamma
            if no_slip:
                ubx, uby, ubz = load(vel, b, dim)
                store(wall_vel_visc, b, ubx, uby, ubz, dim)
        walls = nb.wet_wall
        for row in prange(walls.shape[0]):
            b = walls[row]
            xb, yb, zb = load(pos, b, dim)
            ax, ay, az = load(wall_acc, b, dim)
            gbx = kc.gx - ax
            gby = kc.gy - ay
            gbz = kc.gz - az
            sw = 0.0
            sp = 0.0
            sux = 0.0
            suy = 0.0
            suz = 0.0
            for k in range(nb_start[b], nb_start[b + 1]):
                f = nb_index[k]
                if kind[f] != FLUID:
                    continue
                dx, dy, dz, r2 = separation(pos, xb, yb, zb, f, dim)
                if r2 > kc.support2:
                    continue
                w = wendland_w(math.sqrt(r2), kc.inv_h, kc.w_a)
                sp += (press[f] + rho[f] * dot(gbx, gby, gbz, dx, dy, dz, dim)) * w
                sw += w
                if no_slip:
                    ux, uy, uz = load(vel, f, dim)
                    sux += ux * w
                    suy += uy * w
                    suz += uz * w
            pb = sp / sw if sw > 0.0 else 0.0
            press[b] = pb
            rho[b] = kc.rho0 * (pb / kc.B + 1.0) ** kc.inv_gamma
            if no_slip:
                ubx, uby, ubz = load(vel, b, dim)
                if sw > 0.0:
                    store(wall_vel_visc, b, 2.0 * ubx - sux / sw, 2.0 * uby - suy / sw,
                          2.0 * ubz - suz / sw, dim)
                else:
                    store(wall_vel_visc, b, ubx, uby, ubz, dim)

    @numba.njit(parallel=True, cache=True)
    def wall_load(P, nb, kc, pivot, force, moment):
        """The load of the liquid on the walls, per fluid particle i: the reaction to the
        pressure (Riemann) part of i's momentum exchange with its wall neighbours b,
            F_i = sum_b 2 m_i V_b P*_ib / rho_i grad_i W_ib      [N (3-D), N/m (2-D)]
            M_i = sum_b (r_b - pivot) x (that pair's force)      [N m (3-D), N m/m (2-D)]
        (world frame; 2-D: moment[i, 0] is the component about y, (r x F)_y = dz Fx - dx Fz).
        Summed over the fluid it is the force and moment on the tank: in equilibrium the
        weight of the liquid. Viscous terms are left out. Zero for wall particles."""
        pos = P.pos
        vel = P.vel
        rho = P.rho
        press = P.press
        mass = P.mass
        kind = P.kind
        cat = P.cat
        normal = P.normal
        nb_start = nb.start
        nb_index = nb.index
        px, py, pz = load(pivot, 0, dim)
        for i in prange(pos.shape[0]):
            store(force, i, 0.0, 0.0, 0.0, dim)
            moment[i, 0] = 0.0
            if dim == 3:
                moment[i, 1] = 0.0
                moment[i, 2] = 0.0
            if kind[i] != FLUID:
                continue
            xi, yi, zi = load(pos, i, dim)
            uxi, uyi, uzi = load(vel, i, dim)
            rhoi = rho[i]
            pi_ = press[i]
            tic = pi_ <= 0.0 and cat[i] == INNER
            inv_pb = 1.0 / (pi_ + kc.B)
            fx = 0.0
            fy = 0.0
            fz = 0.0
            mx = 0.0
            my = 0.0
            mz = 0.0
            for k in range(nb_start[i], nb_start[i + 1]):
                ok, j, dx, dy, dz, r2 = pair(pos, kind, nb_index, k, xi, yi, zi, kc.support2,
                                             WALL_ONLY, dim)
                if not ok:
                    continue
                r = math.sqrt(r2)
                inv_r = 1.0 / r
                fr = wendland_f(r, kc.inv_h, kc.f_coef)
                uxj, uyj, uzj = load(vel, j, dim)
                nx, ny, nz = load(normal, j, dim)
                ul, ur, rhoj = wall_state(rhoi, inv_pb, uxi, uyi, uzi, uxj, uyj, uzj,
                                          nx, ny, nz, dx, dy, dz, kc, dim)
                pst = riemann_pressure(pi_, press[j], rhoi, rhoj, ul - ur, inv_r, tic, kc)
                c = 2.0 * mass[i] * mass[j] / rhoj * pst / rhoi * fr   # the wall's share
                gx = c * dx
                gy = c * dy
                gz = c * dz
                fx += gx
                fy += gy
                fz += gz
                wx, wy, wz = load(pos, j, dim)
                ax = wx - px
                ay = wy - py
                az = wz - pz
                mx += ay * gz - az * gy
                my += az * gx - ax * gz
                mz += ax * gy - ay * gx
            store(force, i, fx, fy, fz, dim)
            if dim == 3:
                moment[i, 0] = mx
                moment[i, 1] = my
                moment[i, 2] = mz
            else:
                moment[i, 0] = my

    return SimpleNamespace(dummy_wall_pressure=dummy_wall_pressure,
                           fluid_interaction=functools.partial(interaction, dim),
                           wall_load=wall_load)


@functools.cache
def interaction(dim, terms):
    """The fluid-interaction kernel of dimension `dim` with the optional terms `terms`
    (kernels.record.InteractionTerms) compiled in. A term that is off costs nothing, not
    even the registers its code would hold: one kernel per combination, compiled on first
    use and cached on disk like the others. Its pair loop lets the compiler contract
    a * b + c into one fused multiply-add (a rounding fewer per product-sum, fixed in the
    compiled code, so still the same on every rank and thread count)."""
    terms = tuple(bool(t) for t in terms)
    hpdc, want_ops_dt = terms[0], terms[1]

    @numba.njit(parallel=True, cache=True, fastmath={"contract"})
    def fluid_interaction(P, nb, kc, rates):
        """Rates of change of every fluid particle i over its fluid and wall neighbours j,
        into `rates` (kernels.record.Rates: acc, drho, dpsi, viscdt, ops_dt).

        Momentum, Riemann form with the dissipation limiter (Zhang, Hu & Adams 2017 as
        coded in DualSPHysics+, docs/theory.md §4):
            a_i = - sum_j 2 m_j P*_ij / (rho_i rho_j) grad_i W_ij
            P*_ij = (p_i + p_j)/2 + phi_ij rho_bar (u_L - u_R)/2,  rho_bar = (rho_i + rho_j)/2
            phi_ij = beta0 (h / r_ij) min(max(u_L - u_R, 0), c0)
          with the tensile-instability control P* = (p_j - p_i)/2 + ... when p_i <= 0 and i
          is an inner particle. Fluid j: u_L,R = u_i,j . e_ij, e_ij = (r_j - r_i)/r, so
          u_L - u_R = -u_ij.r_ij / r. Wall j (§4.3): u_L = -n_j.u_i, u_R = -u_L - 2 n_j.u_j
          (mirrored wall velocity), p_j the dummy pressure, rho_j -> rho^R =
          rho0 ((p_i + rho_i g.(r_j - r_i))/B + 1)^(1/gamma), evaluated as
          rho_i (1 + rho_i g.(r_j - r_i)/(p_i + B))^(1/gamma).
        Continuity with Fourtakas et al. (2019) density diffusion (§3):
            drho_i/dt = rho_i sum_j V_j u_ij.grad_i W_ij
                        - delta 2h c0 sum_{j fluid} [(rho_j - rho_i) - rho^H_ij]
                          (r_ij.grad_i W_ij)/(r_ij^2 + eta^2) V_j,
            rho^H_ij = rho0 [(1 + rho0 |g_z| (z_i - z_j)/B)^(1/gamma) - 1].
        HPDC (Fourtakas et al. 2023, §6), when compiled in:
            a_i += -sum_j (psi_j - psi_i) V_j grad W,
            dpsi_i/dt = c0^2 sum_j V_j u_ij.grad W - (pi c0/(2h)) psi_i, psi = 0 on walls.
        Artificial viscosity (Monaghan 1992) with coefficient alpha, laminar viscosity
        (Morris et al. 1997 form) with kinematic viscosity nu, when compiled in; with
        no_slip, a wall j enters the laminar term with P.wall_vel_visc in place of u_j.
        Also returns viscdt_i = max_j max(0, u_ij.r_ij/(r^2+eta^2)) for the time step and,
        when compiled in, the OPS time scale
        ops_dt_i = min(1, min_j 1/|u_ij.r_ij/(r^2+eta^2)|, h/|u_i|) (§4.4).
        Gravity is not included in acc.

        With grad_i W_ij = F(r) r_ij, every j-sum above is F V_j times a scalar of the pair:
        the loop forms V_j F once and sums sum_j V_j F u_ij.r_ij for both the continuity
        and HPDC's dpsi/dt; the per-particle factors (-2/rho_i, rho_i, c0^2, delta 2h c0)
        multiply the sums once. V_j = m_j / rho_j of the fluid is formed once per particle.
        """
        pos = P.pos
        vel = P.vel
        rho = P.rho
        press = P.press
        mass = P.mass
        psi = P.psi
        kind = P.kind
        cat = P.cat
        acc = rates.acc
        drho = rates.drho
        dpsi = rates.dpsi
        viscdt = rates.viscdt
        ops_dt = rates.ops_dt
        h = kc.h
        c0 = kc.c0
        B = kc.B
        volume = np.empty(pos.shape[0])
        for j in prange(pos.shape[0]):
            volume[j] = particle_volume(mass, rho, kind, j, False)
        fluid = nb.fluid
        for row in prange(fluid.shape[0]):
            i = fluid[row]
            xi, yi, zi = load(pos, i, dim)
            uxi, uyi, uzi = load(vel, i, dim)
            rhoi = rho[i]
            pi_ = press[i]
            psii = psi[i]
            tic = pi_ <= 0.0 and cat[i] == INNER
            inv_pb = 1.0 / (pi_ + B)
            dti = 1.0
            if want_ops_dt:
                speed = math.sqrt(dot(uxi, uyi, uzi, uxi, uyi, uzi, dim))
                lim = h / speed if speed > 0.0 else h / 1e-4
                if lim < dti:
                    dti = lim
            own = (xi, yi, zi, uxi, uyi, uzi, rhoi, pi_, psii, tic, inv_pb)
            sums = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, dti)
            # fluid neighbours, then wall neighbours: two loops of one kind each, which
            # the compiler keeps in registers far better than one loop of both kinds
            sums = neighbour_sums(P, volume, nb, kc, i, own, sums, FLUID_ONLY, terms, dim)
            sums = neighbour_sums(P, volume, nb, kc, i, own, sums, WALL_ONLY, terms, dim)
            sx, sy, sz, vx, vy, vz, sdiv, sddt, vdt, dti = sums
            m = -2.0 / rhoi
            store(acc, i, m * sx + vx, m * sy + vy, m * sz + vz, dim)
            drho[i] = rhoi * sdiv - kc.ddt_coef * sddt
            dpsi[i] = c0 * c0 * sdiv - kc.hpdc_rate * psii if hpdc else 0.0
            viscdt[i] = vdt
            ops_dt[i] = dti

    return fluid_interaction
