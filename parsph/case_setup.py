"""From a validated case to the initial particles, the tank motion and the domain."""
from __future__ import annotations

import math

import numpy as np

from . import geometry
from .config import Case, CaseError, Derived, resolve_path
from .config import derive as case_derive
from .kernels import FLUID, WALL
from .motion import Harmonic, RollTable, TankMotion
from .neighbors import CellGrid
from .particles import ParticleSet


def build_motion(case: Case) -> TankMotion:
    m = case.motion
    table = None
    if m.roll_table.file:
        path = resolve_path(case, m.roll_table.file)
        if not path.is_file():
            raise CaseError(f"motion.roll_table.file: {path} not found")
        try:
            table = RollTable.from_file(path, after_end=m.roll_table.after_end,
                                        fit_from=m.roll_table.fit_from,
                                        derivative_step=m.roll_table.derivative_step)
        except ValueError as e:
            raise CaseError(f"motion.roll_table.file: {e}") from None

    def harmonic(sec, scale):
        if sec.amplitude == 0:
            return None
        return Harmonic(sec.amplitude * scale, sec.period, math.radians(sec.phase),
                        sec.ramp_periods)

    return TankMotion(pivot=m.pivot, roll_table=table,
                      roll=harmonic(m.roll, math.pi / 180.0),
                      sway=harmonic(m.sway, 1.0), heave=harmonic(m.heave, 1.0))


def tank_geometry(case: Case):
    """Wall particles (pos, normal) and fluid positions, tank frame."""
    tk, fl, dp = case.tank, case.fluid, case.particles.dp
    try:
        if tk.shape == "rectangular":
            xl = case.tank.x_left
            walls, normals = geometry.rectangular_tank_walls(
                xl, xl + tk.length, 0.0, tk.height, dp, tk.wall_layers, tk.closed_top)
            x_right = xl + (fl.column_width if fl.fill == "column" else tk.length)
            fluid = geometry.fill_rectangle(xl, x_right, 0.0, fl.depth, dp)
        else:
            cx, cz = tk.centre
            walls, normals = geometry.circular_tank_walls(cx, cz, tk.radius, dp, tk.wall_layers)
            fluid = geometry.fill_circle(cx, cz, tk.radius, dp, (cz - tk.radius) + fl.depth)
    except ValueError as e:
        raise CaseError(f"tank: {e}") from None
    if len(fluid) == 0:
        raise CaseError("fluid: the fill produces no fluid particles (check fluid.depth "
                        "against particles.dp)")
    return walls, normals, fluid


def check_case_inputs(case: Case, ranks: int = 1) -> None:
    """Everything about a case that can be wrong beyond its keys (the motion table, the
    fill, more MPI ranks than slabs), checked before a run creates any file: CaseError
    naming the key or quantity."""
    motion = build_motion(case)
    walls, _, fluid = tank_geometry(case)
    grid = build_grid(case, case_derive(case), np.concatenate([fluid, walls]), motion)
    if grid.ncx < ranks:
        raise CaseError(f"{ranks} MPI ranks but the case has only {grid.ncx} cell columns "
                        f"(one slab each at least): use at most {grid.ncx} ranks, or a "
                        f"smaller particles.dp")


def tank_bottom(case: Case) -> float:
    tk = case.tank
    return 0.0 if tk.shape == "rectangular" else tk.centre[1] - tk.radius


def build_particles(case: Case, d: Derived) -> ParticleSet:
    """Initial state in the tank frame = world frame at t = 0 (motion starts from rest)."""
    walls, normals, fluid = tank_geometry(case)
    ph = case.physics
    nf, nw = len(fluid), len(walls)
    n = nf + nw
    pos = np.concatenate([fluid, walls])
    rho = np.empty(n)
    surface = tank_bottom(case) + case.fluid.depth
    if d.g_abs > 0:
        rho[:nf] = geometry.hydrostatic_density(fluid[:, 1], surface, ph.rho0, d.g_abs, d.B,
                                                ph.gamma)
    else:
        rho[:nf] = ph.rho0
    rho[nf:] = ph.rho0
    vel = np.zeros((n, 2))
    if case.fluid.initial_velocity == "standing_wave":
        xl = case.tank.x_left
        local = fluid - np.array([xl, 0.0])
        vel[:nf] = geometry.standing_wave_velocity(local, case.tank.length, case.fluid.depth,
                                                   case.fluid.wave_epsilon, d.g_abs)
    kind = np.full(n, WALL, dtype=np.int8)
    kind[:nf] = FLUID
    normal_ref = np.zeros((n, 2))
    normal_ref[nf:] = normals
    return ParticleSet(gid=np.arange(n, dtype=np.int64), kind=kind, pos=pos, vel=vel, rho=rho,
                       mass=np.full(n, d.mass), psi=np.zeros(n), pos_ref=pos.copy(),
                       normal_ref=normal_ref)


def build_grid(case: Case, d: Derived, pos_ref: np.ndarray, motion: TankMotion) -> CellGrid:
    """Cell grid covering every position the tank can reach: the circle about the pivot
    through the farthest particle (any roll angle), shifted by the largest sway/heave.
    It depends on the case only, never on t_end or the rank count."""
    m = case.motion
    margin = case.limits.domain_margin + d.cell_size
    if motion.is_moving:
        piv = np.asarray(m.pivot)
        lo = pos_ref.min(axis=0)
        hi = pos_ref.max(axis=0)
        if motion.roll_table is not None or motion.roll is not None:
            r = float(np.sqrt(((pos_ref - piv) ** 2).sum(axis=1)).max())
            lo, hi = piv - r, piv + r
        shift = np.array([abs(m.sway.amplitude), abs(m.heave.amplitude)])
        lo, hi = lo - shift, hi + shift
    else:
        lo = pos_ref.min(axis=0)
        hi = pos_ref.max(axis=0)
    if case.tank.shape == "rectangular" and not case.tank.closed_top:
        hi = hi + np.array([0.0, case.tank.height])   # room above an open tank for splashes
    return CellGrid.covering(lo - margin, hi + margin, d.cell_size)
