"""The Domain interface, one rank: sorting, halo refresh (nothing to do) and reductions."""
from __future__ import annotations

import h5py
import numpy as np

from .. import exactsum
from ..codes import LOST
from ..neighbors import CellGrid, NeighbourListBuilder, index_sorted


class SerialDomain:
    rank = 0
    size = 1
    n_rebalances = 0
    n_migrated = 0

    def __init__(self, grid: CellGrid | None):
        self.grid = grid
        self.cell_table = None
        self.neighbours = NeighbourListBuilder()

    def set_grid(self, grid: CellGrid, decomposition=None, rebalance_threshold=None):
        """The global cell grid ([parallel] choices mean nothing on one rank)."""
        self.grid = grid

    def sort(self, particles, carry=None, from_sorted_positions=False):
        """Drop LOST particles, order the rest by (cell, gid), rebuild the cell ranges and the
        neighbour list (radius = cell size = 2h + skin). `carry`: the fields that must
        keep their values (default all; between steps, particles.BETWEEN_STEPS).
        `from_sorted_positions`: rebuild the sort made from pos_sorted (a restart)."""
        keep = particles.kind != LOST
        if not keep.all():
            particles.take(np.flatnonzero(keep), carry)
        key = particles.pos_sorted if from_sorted_positions else particles.pos
        order, sorted_cell = self.grid.sort_order(key, particles.gid)
        particles.take(order, carry)
        self.nb_start = self.nb_index = None   # dead: the new list may take their memory
        self.cell_table = None   # dead as well
        # the table covers the whole grid: on one rank that is the rank's box grown by
        # a layer and clipped, as on several, and the rank holds the whole case anyway
        self.cell_table, self.nb_start, self.nb_index = index_sorted(
            self.grid, self.neighbours, particles, sorted_cell, np.arange(particles.n),
            self.grid.whole_box(), from_sorted_positions)

    def refresh(self, particles, *names):
        """Bring halo copies of `names` up to date (no halo on one rank)."""

    def refresh_arrays(self, *arrays):
        """Bring the halo rows of arrays laid out like the particles up to date."""

    def exact_sums(self, arrays):
        """The correctly rounded exact sum of each array's owned values (parsph.exactsum):
        the same bits on any rank count."""
        return exactsum.rounded_all(exactsum.partial_sums(arrays))

    def points_owned(self, points):
        """Mask of the points (world frame) whose kernel sums this rank computes."""
        return np.ones(len(points), dtype=bool)

    def from_owners(self, values, mine):
        """Every rank gets the values that the owner of each entry computed (`mine`
        marks this rank's entries)."""
        return np.where(mine, values + 0.0, 0.0)

    def allmax(self, value):
        return value

    def allmax_each(self, values):
        return values

    def allmin(self, value):
        return value

    def allsum(self, value):
        return value

    def allgather(self, value):
        return [value]

    def bcast(self, value):
        return value

    def first_error(self, message):
        """The first of the ranks' error messages (None: no rank failed); every rank
        gets the same answer, so all stop together."""
        return message

    def barrier(self):
        pass

    def row_offset(self, n):
        return 0

    def open_h5(self, path, mode, **kw):
        return h5py.File(path, mode, **kw)

    def in_gid_order(self, fields, owned=None):
        """(rows, first_row, n_total) as MPIDomain.in_gid_order: on one rank, all the rows
        of `fields` (a "gid" field among them), or those `owned` indexes, sorted by gid."""
        order = np.arange(len(fields["gid"]))
        if owned is not None:
            order = order[owned]
        order = order[np.argsort(np.asarray(fields["gid"])[order], kind="stable")]
        rows = {k: np.ascontiguousarray(np.asarray(v)[order]) for k, v in fields.items()}
        return rows, 0, len(order)

    def owned(self, particles):
        """The particles this rank owns (an index usable on every field)."""
        return slice(0, particles.n)

    def imbalance(self, particles):
        return 1.0
