"""Wendland C2 kernel in 2-D (Wendland 1995; docs/theory.md §1).

    W(r)  = a_D (1 - q/2)^4 (2q + 1),      q = r/h in [0, 2],  a_D = 7 / (4 pi h^2)  [1/m^2]
    F(r)  = (1/r) dW/dr = -(5 a_D / h^2) (1 - q/2)^3                                   [1/m^4]
    grad_i W_ij = F(r_ij) (r_i - r_j)

The exact constant 7/(4 pi) is used (DualSPHysics rounds it to 0.557; the difference is
< 1e-4 relative). F needs no division by r, which keeps the pair loop cheap.
"""
import math

import numba


def kernel_constants(h):
    """(a_D, F coefficient -5 a_D / h^2, W(0)) for smoothing length h [m]."""
    a = 7.0 / (4.0 * math.pi * h * h)
    return a, -5.0 * a / (h * h), a


@numba.njit(cache=True, inline="always")
def wendland_w(r, inv_h, a):
    """W(r) [1/m^2]; the caller guarantees r <= 2h."""
    t = 1.0 - 0.5 * r * inv_h
    t2 = t * t
    return a * t2 * t2 * (2.0 * r * inv_h + 1.0)


@numba.njit(cache=True, inline="always")
def wendland_f(r, inv_h, fcoef):
    """F(r) = (1/r) dW/dr [1/m^4]; the caller guarantees r <= 2h."""
    t = 1.0 - 0.5 * r * inv_h
    return fcoef * t * t * t
