"""The E-MPC episode as SimPy processes (paper II-B1, III-B, IV-B, IV-E).

One :class:`simpy.Environment` per episode. At each tick ``t0`` the agent

1. draws each server's availability (Bernoulli ``p``, at the beginning of the move),
2. sends its state and previous cost-optimal primitive to every available server that
   covers it (a request process per server: uplink delivery, the server's processor, the
   anytime computation, downlink delivery), and runs its own ``c`` local samples,
3. at its deadline ``t0 + T`` takes the least-cost candidate among its own and every reply
   that has arrived, executes its first action, and re-plans.

A reply that arrives after the deadline is discarded and counted. Deadline misses are
therefore the outcome of event timing (HARQ latencies, queueing behind background jobs,
compute windows), never a number drawn in advance. The decision event is scheduled with a
priority below SimPy's normal one, so a reply that arrives exactly at the deadline is
processed before the decision (it is in time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import simpy
from simpy.events import Event

from emcsim.config import Scenario
from emcsim.control.mpc import (
    REASON_RUNNING,
    REASON_TIMEOUT,
    EngineArrays,
    execute_step,
    make_scratch,
    plan_tick,
)
from emcsim.control.sampling import uniform_indices
from emcsim.network.fleet import Fleet, build_fleet
from emcsim.sim.result import EpisodeTrace, NetworkCounters

__all__ = ["run_empc", "EmpcOutcome"]

#: SimPy processes events of equal time by priority; NORMAL is 1. The agent decides last.
DECISION_PRIORITY = 2


class _Decision(Event):
    """A timeout processed after all normal events of the same instant."""

    def __init__(self, env: simpy.Environment, delay: float) -> None:
        super().__init__(env)
        self._ok = True  # the same two fields that simpy.Timeout sets
        self._value = None
        env.schedule(self, DECISION_PRIORITY, delay)


@dataclass
class EmpcOutcome:
    """What the E-MPC agent process returns."""

    ticks: int = 0
    reason: int = REASON_TIMEOUT
    cost_to_go: float = 0.0
    path_length: float = 0.0
    blind_ticks: int = 0
    min_clearance: float = math.inf
    samples: int = 0
    net: NetworkCounters = field(default_factory=NetworkCounters)
    poses: list[tuple[float, float, float]] = field(default_factory=list)
    chosen: list[int] = field(default_factory=list)
    step_cost: list[float] = field(default_factory=list)


@dataclass
class _Reply:
    server: int
    index: int
    cost: float
    all_collide: bool
    samples: int
    rtt: float


def _request(env: simpy.Environment, fleet: Fleet, i: int, a: EngineArrays,
             pose: tuple[float, float, float], t0: float, deadline: float,
             inbox: list[_Reply], net: NetworkCounters, sc) -> simpy.events.Generator:
    """One request to server ``i``: uplink, processor, anytime compute, downlink."""
    srv = fleet.servers[i]
    t_send = deadline - fleet.guard
    up = fleet.uplink(i)
    if not math.isfinite(up):
        net.uplink_lost += 1
        return
    if t0 + up >= t_send:
        net.uplink_late += 1
        return
    if up > 0:
        yield env.timeout(up)
    proc = yield srv.submit(t_send)
    n = fleet.samples_for(i, proc)
    if n <= 0:
        if proc <= 0:
            net.queue_wait += 1
        else:
            net.no_window += 1
        return
    idx = uniform_indices(fleet.sample_stream(i).random(n), a.bx.shape[0])
    j, cost, allc = plan_tick(a, pose[0], pose[1], pose[2], idx, sc)
    down = fleet.downlink(i)
    if not math.isfinite(down):
        net.downlink_lost += 1
        return
    if down > 0:
        yield env.timeout(down)
    if env.now > deadline:
        net.downlink_late += 1
        return
    inbox.append(_Reply(i, int(j), float(cost), bool(allc), n, env.now - t0))


def _agent(env: simpy.Environment, a: EngineArrays, fleet: Fleet, pose0: np.ndarray,
           local: np.ndarray, period: float, out: EmpcOutcome, trace: bool,
           sc_agent, sc_server) -> simpy.events.Generator:
    x, y, th = (float(v) for v in pose0)
    net = out.net
    if trace:
        out.poses.append((x, y, th))
    for t in range(local.shape[0]):
        t0 = env.now
        deadline = t0 + period
        reach = fleet.reachable(x, y)
        avail = fleet.available(reach)
        net.unavailable += len(reach) - len(avail)
        inbox: list[_Reply] = []
        for i in avail:
            fleet.touch(i)
            env.process(_request(env, fleet, int(i), a, (x, y, th), t0, deadline, inbox, net,
                                 sc_server))
        j, cost, blind = plan_tick(a, x, y, th, local[t], sc_agent)
        out.samples += local.shape[1]
        yield _Decision(env, period)
        net.requests += len(avail)
        net.replies += len(inbox)
        if inbox:
            net.ticks_with_reply += 1
        for r in inbox:  # arrival order; ties keep the earlier candidate
            out.samples += r.samples
            net.edge_samples += r.samples
            net.rtts.append(r.rtt)
            blind = blind and r.all_collide
            if r.cost < cost:
                j, cost = r.index, r.cost
        nx, ny, nth, c, clear, reason = execute_step(a, x, y, th, j, blind, a.speed, sc_agent)
        out.path_length += math.hypot(nx - x, ny - y)
        x, y, th = nx, ny, nth
        out.cost_to_go += c
        out.blind_ticks += int(blind)
        out.min_clearance = min(out.min_clearance, clear)
        out.ticks = t + 1
        if trace:
            out.poses.append((x, y, th))
            out.chosen.append(int(j))
            out.step_cost.append(float(c))
        if reason != REASON_RUNNING:
            out.reason = reason
            break


def run_empc(scenario: Scenario, a: EngineArrays, world, seed: int, local: np.ndarray,
             trace: bool = False) -> tuple[EmpcOutcome, EpisodeTrace | None]:
    """Run one E-MPC episode of a single agent.

    Parameters
    ----------
    scenario : Scenario
    a : EngineArrays
    world : World
    seed : int
    local : ndarray, shape (T_max, c)
        The agent's local samples (the same as standard MPC's under the same seed).
    trace : bool
    """
    env = simpy.Environment()
    fleet = build_fleet(env, scenario, world, seed)
    out = EmpcOutcome()
    h = world.library.H
    sc_agent = make_scratch(h, scenario.mpc.c)
    sc_server = make_scratch(h, fleet.max_samples)
    agent = env.process(_agent(env, a, fleet, world.start_pose, local,
                               scenario.mpc.replan_period_s, out, trace, sc_agent, sc_server))
    env.run(until=agent)  # background streams never end by themselves
    tr = None
    if trace:
        tr = EpisodeTrace(np.array(out.poses), np.array(out.chosen, dtype=np.int64),
                          np.array(out.step_cost))
    return out, tr
