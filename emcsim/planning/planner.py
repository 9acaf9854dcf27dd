"""A validated capacity plan and the adaptive search that runs it.

:class:`PlanSpec` is what :func:`~emcsim.planning.search.prepare_plan` makes of a scenario
and an SLA (its grid, schedule and spending); :class:`Planner` runs it: each load's
largest candidate first, then the gallop and bisection of :mod:`emcsim.planning.frontier`,
each cell decided by the sequential tests of :mod:`emcsim.planning.cell` on episodes the
evaluator runs (:mod:`emcsim.planning.search` has the whole method).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from emcsim.config import ConfigError, Scenario
from emcsim.experiments.stats import mean_ci
from emcsim.planning.cell import CellData, CellTest
from emcsim.planning.frontier import answer_of, next_probes
from emcsim.planning.grid import Evaluator, PlanGrid, Request
from emcsim.planning.metrics import episode_cost, episode_failures
from emcsim.planning.result import CellPlan, LoadAnswer, MapEvidence, PlanResult
from emcsim.planning.spending import Spending
from emcsim.planning.verdict import (
    INFEASIBLE,
    OPEN,
    SLA,
    Decision,
    Schedule,
    combine,
)

__all__ = ["MPC_RATIO", "PlanSpec", "Planner", "Unachievable", "worst_case"]

#: standard MPC runs on this many times a cell's seeds (it is about ten times cheaper than
#: E-MPC, so its mean's share of a paired test's variance shrinks at a small cost)
MPC_RATIO = 4


class Unachievable(ConfigError):
    """Even the largest candidate N is decided infeasible at every load: the message gives
    the best value reached."""


def worst_case(loads: int, candidates: int, maps: int, cap: int | None, sla: SLA,
               mpc_ratio: int = MPC_RATIO, fleets: int = 1) -> int | None:
    """The most episodes a plan can run (None without a cap): every candidate of every
    load on every map to the cap, and the references (on every map, and every flow of a
    flow axis: ``fleets``)."""
    if cap is None:
        return None
    per = loads * candidates * maps + maps * fleets * (mpc_ratio * sla.needs_mpc
                                                       + (sla.relative_gain is not None))
    return per * cap


@dataclasses.dataclass(frozen=True)
class PlanSpec:
    """A validated plan before it runs: its grid, SLA, schedule and spending
    (:func:`~emcsim.planning.search.prepare_plan`;
    :func:`~emcsim.planning.search.plan_capacity` runs it, :mod:`emcsim.planning.budget`
    prices it)."""

    grid: PlanGrid
    sla: SLA
    schedule: Schedule
    spending: Spending
    map_rule: str
    strategy: str
    mm1_axis: bool
    cars_axis: bool
    scenario: Scenario
    mpc_ratio: int
    flows_axis: bool = False

    @property
    def worst_case(self) -> int | None:
        """The most episodes the plan can run (None without a cap)."""
        g = self.grid
        return worst_case(len(g.loads), len(g.ns), len(g.maps), self.schedule.cap, self.sla,
                          self.mpc_ratio, len(g.flows))


def _pad(x: np.ndarray, n: int) -> np.ndarray:
    return np.concatenate([x[:n], np.full(max(0, n - x.size), np.nan)])


class Planner:
    """The adaptive search over one plan's grid (the method:
    :func:`~emcsim.planning.search.plan_capacity`).

    Parameters
    ----------
    spec : PlanSpec
        The validated plan.
    ev : Evaluator
        Runs the episodes each round asks for (:class:`~emcsim.planning.grid.LocalEvaluator`
        in this process, or a sweep's workers).
    on_round : callable or None
        Called with the requests of each round before they run.
    """

    def __init__(self, spec: PlanSpec, ev: Evaluator, on_round) -> None:
        self.grid, self.sla, self.sched, self.spend = spec.grid, spec.sla, spec.schedule, \
            spec.spending
        self.rule, self.strategy, self.ev, self.on_round = spec.map_rule, spec.strategy, ev, \
            on_round
        self.mm1_axis, self.cars_axis, self.scenario = spec.mm1_axis, spec.cars_axis, \
            spec.scenario
        self.flows_axis = spec.flows_axis
        self.ratio = spec.mpc_ratio if spec.sla.needs_mpc else 0
        grid = spec.grid
        self.emp: dict[tuple[int, int, int], list[Any]] = {}  # (map, load, N index)
        # reference group (map index, or map and flow: PlanGrid.reference) -> standard
        # MPC's and the rich reference's records, seeds 0 ..
        self.mpc: dict[int, list[Any]] = {}
        self.rich: dict[int, list[Any]] = {}
        self.tests: dict[tuple[int, int], list[CellTest]] = {}
        self.order: dict[int, dict[int, int]] = {j: {} for j in range(len(grid.loads))}
        self.eps: dict[tuple[int, int], dict[str, float]] = {}  # (test, fleet) -> cost tols
        self._memo: dict[int, tuple] = {}
        self._grown: dict[int, tuple] = {}

    # -- episodes ------------------------------------------------------------------
    def _run(self, emp: dict[tuple[int, int, int], int], mpc: dict[int, int],
             rich: dict[int, int]) -> None:
        g, c = self.grid, self.sla.reference_c
        reqs = [Request(g.index(*k), g.scenario(*k), "empc", r, g.sweep)
                for k, r in emp.items() if r > len(self.emp.get(k, ()))]
        keys = [k for k, r in emp.items() if r > len(self.emp.get(k, ()))]
        mk = [m for m, r in mpc.items() if r > len(self.mpc.get(m, ()))]
        reqs += [Request(g.index(*g.mpc_cell(m)), g.scenario(*g.mpc_cell(m)), "mpc", mpc[m],
                         g.sweep) for m in mk]
        rk = [m for m, r in rich.items() if r > len(self.rich.get(m, ()))]
        rreqs = [Request(m, g.rich_scenario(m, c), "mpc", rich[m], g.rich_sweep(c))
                 for m in rk]
        if not reqs and not rreqs:
            return
        if self.on_round is not None:
            self.on_round(reqs + rreqs)
        got = self.ev(reqs) if reqs else []
        for k, runs in zip(keys + mk, got, strict=True):
            self._store(self.emp if isinstance(k, tuple) else self.mpc, k, list(runs))
        for m, runs in zip(rk, self.ev(rreqs) if rreqs else [], strict=True):
            self._store(self.rich, m, list(runs))

    def _series(self, runs: Sequence[Any]) -> tuple:
        """The metric's costs, failed and driven cars of ``runs`` (memoized by the list
        they grew from: a round extends a key's records, so only the new ones are read)."""
        got = self._memo.get(id(runs))
        if got is not None and got[0] is runs:
            return got
        prev = self._grown.get(id(runs))
        arr, f, c = [], [], []
        for x in runs[len(prev[1]) if prev else 0:]:
            arr.append(episode_cost(x, self.sla.fleet_metric))
            a, b = episode_failures(x, self.sla.fleet_metric)
            f.append(a)
            c.append(b)
        if prev:
            arr, f, c = [*prev[1], *arr], [*prev[2], *f], [*prev[3], *c]
        got = (runs, np.array(arr, float), np.array(f, int), np.array(c, int))
        self._memo[id(runs)] = got
        return got

    def _store(self, table: dict, key: Any, runs: list[Any]) -> None:
        """Keep ``runs`` under ``key``, with the series of the records it extends."""
        old = table.get(key)
        if old is not None and id(old) in self._memo and len(runs) >= len(old) and (
                not old or runs[len(old) - 1] is old[-1]):
            s = self._memo[id(old)]
            n = len(old)
            self._grown[id(runs)] = (runs, list(s[1][:n]), list(s[2][:n]), list(s[3][:n]))
        table[key] = runs

    def _costs(self, runs: Sequence[Any], n: int) -> np.ndarray:
        return self._series(runs)[1][:n]

    def _failures(self, runs: Sequence[Any], n: int) -> tuple[np.ndarray, np.ndarray]:
        s = self._series(runs)
        return s[2][:n], s[3][:n]

    def _maps_of(self, t: int) -> list[int]:
        return [t] if self.rule == "worst" else list(range(len(self.grid.maps)))

    def _data(self, t: int, j: int, i: int, r: int) -> CellData:
        """Test ``t``'s episodes at ``r`` replications (padded to MPC's seeds per map and
        concatenated over pooled maps)."""
        width = max(r, self.ratio * r)
        e, m_, q, f, c = [], [], [], [], []
        for m in self._maps_of(t):
            runs = self.emp.setdefault((m, j, i), [])
            grp = self.grid.reference(m, self.grid.fleet(j))
            e.append(_pad(self._costs(runs, r), width))
            m_.append(_pad(self._costs(self.mpc.setdefault(grp, []), self.ratio * r), width))
            q.append(_pad(self._costs(self.rich.setdefault(grp, []), r), width))
            fa, ca = self._failures(runs, r)
            f.append(fa)
            c.append(ca)
        return CellData(np.concatenate(e), np.concatenate(f), np.concatenate(c),
                        np.concatenate(m_) if self.ratio else np.array([]),
                        np.concatenate(q) if self.sla.relative_gain is not None
                        else np.array([]))

    # -- tolerances ------------------------------------------------------------------
    def _pilot(self) -> None:
        """The references' first stage on every map, and each test's cost tolerances
        (a fraction of the limit estimated from it)."""
        g = self.grid
        s, nm, groups = self.sched.start, len(g.maps), range(len(g.groups()))
        self._run({}, dict.fromkeys(groups, self.ratio * s) if self.ratio else {},
                  dict.fromkeys(groups, s) if self.sla.relative_gain is not None else {})
        for t, fl in ((t, fl) for t in range(nm if self.rule == "worst" else 1)
                      for fl in range(len(g.flows))):
            mpc = np.concatenate([self._costs(self.mpc.get(g.reference(m, fl), []),
                                              self.ratio * s)
                                  for m in self._maps_of(t)]) if self.ratio else np.array([])
            rich = np.concatenate([self._costs(self.rich.get(g.reference(m, fl), []), s)
                                   for m in self._maps_of(t)]) \
                if self.sla.relative_gain is not None else np.array([])
            eps = {}
            for name, v in self.sla.cost_forms:
                limit = v if name == "cost" else v * _mean(mpc) if name == "relative" else \
                    (1 - v) * _mean(mpc) + v * _mean(rich)
                if math.isnan(limit) and self.sla.tolerance.relative and self.sched.cap is None:
                    raise ConfigError(f"{name}: no valid reference episode among the first "
                                      f"{self.ratio * s} seeds, so its tolerance has no "
                                      "limit to be a share of; allowed: more "
                                      "--replications, an absolute --tolerance, an absolute "
                                      "--max-cost, or a --max-replications cap")
                eps[name] = self.sla.tolerance.absolute(limit)  # NaN: never within
            self.eps[(t, fl)] = eps

    # -- cells -----------------------------------------------------------------------
    def _cell_tests(self, j: int, i: int) -> list[CellTest]:
        if (j, i) not in self.tests:
            fl = self.grid.fleet(j)
            self.tests[(j, i)] = [CellTest(self.sla, self.sched, self.spend,
                                           self.eps[(t, fl)])
                                  for t in range(len(self.grid.maps) if self.rule == "worst"
                                                 else 1)]
        return self.tests[(j, i)]

    def _outcome(self, j: int, i: int) -> str:
        return combine([t.outcome for t in self._cell_tests(j, i)])

    def _resolved(self, j: int, i: int) -> bool:
        return self._outcome(j, i) != OPEN

    def _estimate_meets(self, j: int, i: int) -> bool:
        return all(t.verdict().meets_estimate for t in self._cell_tests(j, i))

    def _decisions(self, j: int) -> tuple[dict[int, str], dict[int, bool]]:
        done = [i for i in self.order[j] if self._resolved(j, i)]
        return ({i: self._outcome(j, i) for i in done},
                {i: self._estimate_meets(j, i) for i in done})

    def _round(self, active: list[tuple[int, int]]) -> bool:
        """One batch of looks for the active cells; False when none wants more."""
        emp: dict[tuple[int, int, int], int] = {}
        mpc: dict[int, int] = {}
        rich: dict[int, int] = {}
        looks = []
        for j, i in active:
            if self._outcome(j, i) == INFEASIBLE:
                continue
            for t, test in enumerate(self._cell_tests(j, i)):
                r = test.wanted()
                if r is None:
                    continue
                looks.append((t, j, i, r))
                for m in self._maps_of(t):
                    emp[(m, j, i)] = max(emp.get((m, j, i), 0), r)
                    grp = self.grid.reference(m, self.grid.fleet(j))
                    if self.ratio:
                        mpc[grp] = max(mpc.get(grp, 0), self.ratio * r)
                    if self.sla.relative_gain is not None:
                        rich[grp] = max(rich.get(grp, 0), r)
        if not looks:
            return False
        self._run(emp, mpc, rich)
        for t, j, i, r in looks:
            self._cell_tests(j, i)[t].observe(r, self._data(t, j, i, r))
        return True

    # -- the search ----------------------------------------------------------------
    def _probes(self) -> list[tuple[int, int]]:
        out = []
        k = len(self.grid.ns)
        for j in range(len(self.grid.loads)):
            if any(not self._resolved(j, i) for i in self.order[j]):
                continue
            dec, est = self._decisions(j)
            for i in next_probes(k, dec, est, self.sla.within_tolerance, self.strategy):
                self.order[j].setdefault(i, len(self.order[j]))
                out.append((j, i))
        return out

    def run(self) -> PlanResult:
        self._pilot()
        k = len(self.grid.ns)
        active = self._probes()  # the largest candidate of every load first
        checked = False
        while active:
            while self._round(active):
                pass
            if not checked:
                checked = True
                self._achievable(k - 1)
            active = [c for c in active if not self._resolved(*c)] + self._probes()
        return self._result()

    def _achievable(self, top: int) -> None:
        """Refuse when the largest candidate is infeasible at every load."""
        g = self.grid
        if self.strategy == "grid" or any(self._outcome(j, top) != INFEASIBLE
                                          for j in range(len(g.loads))):
            return
        raise Unachievable(f"the SLA ({self.sla.describe()}) cannot be met at any load with "
                           f"N <= {g.ns[top]}: best achievable: {self._best(top)}; allowed: "
                           "a looser limit, or larger server counts")

    def _best(self, top: int) -> str:
        """The best value the largest candidate reached, over the loads."""
        g, metric = self.grid, self.sla.fleet_metric
        tests = [(j, self._cell_tests(j, top)[0]) for j in range(len(g.loads))]
        failing = {n for _, t in tests for n, s in t.state.items() if s == INFEASIBLE}
        where = f"N = {g.ns[top]}"
        if failing <= {"pof"}:
            j, t = min(tests, key=lambda x: x[1].verdict().pof.estimate)
            p = t.verdict().pof
            return (f"PoF {p.estimate:.3f} [{p.low:.3f}, {p.high:.3f}] at {where} "
                    f"({self._label(j)})")
        vals = []
        for j, t in tests:
            d = t.last
            e, m, q = (_mean(x) for x in (d.empc, d.mpc, d.rich))
            if "gain" in failing:
                vals.append((-(m - e) / (m - q) if m != q else math.inf, j,
                             f"a gain of {(m - e) / (m - q):.3f} of the gap MPC -> "
                             f"MPC(c = {self.sla.reference_c})"))
            elif "relative" in failing:
                vals.append((e / m, j, f"{e / m:.3f} x MPC"))
            else:
                vals.append((e, j, f"cost {e:.1f}"))
        _, j, text = min(vals)
        return (f"{text} at {where} ({self._label(j)}; "
                f"{metric if metric != 'car0' else 'car 0'})")

    def _label(self, j: int) -> str:
        return self.grid.loads[j].label(self.mm1_axis, self.cars_axis, self.flows_axis)

    # -- the result ------------------------------------------------------------------
    def _verdict(self, j: int, i: int) -> tuple[Decision, list[MapEvidence], int]:
        g = self.grid
        tests = self._cell_tests(j, i)
        verdicts = [t.verdict() for t in tests]
        outcome = self._outcome(j, i)
        if self.rule == "pooled":
            reps = tests[0].r
            per = [MapEvidence(mid, reps, verdicts[0]) for mid in g.maps]
            return dataclasses.replace(verdicts[0], decision=outcome), per, reps
        per = [MapEvidence(mid, t.r, v) for mid, t, v in zip(g.maps, tests, verdicts,
                                                             strict=True)]
        bad = [v for v in verdicts if v.decision == INFEASIBLE]
        v = bad[0] if bad else max(verdicts, key=lambda v: v.margin.high
                                   if v.margin is not None else v.pof.high)
        return dataclasses.replace(v, decision=outcome), per, max(t.r for t in tests)

    def _result(self) -> PlanResult:
        g = self.grid
        answers = []
        for j, ld in enumerate(g.loads):
            cells = []
            for i in sorted(self.order[j]):
                verdict, per, reps = self._verdict(j, i)
                cells.append(CellPlan(g.ns[i], reps, verdict, self.order[j][i], tuple(per)))
            dec, est = self._decisions(j)
            fr = answer_of(dec, g.ns, est, self.sla.within_tolerance)
            answers.append(LoadAnswer(ld, fr.answer, fr.status, fr.contradictions,
                                      tuple(cells), len(g.ns), fr.low, fr.high))
        episodes = sum(len(v) for v in self.emp.values())
        from emcsim.network.layout import plan_sites  # which sites each N equips

        def key(grp: int) -> int | tuple[int, float]:  # a reference group as the result's
            m, fl = g.groups()[grp]
            return (g.maps[m], g.flows[fl]) if self.flows_axis else g.maps[m]

        refs = {key(m): mean_ci(self._costs(v, len(v))[~np.isnan(self._costs(v, len(v)))],
                                self.sla.confidence) for m, v in sorted(self.mpc.items())}
        rich = {key(m): mean_ci(self._costs(v, len(v))[~np.isnan(self._costs(v, len(v)))],
                                self.sla.confidence) for m, v in sorted(self.rich.items())}
        eps = {key(grp): self.eps[(m if self.rule == "worst" else 0, fl)]
               for grp, (m, fl) in enumerate(g.groups())}
        return PlanResult(tuple(answers), tuple(g.ns), tuple(g.maps), self.rule, self.sla,
                          self.sched, self.strategy, episodes,
                          sum(len(v) for v in self.mpc.values()), refs, self.mm1_axis,
                          self.cars_axis, self.scenario.name, self.scenario.seed,
                          extra=plan_sites(self.scenario, g.ns, g.maps),
                          places={m: self.scenario.world.place(m) for m in g.maps},
                          spending=self.spend, tolerances=eps, rich_reference=rich,
                          rich_episodes=sum(len(v) for v in self.rich.values()),
                          mpc_ratio=self.ratio, flows_axis=self.flows_axis)


def _mean(x: np.ndarray) -> float:
    x = np.asarray(x, float)
    x = x[~np.isnan(x)]
    return float(x.mean()) if x.size else math.nan
