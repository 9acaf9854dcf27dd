"""A plan's budget before it runs (``emcsim plan --dry-run``): the cells it could
evaluate, its worst-case and smallest episode counts, and their wall time from one
measured episode per distinct world (:mod:`emcsim.experiments.budget`): per map, and per
map and flow when the plan has a flow axis (a flow's cars are its episode's cost).

- **cells**: every load x candidate N x map (the search visits a few per load, but which
  ones depends on the decisions);
- **worst case**: every such cell to the hard cap (``--max-replications``, or the cap
  that ``--max-episodes`` allows), plus standard MPC on ``mpc_ratio`` times the cap's
  seeds and the rich reference on the cap's seeds, per map (and flow); without a cap a
  cell stops by its own bound, which its first stage fixes, so there is no worst case
  before it runs;
- **smallest**: the references' first stage and the largest candidate's first stage at
  every load (what the plan runs before its first decision).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from emcsim.experiments.budget import WorldTiming, estimate_s, minutes, time_worlds
from emcsim.planning.search import PlanSpec

__all__ = ["PlanBudget", "plan_budget"]


@dataclass(frozen=True)
class PlanBudget:
    """What a plan could cost (module docstring)."""

    cells: int
    worst_episodes: int | None
    smallest_episodes: int
    worlds: list[WorldTiming]
    worst_s: float
    smallest_s: float
    cap: int | None

    def lines(self, workers: int) -> list[str]:
        """The dry run's printout."""
        w = max(workers, 1)
        worst = ("no worst case before the first stages (each cell's bound comes from "
                 "its own first stage; give --max-replications or --max-episodes for one)"
                 if self.worst_episodes is None else
                 f"worst case {self.worst_episodes} episodes (every cell to "
                 f"{self.cap} replications, and the references): {minutes(self.worst_s)}")
        out = [f"{self.cells} cells could be evaluated",
               f"smallest {self.smallest_episodes} episodes (the references' and the "
               f"largest N's first stages): {minutes(self.smallest_s)}",
               worst,
               f"{len(self.worlds)} distinct world{'s' * (len(self.worlds) != 1)}, one "
               "measured episode each:"]
        for t in self.worlds:
            out.append(f"  {t.label}: world {t.world_s:.2f} s, " + ", ".join(
                f"{c} {s:.3f} s" for c, s in t.episode_s.items()))
        out.append(f"times with {w} worker{'s' * (w != 1)}; nothing stored (dry run)")
        return out

    def as_json(self) -> dict:
        """For ``--dry-run --json``."""
        return {"cells": self.cells, "worst_case_episodes": self.worst_episodes,
                "smallest_episodes": self.smallest_episodes, "cap": self.cap,
                "worst_case_s": None if not math.isfinite(self.worst_s) else self.worst_s,
                "smallest_s": self.smallest_s,
                "worlds": [{"world": t.label, "world_s": t.world_s,
                            "episode_s": t.episode_s} for t in self.worlds]}


def plan_budget(spec: PlanSpec, workers: int) -> PlanBudget:
    """Price ``spec`` (module docstring); runs one episode per controller and map (and
    flow, with a flow axis: a flow's episodes cost more the more cars it brings)."""
    g, sla, s = spec.grid, spec.sla, spec.schedule
    ratio = spec.mpc_ratio if sla.needs_mpc else 0
    gain = sla.relative_gain is not None
    k = len(g.ns)
    groups = g.groups()
    members = [[j for j in range(len(g.loads)) if g.fleet(j) == f]
               for f in range(len(g.flows))]
    samples = []
    for m, f in groups:  # one E-MPC episode at the middle load of the fleet and N
        j = members[f][len(members[f]) // 2]
        sc = g.scenario(m, j, k // 2)
        place = g.base.world.place(g.maps[m])
        label = f"{place}, {g.flows[f]:g} cars/min" if g.flow_axis else place
        ctrls = ["empc"] + (["mpc"] if ratio else [])
        samples.append((label, sc, ctrls))
    timed = time_worlds(samples)
    if gain:
        rich = time_worlds([(f"{lab} (MPC, c = {sla.reference_c})",
                             g.rich_scenario(grp, sla.reference_c), ["mpc"])
                            for grp, (lab, _, _) in enumerate(samples)])
        for grp, r in enumerate(rich):
            timed[grp].episode_s["rich"] = r.episode_s["mpc"]

    def counts(cap: int, cells_per_load: int) -> list[tuple[int, str, int]]:
        out = []
        for grp, (_, f) in enumerate(groups):
            out.append((grp, "empc", len(members[f]) * cells_per_load * cap))
            if ratio:
                out.append((grp, "mpc", ratio * cap))
            if gain:
                out.append((grp, "rich", cap))
        return out

    smallest = counts(s.start, 1)
    worst = None if s.cap is None else counts(s.cap, k)
    return PlanBudget(len(g.loads) * k * len(g.maps), spec.worst_case,
                      sum(n for _, _, n in smallest), timed,
                      math.inf if worst is None else estimate_s(worst, timed, workers),
                      estimate_s(smallest, timed, workers), s.cap)
