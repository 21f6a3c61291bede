"""The solver in 3-D (issue 14): the kernel and its identities, the still box (pressure,
rest, mass, the load on the tank, the free-surface categories), sloshing modes of a box,
and rank-count invariance and exact restart of a moving 3-D tank with every scheme on.

The small cases use h = 1.5 dp and 3 wall layers (about 110 neighbours per particle
instead of 270 at h = 2 dp), which keeps the 3-D tests within minutes.
"""
import math

import numpy as np
import pytest
from mpitools import (ALL_ON, RUNS, assert_identical, assert_timeseries_match, run_parsph)

from parsph.analysis import open_run
from parsph.config import derive, load_case
from parsph.kernels import (FLUID, FREE_SURFACE, INNER, SPLASH, SURFACE_VICINITY, WALL,
                            WALL_VICINITY)
from parsph.kernels.wendland import kernel_constants, wendland_f, wendland_w
from parsph.simulation import Run, build_solver

HYDRO3D = RUNS / "hydrostatic3d.toml"
WAVE3D = RUNS / "box_standing_wave.toml"


# ------------------------------------------------------------------------------------
# Kernel
# ------------------------------------------------------------------------------------

def test_wendland_3d_integral_is_one():
    # 4 pi int_0^2h W(r) r^2 dr = 1 with a_3 = 21 / (16 pi h^3) (Simpson, 2001 points)
    h = 0.03
    a, _, _ = kernel_constants(h, 3)
    assert a == pytest.approx(21.0 / (16.0 * math.pi * h ** 3), rel=1e-15)
    r = np.linspace(0.0, 2.0 * h, 2001)
    w = np.array([wendland_w(x, 1.0 / h, a) for x in r]) * 4.0 * math.pi * r * r
    simpson = (r[1] - r[0]) / 3.0 * (w[0] + w[-1] + 4.0 * w[1:-1:2].sum() + 2.0 * w[2:-1:2].sum())
    assert simpson == pytest.approx(1.0, abs=1e-12)


def test_wendland_3d_F_is_derivative_over_r():
    h = 0.03
    a, fc, _ = kernel_constants(h, 3)
    for q in (0.1, 0.7, 1.3, 1.9):
        r, e = q * h, 1e-7 * h
        dwdr = (wendland_w(r + e, 1 / h, a) - wendland_w(r - e, 1 / h, a)) / (2 * e)
        assert wendland_f(r, 1 / h, fc) == pytest.approx(dwdr / r, rel=1e-6)


def lattice_3d(n_half, dp):
    """Cubic lattice points (i, j, k) dp, |i|, |j|, |k| <= n_half, the origin included."""
    c = np.arange(-n_half, n_half + 1) * dp
    X, Y, Z = np.meshgrid(c, c, c, indexing="ij")
    return np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])


@pytest.mark.parametrize("hdp", [1.5, 2.0])
def test_lattice_identities_3d(hdp):
    # On a full cubic lattice around a particle: sum_j V W = 1 (the kernel's partition of
    # unity, to the lattice quadrature error), sum_j V grad W = 0 (symmetry: round-off)
    # and the position divergence -sum_j V r_ij . grad W = 3 = D.
    dp = 0.01
    h = hdp * dp
    a, fc, _ = kernel_constants(h, 3)
    pts = lattice_3d(int(math.ceil(2 * hdp)) + 1, dp)
    r = np.sqrt((pts * pts).sum(axis=1))
    inside = r <= 2 * h
    V = dp ** 3
    w = np.array([wendland_w(x, 1 / h, a) for x in r[inside]])
    f = np.array([wendland_f(x, 1 / h, fc) for x in r[inside]])
    d = -pts[inside]                     # r_i - r_j with i at the origin
    print(f"\nh = {hdp} dp: sum V W = {V * w.sum():.6f}, "
          f"<div r> = {-V * (f * (d * d).sum(axis=1)).sum():.6f}")
    assert V * w.sum() == pytest.approx(1.0, abs=5e-3)     # 1.0031 at h = 1.5 dp
    assert np.abs(V * (f[:, None] * d).sum(axis=0)).max() < 1e-10 / dp
    assert -V * (f * (d * d).sum(axis=1)).sum() == pytest.approx(3.0, abs=1e-2)


# ------------------------------------------------------------------------------------
# A still box
# ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def still_box():
    """The solver of hydrostatic3d.toml at t = 0 (categories, L, normals computed)."""
    return build_solver(load_case(HYDRO3D))


def test_correction_matrix_is_the_identity_inside_3d(still_box):
    # M_i = -sum_j V_j F r_ij (x) r_ij = I on a full lattice: L = M^-1 = I (3x3, row-major)
    s = still_box
    p = s.p
    dp, h = s.case.particles.dp, s.d.h
    x, y, z = p.pos[:, 0], p.pos[:, 1], p.pos[:, 2]
    L, B = s.d.tank_extent[0], s.d.tank_extent[1]
    deep = ((p.kind == FLUID) & (x > 2 * h) & (x < L - 2 * h) & (y > 2 * h) & (y < B - 2 * h)
            & (z > 2 * h) & (z < s.case.fluid.depth - 2 * h - dp))
    assert deep.sum() >= 20
    np.testing.assert_allclose(p.corr[deep], np.tile(np.eye(3).ravel(), (deep.sum(), 1)),
                               atol=2e-2)
    assert np.abs(p.posdiv[deep] - 3.0).max() < 2e-2


def test_free_surface_categories_still_box(still_box):
    # one free-surface layer (the top row; wall vicinity where it meets a wall), its
    # vicinity below within 2h - dp/2, inner particles everywhere else, no splash
    s = still_box
    p = s.p
    fl = p.kind == FLUID
    dp, h = s.case.particles.dp, s.d.h
    x, y, z, cat = p.pos[fl, 0], p.pos[fl, 1], p.pos[fl, 2], p.cat[fl]
    rows = np.round(z / dp - 0.5).astype(int)
    top = rows.max()
    L, B = s.d.tank_extent[0], s.d.tank_extent[1]
    near_wall = np.minimum.reduce([x, L - x, y, B - y]) + 0.5 * dp < 1.8 * dp
    assert np.all(cat[(rows == top) & ~near_wall] == FREE_SURFACE)
    assert np.all(cat[(rows == top) & near_wall] == WALL_VICINITY)
    assert not np.any(cat[rows < top] == FREE_SURFACE)        # nothing inside is surface
    assert not np.any(cat == SPLASH)
    below = top - rows                                         # rows under the surface
    vicinity = (below >= 1) & (below * dp < 2 * h - 0.5 * dp)
    assert np.all(np.isin(cat[vicinity & ~near_wall], [SURFACE_VICINITY]))
    assert np.all(cat[(below * dp >= 2 * h - 0.5 * dp)] == INNER)
    assert np.all(p.cat[p.kind == WALL] == WALL_VICINITY)
    # the normals of the surface layer point up. Near a side wall they lean away from it
    # (the walls count as C = 0 in grad C, §8.3: 2-D shows it within 4h); this box is only
    # 6.7h wide, so: more than 2h from the walls, tilted by less than 0.01 rad (measured
    # 8.4e-4)
    surf = (cat == FREE_SURFACE) & (np.minimum.reduce([x, L - x, y, B - y]) > 2 * h)
    assert surf.sum() >= 20
    n = p.normal[fl][surf]
    assert np.abs(n[:, :2]).max() < 1e-2 and np.all(n[:, 2] > 0.9999)


@pytest.fixture(scope="module")
def hydro3d(tmp_path_factory):
    out = tmp_path_factory.mktemp("hydro3d") / "out"
    case = load_case(HYDRO3D, ["time.t_end=0.6", "output.fields_every=0"])
    Run(case, out, echo=False).run()
    return case, derive(case), open_run(out)


def test_hydrostatic_box_pressure_rest_and_mass(hydro3d):
    case, d, ds = hydro3d
    H, rho0, g = case.fluid.depth, case.physics.rho0, d.g_abs
    late = ds.time.values >= 0.4 - 1e-9
    # p(z) = rho0 g (H - z) at the bottom (on the wall surface) and at mid depth: 2 %, as
    # in 2-D (measured: +0.6 % at both after the first 0.2 s)
    for name, z in (("bottom", 0.0), ("mid", 0.1)):
        p = float(ds[f"pressure_{name}"].values[late].mean())
        print(f"\n3-D hydrostatic: p_{name} = {p:.2f} Pa "
              f"({100 * (p / (rho0 * g * (H - z)) - 1):+.3f} %)")
        assert p == pytest.approx(rho0 * g * (H - z), rel=0.02)
    # at rest: kinetic energy below that of a uniform 0.01 sqrt(gH) motion
    M = float(ds.mass[0])
    assert float(ds.kinetic_energy.max()) < 0.5 * M * (0.01 * math.sqrt(g * H)) ** 2
    # mass bit-equal, nothing lost; the volume sum m/rho drifts by less than 1e-4
    assert np.all(ds.mass.values == ds.mass.values[0])
    assert float(ds.mass[0]) == pytest.approx(int(ds.n_fluid[0]) * d.mass, rel=1e-14)
    assert np.all(ds.n_lost.values == 0)
    v = ds.volume.values
    assert np.abs(v / v[0] - 1).max() < 1e-4


def test_hydrostatic_box_load_is_the_weight(hydro3d):
    # the vertical force of the liquid on the tank is its weight within 1 % (measured
    # 0.01 %); the horizontal ones vanish by symmetry; the moment about the pivot (the
    # origin, at the tank's corner) is that of the weight at the centre of the box
    case, d, ds = hydro3d
    late = ds.time.values >= 0.4 - 1e-9
    weight = float(ds.mass[0]) * d.g_abs
    fz = float(ds.force_z.values[late].mean())
    print(f"\n3-D hydrostatic: force_z = {fz:.3f} N, weight {weight:.3f} N")
    assert fz == pytest.approx(-weight, rel=0.01)
    assert np.abs(ds.force_x.values).max() < 1e-6 * weight
    assert np.abs(ds.force_y.values).max() < 1e-6 * weight
    x_c = case.tank.x_left + 0.5 * d.tank_extent[0]
    y_c = case.tank.y_front + 0.5 * d.tank_extent[1]
    assert float(ds.moment_y.values[late].mean()) == pytest.approx(x_c * weight, rel=0.01)
    assert float(ds.moment_x.values[late].mean()) == pytest.approx(-y_c * weight, rel=0.01)
    assert np.abs(ds.moment_z.values).max() < 1e-6 * weight * x_c


# ------------------------------------------------------------------------------------
# Rank-count invariance and exact restart of a moving 3-D tank, every scheme on
# ------------------------------------------------------------------------------------

MOVING_3D = ALL_ON + ["fluid.initial_velocity=\"rest\"", "motion.pivot=[0.5, 0.25, 0.0]",
                      "motion.rotation_x.amplitude=4.0", "motion.rotation_x.period=0.5",
                      "motion.roll.amplitude=3.0", "motion.roll.period=0.7",
                      "motion.translation_y.amplitude=0.01", "motion.translation_y.period=0.3",
                      "output.timeseries_every=0.002", "output.fields_every=0.01"]
STEPS = 40


@pytest.fixture(scope="module")
def moving_box_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("moving3d")
    ov = MOVING_3D + [f"time.max_steps={STEPS}"]
    return {n: run_parsph(n, WAVE3D, base / f"n{n}", ov) for n in (1, 2, 3)}


@pytest.mark.parametrize("n", [2, 3])
def test_moving_box_all_schemes_bit_identical(moving_box_runs, n):
    assert_identical(moving_box_runs[1], moving_box_runs[n])
    assert_timeseries_match(moving_box_runs[1], moving_box_runs[n])


def test_moving_box_restart_two_to_three_ranks(moving_box_runs, tmp_path):
    out = tmp_path / "out"
    run_parsph(2, WAVE3D, out, MOVING_3D + [f"time.max_steps={STEPS // 2}"])
    run_parsph(3, WAVE3D, out, [f"time.max_steps={STEPS}"], command="restart")
    assert_identical(moving_box_runs[1], out)
    assert_timeseries_match(moving_box_runs[1], out)
