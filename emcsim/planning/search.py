"""SLA capacity planning: the fewest edge servers N that meet a service level, per load.

The question of paper IV-E / V-B5 (Fig. 7): how many servers must be deployed so that
E-MPC meets a service-level agreement on cost-to-go and probability of failure (PoF) under
a given load? The planner answers it per load, with the evidence behind every answer.

**Cells and their decisions.** A cell is a load (an M/M/1 background pair ``(lambda,
mu)``, a number of explicit cars ``K``, or both) and a server count ``N``, on a set of
maps. It runs E-MPC episodes on seeds ``seed + r`` (the same seeds for every N, load and
map, and for standard MPC: common random numbers) and is **decided** once the intervals
of its E-MPC mean cost (valid episodes, Student t) and of its PoF (Wilson) each lie wholly
on one side of their limits:

- *feasible*: cost upper bound <= the cost limit and PoF upper bound <= the PoF limit;
- *infeasible*: cost lower bound > the cost limit, or PoF lower bound > the PoF limit;
- otherwise it gains replications in batches (:class:`Schedule`) up to a cap, and a cell
  still open at the cap is *undecided*.

The cost limit is absolute (``max_cost``) or relative (``relative_cost`` times standard
MPC's mean cost over the cap's seeds on the same map, a fixed reference computed first).
Because a cell is looked at after every batch, each look uses intervals at the per-look
confidence ``1 - (1 - confidence) / looks`` (Bonferroni over the looks), so the chance that
a decided cell is wrong is at most ``1 - confidence`` however many looks it took.

**Maps.** With several maps, ``map_rule="worst"`` (default) decides a cell on every map
(feasible when feasible on all; infeasible when infeasible on one) and ``"pooled"`` decides
it on the episodes of all maps together (equal replications per map, the relative limit
from MPC's pooled mean). The evidence is kept per map.

**Search.** Per load, over the sorted candidates: galloping (probe index 0, 1, 3, 7, ...,
the last) until a probe is decided feasible, then bisection between it and the last probe
that was not; an undecided probe counts as not feasible (so the answer errs towards more
servers). Bisection ends with the neighbour below the answer evaluated, which confirms it.
The search assumes feasibility monotone in N; ``strategy="grid"`` (or ``full_grid``)
evaluates every candidate instead, and every result names the decided cells that
contradict monotonicity.

**The answer** for a load is the smallest evaluated N from which every larger evaluated N
is decided feasible. Its status is ``"met"`` when the neighbour below it is decided
infeasible (or it is the smallest candidate), ``"undecided"`` when a cell that could change
it is undecided (the answer is then an upper bound), and ``"none"`` when the largest
candidate is decided infeasible.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from emcsim.config import ConfigError, Scenario, SweepConfig
from emcsim.experiments.stats import Interval, mean_ci, wilson
from emcsim.planning.result import (
    CellPlan,
    Load,
    LoadAnswer,
    MapEvidence,
    PlanResult,
    sojourn_ms,
)
from emcsim.planning.verdict import (
    FEASIBLE,
    INFEASIBLE,
    SLA,
    UNDECIDED,
    Decision,
    Schedule,
    judge,
    required_replications,
)

#: the verdicts (:mod:`emcsim.planning.verdict`) and the plan's result
#: (:mod:`emcsim.planning.result`) are named here too, where the planner's users
#: import them
__all__ = ["AGENTS_KEY", "FEASIBLE", "INFEASIBLE", "LOAD_KEY", "MAP_KEY", "N_KEY",
           "UNDECIDED", "CellPlan", "Decision", "Load", "LoadAnswer", "MapEvidence",
           "PlanGrid", "PlanResult", "Request", "SLA", "Schedule", "judge", "plan_capacity",
           "required_replications", "sojourn_ms"]

N_KEY = "network.n_servers"
LOAD_KEY = "network.load_lambda,network.load_mu"
AGENTS_KEY = "network.agents"
MAP_KEY = "world.map_id"
PLAN_AXES = (MAP_KEY, LOAD_KEY, AGENTS_KEY, N_KEY)
# -- the grid ---------------------------------------------------------------------------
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
        axes = ((MAP_KEY, tuple(self.maps)),
                ("network.load_lambda,network.load_mu,network.agents",
                 tuple((ld.lam, ld.mu, ld.agents) for ld in self.loads)),
                (N_KEY, tuple(self.ns)))
        # sweep.replications does not enter the episodes (the planner asks for the
        # replications it needs), so it is fixed: the key does not depend on the cap
        self.sweep = dataclasses.replace(base, sweep=SweepConfig(
            axes=axes, replications=1, controllers=("empc", "mpc")))

    def index(self, m: int, j: int, i: int) -> int:
        """The sweep cell of map index ``m``, load ``j``, candidate ``i``."""
        return (m * len(self.loads) + j) * len(self.ns) + i

    def scenario(self, m: int, j: int, i: int) -> Scenario:
        """That cell's scenario."""
        return self.base.with_overrides({MAP_KEY: self.maps[m], **self.loads[j].overrides(),
                                         N_KEY: self.ns[i]})


# -- the search -------------------------------------------------------------------------
def _gallop(k: int) -> Generator[list[int], list[bool], None]:
    """Probe 0, 1, 3, 7, ... (then the last) until one is feasible, then bisect between it
    and the last probe that was not."""
    lo, i, step = -1, 0, 1
    while not (yield [i])[0]:
        if i == k - 1:
            return
        lo, i, step = i, min(i + step, k - 1), 2 * step
    hi = i
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if (yield [mid])[0] else (mid, hi)


def _grid(k: int) -> Generator[list[int], list[bool], None]:
    """Every index at once."""
    yield list(range(k))


def answer_of(decisions: dict[int, str], ns: Sequence[int]
              ) -> tuple[int | None, str, tuple[tuple[int, int], ...]]:
    """The answer, status and contradictions of one load's evaluated cells (index ->
    decision); see the module docstring."""
    idx = sorted(decisions)
    answer = None
    for i in idx:
        if all(decisions[j] == FEASIBLE for j in idx if j >= i):
            answer = i
            break
    if answer is not None:
        below = [j for j in idx if j < answer]
        status = "met" if answer == 0 or (below and decisions[below[-1]] == INFEASIBLE) \
            else UNDECIDED
    else:
        status = "none" if decisions[idx[-1]] == INFEASIBLE else UNDECIDED
    bad = tuple((ns[a], ns[b]) for a in idx for b in idx
                if a < b and decisions[a] == FEASIBLE and decisions[b] == INFEASIBLE)
    return (None if answer is None else ns[answer]), status, bad


# -- the planner ------------------------------------------------------------------------
def _axis(sc: Scenario, key: str) -> list[Any] | None:
    return next((list(v) for k, v in (sc.sweep.axes if sc.sweep else ()) if k == key), None)


def _loads(scenario: Scenario, loads: Sequence[Any] | None, agents: Sequence[int] | None
           ) -> tuple[list[Load], bool, bool]:
    net = scenario.network
    pairs = loads if loads is not None else _axis(scenario, LOAD_KEY)
    cars = agents if agents is not None else _axis(scenario, AGENTS_KEY)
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
    return out, mm1, agents is not None or _axis(scenario, AGENTS_KEY) is not None


def plan_capacity(scenario: Scenario, *, max_cost: float | None, max_pof: float | None,
                  relative_cost: float | None = None, confidence: float = 0.95,
                  n_values: Sequence[int] | None = None,
                  loads: Sequence[tuple[float, float]] | None = None,
                  agents: Sequence[int] | None = None, maps: Sequence[int] | None = None,
                  map_rule: str = "worst", replications: int | None = None,
                  batch: int | None = None, max_replications: int | None = None,
                  strategy: str = "gallop", evaluate: Evaluator | None = None,
                  on_round: Callable[[list[Request]], None] | None = None) -> PlanResult:
    """The fewest servers N meeting the SLA for each load, with adaptive replications.

    Parameters
    ----------
    scenario : Scenario
        Its sweep may have the axes ``network.n_servers`` (default ``n_values``),
        ``network.load_lambda,network.load_mu`` (default ``loads``), ``network.agents``
        (default ``agents``) and ``world.map_id`` (default ``maps``); others are refused.
    max_cost, max_pof, relative_cost, confidence
        The thresholds (:class:`SLA`).
    n_values, loads, agents, maps
        Candidate server counts, M/M/1 pairs ``(lambda, mu)``, numbers of explicit cars and
        map ids; loads are the product of pairs and car counts.
    map_rule : {"worst", "pooled"}
        The SLA holds on every map, or on the maps' episodes together.
    replications, batch, max_replications : int
        The :class:`Schedule`: replications of a cell's first look (default
        ``sweep.replications``, else 10), added per further look (default 0: doubling at
        every look), and the cap (default 32 times the first).
    strategy : {"gallop", "grid"}
        The search (module docstring); ``"grid"`` evaluates every candidate.
    evaluate : Evaluator, optional
        Runs the episodes (default: in this process, memoized; see
        :mod:`emcsim.planning.evaluators` for a result store and workers).
    on_round : callable, optional
        Called with each round's requests before they run (progress).

    Raises
    ------
    ConfigError
        Bad thresholds, axes or counts, or a PoF limit that zero failures cannot reach
        within the cap (the message names the replications needed).
    """
    sla = SLA(max_cost, max_pof, relative_cost, confidence)
    if strategy not in ("gallop", "grid"):
        raise ConfigError(f"strategy: {strategy!r} is not allowed; allowed: 'gallop', 'grid'")
    if map_rule not in ("worst", "pooled"):
        raise ConfigError(f"map_rule: {map_rule!r} is not allowed; allowed: 'worst', "
                          "'pooled'")
    if extra := [k for k, _ in (scenario.sweep.axes if scenario.sweep else ())
                 if k not in PLAN_AXES]:
        raise ConfigError(f"sweep.axes: {extra} cannot be planned over; allowed: "
                          + ", ".join(repr(a) for a in PLAN_AXES) + " (fix the others with "
                          "--set)")
    ns = n_values if n_values is not None else _axis(scenario, N_KEY)
    if not ns or any(type(n) is not int or n < 0 for n in ns):
        raise ConfigError(f"n_values: {ns!r} is not allowed; allowed: a non-empty list of "
                          f"non-negative integers (or a {N_KEY!r} sweep axis)")
    ns = sorted(set(ns))
    map_ids = maps if maps is not None else _axis(scenario, MAP_KEY) or \
        [scenario.world.map_id]
    if not map_ids or any(type(m) is not int or not 0 <= m < 2**31 for m in map_ids):
        raise ConfigError(f"maps: {list(map_ids)!r} is not allowed; allowed: a non-empty list "
                          "of map ids in [0, 2**31 - 1]")
    map_ids = sorted(set(map_ids))
    load_list, mm1_axis, cars_axis = _loads(scenario, loads, agents)
    start = replications if replications is not None else \
        scenario.sweep.replications if scenario.sweep else 10
    sched = Schedule(start, batch if batch is not None else 0,
                     max_replications if max_replications is not None else 32 * start)
    level = sched.level(confidence)
    if max_pof is not None:
        need = required_replications(max_pof, sched, confidence,
                                     len(map_ids) if map_rule == "pooled" else 1)
        if need is not None:
            hi = wilson(0, sched.cap * (len(map_ids) if map_rule == "pooled" else 1),
                        level).high
            raise ConfigError(
                f"max_pof: {max_pof:g} cannot be met within max_replications = {sched.cap}: "
                f"zero failures give a Wilson upper bound of {hi:.3f} at the per-look "
                f"confidence {level:.4f} ({sched.looks} looks); allowed: max_replications "
                f">= {need}, or a larger max_pof")
    base = dataclasses.replace(scenario, sweep=None)
    grid = PlanGrid(base, map_ids, load_list, ns)
    ev = evaluate if evaluate is not None else LocalEvaluator()
    return _Planner(grid, sla, sched, map_rule, strategy, ev, on_round, mm1_axis,
                    cars_axis, scenario).run()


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


class _Planner:
    """The adaptive search over one grid (see :func:`plan_capacity`)."""

    def __init__(self, grid: PlanGrid, sla: SLA, sched: Schedule, map_rule: str,
                 strategy: str, ev: Evaluator, on_round, mm1_axis: bool, cars_axis: bool,
                 scenario: Scenario) -> None:
        self.grid, self.sla, self.sched, self.rule = grid, sla, sched, map_rule
        self.strategy, self.ev, self.on_round = strategy, ev, on_round
        self.mm1_axis, self.cars_axis, self.scenario = mm1_axis, cars_axis, scenario
        self.level = sched.level(sla.confidence)
        self.runs: dict[tuple[int, int, int], list[Any]] = {}  # (map, load, N index)
        self.mpc: dict[int, Interval] = {}
        self.mpc_episodes = 0

    # -- episodes ------------------------------------------------------------------
    def _run(self, wanted: dict[tuple[int, int, int], int]) -> None:
        """Bring every (map, load, N) cell to the replications wanted."""
        g = self.grid
        reqs = [Request(g.index(*k), g.scenario(*k), "empc", r, g.sweep)
                for k, r in wanted.items()]
        if not reqs:
            return
        if self.on_round is not None:
            self.on_round(reqs)
        for k, got in zip(wanted, self.ev(reqs), strict=True):
            self.runs[k] = list(got)

    def _reference(self) -> None:
        """Standard MPC's mean cost per map over the cap's seeds (relative limits)."""
        if self.sla.relative_cost is None:
            return
        g = self.grid
        reqs = [Request(g.index(m, 0, 0), g.scenario(m, 0, 0), "mpc", self.sched.cap,
                        g.sweep) for m in range(len(g.maps))]
        for m, got in enumerate(self.ev(reqs)):
            self.mpc_episodes += len(got)
            self.mpc[g.maps[m]] = mean_ci([r.cost_to_go for r in got if r.valid],
                                          self.sla.confidence)

    def _limit(self, maps: Sequence[int]) -> float:
        vals = [self.sla.max_cost] if self.sla.max_cost is not None else []
        if self.sla.relative_cost is not None:
            vals.append(self.sla.relative_cost * float(
                sum(self.mpc[m].estimate * self.mpc[m].n for m in maps)
                / max(sum(self.mpc[m].n for m in maps), 1))
                if all(self.mpc[m].n for m in maps) else math.nan)
        return min(vals) if not any(math.isnan(v) for v in vals) else math.nan

    # -- verdicts ------------------------------------------------------------------
    def _verdict(self, runs: list[Any], maps: Sequence[int]) -> Decision:
        costs = [r.cost_to_go for r in runs if r.valid]
        return judge(costs, len(runs), sum(not r.valid for r in runs), self._limit(maps),
                     self.sla.max_pof, self.level)

    def _cell(self, j: int, i: int) -> tuple[Decision, list[MapEvidence], dict]:
        """The cell's combined verdict, its per-map evidence, and the replications each of
        its maps still needs (empty when the cell is resolved)."""
        g = self.grid
        per = []
        for m, mid in enumerate(g.maps):
            runs = self.runs.get((m, j, i), [])
            per.append(MapEvidence(mid, len(runs), self._verdict(runs, [mid]) if runs
                                   else judge([], 0, 0, math.nan, None, self.level)))
        more: dict[tuple[int, int, int], int] = {}
        if self.rule == "pooled":
            runs = [r for m in range(len(g.maps)) for r in self.runs.get((m, j, i), [])]
            verdict = self._verdict(runs, g.maps) if runs else per[0].verdict
            r = min(e.replications for e in per)
            if verdict.decision == UNDECIDED and (nxt := self._next(r)) is not None:
                more = {(m, j, i): nxt for m in range(len(g.maps))}
            return verdict, per, more
        decisions = [e.verdict.decision for e in per]
        if INFEASIBLE in decisions:
            verdict = next(e.verdict for e in per if e.verdict.decision == INFEASIBLE)
            return verdict, per, {}
        open_maps = [m for m, e in enumerate(per) if e.verdict.decision == UNDECIDED]
        for m in open_maps:
            nxt = self._next(per[m].replications)
            if nxt is not None:
                more[(m, j, i)] = nxt
        if not open_maps:
            # feasible on every map: report the map with the highest cost bound
            verdict = max((e.verdict for e in per), key=lambda v: v.cost.high)
        else:
            verdict = next(e.verdict for e in per if e.verdict.decision == UNDECIDED)
            if len(per) > 1:
                verdict = dataclasses.replace(
                    verdict, why=f"{self.scenario.world.place(per[open_maps[0]].map_id)}: "
                                 f"{verdict.why}")
        return verdict, per, more

    def _next(self, r: int) -> int | None:
        return self.sched.start if r == 0 else self.sched.after(r)

    def _resolve(self, cells: list[tuple[int, int]]) -> None:
        """Run the cells' batches until each is decided or at its cap."""
        while True:
            wanted: dict[tuple[int, int, int], int] = {}
            for j, i in cells:
                wanted.update(self._cell(j, i)[2])
            if not wanted:
                return
            self._run(wanted)

    # -- the search ----------------------------------------------------------------
    def run(self) -> PlanResult:
        g = self.grid
        self._reference()
        k = len(g.ns)
        search = _gallop if self.strategy == "gallop" else _grid
        gens = {j: search(k) for j in range(len(g.loads))}
        asked = {j: next(gen) for j, gen in gens.items()}
        order: dict[int, dict[int, int]] = {j: {} for j in gens}
        while asked:  # one round: every load's next probes, resolved together
            probes = [(j, i) for j, idx in asked.items() for i in idx]
            for j, i in probes:
                order[j].setdefault(i, len(order[j]))
            self._resolve(probes)
            for j, idx in list(asked.items()):
                ok = [self._cell(j, i)[0].decision == FEASIBLE for i in idx]
                try:
                    asked[j] = gens[j].send(ok)
                except StopIteration:
                    del asked[j]
        answers = []
        for j, ld in enumerate(g.loads):
            cells = []
            for i in sorted(order[j]):
                verdict, per, _ = self._cell(j, i)
                reps = max(e.replications for e in per)
                cells.append(CellPlan(g.ns[i], reps, verdict, order[j][i], tuple(per)))
            decisions = {i: self._cell(j, i)[0].decision for i in order[j]}
            ans, status, bad = answer_of(decisions, g.ns)
            answers.append(LoadAnswer(ld, ans, status, bad, tuple(cells), k))
        episodes = sum(len(v) for v in self.runs.values())
        from emcsim.network.layout import plan_sites  # which sites each N equips

        return PlanResult(tuple(answers), tuple(g.ns), tuple(g.maps), self.rule, self.sla,
                          self.sched, self.strategy, episodes, self.mpc_episodes,
                          dict(self.mpc), self.mm1_axis, self.cars_axis,
                          self.scenario.name, self.scenario.seed,
                          extra=plan_sites(self.scenario, g.ns, g.maps),
                          places={m: self.scenario.world.place(m) for m in g.maps})
