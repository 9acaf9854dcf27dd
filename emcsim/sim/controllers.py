"""The controllers an episode runs, and which scenarios share a standard-MPC episode.

Kept apart from :mod:`emcsim.sim.episode` (which loads the kernels) so that a sweep's
driver can plan and share tasks without loading numba.
"""

from __future__ import annotations

import dataclasses

from emcsim.config import NetworkConfig, PriorConfig, Scenario

__all__ = ["CONTROLLERS", "mpc_equivalence_key"]

#: The controllers: standard MPC (agent alone) and E-MPC (agent + edge servers).
CONTROLLERS = ("mpc", "empc")


def mpc_equivalence_key(scenario: Scenario) -> str:
    """A key shared by scenarios whose standard-MPC episodes are identical.

    Standard MPC reads neither the network nor the prior section (the agent alone), so two
    cells that differ only there give the same MPC record for a seed, up to
    ``scenario_hash`` (tested). Sweeps and paired runs compute such episodes once.
    """
    return dataclasses.replace(scenario, network=NetworkConfig(), prior=PriorConfig(),
                               sweep=None, name="mpc").content_hash
