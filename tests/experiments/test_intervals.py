"""Tests of gaavoid_cosim.experiments.intervals: Wilson and exact Poisson 95 % intervals."""

from __future__ import annotations

import math

import pytest
from scipy.stats import binomtest, chi2

from gaavoid_cosim.experiments.intervals import format_interval, poisson_rate, wilson


@pytest.mark.parametrize(
    "k,n,low,high",
    [
        (0, 10, 0.0, 0.27753),  # no success: the low end is 0, the high end is not
        (10, 10, 0.72247, 1.0),  # every run: the high end is 1
        (5, 10, 0.23659, 0.76341),  # symmetric about 1/2
        (196, 200, 0.94971, 0.99220),  # 0.980 [0.950, 0.992]
    ],
)
def test_wilson_known_values(k: int, n: int, low: float, high: float) -> None:
    lo, hi = wilson(k, n)
    assert lo == pytest.approx(low, abs=5e-6) and hi == pytest.approx(high, abs=5e-6)


@pytest.mark.parametrize("k,n", [(0, 1), (1, 3), (7, 50), (199, 200), (1990, 2000)])
def test_wilson_agrees_with_scipy(k: int, n: int) -> None:
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert wilson(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_wilson_without_runs_is_nan_and_bad_counts_are_refused() -> None:
    assert all(math.isnan(x) for x in wilson(0, 0))
    with pytest.raises(ValueError, match="k must be <= n"):
        wilson(3, 2)
    with pytest.raises(ValueError, match="n must be an integer >= 0"):
        wilson(0, -1)
    with pytest.raises(ValueError, match="k must be an integer >= 0"):
        wilson(True, 2)


def test_poisson_rate_known_values() -> None:
    # no onset in 200 runs: [0, -ln(0.025)/200], the exact upper bound of a zero count
    lo, hi = poisson_rate(0, 200)
    assert lo == 0.0 and hi == pytest.approx(-math.log(0.025) / 200, rel=1e-9)
    assert hi == pytest.approx(0.018444, abs=1e-6)
    # 5 onsets in 200 runs (0.025 per run): Garwood [1.6235, 11.6683] / 200
    lo, hi = poisson_rate(5, 200)
    assert lo == pytest.approx(1.62348 / 200, rel=1e-5)
    assert hi == pytest.approx(11.66833 / 200, rel=1e-5)
    assert lo < 5 / 200 < hi


def test_poisson_rate_is_the_chi_square_interval_and_checks_its_input() -> None:
    lo, hi = poisson_rate(12, 40, level=0.9)
    assert lo == pytest.approx(chi2.ppf(0.05, 24) / 2 / 40)
    assert hi == pytest.approx(chi2.ppf(0.95, 26) / 2 / 40)
    assert all(math.isnan(x) for x in poisson_rate(0, 0))
    with pytest.raises(ValueError, match="level must be in"):
        poisson_rate(1, 10, level=1.0)
    with pytest.raises(ValueError, match="count must be an integer >= 0"):
        poisson_rate(-1, 10)


def test_format_interval() -> None:
    assert format_interval(0.98, wilson(196, 200)) == "0.980 [0.950, 0.992]"
    assert format_interval(math.nan, (math.nan, math.nan)) == "n/a"
