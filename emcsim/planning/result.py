"""What a capacity plan answers (:func:`emcsim.planning.search.plan_capacity`): per load,
the fewest servers that meet the SLA, its status and the evidence of every evaluated cell,
as text (:meth:`PlanResult.table`) and JSON (:meth:`PlanResult.as_json`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from emcsim.experiments.stats import Interval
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
    """One load of a plan: an M/M/1 background pair and a number of explicit cars."""

    lam: float
    mu: float
    agents: int = 1

    @property
    def sojourn_ms(self) -> float:
        """The background's M/M/1 mean sojourn, ms (0 without background)."""
        return sojourn_ms((self.lam, self.mu))

    def overrides(self) -> dict[str, Any]:
        """The scenario values of this load."""
        return {"network.load_lambda": self.lam, "network.load_mu": self.mu,
                "network.agents": self.agents}

    def label(self, mm1: bool = True, cars: bool = False) -> str:
        """``(lambda, mu)``, ``K=...`` or both."""
        parts = ([f"({self.lam:g}, {self.mu:g})"] if mm1 else []) + \
            ([f"K={self.agents}"] if cars else [])
        return " ".join(parts) or "scenario load"

    def as_dict(self) -> dict[str, Any]:
        """Plain values for JSON."""
        return {"lambda": self.lam, "mu": self.mu, "agents": self.agents,
                "sojourn_ms": None if math.isinf(self.sojourn_ms) else self.sojourn_ms}

    def sort_key(self) -> tuple[int, float]:
        """Fewer cars first, then the shorter sojourn (unstable last)."""
        return self.agents, self.sojourn_ms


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
        """``"feasible"``, ``"infeasible"`` or ``"undecided"``."""
        return self.verdict.decision

    def as_json(self) -> dict[str, Any]:
        """The cell as in ``emcsim plan --json``."""
        v = self.verdict
        return {"n_servers": self.n_servers, "replications": self.replications,
                "decision": v.decision, "why": v.why, "limit": v.limit,
                "cost": _iv(v.cost), "pof": _iv(v.pof), "order": self.order,
                "maps": [{"map_id": m.map_id, "replications": m.replications,
                          "decision": m.verdict.decision, "limit": m.verdict.limit,
                          "cost": _iv(m.verdict.cost), "pof": _iv(m.verdict.pof)}
                         for m in self.maps]}


def _iv(iv: Interval) -> dict[str, Any]:
    return {"estimate": iv.estimate, "low": iv.low, "high": iv.high, "n": iv.n}


@dataclass(frozen=True)
class LoadAnswer:
    """One load: its answer and status, the contradictions of monotonicity among its
    decided cells (``(feasible N, larger infeasible N)``), and its evaluated cells in
    order of N."""

    load: Load
    answer: int | None
    status: str
    contradictions: tuple[tuple[int, int], ...]
    cells: tuple[CellPlan, ...]
    grid_size: int

    def as_json(self, mm1: bool, cars: bool) -> dict[str, Any]:
        """The load as in ``emcsim plan --json``."""
        return {"load": self.load.as_dict(), "label": self.load.label(mm1, cars),
                "answer": self.answer, "status": self.status,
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
    mpc_reference: dict[int, Interval]
    mm1_axis: bool = True
    cars_axis: bool = False
    scenario_name: str = ""
    seed: int = 0
    extra: dict[str, Any] = field(default_factory=dict)
    #: each map's name as a reader knows it (``WorldConfig.place``: ``map 160``, a
    #: district's file and route); ``map <id>`` when absent
    places: dict[int, str] = field(default_factory=dict)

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
    def level(self) -> float:
        """The per-look confidence of every interval."""
        return self.schedule.level(self.sla.confidence)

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
        return load.label(self.mm1_axis, self.cars_axis)

    def limits(self) -> dict[int, float]:
        """The absolute cost limit per map."""
        out = {}
        for m in self.maps:
            vals = [self.sla.max_cost] if self.sla.max_cost is not None else []
            if self.sla.relative_cost is not None:
                vals.append(self.sla.relative_cost * self.mpc_reference[m].estimate)
            out[m] = min(vals)
        return out

    def header(self) -> str:
        """What was asked and how it was decided, in two lines."""
        s = self.schedule
        lim = ", ".join(f"{self.place(m)}: {v:.1f}" for m, v in self.limits().items())
        return (f"SLA: {self.sla.describe()}; cost limit {lim}\n"
                f"{self.where()}; N in {list(self.n_values)}; "
                f"replications {s.describe()} ({s.looks} looks at {self.level:.4f} each); "
                f"search {self.strategy}; "
                f"{self.evaluations}/{self.grid_size} cells; {self.episodes} E-MPC and "
                f"{self.mpc_episodes} MPC episodes")

    def table(self) -> str:
        """The answers and their evidence as fixed-width text."""
        out = [self.header(), "",
               f"{'load':<22} {'sojourn ms':>10} {'cells':>6}  {'answer':>6}  status"]
        for ld in self.loads:
            ans = "-" if ld.answer is None else str(ld.answer)
            note = ""
            if ld.contradictions:
                note = "; contradicts monotonicity: " + ", ".join(
                    f"feasible at N={a} but infeasible at N={b}" for a, b in ld.contradictions)
            w = ld.load.sojourn_ms
            out.append(f"{self.label(ld.load):<22} {w:>10.2f} "
                       f"{f'{len(ld.cells)}/{ld.grid_size}':>6}  {ans:>6}  {ld.status}{note}")
        out += ["", f"{'load':<22} {'N':>4} {'#':>2} {'reps':>5} {'E-MPC cost [CI]':>26} "
                f"{'limit':>8} {'PoF [CI]':>18}  decision"]
        for ld in self.loads:
            for c in ld.cells:
                v = c.verdict
                co, p = v.cost, v.pof
                out.append(f"{self.label(ld.load):<22} {c.n_servers:>4} {c.order:>2} "
                           f"{c.replications:>5} {co.estimate:>8.1f} [{co.low:>7.1f},"
                           f"{co.high:>7.1f}] {v.limit:>8.1f} {p.estimate:>5.2f} "
                           f"[{p.low:.2f}, {p.high:.2f}]  {v.decision}"
                           + ("" if v.decision == FEASIBLE else f": {v.why}"))
        return "\n".join(out)

    def to_frame(self) -> pd.DataFrame:
        """Every evaluated cell as a tidy table, one row per (load, N): the load (``label``,
        ``lambda``, ``mu``, ``agents``, ``sojourn_ms``), ``n_servers``, its place in the
        search (``order``), ``replications`` per map, the ``decision`` and ``why``, the
        cost ``limit``, E-MPC's cost and PoF with their interval bounds (``cost``,
        ``cost_low``, ``cost_high``, ``pof``, ...), and the load's ``answer`` and
        ``status`` (``is_answer`` marks the answer's cell)."""
        import pandas as pd

        rows = []
        for ld in self.loads:
            for c in ld.cells:
                v = c.verdict
                rows.append({"label": self.label(ld.load), "lambda": ld.load.lam,
                             "mu": ld.load.mu, "agents": ld.load.agents,
                             "sojourn_ms": ld.load.sojourn_ms, "n_servers": c.n_servers,
                             "order": c.order, "replications": c.replications,
                             "decision": v.decision, "why": v.why, "limit": v.limit,
                             "cost": v.cost.estimate, "cost_low": v.cost.low,
                             "cost_high": v.cost.high, "pof": v.pof.estimate,
                             "pof_low": v.pof.low, "pof_high": v.pof.high,
                             "answer": ld.answer, "status": ld.status,
                             "is_answer": ld.answer == c.n_servers})
        return pd.DataFrame(rows, columns=["label", "lambda", "mu", "agents", "sojourn_ms",
                                           "n_servers", "order", "replications", "decision",
                                           "why", "limit", "cost", "cost_low", "cost_high",
                                           "pof", "pof_low", "pof_high", "answer", "status",
                                           "is_answer"])

    def as_json(self) -> dict[str, Any]:
        """One JSON document: the SLA, the schedule, what was spent and every load."""
        s = self.schedule
        return {"scenario": self.scenario_name, "seed": self.seed,
                "sla": dataclasses.asdict(self.sla), "maps": list(self.maps),
                "places": {str(m): self.place(m) for m in self.maps},
                "map_rule": self.map_rule, "n_values": list(self.n_values),
                "strategy": self.strategy,
                "replications": {"start": s.start,
                                 "batch": s.batch if s.batch else "doubling",
                                 "max": s.cap, "looks": s.looks,
                                 "per_look_confidence": self.level},
                "cost_limits": {str(m): v for m, v in self.limits().items()},
                "mpc_reference": {str(m): _iv(v) for m, v in self.mpc_reference.items()},
                "episodes": {"empc": self.episodes, "mpc": self.mpc_episodes},
                "monotone": self.monotone, **self.extra,
                "loads": [ld.as_json(self.mm1_axis, self.cars_axis) for ld in self.loads]}
