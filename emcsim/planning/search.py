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
from collections.abc import Callable, Sequence
from typing import Any

from emcsim.config import ConfigError, Scenario
from emcsim.planning.frontier import answer_of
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
from emcsim.planning.metrics import default_metric
from emcsim.planning.planner import MPC_RATIO, Planner, PlanSpec, Unachievable, worst_case
from emcsim.planning.result import CellPlan, Load, LoadAnswer, MapEvidence, PlanResult
from emcsim.planning.spending import Spending, Tolerance
from emcsim.planning.verdict import (
    FEASIBLE,
    INFEASIBLE,
    SLA,
    TOLERANCE,
    UNDECIDED,
    Decision,
    Schedule,
    judge,
    required_replications,
)

__all__ = ["AGENTS_KEY", "FEASIBLE", "FLOW_KEY", "INFEASIBLE", "LOAD_KEY", "MAP_KEY", "N_KEY",
           "TOLERANCE", "UNDECIDED", "CellPlan", "Decision", "Load", "LoadAnswer",
           "LocalEvaluator", "MapEvidence", "PlanGrid", "PlanResult", "Request", "SLA",
           "PlanSpec", "Schedule", "Unachievable", "answer_of", "judge", "plan_capacity",
           "prepare_plan", "run_plan",
           "required_replications", "worst_case"]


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
    return Planner(spec, evaluate if evaluate is not None else LocalEvaluator(),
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
