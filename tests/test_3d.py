"""The solver in 3-D: the kernel and its identities, the still box (pressure,
rest, mass, the load on the tank, the free-surface categories), sloshing modes of a box
and a thin box against the 2-D tank. Its runs under mpiexec (rank-count invariance,
restart) are in tests/test_3d_mpi.py.

The small cases use h = 1.5 dp and 3 wall layers (about 110 neighbours per particle
instead of 270 at h = 2 dp), which keeps the 3-D tests within minutes.
"""
import math

import numpy as np
import pytest
from mpitools import RUNS

from parsph.analysis import open_run
from parsph.config import load_case
from parsph.derivation import derive
from parsph.codes import (FLUID, FREE_SURFACE, INNER, SPLASH, SURFACE_VICINITY, WALL,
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


def test_still_cylinder_tank(tmp_path):
    # the horizontal cylinder (R = 0.15 m = 7.5 dp, 4 spacings between its flat end walls)
    # half full, at rest: over 0.3 s its load on the tank (rings and end walls) is the
    # weight of the liquid within 1 % (measured 0.08 %), nothing is lost, and the settling
    # of the coarse lattice into the curved wall stays slow: kinetic energy below 1e-2 of
    # M g H (measured 4.1e-3). (The lowest-point pressure at this resolution reads +27 %
    # while the lattice settles; the pressure profile is checked in the box.)
    from parsph.config import case_from_dict
    raw = {"time": {"t_end": 0.3}, "output": {"timeseries_every": 0.02},
           "particles": {"dp": 0.02, "hdp": 1.5},
           "tank": {"shape": "cylinder", "radius": 0.15, "centre": [0.0, 0.15],
                    "breadth": 0.08, "y_front": 0.0, "wall_layers": 3},
           "fluid": {"depth": 0.15}}
    case = case_from_dict(raw, str(RUNS))
    Run(case, tmp_path / "out", echo=False).run()
    ds = open_run(tmp_path / "out")
    d = derive(case)
    late = ds.time.values >= 0.15 - 1e-9
    M = float(ds.mass[0])
    weight = M * d.g_abs
    fz = float(ds.force_z.values[late].mean())
    print(f"\nstill cylinder: {int(ds.n_fluid[0])} fluid particles, force_z = {fz:.4f} N "
          f"(weight {weight:.4f} N), max E_k / (M g H) = "
          f"{float(ds.kinetic_energy.max()) / (weight * 0.15):.2e}")
    assert fz == pytest.approx(-weight, rel=0.01)
    assert np.abs(ds.force_x.values[late]).max() < 0.01 * weight
    assert np.abs(ds.force_y.values).max() < 1e-6 * weight       # symmetric in y
    assert float(ds.kinetic_energy.max()) < 1e-2 * weight * 0.15
    assert np.all(ds.n_lost.values == 0) and np.all(ds.mass.values == ds.mass.values[0])


# ------------------------------------------------------------------------------------
# The schemes' corrections in 3-D (twins of tests/test_scheme_kernels.py)
# ------------------------------------------------------------------------------------

def make_solver_3d(pos, rho, extra=(), kind=None, vel=None, normal=None,
                   gravity="[0.0, 0.0, 0.0]"):
    """A solver over given particles (fluid in vacuum by default), with the constants of
    hydrostatic3d (c0 given, gravity off unless given)."""
    from parsph.integrator import Solver
    from parsph.neighbors import CellGrid
    from parsph.parallel import SerialDomain
    from parsph.particles import ParticleSet
    from parsph.rigid_motion import RigidMotion
    case = load_case(HYDRO3D, [f"physics.gravity={gravity}", "physics.sound_speed=10.0",
                               *extra])
    d = derive(case)
    n = len(pos)
    kind = np.full(n, FLUID, np.int8) if kind is None else kind
    ps = ParticleSet(gid=np.arange(n, dtype=np.int64), kind=kind, pos=pos.copy(),
                     vel=np.zeros((n, 3)) if vel is None else vel, rho=rho,
                     mass=np.full(n, d.mass), psi=np.zeros(n), pos_ref=pos.copy(),
                     normal_ref=np.zeros((n, 3)) if normal is None else normal)
    margin = 1.0 + 4 * d.cell_size
    grid = CellGrid.covering(pos.min(axis=0) - margin, pos.max(axis=0) + margin, d.cell_size)
    s = Solver(case, d, ps, RigidMotion(3, (0.0, 0.0, 0.0)), SerialDomain(grid))
    s.preinteraction()
    return s


def cuboid(counts, dp, lo=(0.0, 0.0, 0.0)):
    c = [lo[k] + (np.arange(counts[k]) + 0.5) * dp for k in range(3)]
    X, Y, Z = np.meshgrid(*c, indexing="ij")
    return np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])


def test_fluid_interaction_3d_matches_a_numpy_reference():
    # the 3-D kernels of one stage against the equations written out in numpy (docs/
    # theory.md §3, §4, §6, §9.1): a jittered 10 x 10 x 8 fluid block with random
    # densities, velocities and psi, on a floor of 3 wall layers, gravity on, HPDC on.
    # Dummy-wall pressure (Adami), Riemann momentum with the limiter and the
    # tensile-instability control for fluid and wall pairs, continuity with the
    # Fourtakas diffusion, the HPDC terms: all within 1e-9 of the largest term.
    dp = 0.02
    rng = np.random.default_rng(11)
    fluid = cuboid((10, 10, 8), dp) + rng.uniform(-0.1, 0.1, (800, 3)) * dp
    wall = cuboid((14, 14, 3), dp, lo=(-2 * dp, -2 * dp, -3 * dp))
    pos = np.concatenate([fluid, wall])
    n_f = len(fluid)
    kind = np.r_[np.full(n_f, FLUID), np.full(len(wall), WALL)].astype(np.int8)
    normal = np.zeros((len(pos), 3))
    normal[n_f:, 2] = 1.0
    rho = 1000.0 * (1.0 + rng.uniform(-3e-3, 3e-3, len(pos)))
    vel = np.zeros((len(pos), 3))
    vel[:n_f] = rng.normal(0.0, 0.05, (n_f, 3))
    s = make_solver_3d(pos, rho, ["scheme.hpdc=true"], kind=kind, vel=vel, normal=normal,
                       gravity="[0.0, 0.0, -9.81]")
    p, kc = s.p, s.kc
    p.psi[:] = np.where(p.kind == FLUID, rng.normal(0.0, 2.0, p.n), 0.0)
    s.stage_interaction()
    fl, wl = p.kind == FLUID, p.kind == WALL
    assert np.any(fl & (p.cat == INNER) & (p.press <= 0)) and np.any(fl & (p.press > 0))
    g = np.array([kc.gx, kc.gy, kc.gz])
    diff = p.pos[:, None, :] - p.pos[None, :, :]                      # r_i - r_j
    r2 = (diff ** 2).sum(axis=2)
    r = np.sqrt(r2)
    q = r / kc.h
    inside = (r2 <= kc.support2) & (r2 >= 1e-18)
    Wm = np.where(inside, kc.w_a * (1 - q / 2) ** 4 * (2 * q + 1), 0.0)
    Fm = np.where(inside, kc.f_coef * (1 - q / 2) ** 3, 0.0)
    gamma = 1.0 / kc.inv_gamma
    # dummy-wall pressure
    pf = kc.B * ((p.rho / kc.rho0) ** gamma - 1.0)
    num = ((pf[None, :] + p.rho[None, :] * np.einsum("bfk,k->bf", diff, g)) * Wm)[:, fl]
    pw = np.where(Wm[:, fl].sum(axis=1) > 0, num.sum(axis=1) / np.maximum(
        Wm[:, fl].sum(axis=1), 1e-300), 0.0)
    np.testing.assert_allclose(p.press[wl], pw[wl], rtol=1e-12, atol=1e-9 * np.abs(pw).max())
    press = np.where(fl, pf, pw)
    acc = np.zeros((p.n, 3))
    drho = np.zeros(p.n)
    dpsi = np.zeros(p.n)
    for i in np.flatnonzero(fl):
        tic = press[i] <= 0 and p.cat[i] == INNER
        for j in np.flatnonzero(inside[i] & (fl | wl)):
            d = diff[i, j]
            gw = Fm[i, j] * d
            if fl[j]:
                rho_j = p.rho[j]
                ul, ur = -(p.vel[i] @ d) / r[i, j], -(p.vel[j] @ d) / r[i, j]
            else:
                nj = p.normal[j]
                ul = -(nj @ p.vel[i])
                ur = -ul - 2 * (nj @ p.vel[j])
                rho_j = p.rho[i] * (1 + p.rho[i] * (-(g @ d)) / (press[i] + kc.B)) ** (1 / gamma)
            du = ul - ur
            diss = 0.25 * kc.beta0 * kc.h / r[i, j] * min(max(du, 0.0), kc.c0) * (
                p.rho[i] + rho_j) * du
            pst = (0.5 * (press[j] - press[i]) if tic else 0.5 * (press[i] + press[j])) + diss
            V = p.mass[j] / rho_j
            acc[i] += -2 * V * pst / p.rho[i] * gw
            ugw = (p.vel[i] - p.vel[j]) @ gw
            drho[i] += p.rho[i] * V * ugw
            psi_j = p.psi[j] if fl[j] else 0.0
            acc[i] += -(psi_j - p.psi[i]) * V * gw
            dpsi[i] += kc.c0 ** 2 * V * ugw
            if fl[j]:
                rho_h = kc.rho0 * ((1 + kc.ddt_gz * d[2]) ** (1 / gamma) - 1)
                drho[i] -= kc.ddt_coef * ((rho_j - p.rho[i]) - rho_h) * (d @ gw) / (
                    r2[i, j] + kc.eta2) * V
        dpsi[i] -= kc.hpdc_rate * p.psi[i]
    for name, got, ref in (("acc", p.acc[fl], acc[fl]), ("drho", p.drho[fl], drho[fl]),
                           ("dpsi", p.dpsi[fl], dpsi[fl])):
        err = np.abs(got - ref).max() / np.abs(ref).max()
        print(f"\n3-D fluid interaction vs numpy: {name} max error {err:.2e} of the largest")
        assert err < 1e-9, name


@pytest.fixture(scope="module")
def vacuum_cube():
    """A 9 x 8 x 7 fluid block in vacuum (six free faces, edges and corners), densities
    +-0.5 %, and a three-particle splash far away."""
    dp = 0.02
    pts = cuboid((9, 8, 7), dp)
    splash = np.array([[2.0, 2.0, 2.0], [2.0 + dp, 2.0, 2.0], [2.0, 2.0 + dp, 2.0]])
    pos = np.concatenate([pts, splash])
    rng = np.random.default_rng(7)
    rho = 1000.0 * (1.0 + rng.uniform(-5e-3, 5e-3, len(pos)))
    return make_solver_3d(pos, rho, ['scheme.divergence="vem+"', "scheme.vcs=true"])


def test_vcs_shift_of_linear_pressure_is_exact_3d(vacuum_cube):
    # §7.4 with the 3x3 L: the L-corrected gradient of a linear p is exact on every
    # non-splash particle, faces, edges and corners included (bound 1e-9 relative);
    # without L the free surface misses by O(1); splash particles are not shifted
    s = vacuum_cube
    p = s.p
    assert {SPLASH, FREE_SURFACE, SURFACE_VICINITY, INNER} <= set(np.unique(p.cat))
    g = np.array([2.0e5, -1.2e5, 0.7e5])                 # Pa/m
    p.p_vcs[:] = 3.0e3 + p.pos @ g
    s.corrective_terms(False, p.p_corr, False, True, s.dt)
    shift = p.shift.copy()
    live = p.cat != SPLASH
    expect = -(s.dt ** 2 / p.rho[live])[:, None] * g
    assert np.abs(expect).max() < 0.2 * s.kc.shift_cap
    err = np.abs(shift[live] - expect).max() / np.abs(expect).max()
    print(f"\n3-D VCS shift, linear p: max rel error {err:.2e} over {live.sum()} particles")
    assert err < 1e-9
    assert np.all(shift[~live] == 0.0)
    corr = p.corr.copy()
    p.corr[:] = np.eye(3).ravel()
    s.corrective_terms(False, p.p_corr, False, True, s.dt)
    p.corr[:] = corr
    surf = live & (p.cat == FREE_SURFACE)
    assert surf.sum() >= 100
    raw_err = np.abs(p.shift[surf] - expect[surf[live]]).max() / np.abs(expect).max()
    assert raw_err > 0.1


def test_vem_plus_corrected_gradient_is_exact_3d(vacuum_cube):
    # scheme.vem_plus_gradient = "corrected": a = -(1/rho) L sum V (P_j - P_i) grad W is
    # -grad P / rho for a linear P (1e-9 relative), and 0 for a constant P
    s = vacuum_cube
    p = s.p
    g = np.array([-3.0e4, 1.0e4, 2.0e4])
    p.p_corr[:] = 500.0 + p.pos @ g
    s.corrective_terms(True, p.p_corr, True, False, s.dt)
    live = p.cat != SPLASH
    expect = -g[None, :] / p.rho[live][:, None]
    err = np.abs(p.acc_vem[live] - expect).max() / np.abs(expect).max()
    assert err < 1e-9, err
    p.p_corr[:] = 500.0
    s.corrective_terms(True, p.p_corr, True, False, s.dt)
    assert np.abs(p.acc_vem).max() < 1e-9 * np.abs(expect).max()


def test_ops_free_surface_shift_is_tangential_3d(monkeypatch):
    # the 3-D twin of test_schemes' OPS test: a small 3-D dam break for 150 steps; every
    # free-surface shift is tangential to the surface (|dr . n| <= 1e-12 |dr| + 1e-20 m),
    # on the top (n ~ +z) and on the free front face (n ~ +x) alike, and shifts happen
    from parsph.config import case_from_dict
    raw = {"particles": {"dp": 0.02, "hdp": 1.5},
           "tank": {"shape": "box", "length": 0.4, "breadth": 0.1, "height": 0.3,
                    "x_left": 0.0, "y_front": 0.0, "wall_layers": 3},
           "fluid": {"fill": "column", "column_width": 0.16, "depth": 0.2},
           "scheme": {"shifting": "ops"}}
    s = build_solver(case_from_dict(raw, str(RUNS)))
    real = s.k.ops_shift
    rec = []

    def recording(P, ops_dt, *rest):
        real(P, ops_dt, *rest)
        kind, cat, normal = P.kind, P.cat, P.normal
        fs = (kind == FLUID) & (cat == FREE_SURFACE)
        rec.append((normal[fs].copy(), rest[-1][fs].copy()))

    monkeypatch.setattr(s.k, "ops_shift", recording)
    for _ in range(150):
        s.step()
    n = np.concatenate([r[0] for r in rec])
    dr = np.concatenate([r[1] for r in rec])
    mag = np.sqrt((dr * dr).sum(axis=1))
    along = np.abs((dr * n).sum(axis=1))
    print(f"\n3-D OPS: {len(n)} free-surface particle-steps, {int((mag > 0).sum())} "
          f"shifted, max |dr| {mag.max():.2e} m, max |dr.n| {along.max():.1e} m")
    assert np.all(along <= 1e-12 * mag + 1e-20)
    # teeth: surface particles are shifted (17.5 % of the particle-steps measured: in this
    # narrow column most surface particles lie by a wall or an edge, where the normals of
    # their surface neighbours turn by more than 30 degrees and OPS leaves them), on the
    # top and on the front face
    moved = mag > 0
    assert moved.sum() > 0.1 * len(n)
    assert np.any(moved & (n[:, 2] > 0.9)) and np.any(moved & (n[:, 0] > 0.9))


# ------------------------------------------------------------------------------------
# Sloshing modes of a box, and a thin box against the 2-D tank of its section
# ------------------------------------------------------------------------------------

def zero_crossings(t, y):
    i = np.flatnonzero(np.sign(y[1:]) != np.sign(y[:-1]))
    return t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])


@pytest.mark.parametrize("mode, breadth, t_end", [((1, 0), 0.5, 5.6), ((1, 1), 1.0, 4.7)])
def test_box_standing_wave_frequency(tmp_path, mode, breadth, t_end):
    # the linear mode (m, n) of box_standing_wave.toml started from a flat surface, in the
    # 1 x 0.5 m box for (1, 0) and a 1 x 1 m box for the diagonal (1, 1) (there k H = 2.2,
    # 28 spacings per wavelength): the period between crossings of the still level in the
    # same direction, against omega^2 = g k tanh(k H), k = pi sqrt((m/L)^2 + (n/B)^2),
    # within 2 %. Measured: (1, 0) -1.0 %, (1, 1) +1.1 % over the first full period; over
    # two, -0.3 % and +1.4 % (the diagonal mode's half periods alternate by +-4 %).
    case = load_case(WAVE3D, [f"fluid.mode=[{mode[0]:.1f}, {mode[1]:.1f}]",
                              f"tank.breadth={breadth}", f"time.t_end={t_end}"])
    out = tmp_path / "out"
    Run(case, out, echo=False).run()
    ds = open_run(out)
    d = derive(case)
    L, B = d.tank_extent[0], d.tank_extent[1]
    H, g = case.fluid.depth, d.g_abs
    k = math.pi * math.hypot(mode[0] / L, mode[1] / B)
    period = 2 * math.pi / math.sqrt(g * k * math.tanh(k * H))
    gauge = "left" if mode == (1, 0) else "diagonal"    # (0.1, 0.25) / (0.25, 0.125) m
    t = ds.time.values
    eta = ds[f"elevation_{gauge}"].values
    eta = eta - eta[0]      # the still level as the gauge reads it (flat start)
    crossings = zero_crossings(t[t > 0.1 * period], eta[t > 0.1 * period])
    assert len(crossings) >= 3, crossings
    measured = float(np.mean(crossings[2:] - crossings[:-2]))
    print(f"\nbox mode {mode}: period {measured:.4f} s, linear theory {period:.4f} s "
          f"({100 * (measured / period - 1):+.2f} %)")
    assert measured == pytest.approx(period, rel=0.02)


def thin_box_and_its_section():
    """A 0.3 m long, 0.2 m deep sloshing tank swayed near its first mode: in 2-D, and as a
    3-D box four spacings broad whose side walls y = 0, B only slide (inviscid dummy
    walls: free slip). Returns the two cases."""
    from parsph.config import case_from_dict
    common = {
        "time": {"t_end": 1.0}, "output": {"timeseries_every": 0.01, "fields_every": 0.0},
        "particles": {"dp": 0.02, "hdp": 1.5},
        "fluid": {"depth": 0.2},
        "motion": {"sway": {"amplitude": 0.005, "period": 0.7}},
    }
    tank = {"length": 0.3, "height": 0.24, "x_left": 0.0, "closed_top": False,
            "wall_layers": 3}
    two = dict(common, tank=dict(tank, shape="rectangular"),
               probes=[{"name": "wall", "x": 0.0, "z": 0.1}])
    three = dict(common, tank=dict(tank, shape="box", breadth=0.08, y_front=0.0),
                 probes=[{"name": "wall", "x": 0.0, "y": 0.04, "z": 0.1}])
    return case_from_dict(two, str(RUNS)), case_from_dict(three, str(RUNS))


def test_thin_box_follows_the_2d_tank(tmp_path):
    # over 1.4 sway periods the liquid's centre of gravity and the pressure on the left
    # wall of the thin box follow the 2-D run: cog_x within 10 % of the 2-D swing (its
    # largest excursion from the start; measured 7.9 %, the 3-D swing lagging at the end),
    # the wall pressure within 3 % of rho0 g H after the start-up (measured 0.9 %)
    two, three = thin_box_and_its_section()
    runs = {}
    for name, case in (("2d", two), ("3d", three)):
        Run(case, tmp_path / name, echo=False).run()
        runs[name] = open_run(tmp_path / name)
    a, b = runs["2d"], runs["3d"]
    t = a.time.values                 # the rows fall at the first step past each 0.01 s:

    def on_2d_rows(ds, name):         # the 3-D run's values at the 2-D run's row times
        return np.interp(t, ds.time.values, ds[name].values)

    x2, x3 = a.cog_x.values - a.cog_x.values[0], on_2d_rows(b, "cog_x") - b.cog_x.values[0]
    swing = np.abs(x2).max()
    dev = np.abs(x3 - x2)
    p_ref = 1000.0 * 9.81 * 0.2
    # the sway starts impulsively (its velocity jumps at t = 0): the acoustic pressure wave
    # it sends, rho0 c0 du ~ 900 Pa, rings differently at a probe in 2-D and in 3-D
    # (measured 946 vs 582 Pa at t = 0.04 s) and has decayed by t = 0.2 s; the sloshing
    # pressures are compared after it
    late = t >= 0.2
    dp_wall = np.abs(on_2d_rows(b, "pressure_wall") - a.pressure_wall.values)[late]
    print(f"\nthin box vs 2-D: cog_x swing {swing * 1e3:.3f} mm, max deviation "
          f"{dev.max() * 1e3:.3f} mm ({100 * dev.max() / swing:.1f} %); wall pressure max "
          f"deviation {dp_wall.max():.1f} Pa ({100 * dp_wall.max() / p_ref:.2f} % of rho0 g H)")
    assert swing > 1e-3                  # it really sloshes (millimetres)
    assert dev.max() < 0.10 * swing
    assert dp_wall.max() < 0.03 * p_ref
