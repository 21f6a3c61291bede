"""Short physics runs checked against analytic values (docs/benchmarks.md §3, §4) and against
exact discrete properties of the scheme (mass, momentum, rigid wall motion).

Budget: about 4 minutes on one core for the whole file. Every simulation runs once in a
module-scoped fixture; the tests then assert on its records.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from parsph.analysis import open_run
from parsph.config import load_case
from parsph.derivation import derive
from parsph.codes import FLUID, WALL
from parsph.simulation import Run, build_solver

RUNS = Path(__file__).resolve().parents[1] / "runs"


def fluid_max_speed(p):
    f = p.kind == FLUID
    v = p.vel[f]
    return float(np.sqrt((v * v).sum(axis=1)).max())


def fluid_momentum(p):
    f = p.kind == FLUID
    return (p.mass[f][:, None] * p.vel[f]).sum(axis=0)


# ------------------------------------------------------------------------------------
# Hydrostatic tank (docs/benchmarks.md §3): dp = 0.02, 1 s
# ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def hydro(tmp_path_factory):
    case = load_case(RUNS / "hydrostatic.toml", ["time.t_end=1.0", "output.fields_every=0.0"])
    out = tmp_path_factory.mktemp("hydrostatic")
    run = Run(case, out, echo=False)
    s = run.solver
    rec = {"umax": 0.0, "pmax": np.zeros(2)}
    step = s.step

    def recording_step(*args):          # track max |u| and |momentum| after every step
        agreed = step(*args)
        rec["umax"] = max(rec["umax"], fluid_max_speed(s.p))
        rec["pmax"] = np.maximum(rec["pmax"], np.abs(fluid_momentum(s.p)))
        return agreed

    s.step = recording_step
    run.run()
    ds = open_run(out)
    return case, derive(case), s, ds, rec


def test_hydrostatic_stays_at_rest(hydro):
    case, d, s, ds, rec = hydro
    H = case.fluid.depth
    # The water must not move. Spurious currents of a WCSPH tank at rest are a few 1e-3
    # of the long-wave speed sqrt(gH) (here 2.2 m/s), largest at the free-surface/wall
    # corners; a leaking corner or a wrong wall pressure starts a free fall,
    # sqrt(2 g dp) = 0.63 m/s within 0.1 s. Bound 0.02 sqrt(gH) = 0.044 m/s.
    print(f"\nhydrostatic: max|u| = {rec['umax']:.4g} m/s = "
          f"{rec['umax'] / math.sqrt(d.g_abs * H):.4g} sqrt(gH)")
    assert rec["umax"] < 0.02 * math.sqrt(d.g_abs * H), rec["umax"]
    # total fluid momentum stays ~0: P = M dz_G/dt of the column's acoustic breathing.
    # Its velocity scale is (g dp/2)/c0 (the pressure error of half a spacing at the
    # surface) ~ 2e-3 m/s = 1e-3 sqrt(gH): bound 2e-3 M sqrt(gH). By symmetry P_x is
    # round-off: 1e-10 M sqrt(gH).
    M = float(ds.mass[0])
    scale = M * math.sqrt(d.g_abs * H)
    print(f"hydrostatic: max|P|/(M sqrt(gH)) = {rec['pmax'] / scale}, max|eta - H| = "
          f"{np.abs(ds.elevation_centre.values - H).max():.3g} m")
    assert rec["pmax"][1] < 2e-3 * scale, rec["pmax"] / scale
    assert rec["pmax"][0] < 1e-10 * scale, rec["pmax"] / scale
    # the free surface stays flat at the still level: gauge within dp/4 of H all along
    elev = ds.elevation_centre.values
    assert np.all(np.abs(elev - H) < 0.25 * case.particles.dp), np.abs(elev - H).max()


def test_hydrostatic_probe_pressures(hydro):
    case, d, s, ds, rec = hydro
    H = case.fluid.depth            # fill height of the particle column: 25 rows x 0.02
    rho0, g = case.physics.rho0, d.g_abs
    late = ds.time.values >= 0.8 - 1e-9           # last 0.2 s: averages out acoustic noise
    assert late.sum() >= 9
    p_bot = float(ds.pressure_bottom.values[late].mean())
    p_mid = float(ds.pressure_mid.values[late].mean())
    z_mid = case.probes[1].z
    assert case.probes[0].z == 0.0 and z_mid == 0.25
    # p(z) = rho0 g (H - z): the bottom carries the weight of the column (its mass is
    # exactly rho0 H per unit width). 2 %: it covers the kernel interpolation at the
    # wall (the bottom probe sits on the wall surface, half its support in the dummy
    # particles) and the residual acoustic oscillation (measured: +0.6 % bias, +-0.1 %
    # oscillation over the last 0.2 s).
    print(f"\nhydrostatic: p_bottom = {p_bot:.2f} Pa ({100 * (p_bot / (rho0 * g * H) - 1):+.3f} %),"
          f" p_mid = {p_mid:.2f} Pa ({100 * (p_mid / (rho0 * g * (H - z_mid)) - 1):+.3f} %)")
    assert p_bot == pytest.approx(rho0 * g * H, rel=0.02)
    assert p_mid == pytest.approx(rho0 * g * (H - z_mid), rel=0.02)


def test_hydrostatic_sensor_model(hydro):
    case, d, s, ds, rec = hydro
    H = case.fluid.depth
    rho0, g = case.physics.rho0, d.g_abs
    late = ds.time.values >= 0.8 - 1e-9
    face = float(ds.pressure_face_surface.values[late].mean())
    window = float(ds.pressure_face_surface_window.values[late].mean())
    offset = float(ds.pressure_mid_fluid_offset.values[late].mean())
    R = 0.5 * case.probes[2].diameter
    assert case.probes[2].z == H and case.probes[2].x == case.tank.x_left
    # A 0.2 m face across the free surface: the mean of rho0 g (H - z) over the wetted
    # half of the disc, the dry half at 0 Pa, is 2 rho0 g R / (3 pi) = 208.2 Pa. A face
    # weighted uniformly along z instead of by the disc's chords would read
    # rho0 g R / 4 = 245 Pa (+18 %). 3 %: the free surface is smeared over h = 0.04 m
    # (measured: -1.6 %).
    exact = 2 * rho0 * g * R / (3 * math.pi)
    print(f"\nhydrostatic sensor: face across the surface {face:.2f} Pa "
          f"({100 * (face / exact - 1):+.2f} %), over 0.2 s {window:.2f} Pa, "
          f"fluid only 1.5 h from the wall {offset:.2f} Pa")
    assert face == pytest.approx(exact, rel=0.03)
    # still water: the mean over 0.2 s is the same reading (the acoustic ringing is
    # +-0.2 % of it)
    assert window == pytest.approx(face, rel=0.01)
    # fluid only, 1.5 h into the water at mid-depth: rho0 g (H - z), as the point probe
    z = case.probes[4].z
    assert offset == pytest.approx(rho0 * g * (H - z), rel=0.02)


def test_hydrostatic_load_is_the_weight(hydro):
    # the force of the liquid on the tank walls (per metre of span) is its weight within
    # 1 % (the reaction to the fluid-wall pressure exchange; fluid-fluid forces cancel in
    # pairs), the horizontal force vanishes by symmetry, and the moment about the pivot
    # (the origin, the tank's lower left corner) is the weight's at the centre x = 0.5 m
    case, d, s, ds, rec = hydro
    late = ds.time.values >= 0.8 - 1e-9
    weight = float(ds.mass[0]) * d.g_abs
    fz = float(ds.force_z.values[late].mean())
    print(f"\nhydrostatic: force_z = {fz:.3f} N/m, weight {weight:.3f} N/m "
          f"({100 * (-fz / weight - 1):+.3f} %)")
    assert fz == pytest.approx(-weight, rel=0.01)
    assert np.abs(ds.force_x.values).max() < 1e-6 * weight
    assert float(ds.moment_y.values[late].mean()) == pytest.approx(0.5 * weight, rel=0.01)


def test_hydrostatic_mass_and_volume(hydro):
    case, d, s, ds, rec = hydro
    n0 = int(ds.n_fluid[0])
    assert n0 == 50 * 25
    # no particle lost, mass bit-equal (masses are never changed and no particle leaves)
    assert np.all(ds.n_lost.values == 0) and s.n_lost == 0
    assert np.all(ds.n_fluid.values == n0)
    assert np.all(ds.mass.values == ds.mass.values[0])
    assert float(ds.mass[0]) == pytest.approx(n0 * d.mass, rel=1e-14)
    # Volume sum m/rho: the initial density already holds the hydrostatic compression,
    # g H / (2 c0^2) = 1.25e-3 relative on average. A spurious drift of the mean density
    # would show here; bound 1e-4, 8 % of the whole compression of the column.
    v = ds.volume.values
    print(f"\nhydrostatic: max volume drift {np.abs(v / v[0] - 1.0).max():.3g}")
    assert np.abs(v / v[0] - 1.0).max() < 1e-4, np.abs(v / v[0] - 1.0).max()


# ------------------------------------------------------------------------------------
# Linear standing wave (docs/benchmarks.md §4): g = 1, L = 2, H = 1, k = pi
# ------------------------------------------------------------------------------------

def zero_crossings(t, y):
    """Times of sign changes of y, by linear interpolation."""
    i = np.flatnonzero(np.sign(y[1:]) != np.sign(y[:-1]))
    return t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])


@pytest.fixture(scope="module")
def standing_wave():
    from parsph.diagnostics import Diagnostics
    case = load_case(RUNS / "standing_wave.toml")
    s = build_solver(case)
    g = s.d.g_abs
    L, H = case.tank.length, case.fluid.depth
    k = 2 * math.pi / L                   # wavelength = tank length (docs/benchmarks.md §4)
    assert k == pytest.approx(math.pi)
    omega = math.sqrt(g * k * math.tanh(k * H))
    T = 2 * math.pi / omega
    diag = Diagnostics(s)
    ts, proj, energy, et, elev = [], [], [], [], []

    def sample():
        p = s.p
        f = p.kind == FLUID
        x, z = p.pos[f, 0] - case.tank.x_left, p.pos[f, 1]
        m, u = p.mass[f], p.vel[f]
        ts.append(s.time)
        # projection of u on the mode's horizontal velocity sin(kx) cosh(kz): ~ cos(wt)
        proj.append(float((m * u[:, 0] * np.sin(k * x) * np.cosh(k * z)).sum()))
        energy.append(float(0.5 * (m * (u * u).sum(axis=1)).sum() + (m * g * z).sum()))

    sample()
    ke0 = energy[0] - float((s.p.mass * g * s.p.pos[:, 1])[s.p.kind == FLUID].sum())
    while s.time < 1.35 * T:
        s.step()
        sample()
        if s.step_count % 25 == 0:
            row = diag.row()
            et.append(s.time)
            elev.append(row["elevation_left"] - row["elevation_centre"])
    return dict(case=case, s=s, T=T, omega=omega, t=np.array(ts), proj=np.array(proj),
                E=np.array(energy), ke0=ke0, et=np.array(et), elev=np.array(elev))


def test_standing_wave_period(standing_wave):
    sw = standing_wave
    T = sw["T"]
    assert T == pytest.approx(3.5516, rel=1e-4)       # the case file's comment
    # u ~ cos(wt): zero crossings at T/4, 3T/4, 5T/4. The full period from the first to
    # the third one, each half period, and the phase of the first crossing must be
    # within 3 % of linear theory (finite amplitude eps = 0.1 shifts the frequency by
    # O(eps^2) ~ 1 %, the resolution H/dp = 25 and the weak compressibility by ~1 %).
    tc = zero_crossings(sw["t"], sw["proj"])
    assert len(tc) >= 3, tc
    assert sw["proj"][0] > 0
    T_meas = tc[2] - tc[0]
    print(f"\nstanding wave: T = {T_meas:.4f} s vs linear {T:.4f} s "
          f"({100 * (T_meas / T - 1):+.2f} %), crossings {tc[:3]}")
    assert T_meas == pytest.approx(T, rel=0.03), (T_meas, T)
    assert np.diff(tc[:3]) == pytest.approx([T / 2, T / 2], rel=0.03)
    assert tc[0] == pytest.approx(T / 4, rel=0.03)
    # the free-surface elevation (gauge at x = 0.1 minus gauge at x = 1, a cos(kx)
    # mode: ~ A (cos(0.1 pi) + 1) sin(wt)) oscillates with the same period: its first
    # two zero crossings (t = T/2, T) are half a period apart (3 %; the gauge samples
    # every 25 steps, 0.02 s = 0.6 % of T).
    ec = zero_crossings(sw["et"], sw["elev"])
    assert len(ec) >= 2, ec
    print(f"standing wave: elevation half period {ec[1] - ec[0]:.4f} s (T/2 = {T / 2:.4f})")
    assert ec[1] - ec[0] == pytest.approx(T / 2, rel=0.03)
    # and its amplitude is the linear one, A = eps H / 2 = 0.05: peak of
    # eta(0.1) - eta(1) = A (cos(0.1 pi) + 1) = 0.0976 within 20 % (gauge interpolation
    # of the kernel sum over a dp = 0.04 surface; a wrong K would be off by its factor).
    A = sw["case"].fluid.wave_epsilon * sw["case"].fluid.depth / 2
    first = sw["et"] < 0.5 * sw["T"]
    peak = np.abs(sw["elev"][first]).max()
    print(f"standing wave: elevation peak {peak:.4f} m vs {A * (math.cos(0.1 * math.pi) + 1):.4f}")
    assert peak == pytest.approx(A * (math.cos(0.1 * math.pi) + 1), rel=0.2)


def test_standing_wave_energy_does_not_grow(standing_wave):
    sw = standing_wave
    E, t, ke0 = sw["E"], sw["t"], sw["ke0"]
    dE = E - E[0]                         # mechanical energy relative to the initial one
    assert ke0 == pytest.approx(1.25, rel=0.05)   # 1/2 rho g A^2 L/2 for A = 0.05
    # Instantaneous: KE + PE exchange energy with the elastic energy of the weakly
    # compressible fluid and the discrete PE of the particle lattice near the surface
    # differs from 1/2 rho g eta^2 by O(dp): an excursion of a few % of the wave energy
    # (measured +2.5 %). An unstable scheme would grow without bound: bound +5 %.
    assert dE.max() < 0.05 * ke0, dE.max() / ke0
    # Phase-matched, one period apart (same wave shape, so the lattice and elastic
    # contributions cancel): at the first and third zero crossings of u (T/4 and 5T/4,
    # all energy potential, same sign of the elevation), and at t = 0 and t = T (all
    # kinetic, T measured) the energy must not have increased. Tolerance 0.5 % of the
    # wave energy for the sampling (one step, 2e-4 T); the inviscid scheme only
    # dissipates (the Riemann limiter).
    tc = zero_crossings(t, sw["proj"])
    Ec = np.interp(tc, t, dE)
    print(f"\nstanding wave: KE0 = {ke0:.4f} J/m, max dE/KE0 = {dE.max() / ke0:+.4f}, "
          f"dE/KE0 at crossings {Ec / ke0}, at T {np.interp(tc[2] - tc[0], t, dE) / ke0:+.4f},"
          f" end {dE[-1] / ke0:+.4f}")
    assert Ec[2] < Ec[0] + 0.005 * ke0, Ec / ke0
    T_meas = tc[2] - tc[0]
    assert np.interp(T_meas, t, dE) < 0.005 * ke0, np.interp(T_meas, t, dE) / ke0
    # and over the whole run: the last 0.1 T holds less energy than the first 0.1 T
    T = sw["T"]
    assert dE[t > t[-1] - 0.1 * T].mean() < dE[t < 0.1 * T].mean() + 0.005 * ke0


# ------------------------------------------------------------------------------------
# Rotating tank (SPHERIC Test 10 at dp = 7.5 mm, runs/demo.toml): rigid wall motion
# ------------------------------------------------------------------------------------

N_ROT_STEPS = 2000


@pytest.fixture(scope="module")
def rotating():
    case = load_case(RUNS / "demo.toml", [f"time.max_steps={N_ROT_STEPS}"])
    s = build_solver(case)
    f0 = s.p.kind == FLUID
    gid0 = np.sort(s.p.gid[f0])
    mass0 = float(s.p.mass[f0].sum())
    checks = []
    max_angle = 0.0
    while s.step_count < N_ROT_STEPS:
        s.step()
        max_angle = max(max_angle, abs(s.motion.angles(s.time)["y"][0]))
        if s.step_count % 50 == 0 or s.step_count == N_ROT_STEPS:
            p = s.p
            w = p.kind == WALL
            x = s.motion.place(p.pos_ref[w], s.time)[0]
            checks.append((s.time, bool(np.array_equal(p.pos[w], x))))
    return dict(case=case, s=s, gid0=gid0, mass0=mass0, checks=checks, max_angle=max_angle)


def test_rotating_walls_follow_rigid_motion_exactly(rotating):
    s, case = rotating["s"], rotating["case"]
    # the tank really turned: 2000 steps are 0.31 s of the table, theta ~ 2 deg
    assert math.degrees(rotating["max_angle"]) > 1.0
    # every wall particle sits exactly (bit for bit) on the rigidly rotated reference
    # geometry, at every checked step: positions are computed from X_ref, never
    # integrated, so there is no drift at all
    assert all(ok for _, ok in rotating["checks"]), [t for t, ok in rotating["checks"]
                                                       if not ok]
    p = s.p
    w = p.kind == WALL
    assert w.sum() == 1568
    x, v, _ = s.motion.place(p.pos_ref[w], s.time)
    assert np.array_equal(p.pos[w], x)
    assert np.array_equal(p.vel[w], v)         # walls carry the exact rigid velocity
    # rotation about the pivot preserves the distance to it: round-off only (1e-12 m)
    piv = np.asarray(case.motion.pivot)
    d = np.hypot(*(p.pos[w] - piv).T)
    d0 = np.hypot(*(p.pos_ref[w] - piv).T)
    print(f"\nrotating: max angle {math.degrees(rotating['max_angle']):.3f} deg, "
          f"t = {s.time:.4f} s, max | |x-pivot| - |X-pivot| | = {np.abs(d - d0).max():.3g} m")
    assert np.abs(d - d0).max() < 1e-12
    # and the pairwise wall distances too (rigid body), checked on a subset
    idx = np.arange(0, w.sum(), 37)
    a, a0 = p.pos[w][idx], p.pos_ref[w][idx]
    da = np.hypot(*(a[:, None] - a[None]).transpose(2, 0, 1))
    da0 = np.hypot(*(a0[:, None] - a0[None]).transpose(2, 0, 1))
    assert np.abs(da - da0).max() < 1e-12


def test_rotating_mass_conserved(rotating):
    s = rotating["s"]
    p = s.p
    f = p.kind == FLUID
    assert s.n_lost == 0
    # the same particles (by global id) and the same mass, bit for bit
    assert np.array_equal(np.sort(p.gid[f]), rotating["gid0"])
    assert float(p.mass[f].sum()) == rotating["mass0"]
    # and the sloshing has started: the fluid moves with the tank (|u| of order
    # omega r ~ 0.1 m/s), i.e. this was not a trivial run
    assert fluid_max_speed(p) > 0.01


# ------------------------------------------------------------------------------------
# Still water in the SPHERIC geometry, tank at rest (motion off), 1 s
# ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def still_spheric():
    case = load_case(RUNS / "demo.toml", ['motion.roll_table.file=""', "time.t_end=1.0"])
    s = build_solver(case)
    assert not s.motion.is_moving
    f = s.p.kind == FLUID
    n0 = int(f.sum())
    M = float(s.p.mass[f].sum())
    umax, pmax = 0.0, np.zeros(2)
    while s.time < case.time.t_end:
        s.step()
        umax = max(umax, fluid_max_speed(s.p))
        pmax = np.maximum(pmax, np.abs(fluid_momentum(s.p)))
    return dict(case=case, s=s, n0=n0, M=M, umax=umax, pmax=pmax)


def test_still_water_spheric_stays_still(still_spheric):
    r = still_spheric
    case, s = r["case"], r["s"]
    d = s.d
    dp = case.particles.dp
    # no particle may leak out of the closed tank (this once caught a corner leak)
    assert s.n_lost == 0
    assert int((s.p.kind == FLUID).sum()) == r["n0"]
    # The spurious velocity at the free-surface/wall corner scales with the particle size,
    # ~0.08 sqrt(g dp) (measured here and in the hydrostatic tank); a particle leaking
    # through a wall would fall freely, sqrt(2 g dp) = 1.4 sqrt(g dp). Bound
    # 0.15 sqrt(g dp) = 0.041 m/s (= 0.04 sqrt(g H)).
    print(f"\nstill SPHERIC: max|u| = {r['umax']:.4g} m/s = "
          f"{r['umax'] / math.sqrt(d.g_abs * dp):.3g} sqrt(g dp), lost {s.n_lost}")
    assert r["umax"] < 0.15 * math.sqrt(d.g_abs * dp), r["umax"]
    # all fluid inside the tank interior, below the initial top row + dp/2
    p = s.p
    f = p.kind == FLUID
    x_in = 0.5 * case.tank.length
    assert np.all(np.abs(p.pos[f, 0]) < x_in) and np.all(p.pos[f, 1] > 0.0)
    assert p.pos[f, 1].max() < case.fluid.depth


def test_still_water_spheric_momentum(still_spheric):
    r = still_spheric
    case, s = r["case"], r["s"]
    scale = r["M"] * math.sqrt(s.d.g_abs * case.fluid.depth)
    # Closed fixed tank at rest: the fluid momentum is M dz_G/dt of the column's acoustic
    # breathing, started by the initial pressure mismatch rho0 g (H_fill - H_column)
    # (depth 0.093 m vs 12 rows x 7.5 mm = 0.090 m): velocity scale
    # g (H_fill - H_column) / c0 = 1.5e-3 m/s = 1.6e-3 sqrt(gH). Bound 5e-3 M sqrt(gH).
    # P_x vanishes by the left-right symmetry of the set-up: round-off, 1e-10.
    print(f"\nstill SPHERIC: max|P|/(M sqrt(gH)) = {r['pmax'] / scale}")
    assert r["pmax"][1] < 5e-3 * scale, r["pmax"] / scale
    assert r["pmax"][0] < 1e-10 * scale, r["pmax"] / scale


# ------------------------------------------------------------------------------------
# Isolated fluid patch, no walls, no gravity: linear momentum to round-off
# ------------------------------------------------------------------------------------

def _free_solver(case, pos, rho, vel):
    from parsph.integrator import Solver
    from parsph.motion import TankMotion
    from parsph.neighbors import CellGrid
    from parsph.parallel import SerialDomain
    from parsph.particles import ParticleSet
    d = derive(case)
    n = len(pos)
    ps = ParticleSet(gid=np.arange(n, dtype=np.int64), kind=np.full(n, FLUID, np.int8),
                     pos=pos.copy(), vel=vel, rho=rho, mass=np.full(n, d.mass),
                     psi=np.zeros(n), pos_ref=pos.copy(), normal_ref=np.zeros((n, 2)))
    margin = 1.0
    grid = CellGrid.covering(pos.min(axis=0) - margin, pos.max(axis=0) + margin,
                             d.cell_size)
    return Solver(case, d, ps, TankMotion(), SerialDomain(grid))


@pytest.mark.parametrize("extra", [(), ("physics.alpha=0.1", "physics.nu=1e-3")],
                         ids=["riemann+ddt", "with-viscosity"])
def test_isolated_patch_momentum_round_off(extra):
    # A case file cannot describe a fluid without walls, so only the constants come from
    # the case (gravity off, c0 = 10 m/s) and the particles are built here: a 60 x 7 strip
    # (free surface all round) with random velocities (20 % of the drift) and random
    # densities (p > 0 and < 0 appear). Every pair term of the momentum equation
    # (Riemann P*, limiter, viscosities) is antisymmetric, so sum m u is conserved to
    # round-off: 1e-13 of sum m |u| over 300 steps (measured ~1e-15).
    # The strip is 7 rows thick so that no particle is "inner" (category 3): the
    # tensile-instability control (P* = (p_j - p_i)/2 for inner particles with p <= 0,
    # docs/theory.md §4.1) is not antisymmetric and is kept out of this test on purpose.
    dp = 0.02
    case = load_case(RUNS / "hydrostatic.toml", [f"particles.dp={dp}",
                                                  "physics.gravity=[0.0, 0.0]",
                                                  "physics.sound_speed=10.0", *extra])
    xs = (np.arange(60) + 0.5) * dp
    zs = (np.arange(7) + 0.5) * dp
    X, Z = np.meshgrid(xs, zs)
    pos = np.column_stack([X.ravel(), Z.ravel()])
    n = len(pos)
    rng = np.random.default_rng(0)
    vel = np.array([0.05, -0.03]) + 0.02 * rng.standard_normal((n, 2))
    rho = 1000.0 * (1.0 + 0.005 * rng.random(n))
    s = _free_solver(case, pos, rho, vel)
    p = s.p
    P0 = (p.mass[:, None] * p.vel).sum(axis=0)
    scale = float((p.mass * np.hypot(p.vel[:, 0], p.vel[:, 1])).sum())
    # TIC needs cat_i == 3 at the start of a step; count inner particles before each step
    worst, n_inner = 0.0, int((p.cat[p.kind == FLUID] == 3).sum())
    for _ in range(300):
        s.step()
        P = (p.mass[:, None] * p.vel).sum(axis=0)
        worst = max(worst, float(np.abs(P - P0).max()) / scale)
        n_inner += int((p.cat[p.kind == FLUID] == 3).sum())
    assert s.n_lost == 0
    print(f"\nisolated patch: max |P - P0| / sum m|u| = {worst:.3g}")
    assert n_inner == 0                  # precondition: the TIC branch never ran
    assert worst < 1e-13, worst
    # the particles did interact (momentum was exchanged between them)
    assert np.abs(p.vel - vel.mean(axis=0)).max() > 1e-3


# ------------------------------------------------------------------------------------
# Zero gravity is a valid case (derivation.derive accepts it with sound_speed given)
# ------------------------------------------------------------------------------------

def test_zero_gravity_case_builds_with_uniform_density():
    # derivation.derive explicitly supports |g| = 0 when physics.sound_speed is given, and
    # the hydrostatic density for g = 0 is simply rho0. Setting up such a case must work.
    case = load_case(RUNS / "hydrostatic.toml", ["physics.gravity=[0.0, 0.0]",
                                                  "physics.sound_speed=10.0"])
    s = build_solver(case)
    f = s.p.kind == FLUID
    np.testing.assert_array_equal(s.p.rho[f], case.physics.rho0)
