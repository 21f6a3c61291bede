"""The initial particles of a case, any contiguous range of global ids, without the rest.

The initial particles are numbered (their global id, gid) in one order: the fluid fill
after the obstacles carved theirs out, in the order the fill runs (rows of constant z
from the bottom up in 2-D; z planes of (y, x) rows in the box; y slices of the disc in
the cylinder), then the tank walls, then each obstacle's walls. Each part is a list of
blocks (a lattice row, a z plane, a y slice, a wall plane, an obstacle layer) whose
sizes come from lattice arithmetic (parsph.counting) or from the wall rule's own plan
(geometry3d.*_wall_blocks), so the gids of a block are known before any block is made,
and a range [start, stop) of gids is made by building only the blocks it overlaps.

That is the distributed set-up: rank r of P makes the gids [r N / P, (r + 1) N / P)
(memory O(N / P + one block)), the first sort cuts the boxes from the work summed over
the ranks and migrates every particle to its owner (the path a restart takes from its
slice of a checkpoint), and every rank count ends with the particles a one-rank run
makes, bit for bit: a block is built by the same float operations, point by point, as
the whole fill or wall (the geometry functions are these blocks concatenated, or, for
the fluid, tests/test_lattice.py holds them against geometry.fill_* with
geometry3d.remove_inside).

A block is O(N^(1/2)) points in 2-D and O(N^(2/3)) in 3-D (a 3-D block is a plane or a
slice); the 2-D walls are one block each, O(N^(1/2)).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from . import geometry, geometry3d
from .derivation import lattice_extent
from .schema import Case, CaseError, tank_bottom
from .counting import (carve_margin, carved_per_plane, carved_per_slice, fluid_lattice,
                       obstacle_lattice)


@dataclass(frozen=True)
class Blocks:
    """A sequence of particles in blocks: counts[i] particles made by builds[i](), a
    tuple of (count, ...) arrays (fluid: (pos,); walls: (pos, normal))."""
    counts: np.ndarray     # int64 per block
    builds: tuple

    @property
    def total(self) -> int:
        return int(self.counts.sum())

    def take(self, start: int, stop: int):
        """The arrays of particles [start, stop) of the sequence, building only the blocks
        that range overlaps (None for an empty range)."""
        offsets = np.concatenate(([0], np.cumsum(self.counts)))
        start, stop = max(int(start), 0), min(int(stop), int(offsets[-1]))
        parts = []
        if stop > start:
            first = int(np.searchsorted(offsets, start, side="right")) - 1
            last = int(np.searchsorted(offsets, stop, side="left"))
            for i in range(first, last):
                arrays = self.builds[i]()
                if len(arrays[0]) != self.counts[i]:       # a rule and its count disagree
                    raise RuntimeError(f"lattice block {i} holds {len(arrays[0])} particles, "
                                       f"its count says {int(self.counts[i])}")
                lo, hi = max(start - offsets[i], 0), min(stop, offsets[i + 1]) - offsets[i]
                parts.append(tuple(a[lo:hi] for a in arrays))
        if not parts:
            return None
        return tuple(np.ascontiguousarray(np.concatenate([p[k] for p in parts]))
                     for k in range(len(parts[0])))


def _blocks(items) -> Blocks:
    items = list(items)
    return Blocks(np.array([c for c, _ in items], np.int64), tuple(b for _, b in items))


@dataclass(frozen=True)
class InitialLattice:
    """The initial particles of a case as the fluid's blocks and the walls' blocks."""
    fluid: Blocks
    walls: Blocks
    dim: int

    @property
    def n_fluid(self) -> int:
        return self.fluid.total

    @property
    def n_total(self) -> int:
        return self.fluid.total + self.walls.total

    def fluid_positions(self, start: int, stop: int) -> np.ndarray:
        """Positions (tank frame) of the fluid particles [start, stop) (fluid index =
        gid)."""
        got = self.fluid.take(start, stop)
        return got[0] if got else np.empty((0, self.dim))

    def wall_particles(self, start: int, stop: int):
        """(pos, normal) of the wall particles [start, stop) (wall index = gid - n_fluid)."""
        got = self.walls.take(start, stop)
        return got if got else (np.empty((0, self.dim)), np.empty((0, self.dim)))


def initial_lattice(case: Case) -> InitialLattice:
    """The blocks of a validated case's initial particles; CaseError "tank: ..." where
    the geometry refuses the tank, "fluid: ..." for a fill without fluid."""
    try:
        fluid = _blocks(fluid_blocks(case))
        walls = _blocks(wall_blocks(case))
    except ValueError as e:
        raise CaseError(f"tank: {e}") from None
    if fluid.total == 0:
        raise CaseError("fluid: the fill produces no fluid particles (check fluid.depth "
                        "against particles.dp)")
    return InitialLattice(fluid, walls, 3 if case.tank.shape in ("box", "cylinder") else 2)


def fluid_blocks(case: Case):
    """(count, build) of the fluid fill, build() -> (positions,): the rows of
    fill_rectangle / fill_circle, the z planes of fill_box, the y slices of
    fill_cylinder, less what the obstacles carve (geometry3d.remove_inside)."""
    lat = fluid_lattice(case)
    margin = carve_margin(case.particles.dp)
    boxes = [obstacle_lattice(case, ob)[1:3] for ob in case.obstacles]
    per_row = lat.stop - lat.first

    def carve(points):
        for lo, hi in boxes:
            points = geometry3d.remove_inside(points, lo, hi, margin)
        return (np.ascontiguousarray(points, dtype=np.float64),)

    shape = case.tank.shape
    if shape in ("rectangular", "circular"):
        def row(k):
            xs = lat.xs[lat.first[k]:lat.stop[k]]
            return (np.ascontiguousarray(np.column_stack([xs, np.full(len(xs), lat.zs[k])]),
                                         dtype=np.float64),)
        return [(int(per_row[k]), functools.partial(row, k)) for k in range(len(lat.zs))]
    nx, ny = len(lat.xs), len(lat.ys)
    if shape == "box":
        def plane(k):
            return carve(np.column_stack([np.tile(lat.xs, ny), np.repeat(lat.ys, nx),
                                          np.full(nx * ny, lat.zs[k])]))
        carved = carved_per_plane(case, lat)
        return [(nx * ny - int(carved[k]), functools.partial(plane, k)) for k in range(len(lat.zs))]
    disc_x = np.concatenate([lat.xs[a:b] for a, b in zip(lat.first, lat.stop)]) \
        if len(lat.zs) else np.empty(0)
    disc_z = np.repeat(lat.zs, per_row)

    def slice_(j):
        return carve(np.column_stack([disc_x, np.full(len(disc_x), lat.ys[j]), disc_z]))
    carved = carved_per_slice(case, lat)
    return [(len(disc_x) - int(carved[j]), functools.partial(slice_, j)) for j in range(ny)]



def tank_wall_args(case: Case) -> tuple:
    """The arguments of the case's tank wall function in parsph.geometry /
    parsph.geometry3d (rectangular_tank_walls, circular_tank_walls, box_wall_blocks or
    box_wall_plan, cylinder_wall_blocks or cylinder_wall_plan), as the case gives them."""
    tk, dp, nl = case.tank, case.particles.dp, case.tank.wall_layers
    extent = lattice_extent(case)
    if tk.shape == "rectangular":
        xl = tk.x_left
        length, height = extent
        return xl, xl + length, 0.0, height, dp, nl, tk.closed_top
    if tk.shape == "box":
        length, breadth, height = extent
        return ((tk.x_left, tk.y_front, 0.0),
                (tk.x_left + length, tk.y_front + breadth, height), dp, nl, tk.closed_top)
    cx, cz = tk.centre
    if tk.shape == "circular":
        return cx, cz, tk.radius, dp, nl
    (breadth,) = extent
    return cx, cz, tk.radius, tk.y_front, tk.y_front + breadth, dp, nl


def wall_blocks(case: Case):
    """(count, build) of the tank walls and then each obstacle's, build() ->
    (pos, normal), in the order of case_setup's geometry."""
    shape, args = case.tank.shape, tank_wall_args(case)
    if shape in ("rectangular", "circular"):
        whole = (geometry.rectangular_tank_walls if shape == "rectangular"
                 else geometry.circular_tank_walls)(*args)
        blocks = [(len(whole[0]), lambda: whole)]
    elif shape == "box":
        blocks = geometry3d.box_wall_blocks(*args)
    else:
        blocks = geometry3d.cylinder_wall_blocks(*args)
    dp, nl = case.particles.dp, case.tank.wall_layers
    for ob in case.obstacles:
        blocks = blocks + geometry3d.obstacle_wall_blocks(ob.lo, ob.hi, dp, nl,
                                                          floor_z=tank_bottom(case))[0]
    return blocks
