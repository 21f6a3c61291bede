"""Exact sums of float64 values, the same to the last bit whatever the order of the terms
and however they are split over ranks.

A float sum rounds after every addition, so its last bits depend on the order of the terms;
summed per rank and then across ranks, on the rank count. parsph promises bit-identical
answers on any rank count, so the sums that it reports (the diagnostics) and the dot
products of its iterative solvers are exact instead: every finite double is an integer
times a power of two,

    x = M 2^(E - 53),   M integer, |M| < 2^53,  -1074 <= E - 53 + 53 <= 1024,

so the sum of any set of doubles is an integer multiple of 2^-OFFSET (OFFSET = 1126, the
smallest exponent E - 53 a subnormal reaches). The terms are accumulated per exponent in
int64 bins (the mantissa split into a high and a low 26-bit part, so 2^35 terms fit without
overflow), the bins of a rank become one Python integer, the integers of the ranks are
added (exactly, in any order), and the total is rounded once to the nearest double
(Python's int / int division rounds correctly). The result is the correctly rounded exact
sum: independent of order, split and rank count. NaN and infinities are counted apart and
give NaN / ±inf as IEEE addition would.

A partial sum is a small object array ``[integer, n_nan, n_pos_inf, n_neg_inf]`` per sum;
partials add element-wise (``+``), which is what the Domain's reduction does.
"""
from __future__ import annotations

import math

import numba
import numpy as np

OFFSET = 1126            # 2^-OFFSET is the unit of the integer accumulator
_N_BINS = 2100           # exponents E - 53 + OFFSET of finite doubles: 0 .. 2097
_LOW_BITS = 26
_LOW_MASK = (1 << _LOW_BITS) - 1


@numba.njit(cache=True)
def _accumulate(bits, high, low, special):
    """Add the terms (their IEEE-754 bits, int64) to the bins: high[k] 2^26 + low[k] counts
    units of 2^(k - OFFSET); special = [n_nan, n_pos_inf, n_neg_inf]. A normal double is
    (2^52 + fraction) 2^(E - 1075) with E its biased exponent, a subnormal fraction
    2^-1074: bin E + 51, or 52. Returns the lowest and highest bin used."""
    k_lo = _N_BINS
    k_hi = -1
    frac_mask = np.int64((1 << 52) - 1)
    for i in range(bits.size):
        b = bits[i]
        biased = (b >> 52) & 0x7FF
        frac = b & frac_mask
        if biased == 0x7FF:                 # inf or NaN
            if frac != 0:
                special[0] += 1
            elif b < 0:
                special[2] += 1
            else:
                special[1] += 1
            continue
        if biased == 0:
            if frac == 0:
                continue                    # +0 or -0
            mant = frac
            k = 52
        else:
            mant = frac | (np.int64(1) << 52)
            k = biased + 51
        if b < 0:
            mant = -mant
        hi = mant >> _LOW_BITS              # floor: mant = hi 2^26 + lo, 0 <= lo < 2^26
        high[k] += hi
        low[k] += mant - (hi << _LOW_BITS)
        if k < k_lo:
            k_lo = k
        if k > k_hi:
            k_hi = k
    return k_lo, k_hi


_N_WORDS = (_N_BINS + _LOW_BITS + 64) // 32 + 4   # room for the top bin and its carries


@numba.njit(cache=True)
def _fold(high, low, k_lo, k_hi, words):
    """The bins as a number in base 2^32, words[m] the digit of 2^(32 m) (all but the top
    one in [0, 2^32), the top one signed). Returns the lowest and highest word used."""
    mask = np.int64(0xFFFFFFFF)
    for k in range(k_lo, k_hi + 1):
        for v, shift in ((high[k], k + _LOW_BITS), (low[k], k)):
            if v == 0:
                continue
            # v < 2^62 in magnitude: in two pieces of < 2^31, each shifted by < 32 bits
            for piece, at in ((v & np.int64(0x7FFFFFFF), shift), (v >> 31, shift + 31)):
                m = at >> 5
                t = piece << (at & 31)             # |t| < 2^63
                words[m] += t & mask
                words[m + 1] += t >> 32
    m_lo = k_lo >> 5
    m_hi = ((k_hi + _LOW_BITS + 62) >> 5) + 1
    for m in range(m_lo, m_hi):                    # carries (floor: signs are fine)
        carry = words[m] >> 32
        words[m] -= carry << 32
        words[m + 1] += carry
    return m_lo, m_hi


def partial_sum(x) -> np.ndarray:
    """The exact partial sum of the float64 values x (any shape), as
    ``[integer, n_nan, n_pos_inf, n_neg_inf]`` (object array)."""
    x = np.ascontiguousarray(x, dtype=np.float64).ravel()
    high = np.zeros(_N_BINS, dtype=np.int64)
    low = np.zeros(_N_BINS, dtype=np.int64)
    special = np.zeros(3, dtype=np.int64)
    k_lo, k_hi = _accumulate(x.view(np.int64), high, low, special)
    total = 0
    if k_hi >= 0:
        words = np.zeros(_N_WORDS, dtype=np.int64)
        m_lo, m_hi = _fold(high, low, k_lo, k_hi, words)
        for m in range(m_lo, m_hi + 1):
            if words[m]:
                total += int(words[m]) << (32 * m)
    return np.array([total, int(special[0]), int(special[1]), int(special[2])], dtype=object)


def partial_sums(arrays) -> np.ndarray:
    """Partial sums of several arrays, concatenated (4 entries per array), so that one
    reduction serves them all."""
    if not len(arrays):
        return np.zeros(0, dtype=object)
    return np.concatenate([partial_sum(a) for a in arrays])


def rounded(partial) -> float:
    """The double nearest to the exact sum that `partial` (4 entries) holds."""
    total, n_nan, n_pos, n_neg = (int(v) for v in partial)
    if n_nan or (n_pos and n_neg):
        return math.nan
    if n_pos:
        return math.inf
    if n_neg:
        return -math.inf
    try:
        return total / (1 << OFFSET)
    except OverflowError:
        return math.inf if total > 0 else -math.inf


def rounded_all(partials) -> np.ndarray:
    """float64 array of the sums that concatenated partials hold."""
    partials = np.asarray(partials, dtype=object).reshape(-1, 4)
    return np.array([rounded(p) for p in partials], dtype=np.float64)


def exact_sum(x) -> float:
    """The correctly rounded sum of the values x on one process."""
    return rounded(partial_sum(x))
