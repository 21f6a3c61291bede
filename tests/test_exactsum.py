"""Exact sums (parsph.exactsum): the correctly rounded sum of the terms, the same bits in
any order and for any split of the terms over ranks (what makes the diagnostics
bit-identical on any rank count; the end-to-end check is tests/test_mpi.py)."""
import math
from fractions import Fraction

import numpy as np
import pytest

from parsph.exactsum import exact_sum, partial_sum, partial_sums, rounded, rounded_all


def correctly_rounded(x):
    """The reference: exact rational sum, rounded once (Fraction -> float rounds to
    nearest, ties to even)."""
    return float(sum((Fraction(float(v)) for v in x), Fraction(0)))


@pytest.fixture(scope="module")
def wide():
    """Terms over 600 decades, of both signs, with heavy cancellation and subnormals."""
    rng = np.random.default_rng(7)
    x = rng.normal(size=5000) * 10.0 ** rng.integers(-300, 300, size=5000)
    x = np.concatenate([x, -x[:2000] * (1 + 1e-15), [5e-324, -1e-310, 3e-320]])
    rng.shuffle(x)
    return x


def test_exact_sum_is_the_correctly_rounded_sum(wide):
    assert exact_sum(wide) == correctly_rounded(wide)
    small = np.random.default_rng(3).normal(size=1000)
    assert exact_sum(small) == correctly_rounded(small)
    # where naive summation loses everything: 1 + 1e-16 * 10 - 1
    x = np.array([1.0] + [1e-16] * 10 + [-1.0])
    assert exact_sum(x) == correctly_rounded(x) == pytest.approx(1e-15, rel=1e-15)
    assert float(np.sum(x)) != exact_sum(x)


def test_the_same_bits_in_any_order_and_any_split(wide):
    rng = np.random.default_rng(11)
    whole = exact_sum(wide)
    for _ in range(5):
        perm = wide[rng.permutation(wide.size)]
        assert exact_sum(perm) == whole
        cuts = np.sort(rng.choice(wide.size, size=rng.integers(1, 8), replace=False))
        parts = [partial_sum(p) for p in np.split(perm, cuts)]   # "ranks", in any order
        total = parts[0]
        for p in parts[1:]:
            total = total + p
        assert rounded(total) == whole


def test_several_sums_in_one_reduction():
    a, b = np.arange(10.0), np.array([0.1, 0.2, 0.3])
    p = partial_sums([a, b])
    q = partial_sums([a[:4], b[:1]]) + partial_sums([a[4:], b[1:]])
    assert list(rounded_all(p)) == list(rounded_all(q)) == [45.0, correctly_rounded(b)]
    assert rounded_all(partial_sums([])).size == 0


def test_non_finite_terms_as_ieee_addition():
    assert math.isnan(exact_sum([1.0, np.nan]))
    assert exact_sum([1.0, np.inf]) == math.inf
    assert exact_sum([-np.inf, 2.0]) == -math.inf
    assert math.isnan(exact_sum([np.inf, -np.inf]))
    assert exact_sum([1e308, 1e308]) == math.inf       # overflow of the rounded sum
    assert exact_sum([1e308, 1e308, -1e308]) == 1e308   # but not of the exact one
    assert exact_sum([]) == 0.0 and exact_sum([-0.0]) == 0.0
    assert exact_sum([5e-324, 5e-324]) == 1e-323
