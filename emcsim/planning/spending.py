"""How a plan spends its confidence, and the replications a cell can need at most.

**The family.** The confidence a user reads (``confidence``, default 0.95) is about each
load's answer: the chance that *every* claim behind it is true, where a claim is what a
cell's decision asserts (feasible: its value is within the limit; infeasible: beyond it;
within tolerance: its interval holds the limit). A load's answer depends on the cells the
search visits, and which cells it visits depends on the data; but each cell's decision is
a function of its own episodes (its looks and its bound are fixed by its own first stage,
and its seeds are the same whoever visits it), so the event "cell i's claim is wrong" is
defined for every candidate whether visited or not. The union bound over the load's
candidates (times its maps under the worst-case rule, times the SLA's constraints) then
covers the answer whatever the search does, and holds under common random numbers, which
make cells dependent (a spending by visit order would not: it needs the next cell's
errors independent of the earlier cells'). Each test gets
``alpha_test = (1 - confidence) / (candidates x maps x constraints)``.

**Over looks.** A test spends ``alpha_test / 2`` on its final look, at its bound, and
``alpha_test / 2^(j + 2)`` on its ``j``-th earlier look (``j = 0`` the first stage):
a geometric series that sums to less than ``alpha_test / 2`` however many looks a bound
allows, so the allocation never depends on the data. The Bonferroni inequality makes the
chance that any look of any test errs at most ``1 - confidence``.

**The bound.** With a tolerance ``eps`` a test stops by its bound at the latest:

- a cost constraint: Stein's (1945) two-stage size, as in the feasibility check of Batur
  and Kim (2010, "Finding feasible systems in the presence of constraints on multiple
  performance measures", ACM TOMACS 20(3)) with a two-sided interval:
  ``R = ceil((t S0 / eps)^2)``, ``S0`` the per-replication spread of the first stage,
  ``t`` the t quantile of the final look with the first stage's degrees of freedom. At
  ``R`` the interval ``estimate +- t S0 / sqrt(R)`` (exact for normal costs: the mean of
  all ``R`` episodes is independent of the first stage's variance) is at most ``eps``
  wide on each side, so it lies on one side of the limit or holds it within ``eps``;
- a PoF constraint: the smallest ``R`` at which every count of failures whose Wilson
  interval (final level) holds the limit gives a half-width at most ``eps``; it needs no
  data, so it is known before the cell runs.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

from scipy import special

from emcsim.config import ConfigError
from emcsim.experiments.stats import wilson

__all__ = ["FINAL_SHARE", "Spending", "Tolerance", "pof_bound", "stein_bound"]

#: the share of a test's alpha spent on its final look (the rest on the looks before it)
FINAL_SHARE = 0.5

#: the largest bound a cell may get (a spread this large for its tolerance is refused)
MAX_BOUND = 10**6


@dataclass(frozen=True)
class Tolerance:
    """An indifference zone: ``value`` in the limit's units, or ``value`` times the limit
    when ``relative``."""

    value: float
    relative: bool = True

    def __post_init__(self) -> None:
        v = self.value
        if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                and v > 0):
            raise ConfigError(f"tolerance: {v!r} is not allowed; allowed: a number > 0 "
                              "(absolute) or a percentage of the limit such as 1%")

    @classmethod
    def parse(cls, text: str, name: str = "--tolerance") -> Tolerance:
        """``"1%"`` (a fraction of the limit) or ``"10"`` (absolute)."""
        s = str(text).strip()
        rel = s.endswith("%")
        try:
            v = float(s[:-1] if rel else s)
        except ValueError:
            raise ConfigError(f"{name}: {text!r} is not allowed; allowed: a number > 0 or a "
                              "percentage such as 1%") from None
        if not (math.isfinite(v) and v > 0) or rel and v >= 100:
            raise ConfigError(f"{name}: {text!r} is out of range; allowed: a number > 0 or a "
                              "percentage in (0%, 100%)")
        return cls(v / 100 if rel else v, rel)

    def absolute(self, limit: float) -> float:
        """The tolerance in the limit's units."""
        return self.value * abs(limit) if self.relative else self.value

    def describe(self) -> str:
        """``1% of the limit`` or ``10``."""
        return f"{100 * self.value:g}% of the limit" if self.relative else f"{self.value:g}"


@dataclass(frozen=True)
class Spending:
    """The alpha of each test and look (module docstring).

    Parameters
    ----------
    confidence : float
        On each load's answer.
    candidates : int
        The load's candidate server counts.
    maps : int
        Tests per cell (the maps under the worst-case rule, 1 pooled).
    constraints : int
        The SLA's constraints (cost forms and PoF).
    """

    confidence: float
    candidates: int
    maps: int = 1
    constraints: int = 1

    @property
    def alpha_test(self) -> float:
        """One test's share of ``1 - confidence``."""
        return (1.0 - self.confidence) / (self.candidates * self.maps * self.constraints)

    def early(self, j: int) -> float:
        """The two-sided confidence of look ``j`` before the final one (``j = 0``: the
        first stage)."""
        return 1.0 - self.alpha_test * (1.0 - FINAL_SHARE) * 2.0 ** -(j + 1)

    @property
    def final(self) -> float:
        """The two-sided confidence of the final look."""
        return 1.0 - self.alpha_test * FINAL_SHARE

    def describe(self) -> str:
        """One line for the header."""
        return (f"{1 - self.confidence:.2g} spent over {self.candidates} candidates"
                + (f" x {self.maps} maps" if self.maps > 1 else "")
                + (f" x {self.constraints} constraints" if self.constraints > 1 else "")
                + f": {self.alpha_test:.2e} a test, half at its bound "
                f"({self.final:.5f}), a quarter at its first look ({self.early(0):.5f})")


def stein_bound(s0: float, df0: int, eps: float, level: float, start: int) -> int:
    """Stein's replications for a half-width of ``eps`` at two-sided ``level``: at least
    ``start``, at most :data:`MAX_BOUND`.

    Examples
    --------
    >>> stein_bound(100.0, 19, 10.0, 0.95, 20)  # (2.093 * 100 / 10)^2 = 438.1
    439
    """
    if s0 == 0.0:
        return start
    t = float(special.stdtrit(df0, 0.5 + level / 2.0))  # scipy.stats.t.ppf, scalar
    need = (t * s0 / eps) ** 2
    return int(min(max(start, math.ceil(need)), MAX_BOUND))


def _straddle_width(n: int, p: float, level: float) -> float:
    """The widest half-width among the failure counts of ``n`` episodes whose Wilson
    interval holds ``p``."""
    widest, k0 = 0.0, min(n, max(0, int(p * n)))
    for step in (-1, 1):
        k = k0 if step < 0 else k0 + 1
        while 0 <= k <= n:
            iv = wilson(k, n, level)
            if not iv.low <= p < iv.high:
                break
            widest = max(widest, iv.half_width)
            k += step
    return widest


@functools.lru_cache(maxsize=256)
def pof_bound(max_pof: float, eps: float, level: float, start: int) -> int:
    """The smallest replications (at least ``start``) at which a PoF test is decided:
    every straddling count's Wilson half-width at ``level`` is at most ``eps``.

    Examples
    --------
    >>> pof_bound(0.4, 0.1, 0.95, 10) <= 100
    True
    """
    if _straddle_width(start, max_pof, level) <= eps:
        return start
    hi = start
    while _straddle_width(hi, max_pof, level) > eps:
        hi *= 2
        if hi >= MAX_BOUND:
            return MAX_BOUND
    lo = hi // 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if _straddle_width(mid, max_pof, level) <= eps else (mid, hi)
    return hi
