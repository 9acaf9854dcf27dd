"""What a capacity plan answers (:func:`emcsim.planning.search.plan_capacity`): per load,
N* and the interval that holds the fewest servers meeting the SLA with the plan's
confidence, its status and the evidence of every evaluated cell, as text
(:meth:`PlanResult.table`) and JSON (:meth:`PlanResult.as_json`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from emcsim.experiments.stats import Interval
from emcsim.planning.spending import Spending
from emcsim.planning.verdict import FEASIBLE, SLA, Decision, Schedule

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["CellPlan", "Load", "LoadAnswer", "MapEvidence", "PlanResult", "sojourn_ms"]


def sojourn_ms(load: tuple[float, float]) -> float:
    """The M/M/1 mean sojourn ``1 / (mu - lambda)`` in ms (inf when unstable; 0 without
    background load)."""
    lam, mu = load
    if lam <= 0.0:
        return 0.0
    return math.inf if lam >= mu else 1000.0 / (mu - lam)


@dataclass(frozen=True)
class Load:
    """One load of a plan: an M/M/1 background pair, a number of explicit cars and a
    ``[traffic]`` flow in cars per minute (0: none; on a plan without a flow axis, the
    scenario's own)."""

    lam: float
    mu: float
    agents: int = 1
    flow: float = 0.0

    @property
    def sojourn_ms(self) -> float:
        """The background's M/M/1 mean sojourn, ms (0 without background)."""
        return sojourn_ms((self.lam, self.mu))

    def overrides(self) -> dict[str, Any]:
        """The scenario values of this load (its flow when it has one)."""
        out: dict[str, Any] = {"network.load_lambda": self.lam, "network.load_mu": self.mu,
                               "network.agents": self.agents}
        if self.flow > 0:
            out["traffic.flow_per_min"] = self.flow
        return out

    def label(self, mm1: bool = True, cars: bool = False, flows: bool = False) -> str:
        """``(lambda, mu)``, ``K=...``, ``F cars/min`` or several; ``no load`` for no
        background load (not ``(0, 1)``)."""
        mm1_text = f"({self.lam:g}, {self.mu:g})" if self.lam > 0 else "no load"
        parts = ([mm1_text] if mm1 else []) + ([f"K={self.agents}"] if cars else []) + \
            ([f"{self.flow:g} cars/min"] if flows else [])
        return " ".join(parts) or "scenario load"

    def as_dict(self) -> dict[str, Any]:
        """Plain values for JSON (``flow_per_min``: the cells' ``traffic.flow_per_min``, 0
        without a flow)."""
        return {"lambda": self.lam, "mu": self.mu, "agents": self.agents,
                "flow_per_min": self.flow,
                "sojourn_ms": None if math.isinf(self.sojourn_ms) else self.sojourn_ms}

    def sort_key(self) -> tuple[int, float, float]:
        """Fewer cars first, then the smaller flow, then the shorter sojourn (unstable
        last)."""
        return self.agents, self.flow, self.sojourn_ms


@dataclass(frozen=True)
class MapEvidence:
    """One map's episodes of a cell: replications run and its verdict."""

    map_id: int
    replications: int
    verdict: Decision


@dataclass(frozen=True)
class CellPlan:
    """One evaluated (load, N) cell: the combined verdict over the maps, the replications
    per map, its position in its load's search, and the evidence per map."""

    n_servers: int
    replications: int
    verdict: Decision
    order: int
    maps: tuple[MapEvidence, ...]

    @property
    def decision(self) -> str:
        """``"feasible"``, ``"infeasible"``, ``"within tolerance"`` or ``"undecided"``."""
        return self.verdict.decision

    def as_json(self) -> dict[str, Any]:
        """The cell as in ``emcsim plan --json``."""
        v = self.verdict
        return {"n_servers": self.n_servers, "replications": self.replications,
                "bound": v.bound, "decision": v.decision, "why": v.why, "limit": v.limit,
                "tolerance": v.tolerance, "meets_estimate": v.meets_estimate,
                "cost": _iv(v.cost), "pof": _iv(v.pof),
                "margin": None if v.margin is None else _iv(v.margin),
                "correlation": v.correlation, "variance_saved": v.variance_saved,
                "design_effect": v.design_effect, "order": self.order,
                "maps": [{"map_id": m.map_id, "replications": m.replications,
                          "bound": m.verdict.bound, "decision": m.verdict.decision,
                          "limit": m.verdict.limit, "cost": _iv(m.verdict.cost),
                          "pof": _iv(m.verdict.pof),
                          "margin": None if m.verdict.margin is None else
                          _iv(m.verdict.margin)}
                         for m in self.maps]}


def _iv(iv: Interval) -> dict[str, Any]:
    return {"estimate": iv.estimate, "low": iv.low, "high": iv.high, "n": iv.n}


def _f(x: float | None, fmt: str) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


@dataclass(frozen=True)
class LoadAnswer:
    """One load: N* (``answer``) and its status, the interval ``[answer_low,
    answer_high]`` that holds the fewest N meeting the SLA (None: above the grid), the
    contradictions of monotonicity among its decided cells (``(feasible N, larger
    infeasible N)``), and its evaluated cells in order of N."""

    load: Load
    answer: int | None
    status: str
    contradictions: tuple[tuple[int, int], ...]
    cells: tuple[CellPlan, ...]
    grid_size: int
    answer_low: int | None = None
    answer_high: int | None = None

    def interval(self, ns: tuple[int, ...]) -> str:
        """``[20, 30]``, ``[40, > 45]`` or ``> 45``."""
        if self.status == "none":
            return f"> {ns[-1]}"
        hi = "> " + str(ns[-1]) if self.answer_high is None else str(self.answer_high)
        return f"[{_f(self.answer_low, 'd')}, {hi}]"

    def sentence(self, ns: tuple[int, ...], confidence: float) -> str:
        """``N* = 30; the fewest N meeting the SLA lies in [20, 30] with 95 %``."""
        if self.status == "none":
            return (f"no N <= {ns[-1]} meets the SLA (N = {ns[-1]} is decided infeasible; "
                    f"{confidence:.0%})")
        head = f"N* = {self.answer}" if self.answer is not None else "no N* in the grid"
        return (f"{head}; the fewest N meeting the SLA lies in {self.interval(ns)} with "
                f"{confidence:.0%}")

    def as_json(self, mm1: bool, cars: bool, confidence: float = math.nan,
                flows: bool = False) -> dict[str, Any]:
        """The load as in ``emcsim plan --json``."""
        return {"load": self.load.as_dict(), "label": self.load.label(mm1, cars, flows),
                "answer": self.answer, "answer_low": self.answer_low,
                "answer_high": self.answer_high, "confidence": confidence,
                "status": self.status,
                "contradictions": [list(c) for c in self.contradictions],
                "evaluated": len(self.cells), "grid_size": self.grid_size,
                "cells": [c.as_json() for c in self.cells]}


@dataclass(frozen=True)
class PlanResult:
    """A plan: one :class:`LoadAnswer` per load (fewer cars first, then by sojourn), the
    SLA and how it was decided, and what was spent."""

    loads: tuple[LoadAnswer, ...]
    n_values: tuple[int, ...]
    maps: tuple[int, ...]
    map_rule: str
    sla: SLA
    schedule: Schedule
    strategy: str
    episodes: int
    mpc_episodes: int
    #: standard MPC's mean cost per map (per ``(map id, flow)`` with a flow axis)
    mpc_reference: dict[Any, Interval]
    mm1_axis: bool = True
    cars_axis: bool = False
    scenario_name: str = ""
    seed: int = 0
    extra: dict[str, Any] = field(default_factory=dict)
    #: each map's name as a reader knows it (``WorldConfig.place``: ``map 160``, a
    #: district's file and route); ``map <id>`` when absent
    places: dict[int, str] = field(default_factory=dict)
    #: how the confidence was spent (None: one test a candidate, one constraint)
    spending: Spending | None = None
    #: each map's (map and flow's) cost tolerances in cost units, by cost form
    tolerances: dict[Any, dict[str, float]] = field(default_factory=dict)
    #: the rich reference's mean cost per map (``relative_gain``)
    rich_reference: dict[Any, Interval] = field(default_factory=dict)
    rich_episodes: int = 0
    #: standard MPC's seeds per cell seed (0: no relative form)
    mpc_ratio: int = 0
    #: the loads' flows are an axis: the references (``mpc_reference``,
    #: ``rich_reference``, ``tolerances``, :meth:`limits`) are then keyed by ``(map id,
    #: flow)``, one per map and flow, instead of by map id
    flows_axis: bool = False

    def reference_name(self, key: int | tuple[int, float]) -> str:
        """A reference's key as a reader names it: ``map 160`` or ``map 160, 30
        cars/min``."""
        if isinstance(key, tuple):
            return f"{self.place(key[0])}, {key[1]:g} cars/min"
        return self.place(key)

    @staticmethod
    def _key(key: int | tuple[int, float]) -> str:
        """A reference's key in JSON: ``"160"`` or ``"160/30"`` (map id / flow)."""
        return f"{key[0]}/{key[1]:g}" if isinstance(key, tuple) else str(key)

    def place(self, m: int) -> str:
        """Map ``m`` as a reader names it."""
        return self.places.get(m, f"map {m}")

    @property
    def seeded(self) -> bool:
        """Every map is a seeded one (a map id), not a district or city grid."""
        return all(self.place(m) == f"map {m}" for m in self.maps)

    def where(self) -> str:
        """The plan's maps and their rule (``maps [160, 878] (worst)``), or its district."""
        if self.seeded:
            return f"maps {list(self.maps)} ({self.map_rule})"
        names = ", ".join(self.place(m) for m in self.maps)
        return names + (f" ({self.map_rule})" if len(self.maps) > 1 else "")

    @property
    def confidence(self) -> float:
        """The confidence on each load's answer."""
        return self.sla.confidence

    @property
    def level(self) -> float:
        """The confidence of a test's final look (every interval shown is at most this
        wide)."""
        sp = self.spending or Spending(self.sla.confidence, len(self.n_values))
        return sp.final

    @property
    def evaluations(self) -> int:
        """Cells evaluated."""
        return sum(len(ld.cells) for ld in self.loads)

    @property
    def grid_size(self) -> int:
        """Cells in the whole grid."""
        return len(self.n_values) * len(self.loads)

    @property
    def monotone(self) -> bool:
        """No decided cells contradict monotonicity in N."""
        return not any(ld.contradictions for ld in self.loads)

    def label(self, load: Load) -> str:
        """The load's label with the plan's axes."""
        return load.label(self.mm1_axis, self.cars_axis, self.flows_axis)

    def limits(self) -> dict[int | tuple[int, float], float]:
        """The cost limit per map (per map and flow with a flow axis), from the references'
        longest runs (NaN: no cost form)."""
        out = {}
        keys = ([(m, f) for m in self.maps for f in sorted({ld.load.flow for ld in self.loads})]
                if self.flows_axis else self.maps)
        for m in keys:
            vals = []
            for kind, v in self.sla.cost_forms:
                mpc = self.mpc_reference.get(m)
                rich = self.rich_reference.get(m)
                if kind == "cost":
                    vals.append(v)
                elif kind == "relative":
                    vals.append(v * mpc.estimate if mpc else math.nan)
                else:
                    vals.append((1 - v) * mpc.estimate + v * rich.estimate if mpc and rich
                                else math.nan)
            out[m] = min(vals) if vals else math.nan
        return out

    def pairing(self) -> dict[str, float]:
        """The evaluated cells' correlation of E-MPC and MPC on common seeds and the
        variance the pairing saved: medians, smallest and largest (NaN: no relative form)."""
        cells = [c.verdict for ld in self.loads for c in ld.cells]
        out = {}
        for key in ("correlation", "variance_saved"):
            vals = [getattr(v, key) for v in cells if not math.isnan(getattr(v, key))]
            vals.sort()
            out[key] = {"median": vals[len(vals) // 2] if vals else math.nan,
                        "min": vals[0] if vals else math.nan,
                        "max": vals[-1] if vals else math.nan}
        return out

    def spent(self) -> str:
        """``1234 E-MPC, 4000 MPC and 300 MPC(c = 1000) episodes``."""
        rich = (f" and {self.rich_episodes} MPC(c = {self.sla.reference_c})"
                if self.rich_episodes else "")
        return f"{self.episodes} E-MPC, {self.mpc_episodes} MPC{rich} episodes"

    def header(self) -> str:
        """What was asked and how it was decided, in three lines."""
        s = self.schedule
        lim = ", ".join(f"{self.reference_name(m)}: {_f(v, '.1f')}"
                        for m, v in self.limits().items())
        tol = "; ".join(f"{self.reference_name(m)}: " + ", ".join(
            f"{k} +-{v:.1f}" for k, v in t.items()) for m, t in self.tolerances.items() if t)
        sp = f"; {self.spending.describe()}" if self.spending else ""
        return (f"SLA: {self.sla.describe()}\n"
                f"cost limit {lim}" + (f"; tolerance {tol}" if tol else "") + "\n"
                f"{self.where()}; N in {list(self.n_values)}; replications {s.describe()}"
                f"{sp}; search {self.strategy}; {self.evaluations}/{self.grid_size} cells; "
                f"{self.spent()}")

    def table(self) -> str:
        """The answers and their evidence as fixed-width text."""
        conf = f"{self.confidence:.0%}"
        out = [self.header(), "",
               f"{'load':<22} {'sojourn ms':>10} {'cells':>6}  {'N*':>4}  "
               f"{'interval (' + conf + ')':>16}  status"]
        for ld in self.loads:
            ans = "-" if ld.answer is None else str(ld.answer)
            note = ""
            if ld.contradictions:
                note = "; contradicts monotonicity: " + ", ".join(
                    f"feasible at N={a} but infeasible at N={b}" for a, b in ld.contradictions)
            w = ld.load.sojourn_ms
            wt = "-" if ld.load.lam <= 0 else "unstable" if math.isinf(w) else f"{w:.2f}"
            out.append(f"{self.label(ld.load):<22} {wt:>10} "
                       f"{f'{len(ld.cells)}/{ld.grid_size}':>6}  {ans:>4}  "
                       f"{ld.interval(self.n_values):>16}  {ld.status}{note}")
        out += ["", f"{'load':<22} {'N':>4} {'#':>2} {'reps':>5} {'bound':>6} "
                f"{'E-MPC cost [CI]':>26} {'limit':>8} {'margin [CI]':>24} {'rho':>5} "
                f"{'PoF [CI]':>18}  decision"]
        for ld in self.loads:
            for c in ld.cells:
                v = c.verdict
                co, p, mg = v.cost, v.pof, v.margin
                marg = "-" if mg is None else \
                    f"{mg.estimate:+7.1f} [{mg.low:+7.1f},{mg.high:+7.1f}]"
                out.append(f"{self.label(ld.load):<22} {c.n_servers:>4} {c.order:>2} "
                           f"{c.replications:>5} {_f(v.bound, 'd'):>6} "
                           f"{_f(co.estimate, '8.1f'):>8} [{_f(co.low, '7.1f'):>7},"
                           f"{_f(co.high, '7.1f'):>7}] {_f(v.limit, '8.1f'):>8} {marg:>24} "
                           f"{_f(v.correlation, '5.2f'):>5} {_f(p.estimate, '5.2f'):>5} "
                           f"[{p.low:.2f}, {p.high:.2f}]  {v.decision}"
                           + ("" if v.decision == FEASIBLE else f": {v.why}"))
        return "\n".join(out)

    def to_frame(self) -> pd.DataFrame:
        """Every evaluated cell as a tidy table, one row per (load, N): the load (``label``,
        ``lambda``, ``mu``, ``agents``, ``flow_per_min``, ``sojourn_ms``), ``n_servers``,
        its place in the search (``order``), ``replications`` per map, the ``decision``
        and ``why``, the cost ``limit``, E-MPC's cost and PoF with their interval bounds (``cost``,
        ``cost_low``, ``cost_high``, ``pof``, ...), the cost constraint's ``margin``
        (``margin_low``, ``margin_high``), the cell's ``bound``, the ``correlation`` of
        E-MPC and MPC on common seeds, and the load's ``answer`` (N*), ``answer_low``,
        ``answer_high`` and ``status`` (``is_answer`` marks N*'s cell)."""
        import pandas as pd

        rows = []
        for ld in self.loads:
            for c in ld.cells:
                v = c.verdict
                rows.append({"label": self.label(ld.load), "lambda": ld.load.lam,
                             "mu": ld.load.mu, "agents": ld.load.agents,
                             "flow_per_min": ld.load.flow,
                             "sojourn_ms": ld.load.sojourn_ms, "n_servers": c.n_servers,
                             "order": c.order, "replications": c.replications,
                             "decision": v.decision, "why": v.why, "limit": v.limit,
                             "cost": v.cost.estimate, "cost_low": v.cost.low,
                             "cost_high": v.cost.high, "pof": v.pof.estimate,
                             "pof_low": v.pof.low, "pof_high": v.pof.high,
                             "margin": math.nan if v.margin is None else v.margin.estimate,
                             "margin_low": math.nan if v.margin is None else v.margin.low,
                             "margin_high": math.nan if v.margin is None else v.margin.high,
                             "bound": v.bound, "correlation": v.correlation,
                             "answer": ld.answer, "answer_low": ld.answer_low,
                             "answer_high": ld.answer_high, "status": ld.status,
                             "is_answer": ld.answer == c.n_servers})
        return pd.DataFrame(rows, columns=["label", "lambda", "mu", "agents", "flow_per_min",
                                           "sojourn_ms",
                                           "n_servers", "order", "replications", "decision",
                                           "why", "limit", "cost", "cost_low", "cost_high",
                                           "pof", "pof_low", "pof_high", "margin",
                                           "margin_low", "margin_high", "bound",
                                           "correlation", "answer", "answer_low",
                                           "answer_high", "status", "is_answer"])

    def as_json(self) -> dict[str, Any]:
        """One JSON document: the SLA, the schedule, what was spent and every load."""
        s = self.schedule
        sla = dataclasses.asdict(self.sla)
        sla["tolerance"] = self.sla.tolerance.describe()
        sla["pof_tolerance"] = self.sla.pof_tolerance.describe()
        sp = self.spending
        return {"scenario": self.scenario_name, "seed": self.seed, "sla": sla,
                "confidence": self.confidence, "maps": list(self.maps),
                "places": {str(m): self.place(m) for m in self.maps},
                "map_rule": self.map_rule, "n_values": list(self.n_values),
                "strategy": self.strategy,
                "replications": {"start": s.start,
                                 "batch": s.batch if s.batch else "doubling",
                                 "max": s.cap, "final_look_confidence": self.level,
                                 "first_look_confidence": sp.early(0) if sp else None,
                                 "alpha_per_test": sp.alpha_test if sp else None},
                "cost_limits": {self._key(m): v for m, v in self.limits().items()},
                "tolerances": {self._key(m): t for m, t in self.tolerances.items()},
                "mpc_reference": {self._key(m): _iv(v)
                                  for m, v in self.mpc_reference.items()},
                "rich_reference": {self._key(m): _iv(v)
                                   for m, v in self.rich_reference.items()},
                "mpc_ratio": self.mpc_ratio, "pairing": self.pairing(),
                "episodes": {"empc": self.episodes, "mpc": self.mpc_episodes,
                             "rich": self.rich_episodes},
                "monotone": self.monotone, **self.extra,
                "loads": [ld.as_json(self.mm1_axis, self.cars_axis, self.confidence,
                                     self.flows_axis)
                          for ld in self.loads]}
