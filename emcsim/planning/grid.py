"""The planner's grid: maps x loads x N as one sweep, the requests for episodes, and the
evaluator that runs them in this process (:mod:`emcsim.planning.evaluators` runs them into
a result store).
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

__all__ = ["AGENTS_KEY", "LOAD_KEY", "MAP_KEY", "N_KEY", "PLAN_AXES", "Evaluator",
           "LocalEvaluator", "PlanGrid", "Request", "axis", "parse_loads"]

N_KEY = "network.n_servers"
LOAD_KEY = "network.load_lambda,network.load_mu"
AGENTS_KEY = "network.agents"
MAP_KEY = "world.map_id"
PLAN_AXES = (MAP_KEY, LOAD_KEY, AGENTS_KEY, N_KEY)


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
def _cell(base: Scenario, map_id: int, lam: float, mu: float, agents: int, n: int
          ) -> Scenario:
    """A plan cell's scenario (a pure function of frozen values, memoized: plans with the
    same base build each cell's scenario once)."""
    return base.with_overrides({MAP_KEY: map_id, "network.load_lambda": lam,
                                "network.load_mu": mu, "network.agents": agents, N_KEY: n})


@functools.lru_cache(maxsize=64)
def _plan_sweep(base: Scenario, maps: tuple[int, ...], loads: tuple[tuple, ...],
                ns: tuple[int, ...]) -> Scenario:
    """The plan's grid as one sweep (memoized: validating the axes builds every cell)."""
    axes = ((MAP_KEY, maps), ("network.load_lambda,network.load_mu,network.agents", loads),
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
        ``network.agents``.
    """

    def __init__(self, base: Scenario, maps: Sequence[int], loads: Sequence[Load],
                 n_values: Sequence[int]) -> None:
        self.base, self.maps, self.loads, self.ns = base, list(maps), list(loads), list(n_values)
        self._rich: dict[tuple[int, int], Scenario] = {}
        # sweep.replications does not enter the episodes (the planner asks for the
        # replications it needs), so it is fixed: the key does not depend on the cap
        self.sweep = _plan_sweep(base, tuple(self.maps), tuple(
            (ld.lam, ld.mu, ld.agents) for ld in self.loads), tuple(self.ns))

    def rich_sweep(self, reference_c: int) -> Scenario:
        """The rich reference's sweep: standard MPC with ``mpc.c = reference_c`` on each
        map (cell ``m``: map index ``m``)."""
        key = (-1, reference_c)
        if key not in self._rich:
            base = self.base.with_overrides({"mpc.c": reference_c})
            self._rich[key] = dataclasses.replace(base, sweep=SweepConfig(
                axes=((MAP_KEY, tuple(self.maps)),), replications=1, controllers=("mpc",)))
        return self._rich[key]

    def rich_scenario(self, m: int, reference_c: int) -> Scenario:
        """The rich reference's scenario on map index ``m``."""
        key = (m, reference_c)
        if key not in self._rich:
            self._rich[key] = self.base.with_overrides({"mpc.c": reference_c,
                                                        MAP_KEY: self.maps[m]})
        return self._rich[key]

    def index(self, m: int, j: int, i: int) -> int:
        """The sweep cell of map index ``m``, load ``j``, candidate ``i``."""
        return (m * len(self.loads) + j) * len(self.ns) + i

    def scenario(self, m: int, j: int, i: int) -> Scenario:
        """That cell's scenario (built once)."""
        ld = self.loads[j]
        return _cell(self.base, self.maps[m], ld.lam, ld.mu, ld.agents, self.ns[i])


def axis(sc: Scenario, key: str) -> list[Any] | None:
    return next((list(v) for k, v in (sc.sweep.axes if sc.sweep else ()) if k == key), None)


def parse_loads(scenario: Scenario, loads: Sequence[Any] | None, agents: Sequence[int] | None
           ) -> tuple[list[Load], bool, bool]:
    net = scenario.network
    pairs = loads if loads is not None else axis(scenario, LOAD_KEY)
    cars = agents if agents is not None else axis(scenario, AGENTS_KEY)
    mm1 = pairs is not None or cars is None
    pairs = pairs if pairs is not None else [(net.load_lambda, net.load_mu)]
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
    out = sorted({Load(float(a), float(b), int(k)) for a, b in pairs for k in cars},
                 key=Load.sort_key)
    return out, mm1, agents is not None or axis(scenario, AGENTS_KEY) is not None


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


