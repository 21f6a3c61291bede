"""The census of the initial particles per cell by lattice arithmetic (parsph.census):
cell for cell the census made by building and binning the particles, for every case file
at off-lattice spacings, the obstacle and cylinder edge cases, grids whose cell faces pass
through lattice points, a translated pivot; a frame turned at
t = 0 falls back to the built census; `parsph info --ranks P` prints the same layout
from either; and SPHERIC Test 2 at 5.6e9 particles gets its 1024-rank layout in
seconds and bounded memory."""
from __future__ import annotations

import numpy as np
import pytest
from test_lattice import CASES, EDGE_CASES, dense, particle_census, scaled
from test_memory_check import GIB, HUGE, parsph as capped_parsph

from parsph import census as census_module
from parsph.case_setup import build_grid, build_motion, plan_layout
from parsph.census import (FactoredCensus, census_bytes, frame_is_identity, lattice_census,
                           streaming_census)
from parsph.cli import main as cli_main
from parsph.config import apply_overrides, case_from_dict, case_to_dict, load_case
from parsph.derivation import derive
from parsph.counting import count_particles
from parsph.lattice import initial_lattice
from parsph.memory_model import format_bytes
from parsph.neighbors import CellGrid
from parsph.parallel.decomposition import CellCensus
from lattice_cases import reference_geometry

# a frame still at rest at t = 0 (ramped rotations) but moved off its pivot: the
# placed positions are not the tank-frame bits, (X - p) + (p + s) rounds
SHIFTED = {2: ["motion.pivot=[0.3719, 0.1137]", "motion.roll.amplitude=3.0",
               "motion.roll.period=1.3", "motion.roll.ramp_periods=2.0",
               "motion.sway.amplitude=0.0131", "motion.sway.period=0.9",
               "motion.sway.phase=90.0", "motion.heave.amplitude=0.0077",
               "motion.heave.period=1.1", "motion.heave.phase=37.0"],
           3: ["motion.pivot=[0.3719, 0.2113, 0.1137]", "motion.rotation_x.amplitude=2.0",
               "motion.rotation_x.period=1.7", "motion.rotation_x.ramp_periods=1.0",
               "motion.rotation_z.amplitude=1.0", "motion.rotation_z.period=2.1",
               "motion.rotation_z.ramp_periods=1.0", "motion.sway.amplitude=0.0131",
               "motion.sway.period=0.9", "motion.sway.phase=90.0",
               "motion.translation_y.amplitude=0.0213", "motion.translation_y.period=1.2",
               "motion.translation_y.phase=-61.0", "motion.heave.amplitude=0.0077",
               "motion.heave.period=1.1", "motion.heave.phase=37.0"]}
# a frame turned at t = 0 (rotations without a ramp, a phase): the fall-back
TURNED = {2: ["motion.roll.amplitude=4.0", "motion.roll.period=1.5", "motion.roll.phase=30.0"],
          3: ["motion.rotation_x.amplitude=3.0", "motion.rotation_x.period=1.5",
              "motion.rotation_x.phase=50.0", "motion.roll.amplitude=2.0",
              "motion.roll.period=1.9", "motion.roll.phase=-20.0"]}


RUNS_DAMBREAK3D = next(p for p in CASES if p.stem == "dambreak3d")


def overridden(case, overrides):
    """`case` with `overrides` applied to its resolved keys."""
    return case_from_dict(apply_overrides(case_to_dict(case), overrides), case.source_dir)


def dim_of(case):
    return 3 if case.tank.shape in ("box", "cylinder") else 2


def named(name, scale=1.0):
    """An edge case of tests/test_lattice.py, or a case file (at `scale` of its dp)."""
    if name in EDGE_CASES:
        return EDGE_CASES[name]()
    path = next(p for p in CASES if p.stem == name)
    return load_case(path) if scale == 1.0 else scaled(path, scale)


def setup(case, grid=None):
    motion = build_motion(case)
    return (grid or build_grid(case, derive(case), motion)), motion


def assert_same_census(got, want):
    assert np.array_equal(got.lo, want.lo)
    assert got.particles.shape == want.particles.shape
    assert np.array_equal(got.particles, want.particles)
    assert np.array_equal(got.work, want.work)


def assert_arithmetic_is_streaming(case, grid=None):
    grid, motion = setup(case, grid)
    got = lattice_census(case, grid, motion)
    assert isinstance(got, FactoredCensus)      # counted, not built
    want = streaming_census(case, grid, motion)
    assert_same_census(got, want)
    counts = count_particles(case)
    assert got.particles.sum() == counts.total
    return got, want


@pytest.mark.parametrize("scale", [1.0, 0.77, 0.61])
@pytest.mark.parametrize("path", CASES, ids=lambda p: p.stem)
def test_the_arithmetic_census_is_the_built_one_for_every_case_file(path, scale):
    case = load_case(path) if scale == 1.0 else scaled(path, scale)
    assert_arithmetic_is_streaming(case)


@pytest.mark.parametrize("name", EDGE_CASES)
def test_the_arithmetic_census_is_the_built_one_for_the_edge_cases(name):
    assert_arithmetic_is_streaming(EDGE_CASES[name]())


def boundary_grid(case, cell_dp):
    """A grid of cells cell_dp x dp whose faces pass through (up to round-off) the placed
    fluid lattice's points: the cells of points on the faces are decided by round-off."""
    dp = case.particles.dp
    grid, motion = setup(case)
    fluid = motion.place(initial_lattice(case).fluid_positions(0, 1), 0.0)[0][0]
    origin = fluid - 7 * cell_dp * dp
    counts = tuple(int(n * grid.cell / (cell_dp * dp)) + 14 for n in grid.counts)
    return CellGrid(tuple(float(v) for v in origin), cell_dp * dp, counts)


@pytest.mark.parametrize("cell_dp", [2.0, 3.0])
@pytest.mark.parametrize("name", ["dambreak3d", "spheric10", "circular_tank",
                                  "two-overlapping-0.027", "cylinder-baffle",
                                  "cylinder-off-lattice"])
def test_points_on_cell_faces_fall_in_the_same_cells(name, cell_dp):
    case = named(name)
    for overrides in ([], SHIFTED[dim_of(case)]):
        shifted = overridden(case, overrides)
        grid = boundary_grid(shifted, cell_dp)
        assert_arithmetic_is_streaming(shifted, grid)
        # many points lie on cell faces to round-off: the grid tests the same float path
        walls, _, fluid = reference_geometry(shifted)
        placed = build_motion(shifted).place(np.concatenate([fluid, walls]), 0.0)[0]
        t = (placed - np.asarray(grid.origin)) / grid.cell
        assert np.sum(np.abs(t - np.round(t)) < 1e-9 * np.abs(t).max()) > len(t) // 10


@pytest.mark.parametrize("name", ["spheric10", "dambreak3d", "spinup",
                                  "cylinder-baffle", "rounded-floating-0.027"])
def test_a_translated_pivot_keeps_the_arithmetic_census(name):
    case = named(name, 0.77)
    case = overridden(case, SHIFTED[dim_of(case)])
    motion = build_motion(case)
    assert frame_is_identity(motion) and motion.is_moving
    walls, _, fluid = reference_geometry(case)
    points = np.concatenate([fluid, walls])
    placed = motion.place(points, 0.0)[0]
    assert not np.array_equal(placed, points)    # the frame moves the points' bits
    got, _ = assert_arithmetic_is_streaming(case)
    # and the particles themselves, binned, cell by cell
    grid, _, _, _, want = particle_census(case)
    for a, b in zip(dense(got, grid.counts), dense(want, grid.counts)):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("name", ["spheric10", "dambreak3d", "circular_tank",
                                  "cylinder-baffle", "two-overlapping-0.04"])
def test_a_frame_turned_at_t0_falls_back_to_the_built_census(name):
    case = named(name)
    case = overridden(case, TURNED[dim_of(case)])
    grid, motion = setup(case)
    assert not frame_is_identity(motion)
    got = lattice_census(case, grid, motion)
    assert isinstance(got, CellCensus)
    _, _, _, _, want = particle_census(case)
    for a, b in zip(dense(got, grid.counts), dense(want, grid.counts)):
        assert np.array_equal(a, b)


def test_a_rotation_too_small_for_the_cosine_still_falls_back():
    # an angle of 1.7e-9 rad: cos rounds to 1 exactly, sin does not vanish, so R is not
    # the identity and the placed cells are not per-axis
    case = overridden(named("dambreak3d"), ["motion.rotation_z.amplitude=1e-7",
                                            "motion.rotation_z.period=1.0",
                                            "motion.rotation_z.phase=90.0"])
    grid, motion = setup(case)
    R = motion.frame(0.0).R
    assert np.array_equal(np.diag(R), np.ones(3)) and not frame_is_identity(motion)
    got = lattice_census(case, grid, motion)
    assert isinstance(got, CellCensus)
    assert_same_census(got, streaming_census(case, grid, motion))


@pytest.mark.parametrize("name", ["two-overlapping-0.027", "cylinder-baffle"])
def test_box_sums_and_layer_work_are_those_of_the_dense_census(name):
    case = EDGE_CASES[name]()
    grid, motion = setup(case)
    got = lattice_census(case, grid, motion)
    want = CellCensus(got.lo, got.particles, got.work)
    rng = np.random.default_rng(40)
    counts = np.asarray(grid.counts)
    boxes = [(np.zeros(3, np.int64), counts)]
    for _ in range(300):
        a, b = rng.integers(-2, counts + 2, (2, 3))
        boxes.append((np.minimum(a, b), np.maximum(a, b) + rng.integers(0, 2, 3)))
    for (f_p, f_w), (d_p, d_w) in [(got.box_sums(), want.box_sums())]:
        for lo, hi in boxes:
            assert f_p.box(lo, hi) == d_p.box(lo, hi)
            assert f_w.box(lo, hi) == d_w.box(lo, hi)
    requests = [(np.maximum(lo, 0), np.minimum(np.maximum(hi, lo + 1), counts), axis)
                for lo, hi in boxes for axis in range(3)]
    requests = [(lo, hi, a) for lo, hi, a in requests if np.all(hi > lo)]
    for x, y in zip(got.layer_work(requests), want.layer_work(requests)):
        assert x.dtype == y.dtype == np.int64 and np.array_equal(x, y)
    for ranks in (2, 7, 64):
        cut, lc = plan_layout(case, grid, got, ranks)
        ref, rc = plan_layout(case, grid, want, ranks)
        assert cut.same_cuts(ref)
        for field in ("owned", "halo", "work", "sent"):
            assert np.array_equal(getattr(lc, field), getattr(rc, field))
        assert lc.neighbours == rc.neighbours


def info_output(capsys, monkeypatch, args, streaming):
    with monkeypatch.context() as m:
        if streaming:
            m.setattr(census_module, "lattice_census", streaming_census)
        assert cli_main(["info", *map(str, args)]) == 0
    # (the memory this machine has left changes from one call to the next)
    return [x for x in capsys.readouterr().out.splitlines()
            if not x.startswith("# memory available")]


INFO = [(path, ranks) for path in CASES for ranks in (3, 16)] + [
    (RUNS_DAMBREAK3D, 64)]


@pytest.mark.parametrize("path,ranks", INFO, ids=lambda v: getattr(v, "stem", str(v)))
def test_info_prints_the_layout_of_the_built_census(path, ranks, capsys, monkeypatch):
    got = info_output(capsys, monkeypatch, [path, "--ranks", ranks], streaming=False)
    want = info_output(capsys, monkeypatch, [path, "--ranks", ranks], streaming=True)
    assert sum(x.startswith(f"# decomposition (rcb) on {ranks} rank(s)") for x in got) == 1
    assert got == want


def test_info_of_a_million_particles_prints_the_layout_of_the_built_census(capsys,
                                                                           monkeypatch):
    # SPHERIC Test 2 at dp = 1.2 cm (0.72e6 particles) on 256 ranks
    args = [RUNS_DAMBREAK3D, "--set", "particles.dp=0.012",
            "--ranks", 256]
    got = info_output(capsys, monkeypatch, args, streaming=False)
    assert sum(x.startswith("# decomposition (rcb) on 256 rank(s)") for x in got) == 1
    assert got == info_output(capsys, monkeypatch, args, streaming=True)


def test_info_lays_out_5_6e9_particles_on_1024_ranks_in_bounded_memory(tmp_path):
    # SPHERIC Test 2 at dp = 0.5 mm: 5,585,062,160 particles, 2049 x 640 x 640 = 8.4e8
    # occupied cells of the 2112 x 702 x 702 grid. Bound: the census holds its
    # histograms (4.5 MB, parsph.census) and the layout O(ranks x neighbours) numbers;
    # the rest is the interpreter with numpy and numba (170 MiB measured). 512 MiB is
    # below even an int8 array over the occupied cells (0.84 GB; a dense int64 census
    # 13.4 GB), so no per-cell array fits under it; the address space is capped at
    # 2 GiB, so an attempt at one fails instead of swapping.
    r, peak = capped_parsph(tmp_path, "info", *HUGE, "--ranks", "1024", cap=2 * GIB)
    assert r.returncode == 0, r.stderr[-2000:]
    out = r.stdout
    total = 5585062160
    assert f"# particles: 5403200000 fluid + 181862160 wall = {total}" in out
    head = next(x for x in out.splitlines() if x.startswith("# decomposition (rcb) on "))
    assert "on 1024 rank(s)" in head
    assert head.split("halo / owned particles ")[1].split(" = ")[0].split(" / ")[1] == \
        str(total)
    owned = next(x for x in out.splitlines() if x.startswith("#   owned per rank: "))
    assert float(owned.split("mean ")[1].split(",")[0]) == pytest.approx(total / 1024,
                                                                          abs=0.05)
    assert "#   rank 0: " in out and "#   rank 1023: " in out
    assert peak < 512 * 2 ** 20, peak


def test_info_of_a_huge_turned_frame_says_why_it_has_no_layout(tmp_path):
    # the fall-back census, dense over the occupied box of the turned 2112 x 702 x 702
    # cells, would need more than this machine has: not attempted
    sets = sum((["--set", s] for s in TURNED[3]), [])
    case = load_case(RUNS_DAMBREAK3D, [HUGE[2], *TURNED[3]])
    grid, motion = setup(case)
    need = census_bytes(case, grid, motion)
    assert need > 40e9
    r, _ = capped_parsph(tmp_path, "info", *HUGE, "--ranks", "4", *sets, cap=2 * GIB)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "# decomposition: not computed (its cuts balance the work of the particles " \
        f"at t = 0; that needs about {format_bytes(need)} for the census of its cells; " \
        "this machine has " in r.stdout
    assert "# decomposition (" not in r.stdout
