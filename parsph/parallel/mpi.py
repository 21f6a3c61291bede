"""The Domain interface on several MPI ranks: one box of whole cells per rank (recursive
coordinate bisection or slabs, parallel.decomposition), halos of the cells adjacent to the
box, migration, load balance and reductions.

Bit-identical results on any rank count follow from (docs/design.md property 2):
  * the cell grid is global and a rank's box is a set of whole cells;
  * a rank holds its owned particles and every particle of the cells adjacent to its box
    (the halo: faces, edges and corners, from whichever ranks own them), so the neighbour
    list of an owned particle, built from the 3^D cells around it in (cell, gid) order, is
    the same list, in the same order, as on one rank;
  * kernels are gathers; a halo copy is overwritten by its owner's value (`refresh`)
    before any pass reads it;
  * reductions that feed the dynamics are max/min or integer sums.
Every per-particle message of a step is point to point, numpy rows packed into one byte
buffer per peer (no pickling); a refresh reuses its buffers. The output files are written by
every rank together, each its slab of the rows in gid order (`in_gid_order`: one Alltoallv
per field). This module is the only one that imports mpi4py.
"""
from __future__ import annotations

import math

import h5py
import numpy as np
from mpi4py import MPI

from .. import exactsum
from ..codes import LOST
from ..neighbors import CellGrid, NeighbourListBuilder, index_sorted
from .decomposition import (DecompositionError, bisect, in_box, local_layer_work,
                            particle_work)
from .packing import RowPacker

TAG_COUNT, TAG_ROWS, TAG_REFRESH = 5, 6, 7
GID_BLOCKS_PER_RANK = 256    # in_gid_order: a slab is its share to within 1/256 of it


class MPIDomain:
    def __init__(self, grid: CellGrid, comm=None, rebalance_threshold=1.05,
                 decomposition="rcb"):
        self.comm = comm or MPI.COMM_WORLD
        self.rank = self.comm.rank
        self.size = self.comm.size
        self.threshold = rebalance_threshold
        self.method = decomposition
        self.grid = None
        if grid is not None:
            self.set_grid(grid)
        self.blocks = None
        self.peers = []
        self.owned_mask = None
        self.cell_table = None
        self.neighbours = NeighbourListBuilder()
        self.n_rebalances = 0
        self.n_migrated = 0          # particles that changed rank (global, cumulative)
        self.last_imbalance = 1.0
        self.messages_sent = 0       # halo-refresh messages and bytes, cumulative
        self.bytes_sent = 0
        self._send = {}
        self._recv = {}
        self._buffers = {}

    def set_grid(self, grid: CellGrid, decomposition=None, rebalance_threshold=None):
        """The global cell grid (a domain made without one can only do reductions and
        collective I/O, e.g. to read a checkpoint before the case is known), and the case's
        [parallel] choices."""
        if decomposition is not None:
            self.method = decomposition
        if rebalance_threshold is not None:
            self.threshold = rebalance_threshold
        capacity = grid.ncx if self.method == "slabs" else grid.n_cells
        if capacity < self.size:
            raise DecompositionError(f"{self.size} ranks but only {capacity} "
                                     f"{'cell columns' if self.method == 'slabs' else 'cells'}"
                                     f": use at most {capacity} ranks")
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
        its own cells. Its halo holds every particle of the adjacent cells, so a sum over
        the 3^D cells around a point meets the same particles in the same (cell, gid)
        order as on one rank."""
        coords = self.grid.cell_coords(np.asarray(points).reshape(-1, self.grid.dim))
        return self.blocks.owner(coords) == self.rank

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

    def open_h5(self, path, mode, **kw):
        """An HDF5 file opened by every rank together (h5py's 'mpio' driver)."""
        return h5py.File(path, mode, driver="mpio", comm=self.comm, **kw)

    def in_gid_order(self, fields, owned=None):
        """(rows, first_row, n_total): the rows of every rank's `fields` (a "gid" field of
        unique integers among them; `owned` indexes the rows that are this rank's, e.g.
        `owned(particles)`, None: all) redistributed so that this rank holds the
        contiguous slab [first_row, first_row + len) of the whole sorted by gid, n_total
        rows in all; the slabs follow in rank order. Rows go by whole gid blocks to the
        rank whose share [r N / P, (r + 1) N / P) holds the block's first row, so a slab
        is its share to within one block (a block spans 1 / (GID_BLOCKS_PER_RANK * P) of
        the gids). Three small reductions (gid range, rows per block, counts per rank)
        and one Alltoallv per field, each field picked from `fields` as it is sent: no
        rank holds more than its slab and one field in flight."""
        mine = np.arange(len(fields["gid"]))
        if owned is not None:
            mine = mine[owned]
        gid = np.asarray(fields["gid"], dtype=np.int64)[mine]
        none = np.iinfo(np.int64).min
        local = np.array([gid.max(), -gid.min()] if len(gid) else [none, none], np.int64)
        span = np.empty_like(local)
        self.comm.Allreduce(local, span, op=MPI.MAX)
        lo, hi = -int(span[1]), int(span[0])
        if hi < lo:             # no row on any rank
            return {k: np.asarray(v)[mine] for k, v in fields.items()}, 0, 0
        n_gids = hi - lo + 1
        width = -(-n_gids // min(n_gids, GID_BLOCKS_PER_RANK * self.size))
        block = (gid - lo) // width
        del gid
        per_block = self.allsum(np.bincount(block, minlength=-(-n_gids // width))
                                .astype(np.int64))
        n_total = int(per_block.sum())
        share_start = np.arange(self.size, dtype=np.int64) * n_total // self.size
        block_rank = np.searchsorted(share_start, np.cumsum(per_block) - per_block,
                                     side="right") - 1
        dest = block_rank[block]
        del block
        send = np.bincount(dest, minlength=self.size).astype(np.int64)
        recv = np.empty_like(send)
        self.comm.Alltoall(send, recv)
        order = mine[np.argsort(dest, kind="stable")]
        del dest, mine
        rows, by_gid = {}, None
        for name in ["gid"] + [k for k in fields if k != "gid"]:
            arrived = self._exchange_rows(np.asarray(fields[name])[order], send, recv)
            if by_gid is None:
                by_gid = np.argsort(arrived, kind="stable")
            rows[name] = arrived[by_gid]
        return ({k: rows[k] for k in fields}, int(per_block[block_rank < self.rank].sum()),
                n_total)

    def _exchange_rows(self, rows, send, recv):
        """All ranks' `rows` (sorted by destination: send[r] rows for rank r) to their
        ranks: the rows that come here (recv[r] from rank r), in rank order."""
        out = np.empty((int(recv.sum()),) + rows.shape[1:], rows.dtype)
        # counted in rows, not bytes: a slab may exceed the 2^31 bytes of an int count
        row_type = MPI.BYTE.Create_contiguous(rows.dtype.itemsize * math.prod(rows.shape[1:]))
        row_type.Commit()
        try:
            self.comm.Alltoallv(
                [np.ascontiguousarray(rows).reshape(-1).view(np.uint8),
                 (send, np.cumsum(send) - send), row_type],
                [out.reshape(-1).view(np.uint8), (recv, np.cumsum(recv) - recv), row_type])
        finally:
            row_type.Free()
        return out

    def owned(self, particles):
        return self.owned_mask

    def imbalance(self, particles):
        return self.last_imbalance

    def describe(self, particles):
        """One line on how the ranks share the particles (the same text on every rank)."""
        n_owned = int(self.owned_mask.sum())
        rows = self.comm.allgather((n_owned, particles.n - n_owned, len(self.peers)))
        owned, halo, peers = (np.array(c) for c in zip(*rows))
        return (f"decomposition {self.method}: owned particles per rank "
                f"{' '.join(map(str, owned))}; halo/owned {halo.sum() / max(owned.sum(), 1):.3f}"
                f"; neighbour ranks per rank {' '.join(map(str, peers))}")

    # ---- decomposition ---------------------------------------------------------------

    def _cells(self, particles, from_sorted_positions=False):
        key = particles.pos_sorted if from_sorted_positions else particles.pos
        return self.grid.cell_coords(key)

    def _global_layer_work(self, coords, work):
        """layer_work (parallel.decomposition) summed over the ranks: one reduction of the
        concatenated histograms per level of the bisection."""
        local = local_layer_work(coords, work)

        def layer_work(requests):
            parts = local(requests)
            total = np.empty(sum(len(h) for h in parts), np.int64)
            self.comm.Allreduce(np.concatenate(parts).astype(np.int64), total, op=MPI.SUM)
            return np.split(total, np.cumsum([len(h) for h in parts])[:-1])
        return layer_work

    def _cut(self, coords, work, collective=True):
        layer_work = (self._global_layer_work(coords, work) if collective
                      else local_layer_work(coords, work))
        return bisect(self.grid.counts, self.size, layer_work, self.method)

    def _adopt(self, blocks):
        self.blocks = blocks
        self.peers = blocks.neighbours(self.rank, self.grid.counts)

    def _work_per_rank(self, owner, work):
        local = np.bincount(owner, weights=work, minlength=self.size).astype(np.int64)
        total = np.empty_like(local)
        self.comm.Allreduce(local, total, op=MPI.SUM)
        return total

    def _post_rows(self, particles, names, rows_to, sources, reqs, keep):
        """Isend the packed rows rows_to[r] of `names` to each rank r and Irecv from each
        rank of `sources` (rank -> row count); returns {rank: receive buffer}."""
        packer = RowPacker([particles.arrays[n] for n in names])
        arrays = [particles.arrays[n] for n in names]
        incoming = {}
        for r, k in sources.items():
            incoming[r] = np.empty(packer.nbytes(k), np.uint8)
            reqs.append(self.comm.Irecv(incoming[r], source=r, tag=TAG_ROWS))
        for r, rows in rows_to.items():
            buf = packer.pack(arrays, rows)
            keep.append(buf)
            reqs.append(self.comm.Isend(buf, dest=r, tag=TAG_ROWS))
        return packer, incoming

    def _send_rows(self, particles, rows_to, sources, carry):
        """Point-to-point transfer of particle rows: rows_to[r] (local indices) go to rank r,
        sources[r] rows come from rank r; returns the received field dictionaries, in rank
        order. Fields outside `carry` are not sent (their values are not needed)."""
        names = [n for n in particles.arrays if carry is None or n in carry]
        reqs, keep = [], []
        packer, incoming = self._post_rows(particles, names, rows_to, sources, reqs, keep)
        MPI.Request.Waitall(reqs)
        received = []
        for r in sorted(incoming):
            fields = packer.unpack(incoming[r], sources[r])
            received.append(dict(zip(names, fields)))
        return received

    def _counts_from_peers(self, counts_to, peers):
        """Row counts point to point among `peers` (both directions): {peer: count it
        sends here}."""
        reqs, got = [], {}
        for q in peers:
            got[q] = np.empty(1, np.int64)
            reqs.append(self.comm.Irecv(got[q], source=q, tag=TAG_COUNT))
        out = {q: np.array([counts_to.get(q, 0)], np.int64) for q in peers}
        for q in peers:
            reqs.append(self.comm.Isend(out[q], dest=q, tag=TAG_COUNT))
        MPI.Request.Waitall(reqs)
        return {q: int(got[q][0]) for q in peers if got[q][0] > 0}

    def _migrate(self, particles, owner, carry):
        """Send every owned particle to the rank of its cell: counts by one Alltoall of
        integers, rows point to point (after a re-cut or a restart they may go to any rank)."""
        counts = np.bincount(owner, minlength=self.size).astype(np.int64)
        counts[self.rank] = 0
        incoming = np.empty_like(counts)
        self.comm.Alltoall(counts, incoming)
        rows_to = {int(r): np.flatnonzero(owner == r) for r in np.flatnonzero(counts)}
        sources = {int(r): int(incoming[r]) for r in np.flatnonzero(incoming)}
        received = self._send_rows(particles, rows_to, sources, carry)
        particles.take(np.flatnonzero(owner == self.rank), carry)
        self._append(particles, received, carry)

    def sort(self, particles, carry=None, from_sorted_positions=False):
        """Migrate owned particles to the rank of their cell (re-cutting the boxes when the
        imbalance passes the threshold), rebuild the halos, order owned + halo by
        (cell, gid), rebuild the cell ranges and the neighbour list of the owned particles."""
        if self.blocks is None:
            # the first sort: each rank holds some share of the particles (of the initial
            # ones, or of a checkpoint's rows), all its own until the cut below
            self.owned_mask = np.ones(particles.n, dtype=bool)
        keep = self.owned_mask & (particles.kind != LOST)
        if not keep.all():
            particles.take(np.flatnonzero(keep), carry)
        coords = self._cells(particles, from_sorted_positions)
        work = particle_work(particles.kind, self.grid.dim)
        if self.blocks is None:
            self._adopt(self._cut(coords, work))
        owner = self.blocks.owner(coords)
        per_rank = self._work_per_rank(owner, work)
        mean = per_rank.sum() / self.size
        self.last_imbalance = float(per_rank.max() / mean) if mean > 0 else 1.0
        if self.last_imbalance > self.threshold:
            blocks = self._cut(coords, work)
            if not blocks.same_cuts(self.blocks):
                self._adopt(blocks)
                self.n_rebalances += 1
                owner = self.blocks.owner(coords)
                per_rank = self._work_per_rank(owner, work)
                self.last_imbalance = float(per_rank.max() / mean)
        n_leaving = int((owner != self.rank).sum())
        total_leaving = self.comm.allreduce(n_leaving, op=MPI.SUM)
        if total_leaving:
            self._migrate(particles, owner, carry)
            self.n_migrated += total_leaving
            coords = self._cells(particles, from_sorted_positions)
        n_owned = particles.n
        send_local = self._halo_rows(coords)
        sources = self._counts_from_peers({q: len(r) for q, r in send_local.items()},
                                          self.peers)
        received = self._send_rows(particles, {q: r for q, r in send_local.items() if len(r)},
                                   sources, carry)
        self._append(particles, received, carry)
        origin = np.full(particles.n, -1, dtype=np.int64)   # -1 owned, else source rank
        offset = n_owned
        for r, d in zip(sorted(sources), received):
            k = len(d["gid"])
            origin[offset:offset + k] = r
            offset += k
        # order owned + halo by (cell, gid)
        key = particles.pos_sorted if from_sorted_positions else particles.pos
        order, sorted_cell = self.grid.sort_order(key, particles.gid)
        particles.take(order, carry)
        origin = origin[order]
        inverse = np.empty_like(order)
        inverse[order] = np.arange(len(order))
        self.owned_mask = origin < 0
        # halo copies must arrive in the owner's send order: sort both sides by gid
        gid = particles.gid
        self._send = {}
        for q, idx in send_local.items():
            if len(idx):
                idx = inverse[idx]
                self._send[q] = idx[np.argsort(gid[idx], kind="stable")]
        self._recv = {}
        for q in sources:
            idx = np.flatnonzero(origin == q)
            self._recv[q] = idx[np.argsort(gid[idx], kind="stable")]
        self.nb_start = self.nb_index = None   # dead: the new list may take their memory
        self.cell_table = None
        # owned and halo particles are all in the box grown by one layer (the halo is
        # what the peers hold of it): the cell table of that box serves every owned
        # particle's 3^D cells and every point this rank owns, in O(box) memory
        self.cell_table, self.nb_start, self.nb_index = index_sorted(
            self.grid, self.neighbours, particles, sorted_cell,
            np.flatnonzero(self.owned_mask), self.blocks.halo_box(self.rank, self.grid.counts),
            from_sorted_positions)

    def _halo_rows(self, coords):
        """{peer: the owned particles (local rows) in the cells adjacent to its box}; only
        particles in the outer layer of this rank's box can be."""
        lo, hi = self.blocks.lo[self.rank], self.blocks.hi[self.rank]
        rim = np.flatnonzero(~in_box(coords, lo + 1, hi - 1))
        rim_coords = [c[rim] for c in coords]
        out = {}
        for q in self.peers:
            glo, ghi = self.blocks.halo_box(q, self.grid.counts)
            out[q] = rim[in_box(rim_coords, glo, ghi)]
        return out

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

    def _buffer(self, key, nbytes):
        """A reusable byte buffer of at least nbytes (grown, never shrunk)."""
        buf = self._buffers.get(key)
        if buf is None or len(buf) < nbytes:
            buf = np.empty(max(nbytes, 64), np.uint8)
            self._buffers[key] = buf
        return buf[:nbytes]

    def refresh_arrays(self, *arrays):
        """Overwrite the halo rows of arrays laid out like the particles (owned + halo)
        with their owners' values: all the arrays in one message per peer."""
        if not arrays:
            return
        packer = RowPacker(arrays)
        reqs, incoming = [], {}
        for r, idx in self._recv.items():
            incoming[r] = self._buffer(("recv", r), packer.nbytes(len(idx)))
            reqs.append(self.comm.Irecv(incoming[r], source=r, tag=TAG_REFRESH))
        for r, idx in self._send.items():
            buf = packer.pack(arrays, idx, self._buffer(("send", r), packer.nbytes(len(idx))))
            reqs.append(self.comm.Isend(buf, dest=r, tag=TAG_REFRESH))
            self.messages_sent += 1
            self.bytes_sent += len(buf)
        MPI.Request.Waitall(reqs)
        for r, idx in self._recv.items():
            packer.unpack_into(incoming[r], arrays, idx)
