"""The quick study behind ``emcsim study``: MPC against E-MPC on paired seeds.

For each edge capacity ``c`` (one server, ideal link, paper scenario 1) the same seeds are
run with both controllers; the table gives the mean cost-to-go of valid episodes with 95%
t-intervals, the failure rate with Wilson intervals, and the paired difference
E-MPC - MPC over seeds where both are valid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure

from emcsim.config import Scenario
from emcsim.experiments.stats import Interval, mean_ci, paired_difference, wilson
from emcsim.sim.episode import run_episode
from emcsim.sim.result import EpisodeResult

__all__ = ["StudyRow", "run_study", "study_table", "study_figure"]


@dataclass(frozen=True)
class StudyRow:
    """One capacity level of the study."""

    capacity: int
    mpc: list[EpisodeResult]
    empc: list[EpisodeResult]

    def cost(self, which: str) -> Interval:
        """Mean cost-to-go of valid episodes of ``which`` ('mpc' or 'empc')."""
        return mean_ci([r.cost_to_go for r in getattr(self, which) if r.valid])

    def pof(self, which: str) -> Interval:
        """Failure rate of ``which`` with a Wilson interval."""
        rs = getattr(self, which)
        return wilson(sum(not r.valid for r in rs), len(rs))

    def paired(self) -> Interval:
        """E-MPC - MPC cost-to-go over seeds where both are valid."""
        pairs = [(e.cost_to_go, m.cost_to_go) for e, m in zip(self.empc, self.mpc, strict=True)
                 if e.valid and m.valid]
        if not pairs:
            return mean_ci([])
        a, b = np.array(pairs).T
        return paired_difference(a, b)


def run_study(base: Scenario, capacities: tuple[int, ...], seeds: range) -> list[StudyRow]:
    """Run MPC and E-MPC on the same seeds for each capacity."""
    mpc = [run_episode(base, s) for s in seeds]
    rows = []
    for c in capacities:
        sc = base.with_overrides({"network.n_servers": 1, "network.capacities": [c],
                                  "network.latency": 0})
        rows.append(StudyRow(c, mpc, [run_episode(sc, s, controller="empc") for s in seeds]))
    return rows


def study_table(rows: list[StudyRow]) -> str:
    """The study as a text table."""
    head = (f"{'c_edge':>6} | {'MPC cost [95% CI]':>24} {'PoF':>6} | {'E-MPC cost [95% CI]':>24} "
            f"{'PoF':>6} | {'paired diff [95% CI]':>26} {'reduction':>9}")
    out = [head, "-" * len(head)]
    for r in rows:
        m, e, d = r.cost("mpc"), r.cost("empc"), r.paired()
        red = -d.estimate / m.estimate if m.n and d.n else float("nan")
        out.append(f"{r.capacity:>6} | {m.estimate:>8.1f} [{m.low:>6.1f},{m.high:>7.1f}] "
                   f"{r.pof('mpc').estimate:>6.2f} | {e.estimate:>8.1f} [{e.low:>6.1f},"
                   f"{e.high:>7.1f}] {r.pof('empc').estimate:>6.2f} | {d.estimate:>8.1f} "
                   f"[{d.low:>7.1f},{d.high:>7.1f}] {red:>9.1%}")
    return "\n".join(out)


def study_figure(rows: list[StudyRow]) -> Figure:
    """Bar chart of mean cost-to-go with 95% CIs (MPC first, then E-MPC per capacity)."""
    fig = Figure(figsize=(7, 4))
    ax = fig.add_subplot()
    labels = ["MPC"] + [f"E-MPC c={r.capacity}" for r in rows]
    ivs = [rows[0].cost("mpc")] + [r.cost("empc") for r in rows]
    est = np.array([i.estimate for i in ivs])
    err = np.array([[i.estimate - i.low, i.high - i.estimate] for i in ivs]).T
    ax.bar(range(len(ivs)), est, yerr=np.nan_to_num(err), capsize=4,
           color=["tab:gray"] + ["tab:blue"] * len(rows))
    ax.set_xticks(range(len(ivs)), labels, rotation=20)
    ax.set_ylabel("cost-to-go of valid episodes (95% CI)")
    ax.set_title("Increased computational capacity (scenario 1, map "
                 f"{rows[0].mpc[0].map_id})")
    fig.tight_layout()
    return fig
