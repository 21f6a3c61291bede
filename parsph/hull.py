"""The extreme initial particles of a case, found without building the particles.

`extreme_points(case)` returns a few exact initial positions (tank frame, the bits that
parsph.geometry / parsph.geometry3d give those particles) among which lie

  (a) the per-axis minimum and maximum of all initial particles, and
  (b) for every point p, a particle farthest from p: the largest |X - p| as numpy
      computes it, sqrt(((X - p) ** 2).sum(axis=1)).max(), over these points equals the
      one over all particles, bit for bit;

so the cell grid, which needs only (a) and (b) (RigidMotion.swept_bounds), comes from
the case alone (case_setup.build_grid). The work and the memory are O(surface) at most:
O(1) for the rectangular and box tanks, one ring of the wall for the round ones (plus
one row end per lattice row of the cylinder's end plates).

Why these points (each tank shape's walls enclose its fluid; obstacles are added as
their own eight corners wherever they are):

* Box lemma. Let S lie in a box B = [a_1, b_1] x ... of whose 2^D corners every one is
  in S. Then (a) holds for S with the corners, and so does (b): the computed distance
  is sqrt(fl(sum_d fl(fl(x_d - p_d)^2))), non-decreasing in each |fl(x_d - p_d)| (a
  rounded sum, square and square root are monotone), and fl(x_d - p_d), monotone in x_d,
  lies between fl(a_d - p_d) and fl(b_d - p_d); so a corner is at least as far, in
  floating point, as any point of B, whether or not that point is in S.
* Rectangular tank and box: the wall lattice (geometry.rectangular_tank_walls,
  geometry3d.box_tank_walls) holds the corners of its bounding box (the outer corner
  particles of the corner blocks; with an open top, of the side walls' top row). The
  fluid lies in that box: x and y inside the interior, z from dp/2 to below fluid.depth,
  which is at most tank.height (1 + 1e-9) (derivation.derive), so with an open top its top
  row is at most the walls' (the same expression (j + 1/2) dp, j below the same count:
  the height is a whole number n of dp within 1e-9 n, and the count's 1e-9 dp
  tolerance absorbs the 1e-9 excess for n below 10^8).
* An obstacle (geometry3d.obstacle_box_walls): its shell keeps every point within
  wall_layers of a liquid face, so the eight corners of its lattice; the box lemma
  applies to it alone. (It may reach beyond the walls' hull: a cylinder admits an
  obstacle in a corner of the circle's bounding square.)
* Circular tank: the outermost ring (radius R + (layers - 1/2) dp) is the convex hull of
  the walls; the inner rings and the fluid (within R - dp/2) lie at least m ~ dp
  inside its polygon (the polygon's inradius falls short of the ring's radius by
  r (1 - cos(pi / n)) ~ dp^2 / (8 r)), so each is at least m nearer to any point than
  the farthest ring particle and m inside its per-axis extremes, where round-off is
  ~1e-16 of the distance.
* Cylinder: the side wall repeats the 2-D rings on every y slice, so for a fixed (x, z)
  the farthest slice from any p is the first or the last (the box lemma along y); the
  end plates repeat one (x, z) lattice on `layers` planes each side, the outermost
  farthest, and a plate's row (constant z) is farthest at one of its two ends. Taken:
  the outermost ring on the first and the last slice, and both ends of every row of the
  two outermost plates (the plates reach R + layers dp, beyond the ring, but their
  square lattice can fall short of the ring between rows, so both are kept). The fluid
  and the inner rings lie ~dp inside, as in 2-D.

tests/test_hull.py compares them with all particles for every case file at three
spacings, the edge cases of tests/test_counting.py, and pivots inside and outside the
tank.
"""
from __future__ import annotations

import itertools

import numpy as np

from .derivation import lattice_extent
from .schema import Case, CaseError
from .counting import kept_from_axis, obstacle_lattice
from .geometry import _TOL, _centres, _count, _offsets, wall_ring
from .geometry3d import _AXES, _whole, lattice_points


def extreme_points(case: Case) -> np.ndarray:
    """(k, D) float64 exact initial positions containing the per-axis extremes of all
    initial particles and, for any point, the farthest of them (module docstring).
    CaseError "tank: ..." where the geometry would refuse the tank."""
    tk = case.tank
    try:
        if tk.shape == "rectangular":
            points = [rectangle_corners(case)]
        elif tk.shape == "box":
            points = [box_corners(case)]
        elif tk.shape == "circular":
            points = [outer_ring(case)]
        else:
            points = [cylinder_rim(case)]
        points += [obstacle_corners(case, ob) for ob in case.obstacles]
    except ValueError as e:
        raise CaseError(f"tank: {e}") from None
    return np.ascontiguousarray(np.concatenate(points), dtype=np.float64)


def _corners(*axes):
    """Every combination of one value per axis, (2^D, D): the corners of a box lattice."""
    return np.array(list(itertools.product(*axes)), dtype=np.float64)


def rectangle_corners(case: Case) -> np.ndarray:
    """The 4 corners of geometry.rectangular_tank_walls (as case_setup.tank_geometry
    calls it): the outer layer of the corner blocks, or with an open top the top row of
    the side walls' outer layers."""
    tk, dp = case.tank, case.particles.dp
    length, height = lattice_extent(case)
    x_left, x_right = float(tk.x_left), float(tk.x_left + length)
    z_bottom, z_top = 0.0, float(height)
    off = _offsets(tk.wall_layers, dp)
    if tk.closed_top:
        top = z_top + off[-1]
    else:
        zs = _centres(z_bottom, z_top - z_bottom, dp)
        # (no side row: the bottom blocks' inner row is the top one)
        top = zs[-1] if len(zs) else z_bottom - off[0]
    return _corners((x_left - off[-1], x_right + off[-1]), (z_bottom - off[-1], top))


def box_corners(case: Case) -> np.ndarray:
    """The 8 corners of geometry3d.box_tank_walls: lattice indices -layers and
    n + layers - 1 along x and y; along z, -layers and the top plane (n + layers - 1, or
    n - 1 with an open top, the side walls' top plane)."""
    tk, dp, nl = case.tank, case.particles.dp, case.tank.wall_layers
    length, breadth, height = lattice_extent(case)
    lo = np.array([tk.x_left, tk.y_front, 0.0], dtype=np.float64)
    hi = np.array([tk.x_left + length, tk.y_front + breadth, height], dtype=np.float64)
    n = [_whole(f"tank {_AXES[d]}", hi[d] - lo[d], dp) for d in range(3)]
    top = n[2] + nl if tk.closed_top else n[2]
    idx = _corners((-nl, n[0] + nl - 1), (-nl, n[1] + nl - 1), (-nl, top - 1))
    return lattice_points(lo, idx.astype(np.int64), dp)


def outer_ring(case: Case) -> np.ndarray:
    """The outermost ring of geometry.circular_tank_walls."""
    tk = case.tank
    cx, cz = (float(v) for v in tk.centre)
    return wall_ring(cx, cz, float(tk.radius), case.particles.dp, tk.wall_layers - 1)[0]


def cylinder_rim(case: Case) -> np.ndarray:
    """Of geometry3d.cylinder_tank_walls: the outermost ring on the first and the last y
    slice of the side wall, and the two ends of every row of the outermost end plates
    (each side)."""
    tk, dp, nl = case.tank, case.particles.dp, case.tank.wall_layers
    cx, cz = (float(v) for v in tk.centre)
    radius = float(tk.radius)
    (breadth,) = lattice_extent(case)
    y0, y1 = float(tk.y_front), float(tk.y_front + breadth)
    ny = _whole("cylinder length (y1 - y0)", y1 - y0, dp)
    ring = wall_ring(cx, cz, radius, dp, nl - 1)[0]
    side = [np.column_stack([ring[:, 0], np.full(len(ring), y), ring[:, 1]])
            for y in lattice_points(y0, np.array([0, ny - 1]), dp)]
    # the plates' (x, z) lattice: offsets +-half about the axis within r_out (+ 1e-9 dp),
    # row |oz| = half[j] holding |ox| = half[:kept[j]] (counting.end_plate_count's rule)
    r_out = radius + nl * dp
    half = _offsets(_count(r_out, dp), dp)
    kept = kept_from_axis(half, half, r_out + _TOL * dp)
    rows = np.flatnonzero(kept > 0)
    end = half[kept[rows] - 1]
    ox = np.concatenate([-end, end, -end, end])
    oz = np.concatenate([-half[rows], -half[rows], half[rows], half[rows]])
    off = _offsets(nl, dp)
    plates = [np.column_stack([cx + ox, np.full(len(ox), y), cz + oz])
              for y in (y0 - off[-1], y1 + off[-1])]
    return np.concatenate(side + plates)


def obstacle_corners(case: Case, ob) -> np.ndarray:
    """The 8 corners of the lattice of geometry3d.obstacle_box_walls (its shell keeps
    them: each lies on a liquid face)."""
    n, lo, _, _ = obstacle_lattice(case, ob)
    idx = _corners(*((0, k - 1) for k in n))
    return lattice_points(lo, idx.astype(np.int64), case.particles.dp)
