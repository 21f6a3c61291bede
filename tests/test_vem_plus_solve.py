"""The converged VEM+ solve (scheme.vem_plus_solver = "cg"; docs/theory.md §12): the SPH
pressure Poisson equation of the paper's eq. 4, its boundary conditions, and the conjugate
gradients that solve it (parsph.ppe_solve).

Problem: the hydrostatic tank (1 m x 0.5 m of water at rest, dp = 0.01 m, 5000 fluid
particles) with its own free-surface categories. Manufactured pressure

    p(x, z) = cos(pi x / L) cos(pi z / (2 H)),   L = 1 m, H = 0.5 m (the still level),

has dp/dn = 0 on the walls (x = 0, L; z = 0) and p = 0 at the surface z = H, the
conditions the discrete system imposes (Neumann walls, Dirichlet surface), and
div(grad p / rho) = -k^2 p / rho with k^2 = (pi/L)^2 + (pi/(2H))^2.
"""
import math

import numpy as np
import pytest
from mpitools import RUNS

from parsph.config import load_case
from parsph.codes import FLUID
from parsph.kernels.ppe import ppe_matvec
from parsph.ppe_solve import conjugate_gradients, inverse_diagonal, laplacian_product
from parsph.simulation import build_solver

L, H = 1.0, 0.5
K2 = (math.pi / L) ** 2 + (math.pi / (2 * H)) ** 2


def manufactured_system(dp, overrides=()):
    """The hydrostatic tank at resolution dp: (solver, coefficients a_ij, diagonal,
    unknown mask, the manufactured p on the unknowns)."""
    case = load_case(RUNS / "hydrostatic.toml", [f"particles.dp={dp}", *overrides])
    s = build_solver(case)
    p = s.p
    coef, diag = np.empty(len(s.cells().index)), np.empty(p.n)
    s.k.ppe_coefficients(p.view(), s.cells(), s.kc, coef, diag)
    unknown = (p.kind == FLUID) & ~np.isin(p.cat, (0, 1, 4))
    exact = np.where(unknown, np.cos(math.pi * p.pos[:, 0] / L)
                     * np.cos(math.pi * p.pos[:, 1] / (2 * H)), 0.0)
    return s, coef, diag, unknown, exact


@pytest.fixture(scope="module")
def tank():
    return manufactured_system(0.01, ['scheme.divergence="vem+"',
                                      'scheme.vem_plus_solver="cg"'])


def solve(tank, b, x0=None, tol=1e-10, d=0.0):
    s, coef, diag, unknown, _ = tank
    x = np.zeros(s.p.n) if x0 is None else x0.copy()
    product = laplacian_product(s.domain, s.cells(), coef, diag, d, unknown)
    report = conjugate_gradients(s.domain, s.domain.owned(s.p), product,
                                 inverse_diagonal(diag + d, unknown), unknown, b, x, tol, 5000)
    return x, report


def test_the_operator_is_symmetric_and_leaves_walls_out(tank):
    s, coef, diag, unknown, _ = tank
    nb_start, nb_index = s.cells()[:2]
    rows = np.repeat(np.arange(s.p.n), np.diff(nb_start).astype(np.int64))  # uint64 row starts
    a = {}
    for i, j, c in zip(rows, nb_index, coef):
        if c != 0.0:
            a[i, j] = c
    assert all(a[j, i] == c for (i, j), c in a.items())     # a_ij = a_ji, bit for bit
    kinds = s.p.kind
    assert all(kinds[i] == FLUID and kinds[j] == FLUID for i, j in a)   # Neumann walls
    assert np.all(coef >= 0.0) and np.all(diag[kinds == FLUID] > 0.0)
    # the categories the system uses: a surface row (Dirichlet) above the unknowns
    assert unknown.sum() > 0.9 * (kinds == FLUID).sum()
    assert set(np.unique(s.p.cat[kinds == FLUID])) <= {0, 1, 2, 3, 4}


def test_the_discrete_manufactured_field_is_recovered(tank):
    s, coef, diag, unknown, exact = tank
    b = np.empty(s.p.n)
    ppe_matvec(s.cells(), coef, diag, 0.0, unknown, exact, b)   # b = A p_exact
    x, report = solve(tank, b)
    assert report.converged and report.residual <= 1e-10
    # error <= condition number x residual; measured 1e-12 for a 1e-10 residual
    err = np.linalg.norm(x - exact) / np.linalg.norm(exact)
    print(f"{report.iterations} iterations, residual {report.residual:.2e}, error {err:.2e}")
    assert err < 1e-9


def continuum_error(dp):
    """Max |p - p_exact| / max |p_exact| over the unknowns, solving with the source
    b = -div(grad p / rho) = k^2 p / rho."""
    system = manufactured_system(dp)
    s, _, _, unknown, exact = system
    x, report = solve(system, np.where(unknown, K2 * exact / s.p.rho, 0.0), tol=1e-9)
    assert report.converged
    return float(np.abs(x - exact)[unknown].max())


def test_the_continuum_manufactured_field_to_the_discretisation_accuracy():
    # The operator is consistent inside (A p_exact within 0.3 % of k^2 p / rho); at the
    # walls, with the wall neighbours left out, it is not pointwise, and the Neumann
    # condition holds only weakly: the error is first order, largest where the side wall
    # meets the surface. Measured max error / dp = 4.8, 5.0, 5.0 1/m at dp = 20, 10, 5 mm.
    coarse, fine = continuum_error(0.02), continuum_error(0.01)
    print(f"max error {coarse:.4f} (dp 20 mm), {fine:.4f} (dp 10 mm)")
    assert fine < 6.0 * 0.01 / L
    assert fine / coarse < 0.6            # first order: halves with dp


def test_no_source_gives_zero_pressure_exactly(tank):
    s, *_ = tank
    x0 = np.random.default_rng(0).normal(size=s.p.n)       # a warm start to forget
    x, report = solve(tank, np.zeros(s.p.n), x0=x0)
    assert report.iterations == 0 and np.all(x == 0.0)


def test_a_warm_start_from_the_solution_takes_no_iteration(tank):
    s, coef, diag, unknown, exact = tank
    b = np.empty(s.p.n)
    ppe_matvec(s.cells(), coef, diag, 0.0, unknown, exact, b)
    x, first = solve(tank, b, tol=1e-9)
    again, second = solve(tank, b, x0=x, tol=1e-9)
    assert first.iterations > 20 and second.iterations == 0
    assert np.array_equal(again, x)


def test_converged_vem_plus_of_a_divergence_free_flow_is_zero():
    # a uniform translation: u_ij = 0 for every pair, so <div u> = 0 exactly and the
    # converged p_VEM-II must be 0 exactly, whatever it was before
    case = load_case(RUNS / "hydrostatic.toml", ["particles.dp=0.02",
                                                 'scheme.divergence="vem+"',
                                                 'scheme.vem_plus_solver="cg"'])
    s = build_solver(case)
    fluid = s.p.kind == FLUID
    s.p.vel[fluid] = (0.3, -0.1)
    s.p.p_vem2[fluid] = 123.0
    s.scheme_preinteraction(s.dt)
    assert np.all(s.p.p_vem2 == 0.0) and s.ppe_iterations == 0
    # and a compressing flow gives a positive pressure (it pushes the particles apart)
    s.p.vel[fluid, 0] = -0.5 * (s.p.pos[fluid, 0] - 0.5)
    s.scheme_preinteraction(s.dt)
    inner = fluid & (s.p.cat == 3)
    assert s.ppe_residual <= case.scheme.vem_plus_tol and s.ppe_iterations > 0
    assert np.median(s.p.p_vem2[inner]) > 0.0


# ------------------------------------------------------------------------------------------
# the nested operator (scheme.vem_plus_laplacian = "nested", docs/theory.md §12.6)
# ------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def swirling():
    """The hydrostatic tank (dp = 0.02 m) with a velocity field that is not divergence
    free: a swirl plus a compression, and the tank's walls at rest."""
    case = load_case(RUNS / "hydrostatic.toml", [
        "particles.dp=0.02", 'scheme.divergence="vem+"', 'scheme.vem_plus_solver="cg"',
        'scheme.vem_plus_laplacian="nested"', 'scheme.vem_plus_pressure="secondary"',
        "scheme.vem_plus_tol=1e-9", "scheme.vem_plus_max_iter=50000"])
    s = build_solver(case)
    p = s.p
    fluid = p.kind == FLUID
    x, z = p.pos[fluid, 0] - 0.5, p.pos[fluid, 1] - 0.25
    p.vel[fluid, 0] = -z * 0.3 - 0.2 * x * np.cos(7 * z)
    p.vel[fluid, 1] = x * 0.3 + 0.1 * np.sin(9 * x)
    s.preinteraction()
    return s


def test_the_nested_gradient_is_minus_the_adjoint_of_the_divergence(swirling):
    s = swirling
    p = s.p
    fluid = p.kind == FLUID
    rng = np.random.default_rng(5)
    q = np.where(fluid, rng.normal(size=p.n), 0.0)
    g = np.zeros((p.n, 2))
    s.k.nested_gradient(p.view(), s.cells(), s.kc, q, g)
    # <q, D u>_V = -<u, G q>_V for a fluid velocity field u (walls at rest): D from the
    # diagnostic divergence of the solver (§11), G = rho * g
    u = np.where(fluid[:, None], rng.normal(size=(p.n, 2)), 0.0)
    p.vel[:] = u
    s.preinteraction()
    volume = p.mass / p.rho
    lhs = np.sum((volume * q * p.divu)[fluid])
    rhs = -np.sum((volume[:, None] * u * p.rho[:, None] * g)[fluid])
    assert abs(lhs - rhs) <= 1e-12 * np.sum(np.abs(volume * q * p.divu)[fluid])


def test_one_nested_projection_removes_the_divergence(swirling):
    # u' = u + dt a_II with a_II = -G p_II / rho: the fluid-and-wall divergence of the
    # unknown particles goes to zero (to the solver's tolerance); with the Morris operator
    # it does not (benchmarks/vem_projection.py measures both on a developed flow)
    s = swirling
    p = s.p
    fluid = p.kind == FLUID
    x, z = p.pos[fluid, 0] - 0.5, p.pos[fluid, 1] - 0.25
    p.vel[fluid, 0] = -z * 0.3 - 0.2 * x * np.cos(7 * z)
    p.vel[fluid, 1] = x * 0.3 + 0.1 * np.sin(9 * x)
    p.vel[~fluid] = 0.0
    s.preinteraction()
    before = p.divu.copy()
    s.scheme_preinteraction(s.dt)
    unknown = fluid & ~np.isin(p.cat, (0, 1, 4))
    # the nested operator is badly conditioned (its gradient is blind to a checkerboard
    # pressure on the lattice, docs/theory.md §12.6): thousands of iterations here
    assert s.ppe_residual <= 1e-9 and s.ppe_iterations > 10
    p.vel[fluid] += s.dt * p.acc_vem2[fluid]
    s.preinteraction()
    ratio = np.abs(p.divu[unknown]).max() / np.abs(before[unknown]).max()
    print(f"nested projection: {s.ppe_iterations} iterations, max |div u| after / before "
          f"{ratio:.2e}")
    assert ratio < 1e-6


def test_the_nested_solve_is_the_same_on_any_rank_count(tmp_path):
    # 50 iterations a step (not converged: the same iterates on any rank count anyway)
    from mpitools import assert_identical, assert_timeseries_match, run_parsph
    nested = ['scheme.divergence="vem+"', "scheme.hpdc=true", 'scheme.vem_plus_solver="cg"',
              'scheme.vem_plus_laplacian="nested"', "scheme.vem_plus_max_iter=50",
              "time.max_steps=40",
              "output.timeseries_every=0.001", "output.fields_every=0"]
    runs = {n: run_parsph(n, RUNS / "demo.toml", tmp_path / f"n{n}", nested) for n in (1, 3)}
    assert_identical(runs[1], runs[3])
    assert_timeseries_match(runs[1], runs[3])
