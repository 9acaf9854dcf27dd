"""A small study: episodes of one scenario with their aggregate and CIs."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from emcsim.config import Scenario
from emcsim.experiments.stats import Interval, mean_ci, wilson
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
        """A text table (pandas), one row per episode, and the aggregate."""
        import pandas as pd

        df = pd.DataFrame([{"seed": r.seed, "ctrl": r.controller, "reason": r.reason,
                            "ticks": r.ticks, "cost_to_go": f"{r.cost_to_go:.1f}",
                            "blind": r.blind_spot_ticks,
                            "min_clear": f"{r.min_clearance:.4f}"} for r in self.results],
                          columns=["seed", "ctrl", "reason", "ticks", "cost_to_go", "blind",
                                   "min_clear"])
        body = df.to_string(index=False)
        rule = "-" * max(len(line) for line in body.splitlines())
        rows = [body, rule]
        agg = aggregate(self.results)
        c, f = agg["cost_to_go"], agg["failure_rate"]
        rows.append(f"cost-to-go (valid, n={c.n}): {c.estimate:.1f}  95% CI "
                    f"[{c.low:.1f}, {c.high:.1f}]")
        rows.append(f"failure rate: {f.estimate:.3f}  95% Wilson [{f.low:.3f}, {f.high:.3f}] "
                    f"({sum(not r.valid for r in self.results)}/{len(self.results)})")
        return "\n".join(rows)


def run_report(scenario: Scenario, seed: int, episodes: int, controller: str = "mpc",
               progress: Callable[[int, int], None] | None = None, *,
               workers: int = 0) -> Report:
    """Run ``episodes`` episodes of one controller with seeds ``seed, seed+1, ...``.

    ``progress(done, episodes)`` is called before the first episode and after each one;
    ``workers`` worker processes run them (``0``: this process; the same records on any
    number).
    """
    from emcsim.experiments.episodes import run_episodes

    jobs = [(scenario, s, controller) for s in range(seed, seed + episodes)]
    return Report(scenario, run_episodes(jobs, workers, progress))
