"""Particle counts by lattice arithmetic (parsph.counting) against the geometry that
the whole-set geometry functions build (tests/lattice_cases.reference_geometry): every
case file, off-lattice spacings, and the edge cases (obstacles overlapping the fluid or
each other, the cylinder, an open top, a column fill); and a case of 5.6e9 particles
counted without allocating it."""
from __future__ import annotations

import tracemalloc
from pathlib import Path

import pytest

from parsph.case_setup import tank_geometry
from parsph.config import case_from_dict, load_case
from parsph.schema import CaseError
from parsph.counting import count_particles
from lattice_cases import OVERLAPS, cylinder, reference_geometry

ROOT = Path(__file__).resolve().parent.parent
RUNS = ROOT / "runs"
CASES = sorted(RUNS.glob("*.toml")) + sorted((ROOT / "tests" / "cases").glob("*.toml"))


def built(case):
    walls, _, fluid = reference_geometry(case)
    return len(fluid), len(walls)


def assert_counts_match(case):
    counts = count_particles(case)
    assert (counts.fluid, counts.wall) == built(case)
    return counts


@pytest.mark.parametrize("path", CASES, ids=lambda p: p.stem)
def test_counts_of_every_case_file(path):
    case = load_case(path)
    counts = assert_counts_match(case)
    assert counts.total == counts.fluid + counts.wall > 0


# spacings that divide no dimension of the cases (0.77 dp, 0.61 dp): the cut-offs and the
# rounding of tank dimensions and obstacles decide points within round-off of a boundary
@pytest.mark.parametrize("scale", [0.77, 0.61])
@pytest.mark.parametrize("path", CASES, ids=lambda p: p.stem)
def test_counts_at_off_lattice_spacings(path, scale):
    from parsph.config import apply_overrides, read_case_raw
    dp = load_case(path).particles.dp * scale
    raw = apply_overrides(read_case_raw(path), [f"particles.dp={dp!r}"])
    raw["probes"], raw["gauges"] = [], []   # a probe on a wall is off it once it moves
    assert_counts_match(case_from_dict(raw, str(path.parent)))


def dambreak3d(*overrides, obstacles=None, dp=0.04):
    """SPHERIC Test 2 at spacing dp, its obstacle list replaced by `obstacles`."""
    from parsph.config import apply_overrides, read_case_raw
    raw = apply_overrides(read_case_raw(RUNS / "dambreak3d.toml"),
                          [f"particles.dp={dp!r}", *overrides])
    if obstacles is not None:
        raw["obstacles"] = obstacles
        raw["probes"] = []      # the probes sit on the original obstacle's faces
    return case_from_dict(raw, str(RUNS))


def test_obstacle_on_cell_faces_carves_exactly_its_cells():
    # an obstacle inside the column whose faces lie on the fluid lattice's cell faces
    # (multiples of dp = 0.04 m from the walls): x 0.2-0.6, y 0.2-0.52, z 0-0.24 m
    # covers 10 x 8 x 6 = 480 fluid cells; it rests on the floor, so its walls are the
    # 480 points less the core 4 x 2 x 3 deeper than 3 layers below a liquid face
    ob = {"name": "in_column", "lo": [0.2, 0.2, 0.0], "hi": [0.6, 0.52, 0.24]}
    case = dambreak3d(obstacles=[ob])
    counts = assert_counts_match(case)
    plain = count_particles(dambreak3d(obstacles=[]))
    assert counts.carved == 480
    assert counts.fluid == plain.fluid - 480
    assert counts.wall == plain.wall + 480 - 4 * 2 * 3


@pytest.mark.parametrize("dp", [0.04, 0.027])
@pytest.mark.parametrize("name", OVERLAPS)
def test_obstacles_overlapping_the_fluid(name, dp):
    obstacles = [{"name": f"ob{i}", **ob} for i, ob in enumerate(OVERLAPS[name])]
    case = dambreak3d(obstacles=obstacles, dp=dp)
    counts = assert_counts_match(case)
    plain = count_particles(dambreak3d(obstacles=[], dp=dp))
    # carved is what the obstacles took out of the fill
    assert counts.fluid + counts.carved == plain.fluid
    assert (counts.carved == 0) == (name == "outside-fluid")


@pytest.mark.parametrize("dp,depth,radius,breadth", [
    (0.02, 0.15, 0.15, 0.08),      # half full, R = 7.5 dp (tests/test_3d.py)
    (0.013, 0.29, 0.15, 0.1),      # nearly full, off-lattice radius and breadth
    (0.0071, 0.041, 0.1537, 0.05), # shallow
    (0.01, 0.3, 0.15, 0.04),       # full: the fill stops at the top of the circle
])
def test_cylinder(dp, depth, radius, breadth):
    assert_counts_match(cylinder(dp, depth, radius, breadth))


# lattice points on a cut-off circle. The fill lattice rests on the lowest point:
# x = cx + (i + 1/2) dp, z = cz - R + (j + 1/2) dp, which lies on the fill circle of
# radius R - dp/2 when R / dp = ((i + 1/2)^2 + (j + 1/2)^2 - 1/4) / (2 j): 4.125 (i = 2,
# j = 1), 9.0625 (i = 5, j = 2), 10.625 (i = 6, j = 1); with dp = 1/64 m and cz = 0.5 m
# every coordinate is exact in binary, so only the rule (<= r_in) decides them
ON_FILL_CIRCLE = [4.125, 9.0625, 10.625]


@pytest.mark.parametrize("r", ON_FILL_CIRCLE)
def test_points_on_the_fill_circle(r):
    dp = 1 / 64
    radius = r * dp
    raw = {"particles": {"dp": dp}, "tank": {"shape": "circular", "radius": radius,
                                               "centre": [0.0, 0.5], "wall_layers": 4},
           "fluid": {"depth": 2 * radius}}
    assert_counts_match(case_from_dict(raw, str(RUNS)))
    assert_counts_match(cylinder(dp, 2 * radius, radius, 4 * dp, centre=(0.0, 0.5)))


# the end plates' lattice is symmetric about the axis, (a dp, a dp) with a = k + 1/2 at
# sqrt(2) a dp from it: a plate radius R + layers dp = sqrt(2) a dp puts 8 points on it
# (within round-off), which the 1e-9 dp tolerance keeps
ON_CIRCLE = [4.5, 6.5, 7.5, 10.5]


@pytest.mark.parametrize("a", ON_CIRCLE)
def test_points_on_the_end_plate_circle(a):
    dp = 0.01
    radius = (2 ** 0.5 * a - 3) * dp
    assert_counts_match(cylinder(dp, radius, radius, 0.04, layers=3))


def test_obstacle_in_a_cylinder():
    # a baffle on the cylinder's lowest line (resting: the tank bottom is cz - R = 0)
    ob = {"name": "baffle", "lo": [-0.02, 0.0, 0.0], "hi": [0.02, 0.08, 0.12]}
    counts = assert_counts_match(cylinder(obstacles=[ob]))
    assert counts.carved > 0


@pytest.mark.parametrize("shape", ["rectangular", "box"])
@pytest.mark.parametrize("closed_top", [True, False])
@pytest.mark.parametrize("fill", ["level", "column"])
def test_open_or_closed_top_level_or_column(shape, closed_top, fill):
    tank = {"shape": shape, "length": 0.9, "height": 0.5, "breadth": 0.31,
            "closed_top": closed_top, "wall_layers": 3}
    if shape == "rectangular":
        del tank["breadth"]
    raw = {"particles": {"dp": 0.0107, "hdp": 1.5}, "tank": tank,
           "fluid": {"fill": fill, "column_width": 0.33, "depth": 0.2}}
    case = case_from_dict(raw, str(RUNS))
    counts = assert_counts_match(case)
    lid = count_particles(case_from_dict({**raw, "tank": {**tank, "closed_top": True}},
                                         str(RUNS)))
    assert (counts.wall < lid.wall) == (not closed_top)


@pytest.mark.parametrize("dp,depth", [(0.011, 0.093), (0.0093, 0.29), (0.0123, 0.3)])
def test_circular_tank(dp, depth):
    raw = {"particles": {"dp": dp}, "tank": {"shape": "circular", "radius": 0.15,
                                               "centre": [0.0, 0.15], "wall_layers": 4},
           "fluid": {"depth": depth}}
    assert_counts_match(case_from_dict(raw, str(RUNS)))


def test_a_case_too_large_to_build_is_counted_without_allocating_it():
    # SPHERIC Test 2 at dp = 0.5 mm: column 1.228 x 1 x 0.55 m = 2456 x 2000 x 1100
    # fluid points; the box 6440 x 2000 x 2000 with 3 layers: the (6446 x 2006)-point plane
    # under the floor and over the lid (3 each), the ring of 6446 x 2006 - 6440 x 2000 on
    # 2000 planes; the obstacle 322 x 806 x 322 resting on the floor, less its core
    # 316 x 800 x 319
    case = load_case(RUNS / "dambreak3d.toml", ["particles.dp=0.0005"])
    tracemalloc.start()
    try:
        counts = count_particles(case)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    plane = 6446 * 2006
    walls = 6 * plane + 2000 * (plane - 6440 * 2000) + 322 * 806 * 322 - 316 * 800 * 319
    assert counts.fluid == 2456 * 2000 * 1100 == 5_403_200_000
    assert counts.wall == walls == 181_862_160
    assert counts.carved == 0
    # rows only (2000 z planes, 6440 x columns): under 1 MB, where the case is 10^11 B
    assert peak < 2 ** 20


def test_no_fluid_is_refused_as_the_geometry_does():
    # a fill below the first lattice row: both refuse with the same one line
    case = load_case(RUNS / "hydrostatic.toml", ["fluid.depth=0.0001"])
    with pytest.raises(CaseError) as built_error:
        tank_geometry(case)
    with pytest.raises(CaseError) as counted_error:
        count_particles(case)
    assert str(counted_error.value) == str(built_error.value)
    assert str(built_error.value).startswith("fluid:")
