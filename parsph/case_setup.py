"""From a validated case to the initial particles, the tank motion and the domain."""
from __future__ import annotations

import math

import numpy as np

from . import geometry, geometry3d
from .derivation import Derived, resolve_path
from .schema import Case, CaseError, case_dim, tank_bottom
from .derivation import derive as case_derive
from .census import lattice_census
from .counting import count_particles
from .hull import extreme_points
from .codes import FLUID, WALL
from .lattice import initial_lattice
from .motion import Harmonic, RollTable
from .neighbors import CellGrid
from .parallel.decomposition import DecompositionError, bisect, check_capacity, layout_counts
from .particles import ParticleSet
from .rigid_motion import RigidMotion
from .sensors import probe_faces

# (axis, table section, harmonic section) of the rotations; the 2-D roll is about y
ROTATIONS = (("x", "rotation_x_table", "rotation_x"), ("y", "roll_table", "roll"),
             ("z", "rotation_z_table", "rotation_z"))
TRANSLATIONS = (("x", "sway"), ("y", "translation_y"), ("z", "heave"))


def build_motion(case: Case) -> RigidMotion:
    m = case.motion

    def table(key):
        sec = getattr(m, key)
        if not sec.file:
            return None
        path = resolve_path(case, sec.file)
        if not path.is_file():
            raise CaseError(f"motion.{key}.file: {path} not found")
        try:
            return RollTable.from_file(path, after_end=sec.after_end, fit_from=sec.fit_from,
                                       derivative_step=sec.derivative_step)
        except ValueError as e:
            raise CaseError(f"motion.{key}.file: {e}") from None

    def harmonic(sec, scale):
        if sec.amplitude == 0:
            return None
        return Harmonic(sec.amplitude * scale, sec.period, math.radians(sec.phase),
                        sec.ramp_periods)

    rotations = {axis: [src for src in (table(t), harmonic(getattr(m, h), math.pi / 180.0))
                        if src is not None] for axis, t, h in ROTATIONS}
    translations = {axis: harmonic(getattr(m, key), 1.0) for axis, key in TRANSLATIONS}
    return RigidMotion(case_dim(case), m.pivot,
                       {a: v for a, v in rotations.items() if v},
                       {a: v for a, v in translations.items() if v is not None})


def tank_geometry(case: Case):
    """Wall particles (pos, normal) and fluid positions, tank frame, (n, D) arrays: all
    the initial particles (parsph.lattice makes any range of them)."""
    lat = initial_lattice(case)
    walls, normals = lat.wall_particles(0, lat.walls.total)
    return walls, normals, lat.fluid_positions(0, lat.n_fluid)


def check_case_inputs(case: Case, ranks: int = 1, initial: bool = True) -> None:
    """Everything about a case that can be wrong beyond its keys (the motion table, the
    fill, more MPI ranks than the cells can be shared between), checked before a run
    creates any file: CaseError naming the key or quantity. No particle is kept: the
    tank and the fill are checked by their lattice plans and counts (parsph.lattice), the
    ranks against the grid's cells (check_ranks) and, at t = 0 (`initial`), against the
    cut of the initial particles' census (plan_layout of census.lattice_census). A
    restart cuts its boxes from the checkpoint's particles (a cut that fails there is
    refused by build_solver)."""
    d = case_derive(case)
    probe_faces(case, d.h)   # a sensor face or offset needs its probe on a wall
    motion = build_motion(case)
    count_particles(case)
    lattice = initial_lattice(case)
    grid = build_grid(case, d, motion)
    check_ranks(case, grid, ranks)
    if initial and ranks > 1:
        plan_layout(case, grid, lattice_census(case, grid, motion, lattice), ranks,
                    with_counts=False)


def decomposition_refused(case: Case, error: DecompositionError) -> CaseError:
    """The one-line CaseError of a cell grid that the ranks cannot share."""
    return CaseError(f"parallel.decomposition = {case.parallel.decomposition!r}: {error} "
                     f"(particles.dp sets the cell grid)")


def plan_layout(case: Case, grid: CellGrid, census, ranks: int, with_counts=True):
    """(blocks, layout counts or None) of `ranks` ranks sharing the particles of `census`
    (census.lattice_census) by the case's parallel.decomposition. CaseError if the
    grid cannot be shared that way."""
    try:
        blocks = bisect(grid.counts, ranks, census.layer_work, case.parallel.decomposition)
    except DecompositionError as e:
        raise decomposition_refused(case, e) from None
    return blocks, layout_counts(blocks, grid.counts, census) if with_counts else None


def check_ranks(case: Case, grid: CellGrid, ranks: int) -> None:
    """CaseError if `grid` has fewer cells (slabs: cell columns) than `ranks`, which no
    placing of the particles can change (decomposition.check_capacity). Whether every box
    can then be cut depends on where the work puts the cuts: plan_layout at t = 0; on a
    restart the first cut of the checkpoint's particles (simulation.build_solver)."""
    try:
        check_capacity(grid.counts, ranks, case.parallel.decomposition)
    except DecompositionError as e:
        raise decomposition_refused(case, e) from None


def build_particles(case: Case, d: Derived, start: int = 0, stop: int | None = None,
                    lattice=None) -> ParticleSet:
    """The initial particles of global ids [start, stop) (default: all), tank frame =
    world frame at t = 0 (motion starts from rest): only the lattice blocks they lie in
    are built (parsph.lattice), every value the same bits as in the whole set."""
    lat = lattice or initial_lattice(case)
    n_fluid = lat.n_fluid
    stop = lat.n_total if stop is None else min(int(stop), lat.n_total)
    start = min(max(int(start), 0), stop)
    fluid = lat.fluid_positions(start, min(stop, n_fluid))
    walls, normals = lat.wall_particles(max(start - n_fluid, 0), max(stop - n_fluid, 0))
    ph = case.physics
    nf, nw = len(fluid), len(walls)
    n = nf + nw
    pos = np.concatenate([fluid, walls])
    rho = np.empty(n)
    surface = tank_bottom(case) + case.fluid.depth
    if d.g_abs > 0 and nf:
        rho[:nf] = geometry.hydrostatic_density(fluid[:, -1], surface, ph.rho0, d.g_abs, d.B,
                                                ph.gamma)
    else:
        rho[:nf] = ph.rho0
    rho[nf:] = ph.rho0
    vel = np.zeros((n, d.dim))
    fl = case.fluid
    if fl.initial_velocity == "standing_wave":
        xl = case.tank.x_left
        local = fluid - np.array([xl, 0.0])
        vel[:nf] = geometry.standing_wave_velocity(local, d.tank_extent[0], fl.depth,
                                                   fl.wave_epsilon, d.g_abs)
    elif fl.initial_velocity == "box_mode":
        tk = case.tank
        local = fluid - np.array([tk.x_left, tk.y_front, 0.0])
        vel[:nf] = geometry3d.box_mode_velocity(local, d.tank_extent[0], d.tank_extent[1],
                                                fl.depth, fl.wave_epsilon, d.g_abs,
                                                *fl.mode)
    kind = np.full(n, WALL, dtype=np.int8)
    kind[:nf] = FLUID
    normal_ref = np.zeros((n, d.dim))
    normal_ref[nf:] = normals
    return ParticleSet(gid=np.arange(start, stop, dtype=np.int64), kind=kind, pos=pos,
                       vel=vel, rho=rho, mass=np.full(n, d.mass), psi=np.zeros(n),
                       pos_ref=pos.copy(), normal_ref=normal_ref)


def build_grid(case: Case, d: Derived, motion: RigidMotion, points=None) -> CellGrid:
    """Cell grid covering every position the tank can reach: the circle (sphere) about
    the pivot through the farthest initial particle (any rotation), or their bounding box
    without rotation, shifted by the largest translation (RigidMotion.swept_bounds),
    with room above an open tank, grown by limits.domain_margin + one cell. It depends on
    the case only, never on t_end or the rank count: `points` (tank frame) default to
    hull.extreme_points(case), which give the grid of all the initial particles bit for
    bit without building them."""
    if points is None:
        points = extreme_points(case)
    margin = case.limits.domain_margin + d.cell_size
    lo, hi = motion.swept_bounds(points)
    if case.tank.shape in ("rectangular", "box") and not case.tank.closed_top:
        room = np.zeros(d.dim)
        room[-1] = d.tank_extent[-1]     # room above an open tank for splashes
        hi = hi + room
    return CellGrid.covering(lo - margin, hi + margin, d.cell_size)
