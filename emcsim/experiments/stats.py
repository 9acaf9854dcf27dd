"""Honest error bars: t-intervals, Wilson intervals, paired differences."""

from __future__ import annotations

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
    a = np.asarray(x, dtype=float)
    n = a.size
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, 0, confidence)
    m = float(a.mean())
    if n < 2:
        return Interval(m, math.nan, math.nan, n, confidence)
    se = float(a.std(ddof=1)) / math.sqrt(n)
    q = float(stats.t.ppf(0.5 + confidence / 2, n - 1))
    return Interval(m, m - q * se, m + q * se, n, confidence)


def wilson(k: int, n: int, confidence: float = 0.95) -> Interval:
    """Wilson score interval of a proportion ``k / n``.

    Examples
    --------
    >>> round(wilson(0, 10).high, 4)
    0.2775
    """
    if n == 0:
        return Interval(math.nan, 0.0, 1.0, 0, confidence)
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # clamp so that rounding never puts the estimate outside its own interval
    return Interval(p, min(p, max(0.0, centre - half)), max(p, min(1.0, centre + half)), n,
                    confidence)


def paired_difference(a: np.ndarray | list[float], b: np.ndarray | list[float],
                      confidence: float = 0.95) -> Interval:
    """Mean of ``a - b`` over pairs with a t-interval (pairs share seeds)."""
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"paired samples: shapes {x.shape} and {y.shape} differ")
    return mean_ci(x - y, confidence)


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
