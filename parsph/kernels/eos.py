"""Tait equation of state and its inverse (docs/theory.md §2.1).

    p   = B [ (rho/rho0)^gamma - 1 ]          [Pa],  B = c0^2 rho0 / gamma
    rho = rho0 (p/B + 1)^(1/gamma)            [kg/m^3]

`root_minus_one(x, series)` evaluates (1 + x)^(1/gamma) - 1. In the pair loops x is the
hydrostatic ratio rho0 g dz / B (~1e-3), where a truncated binomial series is exact to
double precision and much cheaper than pow(): 7 terms while they suffice (|x| below a
limit derived from the coefficients, 6.8e-3 for gamma = 7: every run whose support is
below ~5 % of the liquid depth), 11 terms up to |x| = 0.01, pow() beyond.
"""
import numba
import numpy as np

SERIES_ORDER = 11
SHORT_ORDER = 7
SERIES_LIMIT = 1e-2   # 11 terms: |c_12 / c_1| |x|^11 < 1e-23 here, far below double rounding
SHORT_LIMIT_AT = SERIES_ORDER + 1   # the element of root_series holding the 7-term limit
HALF_ULP = 2.0 ** -54


def root_series(gamma):
    """The binomial coefficients c_k of (1 + x)^(1/gamma) = 1 + sum_k c_k x^k, k = 1..11,
    as an array for `root_minus_one`: element 0 holds 1/gamma (the pow() fallback),
    element 12 the largest |x| at which the 7-term sum is exact, i.e. where the first
    neglected term |c_8 x^8| stays below half an ulp of the leading term |c_1 x| (the
    later terms fall off by a further factor |x| each)."""
    a = 1.0 / gamma
    c = np.empty(SERIES_ORDER + 2)
    c[0] = a
    ck = 1.0
    for k in range(1, SERIES_ORDER + 1):
        ck *= (a - (k - 1)) / k
        c[k] = ck
    rest = abs(c[SHORT_ORDER + 1] / c[1])   # 0 when the series ends (1/gamma an integer)
    short = (HALF_ULP / rest) ** (1.0 / SHORT_ORDER) if rest > 0 else SERIES_LIMIT
    c[SHORT_LIMIT_AT] = min(short, SERIES_LIMIT)
    return c


@numba.njit(cache=True, inline="always")
def root_minus_one(x, series):
    ax = abs(x)
    if ax < series[SHORT_LIMIT_AT]:
        s = series[SHORT_ORDER]
        for k in range(SHORT_ORDER - 1, 0, -1):
            s = s * x + series[k]
        return s * x
    if ax < SERIES_LIMIT:
        s = series[SERIES_ORDER]
        for k in range(SERIES_ORDER - 1, 0, -1):
            s = s * x + series[k]
        return s * x
    return (1.0 + x) ** series[0] - 1.0


@numba.njit(parallel=True, cache=True)
def tait_pressure(rho, rho0, B, gamma, out):
    """out[i] = B((rho_i/rho0)^gamma - 1) for every particle."""
    for i in numba.prange(rho.shape[0]):
        out[i] = B * ((rho[i] / rho0) ** gamma - 1.0)


def tait_density(p, rho0, B, gamma):
    """Inverse EOS (numpy, vectorised)."""
    return rho0 * (np.asarray(p) / B + 1.0) ** (1.0 / gamma)
