"""The census of the initial particles per cell of the grid, by lattice arithmetic.

What the MPI decomposition cuts from at t = 0 (parsph.parallel.decomposition: bisect
reads the work per layer, layout_counts sums particles over boxes of cells) is how many
particles, and how many work units, each cell of the global grid holds when the motion
has placed them: the cell of tank-frame point X is grid.cell_coords(motion.place(X, 0)).
`streaming_census` finds it by building the particles block by block (parsph.lattice)
and binning them: O(N) time. `lattice_census` counts it without building them: in 3-D in
O(N^(2/3)) (the z rows of the fill times its x cells, a cylinder's end plate), in 2-D in
O(rows x x cells), of the order of the grid's cells.

Why per-axis arithmetic is exact. When the frame at t = 0 has R exactly the identity
(RigidMotion.frame: the angles' cosines 1 and sines 0, checked entry by entry),
kernels.rigid.place_rows computes component d, with e_j = fl(X_j - p_j) and
q = fl(p + s) (the frame's shift), as

    x_d = fl(fl(R_d0 e_0 + R_d1 e_1 [+ R_d2 e_2]) + q_d) = fl(e_d + q_d)

(1 e_d is e_d exactly; a product with an exact 0 is a signed zero, and adding one
changes no nonzero value, nor a zero's value), so x_d depends on X_d alone, whatever the
pivot p and the translation s; and the cell floor(fl(fl(x_d - o_d) / cell)), clipped to
the grid, is a non-decreasing function of X_d (every rounded operation is monotone). The
cell of a point is then the tuple of per-axis cells
of its coordinates, each found by placing a column of those coordinates through the
same place_rows and cell_coords (the same bits: a point on a cell boundary falls in the
same cell). The particles are unions of lattice products, so the census is a short sum
of outer products of per-axis (or per (x, z)-plane) cell histograms:

* the fluid fill (counting.fluid_lattice): rows of constant (y, z), row k holding the
  x lattice points xs[first[k]:stop[k]]. With c(i) the cell of xs[i] (non-decreasing in
  i) and b(c) = the first i with c(i) >= c (searchsorted), row k puts
  max(0, min(stop[k], b(c + 1)) - max(first[k], b(c))) points in x cell c; summed over
  the rows of each z cell that is the fill's (x, z) histogram F, the same on every y
  slice, so the fluid is F (x) h_y (h_y the cell histogram of the slices' y). The
  obstacles' carving (counting.carved_ranges: pieces of rows z0..z1 on slices y0..y1
  losing the x indices of merged ranges) is subtracted the same way, range by range.
  In 2-D F alone (no y).
* a box tank's walls (geometry3d.box_wall_plan): the full lattice product of index
  ranges [-L, n + L) on x and y over every plane, less the interior hole [0, n_x) x
  [0, n_y) on the planes 0 <= k < n_z: two outer products of three histograms.
* a cylinder's walls (geometry3d.cylinder_wall_plan): the rings' (x, z) points, binned
  once, on every side slice; the end plates' (x, z) points, binned once, on every plate.
* an obstacle (counting.obstacle_lattice, geometry3d.obstacle_core): its whole n_x x
  n_y x n_z lattice less its hollow core, both lattice products.
* the 2-D tanks' walls (O(N^(1/2)) particles, one block) are binned as built.

Each coordinate is the geometry's own float: counting's lattices, the geometry plans'
arrays, and lattice_points(start, index, dp) along one axis, whose per-element
operations are those of the blocks' (n, 3) indices. Any other frame at t = 0 (a
rotation already under way) falls back to streaming_census.

Memory. A FactoredCensus holds its histograms, each twice (the values and their summed
table, int64, 16 bytes a cell of the histogram): a 1-D one the cells along its axis, an
(x, z) one the cells its points span in that plane. For SPHERIC Test 2 at dp = 0.5 mm
(5.6e9 particles, 2049 x 640 x 640 occupied cells) that is 4.5 MB, where a dense census
of the occupied box (particles and work, int64: 16 bytes a cell) would take 13.4 GB and
the summed tables of layout_counts as much again. streaming_census (the fall-back)
takes that dense box and one block's bincount while it adds it
(STREAMING_BYTES_PER_CELL with the tables).
"""
from __future__ import annotations

import itertools
from functools import cached_property

import numpy as np

from .schema import Case, CaseError
from .counting import carved_ranges, fluid_lattice, obstacle_lattice
from .geometry3d import box_wall_plan, cylinder_wall_plan, lattice_points, obstacle_core
from .hull import extreme_points
from .lattice import initial_lattice, tank_wall_args, wall_blocks
from .neighbors import CellGrid
from .parallel.decomposition import PARTICLE_WORK, CellCensus
from .rigid_motion import RigidMotion

#: bytes per cell of the census box that streaming_census and layout_counts take with
#: it: particles and work (int64), one block's bincount and the work it adds, and the
#: two summed tables of layout_counts
STREAMING_BYTES_PER_CELL = 6 * 8


def census_box(case: Case, grid: CellGrid, motion: RigidMotion):
    """(lo, hi) of the box of cells that holds every initial particle at t = 0: the cells
    of the placed corners of the particles' tank-frame bounding box (hull.extreme_points),
    a cell more each way (the placed box's corners bound the placed particles up to
    round-off), clipped to the grid."""
    points = extreme_points(case)
    corners = np.array(list(itertools.product(*zip(points.min(axis=0), points.max(axis=0)))))
    cells = np.stack(grid.cell_coords(motion.place(corners, 0.0)[0]))
    lo = np.maximum(cells.min(axis=1) - 1, 0)
    hi = np.minimum(cells.max(axis=1) + 2, np.asarray(grid.counts))
    return lo, hi


def _check_inside(lo, hi, box_lo, box_hi):
    if np.any(np.asarray(lo) < box_lo) or np.any(np.asarray(hi) > box_hi):
        raise RuntimeError("census: a particle outside the box of its tank's corners")


def streaming_census(case: Case, grid: CellGrid, motion: RigidMotion, lattice=None):
    """CellCensus (parallel.decomposition) of the particles at t = 0, world frame, by
    building them block by block (parsph.lattice) and binning their cells: O(N) time,
    memory for the census box (module docstring) and one block, not for the particles.
    Any frame; the reference lattice_census is held against."""
    lat = lattice or initial_lattice(case)
    lo, hi = census_box(case, grid, motion)
    shape = tuple(int(v) for v in hi - lo)
    size = int(np.prod(shape))
    particles = np.zeros(size, np.int64)
    work = np.zeros(size, np.int64)
    fluid_units, wall_units = PARTICLE_WORK[grid.dim]
    for blocks, units in ((lat.fluid, fluid_units), (lat.walls, wall_units)):
        for build in blocks.builds:
            coords = grid.cell_coords(motion.place(build()[0], 0.0)[0])
            if len(coords[0]):
                _check_inside([c.min() for c in coords], [c.max() + 1 for c in coords], lo, hi)
            counts = np.bincount(np.ravel_multi_index(
                tuple(c - a for c, a in zip(coords, lo)), shape), minlength=size)
            particles += counts
            work += units * counts
    return CellCensus(lo, particles.reshape(shape), work.reshape(shape))


def frame_is_identity(motion: RigidMotion) -> bool:
    """Whether the rotation of the frame at t = 0 is exactly the identity (every entry),
    so that a placed point's cell is a per-axis function of its coordinates (module
    docstring); the translation and the pivot may be anything."""
    R = motion.frame(0.0).R
    return bool(np.array_equal(R, np.eye(len(R))))


def census_bytes(case: Case, grid: CellGrid, motion: RigidMotion) -> int:
    """About the most memory lattice_census and the layout from it take: when the frame
    at t = 0 is the identity, its (x, z) histograms, taken as four over the census box's
    (x, z) face at 16 bytes a cell (the fill, its carving, a cylinder's rings and plates;
    the 1-D ones are far smaller); else streaming_census's dense box,
    STREAMING_BYTES_PER_CELL a cell."""
    lo, hi = census_box(case, grid, motion)
    if frame_is_identity(motion):
        return 4 * 16 * int(hi[0] - lo[0]) * int(hi[-1] - lo[-1])
    return STREAMING_BYTES_PER_CELL * int(np.prod(hi - lo))


# ----------------------------------------------------------------------------------
# the factored census
# ----------------------------------------------------------------------------------

class Factor:
    """Particles per cell over some axes of the grid (`axes`, ascending): `values`
    (int64, one dimension per axis) from cell `lo` on each of them, none beyond."""

    def __init__(self, axes, lo, values):
        self.axes = tuple(int(a) for a in axes)
        self.lo = tuple(int(v) for v in lo)
        self.values = np.ascontiguousarray(values, np.int64)
        self.shape = self.values.shape

    @cached_property
    def table(self):
        """The summed table: table[i, ...] = the sum of values below (i, ...) on every
        axis (one more entry per axis than values)."""
        table = np.zeros(tuple(n + 1 for n in self.shape), np.int64)
        table[tuple(slice(1, None) for _ in self.shape)] = self.values
        for axis in range(table.ndim):
            np.cumsum(table, axis=axis, out=table)
        return table

    @cached_property
    def _prefix(self):
        return self.table.tolist() if len(self.axes) == 1 else None

    def _range(self, lo, hi):
        """Per own axis, the local [a, b) of the grid box lo..hi (None if empty)."""
        out = []
        for axis, start, n in zip(self.axes, self.lo, self.shape):
            a = min(max(lo[axis] - start, 0), n)
            b = min(max(hi[axis] - start, 0), n)
            if b <= a:
                return None
            out.append((a, b))
        return out

    def box(self, lo, hi):
        """Sum over the cells of the grid box lo <= cell < hi (tuples of ints, every grid
        axis), by inclusion-exclusion over the summed table's 2^k corners."""
        ranges = self._range(lo, hi)
        if ranges is None:
            return 0
        if self._prefix is not None:
            (a, b), = ranges
            return self._prefix[b] - self._prefix[a]
        total = 0
        for corner in itertools.product(*((a, b) for a, b in ranges)):
            sign = (-1) ** sum(c == r[0] for c, r in zip(corner, ranges))
            total += sign * int(self.table[corner])
        return total

    def layers(self, lo, hi, axis):
        """Per layer lo[axis] <= l < hi[axis] along grid `axis` (one of self.axes), the
        sum over the cells of the box lo..hi in that layer (int64 array)."""
        out = np.zeros(hi[axis] - lo[axis], np.int64)
        ranges = self._range(lo, hi)
        if ranges is None:
            return out
        k = self.axes.index(axis)
        a, b = ranges[k]
        along = np.arange(a, b + 1)
        below = np.zeros(len(along), np.int64)
        others = [r for i, r in enumerate(ranges) if i != k]
        for corner in itertools.product(*others):
            sign = (-1) ** sum(c == r[0] for c, r in zip(corner, others))
            index = list(corner)
            index.insert(k, along)
            below += sign * self.table[tuple(index)]
        start = self.lo[k] + a - lo[axis]
        out[start:start + b - a] = np.diff(below)
        return out

    def broadcast(self, dim):
        """values with a length-1 dimension on every grid axis it does not span."""
        shape = [1] * dim
        for axis, n in zip(self.axes, self.shape):
            shape[axis] = n
        return self.values.reshape(shape)


class Term:
    """sign x (the outer product of `factors`, which span every grid axis once)
    particles, of `units` work units each."""

    def __init__(self, sign, units, factors):
        self.sign, self.units = int(sign), int(units)
        self.factors = tuple(factors)

    def box(self, lo, hi):
        """Particles of the term in the box lo..hi: the product of its factors' sums."""
        total = 1
        for f in self.factors:
            total *= f.box(lo, hi)
            if total == 0:
                break
        return self.sign * total


class _TermSums:
    """box(lo, hi) of a FactoredCensus's particles (weight 1) or work (the units)."""

    def __init__(self, terms, work):
        self.terms = [(t, t.units if work else 1) for t in terms]

    def box(self, lo, hi):
        lo, hi = tuple(int(v) for v in lo), tuple(int(v) for v in hi)
        return sum(w * t.box(lo, hi) for t, w in self.terms)


class FactoredCensus:
    """The census of parallel.decomposition's CellCensus as a sum of Terms: particles and
    work per cell without a dense array (module docstring), over the box of cells lo..hi
    that holds them. It answers what the decomposition asks of a census: layer_work
    (bisect) and box_sums (layout_counts); particles and work give the dense arrays over
    the box, as a CellCensus holds them (for tests and small cases: 8 bytes a cell each)."""

    def __init__(self, lo, hi, terms):
        self.lo = np.asarray(lo, np.int64)
        self.hi = np.asarray(hi, np.int64)
        self.terms = list(terms)
        dim = len(self.lo)
        for t in self.terms:
            if sorted(a for f in t.factors for a in f.axes) != list(range(dim)):
                raise ValueError("census term: its factors must span every axis once")
            for f in t.factors:
                _check_inside(f.lo, np.add(f.lo, f.shape), self.lo[list(f.axes)],
                         self.hi[list(f.axes)])

    def box_sums(self):
        """(particles, work) over boxes of cells (decomposition.layout_counts)."""
        return _TermSums(self.terms, False), _TermSums(self.terms, True)

    def layer_work(self, requests):
        """The `layer_work` of parallel.decomposition.bisect: for each request (lo, hi,
        axis), the work in the box per layer along axis: per term, the per-layer sums of
        the factor spanning axis times the other factors' box sums."""
        out = []
        for lo, hi, axis in requests:
            lo, hi, axis = tuple(int(v) for v in lo), tuple(int(v) for v in hi), int(axis)
            layers = np.zeros(hi[axis] - lo[axis], np.int64)
            for t in self.terms:
                rest, along = t.sign * t.units, None
                for f in t.factors:
                    if axis in f.axes:
                        along = f
                    else:
                        rest *= f.box(lo, hi)
                if rest:
                    layers += rest * along.layers(lo, hi, axis)
            out.append(layers)
        return out

    @cached_property
    def _dense(self):
        shape = tuple(int(v) for v in self.hi - self.lo)
        particles, work = np.zeros(shape, np.int64), np.zeros(shape, np.int64)
        for t in self.terms:
            block = t.sign
            at = [None] * len(shape)
            for f in t.factors:
                block = block * f.broadcast(len(shape))
                for axis, start, n in zip(f.axes, f.lo, f.shape):
                    at[axis] = slice(start - int(self.lo[axis]), start - int(self.lo[axis]) + n)
            particles[tuple(at)] += block
            work[tuple(at)] += t.units * block
        return particles, work

    @property
    def particles(self):
        return self._dense[0]

    @property
    def work(self):
        return self._dense[1]


# ----------------------------------------------------------------------------------
# histograms of lattice sets
# ----------------------------------------------------------------------------------

class _Cells:
    """The per-axis cells of tank-frame coordinates at t = 0 for a motion whose frame at
    t = 0 is the identity (module docstring): coordinates on some axes, the others any
    value (0), through motion.place and grid.cell_coords."""

    def __init__(self, grid: CellGrid, motion: RigidMotion):
        self.grid, self.motion = grid, motion

    def of(self, axes, columns):
        """Cell coordinates (int64 arrays) along each of `axes` of the points whose
        coordinates there are `columns` (one array per axis)."""
        X = np.zeros((len(columns[0]), self.grid.dim))
        for axis, values in zip(axes, columns):
            X[:, axis] = values
        coords = self.grid.cell_coords(self.motion.place(X, 0.0)[0])
        return [coords[axis] for axis in axes]

    def binned(self, axes, columns):
        """Factor of the points with these coordinates on `axes` (None if no point)."""
        if not len(columns[0]):
            return None
        coords = self.of(axes, columns)
        lo = [int(c.min()) for c in coords]
        shape = tuple(int(c.max()) - a + 1 for c, a in zip(coords, lo))
        flat = np.ravel_multi_index(tuple(c - a for c, a in zip(coords, lo)), shape)
        return Factor(axes, lo, np.bincount(flat, minlength=int(np.prod(shape)))
                      .reshape(shape))

    def rows(self, xs, zs, first, stop, axes):
        """Factor over the (x, z) axes `axes` of rows k at height zs[k] holding the
        ascending lattice xs[first[k]:stop[k]] (module docstring: per x cell c,
        min(stop, b(c + 1)) - max(first, b(c)) points), summed per z cell; None if
        empty. Work: O(rows x the x lattice's cells)."""
        keep = stop > first
        zs, first, stop = zs[keep], first[keep], stop[keep]
        if not len(zs):
            return None
        cx = self.of(axes[:1], [xs])[0]
        cz = self.of(axes[1:], [zs])[0]
        if np.any(np.diff(cx) < 0):
            raise RuntimeError("census: the x lattice's cells are not in order")
        x0 = int(cx.min())
        bounds = np.searchsorted(cx, np.arange(x0, int(cx.max()) + 2))
        z0 = int(cz.min())
        values = np.zeros((len(bounds) - 1, int(cz.max()) - z0 + 1), np.int64)
        # rows in chunks: the per-row table is rows x cells
        step = max(1, 2 ** 22 // len(bounds))
        for s in range(0, len(zs), step):
            f, e = first[s:s + step, None], stop[s:s + step, None]
            per = np.clip(np.minimum(e, bounds[1:]) - np.maximum(f, bounds[:-1]), 0, None)
            np.add.at(values.T, cz[s:s + step] - z0, per)
        return Factor(axes, (x0, z0), values)


def lattice_census(case: Case, grid: CellGrid, motion: RigidMotion, lattice=None):
    """The census of the particles at t = 0 (what streaming_census gives, cell for cell):
    a FactoredCensus by lattice arithmetic when the frame at t = 0 is the identity (module
    docstring), else streaming_census (`lattice`: its blocks, if made already). CaseError
    "tank: ..." where the geometry refuses the tank."""
    if not frame_is_identity(motion):
        return streaming_census(case, grid, motion, lattice)
    cells = _Cells(grid, motion)
    try:
        terms = _fluid_terms(case, cells) + _wall_terms(case, cells)
    except ValueError as e:
        raise CaseError(f"tank: {e}") from None
    return FactoredCensus(*census_box(case, grid, motion), terms)


def _term(sign, units, factors):
    return [] if any(f is None for f in factors) else [Term(sign, units, factors)]


def _fluid_terms(case: Case, cells: _Cells):
    """The fill (x, z) rows on every y slice, less the obstacles' carved ranges."""
    lat = fluid_lattice(case)
    units = PARTICLE_WORK[cells.grid.dim][0]
    if cells.grid.dim == 2:
        return _term(1, units, [cells.rows(lat.xs, lat.zs, lat.first, lat.stop, (0, 1))])
    terms = _term(1, units, [cells.rows(lat.xs, lat.zs, lat.first, lat.stop, (0, 2)),
                             cells.binned((1,), [lat.ys])])
    for z0, z1, y0, y1, ranges in carved_ranges(case, lat):
        first, stop = lat.first[z0:z1], lat.stop[z0:z1]
        rows = [(np.maximum(first, a), np.minimum(stop, b)) for a, b in ranges]
        if not rows:
            continue
        carved = cells.rows(lat.xs, np.tile(lat.zs[z0:z1], len(rows)),
                            np.concatenate([f for f, _ in rows]),
                            np.concatenate([e for _, e in rows]), (0, 2))
        terms += _term(-1, units, [carved, cells.binned((1,), [lat.ys[y0:y1]])])
    return terms


def _axis_lattice(cells: _Cells, axis, start, indices, dp):
    """Factor along `axis` of the lattice points lattice_points(start, indices, dp)."""
    return cells.binned((axis,), [lattice_points(start, np.asarray(indices), dp)])


def _wall_terms(case: Case, cells: _Cells):
    """The tank walls (lattice products, or binned in 2-D), then the obstacles'."""
    tk, dp = case.tank, case.particles.dp
    units = PARTICLE_WORK[cells.grid.dim][1]
    if cells.grid.dim == 2:
        return [t for _, build in wall_blocks(case)
                for t in _term(1, units, [cells.binned((0, 1), build()[0].T)])]
    terms = []
    if tk.shape == "box":
        lo, _, n, nl, top = box_wall_plan(*tank_wall_args(case))

        def product(sign, x, y, z):
            return _term(sign, units, [_axis_lattice(cells, a, lo[a], r, dp)
                                       for a, r in enumerate((x, y, z))])
        terms += product(1, range(-nl, n[0] + nl), range(-nl, n[1] + nl), range(-nl, top))
        terms += product(-1, range(n[0]), range(n[1]), range(n[2]))
    else:
        p = cylinder_wall_plan(*tank_wall_args(case))
        terms += _term(1, units, [cells.binned((0, 2), p.ring_pos.T),
                                  cells.binned((1,), [p.side_ys])])
        terms += _term(1, units, [cells.binned((0, 2), [p.plate_x, p.plate_z]),
                                  cells.binned((1,), [p.plate_ys])])
    for ob in case.obstacles:
        n, lo, _, resting = obstacle_lattice(case, ob)
        for sign, ranges in ((1, [(0, k) for k in n]),
                             (-1, obstacle_core(n, tk.wall_layers, resting))):
            if all(b > a for a, b in ranges):
                terms += _term(sign, units, [_axis_lattice(cells, d, lo[d], range(a, b), dp)
                                             for d, (a, b) in enumerate(ranges)])
    return terms
