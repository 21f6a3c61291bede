"""Tait equation of state and its inverse (docs/theory.md §2.1).

    p   = B [ (rho/rho0)^gamma - 1 ]          [Pa],  B = c0^2 rho0 / gamma
    rho = rho0 (p/B + 1)^(1/gamma)            [kg/m^3]

`root_minus_one(x, series)` evaluates (1 + x)^(1/gamma) - 1. In the pair loops x is the
hydrostatic ratio rho0 g dz / B (~1e-3), where a truncated binomial series is exact to
double precision and much cheaper than pow(); larger |x| falls back to pow().
"""
import numba
import numpy as np

SERIES_ORDER = 11
SERIES_LIMIT = 1e-2   # |x|^12 / |x| < 1e-22 here: below double rounding


def root_series(gamma):
    """Binomial coefficients c_k of (1 + x)^(1/gamma) = 1 + sum_k c_k x^k, k = 1..11,
    as an array for `root_minus_one` (element 0 holds 1/gamma for the pow() fallback)."""
    a = 1.0 / gamma
    c = np.empty(SERIES_ORDER + 1)
    c[0] = a
    ck = 1.0
    for k in range(1, SERIES_ORDER + 1):
        ck *= (a - (k - 1)) / k
        c[k] = ck
    return c


@numba.njit(cache=True, inline="always")
def root_minus_one(x, series):
    if abs(x) < SERIES_LIMIT:
        s = series[SERIES_ORDER]
        for k in range(SERIES_ORDER - 1, 0, -1):
            s = s * x + series[k]
        return s * x
    return (1.0 + x) ** series[0] - 1.0


@numba.njit(cache=True)
def tait_pressure(rho, rho0, B, gamma, out):
    """out[i] = B((rho_i/rho0)^gamma - 1) for every particle."""
    for i in range(rho.shape[0]):
        out[i] = B * ((rho[i] / rho0) ** gamma - 1.0)


def tait_density(p, rho0, B, gamma):
    """Inverse EOS (numpy, vectorised)."""
    return rho0 * (np.asarray(p) / B + 1.0) ** (1.0 / gamma)
