"""A cell's verdict against a service level (paper IV-E / V-B5): the SLA, the schedule of
replications and its per-look confidence, and the decision of a cell from its episodes.

A cell is *feasible* when the upper bounds of its E-MPC mean cost (valid episodes, Student
t) and of its PoF (Wilson) lie within their limits, *infeasible* when a lower bound lies
beyond one, and *undecided* otherwise (:func:`judge`); every interval is at the schedule's
per-look level, Bonferroni over its looks (:meth:`Schedule.level`). The planner that
searches the server counts with these verdicts is :mod:`emcsim.planning.search`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

from emcsim.config import ConfigError
from emcsim.experiments.stats import Interval, mean_ci, wilson

__all__ = ["FEASIBLE", "INFEASIBLE", "UNDECIDED", "SLA", "Decision", "Schedule", "judge",
           "required_replications"]

FEASIBLE, INFEASIBLE, UNDECIDED = "feasible", "infeasible", "undecided"


@dataclass(frozen=True)
class SLA:
    """Service-level thresholds (bad values raise :class:`~emcsim.config.ConfigError`).

    ``max_cost`` bounds E-MPC's mean cost-to-go, ``relative_cost`` the same as a fraction
    of standard MPC's mean (both apply when given; at least one is needed), ``max_pof``
    the failure rate; ``confidence`` is the chance that a decided cell is right.
    """

    max_cost: float | None
    max_pof: float | None
    relative_cost: float | None = None
    confidence: float = 0.95

    def __post_init__(self) -> None:
        if self.max_cost is None and self.relative_cost is None:
            raise ConfigError("max_cost, relative_cost: neither is given; allowed: at least "
                              "one cost threshold")
        for name, hi, allowed in (("max_cost", math.inf, "a finite number >= 0"),
                                  ("relative_cost", math.inf, "a finite number >= 0"),
                                  ("max_pof", 1, "a number in [0, 1]"),
                                  ("confidence", 1, "a number in (0, 1)")):
            v, conf = getattr(self, name), name == "confidence"
            ok = isinstance(v, int | float) and not isinstance(v, bool) and \
                math.isfinite(v) and 0 <= v <= hi
            if (v is not None or conf) and (not ok or conf and v in (0, 1)):
                raise ConfigError(f"{name}: {v!r} is out of range; allowed: {allowed}")

    def describe(self) -> str:
        """One line: ``E-MPC mean cost <= 0.75 x MPC mean, PoF <= 0.4, 95% confidence``."""
        cost = [f"{v:g}{t}" for v, t in ((self.max_cost, ""), (self.relative_cost,
                                         " x MPC mean")) if v is not None]
        pof = f", PoF <= {self.max_pof:g}" if self.max_pof is not None else ""
        return (f"E-MPC mean cost-to-go <= {' and <= '.join(cost)}{pof}, decided at "
                f"{self.confidence:.0%} confidence")


@dataclass(frozen=True)
class Schedule:
    """Replications per cell: ``start``, then ``batch`` more at a time (``batch = 0``:
    doubling at every look), up to ``cap``."""

    start: int
    batch: int
    cap: int

    def __post_init__(self) -> None:
        for name, v, lo in (("replications", self.start, 1), ("batch", self.batch, 0),
                            ("max_replications", self.cap, 1)):
            if type(v) is not int or v < lo:
                raise ConfigError(f"{name}: {v!r} is not allowed; allowed: an integer "
                                  f">= {lo}")
        if self.cap < self.start:
            raise ConfigError(f"max_replications: {self.cap} is below replications = "
                              f"{self.start}; allowed: max_replications >= replications")
        if self.cap > 10**6:
            raise ConfigError(f"max_replications: {self.cap} is not allowed; allowed: at "
                              "most 1000000")

    @property
    def points(self) -> list[int]:
        """The replication counts at which a cell is looked at."""
        out, r = [], self.start
        while r < self.cap:
            out.append(r)
            r = r + self.batch if self.batch else 2 * r
        return out + [self.cap]

    @property
    def looks(self) -> int:
        """How many times a cell may be looked at."""
        return len(self.points)

    def describe(self) -> str:
        """``10, doubling to 320`` or ``10, +10 to 80``."""
        step = "doubling" if not self.batch else f"+{self.batch}"
        return f"{self.start}, {step} to {self.cap}"

    def level(self, confidence: float) -> float:
        """The per-look confidence, ``1 - (1 - confidence) / looks``."""
        return 1.0 - (1.0 - confidence) / self.looks

    def after(self, r: int) -> int | None:
        """The next replication count after ``r`` (None at the cap)."""
        return next((p for p in self.points if p > r), None)


def required_replications(max_pof: float, schedule: Schedule, confidence: float,
                          maps: int = 1) -> int | None:
    """The smallest cap at which zero failures can decide ``PoF <= max_pof``, or None when
    ``schedule.cap`` already suffices (``maps`` pooled maps multiply the episodes)."""
    def upper(cap: int) -> float:
        sch = dataclasses.replace(schedule, cap=cap)
        return wilson(0, cap * maps, sch.level(confidence)).high

    if upper(schedule.cap) <= max_pof:
        return None
    cap = schedule.cap
    while upper(cap) > max_pof:
        cap *= 2
        if cap > 10**7:
            return 10**7
    lo, hi = cap // 2, cap
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if upper(mid) <= max_pof else (mid, hi)
    return hi


@dataclass(frozen=True)
class Decision:
    """One verdict: the cost and PoF intervals at the per-look level, the cost limit they
    were held to, the decision and why."""

    decision: str
    cost: Interval
    pof: Interval
    limit: float
    why: str


def judge(costs: Sequence[float], episodes: int, failures: int, limit: float,
          max_pof: float | None, level: float) -> Decision:
    """Decide a cell from its valid episodes' ``costs``, ``failures`` of ``episodes``.

    Feasible when both upper bounds are within their limits, infeasible when a lower bound
    is beyond one, else undecided (a cost interval needs two valid episodes; a NaN limit,
    no valid MPC episode, never decides the cost).
    """
    cost = mean_ci(list(costs), level)
    pof = wilson(failures, episodes, level)
    good, bad, why = [], [], []
    if math.isnan(limit) or math.isnan(cost.high):
        why.append("no cost limit (no valid MPC episode)" if math.isnan(limit) else
                   f"cost interval undefined ({cost.n} valid episodes)")
    elif cost.high <= limit:
        good.append("cost")
    elif cost.low > limit:
        bad.append(f"cost {cost.low:.1f} > {limit:.1f}")
    else:
        why.append(f"cost [{cost.low:.1f}, {cost.high:.1f}] straddles {limit:.1f}")
    if max_pof is None or pof.high <= max_pof:
        good.append("pof")
    elif pof.low > max_pof:
        bad.append(f"PoF {pof.low:.2f} > {max_pof:g}")
    else:
        why.append(f"PoF [{pof.low:.2f}, {pof.high:.2f}] straddles {max_pof:g}")
    if bad:
        return Decision(INFEASIBLE, cost, pof, limit, "; ".join(bad))
    if len(good) == 2:
        return Decision(FEASIBLE, cost, pof, limit, "meets")
    return Decision(UNDECIDED, cost, pof, limit, "; ".join(why))
