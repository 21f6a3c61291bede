"""Particle generation for 3-D tanks, in the TANK frame (x along the tank, y across
its breadth, z up).

Units: metres, seconds, kilograms (SI); angles in radians.

As in 2-D, every particle stands for one dp x dp x dp lattice cell, so a
particle centre sits half a spacing away from the physical surface it lines
and lattices are start + (i + 1/2) dp.  Points are (n, 3) arrays of
(x, y, z); every function returns contiguous float64 arrays and bad
parameters raise ``ValueError`` naming the offending quantity.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from parsph.geometry import (_TOL, _centres, _count, _finite, _layers, _offsets, _ordered,
                             _positive, circular_tank_walls, fill_circle)

__all__ = [
    "box_tank_walls", "cylinder_tank_walls", "obstacle_box_walls", "fill_box",
    "fill_cylinder", "remove_inside", "whole_count",
    "box_mode_omega", "box_mode_velocity",
]

# Relative tolerance for "this dimension is a whole number of dp".
_WHOLE_TOL = 1e-6
_AXES = ("length (x)", "breadth (y)", "height (z)")


# --------------------------------------------------------------------------- #
# helpers
# --------------------------------------------------------------------------- #
def _box(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """Validate two corner triples lo < hi (component-wise)."""
    out = []
    for name, v in (("lo", lo), ("hi", hi)):
        a = np.asarray(v, dtype=np.float64)
        if a.shape != (3,):
            raise ValueError(f"{name} must have 3 components (x, y, z), got shape {a.shape}")
        out.append(a)
    for d in range(3):
        _ordered(f"lo[{d}]", out[0][d], f"hi[{d}]", out[1][d])
    return out[0], out[1]


def _points(name: str, pos) -> np.ndarray:
    p = np.asarray(pos, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {p.shape}")
    return p


def _whole(name: str, length: float, dp: float) -> int:
    """Number of spacings in ``length``; ValueError unless it is whole (1e-6 relative)."""
    ratio = length / dp
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > _WHOLE_TOL * ratio:
        raise ValueError(f"{name} must be a whole number of dp (so that edges and corners "
                         f"have no holes), got {name} / dp = {ratio!r}")
    return n


def whole_count(length: float, dp: float) -> int:
    """The nearest whole number of spacings dp in ``length``, at least 1, an exact half
    going to the even count (Python's round): the rule that rounds tank dimensions
    (parsph.derivation.lattice_extent) and obstacles."""
    return max(1, round(length / dp))


def lattice_points(start, idx, dp):
    """start + (idx + 1/2) dp: the lattice points of integer indices ``idx`` (an (n, 3)
    array against a start (3,), or indices along one axis against a scalar start), as
    every wall lattice of this module places them, and parsph.hull its corners."""
    return start + (np.asarray(idx) + 0.5) * dp


def _grid3(xs, ys, zs) -> np.ndarray:
    """All (x, y, z) triples, z slowest, then y, x fastest, as an (n, 3) array."""
    Z, Y, X = np.meshgrid(zs, ys, xs, indexing="ij")
    return np.ascontiguousarray(np.column_stack([X.ravel(), Y.ravel(), Z.ravel()]),
                                dtype=np.float64)


def _unit(d: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(d / np.linalg.norm(d, axis=1)[:, None], dtype=np.float64)


# --------------------------------------------------------------------------- #
# walls
# --------------------------------------------------------------------------- #
def box_tank_walls(lo, hi, dp, layers, closed_top=True):
    """Dummy wall particles around the interior box [lo, hi] of a box tank.

    lo = (x0, y0, z0), hi = (x1, y1, z1) are the interior (liquid-side) wall
    surfaces (m); each interior dimension must be a whole number of dp
    (1e-6 relative) so that the wall lattice runs without holes or overlaps
    through every edge and corner.  ``layers`` (integer >= 1) wall layers.
    The particles are every point lo + (i + 1/2) dp (i integer, negative
    below the low faces) inside [lo - layers dp, hi + layers dp] but outside
    the interior box: layer k lies (k + 1/2) dp outside its wall and the edge
    and corner blocks continue the same lattice.  closed_top=False drops the
    lid: the side walls stop at z1 (no particle with z > z1).

    Returns pos (n, 3), ordered z slowest, then y, x fastest, and normal
    (n, 3), unit vectors into the liquid (clamp(X) - X) / |clamp(X) - X|,
    clamp being the projection onto the closed interior box (face normal
    beside a face, diagonal in the edge and corner blocks).
    """
    return concatenate_blocks(box_wall_blocks(lo, hi, dp, layers, closed_top))


def box_wall_plan(lo, hi, dp, layers, closed_top=True):
    """The lattice of ``box_tank_walls``, (lo, hi, n, layers, top): the points
    lattice_points(lo, (i, j, k), dp) with -layers <= i < n[0] + layers, -layers <= j <
    n[1] + layers and -layers <= k < top, less the interior hole 0 <= i < n[0], 0 <= j <
    n[1] on the planes 0 <= k < n[2] (n the interior's whole number of dp per axis; top =
    n[2] + layers, or n[2] with an open top). Parameters checked as there."""
    lo, hi = _box(lo, hi)
    dp = _positive("dp", dp)
    nl = _layers(layers)
    n = [_whole(f"tank {_AXES[d]}", hi[d] - lo[d], dp) for d in range(3)]
    return lo, hi, n, nl, (n[2] + nl if closed_top else n[2])


def box_wall_blocks(lo, hi, dp, layers, closed_top=True):
    """The particles of ``box_tank_walls`` plane by plane (z index from -layers up): a
    list of (count, build), build() giving that plane's (pos, normal), so that a part of
    the walls is made without the rest (parsph.lattice); the planes concatenated are
    ``box_tank_walls``."""
    lo, hi, n, nl, top = box_wall_plan(lo, hi, dp, layers, closed_top)
    dp = float(dp)

    J, I = np.meshgrid(np.arange(-nl, n[1] + nl), np.arange(-nl, n[0] + nl), indexing="ij")
    plane = np.column_stack([I.ravel(), J.ravel()])                 # y slowest, x fastest
    hole = (plane[:, 0] >= 0) & (plane[:, 0] < n[0]) & (plane[:, 1] >= 0) & (plane[:, 1] < n[1])
    ring = plane[~hole]

    def build(ij, k):
        pos = np.ascontiguousarray(
            lattice_points(lo, np.column_stack([ij, np.full(len(ij), k)]), dp),
            dtype=np.float64)
        return pos, _unit(np.clip(pos, lo, hi) - pos)

    blocks = []
    for k in range(-nl, top):
        ij = ring if 0 <= k < n[2] else plane
        blocks.append((len(ij), functools.partial(build, ij, k)))
    return blocks


def concatenate_blocks(blocks):
    """(pos, normal) of all the (count, build) blocks of a wall, in order."""
    parts = [build() for _, build in blocks]
    return (np.ascontiguousarray(np.concatenate([p for p, _ in parts]), dtype=np.float64),
            np.ascontiguousarray(np.concatenate([nrm for _, nrm in parts]), dtype=np.float64))


def cylinder_tank_walls(centre_x, centre_z, radius, y0, y1, dp, layers):
    """Dummy wall particles of a horizontal cylindrical tank (axis parallel to y).

    The liquid region is |(x, z) - (centre_x, centre_z)| <= radius,
    y0 <= y <= y1; (y1 - y0) must be a whole number of dp (1e-6 relative).
    Side wall: the rings of the 2-D ``circular_tank_walls`` (ring k at radius
    radius + (k + 1/2) dp, interleaved from layer to layer) repeated on every
    slice y = y0 + (j + 1/2) dp < y1.
    End walls: ``layers`` flat plates at y = y0 - (k + 1/2) dp and
    y = y1 + (k + 1/2) dp, each a square (x, z) lattice symmetric about the
    axis (centre ± (i + 1/2) dp) holding every point within
    radius + layers dp of the axis, so the plates also close the ring where
    the side wall meets the end wall.

    Returns pos, normal (n, 3) float64: side wall first (slice by slice,
    each slice ordered as in 2-D), then the y0 plates, then the y1 plates.
    Normals are unit vectors towards the nearest point of the (closed) liquid
    region: towards the axis on the side wall (y component 0), ±y into the
    liquid on the end plates inside the radius, diagonal beyond it.
    """
    return concatenate_blocks(cylinder_wall_blocks(centre_x, centre_z, radius, y0, y1, dp,
                                                   layers))


class CylinderWallPlan(NamedTuple):
    """The lattice of ``cylinder_tank_walls``: the (x, z) rings of circular_tank_walls
    (ring_pos, ring_nrm, (m, 2)) on every side slice y in side_ys, and the end plates'
    (x, z) points (plate_x, plate_z) on every plate y in plate_ys (the y0 side, then the
    y1 side); the checked parameters beside them."""
    cx: float
    cz: float
    radius: float
    y0: float
    y1: float
    ring_pos: np.ndarray
    ring_nrm: np.ndarray
    side_ys: np.ndarray
    plate_x: np.ndarray
    plate_z: np.ndarray
    plate_ys: np.ndarray


def cylinder_wall_plan(centre_x, centre_z, radius, y0, y1, dp, layers) -> CylinderWallPlan:
    """The CylinderWallPlan of ``cylinder_tank_walls`` (parameters checked as there)."""
    cx, cz = _finite("centre_x", centre_x), _finite("centre_z", centre_z)
    radius = _positive("radius", radius)
    y0, y1 = _ordered("y0", y0, "y1", y1)
    dp = _positive("dp", dp)
    nl = _layers(layers)
    ny = _whole("cylinder length (y1 - y0)", y1 - y0, dp)
    ring_pos, ring_nrm = circular_tank_walls(cx, cz, radius, dp, nl)
    r_out = radius + nl * dp
    half = _offsets(_count(r_out, dp), dp)
    offs = np.concatenate([-half[::-1], half])
    OZ, OX = np.meshgrid(offs, offs, indexing="ij")
    keep = np.hypot(OX, OZ).ravel() <= r_out + _TOL * dp
    off = _offsets(nl, dp)
    return CylinderWallPlan(cx, cz, radius, y0, y1, ring_pos, ring_nrm,
                            lattice_points(y0, np.arange(ny), dp),
                            cx + OX.ravel()[keep], cz + OZ.ravel()[keep],
                            np.concatenate([y0 - off, y1 + off]))


def cylinder_wall_blocks(centre_x, centre_z, radius, y0, y1, dp, layers):
    """The particles of ``cylinder_tank_walls`` as (count, build) blocks (build() gives
    the block's (pos, normal)): the side wall slice by slice, then the plates one by one;
    concatenated, ``cylinder_tank_walls``."""
    p = cylinder_wall_plan(centre_x, centre_z, radius, y0, y1, dp, layers)
    cx, cz, radius, y0, y1 = p.cx, p.cz, p.radius, p.y0, p.y1
    ring_pos, ring_nrm, px, pz = p.ring_pos, p.ring_nrm, p.plate_x, p.plate_z
    m = len(ring_pos)

    def side(y):
        pos = np.column_stack([ring_pos[:, 0], np.full(m, y), ring_pos[:, 1]])
        nrm = np.column_stack([ring_nrm[:, 0], np.zeros(m), ring_nrm[:, 1]])
        return np.ascontiguousarray(pos), np.ascontiguousarray(nrm)

    def plate(y):
        pos = np.ascontiguousarray(np.column_stack([px, np.full(len(px), y), pz]))
        # clamp-projection onto the closed cylinder
        r = np.hypot(pos[:, 0] - cx, pos[:, 2] - cz)
        s = np.minimum(1.0, radius / r)
        clamped = np.column_stack([cx + (pos[:, 0] - cx) * s, np.clip(pos[:, 1], y0, y1),
                                   cz + (pos[:, 2] - cz) * s])
        return pos, _unit(clamped - pos)

    return ([(m, functools.partial(side, y)) for y in p.side_ys]
            + [(len(px), functools.partial(plate, y)) for y in p.plate_ys])


def obstacle_lattice_box(lo, hi, dp, resting):
    """(n, rep_lo, rep_hi) of an obstacle box [lo, hi] on the lattice of spacing dp:
    particles per axis (whole_count) and the box they represent, centred in the given one
    along an axis that is not a whole number of dp, except that an obstacle resting on
    the floor keeps its bottom there. (One rule for the geometry and parsph.counting.)"""
    n, start = [], np.empty(3)
    for d in range(3):
        length = hi[d] - lo[d]
        nd = whole_count(length, dp)
        whole = abs(length / dp - nd) <= _WHOLE_TOL * (length / dp)
        start[d] = lo[d] if (whole or (d == 2 and resting)) else \
            0.5 * (lo[d] + hi[d]) - 0.5 * nd * dp
        n.append(nd)
    return n, start.copy(), start + np.asarray(n) * dp


def obstacle_core(n, layers, resting):
    """[(start, stop)] per axis of the lattice indices of an obstacle of n points per axis
    that ``obstacle_box_walls`` leaves out (a thick obstacle is a hollow shell): those
    deeper than `layers` below every liquid face, layers <= i < n - layers along x and y
    and along z too, or 0 <= k < n[2] - layers for an obstacle resting on the floor (no
    liquid face below). An empty range on any axis: no core."""
    return [(layers, n[0] - layers), (layers, n[1] - layers),
            (0 if resting else layers, n[2] - layers)]


def obstacle_box_walls(lo, hi, dp, layers, floor_z=None):
    """Wall particles of a rectangular obstacle [lo, hi] standing inside a tank.

    The lattice is start + (i + 1/2) dp in each dimension, so the obstacle's
    faces lie half a spacing outside its outer particles.  A dimension that
    is a whole number of dp (1e-6 relative) keeps start = lo exactly.
    Otherwise the number of particles across it is rounded to the nearest
    whole number (halves up, at least 1) and the lattice is centred in
    [lo, hi]; the box actually represented, start .. start + n dp, is
    returned.  If ``floor_z`` is given and equals lo[2] (within 1e-9 dp) the
    obstacle rests on the tank floor: its bottom face touches no liquid, and
    when z is rounded the bottom stays on the floor (only the top moves).
    floor_z above lo[2] (obstacle through the floor) is an error.
    Only the particles within ``layers`` dp of a liquid face are generated:
    a thick obstacle is a hollow shell ``layers`` particles thick.

    Returns pos (n, 3) (z slowest, x fastest), normal (n, 3), and the
    represented box represented_lo, represented_hi (3,).  The normal points
    out of the obstacle into the liquid: the outward normal of the nearest
    liquid face, or where several are equally near (1e-9 dp) the normalised
    sum of theirs (diagonal at edges and corners).  If that sum vanishes
    (one particle thick: opposite faces equally near) the first nearest face
    in the order -x, +x, -y, +y, -z, +z is used.
    """
    blocks, rep_lo, rep_hi = obstacle_wall_blocks(lo, hi, dp, layers, floor_z)
    return (*concatenate_blocks(blocks), rep_lo, rep_hi)


def obstacle_wall_blocks(lo, hi, dp, layers, floor_z=None):
    """(blocks, represented_lo, represented_hi) of ``obstacle_box_walls``: its particles
    as (count, build) blocks, one z layer of the obstacle's lattice each (build() gives
    the layer's (pos, normal)); concatenated, ``obstacle_box_walls``."""
    lo, hi = _box(lo, hi)
    dp = _positive("dp", dp)
    nl = _layers(layers)
    resting = False
    if floor_z is not None:
        fz = _finite("floor_z", floor_z)
        if fz > lo[2] + _TOL * dp:
            raise ValueError(f"floor_z must be <= lo[2] (obstacle bottom), got "
                             f"floor_z={fz}, lo[2]={lo[2]}")
        resting = abs(fz - lo[2]) <= _TOL * dp
    n, rep_lo, rep_hi = obstacle_lattice_box(lo, hi, dp, resting)
    J, I = np.meshgrid(np.arange(n[1]), np.arange(n[0]), indexing="ij")
    plane = np.column_stack([I.ravel(), J.ravel()])        # y slowest, x fastest
    outward = []
    for d in range(3):
        for sign in (-1, 1):
            if not (d == 2 and sign < 0 and resting):
                e = np.zeros(3)
                e[d] = sign
                outward.append(e)
    outward = np.asarray(outward)

    def build(k):
        idx = np.column_stack([plane, np.full(len(plane), k)])
        faces = []                            # depth (in particles) below each liquid face
        for d in range(3):
            for sign in (-1, 1):
                if not (d == 2 and sign < 0 and resting):
                    faces.append(idx[:, d] if sign < 0 else n[d] - 1 - idx[:, d])
        depth = np.stack(faces)               # (faces, points), integers
        dmin = depth.min(axis=0)
        keep = dmin < nl
        nearest = (depth[:, keep] == dmin[keep]).astype(np.float64)
        s = nearest.T @ outward
        flat = np.linalg.norm(s, axis=1) < 0.5    # components are integers
        s[flat] = outward[np.argmax(nearest[:, flat], axis=0)]
        pos = np.ascontiguousarray(lattice_points(rep_lo, idx[keep], dp), dtype=np.float64)
        return pos, _unit(s)

    (i0, i1), (j0, j1), (k0, k1) = obstacle_core(n, nl, resting)
    core = max(0, i1 - i0) * max(0, j1 - j0)
    blocks = []
    for k in range(n[2]):
        blocks.append((n[0] * n[1] - (core if k0 <= k < k1 else 0),
                       functools.partial(build, k)))
    return blocks, rep_lo, rep_hi


# --------------------------------------------------------------------------- #
# fluid
# --------------------------------------------------------------------------- #
def fill_box(lo, hi, dp):
    """Fluid lattice lo + (i + 1/2) dp with every coordinate strictly below hi.

    Same cut-off as the 2-D ``fill_rectangle`` (centres below hi - 1e-9 dp,
    so round-off in (hi - lo) / dp never adds or drops a plane).  Returns
    (n, 3) float64 ordered z slowest, then y, x fastest.
    """
    lo, hi = _box(lo, hi)
    dp = _positive("dp", dp)
    return _grid3(*(_centres(lo[d], hi[d] - lo[d], dp) for d in range(3)))


def fill_cylinder(centre_x, centre_z, radius, y0, y1, dp, z_fill):
    """Fluid in a horizontal cylinder (axis parallel to y) filled up to z_fill.

    The 2-D ``fill_circle`` (x, z) lattice (symmetric about the axis, cells
    resting on the lowest point, centres within radius - dp/2, z < z_fill)
    repeated on every slice y = y0 + (j + 1/2) dp < y1.  Returns (n, 3)
    float64, slice by slice (y slowest); possibly empty.
    """
    y0, y1 = _ordered("y0", y0, "y1", y1)
    dp = _positive("dp", dp)
    disc = fill_circle(centre_x, centre_z, radius, dp, z_fill)
    ys = _centres(y0, y1 - y0, dp)
    pos = np.column_stack([np.tile(disc[:, 0], len(ys)), np.repeat(ys, len(disc)),
                           np.tile(disc[:, 1], len(ys))])
    return np.ascontiguousarray(pos, dtype=np.float64)


def remove_inside(points, lo, hi, margin):
    """The points (n, 3) not strictly inside the open box (lo - margin, hi + margin).

    Used to carve an obstacle out of the fluid lattice.  Rule: pass the
    represented obstacle box and margin = dp/2 - 1e-9 dp.  A fluid particle
    is then kept exactly when its dp-cube does not overlap the obstacle
    (its centre is at least dp/2 from the box in some coordinate).  With an
    obstacle whose faces lie on cell faces of the fluid lattice the kept
    fluid cells touch the obstacle faces (centres dp/2 away, a spacing dp
    from the obstacle's outer particles); otherwise the empty slab between
    the obstacle face and the nearest fluid cell is thinner than dp.
    ``margin`` must be >= 0.  Returns a contiguous float64 copy, in order.
    """
    p = _points("points", points)
    lo, hi = _box(lo, hi)
    margin = _finite("margin", margin)
    if margin < 0.0:
        raise ValueError(f"margin must be >= 0, got {margin}")
    inside = np.all((p > lo - margin) & (p < hi + margin), axis=1)
    return np.ascontiguousarray(p[~inside], dtype=np.float64)


# --------------------------------------------------------------------------- #
# standing wave in a box (linear theory)
# --------------------------------------------------------------------------- #
def _mode_index(name: str, value) -> int:
    try:
        i = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an integer >= 0, got {value!r}") from None
    if i != value or i < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    return i


def _mode_k(length, breadth, m, n):
    length = _positive("length", length)
    breadth = _positive("breadth", breadth)
    m, n = _mode_index("m", m), _mode_index("n", n)
    if m == 0 and n == 0:
        raise ValueError("mode (m, n) = (0, 0) is no wave: m or n must be >= 1")
    kx, ky = m * math.pi / length, n * math.pi / breadth
    return kx, ky, math.hypot(kx, ky)


def box_mode_omega(length, breadth, depth, g, m, n):
    """Angular frequency (rad/s) of the linear standing mode (m, n) of a box tank.

    Tank x in [0, length], y in [0, breadth], still depth H = ``depth``;
    kx = m pi / length, ky = n pi / breadth, k = sqrt(kx^2 + ky^2) and
    omega = sqrt(g k tanh(k H)) with g = |gravity| (m/s^2).  m, n >= 0
    are integers, not both zero.
    """
    _, _, k = _mode_k(length, breadth, m, n)
    depth, g = _positive("depth", depth), _positive("g", g)
    return math.sqrt(g * k * math.tanh(k * depth))


def box_mode_velocity(pos, length, breadth, depth, epsilon, g, m, n):
    """Velocity (m/s) of the standing mode (m, n) at an instant of zero surface elevation.

    Bottom at z = 0, still surface at z = H = ``depth``.  From the potential
    phi = -(K / k) cos(kx x) cos(ky y) cosh(k z), u = grad phi:

        u =  K (kx / k) sin(kx x) cos(ky y) cosh(k z)
        v =  K (ky / k) cos(kx x) sin(ky y) cosh(k z)
        w = -K          cos(kx x) cos(ky y) sinh(k z)

    with K = epsilon g H k / (2 omega cosh kH) (kx, ky, k, omega as in
    ``box_mode_omega``).  The field is divergence-free (phi is harmonic),
    has no normal velocity on x = 0, length, y = 0, breadth and z = 0, and
    in linear theory the surface then moves as
    eta = -(epsilon H / 2) cos(kx x) cos(ky y) sin(omega t).  Mode (2, 0)
    is the 2-D ``standing_wave_velocity`` (wavelength = tank length).
    ``pos`` is (n, 3); returns (n, 3) float64.
    """
    kx, ky, k = _mode_k(length, breadth, m, n)
    omega = box_mode_omega(length, breadth, depth, g, m, n)
    depth, g, epsilon = float(depth), float(g), _finite("epsilon", epsilon)
    p = _points("pos", pos)
    K = epsilon * g * depth * k / (2.0 * omega * math.cosh(k * depth))
    cx, sx = np.cos(kx * p[:, 0]), np.sin(kx * p[:, 0])
    cy, sy = np.cos(ky * p[:, 1]), np.sin(ky * p[:, 1])
    ch, sh = np.cosh(k * p[:, 2]), np.sinh(k * p[:, 2])
    vel = np.empty_like(p)
    vel[:, 0] = K * (kx / k) * sx * cy * ch
    vel[:, 1] = K * (ky / k) * cx * sy * ch
    vel[:, 2] = -K * cx * cy * sh
    return vel
