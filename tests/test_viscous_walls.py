"""No-slip walls (physics.no_slip, docs/theory.md §9.5) against the analytic spin-up of a
full circular tank (runs/spinup.toml, parsph/analytic.py): a liquid at rest in a tank that
starts to turn at 1 rad/s is dragged round by the wall's viscous stress alone.
"""
from pathlib import Path

import numpy as np
import pytest

from parsph.analysis import spin_up_against_analytic
from parsph.config import load_case
from parsph.simulation import build_solver

SPINUP = Path(__file__).resolve().parents[1] / "runs" / "spinup.toml"
T_END = 0.5      # s; nu t / R^2 = 0.05: three quarters of the way to solid rotation
OMEGA = 1.0      # rad/s, the table's rate


def spin_up(dp, no_slip):
    """(L / L_solid, ring radii / R, ring u_theta / (Omega R)) of runs/spinup.toml at
    spacing dp after T_END, and the analytic (L / L_solid, ring u_theta / (Omega R))."""
    case = load_case(SPINUP, [f"particles.dp={dp}", f"physics.no_slip={str(no_slip).lower()}",
                              f"time.t_end={T_END}"])
    s = build_solver(case)
    while s.time < T_END:
        s.step()
    p = s.p
    return spin_up_against_analytic(case, p.kind, p.pos, p.vel, p.mass, s.time, OMEGA)


@pytest.fixture(scope="module")
def runs():
    return {(dp, slip): spin_up(dp, slip)
            for dp, slip in ((0.005, True), (0.0025, True), (0.005, False))}


def test_no_slip_spin_up_follows_the_analytic_solution(runs):
    """At R/dp = 40 the angular momentum after 0.5 s is within 10 % of the analytic 0.724
    (measured 0.676) and every ring's azimuthal velocity within 0.05 Omega R of the
    analytic profile (measured largest miss 0.031, at r = 0.85 R; 0.049 at R/dp = 20)."""
    ratio, x, u, ratio_exact, u_exact = runs[0.0025, True]
    assert abs(ratio - ratio_exact) < 0.10 * ratio_exact, (ratio, ratio_exact)
    assert np.all(np.abs(u - u_exact) < 0.05), np.c_[x, u, u_exact]


def test_no_slip_spin_up_converges(runs):
    """Halving dp shrinks the miss of the angular momentum (measured 0.075 -> 0.048, R/dp
    20 -> 40): the SPH solution tends to the analytic one, not to another."""
    coarse = runs[0.005, True]
    fine = runs[0.0025, True]
    miss_coarse = abs(coarse[0] - coarse[3])
    miss_fine = abs(fine[0] - fine[3])
    assert miss_fine < 0.75 * miss_coarse, (miss_coarse, miss_fine)


def test_no_slip_drags_more_than_the_walls_own_velocity(runs):
    """With its own velocity in the viscous term a wall particle sees the fluid's shear
    over the distance to the wall particle, not to the wall: it drags the liquid round
    too slowly (measured L / L_solid 0.52 against the analytic 0.72 at R/dp = 20, where
    the no-slip walls give 0.65)."""
    slip = runs[0.005, True]
    own = runs[0.005, False]
    assert abs(slip[0] - slip[3]) < 0.5 * abs(own[0] - own[3]), (slip[0], own[0], slip[3])
