"""Wendland C2 kernel in 2-D and 3-D (Wendland 1995; docs/theory.md §1).

    W(r)  = a_D (1 - q/2)^4 (2q + 1),      q = r/h in [0, 2]
            a_2 = 7 / (4 pi h^2)  [1/m^2],  a_3 = 21 / (16 pi h^3)  [1/m^3]
    F(r)  = (1/r) dW/dr = -(5 a_D / h^2) (1 - q/2)^3                      [1/m^(D+2)]
    grad_i W_ij = F(r_ij) (r_i - r_j)

The exact constants are used (DualSPHysics rounds them to 0.557 and 0.41778; the
difference is < 1e-4 relative). F needs no division by r, which keeps the pair loop cheap.
"""
import math

import numba

def kernel_constants(h, dim=2):
    """(a_D, F coefficient -5 a_D / h^2, W(0) = a_D) for smoothing length h [m]."""
    if dim == 2:
        a = 7.0 / (4.0 * math.pi * h * h)
    elif dim == 3:
        a = 21.0 / (16.0 * math.pi * h * h * h)
    else:
        raise ValueError(f"dimension {dim}: 2 or 3")
    return a, -5.0 * a / (h * h), a


@numba.njit(cache=True, inline="always")
def wendland_w(r, inv_h, a):
    """W(r) [1/m^D]; the caller guarantees r <= 2h."""
    t = 1.0 - 0.5 * r * inv_h
    t2 = t * t
    return a * t2 * t2 * (2.0 * r * inv_h + 1.0)


@numba.njit(cache=True, inline="always")
def wendland_f(r, inv_h, fcoef):
    """F(r) = (1/r) dW/dr [1/m^(D+2)]; the caller guarantees r <= 2h."""
    t = 1.0 - 0.5 * r * inv_h
    return fcoef * t * t * t
