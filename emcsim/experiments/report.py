"""A small study: episodes of one scenario with their aggregate and CIs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from emcsim.config import Scenario
from emcsim.experiments.stats import Interval, mean_ci, wilson
from emcsim.sim.episode import run_episode
from emcsim.sim.result import EpisodeResult

__all__ = ["Report", "run_report", "aggregate"]


def aggregate(results: list[EpisodeResult], confidence: float = 0.95) -> dict[str, Interval]:
    """Mean cost-to-go over valid episodes (t-interval) and failure rate (Wilson)."""
    valid = [r.cost_to_go for r in results if r.valid]
    fails = sum(not r.valid for r in results)
    return {"cost_to_go": mean_ci(valid, confidence),
            "failure_rate": wilson(fails, len(results), confidence)}


@dataclass(frozen=True)
class Report:
    """Episodes of one controller and their aggregate."""

    scenario: Scenario
    results: list[EpisodeResult]

    def as_json(self) -> dict[str, Any]:
        """One object per episode plus the aggregate."""
        agg = aggregate(self.results)
        return {"scenario": self.scenario.name, "scenario_hash": self.scenario.content_hash,
                "episodes": [r.record() for r in self.results],
                "aggregate": {k: v.as_dict() for k, v in agg.items()}}

    def table(self) -> str:
        """A fixed-width table, one row per episode, and the aggregate."""
        head = (f"{'seed':>6} {'ctrl':>5} {'reason':>9} {'ticks':>6} {'cost_to_go':>11} "
                f"{'blind':>6} {'min_clear':>9}")
        rows = [head, "-" * len(head)]
        for r in self.results:
            rows.append(f"{r.seed:>6} {r.controller:>5} {r.reason:>9} {r.ticks:>6} "
                        f"{r.cost_to_go:>11.1f} {r.blind_spot_ticks:>6} {r.min_clearance:>9.4f}")
        agg = aggregate(self.results)
        c, f = agg["cost_to_go"], agg["failure_rate"]
        rows.append("-" * len(head))
        rows.append(f"cost-to-go (valid, n={c.n}): {c.estimate:.1f}  95% CI "
                    f"[{c.low:.1f}, {c.high:.1f}]")
        rows.append(f"failure rate: {f.estimate:.3f}  95% Wilson [{f.low:.3f}, {f.high:.3f}] "
                    f"({sum(not r.valid for r in self.results)}/{len(self.results)})")
        return "\n".join(rows)


def run_report(scenario: Scenario, seed: int, episodes: int, controller: str = "mpc") -> Report:
    """Run ``episodes`` episodes of one controller with seeds ``seed, seed+1, ...``."""
    res = [run_episode(scenario, s, controller=controller) for s in range(seed, seed + episodes)]
    return Report(scenario, res)


