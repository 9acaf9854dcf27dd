"""The figure of ``emcsim study`` (:mod:`emcsim.experiments.study`): mean cost-to-go of
standard MPC and of E-MPC at each edge capacity, with 95% t-intervals."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from emcsim.experiments.paired import PairedCell
from emcsim.plots.style import COLUMN_IN, new_figure, styled

__all__ = ["study_figure"]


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
