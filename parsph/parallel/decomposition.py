"""Cutting the global cell grid into one box of whole cells per rank (no MPI here).

Recursive coordinate bisection (RCB): a box of cells that P ranks share is cut into two
boxes for floor(P/2) and ceil(P/2) ranks, at the layer that gives the two the work in the
same ratio, across the axis where that cut has the least work in the two layers beside
it: the smallest halos (on a tie, the axis along which the work spreads over more
layers, then the lower axis). For a block of uniform work that is its longest axis; for
the shallow liquid of a rolling tank, whose cell grid is square, it is the cut across the
layer, not along it. Each box is cut again until every box has one rank. Slabs are the same recursion with every cut
across x. The work per layer comes from `layer_work`, a callable the caller provides:
on one process a histogram of its particles, on several the sum of every rank's (one
reduction per level of the recursion, for all the boxes of that level at once), in
integer work units, so that every rank computes the same cuts.

A rank's halo is every cell adjacent to its box (faces, edges and corners): the cells of
the box grown by one layer, less the box. Its neighbours are the ranks whose boxes touch
its own; with cells at least the kernel support wide, the particles of an owned cell and
its 3^D neighbour cells are then all on the rank, in (cell, gid) order as on one rank
(docs/design.md, property 2).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..codes import FLUID

DECOMPOSITIONS = ("rcb", "slabs")

# Work per particle for load balancing, in integer units (so that every rank computes the
# same cuts), by dimension: a fluid particle runs every pass of the step, a wall particle
# essentially only the dummy-wall pressure and the neighbour search. 2-D (measured on a
# developed dam break, 2 ranks: balancing particle counts instead left the halo refresh
# waiting 3.9 ms per step for the rank with more fluid; with 4 : 1, 1.1 ms). 3-D, from the
# profile of runs/dambreak3d.toml (benchmarks/profile_step.py, h = 1.5 dp, 3 wall layers):
# the fluid passes take 87 % of the step for 10,850 fluid particles, the walls' 7 % for
# 32,806 walls, the per-particle rest 6 % for all: 8.2e-3 % against 3.5e-4 % a particle,
# 23 : 1 (with 4 : 1 the 2-rank 3-D dam break waited 31 ms a step in the halo refresh).
PARTICLE_WORK = {2: (4, 1), 3: (23, 1)}    # dim: (fluid, wall)


def particle_work(kind, dim):
    """Work units of each particle (int64) from its kind, in `dim` dimensions."""
    fluid, wall = PARTICLE_WORK[dim]
    return np.where(kind == FLUID, fluid, wall).astype(np.int64)


class DecompositionError(ValueError):
    """The grid has too few cells for the rank count."""


@dataclass(frozen=True)
class Blocks:
    """One box of cells per rank, lo[r] <= cell < hi[r] along each axis, and the bisection
    tree that finds a cell's owner: node n cuts along axis[n] at layer cut[n] (cells below
    go to child[n, 0]); a leaf (axis -1) is the box of rank leaf_rank[n]."""
    lo: np.ndarray          # (P, D) int64
    hi: np.ndarray          # (P, D) int64
    axis: np.ndarray        # (nodes,) int64, -1 at a leaf
    cut: np.ndarray         # (nodes,) int64
    child: np.ndarray       # (nodes, 2) int64
    leaf_rank: np.ndarray   # (nodes,) int64

    @property
    def size(self):
        return len(self.lo)

    def same_cuts(self, other):
        return (other is not None and np.array_equal(self.lo, other.lo)
                and np.array_equal(self.hi, other.hi))

    def owner(self, coords):
        """Rank owning each cell (coords: one int array per axis, as CellGrid.cell_coords)."""
        cells = np.stack([np.asarray(c, dtype=np.int64) for c in coords])   # (D, n)
        node = np.zeros(cells.shape[1], dtype=np.int64)
        active = np.flatnonzero(self.axis[node] >= 0)
        while len(active):
            nd = node[active]
            upper = cells[self.axis[nd], active] >= self.cut[nd]
            node[active] = self.child[nd, upper.astype(np.int64)]
            active = active[self.axis[node[active]] >= 0]
        return self.leaf_rank[node]

    def halo_box(self, rank, counts):
        """(lo, hi) of rank's box grown by one cell layer, clipped to the grid."""
        return (np.maximum(self.lo[rank] - 1, 0),
                np.minimum(self.hi[rank] + 1, np.asarray(counts, dtype=np.int64)))

    def neighbours(self, rank, counts):
        """Ranks whose boxes touch rank's (a face, an edge or a corner), ascending."""
        glo, ghi = self.halo_box(rank, counts)
        touch = np.all((self.lo < ghi) & (self.hi > glo), axis=1)
        touch[rank] = False
        return [int(q) for q in np.flatnonzero(touch)]

    def cells_of(self, rank):
        return int(np.prod(self.hi[rank] - self.lo[rank]))


def in_box(coords, lo, hi):
    """Mask of the cells lo <= coords < hi on every axis."""
    mask = np.ones(len(coords[0]), dtype=bool)
    for a, c in enumerate(coords):
        mask &= (c >= lo[a]) & (c < hi[a])
    return mask


def local_layer_work(coords, work):
    """The `layer_work` of one process: for each request (lo, hi, axis), the work of its
    particles (cell coords `coords`, int64 `work`) in the box, per layer along axis."""
    def layer_work(requests):
        out = []
        for lo, hi, axis in requests:
            inside = in_box(coords, lo, hi)
            layer = coords[axis][inside] - lo[axis]
            out.append(np.bincount(layer, weights=work[inside],
                                   minlength=int(hi[axis] - lo[axis])).astype(np.int64))
        return out
    return layer_work


def _occupied_extent(layers):
    """Layers from the first to the last with work (0 if none has)."""
    filled = np.flatnonzero(layers)
    return int(filled[-1] - filled[0] + 1) if len(filled) else 0


def _best_cut(lo, hi, histograms, axes, n_ranks, n_left):
    """(axis, layer) of the cut of box lo..hi: along each axis the balanced cut
    (_choose_cut); of those, the one with the least work in the two layers beside it
    (what the halos on either side hold), then the axis along which the work spreads over
    more layers, then the lower axis."""
    extent = hi - lo
    best = None
    for a, layers in zip(axes, histograms):
        cross = int(np.prod(extent)) // int(extent[a]) if len(axes) > 1 else 1
        c = _choose_cut(layers, n_ranks, n_left, cross)
        if c is None:
            continue
        interface = int(layers[c - 1] + layers[c])
        key = (interface, -_occupied_extent(layers), a)
        if best is None or key < best[0]:
            best = (key, a, c)
    return (None, None) if best is None else best[1:]


def _choose_cut(layers, n_ranks, n_left, cross):
    """Layer index c (1 <= c < len(layers)) with layers [0, c) for n_left of n_ranks: the
    work in the ratio n_left : n_right as nearly as whole layers allow; among equal
    choices the one nearest the same ratio of cells (zero work: a geometric split). Each
    side keeps at least one cell per rank (cross = cells per layer)."""
    extent = len(layers)
    n_right = n_ranks - n_left
    c_min = -(-n_left // cross)
    c_max = extent - -(-n_right // cross)
    if c_min > c_max:
        return None
    left = np.concatenate(([0], np.cumsum(layers)))[c_min:c_max + 1]
    total = int(layers.sum())
    choices = np.arange(c_min, c_max + 1, dtype=np.int64)
    work_miss = np.abs(left * n_ranks - total * n_left)
    cell_miss = np.abs(choices * n_ranks - extent * n_left)
    best = np.lexsort((choices, cell_miss, work_miss))[0]
    return int(choices[best])


def check_capacity(counts, n_ranks, method="rcb"):
    """DecompositionError if a grid of `counts` cells has fewer cells (slabs: cell columns
    along x) than n_ranks, so that some rank would get no cell, whatever the work.
    (Whether each box can be cut again depends also on where the work puts the cuts
    before it: bisect decides that.)"""
    slabs = method == "slabs"
    capacity = int(counts[0]) if slabs else int(np.prod(counts))
    if capacity < n_ranks:
        what = "cell columns along x" if slabs else "cells"
        raise DecompositionError(f"{n_ranks} ranks but the grid has only {capacity} {what}: "
                                 f"use at most {capacity} ranks")


def bisect(counts, n_ranks, layer_work, method="rcb"):
    """Blocks for n_ranks ranks over a grid of `counts` cells per axis, by `method`
    ("rcb" or "slabs"), the work per layer from `layer_work` (module docstring)."""
    if method not in DECOMPOSITIONS:
        raise ValueError(f"decomposition {method!r}: one of {', '.join(DECOMPOSITIONS)}")
    counts = np.asarray(counts, dtype=np.int64)
    dim = len(counts)
    slabs = method == "slabs"
    check_capacity(counts, n_ranks, method)
    lo, hi = [np.zeros(dim, np.int64)], [counts.copy()]
    first, ranks = [0], [n_ranks]
    axis, cut, child = [-1], [-1], [[-1, -1]]
    level = [0] if n_ranks > 1 else []
    axes = (0,) if slabs else tuple(range(dim))
    while level:
        requests = [(lo[n], hi[n], a) for n in level for a in axes]
        histograms = layer_work(requests)
        below = []
        for k, n in enumerate(level):
            per_axis = [np.asarray(h, dtype=np.int64)
                        for h in histograms[k * len(axes):(k + 1) * len(axes)]]
            blo, bhi = lo[n], hi[n]
            n_left = ranks[n] // 2
            ax, c = _best_cut(blo, bhi, per_axis, axes, ranks[n], n_left)
            if c is None:
                raise DecompositionError(
                    f"{n_ranks} ranks: a box of {int(np.prod(bhi - blo))} cells cannot be "
                    f"cut for {ranks[n]} ranks; use fewer ranks or a finer grid")
            axis[n], cut[n] = ax, int(blo[ax]) + c
            kids = []
            for side in (0, 1):
                klo, khi = blo.copy(), bhi.copy()
                if side == 0:
                    khi[ax] = cut[n]
                else:
                    klo[ax] = cut[n]
                lo.append(klo)
                hi.append(khi)
                first.append(first[n] + (0 if side == 0 else n_left))
                ranks.append(n_left if side == 0 else ranks[n] - n_left)
                axis.append(-1)
                cut.append(-1)
                child.append([-1, -1])
                kids.append(len(lo) - 1)
                if ranks[-1] > 1:
                    below.append(len(lo) - 1)
            child[n] = kids
        level = below
    leaves = [n for n in range(len(lo)) if axis[n] < 0]
    box_lo = np.empty((n_ranks, dim), np.int64)
    box_hi = np.empty((n_ranks, dim), np.int64)
    for n in leaves:
        box_lo[first[n]], box_hi[first[n]] = lo[n], hi[n]
    leaf_rank = np.array([first[n] if axis[n] < 0 else -1 for n in range(len(lo))], np.int64)
    return Blocks(box_lo, box_hi, np.array(axis, np.int64), np.array(cut, np.int64),
                  np.array(child, np.int64).reshape(-1, 2), leaf_rank)


@dataclass(frozen=True)
class LayoutCounts:
    """What a decomposition gives each rank (from particle cell coordinates alone)."""
    owned: np.ndarray        # (P,) particles owned
    halo: np.ndarray         # (P,) particles received as halo copies
    work: np.ndarray         # (P,) work units owned
    neighbours: list         # per rank, the neighbour ranks
    sent: np.ndarray         # (P,) halo copies each rank sends (summed over destinations)

    @property
    def imbalance(self):
        mean = self.work.sum() / len(self.work)
        return float(self.work.max() / mean) if mean > 0 else 1.0


class CellSums:
    """Sums over boxes of cells of a per-cell quantity, each in 2^D lookups (a summed-area
    table: S[i, j, k] = the sum over the cells below (i, j, k) on every axis), over the
    box of cells from `lo` that `per_cell` covers (cells beyond it hold nothing)."""

    def __init__(self, per_cell, lo):
        per_cell = np.asarray(per_cell, np.int64)
        self.lo = np.asarray(lo, np.int64)
        self.hi = self.lo + per_cell.shape
        table = np.zeros(tuple(c + 1 for c in per_cell.shape), np.int64)
        table[tuple(slice(1, None) for _ in per_cell.shape)] = per_cell
        for axis in range(per_cell.ndim):
            np.cumsum(table, axis=axis, out=table)
        self.table = table

    def box(self, lo, hi):
        """Sum over the cells lo <= cell < hi (an empty box: 0)."""
        lo = np.maximum(np.asarray(lo, np.int64), self.lo) - self.lo
        hi = np.minimum(np.asarray(hi, np.int64), self.hi) - self.lo
        if np.any(hi <= lo):
            return 0
        total = 0
        dim = len(lo)
        for corner in range(1 << dim):
            index, sign = [], 1
            for a in range(dim):
                if corner >> a & 1:
                    index.append(int(lo[a]))
                    sign = -sign
                else:
                    index.append(int(hi[a]))
            total += sign * int(self.table[tuple(index)])
        return total


class CellCensus:
    """Particles and work units per cell of the grid, held over the box of cells from
    `lo` that the arrays cover (the occupied cells; none beyond): what the bisection and
    the layout figures need of the particles at t = 0, without the particles."""

    def __init__(self, lo, particles, work):
        self.lo = np.asarray(lo, np.int64)
        self.particles = np.asarray(particles, np.int64)
        self.work = np.asarray(work, np.int64)

    @classmethod
    def of_particles(cls, coords, work):
        """The census of particles in the cells `coords` (one int array per axis) with
        int64 work units `work`."""
        coords = [np.asarray(c, np.int64) for c in coords]
        if not len(coords[0]):
            return cls(np.zeros(len(coords), np.int64), np.zeros((0,) * len(coords)),
                       np.zeros((0,) * len(coords)))
        lo = np.array([c.min() for c in coords])
        shape = tuple(int(c.max() - l + 1) for c, l in zip(coords, lo))
        flat = np.ravel_multi_index(tuple(c - l for c, l in zip(coords, lo)), shape)
        size = int(np.prod(shape))
        return cls(lo, np.bincount(flat, minlength=size).reshape(shape),
                   np.bincount(flat, weights=work, minlength=size).astype(np.int64)
                   .reshape(shape))

    def box_sums(self):
        """(particles, work) over boxes of cells: two objects whose box(lo, hi) sums the
        quantity over the cells lo <= cell < hi (CellSums; what layout_counts reads)."""
        return CellSums(self.particles, self.lo), CellSums(self.work, self.lo)

    def layer_work(self, requests):
        """The `layer_work` of parallel.decomposition.bisect: for each request (lo, hi,
        axis), the work in the box per layer along axis."""
        out = []
        hi_c = self.lo + self.work.shape
        for lo, hi, axis in requests:
            lo, hi = np.asarray(lo, np.int64), np.asarray(hi, np.int64)
            layers = np.zeros(int(hi[axis] - lo[axis]), np.int64)
            a, b = np.maximum(lo, self.lo), np.minimum(hi, hi_c)
            if np.all(b > a):
                sub = self.work[tuple(slice(int(s), int(e))
                                      for s, e in zip(a - self.lo, b - self.lo))]
                others = tuple(k for k in range(sub.ndim) if k != axis)
                start = int(a[axis] - lo[axis])
                layers[start:start + sub.shape[axis]] = sub.sum(axis=others)
            out.append(layers)
        return out


def layout_counts(blocks, counts, census):
    """Owned, halo and sent particles per rank of `blocks` for the particles of `census`
    (a CellCensus, or any census with its box_sums, as parsph.census.FactoredCensus):
    the figures `parsph info --ranks` and benchmarks/scaling.py print, computed on one
    process (sums over boxes of cells: any P)."""
    P = blocks.size
    particles, units = census.box_sums()
    owned = np.array([particles.box(blocks.lo[r], blocks.hi[r]) for r in range(P)], np.int64)
    owned_work = np.array([units.box(blocks.lo[r], blocks.hi[r]) for r in range(P)], np.int64)
    halo = np.zeros(P, np.int64)
    sent = np.zeros(P, np.int64)
    neighbours = []
    for r in range(P):
        glo, ghi = blocks.halo_box(r, counts)
        peers = blocks.neighbours(r, counts)
        for q in peers:     # what q sends r: q's particles in r's grown box
            k = particles.box(np.maximum(glo, blocks.lo[q]), np.minimum(ghi, blocks.hi[q]))
            halo[r] += k
            sent[q] += k
        neighbours.append(peers)
    return LayoutCounts(owned, halo, owned_work, neighbours, sent)
