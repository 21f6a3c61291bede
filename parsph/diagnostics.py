"""Diagnostics of the current state: the rows of OUT/timeseries.h5 and the particle fields.

Sums over particles are exact sums (`domain.exact_sums`, parsph.exactsum) and kernel sums at
probe points are taken by the rank that owns the point's cell column, so every row is the
same to the last bit on any rank count.
"""
from __future__ import annotations

import numpy as np

from .schema import case_dim, tank_bottom
from .codes import FLUID, FREE_SURFACE, INNER, SURFACE_VICINITY, WALL_VICINITY
from .sensors import MovingWindows, face_value, probe_faces

SHEPARD_MIN = 0.5   # probes/gauges are valid where sum_j V_j W >= 0.5 (docs/theory.md §11)

BASE_VARIABLES = ["step", "dt", "n_fluid", "n_lost", "n_dt_min", "mass", "volume",
                  "kernel_density_mean", "potential_energy", "kinetic_energy", "divu_rms",
                  "divu_rms_inner", "divu_rms_surface", "cog_x", "cog_z"]
VARIABLES_3D = ["cog_y"]
# the load of the liquid on the tank walls (world frame; moments about the pivot, which
# moves with the tank's translation): kernels.fluid.wall_load
LOAD_VARIABLES = {2: ["force_x", "force_z", "moment_y"],
                  3: ["force_x", "force_y", "force_z", "moment_x", "moment_y", "moment_z"]}


# the converged VEM+ solve (scheme.vem_plus_solver = "cg"): iterations of the last step,
# iterations since t = 0 (their difference between rows over the steps gives the mean), and
# the relative residual reached
SOLVER_VARIABLES = ["vem_plus_iterations", "vem_plus_iterations_total", "vem_plus_residual"]


def converged_vem_plus(case):
    return case.scheme.divergence == "vem+" and case.scheme.vem_plus_solver == "cg"


def timeseries_variables(case):
    dim = case_dim(case)
    return (BASE_VARIABLES + (VARIABLES_3D if dim == 3 else []) + LOAD_VARIABLES[dim]
            + (SOLVER_VARIABLES if converged_vem_plus(case) else [])
            + [f"pressure_{p.name}" for p in case.probes]
            + [f"elevation_{g.name}" for g in case.gauges])


class Diagnostics:
    def __init__(self, solver, stored_windows=None):
        """`stored_windows`: the windowed probes' state from a checkpoint (its attribute
        probe_windows), to continue their means."""
        self.s = solver
        case = solver.case
        self.dim = solver.dim
        self.faces = probe_faces(case, solver.d.h)
        windowed = [i for i, p in enumerate(case.probes) if p.window > 0.0]
        self.windowed = windowed
        self.windows = (MovingWindows([case.probes[i].name for i in windowed],
                                      [case.probes[i].window for i in windowed], solver.time)
                        if windowed else None)
        if self.windows and stored_windows:
            self.windows.restore(stored_windows)
        tk = case.tank
        z_lo = tank_bottom(case)
        z_hi = z_lo + (solver.d.tank_extent[-1] if tk.shape in ("rectangular", "box")
                       else 2 * tk.radius)
        dz = 0.25 * case.particles.dp
        self.gauge_z = np.arange(z_lo, z_hi + 0.5 * dz, dz)
        self.press = None

    def current_pressure(self):
        """Pressure of the current state: Tait for the fluid, the dummy-wall BC for walls
        (computed into scratch arrays; the particle state is left untouched)."""
        s = self.s
        press = np.empty(s.p.n)
        rho = s.p.rho.copy()
        s.wall_pressure(rho, press)
        s.domain.refresh_arrays(press, rho)   # halo walls lack neighbours beyond the halo
        return press, rho

    def local_shepard(self, points_tank, values, rho, include_walls, t):
        """(mine, S, sum f V W) at tank-frame points at time t: the kernel sums of the
        points this rank owns (`mine`; the rank that owns a point's cell column sums it,
        over owned and halo particles in (cell, gid) order, so its sums are the one-rank
        sums bit for bit; zeros elsewhere). `values` and `rho` need their halo rows up
        to date."""
        s = self.s
        g = s.grid
        table = s.domain.cell_table
        pts = s.motion.place(points_tank, t)[0] if s.motion.is_moving else points_tank
        pts = np.ascontiguousarray(pts)
        k = len(pts)
        sums = np.zeros(k)
        vals = np.zeros(k)
        mine = s.domain.points_owned(pts) if k else np.zeros(0, dtype=bool)
        pick = np.flatnonzero(mine)
        if len(pick):
            part_sums = np.zeros(len(pick))
            part_vals = np.zeros(len(pick))
            s.k.shepard_at_points(np.ascontiguousarray(pts[pick]), s.p.view(rho=rho), values,
                                  include_walls, g.origin3, 1.0 / g.cell, g.shape3,
                                  table.lo, table.shape, table.start, s.kc, part_vals,
                                  part_sums)
            sums[pick] = part_sums
            vals[pick] = part_vals
        return mine, sums, vals

    def shepard(self, points_tank, values, rho, include_walls):
        """Kernel sums S and sum f V W at tank-frame points at the current time, the
        owner's sums on every rank (local_shepard)."""
        if len(points_tank) == 0:
            return np.zeros(0), np.zeros(0)
        mine, sums, vals = self.local_shepard(points_tank, values, rho, include_walls,
                                              self.s.time)
        return self.s.domain.from_owners(sums, mine), self.s.domain.from_owners(vals, mine)

    def probe_values(self, sums, vals, which):
        """The readings of probes `which` from the kernel sums at their face points (in
        the order of `which`, concatenated): a point is dry below SHEPARD_MIN."""
        out = []
        k = 0
        for i in which:
            face = self.faces[i]
            n = len(face.weights)
            sm, v = sums[k:k + n], vals[k:k + n]
            with np.errstate(invalid="ignore", divide="ignore"):
                point = np.where(sm >= SHEPARD_MIN, v / sm, np.nan)
            out.append(face_value(point, face.weights))
            k += n
        return out

    def probe_sums(self, press, rho, which, t, local):
        """(S, sum p V W) at the face points of probes `which`, concatenated: the owner's
        sums on every rank, or (local) this rank's, with -inf at points it does not own,
        for the caller to fold into a maximum over the ranks."""
        n = sum(len(self.faces[i].weights) for i in which)
        sums, vals = np.zeros(n), np.zeros(n)
        for include_walls in (True, False):
            group = [i for i in which if self.faces[i].include_walls == include_walls]
            if not group:
                continue
            at = np.concatenate([np.full(len(self.faces[i].weights), i in group)
                                 for i in which])
            pts = np.concatenate([self.faces[i].points for i in group])
            mine, sm, v = self.local_shepard(pts, press, rho, include_walls, t)
            if local:
                sm, v = np.where(mine, sm, -np.inf), np.where(mine, v, -np.inf)
            else:
                sm, v = self.s.domain.from_owners(sm, mine), self.s.domain.from_owners(v, mine)
            sums[at], vals[at] = sm, v
        return sums, vals

    def step_sample_local(self, t_mid):
        """This rank's share of the windowed probes' sums at the corrector stage of a step
        (the stage's pressures are in the particle arrays, halos included): one array that
        the step folds into its reduction over the ranks (a maximum)."""
        p = self.s.p
        sums, vals = self.probe_sums(p.press, p.rho, self.windowed, t_mid, local=True)
        return np.concatenate([sums, vals])

    def step_sample_add(self, t0, dt, reduced):
        """The reduced step_sample_local of a step [t0, t0 + dt] into the moving windows."""
        n = len(reduced) // 2
        self.windows.add(t0, dt, self.probe_values(reduced[:n], reduced[n:], self.windowed))

    def row(self):
        """One row of the time series. Sums over particles are exact sums (the same bits on
        any rank count); each is a sum of per-particle terms computed element-wise."""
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
        inner = cat == INNER
        surf = (cat == FREE_SURFACE) | (cat == SURFACE_VICINITY) | (cat == WALL_VICINITY)
        z_ref = tank_bottom(case)
        n_fluid, n_inner, n_surf = (int(c) for c in dom.allsum(np.array(
            [f.sum(), inner.sum(), surf.sum()], dtype=np.int64)))
        div2 = divu * divu
        (mass, volume, ks_sum, e_pot, e_kin, div2_all, div2_inner, div2_surf, mx,
         mz, *my) = dom.exact_sums([
             m, m / rho, p.kernel_sum[own][f][inner] / s.rhoref,
             m * s.d.g_abs * (X[:, -1] - z_ref), 0.5 * (m * (vel * vel).sum(axis=1)),
             div2, div2[inner], div2[surf], m * X[:, 0], m * X[:, -1]]
            + ([m * X[:, 1]] if self.dim == 3 else []))

        def rms(total, count):
            return float(np.sqrt(total / count)) if count else np.nan

        out = {
            "step": s.step_count, "dt": s.dt, "n_fluid": n_fluid, "n_lost": s.n_lost,
            "n_dt_min": s.n_dt_min, "mass": mass, "volume": volume,
            "kernel_density_mean": ks_sum / n_inner if n_inner else np.nan,
            "potential_energy": e_pot, "kinetic_energy": e_kin,
            "divu_rms": rms(div2_all, n_fluid),
            "divu_rms_inner": rms(div2_inner, n_inner),
            "divu_rms_surface": rms(div2_surf, n_surf),
            "cog_x": mx / mass if mass else np.nan,
            "cog_z": mz / mass if mass else np.nan,
        }
        if self.dim == 3:
            out["cog_y"] = my[0] / mass if mass else np.nan
        if converged_vem_plus(case):
            out.update(vem_plus_iterations=s.ppe_iterations,
                       vem_plus_iterations_total=s.ppe_iterations_total,
                       vem_plus_residual=s.ppe_residual)
        press, rho_all = self.current_pressure()
        self.press = press
        out.update(self.wall_loads(press, rho_all))
        instant = [i for i in range(len(case.probes)) if i not in self.windowed]
        if instant:
            sums, vals = self.probe_sums(press, rho_all, instant, s.time, local=False)
            for i, v in zip(instant, self.probe_values(sums, vals, instant)):
                out[f"pressure_{case.probes[i].name}"] = v
        if self.windowed:
            for i, v in zip(self.windowed, self.windows.means()):
                out[f"pressure_{case.probes[i].name}"] = v
        for gauge in case.gauges:
            line = [np.full(len(self.gauge_z), gauge.x), self.gauge_z]
            if self.dim == 3:
                line.insert(1, np.full(len(self.gauge_z), gauge.y))
            pts = np.column_stack(line)
            sums, _ = self.shepard(pts, np.zeros(p.n), rho_all, False)
            out[f"elevation_{gauge.name}"] = surface_elevation(self.gauge_z, sums)
        return out

    def wall_loads(self, press, rho):
        """Force and moment of the liquid on the tank walls (exact sums over the owned
        fluid particles of kernels.fluid.wall_load)."""
        s = self.s
        p, dom = s.p, s.domain
        pivot = np.asarray(s.case.motion.pivot, dtype=np.float64).reshape(1, -1)
        if s.motion.is_moving:
            pivot = s.motion.place(pivot, s.time)[0]
        force = np.zeros((p.n, self.dim))
        moment = np.zeros((p.n, 1 if self.dim == 2 else 3))
        s.k.wall_load(p.view(rho=rho, press=press), s.cells(), s.kc,
                      np.ascontiguousarray(pivot), force, moment)
        own = dom.owned(p)
        f = p.kind[own] == FLUID
        totals = dom.exact_sums([force[own][f][:, c] for c in range(self.dim)]
                                + [moment[own][f][:, c] for c in range(moment.shape[1])])
        return dict(zip(LOAD_VARIABLES[self.dim], (float(v) for v in totals)))

    def fields(self):
        """Particle fields of the current state for OUT/fields/, laid out like the
        particles (owned and halo rows: the snapshot writer picks the owned ones as the
        ranks write it together, each its share)."""
        s = self.s
        p = s.p
        if self.press is None:
            self.press = self.current_pressure()[0]
        s.preinteraction(include_walls=True)   # same state: fluid values are unchanged
        return {"pos": p.pos, "vel": p.vel, "pressure": self.press, "rho": p.rho,
                "category": p.cat, "divu": p.divu, "kernel_density": p.kernel_sum / s.rhoref,
                "gid": p.gid, "kind": p.kind}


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
