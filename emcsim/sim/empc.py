"""The E-MPC episode as SimPy processes (paper II-B1, III-B, IV-B, IV-E).

One :class:`simpy.Environment` per episode, holding one process per agent, one processor
process per loaded edge server (with its Poisson background stream), and timed link
deliveries. At each tick ``t0`` an agent
(:class:`~emcsim.sim.agent.AgentProcess`, whose module describes the tick's events and how
they are made cheap) draws each covering server's availability, sends its state to every
available server that covers it, runs its own samples, and at its deadline takes the
least-cost candidate among its own and every reply that arrived in time.

A reply that arrives after the deadline is discarded and counted. Deadline misses are the
outcome of event timing, never a number drawn in advance.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import simpy

from emcsim.config import Scenario
from emcsim.control.mpc import EngineArrays, make_scratch
from emcsim.network.fleet import Fleet
from emcsim.network.layout import fleet_for
from emcsim.seed_words import indexed_stream
from emcsim.sim.agent import AgentProcess, EmpcOutcome
from emcsim.sim.agent_entries import AgentKernels, kernels_for
from emcsim.sim.result import EpisodeTrace

__all__ = ["EmpcOutcome", "agent_phases", "agent_starts", "episode_kernels", "run_empc"]


def agent_phases(scenario: Scenario, seed: int, agents: int) -> np.ndarray:
    """Each agent's replan-clock phase in ``[0, T)``, s.

    ``agent_phase = "random"``: agent ``k >= 1`` draws its phase uniformly from its own
    stream ``("phase", k)``; agent 0, the tagged agent, keeps phase 0 (its clock is the
    reference; only the agents' relative phases matter to servers whose background load
    is stationary). ``"locked"``: every phase is 0, so agents staggered by a multiple of
    ``T`` re-plan at the same instants.
    """
    period = scenario.mpc.replan_period_s
    out = np.zeros(agents)
    if scenario.network.agent_phase == "random":
        for k in range(1, agents):
            out[k] = indexed_stream(seed, "phase", k).random() * period
    return out


def agent_starts(scenario: Scenario, seed: int, agents: int) -> np.ndarray:
    """Start times of the agents, s: agent ``k`` starts at ``k * agent_stagger_s`` plus its
    phase (:func:`agent_phases`)."""
    stagger = scenario.network.agent_stagger_s
    return np.array([k * stagger for k in range(agents)]) + agent_phases(scenario, seed,
                                                                         agents)


def run_empc(scenario: Scenario, a: EngineArrays, world, seed: int,
             local: list[np.ndarray], trace: bool = False,
             env: simpy.Environment | None = None, prior=None,
             on_fleet: Callable[[Fleet], None] | None = None,
             routes: list[tuple[EngineArrays, np.ndarray]] | None = None,
             starts: np.ndarray | None = None,
             ) -> tuple[list[EmpcOutcome], EpisodeTrace | None]:
    """Run one E-MPC episode with ``len(local)`` agents sharing the servers.

    Parameters
    ----------
    scenario : Scenario
    a : EngineArrays
    world : World
    seed : int
    local : list of ndarray, each shape (T_max, c)
        Each agent's local samples (agent 0's equal standard MPC's under the same seed).
    trace : bool
        Keep agent 0's per-tick trace.
    env : simpy.Environment, optional
        A fresh environment to run in (e.g. an instrumented one); a new one by default.
    prior : PriorSampler, optional
        The edge's observation-history sampler (``prior.mode = "history"``).
    on_fleet : callable, optional
        Called with the episode's :class:`~emcsim.network.fleet.Fleet` once it is built
        (to inspect its servers after the run, e.g. in tests).
    routes : list of (EngineArrays, ndarray), optional
        Per route, its engine arrays and start pose (engine frame): agent ``k`` takes entry
        ``k mod len(routes)`` (:func:`emcsim.sim.episode.agent_setups`); by default every
        agent drives ``a`` from the world's start.
    starts : ndarray, shape (len(local),), optional
        Each agent's start time, s (default :func:`agent_starts`).

    Returns
    -------
    outcomes : list of EmpcOutcome
        One per agent, agent 0 first.
    trace : EpisodeTrace or None
    """
    env = simpy.Environment() if env is None else env
    fleet = fleet_for(env, scenario, world, seed, prior,  # layout in the engine frame
                      agents=len(local))
    if on_fleet is not None:
        on_fleet(fleet)
    agents = _agents(env, scenario, a, world, fleet, local, trace, routes)
    if starts is None:
        starts = agent_starts(scenario, seed, len(local))
    procs = [env.process(ag.run(float(starts[k]))) for k, ag in enumerate(agents)]
    env.run(until=simpy.AllOf(env, procs))  # background streams never end by themselves
    tr = None
    if trace:
        o = agents[0].out
        tr = EpisodeTrace(np.array(o.poses), np.array(o.chosen, dtype=np.int64),
                          np.array(o.step_cost), o.server_requests, o.server_replies,
                          np.array(o.replies_per_tick, dtype=np.int64))
    return [ag.out for ag in agents], tr


def _agents(env: simpy.Environment, scenario: Scenario, a: EngineArrays, world, fleet: Fleet,
            local: list[np.ndarray], trace: bool,
            routes: list[tuple[EngineArrays, np.ndarray]] | None) -> list[AgentProcess]:
    """The episode's agent processes (not started), sharing one :class:`AgentKernels`."""
    h = world.library.H
    agents = []
    kernels = None
    # shared (calls are synchronous), with the sort's ranks whatever the fleet's batch, so
    # that the agents' kernels see one type in every cell
    sc_server = make_scratch(h, fleet.max_samples * max(fleet.n, 1), sort=True)
    for k, samples in enumerate(local):
        arrays, pose = (a, world.framed.start_pose) if routes is None else \
            routes[k % len(routes)]
        ag = AgentProcess(env, arrays, fleet, pose, samples, scenario.mpc.replan_period_s,
                    trace and k == 0, make_scratch(h, scenario.mpc.c), sc_server, kernels)
        if kernels is None:
            kernels = ag.kernels = kernels_for(a, ag.ctx, ag.pose0, fleet, ag.kernel_samples,
                                               sc_server)
        agents.append(ag)
    return agents


def episode_kernels(scenario: Scenario, a: EngineArrays, world, seed: int,
                    local: np.ndarray) -> AgentKernels:
    """The kernels that :func:`run_empc` of one car (its ``local`` samples, the route ``a``)
    would call, each resolved when first read, without running the episode: for compiling
    some of them ahead in another process (:mod:`emcsim.experiments.fork_preload`)."""
    env = simpy.Environment()
    fleet = fleet_for(env, scenario, world, seed, None, agents=1)
    return _agents(env, scenario, a, world, fleet, [local], False, None)[0].kernels
