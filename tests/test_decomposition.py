"""Recursive coordinate bisection and slabs of the cell grid (parsph.parallel.decomposition),
without MPI: every cell has exactly one owner, the cuts balance the work in the ratio
floor(P/2) : ceil(P/2), halos reach every touching box (corners included), and the
packed rows of a message come back bit for bit."""
import numpy as np
import pytest

from parsph.parallel.decomposition import (CellCensus, DecompositionError, bisect, in_box,
                                           layout_counts, local_layer_work)
from parsph.parallel.packing import RowPacker


def all_cells(counts):
    grids = np.meshgrid(*[np.arange(c) for c in counts], indexing="ij")
    return [g.ravel() for g in grids]


def random_particles(counts, n, seed=3):
    rng = np.random.default_rng(seed)
    coords = [rng.integers(0, c, n) for c in counts]
    work = np.where(rng.random(n) < 0.6, 4, 1).astype(np.int64)
    return coords, work


@pytest.mark.parametrize("counts", [(37, 11), (23, 9, 14)])
@pytest.mark.parametrize("method", ["rcb", "slabs"])
@pytest.mark.parametrize("ranks", [1, 2, 3, 5, 7, 8, 13])
def test_every_cell_has_exactly_one_owner(counts, method, ranks):
    coords, work = random_particles(counts, 5000)
    blocks = bisect(counts, ranks, local_layer_work(coords, work), method)
    cells = all_cells(counts)
    owner = blocks.owner(cells)
    for r in range(ranks):
        inside = in_box(cells, blocks.lo[r], blocks.hi[r])
        assert np.array_equal(inside, owner == r), r     # the tree agrees with the boxes
        assert blocks.cells_of(r) >= 1
    assert np.bincount(owner, minlength=ranks).sum() == np.prod(counts)
    if method == "slabs":     # whole columns: every box spans the grid across x
        assert np.all(blocks.lo[:, 1:] == 0) and np.all(blocks.hi[:, 1:] == counts[1:])


def test_cuts_split_the_work_floor_and_ceil():
    """Uniform work in a 60 x 4 grid: 3 ranks cut at 20 (1 : 2), then the 2 at 40; 5 ranks
    at 24 (2 : 3); every rank gets exactly 1/P of the work when the layers allow it."""
    counts = (60, 4)
    cells = all_cells(counts)
    work = np.ones(len(cells[0]), np.int64)
    for ranks, x_cuts in ((3, [0, 20, 40, 60]), (5, [0, 12, 24, 36, 48, 60]),
                          (6, [0, 10, 20, 30, 40, 50, 60])):
        blocks = bisect(counts, ranks, local_layer_work(cells, work), "slabs")
        assert sorted(set(blocks.lo[:, 0]) | {60}) == x_cuts
        lc = layout_counts(blocks, counts, CellCensus.of_particles(cells, work))
        assert lc.imbalance == 1.0


def test_rcb_cuts_the_longest_axis_and_balances_weighted_work():
    """Fluid (work 4) fills the lower left quarter of a 40 x 40 grid, walls (work 1) the
    rest: 4 ranks share the work within one layer of cells, where slabs cannot."""
    counts = (40, 40)
    cells = all_cells(counts)
    work = np.where((cells[0] < 20) & (cells[1] < 20), 4, 1).astype(np.int64)
    rcb = bisect(counts, 4, local_layer_work(cells, work), "rcb")
    lc = layout_counts(rcb, counts, CellCensus.of_particles(cells, work))
    largest_layer = 4 * 20
    assert lc.work.max() - lc.work.sum() / 4 <= largest_layer
    assert rcb.axis[0] == 0                    # x first: a tie goes to the lower axis
    assert set(rcb.axis[rcb.axis >= 0]) == {0, 1}


def test_halos_reach_edges_and_corners():
    """4 ranks in a 2 x 2 arrangement: each touches the 3 others (one of them only at a
    corner); a particle in a corner cell is sent to all three."""
    counts = (20, 20)
    cells = all_cells(counts)
    work = np.ones(len(cells[0]), np.int64)
    blocks = bisect(counts, 4, local_layer_work(cells, work), "rcb")
    assert sorted(map(tuple, blocks.hi.tolist())) == [(10, 10), (10, 20), (20, 10), (20, 20)]
    for r in range(4):
        assert len(blocks.neighbours(r, counts)) == 3
    lc = layout_counts(blocks, counts, CellCensus.of_particles(cells, work))
    # each box receives the ring of cells around it inside the grid: 2 strips of 10 and a
    # corner cell
    assert list(lc.halo) == [21, 21, 21, 21]
    assert lc.sent.sum() == lc.halo.sum()
    # neighbours are mutual
    for r in range(4):
        for q in blocks.neighbours(r, counts):
            assert r in blocks.neighbours(q, counts)


def test_slab_neighbours_are_at_most_two():
    counts = (50, 7, 9)
    coords, work = random_particles(counts, 4000)
    blocks = bisect(counts, 8, local_layer_work(coords, work), "slabs")
    for r in range(8):
        assert blocks.neighbours(r, counts) == [q for q in (r - 1, r + 1) if 0 <= q < 8]


def test_cuts_do_not_depend_on_how_the_particles_are_split():
    """The cut of a level is made from the sum of every rank's histograms: summing the
    histograms of three arbitrary parts gives the cuts of the whole."""
    counts = (31, 6, 17)
    coords, work = random_particles(counts, 6000, seed=8)
    part = np.random.default_rng(1).integers(0, 3, len(work))
    pieces = [local_layer_work([c[part == k] for c in coords], work[part == k])
              for k in range(3)]

    def summed(requests):
        got = [piece(requests) for piece in pieces]
        return [sum(h[i] for h in got) for i in range(len(requests))]
    whole = bisect(counts, 7, local_layer_work(coords, work), "rcb")
    split = bisect(counts, 7, summed, "rcb")
    assert whole.same_cuts(split)


def test_too_many_ranks_is_refused():
    cells = all_cells((3, 3))
    work = np.ones(9, np.int64)
    with pytest.raises(DecompositionError, match="10 ranks but the grid has only 9 cells"):
        bisect((3, 3), 10, local_layer_work(cells, work), "rcb")
    with pytest.raises(DecompositionError, match="only 3 cell columns"):
        bisect((3, 3), 4, local_layer_work(cells, work), "slabs")


def test_packed_rows_come_back_bit_for_bit():
    rng = np.random.default_rng(0)
    n = 50
    arrays = [rng.standard_normal((n, 3)), rng.integers(-5, 5, n).astype(np.int8),
              rng.integers(0, 2**40, n).astype(np.int64), rng.standard_normal((n, 2, 2)),
              np.array([np.nan, -0.0] * 25)]
    packer = RowPacker(arrays)
    assert packer.row_bytes == 24 + 1 + 8 + 32 + 8
    rows = np.array([3, 0, 49, 7, 7])
    buf = packer.pack(arrays, rows)
    for a, b in zip(arrays, packer.unpack(buf, len(rows))):
        assert b.dtype == a.dtype and b.tobytes() == a[rows].tobytes()
    assert len(packer.pack(arrays, rows[:0])) == 0
    target = [np.zeros_like(a) for a in arrays]
    packer.unpack_into(buf, target, np.array([10, 11, 12, 13, 14]))
    for a, t in zip(arrays, target):
        assert t[10:15].tobytes() == a[rows].tobytes()
