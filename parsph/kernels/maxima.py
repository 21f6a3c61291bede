"""Largest values over a set of particles, for the time-step limits (docs/theory.md §10.1)
and the re-sort test (§1, neighbour search): max |a_i|, max |u_i|, max (viscdt)_i over the fluid, and the
largest displacement |x_i - x_i^sort| since the last sort.

Each takes `rows`, the indices of the particles to search (a rank's owned fluid, or every
owned particle), and returns 0.0 when `rows` is empty. A NaN in the data makes the result
NaN (as numpy's max does), so a broken state is never hidden by the maximum. The maximum
of exactly rounded values does not depend on the order of the search: the same bits on
any rank count, one pass each, serial (a few microseconds per thousand particles).
"""
import math

import numba


@numba.njit(cache=True, inline="always")
def _keep_larger(m, x):
    """The larger of m and x, NaN if either is."""
    return x if (x > m or x != x) else m


@numba.njit(cache=True)
def largest(rows, values):
    """max over k in rows of values[k] (any sign)."""
    if rows.shape[0] == 0:
        return 0.0
    m = -math.inf
    for k in range(rows.shape[0]):
        m = _keep_larger(m, values[rows[k]])
    return m


@numba.njit(cache=True)
def largest_norm(rows, vectors):
    """max over k in rows of |vectors[k]| = sqrt(sum_c vectors[k, c]^2), the squares summed
    in column order [units of the vectors]."""
    m = 0.0
    for k in range(rows.shape[0]):
        i = rows[k]
        s = vectors[i, 0] * vectors[i, 0]
        for c in range(1, vectors.shape[1]):
            s += vectors[i, c] * vectors[i, c]
        m = _keep_larger(m, math.sqrt(s))
    return m


@numba.njit(cache=True)
def largest_distance(rows, a, b):
    """max over k in rows of |a[k] - b[k]| [m]."""
    m = 0.0
    for k in range(rows.shape[0]):
        i = rows[k]
        d = a[i, 0] - b[i, 0]
        s = d * d
        for c in range(1, a.shape[1]):
            d = a[i, c] - b[i, c]
            s += d * d
        m = _keep_larger(m, math.sqrt(s))
    return m
