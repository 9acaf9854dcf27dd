"""The sequential test of one cell (a load and a server count N) on one map, or on a
plan's maps pooled.

A test looks at its cell's first ``r`` seeds at the schedule's points, one constraint at a
time (:mod:`emcsim.planning.verdict`): each cost form is a contrast of controllers' means
(:func:`emcsim.experiments.contrast.contrast`: E-MPC on seeds ``0 .. r - 1``, standard MPC
on ``0 .. ratio r - 1``, the rich reference on ``0 .. r - 1``; the seeds are the same for
every cell, so the reference's uncertainty is inside the test and common random numbers
enter through the covariance), and the PoF a Wilson interval over car-trips
(:func:`emcsim.experiments.contrast.clustered_wilson`). The first look with a defined
spread fixes each cost form's bound (Stein, :func:`emcsim.planning.spending.stein_bound`);
the PoF's bound is known before the cell runs (:func:`~emcsim.planning.spending.pof_bound`,
times the first stage's design effect for a fleet). Every look's level comes from the
plan's :class:`~emcsim.planning.spending.Spending`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from emcsim.experiments.contrast import Contrast, clustered_wilson, contrast
from emcsim.experiments.stats import Interval, mean_ci
from emcsim.planning.spending import MAX_BOUND, Spending, pof_bound, stein_bound
from emcsim.planning.verdict import (
    FEASIBLE,
    INFEASIBLE,
    OPEN,
    SLA,
    TOLERANCE,
    UNDECIDED,
    Decision,
    Schedule,
    combine,
    look,
)

__all__ = ["CellData", "CellTest"]


@dataclass(frozen=True)
class CellData:
    """A test's episodes at one look, as arrays over seeds: E-MPC's metric cost (NaN: no
    value), its failed and driven cars, standard MPC's cost (on ``ratio`` times as many
    seeds) and the rich reference's (empty when not needed)."""

    empc: np.ndarray
    failed: np.ndarray
    cars: np.ndarray
    mpc: np.ndarray
    rich: np.ndarray


class CellTest:
    """One cell's test (module docstring).

    Parameters
    ----------
    sla : SLA
    schedule : Schedule
    spending : Spending
    eps : dict
        The cost forms' tolerances in cost units (``"cost"``, ``"relative"``, ``"gain"``).
    """

    def __init__(self, sla: SLA, schedule: Schedule, spending: Spending,
                 eps: dict[str, float]) -> None:
        self.sla, self.sched, self.spend, self.eps = sla, schedule, spending, eps
        self.names = [k for k, _ in sla.cost_forms] + (["pof"] if sla.max_pof is not None
                                                        else [])
        self.state = dict.fromkeys(self.names, OPEN)
        self.bound: dict[str, int | None] = dict.fromkeys(self.names)
        self.s0: dict[str, tuple[float, int]] = {}
        #: each constraint's last look: its interval, level, and the cost limit there
        self.seen: dict[str, tuple[object, float, float]] = {}
        self.r = 0
        self.last: CellData | None = None
        self._verdict: tuple | None = None
        if sla.max_pof is not None:
            self.eps_pof = sla.pof_tolerance.absolute(sla.max_pof)

    # -- the schedule ---------------------------------------------------------------
    @property
    def resolved(self) -> bool:
        """Decided (or stopped by the cap)."""
        st = list(self.state.values())
        return INFEASIBLE in st or OPEN not in st

    def _points(self, name: str) -> list[int]:
        b = self.bound[name]
        return self.sched.points(MAX_BOUND if b is None else b)

    def wanted(self) -> int | None:
        """The replications of the next look (None when resolved)."""
        if self.resolved:
            return None
        if self.r == 0:
            return self.sched.start
        nxt = [p for n in self.names if self.state[n] == OPEN for p in self._points(n)
               if p > self.r]
        return min(nxt) if nxt else None

    # -- a look -----------------------------------------------------------------------
    def _terms(self, name: str, d: CellData) -> tuple[list, float]:
        v = dict(self.sla.cost_forms)[name]
        if name == "cost":
            return [(1.0, d.empc)], -v
        if name == "relative":
            return [(1.0, d.empc), (-v, d.mpc)], 0.0
        return [(1.0, d.empc), (-(1.0 - v), d.mpc), (-v, d.rich)], 0.0

    def _level(self, name: str, r: int) -> tuple[float, bool] | None:
        """The look's level and whether it is the final one (None: no look for it)."""
        pts = self._points(name)
        if r not in pts:
            return None
        final = r == pts[-1]
        return (self.spend.final if final else self.spend.early(pts.index(r))), final

    def observe(self, r: int, d: CellData) -> None:
        """Look at the first ``r`` seeds."""
        self.r, self.last = r, d
        for name in self.names:
            if self.state[name] != OPEN:
                continue
            if name == "pof":
                self._pof(r, d)
            else:
                self._cost(name, r, d)

    def _cost(self, name: str, r: int, d: CellData) -> None:
        terms, const = self._terms(name, d)
        if self.bound[name] is None and math.isfinite(self.eps[name]):
            # the first look with a spread fixes the bound (no tolerance: no bound, the
            # hard cap stops the test)
            c = contrast(terms, const, 0.5)
            if not math.isfinite(c.se) or c.df < 1:
                if self.sched.cap is not None and r >= self.sched.cap:
                    self.state[name] = UNDECIDED
                return
            s0 = c.se * math.sqrt(r)
            self.s0[name] = (s0, c.df)
            self.bound[name] = max(r, stein_bound(s0, c.df, self.eps[name], self.spend.final,
                                                  self.sched.start))
            if r not in self._points(name):  # a late first spread: its look is the next one
                return
        lv = self._level(name, r)
        if lv is None:
            return
        level, final = lv
        stein = final and r == self.bound[name]
        if stein:
            s0, df0 = self.s0[name]
            c = contrast(terms, const, level, se=s0 / math.sqrt(r), df=df0)
        else:
            c = contrast(terms, const, level)
        d_ = look(c.low, c.high, c.estimate, self.eps[name], stein)
        e = d.empc[~np.isnan(d.empc)]
        self.seen[name] = (c, level, float(e.mean()) - c.estimate if e.size else math.nan)
        if d_ != OPEN:
            self.state[name] = d_
        elif final:
            self.state[name] = UNDECIDED

    def _pof(self, r: int, d: CellData) -> None:
        if self.bound["pof"] is None:
            rate = clustered_wilson(d.failed, d.cars, 0.5)
            per_ep = max(rate.car_trips / max(r, 1), 1e-9)
            trips = pof_bound(self.sla.max_pof, self.eps_pof, self.spend.final, 1)
            need = math.ceil(trips * rate.design_effect / per_ep)
            self.bound["pof"] = int(min(max(self.sched.start, need), MAX_BOUND))
        lv = self._level("pof", r)
        if lv is None:
            return
        level, final = lv
        rate = clustered_wilson(d.failed, d.cars, level)
        iv, p = rate.interval, self.sla.max_pof
        d_ = look(iv.low - p, iv.high - p, iv.estimate - p, self.eps_pof,
                  final and r == self.bound["pof"])
        self.seen["pof"] = (rate, level, math.nan)
        if d_ != OPEN:
            self.state["pof"] = d_
        elif final:
            self.state["pof"] = UNDECIDED

    # -- the verdict --------------------------------------------------------------------
    @property
    def outcome(self) -> str:
        """The cell's decision on this map (``open`` while it runs)."""
        return combine(list(self.state.values()))

    def verdict(self) -> Decision:
        """The decision with the evidence of its deciding looks."""
        key = (self.r, tuple(self.state.values()))
        if self._verdict is None or self._verdict[0] != key:
            self._verdict = (key, self._make_verdict())
        return self._verdict[1]

    def _make_verdict(self) -> Decision:
        d = self.last
        level = max((lv for _, lv, _ in self.seen.values()), default=self.spend.final)
        cost = mean_ci(d.empc[~np.isnan(d.empc)], level) if d is not None else \
            Interval(math.nan, math.nan, math.nan, 0, level)
        pof = Interval(math.nan, 0.0, 1.0, 0, level)
        deff = 1.0
        if d is not None:  # on every episode the cell ran (its deciding look: ``why``)
            rate = clustered_wilson(d.failed, d.cars, level)
            pof, deff = rate.interval, rate.design_effect
        margin, limit, corr, saved, eps = None, math.nan, math.nan, math.nan, math.nan
        cost_names = [n for n in self.names if n != "pof" and n in self.seen]
        if cost_names:  # the binding form: the largest upper bound of theta
            name = max(cost_names, key=lambda n: self.seen[n][0].high)
            c: Contrast = self.seen[name][0]
            margin, corr, saved, eps = c.interval(), c.correlation, c.variance_saved, \
                self.eps[name]
            limit = self.seen[name][2]
        meets = all(self._estimate_meets(n) for n in self.names)
        why = self._why()
        bounds = [b for b in self.bound.values() if b is not None]
        return Decision(UNDECIDED if self.outcome == OPEN else self.outcome, cost, pof, limit,
                        why, margin, max(bounds) if bounds else None, eps, corr, saved, meets,
                        deff)

    def _estimate_meets(self, name: str) -> bool:
        if name not in self.seen:
            return False
        x = self.seen[name][0]
        if name == "pof":
            return x.interval.estimate <= self.sla.max_pof
        return x.estimate <= 0.0

    def _why(self) -> str:
        out = self.outcome
        if out == FEASIBLE:
            return "meets"
        parts = []
        for n in self.names:
            st = self.state[n]
            if n not in self.seen or st == FEASIBLE or (out == INFEASIBLE and st != INFEASIBLE):
                continue
            x = self.seen[n][0]
            if n == "pof":
                iv, what, lim = x.interval, "PoF", f"{self.sla.max_pof:g}"
                lo, hi = f"{iv.low:.3f}", f"{iv.high:.3f}"
            else:
                what, lim = f"{n} margin", "0"
                lo, hi = f"{x.low:+.1f}", f"{x.high:+.1f}"
            parts.append({INFEASIBLE: f"{what} [{lo}, {hi}] > {lim}",
                          TOLERANCE: f"{what} [{lo}, {hi}] holds {lim} within tolerance",
                          }.get(st, f"{what} [{lo}, {hi}] straddles {lim}"))
        return "; ".join(parts) or "no episode"
