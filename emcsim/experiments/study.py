"""The quick study behind ``emcsim study``: MPC against E-MPC on paired seeds.

For each edge capacity ``c`` (one server, ideal link: the paper's scenario 1) the same
seeds run with both controllers; :func:`emcsim.experiments.paired.paired_table` prints the
mean cost-to-go of valid episodes with 95% t-intervals, the failure rate, and the paired
difference E-MPC - MPC; its figure is :func:`emcsim.plots.study.study_figure`. The scenario
alone imports no runner: ``emcsim study`` checks its arguments against it at once.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING

from emcsim.config import Scenario, SweepConfig

if TYPE_CHECKING:
    from emcsim.experiments.paired import PairedCell

__all__ = ["study_scenario", "run_study"]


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
    from emcsim.experiments.paired import run_paired

    return run_paired(study_scenario(map_id, capacities), seeds, progress=progress)
