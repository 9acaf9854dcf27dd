"""The planner's grid: maps x loads x N as one sweep, the requests for episodes, and the
evaluator that runs them in this process (:mod:`emcsim.planning.evaluators` runs them into
a result store).

A load is an M/M/1 background pair, a number of explicit cars ``network.agents`` and,
when the plan has a flow axis (``--flows``, a ``traffic.flow_per_min`` sweep axis), a
``[traffic]`` flow in cars per minute. A plan without a flow axis builds today's sweep
(the load axis ``network.load_lambda,network.load_mu,network.agents``), so its store's
episodes keep their keys; with one, the load axis gains ``traffic.flow_per_min``.

The references (standard MPC, and the rich MPC of ``relative_gain``) drive the cell's
fleet: with a flow axis they run once per map and flow (each car of a flow has its own
origin and destination under ``traffic.od = "random"``, so a flow's reference is its own
cars'); without one, once per map, on the first load (``network.agents`` cars drive one
route, each alone under standard MPC).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from emcsim.config import ConfigError, Scenario, SweepConfig
from emcsim.planning.result import Load

__all__ = ["AGENTS_KEY", "FLOW_KEY", "LOAD_KEY", "MAP_KEY", "N_KEY", "PLAN_AXES", "Evaluator",
           "LocalEvaluator", "PlanGrid", "Request", "axis", "parse_loads"]

N_KEY = "network.n_servers"
LOAD_KEY = "network.load_lambda,network.load_mu"
AGENTS_KEY = "network.agents"
FLOW_KEY = "traffic.flow_per_min"
MAP_KEY = "world.map_id"
PLAN_AXES = (MAP_KEY, LOAD_KEY, AGENTS_KEY, FLOW_KEY, N_KEY)
#: the plan sweep's load axis (with a flow axis: and FLOW_KEY)
_LOAD_AXIS = "network.load_lambda,network.load_mu,network.agents"


@dataclass(frozen=True)
class Request:
    """Episodes wanted: replications ``0 .. replications - 1`` of ``controller`` in
    ``scenario``, which is cell ``cell`` of the plan's sweep ``sweep``
    (:attr:`PlanGrid.sweep`)."""

    cell: int
    scenario: Scenario
    controller: str
    replications: int
    sweep: Scenario


class Evaluator(Protocol):
    """Runs requests; returns each one's records for replications ``0 .. R - 1`` in order
    (objects with ``valid`` and ``cost_to_go``)."""

    def __call__(self, requests: list[Request]) -> list[list[Any]]: ...


@functools.lru_cache(maxsize=4096)
def _cell(base: Scenario, map_id: int, lam: float, mu: float, agents: int, n: int,
          flow: float | None = None) -> Scenario:
    """A plan cell's scenario (a pure function of frozen values, memoized: plans with the
    same base build each cell's scenario once); ``flow`` None: the base's traffic."""
    values = {MAP_KEY: map_id, "network.load_lambda": lam, "network.load_mu": mu,
              "network.agents": agents, N_KEY: n}
    if flow is not None:
        values[FLOW_KEY] = flow
    return base.with_overrides(values)


@functools.lru_cache(maxsize=64)
def _plan_sweep(base: Scenario, maps: tuple[int, ...], loads: tuple[tuple, ...],
                ns: tuple[int, ...], flows: bool = False) -> Scenario:
    """The plan's grid as one sweep (memoized: validating the axes builds every cell)."""
    axes = ((MAP_KEY, maps), (_LOAD_AXIS + ("," + FLOW_KEY if flows else ""), loads),
            (N_KEY, ns))
    return dataclasses.replace(base, sweep=SweepConfig(
        axes=axes, replications=1, controllers=("empc", "mpc")))


class PlanGrid:
    """The plan's grid as one sweep: maps x loads x N (a result store keys every episode
    under this sweep and its cell, so a plan resumes and its store analyses like a sweep).

    Parameters
    ----------
    base : Scenario
        Without a sweep.
    maps, loads, n_values
        The axes; each load sets ``network.load_lambda``, ``network.load_mu`` and
        ``network.agents`` (and, with ``flow_axis``, ``traffic.flow_per_min``).
    flow_axis : bool
        The loads' flows are an axis (module docstring).
    """

    def __init__(self, base: Scenario, maps: Sequence[int], loads: Sequence[Load],
                 n_values: Sequence[int], flow_axis: bool = False) -> None:
        self.base, self.maps, self.loads, self.ns = base, list(maps), list(loads), list(n_values)
        self.flow_axis = flow_axis
        self._rich: dict[tuple[int, int], Scenario] = {}
        #: the references' fleets: the distinct flows (one, the first load's, without a
        #: flow axis) and the first load of each
        self.flows = sorted({ld.flow for ld in self.loads}) if flow_axis else [None]
        self._fleet = [self.flows.index(ld.flow) if flow_axis else 0 for ld in self.loads]
        self._first = [self._fleet.index(f) for f in range(len(self.flows))]
        # sweep.replications does not enter the episodes (the planner asks for the
        # replications it needs), so it is fixed: the key does not depend on the cap
        self.sweep = _plan_sweep(base, tuple(self.maps), tuple(
            (ld.lam, ld.mu, ld.agents, ld.flow) if flow_axis else (ld.lam, ld.mu, ld.agents)
            for ld in self.loads), tuple(self.ns), flow_axis)

    def fleet(self, j: int) -> int:
        """The references' fleet of load ``j`` (an index into :attr:`flows`)."""
        return self._fleet[j]

    def reference(self, m: int, f: int) -> int:
        """The reference group of map index ``m`` and fleet ``f`` (``m`` without a flow
        axis)."""
        return m * len(self.flows) + f

    def groups(self) -> list[tuple[int, int]]:
        """Every reference group's ``(map index, fleet)``, in group order."""
        return [(m, f) for m in range(len(self.maps)) for f in range(len(self.flows))]

    def mpc_cell(self, group: int) -> tuple[int, int, int]:
        """The cell whose scenario standard MPC of ``group`` runs: the group's map and the
        first load of its fleet, the first N (network-independent)."""
        m, f = divmod(group, len(self.flows))
        return m, self._first[f], 0

    def rich_sweep(self, reference_c: int) -> Scenario:
        """The rich reference's sweep: standard MPC with ``mpc.c = reference_c`` on each
        map (and flow, with a flow axis; cell ``g``: reference group ``g``)."""
        key = (-1, reference_c)
        if key not in self._rich:
            base = self.base.with_overrides({"mpc.c": reference_c})
            axes: tuple = ((MAP_KEY, tuple(self.maps)),)
            if self.flow_axis:
                axes += ((FLOW_KEY, tuple(self.flows)),)
            self._rich[key] = dataclasses.replace(base, sweep=SweepConfig(
                axes=axes, replications=1, controllers=("mpc",)))
        return self._rich[key]

    def rich_scenario(self, group: int, reference_c: int) -> Scenario:
        """The rich reference's scenario of reference group ``group``."""
        key = (group, reference_c)
        if key not in self._rich:
            m, f = divmod(group, len(self.flows))
            values: dict[str, Any] = {"mpc.c": reference_c, MAP_KEY: self.maps[m]}
            if self.flow_axis:
                values[FLOW_KEY] = self.flows[f]
            self._rich[key] = self.base.with_overrides(values)
        return self._rich[key]

    def index(self, m: int, j: int, i: int) -> int:
        """The sweep cell of map index ``m``, load ``j``, candidate ``i``."""
        return (m * len(self.loads) + j) * len(self.ns) + i

    def scenario(self, m: int, j: int, i: int) -> Scenario:
        """That cell's scenario (built once)."""
        ld = self.loads[j]
        return _cell(self.base, self.maps[m], ld.lam, ld.mu, ld.agents, self.ns[i],
                     ld.flow if self.flow_axis else None)


def axis(sc: Scenario, key: str) -> list[Any] | None:
    return next((list(v) for k, v in (sc.sweep.axes if sc.sweep else ()) if k == key), None)


def parse_loads(scenario: Scenario, loads: Sequence[Any] | None, agents: Sequence[int] | None,
                flows: Sequence[float] | None = None) -> tuple[list[Load], bool, bool, bool]:
    """The plan's loads: the product of its M/M/1 pairs, car counts and flows (each given,
    else the scenario's axis, else its value), sorted (:meth:`Load.sort_key`); and whether
    the pairs, the car counts and the flows are axes of the plan (for the labels).

    Raises
    ------
    ConfigError
        A pair, count or flow out of range; flows together with more than one explicit car;
        a flow the scenario refuses (no window for it, or more than its route carries at
        the least gap).
    """
    net = scenario.network
    pairs = loads if loads is not None else axis(scenario, LOAD_KEY)
    cars = agents if agents is not None else axis(scenario, AGENTS_KEY)
    rates = flows if flows is not None else axis(scenario, FLOW_KEY)
    mm1 = pairs is not None or (cars is None and rates is None)
    pairs = pairs if pairs is not None else [(net.load_lambda, net.load_mu)]
    cars_axis = cars is not None
    cars = list(cars) if cars is not None else [net.agents]
    for p in pairs:
        if not (isinstance(p, list | tuple) and len(p) == 2 and all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                and v >= 0 for v in p) and p[1] > 0):
            raise ConfigError(f"loads: {p!r} is not allowed; allowed: [lambda, mu] with "
                              "lambda >= 0 and mu > 0")
    for k in cars:
        if type(k) is not int or not 1 <= k <= 1000:
            raise ConfigError(f"agents: {k!r} is not allowed; allowed: an integer in "
                              "[1, 1000]")
    if rates is None:
        out = sorted({Load(float(a), float(b), int(k), scenario.traffic.flow_per_min)
                      for a, b in pairs for k in cars}, key=Load.sort_key)
        return out, mm1, cars_axis, False
    for f in rates:
        if not (isinstance(f, int | float) and not isinstance(f, bool) and math.isfinite(f)
                and 0 < f <= 1e5):
            raise ConfigError(f"flows: {f!r} is not allowed; allowed: cars per minute, a "
                              "number in (0, 100000]")
    if len({float(f) for f in rates}) != len(rates):
        dup = next(f for f in rates if list(rates).count(f) > 1)
        raise ConfigError(f"flows: {list(rates)!r} names {dup:g} twice; allowed: distinct "
                          "flows")
    if many := sorted(k for k in cars if k > 1):
        where = "agents" if cars_axis else "network.agents"
        raise ConfigError(f"flows: {', '.join(f'{f:g}' for f in rates)} cars/min are given "
                          f"with {where} = {', '.join(map(str, many))}; allowed: one of them "
                          "(a [traffic] flow is the fleet: its cars enter at the flow; "
                          "network.agents cars drive one route agent_stagger_s apart)")
    base = scenario if scenario.sweep is None else dataclasses.replace(scenario, sweep=None)
    for f in rates:  # the scenario's own refusals (a window for the flow; the gap on a
        try:        # seeded map's one route), named as the flow
            base.with_overrides({FLOW_KEY: float(f)})
        except ConfigError as exc:
            raise ConfigError(f"flows: {f:g} cars/min is refused: {exc}") from None
    out = sorted({Load(float(a), float(b), 1, float(f)) for a, b in pairs for f in rates},
                 key=Load.sort_key)
    return out, mm1, False, True


class LocalEvaluator:
    """Episodes in this process, memoized by (scenario, controller, seed)."""

    def __init__(self) -> None:
        self._memo: dict[tuple[str, str, int], Any] = {}

    def __call__(self, requests: list[Request]) -> list[list[Any]]:
        from emcsim.sim.episode import run_episode

        out = []
        for rq in requests:
            sc = rq.scenario
            got = []
            for s in range(sc.seed, sc.seed + rq.replications):
                key = (sc.content_hash, rq.controller, s)
                if key not in self._memo:
                    self._memo[key] = run_episode(sc, s, controller=rq.controller)
                got.append(self._memo[key])
            out.append(got)
        return out


