"""Tests of the error bars: Student-t intervals, Wilson intervals, paired differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from emcsim.experiments.stats import Interval, mean_ci, paired_difference, wilson


@pytest.mark.parametrize("n", [2, 3, 10, 57])
@pytest.mark.parametrize("confidence", [0.9, 0.95, 0.99])
def test_mean_ci_matches_scipy(n: int, confidence: float) -> None:
    rng = np.random.default_rng(n * 100 + int(confidence * 100))
    x = rng.normal(3.0, 2.0, n)
    iv = mean_ci(x, confidence)
    lo, hi = stats.t.interval(confidence, n - 1, loc=x.mean(), scale=stats.sem(x))
    assert iv.estimate == pytest.approx(x.mean(), rel=1e-14)
    assert iv.low == pytest.approx(lo, rel=1e-12, abs=1e-12)
    assert iv.high == pytest.approx(hi, rel=1e-12, abs=1e-12)
    assert (iv.n, iv.confidence) == (n, confidence)
    assert iv.half_width == pytest.approx(0.5 * (hi - lo), rel=1e-12)


def test_mean_ci_small_samples() -> None:
    e = mean_ci([])
    assert e.n == 0 and all(math.isnan(v) for v in (e.estimate, e.low, e.high))
    one = mean_ci([4.5])
    assert one.n == 1 and one.estimate == 4.5 and math.isnan(one.low) and math.isnan(one.high)
    const = mean_ci([2.0, 2.0, 2.0])
    assert (const.low, const.estimate, const.high) == (2.0, 2.0, 2.0)


def test_mean_ci_coverage() -> None:
    """2000 samples of n = 10: the 95% interval covers the true mean 93.5%-96.5% of the time."""
    rng = np.random.default_rng(20240601)
    mu = 1.7
    cover = 0
    for _ in range(2000):
        iv = mean_ci(rng.normal(mu, 3.0, 10))
        cover += iv.low <= mu <= iv.high
    assert 0.935 <= cover / 2000 <= 0.965


@pytest.mark.parametrize(("k", "n", "low", "high"), [
    (0, 10, 0.0, 0.2775),
    (5, 10, 0.2366, 0.7634),
    (10, 10, 0.7225, 1.0),
    (1, 20, 0.0089, 0.2361),
    (50, 100, 0.4038, 0.5962),
])
def test_wilson_known_values(k: int, n: int, low: float, high: float) -> None:
    iv = wilson(k, n)
    assert iv.estimate == k / n and iv.n == n
    assert iv.low == pytest.approx(low, abs=5e-5)
    assert iv.high == pytest.approx(high, abs=5e-5)


def test_wilson_formula_and_bounds() -> None:
    z = stats.norm.ppf(0.975)
    for n in (1, 7, 40):
        for k in range(n + 1):
            p = k / n
            centre = (p + z * z / (2 * n)) / (1 + z * z / n)
            half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
            iv = wilson(k, n)
            assert iv.low == pytest.approx(max(0.0, centre - half), abs=1e-12)
            assert iv.high == pytest.approx(min(1.0, centre + half), abs=1e-12)
            assert 0.0 <= iv.low <= p + 1e-15 and p - 1e-15 <= iv.high <= 1.0
    # symmetric under k -> n - k
    a, b = wilson(3, 11), wilson(8, 11)
    assert a.low == pytest.approx(1 - b.high, abs=1e-12)
    empty = wilson(0, 0)
    assert empty.n == 0 and math.isnan(empty.estimate) and (empty.low, empty.high) == (0.0, 1.0)


@pytest.mark.parametrize("n", [3, 7, 10, 13])
def test_wilson_extremes_contain_estimate(n: int) -> None:
    assert wilson(0, n).low == 0.0
    assert wilson(n, n).high == 1.0


def test_paired_difference() -> None:
    rng = np.random.default_rng(5)
    a = rng.normal(10, 1, 15)
    b = a - 0.3 + rng.normal(0, 0.1, 15)
    d = paired_difference(a, b)
    ref = mean_ci(a - b)
    assert d == ref
    assert d.low > 0  # pairing removes the shared variation
    assert paired_difference(list(a), list(b)) == ref
    with pytest.raises(ValueError, match="shapes"):
        paired_difference(a, b[:-1])
    with pytest.raises(ValueError, match="shapes"):
        paired_difference(a.reshape(3, 5), b)


def test_interval_as_dict() -> None:
    iv = Interval(1.0, 0.5, 1.5, 4, 0.95)
    assert iv.as_dict() == {"estimate": 1.0, "low": 0.5, "high": 1.5, "n": 4,
                            "confidence": 0.95}
    assert iv.half_width == 0.5


def test_sequential_stops_when_the_interval_is_narrow_enough() -> None:
    from emcsim.experiments.stats import sequential

    rng = np.random.default_rng(3)
    pool = rng.normal(100.0, 10.0, 1000)
    values, iv = sequential(lambda r: float(pool[r]), rel_half_width=0.02, r_min=10,
                            r_max=500, batch=5)
    # independently: the first n at which the t half-width drops below 2% of the mean
    n_expected = None
    for n in [10, *range(15, 501, 5)]:
        x = pool[:n]
        half = stats.t.ppf(0.975, n - 1) * x.std(ddof=1) / np.sqrt(n)
        if half <= 0.02 * abs(x.mean()):
            n_expected = n
            break
    assert len(values) == n_expected
    assert iv.half_width <= 0.02 * iv.estimate


def test_sequential_stops_at_r_max_and_skips_invalid() -> None:
    from emcsim.experiments.stats import sequential

    values, iv = sequential(lambda r: None if r % 2 else float(r), rel_half_width=1e-6,
                            r_min=4, r_max=20, batch=4)
    assert len(values) == 20 and iv.n == 10
    with pytest.raises(ValueError, match="r_min"):
        sequential(lambda r: 1.0, r_min=0)


# -- the library behind the intervals (issue 11): scipy.stats, equal to the closed forms --
def _closed_form_t(x: np.ndarray, confidence: float) -> tuple[float, float]:
    """The hand-written interval these functions used before scipy.stats computed it."""
    m, se = x.mean(), x.std(ddof=1) / math.sqrt(x.size)
    q = stats.t.ppf(0.5 + confidence / 2, x.size - 1)
    return m - q * se, m + q * se


def _closed_form_wilson(k: int, n: int, confidence: float) -> tuple[float, float]:
    z = stats.norm.ppf(0.5 + confidence / 2)
    p, den = k / n, 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


@pytest.mark.parametrize("confidence", [0.9, 0.95, 0.9999])
def test_intervals_are_scipy_tests_and_equal_the_old_closed_forms(confidence: float) -> None:
    rng = np.random.default_rng(11)
    for n in (2, 3, 10, 200):
        x = rng.normal(1000.0, 300.0, n)
        y = x + rng.normal(-50.0, 20.0, n)
        iv = mean_ci(x, confidence)
        ref = stats.ttest_1samp(x, 0.0).confidence_interval(confidence)
        old = _closed_form_t(x, confidence)
        for got, want, before in ((iv.low, ref.low, old[0]), (iv.high, ref.high, old[1])):
            assert got == pytest.approx(want, rel=1e-12)
            assert got == pytest.approx(before, rel=1e-12)
        d = paired_difference(y, x, confidence)
        ref = stats.ttest_rel(y, x).confidence_interval(confidence)
        assert (d.low, d.high) == pytest.approx((ref.low, ref.high), rel=1e-12)
        assert (d.low, d.high) == pytest.approx(_closed_form_t(y - x, confidence), rel=1e-12)
        assert d.n == n
    for n in (1, 7, 40, 1000):
        for k in sorted({0, 1, n // 3, n // 2, n - 1, n}):
            iv = wilson(k, n, confidence)
            ref = stats.binomtest(k, n).proportion_ci(confidence, method="wilson")
            assert (iv.low, iv.high) == pytest.approx((ref.low, ref.high), abs=1e-12)
            assert (iv.low, iv.high) == pytest.approx(_closed_form_wilson(k, n, confidence),
                                                      abs=1e-12)


def test_the_interval_comparison_can_fail() -> None:
    """The closed form is a real reference: a wrong quantile is caught."""
    x = np.random.default_rng(2).normal(0.0, 1.0, 10)
    lo, _ = _closed_form_t(x, 0.95)
    assert mean_ci(x, 0.9).low != pytest.approx(lo, rel=1e-12)
    assert wilson(3, 10, 0.9).high != pytest.approx(_closed_form_wilson(3, 10, 0.95)[1],
                                                    abs=1e-12)
