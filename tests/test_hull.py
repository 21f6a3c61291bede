"""The cell grid from the case alone: parsph.hull.extreme_points against all
the initial particles that case_setup.tank_geometry builds, bit for bit (per-axis
extremes, the farthest distance from pivots inside and outside the tank, the CellGrid of
case_setup.build_grid under the case's motion and others), for every case file at three
spacings and the edge cases of tests/test_counting.py; and the few points it takes for a
case far too large to build."""
from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from parsph.case_setup import (build_grid, build_motion, check_ranks,
                               plan_layout, tank_geometry)
from parsph.census import lattice_census
from parsph.config import apply_overrides, case_from_dict, load_case, read_case_raw
from parsph.derivation import derive
from parsph.schema import CaseError, case_dim
from parsph.hull import extreme_points, obstacle_corners
from parsph.motion import Harmonic
from parsph.rigid_motion import RigidMotion
from lattice_cases import OVERLAPS as COUNTING_OVERLAPS, cylinder

ROOT = Path(__file__).resolve().parent.parent
RUNS = ROOT / "runs"
CASES = sorted(RUNS.glob("*.toml")) + sorted((ROOT / "tests" / "cases").glob("*.toml"))


def all_particles(case):
    walls, _, fluid = tank_geometry(case)
    return np.concatenate([fluid, walls])


def farthest(points, pivot):
    """The largest distance from `pivot`, as RigidMotion.swept_bounds computes it."""
    return float(np.sqrt(((points - pivot) ** 2).sum(axis=1)).max())


def pivots(case, pos):
    """The case's pivot, the tank's centre and corners, a wall point, and points outside
    the tank on every side, near and far."""
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    span, mid = hi - lo, 0.5 * (lo + hi)
    out = [np.asarray(case.motion.pivot, float), mid, lo, hi, pos[-1], lo - 0.37 * span,
           hi + 3.1 * span, lo - 40.0 * span, mid + np.r_[7.3 * span[0], -span[1:] * 0.5]]
    rng = np.random.default_rng(40)
    out += list(lo + rng.uniform(-2.0, 3.0, (6, len(lo))) * span)
    return out


def motions(case, pivot_list):
    """The case's own motion, none, a translation only, and rotations (about every axis
    of the dimension, with translations) about each pivot."""
    dim = case_dim(case)
    axes = ("y",) if dim == 2 else ("x", "y", "z")
    shift = {a: Harmonic(0.013 * (i + 1), 1.7) for i, a in enumerate(("x", "z") if dim == 2
                                                                       else ("x", "y", "z"))}
    out = [build_motion(case), RigidMotion(dim, pivot_list[0]),
           RigidMotion(dim, pivot_list[0], {}, shift)]
    for p in pivot_list[:6]:
        out.append(RigidMotion(dim, p, {a: Harmonic(0.1, 1.3) for a in axes}, shift))
    return out


def assert_same_hull(case):
    """extreme_points are exact particles with the extremes and farthest distances of
    them all, and give the same grid under every motion."""
    pos = all_particles(case)
    ext = extreme_points(case)
    assert ext.dtype == np.float64 and ext.ndim == 2 and ext.shape[1] == pos.shape[1]
    rows = {r.tobytes() for r in np.ascontiguousarray(pos)}
    assert all(r.tobytes() in rows for r in ext), "not an initial particle position"
    assert ext.min(axis=0).tobytes() == pos.min(axis=0).tobytes()
    assert ext.max(axis=0).tobytes() == pos.max(axis=0).tobytes()
    piv = pivots(case, pos)
    for p in piv:
        assert farthest(ext, p) == farthest(pos, p), p
    d = derive(case)
    for m in motions(case, piv):
        assert build_grid(case, d, m) == build_grid(case, d, m, pos), m.pivot
    return pos, ext


def at_spacing(path, scale):
    dp = load_case(path).particles.dp * scale
    raw = apply_overrides(read_case_raw(path), [f"particles.dp={dp!r}"])
    raw["probes"], raw["gauges"] = [], []   # a probe on a wall is off it at another dp
    return case_from_dict(raw, str(path.parent))


# the case's dp and two spacings that divide no dimension of the cases (so the rounding of
# the tank and the obstacles and the cut-offs decide points within round-off)
@pytest.mark.parametrize("scale", [1.0, 0.77, 0.61])
@pytest.mark.parametrize("path", CASES, ids=lambda p: p.stem)
def test_every_case_file(path, scale):
    pos, ext = assert_same_hull(at_spacing(path, scale))
    assert len(ext) < 0.2 * len(pos)


# ------------------------------------------------------------------- edge cases
def dambreak3d(obstacles, dp=0.04, *overrides):
    raw = apply_overrides(read_case_raw(RUNS / "dambreak3d.toml"),
                          [f"particles.dp={dp!r}", *overrides])
    raw["obstacles"], raw["probes"] = obstacles, []
    return case_from_dict(raw, str(RUNS))


def circular(dp, depth, radius=0.15, centre=(0.0, 0.15), layers=4):
    raw = {"particles": {"dp": dp}, "tank": {"shape": "circular", "radius": radius,
                                               "centre": list(centre), "wall_layers": layers},
           "fluid": {"depth": depth}}
    return case_from_dict(raw, str(RUNS))


# tests/test_counting.py's obstacles in the 3-D dam break, and one against a wall and the lid
OVERLAPS = {**COUNTING_OVERLAPS,
            "against-wall-and-top": [{"lo": [3.0, 0.0, 0.5], "hi": [3.2, 0.3, 0.99]}]}


@pytest.mark.parametrize("dp", [0.04, 0.027])
@pytest.mark.parametrize("name", OVERLAPS)
def test_obstacles(name, dp):
    obstacles = [{"name": f"ob{i}", **ob} for i, ob in enumerate(OVERLAPS[name])]
    assert_same_hull(dambreak3d(obstacles, dp))
    # an open top: the obstacle touching the lid's height reaches the side walls' top row
    assert_same_hull(dambreak3d(obstacles, dp, "tank.closed_top=false"))


@pytest.mark.parametrize("dp,depth,radius,breadth", [
    (0.02, 0.15, 0.15, 0.08),      # half full, R = 7.5 dp
    (0.013, 0.29, 0.15, 0.1),      # nearly full, off-lattice radius and breadth
    (0.0071, 0.041, 0.1537, 0.05), # shallow
    (0.01, 0.3, 0.15, 0.04),       # full
])
def test_cylinder(dp, depth, radius, breadth):
    assert_same_hull(cylinder(dp, depth, radius, breadth))


# the end plates' lattice points on the plate circle R + layers dp (kept by 1e-9 dp), and
# fill lattice points on the fill circle R - dp/2 (tests/test_counting.py)
@pytest.mark.parametrize("a", [4.5, 6.5, 7.5, 10.5])
def test_points_on_the_end_plate_circle(a):
    dp = 0.01
    radius = (2 ** 0.5 * a - 3) * dp
    assert_same_hull(cylinder(dp, radius, radius, 0.04, layers=3))


@pytest.mark.parametrize("r", [4.125, 9.0625, 10.625])
def test_points_on_the_fill_circle(r):
    dp = 1 / 64
    assert_same_hull(circular(dp, 2 * r * dp, r * dp, (0.0, 0.5)))
    assert_same_hull(cylinder(dp, 2 * r * dp, r * dp, 4 * dp, centre=(0.0, 0.5)))


def test_obstacles_in_a_cylinder():
    baffle = {"name": "baffle", "lo": [-0.02, 0.0, 0.0], "hi": [0.02, 0.07, 0.12]}
    assert_same_hull(cylinder(obstacles=[baffle]))
    # the configuration admits an obstacle in a corner of the circle's bounding square:
    # its corner particle is the farthest from the tank's centre, beyond the wall
    corner = {"name": "corner", "lo": [0.1, 0.0, 0.2], "hi": [0.15, 0.08, 0.3]}
    case = cylinder(dp=0.01, obstacles=[corner])
    pos, ext = assert_same_hull(case)
    centre = np.array([0.0, 0.04, 0.15])
    assert farthest(obstacle_corners(case, case.obstacles[0]), centre) == \
        farthest(pos, centre) > farthest(extreme_points(cylinder(dp=0.01)), centre)


@pytest.mark.parametrize("shape", ["rectangular", "box"])
@pytest.mark.parametrize("closed_top", [True, False])
@pytest.mark.parametrize("fill,depth", [("level", 0.2), ("column", 0.2), ("level", 0.5),
                                        ("column", 0.5)])
def test_open_or_closed_top_level_or_column(shape, closed_top, fill, depth):
    # depth 0.5 = tank.height: with an open top the fluid's top row is the walls'
    tank = {"shape": shape, "length": 0.9, "height": 0.5, "breadth": 0.31,
            "closed_top": closed_top, "wall_layers": 3}
    if shape == "rectangular":
        del tank["breadth"]
    raw = {"particles": {"dp": 0.0107, "hdp": 1.5}, "tank": tank,
           "fluid": {"fill": fill, "column_width": 0.33, "depth": depth}}
    assert_same_hull(case_from_dict(raw, str(RUNS)))


@pytest.mark.parametrize("dp,depth", [(0.011, 0.093), (0.0093, 0.29), (0.0123, 0.3)])
def test_circular_tank(dp, depth):
    assert_same_hull(circular(dp, depth))


# ------------------------------------------------------------------- size
@pytest.mark.parametrize("case", [
    # SPHERIC Test 2 at dp = 0.5 mm: 5.59e9 particles (tests/test_counting.py)
    lambda: load_case(RUNS / "dambreak3d.toml", ["particles.dp=0.0005"]),
    # a cylinder of R = 1500 dp, 4.4e9 particles
    lambda: cylinder(dp=1e-4, depth=0.15, radius=0.15, breadth=0.2, layers=3),
], ids=["box", "cylinder"])
def test_a_case_too_large_to_build_gets_its_grid(case):
    case = case()
    tracemalloc.start()
    try:
        ext = extreme_points(case)
        grid = build_grid(case, derive(case), build_motion(case))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # the box: 8 corners of the tank, 8 of the obstacle; the cylinder: its outer ring
    # (round(2 pi 1502.5) = 9,440 particles) on 2 slices, and on 2 plates both ends of
    # 2 x 1,503 rows (|z| = (j + 1/2) dp, j < 1,503, all within R + 3 dp)
    assert len(ext) == (16 if case.tank.shape == "box" else 2 * 9440 + 2 * 2 * 2 * 1503)
    assert grid.n_cells > 1e6
    assert peak < 4 * 2 ** 20


# ------------------------------------------------------------------- ranks
@pytest.mark.parametrize("method", ["rcb", "slabs"])
@pytest.mark.parametrize("path,dp", [("hydrostatic.toml", 0.05), ("hydrostatic3d.toml", 0.06)])
def test_check_ranks_refuses_what_no_particles_can_share(path, dp, method):
    # check_ranks (the restart's check, no particles) refuses the rank counts above the
    # grid's cells (columns), with the words of the cut of the t = 0 particles, which
    # refuses those and, where the work puts its cuts, some more
    case = load_case(RUNS / path, [f"particles.dp={dp}", f"parallel.decomposition={method!r}"])
    motion = build_motion(case)
    grid = build_grid(case, derive(case), motion)
    census = lattice_census(case, grid, motion)
    capacity = grid.ncx if method == "slabs" else grid.n_cells
    for ranks in sorted({*range(2, capacity + 3, max(1, capacity // 20)), capacity,
                         capacity + 1}):
        try:
            plan_layout(case, grid, census, ranks, with_counts=False)
            initial = None
        except CaseError as e:
            initial = str(e)
        if ranks <= capacity:
            check_ranks(case, grid, ranks)
            continue
        with pytest.raises(CaseError) as refused:
            check_ranks(case, grid, ranks)
        assert str(refused.value) == initial
        assert f"{ranks} ranks but the grid has only {capacity} " in initial
