"""The Verlet neighbour list (parsph/neighbors.py): every pair closer than the radius and no
other, each particle's neighbours in (cell, gid) order, and the same list from the two
ways of building it (two parallel scans, or one scan that appends into room sized by the
previous build), whatever that room. The kernels sum over the list in its order, so a list
that differed in order alone would change the last bits of a run (docs/design.md
property 2)."""
import numba
import numpy as np
import pytest

from parsph.neighbors import CellGrid, NeighbourListBuilder


def sorted_cloud(dim, n, seed):
    """Random points in (cell, gid) order with their grid and cell data; radius = cell."""
    rng = np.random.default_rng(seed)
    pos = rng.random((n, dim)) * (1.0 if dim == 2 else 0.4)
    cell = 0.05
    grid = CellGrid.covering(pos.min(0) - cell, pos.max(0) + cell, cell)
    order, sorted_cell = grid.sort_order(pos, np.arange(n))
    pos = np.ascontiguousarray(pos[order])
    return pos, grid, sorted_cell, rng


def build(builder, pos, grid, sorted_cell, rows):
    return builder.build(pos, rows, sorted_cell % grid.ncx, sorted_cell // grid.ncx,
                         grid.cell_start(sorted_cell), grid.shape3, grid.cell)


@pytest.fixture(autouse=True)
def one_thread():
    # the single-scan build is the one-thread path (a rank of an MPI run, and CI)
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)


@pytest.mark.parametrize("dim", [2, 3])
def test_the_list_holds_exactly_the_pairs_within_the_radius(dim):
    pos, grid, sorted_cell, rng = sorted_cloud(dim, 1500, seed=dim)
    rows = np.flatnonzero(rng.random(len(pos)) < 0.7)
    builder = NeighbourListBuilder()
    build(builder, pos, grid, sorted_cell, rows)           # the first build: two scans
    start, index = build(builder, pos, grid, sorted_cell, rows)   # then one
    r2 = ((pos[:, None, :] - pos[None, :, :]) ** 2).sum(axis=2)
    listed = np.zeros(len(pos), dtype=bool)
    listed[rows] = True
    for i in range(len(pos)):
        mine = index[start[i]:start[i + 1]]
        if not listed[i]:
            assert len(mine) == 0
            continue
        expected = np.flatnonzero((r2[i] <= grid.cell ** 2) & (np.arange(len(pos)) != i))
        # in the sorted arrays (cell, gid) order is index order
        assert np.array_equal(mine, expected), i


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("room", ["one entry", "half the list", "the list", "ten lists"])
def test_one_scan_and_two_scans_give_the_same_list(dim, room):
    pos, grid, sorted_cell, rng = sorted_cloud(dim, 3000, seed=10 + dim)
    for rows in (np.arange(len(pos)), np.flatnonzero(rng.random(len(pos)) < 0.5)):
        two_scans = NeighbourListBuilder()
        start2, index2 = build(two_scans, pos, grid, sorted_cell, rows)
        assert two_scans.previous_entries == len(index2) > 0
        one_scan = NeighbourListBuilder()
        # with too little room the list grows, with too much it is trimmed
        one_scan.previous_entries = {"one entry": 1, "half the list": len(index2) // 2,
                                     "the list": len(index2),
                                     "ten lists": 10 * len(index2)}[room]
        start1, index1 = build(one_scan, pos, grid, sorted_cell, rows)
        assert np.array_equal(start1, start2) and start1.dtype == start2.dtype
        assert np.array_equal(index1, index2) and index1.dtype == index2.dtype
        assert index1.base is None and index1.nbytes == 4 * len(index2)   # trimmed


def test_a_list_of_unsorted_rows_takes_the_two_scans():
    # one scan appends the lists in the order of the rows: rows out of order would put
    # them out of place, so that build is kept for ascending rows
    pos, grid, sorted_cell, _ = sorted_cloud(2, 800, seed=3)
    rows = np.arange(len(pos))[::-1].copy()
    builder = NeighbourListBuilder()
    reference = build(builder, pos, grid, sorted_cell, np.arange(len(pos)))
    start, index = build(builder, pos, grid, sorted_cell, rows)
    assert np.array_equal(start, reference[0]) and np.array_equal(index, reference[1])
