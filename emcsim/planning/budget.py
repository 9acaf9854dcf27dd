"""A plan's budget before it runs (``emcsim plan --dry-run``): the cells it could
evaluate, its worst-case and smallest episode counts, and their wall time from one
measured episode per distinct world (:mod:`emcsim.experiments.budget`).

- **cells**: every load x candidate N x map (the search visits a few per load, but which
  ones depends on the decisions);
- **worst case**: every such cell to the hard cap (``--max-replications``, or the cap
  that ``--max-episodes`` allows), plus standard MPC on ``mpc_ratio`` times the cap's
  seeds and the rich reference on the cap's seeds, per map; without a cap a cell stops by
  its own bound, which its first stage fixes, so there is no worst case before it runs;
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
    """Price ``spec`` (module docstring); runs one episode per controller and map."""
    g, sla, s = spec.grid, spec.sla, spec.schedule
    ratio = spec.mpc_ratio if sla.needs_mpc else 0
    gain = sla.relative_gain is not None
    nl, k, nm = len(g.loads), len(g.ns), len(g.maps)
    samples = []
    for m in range(nm):  # one E-MPC episode at the middle load and N
        sc = g.scenario(m, nl // 2, k // 2)
        ctrls = ["empc"] + (["mpc"] if ratio else [])
        samples.append((g.base.world.place(g.maps[m]), sc, ctrls))
    timed = time_worlds(samples)
    if gain:
        rich = time_worlds([(f"{lab} (MPC, c = {sla.reference_c})",
                             g.rich_scenario(m, sla.reference_c), ["mpc"])
                            for m, (lab, _, _) in enumerate(samples)])
        for m, r in enumerate(rich):
            timed[m].episode_s["rich"] = r.episode_s["mpc"]

    def counts(cap: int, cells_per_map: int) -> list[tuple[int, str, int]]:
        out = []
        for m in range(nm):
            out.append((m, "empc", cells_per_map * cap))
            if ratio:
                out.append((m, "mpc", ratio * cap))
            if gain:
                out.append((m, "rich", cap))
        return out

    smallest = counts(s.start, nl)
    worst = None if s.cap is None else counts(s.cap, nl * k)
    return PlanBudget(nl * k * nm, spec.worst_case, sum(n for _, _, n in smallest), timed,
                      math.inf if worst is None else estimate_s(worst, timed, workers),
                      estimate_s(smallest, timed, workers), s.cap)
