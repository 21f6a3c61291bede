"""The Verlet neighbour list (parsph/neighbors.py): every pair closer than the radius and no
other, each particle's neighbours in (cell, gid) order, and the same list from the two
ways of building it (two parallel scans, or one scan that appends into room sized by the
previous build), whatever that room. The kernels sum over the list in its order, so a list
that differed in order alone would change the last bits of a run (docs/design.md
property 2). The same for the cell table of one rank's box (its box grown by one cell
layer, what its owned and halo particles occupy): the lists and the probe sums it gives
are those of a table of the whole grid, bit for bit."""
import numba
import numpy as np
import pytest

from parsph.codes import FLUID, WALL
from parsph.kernels import probes
from parsph.kernels.record import KernelConstants, Particles
from parsph.kernels.wendland import kernel_constants
from parsph.neighbors import CellGrid, NeighbourListBuilder, table_of_sorted
from parsph.parallel.decomposition import in_box


def sorted_cloud(dim, n, seed):
    """Random points in (cell, gid) order with their grid and cell data; radius = cell."""
    rng = np.random.default_rng(seed)
    pos = rng.random((n, dim)) * (1.0 if dim == 2 else 0.4)
    cell = 0.05
    grid = CellGrid.covering(pos.min(0) - cell, pos.max(0) + cell, cell)
    order, sorted_cell = grid.sort_order(pos, np.arange(n))
    pos = np.ascontiguousarray(pos[order])
    return pos, grid, sorted_cell, rng


def build(builder, pos, grid, sorted_cell, rows, box=None):
    """The list of `rows` with the cell table of `box` (lo, hi; default the whole grid)."""
    table, cell_x, cell_row = table_of_sorted(grid, sorted_cell, *(box or grid.whole_box()))
    return builder.build(pos, rows, cell_x, cell_row, table.start, table.shape, grid.cell)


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


# a rank's box as fractions of the grid's cells along each axis: inside, touching the
# grid's lower or upper faces (where the grown box is clipped), or the whole grid (one rank)
RANK_BOXES = {"inside": (0.3, 0.6), "at the lower corner": (0.0, 0.45),
              "at the upper corner": (0.55, 1.0), "the whole grid": (0.0, 1.0)}


def rank_share(grid, pos, where):
    """(lo, hi, glo, ghi, held, owned) of a rank whose box is RANK_BOXES[where]: the box,
    the box grown by one cell layer and clipped to the grid (Blocks.halo_box), the points
    of the grown box (owned + halo, a mask over `pos`) and the owned ones (rows of held)."""
    counts = np.asarray(grid.counts, np.int64)
    a, b = RANK_BOXES[where]
    lo = np.floor(a * counts).astype(np.int64)
    hi = np.maximum(np.ceil(b * counts).astype(np.int64), lo + 1)
    glo, ghi = np.maximum(lo - 1, 0), np.minimum(hi + 1, counts)
    held = in_box(grid.cell_coords(pos), glo, ghi)
    owned = np.flatnonzero(in_box(grid.cell_coords(pos[held]), lo, hi))
    return lo, hi, glo, ghi, held, owned


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("where", RANK_BOXES)
def test_the_table_of_a_rank_box_gives_the_lists_of_one_rank(dim, where):
    # a rank holds the particles of its box grown by one layer and lists its owned ones
    # with the table of the grown box alone: each owned particle's list, as global ids,
    # is its list on one rank (the whole cloud, the table of the whole grid), in order
    pos, grid, sorted_cell, _ = sorted_cloud(dim, 6000, seed=20 + dim)
    n = len(pos)
    whole = build(NeighbourListBuilder(), pos, grid, sorted_cell, np.arange(n))
    lo, hi, glo, ghi, held, owned = rank_share(grid, pos, where)
    gid = np.flatnonzero(held)          # in the sorted cloud, global id = index
    order, rank_cell = grid.sort_order(pos[held], gid)
    assert np.array_equal(order, np.arange(len(gid)))   # a subset keeps (cell, gid) order
    rank_pos = np.ascontiguousarray(pos[held])
    table = table_of_sorted(grid, rank_cell, glo, ghi)[0]
    assert len(table.start) == np.prod(ghi - glo) + 1
    if where == "the whole grid":
        assert len(owned) == len(gid) == n
    else:
        assert 100 < len(owned) < len(gid) < n
    builder = NeighbourListBuilder()
    for build_no in range(2):           # two scans, then one (the previous build's room)
        start, index = build(builder, rank_pos, grid, rank_cell, owned, (glo, ghi))
        for i in owned:
            mine = gid[index[start[i]:start[i + 1]]]
            g = gid[i]
            assert np.array_equal(mine, whole[1][whole[0][g]:whole[0][g + 1]]), (build_no, i)
        unlisted = np.setdiff1d(np.arange(len(gid)), owned)
        assert np.all(start[unlisted + 1] == start[unlisted])
        # the rank's particles with the whole grid's table: the same list
        reference = build(NeighbourListBuilder(), rank_pos, grid, rank_cell, owned)
        assert np.array_equal(start, reference[0]) and np.array_equal(index, reference[1])


def test_a_table_refuses_particles_outside_its_box_or_out_of_order():
    # a particle beyond the box would be counted into another cell's range or beyond the
    # table, and particles out of cell order would make the ranges wrong: the caller's
    # broken invariant is an error
    pos, grid, sorted_cell, _ = sorted_cloud(3, 500, seed=5)
    coords = grid.cell_coords(pos)
    lo = np.array([c.min() for c in coords])
    hi = np.array([c.max() + 1 for c in coords])
    table = table_of_sorted(grid, sorted_cell, lo, hi)[0]     # the occupied cells' box
    assert table.start[-1] == len(pos)
    for a in range(3):
        one = np.eye(3, dtype=np.int64)[a]
        with pytest.raises(ValueError, match="outside the cell box"):
            table_of_sorted(grid, sorted_cell, lo + one, hi)
        with pytest.raises(ValueError, match="outside the cell box"):
            table_of_sorted(grid, sorted_cell, lo, hi - one)
    changes = np.flatnonzero(np.diff(sorted_cell))
    k = changes[len(changes) // 2]                  # the last particle of its cell
    swapped = sorted_cell.copy()
    swapped[k], swapped[k + 1] = sorted_cell[k + 1], sorted_cell[k]
    with pytest.raises(ValueError, match=f"particle {k + 1} of .* out of order"):
        table_of_sorted(grid, swapped, lo, hi)


def probe_sums(grid, pos, kind, box, points, kc):
    """(S, sum f V W) at `points` over the particles `pos` (sorted), with the cell table
    of `box`: values f = 1 + x, mass 1, rho 1 + 0.1 z, walls included."""
    n, dim = pos.shape
    _, sorted_cell = grid.sort_order(pos, np.arange(n))
    table = table_of_sorted(grid, sorted_cell, *box)[0]
    zeros = np.zeros((n, dim))
    P = Particles(pos=pos, vel=zeros, rho=1.0 + 0.1 * pos[:, -1], press=np.zeros(n),
                  mass=np.ones(n), psi=np.zeros(n), kind=kind, cat=np.zeros(n, np.int8),
                  normal=zeros, wall_acc=zeros, corr=np.zeros((n, dim * dim)),
                  wall_vel_visc=zeros)
    out_sum, out_value = np.zeros(len(points)), np.zeros(len(points))
    probes.build(dim).shepard_at_points(points, P, 1.0 + pos[:, 0], True, grid.origin3,
                                        1.0 / grid.cell, grid.shape3, table.lo,
                                        table.shape, table.start, kc, out_value, out_sum)
    return out_sum, out_value


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("where", RANK_BOXES)
def test_probe_sums_from_a_rank_box_table_are_those_of_one_rank(dim, where):
    # a probe point is summed by the rank owning its cell, over its particles in the 3^D
    # cells around it, which the grown box holds: the one-rank sums, bit for bit. Any
    # other point, near the box, far from it or outside the grid, reads no cell beyond
    # the table and meets only the box's particles (no particle: zero sums)
    pos, grid, _, rng = sorted_cloud(dim, 6000, seed=30 + dim)
    kind = np.where(rng.random(len(pos)) < 0.8, FLUID, WALL).astype(np.int8)
    h = 0.4 * grid.cell                         # support 2h within a cell
    w_a = kernel_constants(h, dim)[0]
    kc = KernelConstants(*[0.0] * len(KernelConstants._fields))._replace(
        h=h, inv_h=1.0 / h, w_a=w_a, support=2 * h, support2=(2 * h) ** 2)
    lo, hi, glo, ghi, held, _ = rank_share(grid, pos, where)
    lower, upper = np.array(grid.origin), np.array(grid.upper)
    points = lower - 2 * grid.cell + rng.random((3000, dim)) * (upper - lower + 4 * grid.cell)
    one_rank = probe_sums(grid, pos, kind, grid.whole_box(), points, kc)
    rank_pos = np.ascontiguousarray(pos[held])
    rank = probe_sums(grid, rank_pos, kind[held], (glo, ghi), points, kc)
    rank_whole_table = probe_sums(grid, rank_pos, kind[held], grid.whole_box(), points, kc)
    mine = in_box(grid.cell_coords(points), lo, hi) & grid.inside(points)
    assert mine.sum() > 20 and np.count_nonzero(one_rank[0][mine]) > 10
    for k in range(2):
        assert np.array_equal(rank[k][mine], one_rank[k][mine])
        assert np.array_equal(rank[k], rank_whole_table[k])
    outside = ~in_box(grid.cell_coords(points), glo - 1, ghi + 1) | ~grid.inside(points)
    assert outside.any() and not rank[0][outside].any()


@pytest.mark.parametrize("counts, gid_top", [((40, 30, 20), 10**6),       # one packed key
                                             ((3000, 3000, 3000), 2**40)])  # two keys
def test_sort_order_is_cell_then_gid_at_any_grid_size(counts, gid_top):
    """sort_order gives the lexicographic (cell, gid) order whether the pair fits in one
    63-bit key or not: 2.7e10 cells and gids of 41 bits do not (a key cell << 40 | gid
    overflowed beyond 2^23 cells, sorting a 3-D grid of the dam break at dp = 2.5 mm out
    of cell order)."""
    rng = np.random.default_rng(5)
    n = 5000
    grid = CellGrid((0.0, 0.0, 0.0), 1.0, counts)
    pos = rng.random((n, 3)) * np.array(counts)
    pos[: n // 2] = pos[n // 2:]          # pairs in one cell, told apart by gid alone
    gid = rng.choice(gid_top, size=n, replace=False).astype(np.int64)
    order, sorted_cell = grid.sort_order(pos, gid)
    cell = grid.cell_index(pos)
    expected = sorted(range(n), key=lambda i: (int(cell[i]), int(gid[i])))
    assert grid.n_cells > 2**23 or counts[0] == 40
    np.testing.assert_array_equal(order, expected)
    np.testing.assert_array_equal(sorted_cell, cell[expected])
