"""Particle counts of a case by lattice arithmetic, without building the particles.

`count_particles(case)` gives exactly `len()` of what `case_setup.tank_geometry` builds
(fluid, tank walls, obstacle walls, the fluid the obstacles carve out) from counts per
lattice row: O(rows) work and memory (rows ~ N^(1/2) in 2-D, ~ N^(2/3) in 3-D), so a
case of 10^9 particles is counted in well under a second. It is what the memory check
(parsph.memory_model) and `parsph info` read before anything is allocated, and the
first step towards a distributed set-up in which each rank enumerates its own rows.

Every rule here mirrors one in parsph.geometry / parsph.geometry3d (the cut-off
tolerances, the rounding of obstacles, the order of float operations where a point sits
on a boundary); tests/test_counting.py checks the counts against the built geometry.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .derivation import lattice_extent
from .schema import Case, CaseError, tank_bottom
from .geometry import _TOL, _centres, _count, circular_tank_walls
from .geometry3d import _AXES, _whole, obstacle_core, obstacle_lattice_box


@dataclass(frozen=True)
class ParticleCounts:
    fluid: int     # fluid particles at t = 0, after the obstacles carved theirs out
    wall: int      # tank wall particles + obstacle wall particles
    carved: int    # fluid lattice points inside the obstacles (removed from the fill)

    @property
    def total(self) -> int:
        return self.fluid + self.wall


@dataclass(frozen=True)
class FluidLattice:
    """The fluid fill before the obstacles: lattice rows of constant z (2-D) or constant
    (y, z) (3-D). Axis coordinates are computed exactly as the geometry computes them
    (so a point on a cut-off is decided the same way); the x lattice is shared by all
    rows, row j holding the points xs[first[j]:stop[j]], in every y slice of `ys`."""
    xs: np.ndarray       # x coordinates of the lattice columns, ascending [m]
    ys: np.ndarray       # y coordinates of the slices (3-D; one 0.0 in 2-D) [m]
    zs: np.ndarray       # z coordinates of the rows, ascending [m]
    first: np.ndarray    # per z row: index into xs of its first point
    stop: np.ndarray     # per z row: index into xs past its last point

    def row_counts(self) -> np.ndarray:
        """Points per z row (per z plane in 3-D: times the y slices)."""
        return (self.stop - self.first) * len(self.ys)

    @property
    def size(self) -> int:
        return int(self.row_counts().sum())


def count_particles(case: Case) -> ParticleCounts:
    """Exact (fluid, wall, carved) counts of the initial particles of a validated case;
    CaseError "tank: ..." where the geometry would refuse the tank (as tank_geometry)."""
    try:
        lattice = fluid_lattice(case)
        walls = int(tank_wall_rows(case).sum())
        walls += sum(obstacle_wall_count(case, ob) for ob in case.obstacles)
        carved = carved_points(case, lattice)
    except ValueError as e:
        raise CaseError(f"tank: {e}") from None
    if lattice.size - carved == 0:      # (the message of case_setup.tank_geometry)
        raise CaseError("fluid: the fill produces no fluid particles (check fluid.depth "
                        "against particles.dp)")
    return ParticleCounts(fluid=lattice.size - carved, wall=walls, carved=carved)


def carved_by_obstacles(case: Case) -> int:
    """How many fluid lattice points the case's [[obstacles]] remove from the initial
    fill (0 without obstacles): an obstacle that overlaps the fluid carves it silently,
    so the run's log and `parsph info` report it."""
    return count_particles(case).carved


# --------------------------------------------------------------------------------------
# fluid fill
# --------------------------------------------------------------------------------------

def fluid_lattice(case: Case) -> FluidLattice:
    """The rows of the fluid fill of tank_geometry (fill_rectangle / fill_circle /
    fill_box / fill_cylinder), before any obstacle is carved out."""
    tk, fl, dp = case.tank, case.fluid, case.particles.dp
    extent = lattice_extent(case)
    if tk.shape in ("rectangular", "box"):
        x0 = tk.x_left
        x1 = x0 + (fl.column_width if fl.fill == "column" else extent[0])
        xs = _centres(x0, x1 - x0, dp)
        zs = _centres(0.0, fl.depth - 0.0, dp)
        if tk.shape == "box":
            ys = _centres(tk.y_front, (tk.y_front + extent[1]) - tk.y_front, dp)
        else:
            ys = np.zeros(1)
        return FluidLattice(xs, ys, zs, np.zeros(len(zs), np.int64),
                            np.full(len(zs), len(xs), np.int64))
    cx, cz = tk.centre
    xs, zs, first, stop = disc_rows(cx, cz, tk.radius, dp, (cz - tk.radius) + fl.depth)
    if tk.shape == "cylinder":
        (breadth,) = extent
        ys = _centres(tk.y_front, (tk.y_front + breadth) - tk.y_front, dp)
    else:
        ys = np.zeros(1)
    return FluidLattice(xs, ys, zs, first, stop)


def disc_rows(cx, cz, radius, dp, z_fill):
    """(xs, zs, first, stop) of geometry.fill_circle: the lattice x = cx +- (i + 1/2) dp,
    z = (cz - radius) + (j + 1/2) dp below z_fill, row j keeping xs[first[j]:stop[j]],
    the points within radius - dp/2 (+ 1e-9 dp) of the centre."""
    if radius <= 0.5 * dp:
        raise ValueError(f"radius must be > dp/2, got radius={radius}, dp={dp}")
    r_in = radius - 0.5 * dp + _TOL * dp
    n_half = _count(radius, dp)
    half = (np.arange(n_half) + 0.5) * dp
    xs = np.concatenate([cx - half[::-1], cx + half])
    top = min(z_fill, cz + radius) - (cz - radius)
    zs = _centres(cz - radius, top, dp) if top > 0 else np.empty(0)
    dz = zs - cz
    # fill_circle tests hypot(x - cx, z - cz) with x - cx rounded: each half row keeps
    # a run of points from the axis outwards, counted on its own
    right = kept_from_axis((cx + half) - cx, dz, r_in)
    left = kept_from_axis((cx - half) - cx, dz, r_in)
    return xs, zs, n_half - left, n_half + right


def kept_from_axis(offsets, dz, limit):
    """Per row of height offset dz (array): how many of `offsets` (distances from the
    axis, |offsets| ascending) satisfy hypot(offset, dz) <= limit, the geometry's exact
    test. A first guess from the square root, then the exact test moves it one point at
    a time (one or two passes: the guess is off by round-off only)."""
    dz = np.asarray(dz, dtype=np.float64)
    n = len(offsets)
    if n == 0 or len(dz) == 0:
        return np.zeros(len(dz), np.int64)
    reach = np.sqrt(np.maximum(limit * limit - dz * dz, 0.0))
    kept = np.searchsorted(np.abs(offsets), reach, side="right").astype(np.int64)
    while True:
        grow = (kept < n) & (np.hypot(offsets[np.minimum(kept, n - 1)], dz) <= limit)
        if not grow.any():
            break
        kept += grow
    while True:
        shrink = (kept > 0) & ~(np.hypot(offsets[np.maximum(kept - 1, 0)], dz) <= limit)
        if not shrink.any():
            break
        kept -= shrink
    return kept


# --------------------------------------------------------------------------------------
# tank walls
# --------------------------------------------------------------------------------------

def tank_wall_rows(case: Case) -> np.ndarray:
    """Tank wall particles per lattice row from the bottom up: z rows in 2-D, z planes of
    the box; for the round tanks the rings (per y slice of the cylinder), then the
    cylinder's end plates."""
    tk, dp, nl = case.tank, case.particles.dp, case.tank.wall_layers
    extent = lattice_extent(case)
    if tk.shape == "rectangular":
        length, height = extent
        nx = _count((tk.x_left + length) - tk.x_left, dp)
        nz = _count(height - 0.0, dp)
        return rectangle_wall_rows(nx, nz, nl, tk.closed_top)
    if tk.shape == "box":
        lo = np.array([tk.x_left, tk.y_front, 0.0])
        hi = np.array([tk.x_left + extent[0], tk.y_front + extent[1], extent[2]])
        n = [_whole(f"tank {_AXES[d]}", hi[d] - lo[d], dp) for d in range(3)]
        return box_wall_planes(n, nl, tk.closed_top)
    cx, cz = tk.centre
    rings = ring_counts(cx, cz, tk.radius, dp, nl)
    if tk.shape == "circular":
        return rings
    (breadth,) = extent
    y0 = tk.y_front
    slices = _whole("cylinder length (y1 - y0)", (y0 + breadth) - y0, dp)
    plate = end_plate_count(tk.radius, dp, nl)
    return np.concatenate([np.repeat(rings, slices), np.full(2 * nl, plate, np.int64)])


def rectangle_wall_rows(nx, nz, layers, closed_top):
    """geometry.rectangular_tank_walls per z row: `layers` rows under the bottom of the
    nx columns plus both corner blocks, nz rows of the two side walls, and (closed top)
    `layers` lid rows like the bottom's."""
    full = nx + 2 * layers
    rows = [np.full(layers, full), np.full(nz, 2 * layers)]
    if closed_top:
        rows.append(np.full(layers, full))
    return np.concatenate(rows).astype(np.int64)


def box_wall_planes(n, layers, closed_top):
    """geometry3d.box_tank_walls per z plane: the whole (n0 + 2 layers) x (n1 + 2 layers)
    plane under the floor and above the lid, the ring around the n0 x n1 interior
    beside it."""
    plane = (n[0] + 2 * layers) * (n[1] + 2 * layers)
    ring = plane - n[0] * n[1]
    planes = [np.full(layers, plane), np.full(n[2], ring)]
    if closed_top:
        planes.append(np.full(layers, plane))
    return np.concatenate(planes).astype(np.int64)


def ring_counts(cx, cz, radius, dp, layers):
    """Particles of the ring layers of geometry.circular_tank_walls, as one row (the
    rings hold ~2 pi r / dp particles each, O(N^(1/2)): built and counted, one rule)."""
    return np.array([len(circular_tank_walls(cx, cz, radius, dp, layers)[0])], np.int64)


def end_plate_count(radius, dp, layers):
    """Particles of one end plate of geometry3d.cylinder_tank_walls: the square lattice
    +-(i + 1/2) dp about the axis within radius + layers dp (+ 1e-9 dp), counted per
    row (the four quadrants are mirror images)."""
    r_out = radius + layers * dp
    half = (np.arange(_count(r_out, dp)) + 0.5) * dp
    return int(4 * kept_from_axis(half, half, r_out + _TOL * dp).sum())


# --------------------------------------------------------------------------------------
# obstacles
# --------------------------------------------------------------------------------------

def carve_margin(dp: float) -> float:
    """How far beyond an obstacle's represented box a fluid centre is still removed
    (geometry3d.remove_inside): dp/2 less round-off, so a fluid cell touching the
    obstacle face is kept."""
    return 0.5 * dp * (1 - 1e-9)


def obstacle_lattice(case: Case, ob):
    """(n, lo, hi, resting) of geometry3d.obstacle_box_walls for one [[obstacles]] entry:
    particles per axis (whole_count), the represented box (lattice centred in the given
    one where a dimension is not whole; the bottom kept on the floor when the obstacle
    stands on it) and whether it stands on the tank floor."""
    dp = case.particles.dp
    lo, hi = np.asarray(ob.lo, np.float64), np.asarray(ob.hi, np.float64)
    resting = abs(tank_bottom(case) - lo[2]) <= _TOL * dp
    return (*obstacle_lattice_box(lo, hi, dp, resting), resting)


def obstacle_wall_count(case: Case, ob) -> int:
    """Wall particles of one obstacle: its n0 x n1 x n2 lattice less the core deeper
    than wall_layers below every liquid face (no face under an obstacle on the floor)."""
    n, _, _, resting = obstacle_lattice(case, ob)
    core = math.prod(max(0, b - a) for a, b in obstacle_core(n, case.tank.wall_layers, resting))
    return n[0] * n[1] * n[2] - core


def _inside_range(coords, lo, hi, margin):
    """[start, stop) of the ascending `coords` strictly inside (lo - margin, hi + margin),
    the per-axis test of geometry3d.remove_inside."""
    inside = np.flatnonzero((coords > lo - margin) & (coords < hi + margin))
    return (int(inside[0]), int(inside[-1]) + 1) if len(inside) else (0, 0)


def carved_points(case: Case, lattice: FluidLattice) -> int:
    """Fluid lattice points inside the union of the obstacles' carving boxes."""
    return sum((y1 - y0) * int(per_row.sum())
               for _, _, y0, y1, per_row in _carved_pieces(case, lattice))


def carved_per_plane(case: Case, lattice: FluidLattice) -> np.ndarray:
    """Carved fluid points per z row (2-D) or z plane (3-D), int64 (len(zs),)."""
    out = np.zeros(len(lattice.zs), np.int64)
    for z0, z1, y0, y1, per_row in _carved_pieces(case, lattice):
        out[z0:z1] += (y1 - y0) * per_row
    return out


def carved_per_slice(case: Case, lattice: FluidLattice) -> np.ndarray:
    """Carved fluid points per y slice, int64 (len(ys),)."""
    out = np.zeros(len(lattice.ys), np.int64)
    for _, _, y0, y1, per_row in _carved_pieces(case, lattice):
        out[y0:y1] += int(per_row.sum())
    return out


def _carved_pieces(case: Case, lattice: FluidLattice):
    """The fluid lattice points inside the union of the obstacles' carving boxes, as
    pieces (z0, z1, y0, y1, per_row): the rows z0..z1 of every y slice y0..y1 lose
    per_row[z - z0] points each (carved_ranges' x ranges intersected with every row's own
    range)."""
    for z0, z1, y0, y1, xs in carved_ranges(case, lattice):
        first, stop = lattice.first[z0:z1], lattice.stop[z0:z1]
        per_row = sum(np.clip(np.minimum(stop, b) - np.maximum(first, a), 0, None)
                      for a, b in xs)
        yield z0, z1, y0, y1, np.broadcast_to(np.asarray(per_row, np.int64), (z1 - z0,))


def carved_ranges(case: Case, lattice: FluidLattice):
    """The union of the obstacles' carving boxes (each the represented box grown by
    carve_margin) on the fluid lattice, as pieces (z0, z1, y0, y1, x_ranges): in the rows
    z0..z1 of every y slice y0..y1, the x indices in the disjoint sorted [a, b) x_ranges
    are inside (a row keeps its own [first, stop) of them). The obstacles' index ranges
    cut the z rows and the y slices into pieces on which the same obstacles apply; on
    each, their x ranges are merged."""
    margin = carve_margin(case.particles.dp)
    boxes = []
    for ob in case.obstacles:
        _, lo, hi, _ = obstacle_lattice(case, ob)
        ranges = [_inside_range(c, lo[d], hi[d], margin)
                  for d, c in enumerate((lattice.xs, lattice.ys, lattice.zs))]
        if all(b > a for a, b in ranges):
            boxes.append(ranges)
    for z0, z1 in _pieces([b[2] for b in boxes], len(lattice.zs)):
        over_z = [b for b in boxes if b[2][0] <= z0 and z1 <= b[2][1]]
        if not over_z:
            continue
        for y0, y1 in _pieces([b[1] for b in over_z], len(lattice.ys)):
            xs = _merged([b[0] for b in over_z if b[1][0] <= y0 and y1 <= b[1][1]])
            yield z0, z1, y0, y1, xs


def _pieces(ranges, n):
    """The consecutive [a, b) pieces of 0..n cut at every end of `ranges`."""
    cuts = sorted({0, n, *(v for r in ranges for v in r)})
    return list(zip(cuts[:-1], cuts[1:]))


def _merged(ranges):
    """Disjoint, sorted [a, b) ranges covering the union of `ranges`."""
    out = []
    for a, b in sorted(ranges):
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out
