"""Unit-level checks of the SPH building blocks against analytic values.

Wendland C2 kernel and Tait EOS are called directly (numba functions are callable from
Python). The correction matrix, the free-surface categories and the probe interpolation
are exercised through a `Solver` built on a hand-made particle lattice (or on the
hydrostatic case), so that the tests do not depend on the argument lists of the pair
kernels (neighbour cells / neighbour lists), which are an implementation detail.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from parsph.config import load_case
from parsph.derivation import derive
from parsph.codes import FLUID, WALL
from parsph.kernels.eos import root_minus_one, root_series, tait_density, tait_pressure
from parsph.kernels.wendland import kernel_constants, wendland_f, wendland_w

RUNS = Path(__file__).resolve().parents[1] / "runs"
HYDRO = RUNS / "hydrostatic.toml"

DP = 0.02          # lattice spacing of the hand-made lattices [m]
H = 2.0 * DP       # h = 2 dp (hdp = 2, as in every case file)


def W(r, h=H):
    a, _, _ = kernel_constants(h)
    return wendland_w(float(r), 1.0 / h, a)


def F(r, h=H):
    _, fc, _ = kernel_constants(h)
    return wendland_f(float(r), 1.0 / h, fc)


def square_lattice(n_half, dp=DP):
    """(2 n_half + 1)^2 lattice points centred on the origin (the origin included)."""
    i = np.arange(-n_half, n_half + 1) * dp
    X, Z = np.meshgrid(i, i, indexing="xy")
    return np.column_stack([X.ravel(), Z.ravel()])


def neighbours_of_origin(pts, h=H, self_included=False):
    r = np.hypot(pts[:, 0], pts[:, 1])
    keep = r <= 2.0 * h * (1 + 1e-12)
    if not self_included:
        keep &= r > 0
    return pts[keep], r[keep]


# ------------------------------------------------------------------------------------
# Wendland C2
# ------------------------------------------------------------------------------------

def test_wendland_lattice_sum_is_one():
    # docs/theory.md §1: dp^2 sum_j W_ij (self included) = 1.00113 on the square lattice with
    # h = 2 dp and the rounded constant 0.557/h^2. parsph uses the exact 7/(4 pi h^2),
    # 7/(4 pi) / 0.557 = 1.00007, so the expected sum is 1.00113 * 1.00007 = 1.0012.
    _, r = neighbours_of_origin(square_lattice(5), self_included=True)
    s = DP * DP * sum(W(x) for x in r)
    ref = 1.00113 * (7.0 / (4.0 * math.pi)) / 0.557
    # 0.5 %: the sum differs from 1 only by the lattice quadrature error (0.1 %); a wrong
    # normalisation constant (e.g. the 3-D one, or 1/(pi h^2)) is off by tens of %.
    assert s == pytest.approx(ref, rel=5e-3)
    assert s == pytest.approx(1.0, rel=5e-3)
    # and the published value itself (same lattice, same kernel) to 1e-4: the only
    # difference is the rounded constant, 7e-5 relative.
    assert s == pytest.approx(1.00113, rel=1e-4)


def test_wendland_integral_is_one():
    # 2-D normalisation: int_0^{2h} W(r) 2 pi r dr = 1. W(r) r is a polynomial of degree 6
    # in r, so 8-point Gauss-Legendre quadrature is exact; the residual is round-off.
    x, w = np.polynomial.legendre.leggauss(8)
    r = H * (x + 1.0)                       # map [-1, 1] -> [0, 2h]
    integral = H * sum(wi * W(ri) * 2 * math.pi * ri for ri, wi in zip(r, w))
    assert integral == pytest.approx(1.0, abs=1e-6)
    # W(0) = 7/(4 pi h^2) and W vanishes at the support edge
    assert W(0.0) == pytest.approx(7.0 / (4.0 * math.pi * H * H), rel=1e-14)
    assert abs(W(2 * H)) < 1e-12 * W(0.0)


@pytest.mark.parametrize("q", [0.05, 0.3, 0.5, 0.9, 1.0, 1.37, 1.8, 1.99])
def test_wendland_F_is_derivative_over_r(q):
    # F(r) = (1/r) dW/dr. Central difference with step 1e-6 h: truncation error
    # ~ (step^2/6) W''' / W' ~ 1e-12, round-off ~ eps W / (step W') ~ 1e-9 relative,
    # so 1e-6 relative is a safe bound that a wrong power of (1 - q/2) misses by O(1).
    r = q * H
    step = 1e-6 * H
    dwdr = (W(r + step) - W(r - step)) / (2 * step)
    assert F(r) == pytest.approx(dwdr / r, rel=1e-6)
    assert F(r) < 0.0


def test_wendland_gradient_antisymmetric():
    # grad_i W_ij = F(|r_ij|) r_ij must be exactly -grad_j W_ji (bit for bit): the pair
    # forces then cancel exactly and momentum is conserved to round-off.
    rng = np.random.default_rng(1)
    for _ in range(200):
        ri = rng.uniform(-1, 1, 2)
        rj = ri + rng.uniform(-2 * H, 2 * H, 2) / math.sqrt(2)
        dij = ri - rj
        dji = rj - ri
        gij = F(math.sqrt(dij[0] ** 2 + dij[1] ** 2)) * dij
        gji = F(math.sqrt(dji[0] ** 2 + dji[1] ** 2)) * dji
        assert np.array_equal(gij, -gji)


def test_lattice_gradient_sum_zero_and_position_divergence_two():
    # Interior lattice particle with V_j = dp^2:
    #  sum_j V_j grad W_ij = 0 by the lattice symmetry (round-off only). Tolerance 1e-12
    #  relative to sum_j V_j |grad W_ij| (the size of the individual terms).
    #  <div r> = -sum_j V_j r_ij . grad W_ij = 2 in 2-D up to the lattice quadrature error
    #  (docs/theory.md §8.2: 1.998 on the Case4 lattice); 1 % is far inside the 0.4 / 1.75
    #  thresholds of the free-surface detection that rely on it.
    nb, r = neighbours_of_origin(square_lattice(5))
    rij = -nb                                  # r_i - r_j with r_i = 0
    fr = np.array([F(x) for x in r])
    grad = fr[:, None] * rij
    V = DP * DP
    s = V * grad.sum(axis=0)
    scale = V * np.abs(grad).sum()
    assert np.all(np.abs(s) <= 1e-12 * scale)
    posdiv = -V * (rij * grad).sum()
    assert posdiv == pytest.approx(2.0, rel=1e-2)


# ------------------------------------------------------------------------------------
# Tait EOS
# ------------------------------------------------------------------------------------

def test_tait_round_trip():
    # p = B((rho/rho0)^7 - 1) and rho = rho0 (p/B + 1)^(1/7) are inverse functions; in
    # double precision the round trip loses a few ulp (pow and the subtraction), so
    # 1e-12 relative is the brief's bound, far above round-off and far below any physics.
    rho0, c0, gamma = 1000.0, 19.1, 7.0
    B = c0 * c0 * rho0 / gamma
    rho = np.linspace(900.0, 1100.0, 2001)
    p = np.empty_like(rho)
    tait_pressure(rho, rho0, B, gamma, p)
    np.testing.assert_allclose(p, B * ((rho / rho0) ** gamma - 1.0), rtol=1e-12, atol=1e-9)
    assert p[0] < 0 < p[-1]
    np.testing.assert_allclose(tait_density(p, rho0, B, gamma), rho, rtol=1e-12)
    # c0^2 = dp/drho at rho0: the sound speed really is c0 (central difference, 1e-6)
    dr = 1e-3
    pp = np.empty(2)
    tait_pressure(np.array([rho0 - dr, rho0 + dr]), rho0, B, gamma, pp)
    assert (pp[1] - pp[0]) / (2 * dr) == pytest.approx(c0 * c0, rel=1e-6)


def test_root_minus_one_series_is_exact():
    # (1 + x)^(1/7) - 1 for the hydrostatic ratios of the pair loop. The reference
    # expm1(log1p(x)/7) is accurate to ~1 ulp with no cancellation. Below series[12]
    # (6.8e-3 for gamma = 7) 7 terms are summed, up to 0.01 all 11: each leaves a
    # truncation error below half an ulp, so the sum is within a few ulp (measured 4.4e-16
    # relative in both ranges) of the exact value.
    series = root_series(7.0)
    short = series[12]
    assert 6e-3 < short < 7e-3
    xs = np.concatenate([np.linspace(-0.01, 0.01, 401)[1:-1],
                         np.geomspace(1e-12, 9.9e-3, 50), -np.geomspace(1e-12, 9.9e-3, 50),
                         short * np.array([-1.0000001, -0.9999999, 0.9999999, 1.0000001])])
    for x in xs:
        ref = math.expm1(math.log1p(x) / 7.0)
        got = root_minus_one(float(x), series)
        assert got == pytest.approx(ref, rel=1e-15, abs=1e-300), x
    assert root_minus_one(0.0, series) == 0.0


@pytest.mark.parametrize("x", [0.0100001, 0.02, -0.05, 0.3, -0.5, 2.0])
def test_root_minus_one_falls_back_to_pow(x):
    # Beyond |x| = 0.01 it is (1 + x)^(1/7) - 1 evaluated with pow; Python's pow and the
    # compiled pow may differ by 1 ulp of (1 + x)^(1/7), i.e. ~2.2e-16 absolute.
    series = root_series(7.0)
    assert root_minus_one(x, series) == pytest.approx((1.0 + x) ** (1.0 / 7.0) - 1.0,
                                                      rel=0, abs=5e-16)
    # and is accurate in absolute terms against the cancellation-free form
    assert root_minus_one(x, series) == pytest.approx(math.expm1(math.log1p(x) / 7.0),
                                                      rel=1e-12)


# ------------------------------------------------------------------------------------
# Helpers: a Solver over an arbitrary set of particles (no walls needed)
# ------------------------------------------------------------------------------------

def free_case(dp=DP, extra=()):
    """The hydrostatic case file with gravity off (sound speed given): only its constants
    (h, mass, c0, B, ...) are used; the particles are supplied by the caller."""
    return load_case(HYDRO, [f"particles.dp={dp!r}", "physics.gravity=[0.0, 0.0]",
                             "physics.sound_speed=10.0", *extra])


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


def block(nx, nz, dp=DP):
    """Lattice (i + 1/2) dp, (j + 1/2) dp, i < nx, j < nz."""
    xs = (np.arange(nx) + 0.5) * dp
    zs = (np.arange(nz) + 0.5) * dp
    X, Z = np.meshgrid(xs, zs, indexing="xy")
    return np.column_stack([X.ravel(), Z.ravel()])


@pytest.fixture(scope="module")
def lattice_block():
    """A 30 x 30 block of fluid particles in vacuum (all four sides free surfaces)."""
    case = free_case()
    s = make_solver(case, block(30, 30))
    return case, s


# ------------------------------------------------------------------------------------
# Correction matrix L = M^-1
# ------------------------------------------------------------------------------------

def test_correction_matrix_identity_inside(lattice_block):
    # Interior of a uniform lattice with V_j = dp^2: M = -sum V F r (x) r = (posdiv/2) I
    # = 0.999 I (lattice quadrature, docs/theory.md §8.2), so L = I to ~1e-3; 1e-2 is the
    # brief's bound and excludes e.g. a missing volume factor or a sign error (L = -I).
    case, s = lattice_block
    p = s.p
    x, z = p.pos[:, 0], p.pos[:, 1]
    lo, hi = 2.5 * H, 30 * DP - 2.5 * H       # more than 2h from every free surface
    inner = (x > lo) & (x < hi) & (z > lo) & (z < hi)
    assert inner.sum() >= 100
    L = p.corr[inner]
    np.testing.assert_allclose(L[:, [0, 3]], 1.0, atol=1e-2)
    np.testing.assert_allclose(L[:, [1, 2]], 0.0, atol=1e-2)
    # at the free surface the support is truncated: L departs from I (this is what it
    # corrects), diagonal entry up to ~2 in the normal direction
    corner = (x < DP) & (z < DP)
    assert abs(p.corr[corner][0, 0] - 1.0) > 0.1


def _corrected_gradient(s, f):
    """<grad f>_i = sum_j (f_j - f_i) V_j L_i grad_i W_ij over fluid and wall neighbours
    within 2h, in numpy (O(N^2), fine for ~1000 particles)."""
    p = s.p
    pos, V, L = p.pos, p.mass / p.rho, p.corr
    h = s.d.h
    out = np.zeros((p.n, 2))
    for i in range(p.n):
        if p.kind[i] != FLUID:
            continue
        rij = pos[i] - pos
        r = np.hypot(rij[:, 0], rij[:, 1])
        nb = (r <= 2 * h) & (r > 1e-9) & ((p.kind == FLUID) | (p.kind == WALL))
        fr = np.array([F(x, h) for x in r[nb]])
        gw = fr[:, None] * rij[nb]                           # grad_i W_ij
        g = ((f[nb] - f[i]) * V[nb])[:, None] * gw
        gs = g.sum(axis=0)
        Li = L[i].reshape(2, 2)
        out[i] = Li @ gs
    return out


def test_corrected_gradient_of_linear_field_exact_at_free_surface():
    # With L_i = M_i^-1, M_i = -sum V_j F r_ij (x) r_ij over the same neighbours, the
    # corrected gradient of a linear field f = a + g.r is exactly g for every particle
    # with at least two non-collinear neighbours, however truncated its support: the
    # residual is round-off (~1e-13 relative here), so 1e-10 relative.
    # A block with a ragged free top (a staircase), and walls below: every particle of
    # the top rows has a truncated, asymmetric support.
    case = free_case()
    pts = block(16, 10)
    keep = pts[:, 1] < 0.12 + 0.5 * np.sin(7 * pts[:, 0]) * 0.04
    fluid = pts[keep]
    wall = block(16, 4) - np.array([0.0, 4 * DP])               # 4 wall layers below z=0
    pos = np.concatenate([fluid, wall])
    kind = np.r_[np.full(len(fluid), FLUID), np.full(len(wall), WALL)]
    rng = np.random.default_rng(3)
    rho = np.r_[1000.0 + rng.uniform(-3, 3, len(fluid)), np.full(len(wall), 1000.0)]
    normal = np.zeros((len(pos), 2))
    normal[len(fluid):, 1] = 1.0
    s = make_solver(case, pos, kind, rho=rho, normal=normal)
    # The solver's set-up ran the first interaction, whose dummy-wall BC rewrote the wall
    # densities after L was computed: recompute L on the current state so that L and the
    # V_j = m_j/rho_j used below belong to the same state.
    s.preinteraction()
    p = s.p
    g = np.array([3.7, -1.25])
    f = 0.8 + p.pos @ g
    grad = _corrected_gradient(s, f)
    fl = p.kind == FLUID
    assert fl.sum() == len(fluid)
    err = np.abs(grad[fl] - g).max() / np.abs(g).max()
    assert err < 1e-10, err
    # the uncorrected gradient is visibly wrong at the surface (the test has teeth)
    p.corr[:] = [1.0, 0.0, 0.0, 1.0]
    raw = _corrected_gradient(s, f)
    assert np.abs(raw[fl] - g).max() / np.abs(g).max() > 0.1


# ------------------------------------------------------------------------------------
# Free-surface categories on the hydrostatic tank at t = 0
# ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def hydro_solver():
    from parsph.simulation import build_solver
    return build_solver(load_case(HYDRO))


def test_free_surface_categories_still_water(hydro_solver):
    s = hydro_solver
    p = s.p
    fl = p.kind == FLUID
    x, z, cat = p.pos[fl, 0], p.pos[fl, 1], p.cat[fl]
    dp = s.case.particles.dp
    H_fill = s.case.fluid.depth
    rows = np.round(z / dp - 0.5).astype(int)
    top = rows.max()
    assert (top + 1) * dp == pytest.approx(H_fill)
    # top row: free surface (1). Only the particles within 1.8 dp of a side wall may be
    # re-labelled 4 (wall vicinity, §8.2 step 4): 2 of 50 columns, so >= 95 % must be 1.
    frac_top = np.mean(cat[rows == top] == 1)
    assert frac_top >= 0.95, frac_top
    assert set(np.unique(cat[rows == top])) <= {1, 4}
    # wall-vicinity rule (step 4): the surface/vicinity particles closer than 1.8 dp to a
    # wall particle (the first wall layer sits dp/2 outside the wall surface) are 4;
    # on the lattice that is exactly the first column (distance dp; the second is at 2 dp)
    near_wall = (rows >= top - 3) & ((x + 0.5 * dp < 1.8 * dp) |
                                     (s.case.tank.length + 0.5 * dp - x < 1.8 * dp))
    assert near_wall.sum() == 8 and np.all(cat[near_wall] == 4)
    assert np.all(cat[(rows >= top - 3) & ~near_wall] != 4)
    # the rows within 2h - dp/2 = 3.5 dp below the surface particles are vicinity (2);
    # on the lattice that is rows top-1 .. top-3 (distance 1, 2, 3 dp).
    for k in (1, 2, 3):
        away = (rows == top - k) & (x > 2 * s.d.h) & (x < s.case.tank.length - 2 * s.d.h)
        assert np.all(cat[away] == 2), (k, np.bincount(cat[away], minlength=5))
    # interior, farther than 2h from the surface rows and from the walls: all inner (3)
    inner = ((rows < top - 4) & (z > 2 * s.d.h) & (x > 2 * s.d.h)
             & (x < s.case.tank.length - 2 * s.d.h))
    assert inner.sum() > 500
    assert np.all(cat[inner] == 3)
    # no splash particles in still water; wall particles are all category 4
    assert not np.any(cat == 0)
    assert np.all(p.cat[p.kind == WALL] == 4)


def test_free_surface_normals_point_up(hydro_solver):
    # n = -grad C / |grad C| points out of the fluid: (0, 1) on the flat surface, up to
    # the lattice symmetry (round-off) away from the side walls.
    s = hydro_solver
    p = s.p
    fl = p.kind == FLUID
    dp = s.case.particles.dp
    z = p.pos[fl, 1]
    x = p.pos[fl, 0]
    # (more than 4h from the side walls: within 4h the neighbours of i see the walls)
    top = (z > s.case.fluid.depth - dp) & (x > 4 * s.d.h) & (x < 1.0 - 4 * s.d.h)
    n = p.normal[fl][top]
    np.testing.assert_allclose(n[:, 1], 1.0, atol=1e-9)
    np.testing.assert_allclose(n[:, 0], 0.0, atol=1e-6)


# ------------------------------------------------------------------------------------
# Probe interpolation (Shepard)
# ------------------------------------------------------------------------------------

def test_shepard_reproduces_linear_field(lattice_block):
    # On a uniform lattice with uniform V_j the first moment sum_j V_j W (x_j - x) vanishes
    # at points of lattice symmetry (nodes, cell centres, edge midpoints), so the Shepard
    # interpolant of a linear field is exact there to round-off: 1e-10 relative.
    # At generic points the lattice aliasing leaves a small first moment: the error is
    # O(1e-4) of h |g|; we only bound it by 1e-3 h |g| (measured 1.6e-4 h |g|).
    from parsph.diagnostics import Diagnostics
    case, s = lattice_block
    p = s.p
    g = np.array([2.0, -5.0])
    a = 7.0
    values = a + p.pos @ g
    diag = Diagnostics(s)
    L = 30 * DP
    c = np.arange(8.0, 22.0) * DP                        # > 2h (= 4 dp) inside the block
    sym = np.concatenate([np.column_stack([c + 0.5 * DP, c + 0.5 * DP]),   # nodes
                          np.column_stack([c, c]),                          # cell centres
                          np.column_stack([c, c + 0.5 * DP])])              # edge midpoints
    sums, vals = diag.shepard(sym, values, p.rho.copy(), False)
    interp = vals / sums
    exact = a + sym @ g
    assert np.all(sums > 0.99)
    np.testing.assert_allclose(interp, exact, rtol=1e-10, atol=0)
    rng = np.random.default_rng(7)
    gen = rng.uniform(2.5 * H, L - 2.5 * H, (50, 2))
    sums, vals = diag.shepard(gen, values, p.rho.copy(), False)
    err = np.abs(vals / sums - (a + gen @ g))
    assert err.max() < 1e-3 * H * np.abs(g).max()
    # Shepard reproduces a constant exactly everywhere, boundaries included
    sums, vals = diag.shepard(gen, np.full(p.n, 3.0), p.rho.copy(), False)
    np.testing.assert_allclose(vals / sums, 3.0, rtol=1e-13)
