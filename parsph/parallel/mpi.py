"""The Domain interface on several MPI ranks: slabs of cell columns along x, halos of one
cell column on each side, migration, load balance and reductions.

Bit-identical results on any rank count follow from (docs/design.md property 2):
  * the cell grid is global and a rank's slab is a range of whole cell columns;
  * a rank holds its owned particles and every particle of the two adjacent columns (the
    halo), so the neighbour list of an owned particle, built from the 3x3 cells around it
    in (cell, gid) order, is the same list, in the same order, as on one rank;
  * kernels are gathers; a halo copy is overwritten by its owner's value (`refresh`)
    before any pass reads it;
  * reductions that feed the dynamics are max/min or integer sums.
This module is the only one that imports mpi4py.
"""
from __future__ import annotations

import h5py
import numpy as np
from mpi4py import MPI

from .. import exactsum
from ..kernels import FLUID, LOST
from ..neighbors import CellGrid, NeighbourListBuilder, index_sorted


# Work per particle for load balancing, in integer units (so that every rank computes the
# same cuts): a fluid particle runs every pass of the step, a wall particle essentially
# only the dummy-wall pressure and the neighbour search. (Measured on a developed dam
# break, 2 ranks: balancing particle counts instead left the halo refresh waiting
# 3.9 ms per step for the rank with more fluid; with these weights 1.1 ms.)
FLUID_WORK, WALL_WORK = 4, 1


def particle_work(kind):
    return np.where(kind == FLUID, FLUID_WORK, WALL_WORK).astype(np.int64)


def column_work(cx, work, ncx):
    """Work per cell column of the particles with columns `cx` and work `work` (int64)."""
    return np.bincount(cx, weights=work, minlength=ncx).astype(np.int64)


def balanced_cuts(column_counts, size):
    """Column cuts c_0 = 0 < c_1 < ... < c_size = ncx so that every rank owns at least
    one column and about the same number of particles."""
    ncx = len(column_counts)
    cum = np.cumsum(column_counts)
    total = cum[-1] if ncx else 0
    cuts = [0]
    for k in range(1, size):
        target = total * k / size
        c = int(np.searchsorted(cum, target, side="left")) + 1
        c = max(c, cuts[-1] + 1)
        c = min(c, ncx - (size - k))
        cuts.append(c)
    cuts.append(ncx)
    return np.array(cuts, dtype=np.int64)


class MPIDomain:
    def __init__(self, grid: CellGrid, comm=None, rebalance_threshold=1.05):
        self.comm = comm or MPI.COMM_WORLD
        self.rank = self.comm.rank
        self.size = self.comm.size
        self.grid = None
        if grid is not None:
            self.set_grid(grid)
        self.threshold = rebalance_threshold
        self.cuts = None
        self.owned_mask = None
        self.neighbours = NeighbourListBuilder()
        self.n_rebalances = 0
        self.n_migrated = 0          # particles that changed rank (global, cumulative)
        self.last_imbalance = 1.0
        self._send = {}
        self._recv = {}
        self._distributed_start = False

    def set_grid(self, grid: CellGrid):
        """The global cell grid (a domain made without one can only do reductions and
        collective I/O, e.g. to read a checkpoint before the case is known)."""
        if grid.ncx < self.size:
            raise ValueError(f"{self.size} ranks but only {grid.ncx} cell columns: use at "
                             f"most {grid.ncx} ranks")
        self.grid = grid

    # ---- reductions ------------------------------------------------------------------

    def allmax(self, value):
        return self.comm.allreduce(value, op=MPI.MAX)

    def allmax_each(self, values):
        """Element-wise maximum over the ranks of a float64 array."""
        out = np.empty_like(values)
        self.comm.Allreduce(np.ascontiguousarray(values), out, op=MPI.MAX)
        return out

    def allmin(self, value):
        return self.comm.allreduce(value, op=MPI.MIN)

    def allsum(self, value):
        if isinstance(value, np.ndarray):
            out = np.empty_like(value)
            self.comm.Allreduce(np.ascontiguousarray(value), out, op=MPI.SUM)
            return out
        return self.comm.allreduce(value, op=MPI.SUM)

    def allgather(self, value):
        return self.comm.allgather(value)

    def exact_sums(self, arrays):
        """The correctly rounded exact sum over all ranks of each array's owned values
        (the caller passes owned rows only): the same bits on any rank count. One
        reduction of Python integers (parsph.exactsum)."""
        partials = self.comm.allreduce(exactsum.partial_sums(arrays), op=MPI.SUM)
        return exactsum.rounded_all(partials)

    def points_owned(self, points):
        """Mask of the points (world frame) whose kernel sums this rank computes: those in
        its own cell columns. Its halo holds every particle of the adjacent columns, so a
        sum over the 3x3 cells around a point meets the same particles in the same (cell,
        gid) order as on one rank."""
        cx = self.grid.cell_coords(np.asarray(points).reshape(-1, self.grid.dim))[0]
        return self._rank_of_columns(cx) == self.rank

    def from_owners(self, values, mine):
        """Every rank gets the values that the owner of each entry computed (`mine`
        marks this rank's entries): the others contribute +0.0, so the sum is exact
        (x + 0.0 turns a -0.0 into +0.0 here and on one rank alike)."""
        local = np.where(mine, values + 0.0, 0.0)
        out = np.empty_like(local)
        self.comm.Allreduce(local, out, op=MPI.SUM)
        return out

    def bcast(self, value):
        """Rank 0's `value` on every rank."""
        return self.comm.bcast(value, root=0)

    def barrier(self):
        self.comm.Barrier()

    def first_error(self, message):
        """The first of the ranks' error messages, in rank order (None: no rank failed);
        every rank gets the same answer, so all stop together."""
        return next((m for m in self.comm.allgather(message) if m is not None), None)

    def row_offset(self, n):
        """Sum of `n` over the lower ranks: this rank's first row in a shared file."""
        offset = self.comm.exscan(int(n), op=MPI.SUM)
        return 0 if self.rank == 0 else int(offset)

    def open_h5(self, path, mode):
        """An HDF5 file opened by every rank together (h5py's 'mpio' driver)."""
        return h5py.File(path, mode, driver="mpio", comm=self.comm)

    def start_distributed(self):
        """The particles of the first sort are spread over the ranks in any way (a
        restart reads its share of a checkpoint's rows): cut the slabs from the global
        column counts and migrate, instead of cutting identical copies."""
        self._distributed_start = True

    def owned(self, particles):
        return self.owned_mask

    def imbalance(self, particles):
        return self.last_imbalance

    # ---- decomposition ---------------------------------------------------------------

    def _columns(self, particles, from_sorted_positions=False):
        key = particles.pos_sorted if from_sorted_positions else particles.pos
        return self.grid.cell_coords(key)[0]

    def _rank_of_columns(self, cx):
        return np.searchsorted(self.cuts, cx, side="right") - 1

    def scatter_initial(self, particles):
        """Every rank built the same initial particles: keep this rank's slab."""
        cx = self._columns(particles)
        self.cuts = balanced_cuts(column_work(cx, particle_work(particles.kind),
                                              self.grid.ncx), self.size)
        mine = np.flatnonzero(self._rank_of_columns(cx) == self.rank)
        particles.take(mine)
        self.owned_mask = np.ones(particles.n, dtype=bool)

    def _exchange(self, particles, dest_lists, carry):
        """Send the particles dest_lists[r] (local indices) to rank r; return the received
        (source rank, field dictionary) pairs, in rank order."""
        names = [n for n in particles.arrays if carry is None or n in carry]
        outgoing = [None if r == self.rank or len(dest_lists[r]) == 0 else
                    {n: particles.arrays[n][dest_lists[r]] for n in names}
                    for r in range(self.size)]
        incoming = self.comm.alltoall(outgoing)
        return [(r, d) for r, d in enumerate(incoming) if d is not None]

    def sort(self, particles, carry=None, from_sorted_positions=False):
        """Migrate owned particles to the rank of their column (re-cutting the slabs when
        the imbalance passes the threshold), rebuild the halos, order owned + halo by
        (cell, gid), rebuild the cell ranges and the neighbour list."""
        if self.cuts is None and self._distributed_start:
            self.owned_mask = np.ones(particles.n, dtype=bool)   # cut below, then migrate
        elif self.cuts is None:
            self.scatter_initial(particles)
        keep = self.owned_mask & (particles.kind != LOST)
        if not keep.all():
            particles.take(np.flatnonzero(keep), carry)
        cx = self._columns(particles, from_sorted_positions)
        counts = column_work(cx, particle_work(particles.kind), self.grid.ncx)
        global_counts = np.empty_like(counts)
        self.comm.Allreduce(counts, global_counts, op=MPI.SUM)
        if self.cuts is None:
            self.cuts = balanced_cuts(global_counts, self.size)
        per_rank = np.add.reduceat(global_counts, self.cuts[:-1])
        mean = global_counts.sum() / self.size
        self.last_imbalance = float(per_rank.max() / mean) if mean > 0 else 1.0
        if self.last_imbalance > self.threshold:
            new_cuts = balanced_cuts(global_counts, self.size)
            if not np.array_equal(new_cuts, self.cuts):
                self.cuts = new_cuts
                self.n_rebalances += 1
                per_rank = np.add.reduceat(global_counts, self.cuts[:-1])
                self.last_imbalance = float(per_rank.max() / mean)
        dest = self._rank_of_columns(cx)
        leaving = dest != self.rank
        n_leaving = int(leaving.sum())
        if self.comm.allreduce(n_leaving, op=MPI.SUM):
            lists = [np.flatnonzero(dest == r) for r in range(self.size)]
            received = self._exchange(particles, lists, carry)
            particles.take(np.flatnonzero(~leaving), carry)
            self._append(particles, [d for _, d in received], carry)
            self.n_migrated += self.comm.allreduce(n_leaving, op=MPI.SUM)
            cx = self._columns(particles, from_sorted_positions)
        n_owned = particles.n
        # halo: my first column goes to the left neighbour, my last to the right one
        lo, hi = self.cuts[self.rank], self.cuts[self.rank + 1]
        to_left = np.flatnonzero(cx == lo) if self.rank > 0 else np.empty(0, np.int64)
        to_right = (np.flatnonzero(cx == hi - 1) if self.rank < self.size - 1
                    else np.empty(0, np.int64))
        lists = [np.empty(0, np.int64)] * self.size
        if self.rank > 0:
            lists[self.rank - 1] = to_left
        if self.rank < self.size - 1:
            lists[self.rank + 1] = to_right
        received = self._exchange(particles, lists, carry)
        self._append(particles, [d for _, d in received], carry)
        origin = np.full(particles.n, -1, dtype=np.int64)   # -1 owned, else source rank
        offset = n_owned
        for r, d in received:
            k = len(d["gid"])
            origin[offset:offset + k] = r
            offset += k
        send_local = {self.rank - 1: to_left, self.rank + 1: to_right}
        # order owned + halo by (cell, gid)
        key = particles.pos_sorted if from_sorted_positions else particles.pos
        order, sorted_cell = self.grid.sort_order(key, particles.gid)
        particles.take(order, carry)
        origin = origin[order]
        inverse = np.empty_like(order)
        inverse[order] = np.arange(len(order))
        self.owned_mask = origin < 0
        self._send = {r: inverse[idx] for r, idx in send_local.items()
                      if 0 <= r < self.size}
        self._recv = {r: np.flatnonzero(origin == r) for r in (self.rank - 1, self.rank + 1)
                      if 0 <= r < self.size}
        # halo copies must arrive in the owner's send order: sort both sides by gid
        for r in list(self._send):
            idx = self._send[r]
            self._send[r] = idx[np.argsort(particles.gid[idx], kind="stable")]
        for r in list(self._recv):
            idx = self._recv[r]
            self._recv[r] = idx[np.argsort(particles.gid[idx], kind="stable")]
        self.cell_start, self.nb_start, self.nb_index = index_sorted(
            self.grid, self.neighbours, particles, sorted_cell, from_sorted_positions)

    @staticmethod
    def _append(particles, received, carry):
        if not received:
            return 0
        n_new = sum(len(d["gid"]) for d in received)
        for name, a in particles.arrays.items():
            if carry is None or name in carry:
                parts = [a] + [d[name] for d in received]
                particles.arrays[name] = np.ascontiguousarray(np.concatenate(parts))
            else:
                particles.arrays[name] = np.empty((len(a) + n_new,) + a.shape[1:], a.dtype)
        return n_new

    def refresh(self, particles, *names):
        """Overwrite the halo copies of `names` with their owners' current values."""
        self.refresh_arrays(*(particles.arrays[name] for name in names))

    def refresh_arrays(self, *arrays):
        """Overwrite the halo rows of arrays laid out like the particles (owned + halo)
        with their owners' values."""
        for a in arrays:
            reqs = []
            bufs = {}
            for r, idx in self._recv.items():
                bufs[r] = np.empty((len(idx),) + a.shape[1:], a.dtype)
                reqs.append(self.comm.Irecv(bufs[r], source=r, tag=7))
            sends = []
            for r, idx in self._send.items():
                buf = np.ascontiguousarray(a[idx])
                sends.append(buf)
                reqs.append(self.comm.Isend(buf, dest=r, tag=7))
            MPI.Request.Waitall(reqs)
            for r, idx in self._recv.items():
                a[idx] = bufs[r]

    def gather(self, fields):
        """Owned rows of `fields` from every rank, concatenated on rank 0 (None elsewhere)."""
        own = {k: np.ascontiguousarray(v[self.owned_mask]) for k, v in fields.items()}
        parts = self.comm.gather(own, root=0)
        if self.rank != 0:
            return None
        return {k: np.concatenate([p[k] for p in parts]) for k in fields}
