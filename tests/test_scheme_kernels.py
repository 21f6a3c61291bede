"""Unit-level checks of the enhanced schemes (VEM, VEM+, HPDC, VCS, OPS; docs/theory.md §5-§8,
§12) against values computed independently here, in numpy, on hand-made lattices.

Every check builds a `Solver` on a small particle set (the hydrostatic case file with
gravity off supplies the constants h, mass, c0, ...), then either runs the solver's own
passes (`preinteraction`, `scheme_preinteraction`, `stage_interaction`) or calls one
kernel directly, and compares with an O(N^2) numpy evaluation of the spec's formula.
Budget: a few seconds (after numba's cache is warm).
"""
from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from parsph.config import load_case
from parsph.derivation import derive
from parsph.codes import FLUID, WALL

RUNS = Path(__file__).resolve().parents[1] / "runs"
HYDRO = RUNS / "hydrostatic.toml"

DP = 0.02          # lattice spacing [m]
H = 2.0 * DP       # h = 2 dp
C0 = 10.0          # sound speed given in the case [m/s]
RHO0 = 1000.0


# ------------------------------------------------------------------------------------
# Helpers
# ------------------------------------------------------------------------------------

def free_case(extra=()):
    """Constants of the hydrostatic case file at dp = 0.02, gravity off, c0 = 10 m/s."""
    return load_case(HYDRO, [f"particles.dp={DP!r}", "physics.gravity=[0.0, 0.0]",
                             f"physics.sound_speed={C0!r}", *extra])


def make_solver(case, pos, kind=None, rho=None, vel=None, normal=None):
    from parsph.integrator import Solver
    from parsph.motion import TankMotion
    from parsph.neighbors import CellGrid
    from parsph.parallel import SerialDomain
    from parsph.particles import ParticleSet
    d = derive(case)
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    n = len(pos)
    kind = np.full(n, FLUID, np.int8) if kind is None else np.asarray(kind, np.int8)
    rho = np.full(n, case.physics.rho0) if rho is None else np.asarray(rho, np.float64)
    vel = np.zeros((n, 2)) if vel is None else np.asarray(vel, np.float64)
    normal = np.zeros((n, 2)) if normal is None else np.asarray(normal, np.float64)
    ps = ParticleSet(gid=np.arange(n, dtype=np.int64), kind=kind, pos=pos.copy(), vel=vel,
                     rho=rho, mass=np.full(n, d.mass), psi=np.zeros(n), pos_ref=pos.copy(),
                     normal_ref=normal)
    margin = 1.0 + 4 * d.cell_size
    grid = CellGrid.covering(pos.min(axis=0) - margin, pos.max(axis=0) + margin, d.cell_size)
    return Solver(case, d, ps, TankMotion(), SerialDomain(grid))


def block(nx, nz, dp=DP, x0=0.0, z0=0.0):
    """Lattice (x0 + (i + 1/2) dp, z0 + (j + 1/2) dp), i < nx, j < nz."""
    xs = x0 + (np.arange(nx) + 0.5) * dp
    zs = z0 + (np.arange(nz) + 0.5) * dp
    X, Z = np.meshgrid(xs, zs, indexing="xy")
    return np.column_stack([X.ravel(), Z.ravel()])


def W(r, h=H):
    """Wendland C2 in 2-D, written out here (docs/theory.md §1): a (1 - q/2)^4 (2q + 1)."""
    q = np.asarray(r, dtype=np.float64) / h
    return 7.0 / (4.0 * math.pi * h * h) * (1.0 - 0.5 * q) ** 4 * (2.0 * q + 1.0)


def F(r, h=H):
    """(1/r) dW/dr = -(5 a / h^2) (1 - q/2)^3."""
    q = np.asarray(r, dtype=np.float64) / h
    return -5.0 * 7.0 / (4.0 * math.pi * h * h) / (h * h) * (1.0 - 0.5 * q) ** 3


class Pairs:
    """Brute-force neighbour pairs of every fluid particle i (fluid and wall j within 2h,
    self excluded), in the solver's current (sorted) order, with r_ij, F, W."""

    def __init__(self, s):
        p = s.p
        self.s = s
        pos = p.pos
        diff = pos[:, None, :] - pos[None, :, :]          # r_i - r_j
        r2 = (diff ** 2).sum(axis=2)
        live = (p.kind == FLUID) | (p.kind == WALL)
        nb = (r2 <= s.kc.support2) & (r2 >= 1e-18) & live[None, :] & live[:, None]
        self.i, self.j = np.nonzero(nb)
        self.rij = diff[self.i, self.j]
        self.r = np.sqrt(r2[self.i, self.j])
        self.F = F(self.r, s.d.h)
        self.W = W(self.r, s.d.h)
        self.n = p.n

    def sum(self, values, mask=None):
        """sum over j of values (per pair, shape (npairs,) or (npairs, 2)) for every i."""
        m = np.ones(len(self.i), bool) if mask is None else mask
        out = np.zeros((self.n,) + values.shape[1:])
        np.add.at(out, self.i[m], values[m])
        return out


def deep_inside(pos, lo, hi, margin):
    return ((pos[:, 0] > lo[0] + margin) & (pos[:, 0] < hi[0] - margin) &
            (pos[:, 1] > lo[1] + margin) & (pos[:, 1] < hi[1] - margin))


# ------------------------------------------------------------------------------------
# VCS (§7): the shift of a linear pressure field, and one Jacobi sweep
# ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def vacuum_block():
    """24 x 20 fluid block in vacuum (four free surfaces), densities +-0.5 %, and a
    three-particle splash far away (category 0)."""
    case = free_case(['scheme.divergence="vem"', "scheme.vcs=true"])
    pts = block(24, 20)
    splash = np.array([[2.0, 2.0], [2.0 + DP, 2.0], [2.0, 2.0 + DP]])
    pos = np.concatenate([pts, splash])
    rng = np.random.default_rng(7)
    rho = RHO0 * (1.0 + rng.uniform(-5e-3, 5e-3, len(pos)))
    s = make_solver(case, pos, rho=rho)
    s.preinteraction()
    return case, s


def _vcs_shift(s):
    p = s.p
    s.corrective_terms(False, p.p_corr, False, True, s.dt)
    return p.shift.copy()


def test_vcs_shift_of_linear_pressure_is_exact(vacuum_block):
    # §7.4: dr_i = -(dt^2/rho_i) <grad p>_i with the L-corrected gradient, which is exact
    # for a linear p on any support with two non-collinear neighbours (round-off: 1.3e-15
    # measured, bound 1e-9). So for every non-splash particle, interior or on the free
    # surface, the shift is -(dt^2/rho_i) g; g is chosen so that |dr| < 0.2 of the cap.
    case, s = vacuum_block
    p = s.p
    cats = set(np.unique(p.cat[p.kind == FLUID]))
    assert {0, 1, 2, 3} <= cats, cats
    g = np.array([2.0e5, -1.2e5])                       # Pa/m
    p.p_vcs[:] = 3.0e3 + p.pos @ g
    shift = _vcs_shift(s)
    live = (p.kind == FLUID) & (p.cat != 0)
    expect = -(s.dt ** 2 / p.rho[live])[:, None] * g
    assert np.abs(expect).max() < 0.2 * s.kc.shift_cap       # below the cap
    err = np.abs(shift[live] - expect).max() / np.abs(expect).max()
    print(f"VCS shift, linear p: max rel error {err:.2e} over {live.sum()} particles")
    assert err < 1e-9
    # splash particles (category 0) are not shifted, although their gradient is not 0
    assert np.all(shift[p.cat == 0] == 0.0)
    # the free-surface particles are part of the check, and the uncorrected gradient
    # misses there by O(1) (measured 0.74 relative): the test has teeth
    surf = live & (p.cat == 1)
    assert surf.sum() >= 80
    corr = p.corr.copy()
    p.corr[:] = [1.0, 0.0, 0.0, 1.0]
    raw = _vcs_shift(s)
    p.corr[:] = corr
    raw_err = np.abs(raw[surf] - expect[surf[live]]).max() / np.abs(expect).max()
    print(f"  without L: max rel error {raw_err:.2f} on the free surface")
    assert raw_err > 0.1


def test_vcs_shift_is_capped_keeping_direction(vacuum_block):
    # |dr| is capped at h/20 with its direction kept (§7.4): a 1000x steeper field.
    case, s = vacuum_block
    p = s.p
    g = np.array([2.0e8, -1.2e8])
    p.p_vcs[:] = p.pos @ g
    shift = _vcs_shift(s)
    live = (p.kind == FLUID) & (p.cat != 0)
    assert s.kc.shift_cap == pytest.approx(s.d.h / 20.0, rel=1e-14)
    norm = np.hypot(shift[live, 0], shift[live, 1])
    np.testing.assert_allclose(norm, s.d.h / 20.0, rtol=1e-9)
    unit = -g / np.linalg.norm(g)
    np.testing.assert_allclose(shift[live] / norm[:, None], np.tile(unit, (live.sum(), 1)),
                               atol=1e-9)


def test_vcs_pressure_is_zero_on_uniform_lattice():
    # Hydrostatic tank at t = 0: fluid and walls form one uniform lattice, so every
    # inner particle's kernel sum equals rhoref (its maximum), and the old pressure is 0:
    # one sweep (§7.2-7.3) gives p_VCS = 0 for every particle (source, PA and the
    # boundary values all vanish). Round-off: (rho~ - rhoref) ~ 1e-13 rhoref gives
    # |p| ~ c0^2 1e-10 = 1e-8 Pa; bound 1e-6 Pa, against ~100 Pa for a displaced particle.
    from parsph.simulation import build_solver
    case = load_case(HYDRO, ["scheme.vcs=true"])
    s = build_solver(case)
    p = s.p
    inner = (p.kind == FLUID) & (p.cat == 3)
    dev = np.abs(p.kernel_sum[inner] - s.rhoref).max() / s.rhoref
    assert dev < 1e-12, dev
    s.scheme_preinteraction(s.dt)
    pmax = np.abs(p.p_vcs).max()
    print(f"uniform lattice: max |p_VCS| = {pmax:.2e} Pa (kernel-sum spread {dev:.1e})")
    assert pmax < 1e-6
    # teeth: one inner particle displaced by 0.3 dp changes the kernel sums around it, and
    # p_VCS then takes the sign of rho~ - rhoref wherever it is not negligible
    k = np.flatnonzero(inner)[len(np.flatnonzero(inner)) // 2]
    p.pos[k, 0] += 0.3 * case.particles.dp
    s.sort()
    s.preinteraction()
    s.p.p_vcs[:] = 0.0
    s.scheme_preinteraction(s.dt)
    p = s.p
    inner = (p.kind == FLUID) & (p.cat == 3)
    big = inner & (np.abs(p.p_vcs) > 1.0)
    assert big.sum() >= 4
    assert np.all(np.sign(p.p_vcs[big]) == np.sign(p.kernel_sum[big] - s.rhoref))


@pytest.fixture(scope="module")
def jittered_tank():
    """A jittered fluid block (22 x 14, jitter 0.1 dp, density +-0.3 %) on four uniform
    wall layers, random velocities; VCS and VEM+ on."""
    return jittered_solver()


def jittered_solver(extra=()):
    case = free_case(['scheme.divergence="vem+"', "scheme.vcs=true", "scheme.hpdc=true",
                      *extra])
    rng = np.random.default_rng(11)
    fluid = block(22, 14) + rng.uniform(-0.1, 0.1, (22 * 14, 2)) * DP
    wall = block(30, 4, x0=-4 * DP, z0=-4 * DP)
    pos = np.concatenate([fluid, wall])
    kind = np.r_[np.full(len(fluid), FLUID), np.full(len(wall), WALL)]
    rho = np.r_[RHO0 * (1 + rng.uniform(-3e-3, 3e-3, len(fluid))), np.full(len(wall), RHO0)]
    vel = np.r_[rng.normal(0.0, 0.05, (len(fluid), 2)), np.zeros((len(wall), 2))]
    normal = np.zeros((len(pos), 2))
    normal[len(fluid):, 1] = 1.0
    s = make_solver(case, pos, kind, rho=rho, vel=vel, normal=normal)
    s.preinteraction()
    return case, s


def _reference_sweep(s, dt, p_old1, p_old2, source="fluid", wall_vicinity="dirichlet",
                     diagonal="wc"):
    """docs/theory.md §5.1, §7.1-7.3, §12 in numpy (option B unless diagonal = "none"; the
    VEM+ source from fluid neighbours, or from fluid and walls; category 4 Dirichlet, or
    solved like the inner particles for VEM+)."""
    p, c0, rhoref, rho0 = s.p, s.d.c0, s.rhoref, s.case.physics.rho0
    P = Pairs(s)
    i, j = P.i, P.j
    fl_i = p.kind[i] == FLUID
    fl_j = p.kind[j] == FLUID
    V = p.mass[j] / p.rho[j]
    uij = p.vel[i] - p.vel[j]
    divF = -P.sum(V * P.F * (uij * P.rij).sum(axis=1), fl_i & fl_j)
    div_all = -P.sum(V * P.F * (uij * P.rij).sum(axis=1), fl_i)
    p_vem = -p.rho * c0 * c0 * dt * divF
    a = 8.0 * p.mass[j] / (p.rho[i] + p.rho[j]) ** 2 * (-P.F)
    A = P.sum(a, fl_i)
    PA1 = P.sum(a * p_old1[j], fl_i)
    PA2 = P.sum(a * p_old2[j], fl_i)
    d1 = 1.0 / (rhoref * c0 * c0 * dt * dt)
    d2 = 1.0 / (rho0 * c0 * c0 * dt * dt) if diagonal == "wc" else 0.0
    src2 = divF if source == "fluid" else div_all
    fluid = p.kind == FLUID
    new1 = np.zeros(p.n)
    new2 = np.zeros(p.n)
    free = fluid & np.isin(p.cat, [2, 3])
    new1[free] = (PA1[free] + (p.kernel_sum[free] - rhoref) / (rhoref * dt * dt)) / (A[free] + d1)
    free2 = fluid & np.isin(p.cat, [2, 3] if wall_vicinity == "dirichlet" else [2, 3, 4])
    new2[free2] = (PA2[free2] - src2[free2] / dt) / (A[free2] + d2)
    out1, out2 = new1.copy(), new2.copy()
    for k in np.flatnonzero(fluid & (p.cat == 2)):        # vicinity: nearest inner
        m = (i == k) & fl_j & (p.cat[j] == 3)
        if not m.any():
            out1[k] = out2[k] = 0.0
            continue
        q = np.argmin(P.r[m])
        jj, dd = j[m][q], P.r[m][q]
        f = (2 * s.d.h - dd) / (2 * s.d.h)
        out1[k], out2[k] = new1[jj] * f, new2[jj] * f
    wall = np.flatnonzero(p.kind == WALL)                  # Shepard of the old values
    pos = p.pos
    for b in wall:
        r = np.hypot(*(pos[b] - pos[fluid]).T)
        m = r <= 2 * s.d.h
        w = W(r[m], s.d.h)
        sw = w.sum()
        out1[b] = (p_old1[fluid][m] * w).sum() / sw if sw > 0 else 0.0
        out2[b] = (p_old2[fluid][m] * w).sum() / sw if sw > 0 else 0.0
    return divF, p_vem, out1, out2, A, d1


def test_pressure_sweep_matches_reference(jittered_tank):
    # One step of VCS and VEM+ pressures (old values random, normal CFL dt) against the
    # numpy evaluation of the same formulas: only summation order differs (<= 6e-16
    # measured), bound 1e-10 of the largest value.
    case, s = jittered_tank
    p = s.p
    rng = np.random.default_rng(5)
    p.p_vcs[:] = rng.normal(0.0, 50.0, p.n)
    p.p_vem2[:] = rng.normal(0.0, 50.0, p.n)
    old1, old2 = p.p_vcs.copy(), p.p_vem2.copy()
    dt = s.dt
    divF, p_vem, ref1, ref2, _, _ = _reference_sweep(s, dt, old1, old2)
    s.scheme_preinteraction(dt)
    cats = np.bincount(p.cat[p.kind == FLUID], minlength=5)
    assert cats[1] > 0 and cats[2] > 0 and cats[3] > 0 and cats[4] > 0, cats
    fl = p.kind == FLUID
    for name, got, ref in (("divu_F", p.divu_fluid[fl], divF[fl]),
                           ("p_VEM", p.p_vem[fl], p_vem[fl]),
                           ("p_VCS", p.p_vcs, ref1), ("p_VEM-II", p.p_vem2, ref2)):
        err = np.abs(got - ref).max() / np.abs(ref).max()
        print(f"sweep {name}: rel err {err:.1e}, max |ref| {np.abs(ref).max():.3g}")
        assert err < 1e-10, name
    # the Dirichlet categories are 0 and the sum "p_VEM + p_VEM-II" is what a_VEM uses
    assert np.all(p.p_vcs[fl & np.isin(p.cat, [0, 1, 4])] == 0.0)
    np.testing.assert_allclose(p.p_corr[fl], (p.p_vem + p.p_vem2)[fl], rtol=0, atol=1e-12)


@pytest.mark.parametrize("source, wall_vicinity, diagonal", [
    ("all", "dirichlet", "wc"), ("fluid", "solve", "wc"), ("fluid", "dirichlet", "none"),
    ("all", "solve", "none")])
def test_vem_plus_design_options_match_reference(source, wall_vicinity, diagonal):
    # The §12 design choices as case keys (scheme.vem_plus_source / _wall_vicinity /
    # _diagonal) against the numpy formulas, same bound as above; each option must also
    # change p_VEM-II against the default, or the key would do nothing.
    case, s = jittered_solver([f'scheme.vem_plus_source="{source}"',
                               f'scheme.vem_plus_wall_vicinity="{wall_vicinity}"',
                               f'scheme.vem_plus_diagonal="{diagonal}"'])
    p = s.p
    rng = np.random.default_rng(5)
    p.p_vcs[:] = rng.normal(0.0, 50.0, p.n)
    p.p_vem2[:] = rng.normal(0.0, 50.0, p.n)
    old1, old2 = p.p_vcs.copy(), p.p_vem2.copy()
    _, _, _, ref2, _, _ = _reference_sweep(s, s.dt, old1, old2, source, wall_vicinity, diagonal)
    _, _, _, default2, _, _ = _reference_sweep(s, s.dt, old1, old2)
    s.scheme_preinteraction(s.dt)
    err = np.abs(p.p_vem2 - ref2).max() / np.abs(ref2).max()
    change = np.abs(ref2 - default2).max() / np.abs(default2).max()
    print(f"VEM+ {source}/{wall_vicinity}/{diagonal}: rel err {err:.1e}, change vs default "
          f"{change:.2f}")
    assert err < 1e-10
    assert change > 1e-3
    cat4 = (p.kind == FLUID) & (p.cat == 4)
    assert np.any(p.p_vem2[cat4] != 0.0) == (wall_vicinity == "solve")


def test_pressure_sweep_compressibility_limit(jittered_tank):
    # When d dominates the diagonal (c0 dt << h, here c0 dt = 1e-3 h) and the old pressure
    # is 0, the Jacobi step drops the Laplacian:
    #   VCS:  p = c0^2 (rho~ - rhoref)          (§7.2 "limit check", an EOS on rho~)
    #   VEM+: p_II = -rho0 c0^2 dt <div u>^F = p_VEM with rho0 for rho_i   (§12 identity)
    # The relative remainder is A_i/(A_i + d) = 5.8/(rho h^2) / (1e6/(rho h^2)) ~ 6e-6
    # (measured below); bound 2e-5. rho_i differs from rho0 by up to 0.3 %, so p_II must
    # differ from p_VEM itself by that factor (checked, to show the identity's rho0).
    case, s = jittered_tank
    p = s.p
    p.p_vcs[:] = 0.0
    p.p_vem2[:] = 0.0
    dt = 1e-3 * s.d.h / s.d.c0
    s.scheme_preinteraction(dt)
    inner = (p.kind == FLUID) & (p.cat == 3)
    assert inner.sum() >= 60
    c2 = s.d.c0 ** 2
    vcs_lim = c2 * (p.kernel_sum[inner] - s.rhoref)
    vem_lim = -RHO0 * c2 * dt * p.divu_fluid[inner]
    e1 = np.abs(p.p_vcs[inner] - vcs_lim).max() / np.abs(vcs_lim).max()
    e2 = np.abs(p.p_vem2[inner] - vem_lim).max() / np.abs(vem_lim).max()
    np.testing.assert_allclose(p.p_vem[inner] * RHO0 / p.rho[inner], vem_lim, rtol=1e-12)
    print(f"d-dominant limit: VCS rel err {e1:.2e}, VEM+ rel err {e2:.2e}")
    assert e1 < 2e-5 and e2 < 2e-5
    assert np.abs(p.p_vem2[inner] - p.p_vem[inner]).max() > 1e-4 * np.abs(vem_lim).max()


# ------------------------------------------------------------------------------------
# VEM (§5): divergence of a linear field, p_VEM, a_VEM, the clip
# ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def linear_flow():
    """30 x 30 uniform block in vacuum, rho = rho0, u = (a x, b z)."""
    case = free_case(['scheme.divergence="vem"'])
    pts = block(30, 30)
    a, b = -0.3, -0.2
    vel = np.column_stack([a * pts[:, 0], b * pts[:, 1]])
    s = make_solver(case, pts, vel=vel)
    s.preinteraction()
    return case, s, a, b


def lattice_posdiv_half():
    """(1/2) <div r> = -(dp^2/2) sum_j F(r_j) r_j^2 over the square lattice within 2h:
    the factor by which the lattice operator scales a divergence."""
    n = 5
    ii = np.arange(-n, n + 1) * DP
    X, Z = np.meshgrid(ii, ii)
    r = np.hypot(X, Z).ravel()
    r = r[(r > 0) & (r <= 2 * H)]
    return -0.5 * DP * DP * (F(r) * r * r).sum()


def test_vem_divergence_and_pressure_of_linear_field(linear_flow):
    # <div u>^F_i = -sum_j V_j u_ij . grad W_ij with u_ij = (a x_ij, b z_ij) is, on the
    # square lattice, (a + b) times (1/2)<div r>_lattice = 0.99920 (the lattice
    # quadrature error; §8.2 quotes <div r> = 1.998): so 1e-10 against that exact lattice
    # sum (measured: equal to 12 digits), and 1.5e-3 against the continuum a + b
    # (measured 8.0e-4). The brief's "1e-6 relative to a + b" is below the quadrature
    # error of the kernel on the square lattice at h = 2 dp and cannot hold.
    case, s, a, b = linear_flow
    p = s.p
    s.scheme_preinteraction(s.dt)
    inner = deep_inside(p.pos, (0, 0), (30 * DP, 30 * DP), 2.0 * H)
    assert inner.sum() >= 300
    lat = lattice_posdiv_half()
    div = p.divu_fluid[inner]
    print(f"<div u>^F interior: {div.min():.12f} .. {div.max():.12f}, lattice value "
          f"{lat * (a + b):.12f}, continuum {a + b}")
    np.testing.assert_allclose(div, lat * (a + b), rtol=1e-10)
    np.testing.assert_allclose(div, a + b, rtol=1.5e-3)
    # p_VEM = -rho c0^2 dt <div u>^F (§5.1)
    np.testing.assert_allclose(p.p_vem[inner], -RHO0 * C0 ** 2 * s.dt * div, rtol=1e-13)
    assert np.all(p.p_vem[inner] > 0)           # a + b < 0: compression, p_VEM > 0


def _vem_acc(s, P, corrected=False):
    p = s.p
    p.p_corr[:] = P
    s.corrective_terms(True, p.p_corr, corrected, False, s.dt)
    return p.acc_vem.copy()


def test_vem_acceleration_of_uniform_pressure(linear_flow):
    # a_VEM,i = -sum_j m_j (P_i + P_j)/(rho_i rho_j) grad W_ij (§5.2). A uniform P > 0:
    # zero on the full interior lattice (symmetry; round-off ~1e-15 of the one-sided
    # scale 2 P m/rho^2 |sum_half grad W|, bound 1e-10); outward at the free surface with
    # the value -2 P m/rho^2 sum_j grad W_ij (numpy, 1e-10).
    case, s, a, b = linear_flow
    p = s.p
    P0 = 250.0
    acc = _vem_acc(s, P0)
    P = Pairs(s)
    ref = -P.sum((p.mass[P.j] * 2 * P0 / (p.rho[P.i] * p.rho[P.j]) * P.F)[:, None] * P.rij)
    scale = np.abs(ref).max()
    inner = deep_inside(p.pos, (0, 0), (30 * DP, 30 * DP), 2.0 * H)
    print(f"a_VEM uniform P: interior max {np.abs(acc[inner]).max():.2e}, surface scale "
          f"{scale:.3g} m/s^2")
    assert np.abs(acc[inner]).max() < 1e-10 * scale
    np.testing.assert_allclose(acc, ref, rtol=0, atol=1e-10 * scale)
    top = (p.pos[:, 1] > 29 * DP) & (p.pos[:, 0] > 3 * DP) & (p.pos[:, 0] < 27 * DP)
    assert np.all(acc[top, 1] > 0.1 * scale)
    # TIC (§5.2): P <= 0 on an inner particle -> difference form -> exactly 0 for a
    # uniform P, near the surface too; the surface particles (cat 1) keep the sum form
    acc = _vem_acc(s, -P0)
    cat3 = (p.kind == FLUID) & (p.cat == 3)
    assert np.all(acc[cat3] == 0.0)
    np.testing.assert_allclose(acc[p.cat == 1], -ref[p.cat == 1], atol=1e-10 * scale)


def test_vem_plus_corrected_gradient_is_exact_for_linear_pressure(linear_flow):
    # scheme.vem_plus_gradient = "corrected": a_i = -(1/rho_i) L_i sum_{j in F} V_j
    # (P_j - P_i) grad W_ij. With the L matrix of the same neighbours it is exact for a
    # linear P, on the truncated kernels of the free surface too (where the symmetric VEM
    # form is not), and exactly zero for a uniform P (a difference form).
    case, s, a, b = linear_flow
    p = s.p
    fluid = p.kind == FLUID
    assert np.all(_vem_acc(s, 250.0, corrected=True)[fluid] == 0.0)
    grad = np.array([300.0, -120.0])                              # Pa/m
    P = 1000.0 + p.pos @ grad
    acc = _vem_acc(s, P, corrected=True)
    want = -grad[None, :] / p.rho[:, None]
    # the L matrix sums fluid and walls; with no wall neighbour (the lattice here has none
    # near the top and the interior) the corrected gradient is exact to round-off
    nowall = fluid & (p.wall_dist > 2.0 * H)
    err = np.abs(acc[nowall] - want[nowall]).max() / np.abs(want).max()
    surface = nowall & (p.cat == 1)
    print(f"corrected gradient, linear P: max relative error {err:.2e} over "
          f"{nowall.sum()} particles ({surface.sum()} on the free surface)")
    assert surface.sum() > 10 and err < 1e-10
    # the VEM form on the same field is not: the surface particles see a spurious force
    sym = _vem_acc(s, P)
    assert np.abs(sym[surface] - want[surface]).max() > 0.1 * np.abs(want).max()


def test_vem_clip_in_corrector_update():
    # §5.3: |a_VEM| is capped at vem_threshold * |a| (a without gravity) keeping its
    # direction, left alone below the cap; threshold 0 = no cap; < 0 = VEM off.
    from parsph.integrator import kernel_record
    from parsph.kernels.catalogue import kernel_set
    from parsph.kernels.record import Particles, Rates, StepStart
    corrector_update = kernel_set(2).corrector_update
    n = 5
    kind = np.zeros(n, np.int8)
    pos_n = np.column_stack([np.linspace(0.1, 0.5, n), np.full(n, 0.2)])
    vel_n = np.tile([0.3, -0.1], (n, 1))
    rho_n = np.full(n, 1000.0)
    psi_n = np.zeros(n)
    acc = np.tile([3.0, 4.0], (n, 1))                       # |a| = 5
    acc_vem = np.array([[1.0, 0.0], [0.1, -0.1], [0.0, 0.0], [0.6, -0.8], [7.0, 1.0]])
    dt = 1e-3
    case = free_case()
    kc = kernel_record(case, derive(case))._replace(gx=0.0, gy=0.0, gz=-9.81, rho_min=700.0,
                                                    rho_max=1300.0, move_limit=1.0)

    def run(cap):
        pos, vel, rho, psi = pos_n.copy(), vel_n.copy(), rho_n.copy(), psi_n.copy()
        lost = np.zeros(n, np.int8)
        zeros = np.zeros(n)
        P = Particles(pos, vel, rho, zeros, zeros, psi, kind.copy(), kind, pos, pos,
                      np.zeros((n, 4)), np.zeros((n, 2)))
        rates = Rates(acc, zeros, zeros, zeros, zeros)
        corrector_update(P, np.arange(n), StepStart(pos_n, vel_n, rho_n, psi_n), rates,
                         acc_vem, cap, np.zeros((n, 2)), kc, dt, np.array([-10.0, -10.0]),
                         np.array([10.0, 10.0]), lost)
        assert not lost.any()
        return pos, vel

    amax = 0.05 * 5.0
    mag = np.hypot(acc_vem[:, 0], acc_vem[:, 1])
    clipped = np.where(mag[:, None] > amax, acc_vem * (amax / np.maximum(mag, 1e-300))[:, None],
                       acc_vem)
    for cap, added in ((0.05, clipped), (0.0, acc_vem), (-1.0, np.zeros_like(acc_vem))):
        pos, vel = run(cap)
        u_ref = vel_n + dt * (acc + added + np.array([kc.gx, kc.gz]))
        np.testing.assert_allclose(vel, u_ref, rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(pos, pos_n + 0.5 * dt * (vel_n + u_ref), rtol=1e-15,
                                   atol=1e-15)
    # the clip really acted on rows 0, 3, 4 and not on 1, 2
    assert np.allclose(np.hypot(*clipped[[0, 3, 4]].T), amax)
    assert np.array_equal(clipped[[1, 2]], acc_vem[[1, 2]])


# ------------------------------------------------------------------------------------
# HPDC (§6)
# ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def hpdc_tank():
    """A uniform 20 x 12 fluid block on four wall layers, rho = rho0, HPDC on."""
    case = free_case(["scheme.hpdc=true"])
    fluid = block(20, 12)
    wall = block(28, 4, x0=-4 * DP, z0=-4 * DP)
    pos = np.concatenate([fluid, wall])
    kind = np.r_[np.full(len(fluid), FLUID), np.full(len(wall), WALL)]
    normal = np.zeros((len(pos), 2))
    normal[len(fluid):, 1] = 1.0
    s = make_solver(case, pos, kind, normal=normal)
    return case, s


def test_hpdc_pure_damping_at_rest(hpdc_tank):
    # u = 0 everywhere: the divergence source vanishes identically, so
    # dpsi/dt = -(pi c0 / (2h)) psi exactly (1e-14 relative).
    case, s = hpdc_tank
    p = s.p
    rng = np.random.default_rng(2)
    fl = p.kind == FLUID
    p.vel[:] = 0.0
    p.psi[:] = rng.normal(0.0, 3.0, p.n)
    s.stage_interaction()
    rate = math.pi * C0 / (2.0 * H)
    assert s.d.hpdc_rate == pytest.approx(rate, rel=1e-15)
    np.testing.assert_allclose(p.dpsi[fl], -rate * p.psi[fl], rtol=1e-13)
    # momentum: a_i = -sum_j (psi_j - psi_i) V_j grad W, psi_wall = 0 (Dirichlet); the
    # pressures are 0 (rho = rho0, no gravity) and u = 0, so that is all of a (numpy, 1e-10)
    P = Pairs(s)
    psi_j = np.where(p.kind[P.j] == FLUID, p.psi[P.j], 0.0)
    rho_j = np.where(p.kind[P.j] == FLUID, p.rho[P.j], p.rho[P.i])   # rho^R = rho_i, g = 0
    V = p.mass[P.j] / rho_j
    ref = -P.sum(((psi_j - p.psi[P.i]) * V * P.F)[:, None] * P.rij)
    np.testing.assert_allclose(p.acc[fl], ref[fl], rtol=0, atol=1e-10 * np.abs(ref).max())


def test_hpdc_divergence_source(hpdc_tank):
    # dpsi/dt = c0^2 sum_{F and B} V_j u_ij . grad W - rate psi: with psi = 0 and a random
    # fluid velocity over resting walls, the source is -c0^2 <div u> (numpy, 1e-10).
    case, s = hpdc_tank
    p = s.p
    rng = np.random.default_rng(3)
    fl = p.kind == FLUID
    p.psi[:] = 0.0
    p.vel[:] = 0.0
    p.vel[fl] = rng.normal(0.0, 0.02, (fl.sum(), 2))
    s.stage_interaction()
    P = Pairs(s)
    rho_j = np.where(p.kind[P.j] == FLUID, p.rho[P.j], p.rho[P.i])
    V = p.mass[P.j] / rho_j
    uij = p.vel[P.i] - p.vel[P.j]
    ref = C0 ** 2 * P.sum(V * P.F * (uij * P.rij).sum(axis=1))
    np.testing.assert_allclose(p.dpsi[fl], ref[fl], rtol=0, atol=1e-10 * np.abs(ref).max())


# ------------------------------------------------------------------------------------
# OPS (§8.4)
# ------------------------------------------------------------------------------------

def _ops(s, dt_i):
    p = s.p
    s.ops_shift(np.full(p.n, dt_i), s.dt)
    return p.shift_ops.copy()


def test_ops_uniform_lattice_and_gap():
    # Inner particles of a uniform lattice: S_i = sum V grad W (1 + w) = 0 by symmetry
    # (round-off, < 1e-12 of the shift one missing neighbour causes). A particle removed
    # from the interior: each neighbour i loses exactly one term, so
    #   S_i = -V F(r) r_i,gap (1 + 0.2 (W(r)/W(dp))^4),  dr_i = -0.5 h^2 dt/(0.1 dt_i) S_i,
    # which points at the gap (towards lower concentration). numpy, 1e-9 relative.
    case = free_case(['scheme.shifting="ops"'])
    pts = block(30, 30)
    gap_at = np.array([15.5 * DP, 15.5 * DP])
    dist = np.hypot(*(pts - gap_at).T)
    s_full = make_solver(case, pts)
    s = make_solver(case, pts[dist > 1e-9])
    dt_i = 0.5
    for solver in (s_full, s):
        solver.preinteraction()
    full = _ops(s_full, dt_i)
    shift = _ops(s, dt_i)
    p = s.p
    V = DP * DP
    rvec = p.pos - gap_at
    r = np.hypot(*rvec.T)
    near = (r < 2 * H * (1 - 1e-9)) & (p.cat == 3)        # r = 2h: W = F = 0
    assert near.sum() >= 40
    w = 0.2 * (W(r[near]) / W(np.array([DP]))[0]) ** 4
    S = -V * F(r[near])[:, None] * rvec[near] * (1.0 + w)[:, None]
    ref = -0.5 * H * H * s.dt / (0.1 * dt_i) * S
    scale = np.abs(ref).max()
    assert scale < s.kc.shift_cap
    err = np.abs(shift[near] - ref).max() / scale
    inner_full = deep_inside(s_full.p.pos, (0, 0), (30 * DP, 30 * DP), 2 * H)
    sym = np.abs(full[inner_full]).max() / scale
    print(f"OPS: uniform-lattice |dr| / gap dr = {sym:.1e}; gap neighbours rel err {err:.1e}; "
          f"largest gap shift {scale:.3e} m")
    assert sym < 1e-12
    assert err < 1e-9
    # towards the gap: dr . (r_gap - r_i) > 0 for every neighbour
    assert np.all((shift[near] * -rvec[near]).sum(axis=1) > 0)
    # far from the gap (and from the free surface) the shift is still ~0
    far = deep_inside(p.pos, (0, 0), (30 * DP, 30 * DP), 2 * H) & (r > 2 * H)
    assert np.abs(shift[far]).max() < 1e-12 * scale


def test_ops_free_surface_projection_on_block():
    # §8.4: on a flat free surface (cat 1, normals (0, 1)) only the tangential part of
    # the anti-clumping term remains: dr . n = 0 to round-off. A jittered block makes
    # the tangential part nonzero.
    case = free_case(['scheme.shifting="ops"'])
    rng = np.random.default_rng(4)
    pts = block(30, 16)
    pts += rng.uniform(-0.05, 0.05, pts.shape) * DP
    s = make_solver(case, pts)
    s.preinteraction()
    shift = _ops(s, 1.0)
    p = s.p
    fs = (p.kind == FLUID) & (p.cat == 1)
    n = p.normal[fs]
    mag = np.hypot(*shift[fs].T)
    # (within 2h of a corner the neighbours' normals turn by more than 30 deg, so those
    # surface particles get S = 0: 44 of the 88 surface particles are shifted here)
    assert fs.sum() >= 60 and np.count_nonzero(mag > 1e-9) >= 30
    along = np.abs((shift[fs] * n).sum(axis=1))
    assert np.all(along <= 1e-12 * mag + 1e-300)


# ------------------------------------------------------------------------------------
# Label
# ------------------------------------------------------------------------------------

@pytest.mark.parametrize("div,hpdc,vcs,ops",
                         list(itertools.product(["none", "vem", "vem+"], [False, True],
                                                [False, True], ["none", "ops"])))
def test_scheme_label(div, hpdc, vcs, ops):
    from parsph.schemes import scheme_label
    case = load_case(HYDRO, [f'scheme.divergence="{div}"', f"scheme.hpdc={str(hpdc).lower()}",
                             f"scheme.vcs={str(vcs).lower()}", f'scheme.shifting="{ops}"'])
    expect = "δR-SPH" + {"none": "", "vem": "-VEM", "vem+": "-VEM+"}[div] + \
        ("-HPDC" if hpdc else "") + ("-VCS" if vcs else "") + ("-OPS" if ops == "ops" else "")
    assert scheme_label(case) == expect


def test_scheme_label_examples():
    from parsph.schemes import scheme_label
    all_on = load_case(HYDRO, ['scheme.divergence="vem+"', "scheme.hpdc=true",
                               "scheme.vcs=true", 'scheme.shifting="ops"',
                               'scheme.vem_plus_pressure="secondary"'])
    assert scheme_label(all_on) == "δR-SPH-VEM+-HPDC-VCS-OPS"
    assert scheme_label(load_case(HYDRO)) == "δR-SPH"
    assert scheme_label(load_case(HYDRO, ['scheme.divergence="vem"', "scheme.hpdc=true"])) \
        == "δR-SPH-VEM-HPDC"
