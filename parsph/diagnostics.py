"""Diagnostics of the current state: the rows of OUT/timeseries.h5 and the particle fields.

Sums over particles go through `domain.allsum` (float sums across ranks: diagnostics only,
never fed back into the dynamics).
"""
from __future__ import annotations

import numpy as np

from .case_setup import tank_bottom
from .kernels import FLUID, LOST
from .kernels.eos import tait_pressure
from .kernels.fluid import dummy_wall_pressure
from .kernels.probes import shepard_at_points

SHEPARD_MIN = 0.5   # probes/gauges are valid where sum_j V_j W >= 0.5 (schemes.md §11)

BASE_VARIABLES = ["step", "dt", "n_fluid", "n_lost", "n_dt_min", "mass", "volume",
                  "kernel_density_mean", "potential_energy", "kinetic_energy", "divu_rms",
                  "divu_rms_inner", "divu_rms_surface", "cog_x", "cog_z"]


def timeseries_variables(case):
    return (BASE_VARIABLES + [f"pressure_{p.name}" for p in case.probes]
            + [f"elevation_{g.name}" for g in case.gauges])


class Diagnostics:
    def __init__(self, solver):
        self.s = solver
        case = solver.case
        self.probe_points = np.array([[p.x, p.z] for p in case.probes]).reshape(-1, 2)
        tk = case.tank
        z_lo = tank_bottom(case)
        z_hi = z_lo + (tk.height if tk.shape == "rectangular" else 2 * tk.radius)
        dz = 0.25 * case.particles.dp
        self.gauge_z = np.arange(z_lo, z_hi + 0.5 * dz, dz)
        self.press = None

    def current_pressure(self):
        """Pressure of the current state: Tait for the fluid, the dummy-wall BC for walls
        (computed into scratch arrays; the particle state is left untouched)."""
        s = self.s
        p, ph, d = s.p, s.case.physics, s.d
        press = np.empty(p.n)
        rho = p.rho.copy()
        tait_pressure(rho, ph.rho0, d.B, ph.gamma, press)
        dummy_wall_pressure(p.pos, rho, press, p.kind, p.wall_acc, *s.cells(), s.inv_h,
                            s.w_a, s.support2, s.gx, s.gz, ph.rho0, d.B, 1.0 / ph.gamma)
        return press, rho

    def shepard(self, points_tank, values, rho, include_walls):
        s = self.s
        g = s.grid
        pts = s.motion.place(points_tank, s.time)[0] if s.motion.is_moving else points_tank
        pts = np.ascontiguousarray(pts)
        k = len(pts)
        sums = np.zeros(k)
        vals = np.zeros(k)
        kind = s.p.kind
        if s.domain.size > 1:   # halo copies are summed by their owners
            kind = np.where(s.domain.owned(s.p), kind, LOST).astype(kind.dtype)
        if k:
            shepard_at_points(pts, s.p.pos, rho, s.p.mass, kind, values, include_walls,
                              g.x0, g.z0, 1.0 / g.cell, s.domain.cell_start, g.ncx, g.ncz,
                              s.inv_h, s.w_a, s.support2, vals, sums)
        sums = s.domain.allsum(sums)
        vals = s.domain.allsum(vals)
        return sums, vals

    def row(self):
        s = self.s
        p, case, dom = s.p, s.case, s.domain
        own = dom.owned(p)
        kind = p.kind[own]
        f = kind == FLUID
        m = p.mass[own][f]
        rho = p.rho[own][f]
        vel = p.vel[own][f]
        X = p.pos[own][f]
        if s.motion.is_moving:
            X = s.motion.to_tank_frame(X, s.time)
        cat = p.cat[own][f]
        divu = p.divu[own][f]
        inner = cat == 3
        surf = (cat == 1) | (cat == 2) | (cat == 4)
        ks = p.kernel_sum[own][f][inner] / s.rhoref
        z_ref = tank_bottom(case)
        n_fluid = dom.allsum(int(f.sum()))
        mass = dom.allsum(float(m.sum()))

        def rms(x, count):
            n = dom.allsum(int(count))
            return float(np.sqrt(dom.allsum(float((x * x).sum())) / n)) if n else np.nan

        n_inner = dom.allsum(int(inner.sum()))
        out = {
            "step": s.step_count, "dt": s.dt, "n_fluid": n_fluid, "n_lost": s.n_lost,
            "n_dt_min": s.n_dt_min, "mass": mass,
            "volume": dom.allsum(float((m / rho).sum())),
            "kernel_density_mean": dom.allsum(float(ks.sum())) / n_inner if n_inner else np.nan,
            "potential_energy": dom.allsum(float((m * s.d.g_abs * (X[:, 1] - z_ref)).sum())),
            "kinetic_energy": dom.allsum(float(0.5 * (m * (vel * vel).sum(axis=1)).sum())),
            "divu_rms": rms(divu, divu.size),
            "divu_rms_inner": rms(divu[inner], inner.sum()),
            "divu_rms_surface": rms(divu[surf], surf.sum()),
            "cog_x": dom.allsum(float((m * X[:, 0]).sum())) / mass if mass else np.nan,
            "cog_z": dom.allsum(float((m * X[:, 1]).sum())) / mass if mass else np.nan,
        }
        press, rho_all = self.current_pressure()
        self.press = press
        if len(self.probe_points):
            sums, vals = self.shepard(self.probe_points, press, rho_all, True)
            for probe, sm, v in zip(case.probes, sums, vals):
                out[f"pressure_{probe.name}"] = v / sm if sm >= SHEPARD_MIN else np.nan
        for gauge in case.gauges:
            pts = np.column_stack([np.full(len(self.gauge_z), gauge.x), self.gauge_z])
            sums, _ = self.shepard(pts, np.zeros(p.n), rho_all, False)
            out[f"elevation_{gauge.name}"] = surface_elevation(self.gauge_z, sums)
        return out

    def fields(self):
        """Particle fields of the current state for OUT/fields/: every rank's owned
        particles on rank 0 (None on the other ranks)."""
        s = self.s
        p = s.p
        if self.press is None:
            self.press = self.current_pressure()[0]
        s.preinteraction(include_walls=True)   # same state: fluid values are unchanged
        return s.domain.gather({
            "pos": p.pos, "vel": p.vel, "pressure": self.press, "rho": p.rho,
            "category": p.cat, "divu": p.divu, "kernel_density": p.kernel_sum / s.rhoref,
            "gid": p.gid, "kind": p.kind})


def surface_elevation(z, shepard_sum, level=SHEPARD_MIN):
    """Highest z where the fluid's kernel sum crosses `level` downwards (linear
    interpolation between samples); NaN if the line holds no fluid."""
    wet = np.flatnonzero(shepard_sum >= level)
    if wet.size == 0:
        return np.nan
    k = wet[-1]
    if k + 1 >= len(z):
        return float(z[k])
    s0, s1 = shepard_sum[k], shepard_sum[k + 1]
    return float(z[k] + (z[k + 1] - z[k]) * (s0 - level) / (s0 - s1))
