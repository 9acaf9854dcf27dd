"""Paired MPC / E-MPC comparisons over a scenario's cells (serial runner).

Both controllers run on the same replication seeds, so the agent's local samples are common
random numbers and the per-seed difference isolates the edge's contribution. Standard MPC
does not depend on the network section, so its episodes are computed once per
(non-network scenario, seed) and shared by every cell that differs only in the network.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from emcsim.config import Scenario
from emcsim.experiments.stats import Interval, mean_ci, paired_difference, wilson
from emcsim.sim.episode import mpc_equivalence_key, run_episode
from emcsim.sim.result import EpisodeResult

__all__ = ["PairedCell", "run_paired", "paired_table", "paired_json"]


@dataclass(frozen=True)
class PairedCell:
    """One cell: its overrides and the episodes of each controller (seed order)."""

    label: str
    overrides: dict[str, Any]
    results: dict[str, list[EpisodeResult]] = field(default_factory=dict)

    def cost(self, controller: str) -> Interval:
        """Mean cost-to-go of valid episodes with a 95% t-interval."""
        return mean_ci([r.cost_to_go for r in self.results.get(controller, []) if r.valid])

    def pof(self, controller: str) -> Interval:
        """Probability of failure with a 95% Wilson interval."""
        rs = self.results.get(controller, [])
        return wilson(sum(not r.valid for r in rs), len(rs))

    def paired(self, a: str = "empc", b: str = "mpc") -> Interval:
        """Mean of ``a - b`` cost-to-go over seeds where both are valid (95% t-interval)."""
        pairs = [(x.cost_to_go, y.cost_to_go)
                 for x, y in zip(self.results.get(a, []), self.results.get(b, []), strict=False)
                 if x.valid and y.valid]
        if not pairs:
            return mean_ci([])
        xa, xb = np.array(pairs).T
        return paired_difference(xa, xb)

    def reduction(self) -> float:
        """Paired cost reduction of E-MPC relative to MPC's mean over the same pairs."""
        d = self.paired()
        pairs = [y.cost_to_go for x, y in zip(self.results.get("empc", []),
                                              self.results.get("mpc", []), strict=False)
                 if x.valid and y.valid]
        return -d.estimate / float(np.mean(pairs)) if pairs else float("nan")


def _label(overrides: dict[str, Any]) -> str:
    return ", ".join(f"{k.split('.')[-1]}={v}" for k, v in overrides.items()) or "base"


def _mpc_key(sc: Scenario, seed: int) -> tuple[str, int]:
    return mpc_equivalence_key(sc), seed


def run_paired(scenario: Scenario, seeds: range, controllers: tuple[str, ...] = ("mpc", "empc"),
               progress: Callable[[int, int], None] | None = None) -> list[PairedCell]:
    """Run every cell of ``scenario`` for every controller on ``seeds``."""
    from emcsim.sim.episode import prepare_histories

    prepare_histories(scenario)
    cells = scenario.cells()
    cache: dict[tuple[str, int], EpisodeResult] = {}
    out = []
    for n, (ov, sc) in enumerate(cells):
        res: dict[str, list[EpisodeResult]] = {}
        for ctrl in controllers:
            rs = []
            for s in seeds:
                if ctrl == "mpc":
                    key = _mpc_key(sc, s)
                    if key not in cache:
                        cache[key] = run_episode(sc, s, controller="mpc")
                    r = cache[key]
                    if r.scenario_hash != sc.content_hash:
                        r = dataclasses.replace(r, scenario_hash=sc.content_hash)
                    rs.append(r)
                else:
                    rs.append(run_episode(sc, s, controller=ctrl))
            res[ctrl] = rs
        out.append(PairedCell(_label(ov), ov, res))
        if progress is not None:
            progress(n + 1, len(cells))
    return out


def paired_table(cells: list[PairedCell]) -> str:
    """A fixed-width table: per cell MPC and E-MPC cost with CIs, PoF, paired difference."""
    w = max([len(c.label) for c in cells] + [4])
    head = (f"{'cell':<{w}} | {'MPC cost [95% CI]':>24} {'PoF':>5} | "
            f"{'E-MPC cost [95% CI]':>24} {'PoF':>5} | {'E-MPC - MPC [95% CI]':>27} "
            f"{'reduction':>9}")
    rows = [head, "-" * len(head)]

    def iv(i: Interval) -> str:
        return f"{i.estimate:>8.1f} [{i.low:>6.1f},{i.high:>7.1f}]"

    for c in cells:
        d = c.paired()
        rows.append(f"{c.label:<{w}} | {iv(c.cost('mpc'))} {c.pof('mpc').estimate:>5.2f} | "
                    f"{iv(c.cost('empc'))} {c.pof('empc').estimate:>5.2f} | "
                    f"{d.estimate:>8.1f} [{d.low:>7.1f},{d.high:>8.1f}] "
                    f"{c.reduction():>9.1%}")
    return "\n".join(rows)


def paired_json(scenario: Scenario, cells: list[PairedCell]) -> dict[str, Any]:
    """Cells with their aggregates and every episode record, for ``--json``."""
    out = []
    for c in cells:
        agg: dict[str, Any] = {}
        for ctrl in c.results:
            agg[ctrl] = {"cost_to_go": c.cost(ctrl).as_dict(),
                         "failure_rate": c.pof(ctrl).as_dict()}
        if "mpc" in c.results and "empc" in c.results:
            agg["paired_empc_minus_mpc"] = c.paired().as_dict()
            agg["reduction"] = c.reduction()
        out.append({"cell": c.overrides, "aggregate": agg,
                    "episodes": {k: [r.record() for r in v] for k, v in c.results.items()}})
    return {"scenario": scenario.name, "scenario_hash": scenario.content_hash, "cells": out}
