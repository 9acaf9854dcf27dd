"""SLA capacity planning: the fewest edge servers N that meet a service level, per load,
with the confidence stated on the answer.

The question of paper IV-E / V-B5 (Fig. 7): how many servers must be deployed so that
E-MPC meets a service-level agreement on cost-to-go and probability of failure (PoF) under
a given load? :func:`plan_capacity` answers it per load as N* with an interval for the
fewest N meeting the SLA ("N* = 30; it lies in [20, 30] with 95 %"):

- **cells** (a load and an N, on a set of maps) run E-MPC on seeds ``seed + r``, the same
  for every cell and for the references (common random numbers), and are decided by
  sequential tests with an indifference zone (:mod:`emcsim.planning.cell`): feasible,
  infeasible, or within tolerance of the limit, each within a replication bound fixed by
  the cell's first stage;
- **relative limits** are tested paired: standard MPC (on ``mpc_ratio`` times the cell's
  seeds: it is about ten times cheaper than E-MPC and does not depend on the network) and
  the rich reference are part of each cell's contrast, so the limit's own uncertainty is
  inside the test (:mod:`emcsim.experiments.contrast`);
- **the confidence** is spent over every candidate, map, constraint and look of a load
  (:mod:`emcsim.planning.spending`), so it covers the load's answer;
- **the search** runs the largest candidate first; when it is infeasible at every load the
  plan is refused with the best value reached (:class:`Unachievable`); then it gallops
  and bisects (:mod:`emcsim.planning.frontier`).

With several maps, ``map_rule="worst"`` (default) decides a cell on every map (feasible
when feasible on all; infeasible when infeasible on one) and ``"pooled"`` on the episodes
of all maps together. The evidence is kept per map.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from emcsim.config import ConfigError, Scenario
from emcsim.experiments.stats import mean_ci
from emcsim.planning.cell import CellData, CellTest
from emcsim.planning.frontier import answer_of, next_probes
from emcsim.planning.grid import (
    AGENTS_KEY,
    FLOW_KEY,
    LOAD_KEY,
    MAP_KEY,
    N_KEY,
    PLAN_AXES,
    Evaluator,
    LocalEvaluator,
    PlanGrid,
    Request,
    axis,
    parse_loads,
)
from emcsim.planning.metrics import default_metric, episode_cost, episode_failures
from emcsim.planning.result import CellPlan, Load, LoadAnswer, MapEvidence, PlanResult
from emcsim.planning.spending import Spending, Tolerance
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
    judge,
    required_replications,
)

__all__ = ["AGENTS_KEY", "FEASIBLE", "FLOW_KEY", "INFEASIBLE", "LOAD_KEY", "MAP_KEY", "N_KEY",
           "TOLERANCE", "UNDECIDED", "CellPlan", "Decision", "Load", "LoadAnswer",
           "LocalEvaluator", "MapEvidence", "PlanGrid", "PlanResult", "Request", "SLA",
           "PlanSpec", "Schedule", "Unachievable", "answer_of", "judge", "plan_capacity",
           "prepare_plan", "run_plan",
           "required_replications", "worst_case"]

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
    (:func:`prepare_plan`; :func:`plan_capacity` runs it, :mod:`emcsim.planning.budget`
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


def _check_arguments(scenario: Any, **kwargs: Any) -> None:
    """The argument types of :func:`plan_capacity`, before anything else (issue 21): a
    Scenario, lists (not strings) for the candidates, callables for the hooks."""
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario: a {type(scenario).__name__} is not a Scenario; allowed: a "
                        "Scenario (load_scenario(path))")
    for name in ("n_values", "loads", "agents", "flows", "maps"):
        v = kwargs[name]
        if v is not None and (isinstance(v, str | bytes) or not isinstance(v, Sequence)):
            raise TypeError(f"{name}: {v!r} is not a list; allowed: a list such as [1, 2, 4] "
                            "(or None: the scenario's axis)")
    for name in ("evaluate", "on_round"):
        if kwargs[name] is not None and not callable(kwargs[name]):
            raise TypeError(f"{name}: {kwargs[name]!r} is not callable; allowed: a function "
                            "or None")


def plan_capacity(scenario: Scenario, *, max_cost: float | None, max_pof: float | None,
                  relative_cost: float | None = None, confidence: float = 0.95,
                  relative_gain: float | None = None, reference_c: int = 1000,
                  tolerance: Tolerance | float | str = "1%",
                  pof_tolerance: Tolerance | float | str = "10%",
                  within_tolerance: str = "fails", fleet_metric: str | None = None,
                  n_values: Sequence[int] | None = None,
                  loads: Sequence[tuple[float, float]] | None = None,
                  agents: Sequence[int] | None = None, maps: Sequence[int] | None = None,
                  map_rule: str = "worst", replications: int | None = None,
                  batch: int | None = None, max_replications: int | None = None,
                  max_episodes: int | None = None, strategy: str = "gallop",
                  mpc_ratio: int = MPC_RATIO, flows: Sequence[float] | None = None,
                  evaluate: Evaluator | None = None,
                  on_round: Callable[[list[Request]], None] | None = None) -> PlanResult:
    """The fewest servers N meeting the SLA for each load, with its confidence interval.

    Takes the arguments of :func:`prepare_plan` (the SLA, the axes, the schedule and the
    budget), and:

    Parameters
    ----------
    evaluate : Evaluator, optional
        Runs the episodes (default: in this process, memoized;
        :class:`emcsim.planning.evaluators.StoreEvaluator` for a store and workers).
    on_round : callable, optional
        Called with each round's requests before they run (progress).

    Raises
    ------
    TypeError
        As :func:`prepare_plan`, or ``evaluate`` or ``on_round`` not callable (checked
        first).
    ConfigError
        As :func:`prepare_plan`.
    Unachievable
        The largest candidate is decided infeasible at every load.
    """
    _check_arguments(scenario, n_values=None, loads=None, agents=None, flows=None,
                     maps=None, evaluate=evaluate, on_round=on_round)
    spec = prepare_plan(
        scenario, max_cost=max_cost, max_pof=max_pof, relative_cost=relative_cost,
        confidence=confidence, relative_gain=relative_gain, reference_c=reference_c,
        tolerance=tolerance, pof_tolerance=pof_tolerance, within_tolerance=within_tolerance,
        fleet_metric=fleet_metric, n_values=n_values, loads=loads, agents=agents, maps=maps,
        map_rule=map_rule, replications=replications, batch=batch,
        max_replications=max_replications, max_episodes=max_episodes, strategy=strategy,
        mpc_ratio=mpc_ratio, flows=flows)
    return run_plan(spec, evaluate=evaluate, on_round=on_round)


def run_plan(spec: PlanSpec, *, evaluate: Evaluator | None = None,
             on_round: Callable[[list[Request]], None] | None = None) -> PlanResult:
    """Run a prepared plan (:func:`plan_capacity`'s second half)."""
    return _Planner(spec, evaluate if evaluate is not None else LocalEvaluator(),
                    on_round).run()


def prepare_plan(scenario: Scenario, *, max_cost: float | None, max_pof: float | None,
                  relative_cost: float | None = None, confidence: float = 0.95,
                  relative_gain: float | None = None, reference_c: int = 1000,
                  tolerance: Tolerance | float | str = "1%",
                  pof_tolerance: Tolerance | float | str = "10%",
                  within_tolerance: str = "fails", fleet_metric: str | None = None,
                  n_values: Sequence[int] | None = None,
                  loads: Sequence[tuple[float, float]] | None = None,
                  agents: Sequence[int] | None = None, maps: Sequence[int] | None = None,
                  map_rule: str = "worst", replications: int | None = None,
                  batch: int | None = None, max_replications: int | None = None,
                  max_episodes: int | None = None, strategy: str = "gallop",
                  mpc_ratio: int = MPC_RATIO, flows: Sequence[float] | None = None
                  ) -> PlanSpec:
    """A plan, validated before anything runs.

    Parameters
    ----------
    scenario : Scenario
        Its sweep may have the axes ``network.n_servers`` (default ``n_values``),
        ``network.load_lambda,network.load_mu`` (default ``loads``), ``network.agents``
        (default ``agents``), ``traffic.flow_per_min`` (default ``flows``) and
        ``world.map_id`` (default ``maps``); others are refused.
    max_cost, max_pof, relative_cost, relative_gain, reference_c, confidence
        The SLA (:class:`~emcsim.planning.verdict.SLA`); ``confidence`` is on each load's
        answer.
    tolerance, pof_tolerance : Tolerance, float or str
        Indifference zones: ``"1%"`` of the limit, or an absolute number.
    within_tolerance : {"fails", "meets"}
        Whether a cell within tolerance whose estimate meets counts as meeting.
    fleet_metric : {"mean", "p95", "worst", "car0"}, optional
        Default ``"mean"`` when more than one car drives (a load with several cars, or a
        ``[traffic]`` flow), else ``"car0"``.
    n_values, loads, agents, maps
        Candidate server counts, M/M/1 pairs ``(lambda, mu)``, numbers of explicit cars and
        map ids; loads are the product of pairs and car counts (or flows).
    map_rule : {"worst", "pooled"}
    replications, batch : int
        The first stage (default ``sweep.replications``, else 20) and the replications
        added per further look (default 0: doubling).
    max_replications : int, optional
        A hard cap per cell and map (default none: each test stops by its own bound); a
        test it stops is undecided.
    max_episodes : int, optional
        A budget: a plan whose worst case exceeds it is refused before it starts; without
        ``max_replications`` the cap is derived from it.
    strategy : {"gallop", "grid"}
    mpc_ratio : int
        Standard MPC's seeds per cell seed.
    flows : list of float, optional
        ``[traffic]`` flows to plan for, cars per minute (> 0): each is a load of the
        scenario's traffic at ``traffic.flow_per_min`` = that flow (the scenario gives the
        window, ``traffic.duration_s`` or ``traffic.cars``); refused with ``agents`` above
        one car. Every flow is checked against the roads of every map first
        (:func:`emcsim.sim.traffic.check_traffic`).

    Raises
    ------
    TypeError
        An argument of the wrong type (checked first: a scenario that is not a Scenario, a
        string or a number for a list, a hook that is not callable).
    ConfigError
        Bad thresholds, axes or counts, a worst case above ``max_episodes``, or a PoF
        limit that zero failures cannot reach within the cap.
    """
    _check_arguments(scenario, n_values=n_values, loads=loads, agents=agents, flows=flows,
                     maps=maps, evaluate=None, on_round=None)
    if strategy not in ("gallop", "grid"):
        raise ConfigError(f"strategy: {strategy!r} is not allowed; allowed: 'gallop', 'grid'")
    if map_rule not in ("worst", "pooled"):
        raise ConfigError(f"map_rule: {map_rule!r} is not allowed; allowed: 'worst', "
                          "'pooled'")
    if type(mpc_ratio) is not int or not 1 <= mpc_ratio <= 64:
        raise ConfigError(f"mpc_ratio: {mpc_ratio!r} is not allowed; allowed: an integer in "
                          "[1, 64]")
    if extra := [k for k, _ in (scenario.sweep.axes if scenario.sweep else ())
                 if k not in PLAN_AXES]:
        raise ConfigError(f"sweep.axes: {extra} cannot be planned over; allowed: "
                          + ", ".join(repr(a) for a in PLAN_AXES) + " (fix the others with "
                          "--set)")
    ns = n_values if n_values is not None else axis(scenario, N_KEY)
    if not ns or any(type(n) is not int or n < 0 for n in ns):
        raise ConfigError(f"n_values: {ns!r} is not allowed; allowed: a non-empty list of "
                          f"non-negative integers (or a {N_KEY!r} sweep axis)")
    ns = sorted(set(ns))
    map_ids = maps if maps is not None else axis(scenario, MAP_KEY) or \
        [scenario.world.map_id]
    if not map_ids or any(type(m) is not int or not 0 <= m < 2**31 for m in map_ids):
        raise ConfigError(f"maps: {list(map_ids)!r} is not allowed; allowed: a non-empty list "
                          "of map ids in [0, 2**31 - 1]")
    map_ids = sorted(set(map_ids))
    load_list, mm1_axis, cars_axis, flows_axis = parse_loads(scenario, loads, agents, flows)
    tol = tolerance if isinstance(tolerance, Tolerance) else Tolerance.parse(
        str(tolerance), "tolerance")
    ptol = pof_tolerance if isinstance(pof_tolerance, Tolerance) else Tolerance.parse(
        str(pof_tolerance), "pof_tolerance")
    tr = scenario.traffic
    fleet = flows_axis or tr.cars > 1 or tr.flow_per_min > 0
    metric = fleet_metric or default_metric(2 if fleet else
                                            max(ld.agents for ld in load_list))
    for name, t, lim in (("tolerance", tol, max_cost), ("pof_tolerance", ptol, max_pof)):
        if t.relative and lim == 0:
            raise ConfigError(f"{name}: a percentage of a limit of 0 is 0; allowed: an "
                              "absolute tolerance (a number without %)")
    sla = SLA(max_cost, max_pof, relative_cost, confidence, relative_gain, reference_c, tol,
              ptol, within_tolerance, metric)
    start = replications if replications is not None else \
        scenario.sweep.replications if scenario.sweep else 20
    tests = len(map_ids) if map_rule == "worst" else 1
    fleets = len({ld.flow for ld in load_list}) if flows_axis else 1
    cap = max_replications
    if max_episodes is not None:
        if type(max_episodes) is not int or max_episodes < 1:
            raise ConfigError(f"max_episodes: {max_episodes!r} is not allowed; allowed: an "
                              "integer >= 1")
        if cap is None:  # the cap the budget allows
            per = worst_case(len(load_list), len(ns), len(map_ids), 1, sla, mpc_ratio,
                             fleets)
            cap = max_episodes // per
            if cap < (start if type(start) is int else 2):
                raise ConfigError(
                    f"max_episodes: {max_episodes} is below the plan's first stages: "
                    f"{per} episodes a replication ({len(load_list)} loads x {len(ns)} N x "
                    f"{len(map_ids)} maps and the references) x {start} replications; "
                    f"allowed: at least {per * start}")
    sched = Schedule(start, batch if batch is not None else 0, cap)
    spending = Spending(confidence, len(ns), tests, sla.constraints)
    worst = worst_case(len(load_list), len(ns), len(map_ids), sched.cap, sla, mpc_ratio,
                       fleets)
    if max_episodes is not None and worst is not None and worst > max_episodes:
        raise ConfigError(f"max_episodes: {max_episodes} is below the plan's worst case, "
                          f"{worst} episodes ({len(load_list)} loads x {len(ns)} N x "
                          f"{len(map_ids)} maps x {sched.cap} replications and the "
                          f"references); allowed: max_episodes >= {worst}, or a lower "
                          "--max-replications")
    if max_pof is not None and sched.cap is not None:
        pooled = len(map_ids) if map_rule == "pooled" else 1
        need = required_replications(max_pof, Schedule(sched.cap, 0), spending.final, pooled)
        if need is not None:
            raise ConfigError(
                f"max_pof: {max_pof:g} cannot be met within max_replications = {sched.cap}: "
                f"zero failures give a Wilson upper bound of "
                f"{_zero_upper(sched.cap * pooled, spending.final):.3f} at the final "
                f"look's confidence {spending.final:.5f}; allowed: max_replications >= "
                f"{need}, or a larger max_pof")
    base = dataclasses.replace(scenario, sweep=None)
    grid = PlanGrid(base, map_ids, load_list, ns, flows_axis)
    _check_fleets(grid)
    return PlanSpec(grid, sla, sched, spending, map_rule, strategy, mm1_axis, cars_axis,
                    scenario, mpc_ratio, flows_axis)


def _check_fleets(grid: PlanGrid) -> None:
    """Every fleet of the plan (each flow, or each number of explicit cars) against the
    roads of every map, before any episode (:func:`emcsim.sim.traffic.check_traffic`:
    a district's entries; a seeded map's one route is the scenario's own check)."""
    from emcsim.sim.traffic import check_traffic

    seen = set()
    for m in range(len(grid.maps)):
        for j, ld in enumerate(grid.loads):
            key = (m, ld.agents, ld.flow)
            if key in seen or not (grid.flow_axis or ld.agents > 1
                                   or grid.base.traffic.active):
                continue
            seen.add(key)
            check_traffic(grid.scenario(m, j, 0))


def _zero_upper(n: int, level: float) -> float:
    from emcsim.experiments.stats import wilson

    return wilson(0, n, level).high


def _pad(x: np.ndarray, n: int) -> np.ndarray:
    return np.concatenate([x[:n], np.full(max(0, n - x.size), np.nan)])


class _Planner:
    """The adaptive search over one grid (see :func:`plan_capacity`)."""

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
