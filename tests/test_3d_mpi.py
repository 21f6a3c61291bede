"""The solver in 3-D under mpiexec: rank-count invariance and exact restart of a moving
3-D tank with every scheme on, and rank-count invariance of a 3-D dam break on up to 8
ranks (recursive bisection). (Apart from tests/test_3d.py so that the two pytest workers
of `make test` can run them side by side.)"""
import pytest
from mpitools import ALL_ON, ROOT, RUNS, assert_identical, assert_timeseries_match, run_parsph

from parsph.io.state import read_state

WAVE3D = RUNS / "box_standing_wave.toml"


# ------------------------------------------------------------------------------------
# Rank-count invariance and exact restart of a moving 3-D tank, every scheme on
# ------------------------------------------------------------------------------------

# with the viscosity of water and no-slip walls: their wall velocities in the halo refresh
MOVING_3D = ALL_ON + ["physics.nu=1e-6", "physics.no_slip=true",
                      "fluid.initial_velocity=\"rest\"", "motion.pivot=[0.5, 0.25, 0.0]",
                      "motion.rotation_x.amplitude=4.0", "motion.rotation_x.period=0.5",
                      "motion.roll.amplitude=3.0", "motion.roll.period=0.7",
                      "motion.translation_y.amplitude=0.01", "motion.translation_y.period=0.3",
                      "output.timeseries_every=0.002", "output.fields_every=0.01"]
STEPS = 40


@pytest.fixture(scope="module")
def moving_box_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("moving3d")
    ov = MOVING_3D + [f"time.max_steps={STEPS}"]
    return {n: run_parsph(n, WAVE3D, base / f"n{n}", ov) for n in (1, 3)}


@pytest.mark.parametrize("n", [3])      # (1, 2, 5, 8 ranks: the dam break below)
def test_moving_box_all_schemes_bit_identical(moving_box_runs, n):
    assert_identical(moving_box_runs[1], moving_box_runs[n])
    assert_timeseries_match(moving_box_runs[1], moving_box_runs[n])


def test_moving_box_restart_two_to_three_ranks(moving_box_runs, tmp_path):
    out = tmp_path / "out"
    run_parsph(2, WAVE3D, out, MOVING_3D + [f"time.max_steps={STEPS // 2}"])
    run_parsph(3, WAVE3D, out, [f"time.max_steps={STEPS}"], command="restart")
    assert_identical(moving_box_runs[1], out)
    assert_timeseries_match(moving_box_runs[1], out)


# ------------------------------------------------------------------------------------
# Rank-count invariance of a 3-D dam break: the fluid crosses the boxes of the recursive
# bisection, particles migrate and the cuts move, every scheme on
# ------------------------------------------------------------------------------------

DAMBREAK3D = ROOT / "tests" / "cases" / "dambreak3d_small.toml"
DAMBREAK3D_RANKS = (1, 2, 5, 8)   # 3 ranks: the moving box above


@pytest.fixture(scope="module")
def dambreak3d_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("dambreak3d")
    ov = ALL_ON + ["time.t_end=0.1"]
    return {n: run_parsph(n, DAMBREAK3D, base / f"n{n}", ov) for n in DAMBREAK3D_RANKS}


@pytest.mark.parametrize("n", DAMBREAK3D_RANKS[1:])
def test_dambreak3d_all_schemes_bit_identical(dambreak3d_runs, n):
    assert_identical(dambreak3d_runs[1], dambreak3d_runs[n])
    assert_timeseries_match(dambreak3d_runs[1], dambreak3d_runs[n])
    _, attrs = read_state(dambreak3d_runs[n] / "final.h5", fields=["gid"])
    assert attrs["n_migrated"] > 0
    if n >= 4:
        assert attrs["n_rebalances"] > 0

