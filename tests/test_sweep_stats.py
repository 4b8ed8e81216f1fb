"""aggregate.csv's statistics against closed forms and independent computations."""

from __future__ import annotations

import math
import statistics

import pytest
from scipy import stats as sps

from supervisor.sweep import stats


def wilson_closed_form(k: int, n: int, z: float = 1.959963984540054):
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


@pytest.mark.parametrize("k,n", [(0, 20), (20, 20), (7, 20), (1, 3), (13, 40), (1, 1)])
def test_wilson_interval_matches_the_closed_form(k, n):
    s = stats.summarise_boolean([True] * k + [False] * (n - k))
    lo, hi = wilson_closed_form(k, n)
    assert (s.n, s.mean) == (n, k / n)
    assert s.ci_low == pytest.approx(lo, abs=1e-12) and s.ci_high == pytest.approx(hi, abs=1e-12)
    assert 0.0 <= s.ci_low <= s.mean <= s.ci_high <= 1.0
    assert s.std is None


def test_wilson_twenty_of_twenty():
    s = stats.summarise_boolean([True] * 20)
    assert round(s.ci_low, 3) == 0.839 and s.ci_high == pytest.approx(1.0)


def test_numeric_mean_std_and_t_interval():
    xs = [0.77, 2.8, 3.434, 1.9, 2.2]
    s = stats.summarise_numeric(xs)
    mean, sd = statistics.fmean(xs), statistics.stdev(xs)
    lo, hi = sps.t.interval(0.95, len(xs) - 1, loc=mean, scale=sd / math.sqrt(len(xs)))
    assert s.mean == pytest.approx(mean, rel=1e-15)
    assert s.std == pytest.approx(sd, rel=1e-12)
    assert (s.ci_low, s.ci_high) == (pytest.approx(lo, rel=1e-12), pytest.approx(hi, rel=1e-12))


def test_order_does_not_change_a_bit():
    xs = [0.1 * i + 1e-9 * (i % 3) for i in range(50)]
    a = stats.summarise_numeric(xs)
    b = stats.summarise_numeric(list(reversed(xs)))
    assert a == b


def test_missing_values_and_degenerate_cases():
    s = stats.summarise("numeric", [1.0, None, None])
    assert (s.n, s.n_missing, s.mean, s.std, s.ci_low) == (1, 2, 1.0, None, None)
    s = stats.summarise("boolean", [None])
    assert (s.n, s.mean, s.n_missing) == (0, None, 1)
    assert stats.summarise("text", ["a"]) is None
