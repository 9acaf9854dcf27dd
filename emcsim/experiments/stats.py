"""Honest error bars: t-intervals, Wilson intervals, paired differences, from scipy.stats.

:func:`mean_ci` is scipy's Student-t interval (:meth:`scipy.stats.t.interval` around the
mean with the sample's standard error: the interval of
``scipy.stats.ttest_1samp(x).confidence_interval()``, without the test statistic and
p-value that the planner never reads and that cost it three times as much);
:func:`wilson` is ``scipy.stats.binomtest(k, n).proportion_ci(method="wilson")``, memoized
(a pure function of integers; the planner asks for the same ``(k, n)`` at every look); and
:func:`paired_difference` is ``scipy.stats.ttest_rel(a, b).confidence_interval()``. Each
comes back as an :class:`Interval` that also carries ``n`` and the confidence. What stays
ours is what scipy does not define: the estimate and NaN bounds of samples too small for an
interval (n < 2; a proportion of no trials), and the clamp that keeps a proportion inside
its own interval after rounding. The results equal the closed forms they replaced to within
1e-15 (``tests/test_stats.py``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = ["Interval", "mean_ci", "wilson", "paired_difference", "sequential"]


@dataclass(frozen=True)
class Interval:
    """An estimate with a two-sided confidence interval.

    Attributes
    ----------
    estimate, low, high : float
    n : int
        Sample size behind it.
    confidence : float
    """

    estimate: float
    low: float
    high: float
    n: int
    confidence: float

    @property
    def half_width(self) -> float:
        """Half the interval width."""
        return 0.5 * (self.high - self.low)

    def as_dict(self) -> dict[str, float]:
        """Plain values for JSON."""
        return {"estimate": self.estimate, "low": self.low, "high": self.high, "n": self.n,
                "confidence": self.confidence}


def mean_ci(x: np.ndarray | list[float], confidence: float = 0.95) -> Interval:
    """Mean with a Student-t confidence interval (NaN bounds for n < 2).

    Parameters
    ----------
    x : array_like, shape (n,)
    confidence : float
    """
    a = np.asarray(x, dtype=float).ravel()
    n = a.size
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, 0, confidence)
    m = float(a.mean())
    if n < 2:
        return Interval(m, math.nan, math.nan, n, confidence)
    se = float(a.std(ddof=1)) / math.sqrt(n)
    if se == 0.0:  # constant sample: the degenerate interval (scipy's scale must be > 0)
        return Interval(m, m, m, n, confidence)
    low, high = stats.t.interval(confidence, n - 1, loc=m, scale=se)
    return Interval(m, float(low), float(high), n, confidence)


def wilson(k: int, n: int, confidence: float = 0.95) -> Interval:
    """Wilson score interval of a proportion ``k / n``.

    Examples
    --------
    >>> round(wilson(0, 10).high, 4)
    0.2775
    """
    if n == 0:
        return Interval(math.nan, 0.0, 1.0, 0, confidence)
    p = k / n
    low, high = _wilson_bounds(int(k), int(n), float(confidence))
    # clamp so that rounding never puts the estimate outside its own interval
    return Interval(p, min(p, low), max(p, high), n, confidence)


@functools.lru_cache(maxsize=65536)
def _wilson_bounds(k: int, n: int, confidence: float) -> tuple[float, float]:
    ci = stats.binomtest(k, n).proportion_ci(confidence, method="wilson")
    return float(ci.low), float(ci.high)


def paired_difference(a: np.ndarray | list[float], b: np.ndarray | list[float],
                      confidence: float = 0.95) -> Interval:
    """Mean of ``a - b`` over pairs with a t-interval (pairs share seeds).

    :func:`scipy.stats.ttest_rel`'s interval; NaN bounds for fewer than two pairs.
    """
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"paired samples: shapes {x.shape} and {y.shape} differ; allowed: "
                         "two 1-d samples of one length")
    d = x - y
    if d.size < 2 or float(d.std(ddof=1)) == 0.0:
        return mean_ci(d, confidence)  # too few pairs, or a constant difference
    ci = stats.ttest_rel(x, y).confidence_interval(confidence)
    return Interval(float(d.mean()), float(ci.low), float(ci.high), d.size, confidence)


def sequential(draw, *, rel_half_width: float = 0.05, r_min: int = 10, r_max: int = 200,
               batch: int = 10, confidence: float = 0.95) -> tuple[list[float | None], Interval]:
    """Replicate until the CI half-width of the mean is small enough, or ``r_max``.

    Parameters
    ----------
    draw : callable
        ``draw(r) -> float | None``: the value of replication ``r`` (``None`` for an
        invalid episode, which counts as a replication but not in the mean).
    rel_half_width : float
        Stop once ``half_width <= rel_half_width * |mean|`` (after at least ``r_min``).
    r_min, r_max, batch : int
        Minimum and maximum replications; replications are added ``batch`` at a time.
    confidence : float

    Returns
    -------
    values : list
        Every replication's value, in order.
    interval : Interval
        The final t-interval of the mean over the valid values.
    """
    if not (0 < r_min <= r_max and batch >= 1 and rel_half_width > 0):
        raise ValueError(f"sequential: r_min={r_min}, r_max={r_max}, batch={batch}, "
                         f"rel_half_width={rel_half_width} not allowed; allowed: "
                         "0 < r_min <= r_max, batch >= 1, rel_half_width > 0")
    values: list[float | None] = []
    while len(values) < r_max:
        start = len(values)
        n = r_min - start if start < r_min else min(batch, r_max - start)
        values.extend([draw(start + k) for k in range(n)])
        iv = mean_ci([v for v in values if v is not None], confidence)
        if iv.n >= 2 and iv.half_width <= rel_half_width * abs(iv.estimate):
            break
    return values, mean_ci([v for v in values if v is not None], confidence)
