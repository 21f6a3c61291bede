"""The initial particles made block by block (parsph.lattice), any range of global ids:
the same bits as the whole-set geometry functions (tests/lattice_cases.reference_geometry)
for every case file, off-lattice spacings and the edge cases of tests/test_counting.py;
the ranges of P ranks put together are the one-rank set, every state field, bit for bit;
and a range costs memory for itself, not for the case."""
from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from parsph.case_setup import build_particles, tank_geometry
from parsph.config import apply_overrides, case_from_dict, load_case, read_case_raw
from parsph.derivation import derive
from parsph.lattice import initial_lattice
from parsph.particles import STATE_FIELDS
from lattice_cases import OVERLAPS, cylinder, reference_geometry

ROOT = Path(__file__).resolve().parent.parent
RUNS = ROOT / "runs"
CASES = sorted(RUNS.glob("*.toml")) + sorted((ROOT / "tests" / "cases").glob("*.toml"))


def assert_same_bits(got, want):
    for name, a, b in zip(("walls", "normals", "fluid"), got, want):
        assert a.dtype == b.dtype == np.float64, name
        assert a.shape == b.shape, name
        assert np.array_equal(a.view(np.int64), b.view(np.int64)), name   # -0.0, NaN too


def scaled(path, scale):
    dp = load_case(path).particles.dp * scale
    raw = apply_overrides(read_case_raw(path), [f"particles.dp={dp!r}"])
    raw["probes"], raw["gauges"] = [], []
    return case_from_dict(raw, str(path.parent))


def dambreak3d(obstacles, dp):
    raw = apply_overrides(read_case_raw(RUNS / "dambreak3d.toml"), [f"particles.dp={dp!r}"])
    raw["obstacles"], raw["probes"] = obstacles, []
    return case_from_dict(raw, str(RUNS))


EDGE_CASES = {
    **{f"{name}-{dp}": (lambda name=name, dp=dp: dambreak3d(
        [{"name": f"ob{i}", **ob} for i, ob in enumerate(OVERLAPS[name])], dp))
       for name in OVERLAPS for dp in (0.04, 0.027)},
    "cylinder": lambda: cylinder(),
    "cylinder-off-lattice": lambda: cylinder(0.013, 0.29, 0.15, 0.1),
    "cylinder-baffle": lambda: cylinder(obstacles=[
        {"name": "baffle", "lo": [-0.02, 0.0, 0.0], "hi": [0.02, 0.08, 0.12]}]),
}


@pytest.mark.parametrize("scale", [1.0, 0.77, 0.61])
@pytest.mark.parametrize("path", CASES, ids=lambda p: p.stem)
def test_blocks_give_the_geometry_of_every_case_file(path, scale):
    case = load_case(path) if scale == 1.0 else scaled(path, scale)
    assert_same_bits(tank_geometry(case), reference_geometry(case))


@pytest.mark.parametrize("name", EDGE_CASES)
def test_blocks_give_the_geometry_of_the_edge_cases(name):
    case = EDGE_CASES[name]()
    assert_same_bits(tank_geometry(case), reference_geometry(case))


def pieces(n, ranks):
    return [(n * r // ranks, n * (r + 1) // ranks) for r in range(ranks)]


def assert_ranges_make_the_whole(case, cuts):
    d = derive(case)
    whole = build_particles(case, d)
    lat = initial_lattice(case)
    parts = [build_particles(case, d, a, b, lattice=lat) for a, b in cuts]
    for name in STATE_FIELDS:
        got = np.concatenate([p.arrays[name] for p in parts])
        want = whole.arrays[name]
        assert got.dtype == want.dtype and got.shape == want.shape, name
        assert np.array_equal(got.view(np.uint8), want.view(np.uint8)), name
    assert np.array_equal(whole.gid, np.arange(lat.n_total))


@pytest.mark.parametrize("ranks", [2, 3, 7])
@pytest.mark.parametrize("path", CASES, ids=lambda p: p.stem)
def test_the_ranges_of_p_ranks_make_the_one_rank_particles(path, ranks):
    case = load_case(path)
    assert_ranges_make_the_whole(case, pieces(initial_lattice(case).n_total, ranks))


@pytest.mark.parametrize("name", ["two-overlapping-0.027", "cylinder-baffle"])
def test_ranges_cut_anywhere(name):
    # cuts inside blocks, on block ends, empty ranges and a range of one particle
    case = EDGE_CASES[name]()
    lat = initial_lattice(case)
    n, nf = lat.n_total, lat.n_fluid
    ends = np.cumsum(lat.fluid.counts)
    rng = np.random.default_rng(7)
    cuts = sorted({0, n, nf, nf + 1, int(ends[len(ends) // 2]), 17, 18,
                   *rng.integers(0, n, 9).tolist()})
    assert_ranges_make_the_whole(case, list(zip(cuts[:-1], cuts[1:])) + [(5, 5)])


def test_a_range_costs_its_share_not_the_case():
    # SPHERIC Test 2 at dp = 12 mm (~7e5 particles): a sixteenth of the gids, as one of
    # 16 ranks makes it, against the whole set
    case = load_case(RUNS / "dambreak3d.toml", ["particles.dp=0.012"])
    d = derive(case)
    lat = initial_lattice(case)
    n = lat.n_total

    def peak(start, stop):
        tracemalloc.start()
        try:
            build_particles(case, d, start, stop, lattice=lat)
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    whole = peak(0, n)
    share = max(peak(a, b) for a, b in pieces(n, 16)[::5])
    # a sixteenth is 6 % of the whole; the blocks it touches (a plane of the fill, a plane
    # of the walls) add a few per cent
    assert share < 0.15 * whole, (share, whole)


# ------------------------------------------------------------------- census
def particle_census(case):
    """The census and the cuts from all the particles, cell by cell (as the first sort of
    a one-rank run sees them)."""
    from parsph.case_setup import build_grid, build_motion
    from parsph.codes import FLUID, WALL
    from parsph.parallel.decomposition import CellCensus, particle_work
    motion = build_motion(case)
    grid = build_grid(case, derive(case), motion)
    walls, _, fluid = reference_geometry(case)
    kind = np.concatenate([np.full(len(fluid), FLUID, np.int8),
                           np.full(len(walls), WALL, np.int8)])
    coords = grid.cell_coords(motion.place(np.concatenate([fluid, walls]), 0.0)[0])
    return grid, motion, coords, particle_work(kind, grid.dim), CellCensus.of_particles(
        coords, particle_work(kind, grid.dim))


def dense(census, counts):
    full_p, full_w = np.zeros(counts, np.int64), np.zeros(counts, np.int64)
    box = tuple(slice(int(a), int(a) + s) for a, s in zip(census.lo, census.work.shape))
    full_p[box], full_w[box] = census.particles, census.work
    return full_p, full_w


@pytest.mark.parametrize("path", CASES, ids=lambda p: p.stem)
def test_the_census_is_the_particles_cell_by_cell_and_cuts_alike(path):
    from parsph.census import lattice_census
    from parsph.parallel.decomposition import bisect, layout_counts, local_layer_work
    case = load_case(path)
    grid, motion, coords, work, want = particle_census(case)
    got = lattice_census(case, grid, motion)
    for a, b in zip(dense(got, grid.counts), dense(want, grid.counts)):
        assert np.array_equal(a, b)
    assert got.particles.sum() == len(work)
    for ranks in (2, 5, 16):
        if ranks > grid.n_cells:
            continue
        cut = bisect(grid.counts, ranks, got.layer_work)
        ref = bisect(grid.counts, ranks, local_layer_work(coords, work))
        assert np.array_equal(cut.lo, ref.lo) and np.array_equal(cut.hi, ref.hi)
        lc = layout_counts(cut, grid.counts, got)
        assert lc.owned.sum() == len(work) and lc.work.sum() == work.sum()
