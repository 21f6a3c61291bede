"""Analytic solutions the viscous options are checked against (no MPI, no files).

Spin-up of a liquid in a circular container (2-D; docs/theory.md §9.5, docs/validation.md
"Viscous spin-up"): a container of radius R full of liquid at rest starts to turn at a
constant rate Omega at t = 0. The flow stays purely azimuthal, u_theta(r, t), and obeys
the linear diffusion equation u_t = nu (u_rr + u_r / r - u / r^2) with u(R, t) = Omega R
(no slip). With x = r / R and lambda_n the positive zeros of J1,

    u_theta / (Omega R) = x + sum_n 2 J1(lambda_n x) / (lambda_n J0(lambda_n))
                              exp(-lambda_n^2 nu t / R^2),

and the liquid's angular momentum over that of solid rotation (2 pi rho Omega R^4 / 4)

    L / L_solid = 1 - 8 sum_n exp(-lambda_n^2 nu t / R^2) / lambda_n^2,

which is 0 at t = 0 because sum_n 1 / lambda_n^2 = 1/8. (Expand Omega r - u in the J1
eigenfunctions of the disc; int_0^1 x^2 J1(lambda x) dx = J2(lambda) / lambda and
J2(lambda_n) = -J0(lambda_n).)
"""
from __future__ import annotations

import math

import numpy as np

# Terms of the series: the 31st has exp(-lambda^2 nu t / R^2) < 1e-40 once nu t / R^2 >
# 0.01 (lambda_31 = 98.2), a few milliseconds into a spin-up of a 0.1 m tank of viscosity
# 1e-3 m^2/s; nearer t = 0 the truncated sums are not the solution (at t = 0 L / L_solid
# comes out 0.026, not 0).
J1_ZERO_COUNT = 30


def bessel_j(order, x):
    """J_order(x) for integer order, from Bessel's integral
    J_n(x) = (1/pi) int_0^pi cos(n tau - x sin tau) d tau, by the trapezoidal rule on 400
    intervals (the integrand is smooth and periodic: exact to round-off for |x| < 100)."""
    tau = np.linspace(0.0, math.pi, 401)
    x = np.asarray(x, dtype=np.float64)
    f = np.cos(order * tau - x[..., None] * np.sin(tau))
    return (f[..., 1:-1].sum(axis=-1) + 0.5 * (f[..., 0] + f[..., -1])) / 400


def j1_zeros(count=J1_ZERO_COUNT):
    """The first `count` positive zeros of J1 (lambda_1 = 3.8317..., lambda_2 = 7.0156...):
    McMahon's asymptotic beta - 3/(8 beta), beta = (n + 1/4) pi, then Newton on J1 with
    J1' = J0 - J1 / x."""
    n = np.arange(1, count + 1, dtype=np.float64)
    beta = (n + 0.25) * math.pi
    z = beta - 3.0 / (8.0 * beta)
    for _ in range(8):
        j1 = bessel_j(1, z)
        z = z - j1 / (bessel_j(0, z) - j1 / z)
    return z


def spin_up_velocity(r, t, nu, radius):
    """u_theta / (Omega R) at radii r [m] and time t [s] after the start, for kinematic
    viscosity nu [m^2/s] and container radius `radius` [m] (module docstring)."""
    x = np.asarray(r, dtype=np.float64) / radius
    u = x.copy()
    for lam in j1_zeros():
        u += (2.0 * bessel_j(1, lam * x) / (lam * float(bessel_j(0, lam)))
              * math.exp(-lam * lam * nu * t / radius ** 2))
    return u


def spin_up_angular_momentum(t, nu, radius):
    """L / L_solid of the liquid at time t [s] (module docstring), to J1_ZERO_COUNT terms."""
    lam = j1_zeros()
    return 1.0 - 8.0 * float(np.sum(np.exp(-lam * lam * nu * t / radius ** 2) / lam ** 2))
