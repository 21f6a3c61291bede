"""One symplectic time step (docs/theory.md §10.2) over the Domain interface.

    state at t^n, sorted, with its preinteraction (L, normals, categories, diagnostics)
    predictor:  walls at t^n       -> dummy-wall BC -> fluid interaction -> half-step update
                walls at t^n+dt/2  -> (re-sort only if a particle moved past the skin)
    corrector:  dummy-wall BC -> fluid interaction -> full-step update
    walls at t^{n+1} -> sort (only when a particle moved past half the skin since the
                last sort, or was lost; else refresh the halo) -> preinteraction -> dt^{n+1}

Unlike DualSPHysics+ the first step already uses the CFL dt (an interaction at t = 0
gives it), and the walls sit at x_w(t) = T(t) x_w(0) with their exact velocity and
acceleration at each stage time instead of a lagged chord velocity.
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from .derivation import Derived
from .schema import Case
from .codes import (FLUID, FREE_SURFACE, LOST_REASONS, SPLASH, WALL, WALL_VICINITY)
from .kernels.catalogue import kernel_set
from .kernels.eos import root_series, tait_pressure
from .kernels.fluid import has_fluid_neighbour
from .kernels.maxima import largest, largest_distance, largest_norm
from .kernels.record import InteractionTerms, KernelConstants, Neighbours, SweepSwitches
from .kernels.rigid import copy_rows, place_rows, rotate_rows
from .kernels.wendland import kernel_constants, wendland_w
from .particles import BETWEEN_STEPS
from .schemes import active_schemes
from .ppe_solve import (conjugate_gradients, inverse_diagonal, laplacian_product,
                        nested_operator)


def kernel_record(case: Case, d: Derived) -> KernelConstants:
    """The constants the kernels read, from the case and its derived constants."""
    h = d.h
    w_a, f_coef, _ = kernel_constants(h, d.dim)
    g = case.physics.gravity
    gx, gy, gz = (g[0], 0.0, g[1]) if d.dim == 2 else g
    return KernelConstants(
        h=h, inv_h=1.0 / h, w_a=w_a, f_coef=f_coef, support=d.support,
        support2=d.support ** 2, eta2=d.eta2, dp=case.particles.dp, mass_fluid=d.mass,
        w_dp=wendland_w(case.particles.dp, 1.0 / h, w_a), c0=d.c0, rho0=case.physics.rho0,
        B=d.B, inv_gamma=1.0 / case.physics.gamma, series=root_series(case.physics.gamma),
        gx=gx, gy=gy, gz=gz, beta0=case.scheme.beta0, ddt_coef=d.ddt_coef, ddt_gz=d.ddt_gz,
        alpha=case.physics.alpha, nu=case.physics.nu, hpdc_rate=d.hpdc_rate,
        shift_cap=d.shift_cap, posdiv_splash=d.posdiv_splash,
        posdiv_candidate_low=d.posdiv_candidate_low,
        posdiv_candidate_high=d.posdiv_candidate_high, rho_min=d.rho_min, rho_max=d.rho_max,
        move_limit=d.move_limit)


def agreed_maxima(domain, **values):
    """The maximum over the ranks of each named value (a number or a sequence of numbers,
    element by element), by one reduction: a namespace of the same names, numbers as
    floats and sequences as float arrays."""
    parts = {name: np.asarray(v, dtype=np.float64) for name, v in values.items()}
    flat = domain.allmax_each(np.concatenate([np.atleast_1d(v) for v in parts.values()]))
    agreed, at = {}, 0
    for name, v in parts.items():
        agreed[name] = float(flat[at]) if v.ndim == 0 else flat[at:at + v.size]
        at += v.size
    return SimpleNamespace(**agreed)


class RunStopped(RuntimeError):
    """The run cannot go on (too many lost particles, NaN everywhere): message for the user."""


class Solver:
    def __init__(self, case: Case, derived: Derived, particles, motion, domain,
                 time=0.0, step=0, dt=None, rhoref=None, n_lost=0, resumed=False):
        self.case, self.d, self.p, self.motion, self.domain = case, derived, particles, motion, domain
        self.grid = domain.grid
        self.time = float(time)
        self.step_count = int(step)
        self.n_lost = int(n_lost)
        self.n_dt_min = 0
        self.lost_log = []
        self.dim = derived.dim
        self.k = kernel_set(self.dim)
        self.kc = kernel_record(case, derived)
        sch = case.scheme
        on = {scheme.label for scheme in active_schemes(case)}
        self.hpdc = "HPDC" in on
        self.divergence = sch.divergence
        self.vcs = "VCS" in on
        self.ops = "OPS" in on
        self.no_slip = case.physics.no_slip
        self.interaction = self.k.fluid_interaction(InteractionTerms(
            hpdc=self.hpdc, ops_dt=self.ops, artificial_viscosity=case.physics.alpha > 0.0,
            laminar_viscosity=case.physics.nu > 0.0, no_slip=self.no_slip))
        diagonal = sch.vem_plus_diagonal
        if diagonal == "auto":
            diagonal = "none" if sch.vem_plus_solver == "cg" else "wc"
        self.vem2_diagonal = 1.0 if diagonal == "wc" else 0.0
        self.nested = sch.divergence == "vem+" and sch.vem_plus_laplacian == "nested"
        self.vem2_source_all = sch.vem_plus_source == "all" or (
            sch.vem_plus_source == "auto" and self.nested)
        self.ppe_iterations = 0          # of the last converged VEM+ solve
        self.ppe_iterations_total = 0    # since t = 0 (checkpointed)
        self.ppe_residual = 0.0
        # probes averaged over a time window, sampled at every step's corrector stage
        # (diagnostics.Diagnostics; set by the run when a probe has one)
        self.step_probes = None
        self.n0 = 0
        self.box = (np.array(self.grid.origin), np.array(self.grid.upper))
        self.n_sorts = 0
        self.wall_rows = np.flatnonzero(particles.kind == WALL)   # placed before the sort
        self.place_walls(self.time)
        # the first sort moves only what is set yet (the state, the placed walls): on
        # several ranks it migrates nearly every particle, and the work fields, all zero,
        # would triple what travels; zero again what the move left undefined
        self.sort(between_steps=True, from_sorted_positions=resumed)   # (a restart:
        for name in set(self.p.arrays) - BETWEEN_STEPS:                # the last sort's)
            self.p.arrays[name].fill(0)
        self.preinteraction()
        self.rhoref = float(rhoref) if rhoref is not None else self.initial_rhoref()
        own = domain.owned(self.p)    # halo copies are counted by their owners
        self.n_fluid_initial = int(domain.allsum(int((self.p.kind[own] == FLUID).sum()))) \
            + self.n_lost
        self.dt = float(dt) if dt is not None else self.stage_interaction()

    # ---- pieces of the step ----------------------------------------------------------

    def cells(self):
        """The neighbour list (kernels.record.Neighbours) every pass of the step iterates:
        the owned particles' lists and rows. Halo copies have empty lists and are not
        computed: their owners' values overwrite them at the next refresh."""
        return Neighbours(self.domain.nb_start, self.domain.nb_index, self.owned_fluid,
                          self.owned_wall, self.wet_wall, self.dry_wall)

    def place_walls(self, t):
        p = self.p
        walls = self.wall_rows
        if self.motion.is_moving:
            frame = self.motion.frame(t)
            place_rows(walls, p.pos_ref, frame, self.d.wall_acceleration, p.pos, p.vel,
                       p.wall_acc)
            rotate_rows(walls, p.normal_ref, frame.R, p.normal)
        else:
            copy_rows(walls, p.pos_ref, p.pos)
            copy_rows(walls, p.normal_ref, p.normal)

    def sort(self, between_steps=False, from_sorted_positions=False):
        self.n_sorts += 1
        self.domain.sort(self.p, BETWEEN_STEPS if between_steps else None,
                         from_sorted_positions)
        self.index_rows()

    def index_rows(self):
        """The rows the kernels and reductions work on until the next sort (kinds change
        only where a particle is lost, and a sort follows): every wall, owned or halo copy
        (each rank places the walls it holds), and the owned rows of each kind."""
        self.wall_rows = np.flatnonzero(self.p.kind == WALL)
        self.owned_all = self.owned_rows()
        self.owned_fluid = self.owned_rows(FLUID)
        self.owned_wall = self.owned_rows(WALL)
        wet = has_fluid_neighbour(self.domain.nb_start, self.domain.nb_index, self.p.kind,
                                  self.owned_wall)
        self.wet_wall = self.owned_wall[wet]
        self.dry_wall = self.owned_wall[~wet]

    def owned_rows(self, kind=None):
        """Indices of the particles this rank owns (of one kind, if given)."""
        p = self.p
        mask = np.zeros(p.n, dtype=bool)
        mask[self.domain.owned(p)] = True
        if kind is not None:
            mask &= p.kind == kind
        return np.flatnonzero(mask)

    def local_move(self):
        """The largest distance an owned particle has moved since the last sort [m] (halo
        positions may be stale until refreshed; their owners count them)."""
        p = self.p
        return largest_distance(self.owned_all, p.pos, p.pos_sorted)

    def past_skin(self, move):
        """Has a particle moved more than half the skin since the last sort? `move` is the
        largest local_move over the ranks (a global decision, so every rank count sorts at
        the same steps). Until then the neighbour list of the last sort holds every pair
        closer than 2h."""
        return move > 0.5 * (self.d.cell_size - self.d.support)

    def preinteraction(self, include_walls=False):
        """L matrix, normals, categories and the start-of-step diagnostics (§8, §11);
        with include_walls also the kernel sum and divergence of the wall particles."""
        p, k = self.p, self.k
        P, S, nb = p.view(), p.surface_fields(), self.cells()
        k.surface_pass_a(P, nb, self.kc, include_walls, S)
        self.domain.refresh(p, "conc")
        fluid = self.owned_fluid
        local_n0 = int(p.n_fluid_nb[fluid].max()) if len(fluid) else 0
        self.n0 = self.domain.allmax(local_n0)
        k.surface_pass_b(P, S, float(self.n0), nb, self.kc)
        self.domain.refresh(p, "cat", "normal")
        k.surface_pass_c(P, p.wall_dist, nb, self.kc, p.cat_tmp)
        p.cat[:] = p.cat_tmp
        self.domain.refresh(p, "cat")

    def scheme_preinteraction(self, dt):
        """VEM / VEM+ pressures and acceleration, VCS pressure and shift, from the state at
        t^n with the dt of the step being taken (docs/theory.md §10.2 P1)."""
        if self.divergence == "none" and not self.vcs:
            return
        p, sc = self.p, self.case.scheme
        nb = self.cells()
        vem2 = self.divergence == "vem+"
        converged = vem2 and sc.vem_plus_solver == "cg"
        warm_start = p.p_vem2.copy() if converged else None
        switch = SweepSwitches(self.vcs, vem2 and not converged, self.vem2_source_all,
                               sc.vem_plus_wall_vicinity == "solve", self.vem2_diagonal)
        P, X = p.view(), p.scheme_pressures()
        self.k.pressure_sweep(P, nb, self.kc, dt, self.rhoref, p.surface_fields(), switch, X)
        self.domain.refresh(p, "ppe_new", "ppe_new2")
        self.k.ppe_vicinity(P, nb, self.kc, X)
        if converged:
            p.p_vem2[:] = warm_start
            self.solve_vem_plus(dt)
        secondary_only = vem2 and self.case.scheme.vem_plus_pressure == "secondary"
        if self.nested:     # p_VEM-II accelerates through its own gradient (acc_vem2)
            p.p_corr[:] = 0.0 if secondary_only else p.p_vem
        elif secondary_only:
            p.p_corr[:] = p.p_vem2
        elif vem2:
            np.add(p.p_vem, p.p_vem2, out=p.p_corr)
        else:
            p.p_corr[:] = p.p_vem
        self.domain.refresh(p, "p_corr", "p_vcs", "p_vem2")
        self.corrective_terms(self.divergence != "none", p.p_corr,
                              vem2 and sc.vem_plus_gradient == "corrected", self.vcs, dt)
        if self.nested:
            p.acc_vem += p.acc_vem2

    def corrective_terms(self, with_vem, p_corr, corrected_gradient, with_vcs, dt):
        """acc_vem of the corrective pressure p_corr and the VCS shift of p_vcs
        (kernels.vcs), into p.acc_vem and p.shift."""
        p = self.p
        self.k.corrective_terms(p.view(), self.cells(), self.kc, with_vem, p_corr,
                                corrected_gradient, with_vcs, p.p_vcs, dt, p.acc_vem, p.shift)

    def solve_vem_plus(self, dt):
        """p_VEM-II from the paper's eq. 4 solved to vem_plus_tol by conjugate gradients
        (kernels.ppe, ppe_solve), warm-started from the previous step's p_VEM-II: with the
        Morris/Cummins Laplacian and the Dirichlet set of the one-sweep solver, or with the
        nested operator -D(G p / rho) and the fluid-and-wall divergence, whose acceleration
        -G p / rho it leaves in p.acc_vem2."""
        p, d, sc = self.p, self.d, self.case.scheme
        nb = self.cells()
        coef = np.empty(len(nb.index))
        diag = np.empty(p.n)
        self.k.ppe_coefficients(p.view(), nb, self.kc, coef, diag)
        dirichlet = (p.cat == SPLASH) | (p.cat == FREE_SURFACE)
        if sc.vem_plus_wall_vicinity == "dirichlet":
            dirichlet |= p.cat == WALL_VICINITY
        unknown = (p.kind == FLUID) & ~dirichlet
        d_extra = self.vem2_diagonal / (self.case.physics.rho0 * d.c0 * d.c0 * dt * dt)
        if self.nested:
            volume = p.mass / p.rho
            product, gradient = nested_operator(self.domain, p, nb, self.k, self.kc, unknown,
                                                d_extra)
            b = np.where(unknown, -volume * p.divu / dt, 0.0)
            preconditioner = inverse_diagonal(volume * (diag + d_extra), unknown)
        else:
            source = p.divu if self.vem2_source_all else p.divu_fluid
            b = np.where(unknown, -source / dt, 0.0)
            product = laplacian_product(self.domain, nb, coef, diag, d_extra, unknown)
            preconditioner = inverse_diagonal(diag + d_extra, unknown)
        report = conjugate_gradients(self.domain, self.domain.owned(p), product,
                                     preconditioner, unknown, b, p.p_vem2, sc.vem_plus_tol,
                                     sc.vem_plus_max_iter)
        if self.nested:
            gradient(p.p_vem2, p.acc_vem2)
            np.negative(p.acc_vem2, out=p.acc_vem2)
        self.ppe_iterations = report.iterations
        self.ppe_iterations_total += report.iterations
        self.ppe_residual = report.residual

    def initial_rhoref(self):
        """rhoref = max over fluid of the kernel-sum density at t = 0 (§2.3)."""
        p = self.p
        own = self.domain.owned(p)
        fluid = p.kind[own] == FLUID
        return float(self.domain.allmax(float(p.kernel_sum[own][fluid].max(initial=-np.inf))))

    def stage_forces(self):
        """Pressures, dummy-wall BC and the fluid interaction at the current stage (the
        rates of change of the owned particles)."""
        p = self.p
        self.wall_pressure(p.rho, p.press)
        if self.no_slip:
            self.domain.refresh(p, "press", "rho", "wall_vel_visc")
        else:
            self.domain.refresh(p, "press", "rho")
        self.interaction(p.view(), self.cells(), self.kc, p.rates())

    def stage_interaction(self):
        """stage_forces, and the CFL time step of §10.1 for this stage."""
        self.stage_forces()
        return self.cfl_dt()

    def wall_pressure(self, rho, press):
        """Tait pressure of the fluid and the dummy-wall pressure and density of the walls
        (kernels.fluid), written into rho and press (arrays laid out like the particles);
        with no-slip walls also their velocity in the viscous term, p.wall_vel_visc."""
        p, ph = self.p, self.case.physics
        tait_pressure(rho, ph.rho0, self.d.B, ph.gamma, press)
        self.k.dummy_wall_pressure(p.view(rho=rho, press=press), self.cells(), self.kc,
                                   self.no_slip)

    def local_dt_maxima(self):
        """[max |a|, max |u|, max viscdt] over the owned fluid, the inputs of the CFL time
        step (§10.1), before their reduction over the ranks."""
        p, fluid = self.p, self.owned_fluid
        return [largest_norm(fluid, p.acc), largest_norm(fluid, p.vel),
                largest(fluid, p.viscdt)]

    def cfl_dt(self):
        return self.dt_from_maxima(self.domain.allmax_each(np.array(self.local_dt_maxima())))

    def dt_from_maxima(self, maxima):
        """The CFL time step of §10.1 from the maxima of local_dt_maxima over all ranks,
        raised to dt_min if smaller (or NaN); the step counts it (count_dt_min)."""
        d = self.d
        ace_max, vel_max, visc_max = (float(m) for m in maxima)
        dt1 = math.sqrt(d.h / ace_max) if ace_max > 0 else math.inf
        dt2 = d.h / (max(d.c0, 10.0 * vel_max) + d.h * visc_max)
        dt = self.case.time.cfl * min(dt1, dt2)
        return dt if dt >= d.dt_min else d.dt_min     # (a NaN too)

    def count_dt_min(self, dt, maxima):
        """After a step of `dt`: count it if it was taken at dt_min, and stop the run once
        more than limits.max_dt_min_steps steps were. Per step, not per dt evaluation (two
        a step, and one at set-up), as the key says; `maxima` (of the corrector stage) for
        the message."""
        d = self.d
        if dt > d.dt_min:
            return
        self.n_dt_min += 1
        limit = self.case.limits.max_dt_min_steps
        if limit and self.n_dt_min > limit:
            ace_max, vel_max = float(maxima[0]), float(maxima[1])
            raise RunStopped(f"the time step collapsed: dt raised to dt_min = "
                             f"{d.dt_min:.3e} s in {self.n_dt_min} steps, more than "
                             f"limits.max_dt_min_steps = {limit} (max |a| = {ace_max:.3g} "
                             f"m/s^2, max |u| = {vel_max:.3g} m/s)")

    # ---- the step ----------------------------------------------------------------------

    def step(self, vote=0):
        """One symplectic step. Its collectives are folded: one reduction after each stage
        (the stage's CFL maxima with the skin test, and after the corrector also whether a
        particle was lost and the caller's `vote`, a non-negative integer every rank
        casts: the run loop's stop agreement rides on it). Returns the largest vote."""
        p = self.p
        dt = self.dt
        t0 = self.time
        self.scheme_preinteraction(dt)
        p.pos_n[:] = p.pos
        p.vel_n[:] = p.vel
        p.rho_n[:] = p.rho
        p.psi_n[:] = p.psi
        self.stage_forces()
        local = self.local_dt_maxima()
        self.k.predictor_update(p.view(), self.owned_fluid, p.step_start(), p.rates(), self.kc, dt)
        self.place_walls(t0 + 0.5 * dt)
        agreed = agreed_maxima(self.domain, dt_maxima=local, move=self.local_move())
        dt_p = self.dt_from_maxima(agreed.dt_maxima)
        if self.past_skin(agreed.move):
            self.sort()       # rebuilds the halo from the owners' values
        else:
            self.domain.refresh(p, "pos", "vel", "rho", "psi")
        self.stage_forces()
        local = self.local_dt_maxima()
        probes = self.step_probes
        sample = list(probes.step_sample_local(t0 + 0.5 * dt)) if probes else []
        if not self.vcs:
            p.shift[:] = 0.0
        if self.ops:
            self.ops_shift(p.ops_dt, dt)
            p.shift += p.shift_ops
        lost_reason = np.zeros(p.n, dtype=np.int8)
        vem_cap = self.case.scheme.vem_threshold if self.divergence != "none" else -1.0
        self.k.corrector_update(p.view(), self.owned_fluid, p.step_start(), p.rates(),
                                p.acc_vem, vem_cap, p.shift, self.kc, dt, *self.box,
                                lost_reason)
        w = p.kind == WALL
        np.maximum(p.rho, self.case.physics.rho0, out=p.rho, where=w)
        self.time = t0 + dt
        self.step_count += 1
        self.place_walls(self.time)
        any_lost = float(np.any(lost_reason[self.domain.owned(p)]))
        agreed = agreed_maxima(self.domain, dt_maxima=local, move=self.local_move(),
                               lost=any_lost, vote=float(vote), sample=sample)
        if probes:
            probes.step_sample_add(t0, dt, agreed.sample)
        dt_c = self.dt_from_maxima(agreed.dt_maxima)
        n_lost = self.account_lost(lost_reason) if agreed.lost > 0 else 0
        if n_lost or self.past_skin(agreed.move):
            self.sort(between_steps=True)
        else:   # the halo copies of what the corrector changed, from their owners
            self.domain.refresh(p, "pos", "vel", "rho", "psi")
        self.preinteraction()
        self.dt = min(dt_p, dt_c)
        self.count_dt_min(dt, agreed.dt_maxima)
        return int(agreed.vote)

    def ops_shift(self, ops_dt, dt):
        """The OPS shift (kernels.shifting) with the per-particle time scales ops_dt, into
        p.shift_ops."""
        p = self.p
        self.k.ops_shift(p.view(), ops_dt, self.cells(), self.kc, dt, p.shift_ops)

    def account_lost(self, lost_reason):
        own = self.domain.owned(self.p)
        counts = self.domain.allsum(np.bincount(lost_reason[own], minlength=5).astype(np.int64))
        counts = [int(c) for c in counts]
        n_new = sum(counts[1:])
        if n_new == 0:
            return 0
        self.n_lost += n_new
        why = ", ".join(f"{counts[k]} {LOST_REASONS[k]}" for k in range(1, 5) if counts[k])
        self.lost_log.append(f"t = {self.time:.6f} s, step {self.step_count}: removed "
                             f"{n_new} fluid particle(s) ({why}); {self.n_lost} lost in all")
        limit = self.case.limits.max_lost_fraction
        if self.n_lost > limit * self.n_fluid_initial:
            raise RunStopped(f"{self.n_lost} of {self.n_fluid_initial} fluid particles lost "
                             f"({100.0 * self.n_lost / self.n_fluid_initial:.2f} %), more than "
                             f"limits.max_lost_fraction = {limit}")
        return n_new
