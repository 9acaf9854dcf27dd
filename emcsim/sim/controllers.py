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

    Standard MPC reads neither the prior section nor the network (each car alone), except
    for which cars drive and when they enter (``network.agents`` and
    ``network.agent_stagger_s``; the ``[traffic]`` section is its own), so two cells that
    differ only in the rest give the same MPC record and cars for a seed, up to
    ``scenario_hash`` (tested). Sweeps and paired runs compute such episodes once.
    """
    net = scenario.network
    fleet = NetworkConfig(agents=net.agents, agent_stagger_s=net.agent_stagger_s)
    return dataclasses.replace(scenario, network=fleet, prior=PriorConfig(),
                               sweep=None, name="mpc").content_hash
