"""The quick study behind ``emcsim study``: MPC against E-MPC on paired seeds.

For each edge capacity ``c`` (one server, ideal link: the paper's scenario 1) the same
seeds run with both controllers; :func:`emcsim.experiments.paired.paired_table` prints the
mean cost-to-go of valid episodes with 95% t-intervals, the failure rate, and the paired
difference E-MPC - MPC.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from matplotlib.figure import Figure

from emcsim.config import Scenario, SweepConfig
from emcsim.experiments.paired import PairedCell, run_paired
from emcsim.plots.style import COLUMN_IN, new_figure, styled

__all__ = ["study_scenario", "run_study", "study_figure"]


def study_scenario(map_id: int, capacities: tuple[int, ...]) -> Scenario:
    """Scenario 1 on one map: one ideal-link server, a sweep over its capacity."""
    base = Scenario(name="study").with_overrides({"world.map_id": map_id,
                                                  "network.n_servers": 1,
                                                  "network.latency": 0})
    axes = (("network.capacities", tuple([c] for c in capacities)),)
    return dataclasses.replace(base, sweep=SweepConfig(axes=axes))


def run_study(map_id: int, capacities: tuple[int, ...], seeds: range,
              progress: Callable[[int, int], None] | None = None) -> list[PairedCell]:
    """Run the study: MPC once per seed, E-MPC per capacity and seed (``progress`` as in
    :func:`emcsim.experiments.paired.run_paired`)."""
    return run_paired(study_scenario(map_id, capacities), seeds, progress=progress)


@styled
def study_figure(cells: list[PairedCell], width_in: float = COLUMN_IN) -> Figure:
    """Bar chart of mean cost-to-go with 95% CIs (MPC first, then E-MPC per cell), the
    valid episodes behind each bar under its label; ``width_in`` wide (a column)."""
    fig = new_figure(width_in, 0.7 * width_in + 0.4)
    ax = fig.add_subplot()
    ivs = [cells[0].cost("mpc")] + [c.cost("empc") for c in cells]
    labels = [f"MPC\nn={ivs[0].n}"] + [f"E-MPC\nc = {_capacity(c)}\nn={iv.n}"
                                        for c, iv in zip(cells, ivs[1:], strict=True)]
    est = np.array([i.estimate for i in ivs])
    err = np.array([[i.estimate - i.low, i.high - i.estimate] for i in ivs]).T
    ax.bar(range(len(ivs)), est, yerr=np.nan_to_num(err), capsize=3,
           color=["tab:gray"] + ["tab:blue"] * len(cells))
    ax.set_xticks(range(len(ivs)), labels)
    ax.set_xlabel("controller; edge capacity c (samples / 10 ms)")
    ax.set_ylabel("mean cost-to-go\n(valid episodes, 95% CI)")
    ax.set_title(f"Computational capacity (scenario 1, map "
                 f"{cells[0].results['mpc'][0].map_id})")
    return fig


def _capacity(cell: PairedCell) -> str:
    """``10`` for a cell whose override is ``network.capacities = [10]``."""
    caps = cell.overrides.get("network.capacities")
    if isinstance(caps, list | tuple):
        return ", ".join(f"{c:g}" for c in caps)
    return cell.label
