"""The E-MPC episode as SimPy processes (paper II-B1, III-B, IV-B, IV-E).

One :class:`simpy.Environment` per episode, holding one process per agent, one processor
process per loaded edge server (with its Poisson background stream), and timed link
deliveries. At each tick ``t0`` an agent

1. draws each covering server's availability (Bernoulli ``p``, at the beginning of the move),
2. sends its state, with its previous cost-optimal primitive and the state it was chosen at,
   to every available server that covers it (a Laplace-prior server adds that primitive to
   its history on delivery, paper II-B3): the uplink delivery is a timed
   event after a HARQ latency; on delivery the request enters the server's processor, which
   it shares with background jobs and other agents' requests (FIFO, processor sharing or
   priority); at the send time ``t_send = deadline - guard`` the server has computed
   ``n = floor(c_i * processor_time / T)`` samples and sends the best; the downlink delivery is
   another timed event;
3. runs its own ``c`` local samples, and at its deadline ``t0 + T`` takes the least-cost
   candidate among its own and every reply that has arrived, executes its first action, and
   re-plans.

A reply that arrives after the deadline is discarded and counted. Deadline misses are the
outcome of event timing, never a number drawn in advance. The decision event has a priority
below SimPy's normal one, so a reply arriving exactly at the deadline is in time.

Speed: link deliveries are plain timeouts with callbacks (no generator per request), the
servers' computations of a tick run as one batched numba call at ``t_send`` (all replies of a
tick share the agent's broadcast state and the send time), and random draws come from
per-stream blocks.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numba as nb
import numpy as np
import simpy
from simpy.events import Event

from emcsim.config import Scenario
from emcsim.control.fastcall import entry_point
from emcsim.control.mpc import (
    REASON_RUNNING,
    REASON_TIMEOUT,
    EngineArrays,
    Scratch,
    execute_step,
    make_scratch,
    plan_tick,
    plan_tick_regions,
)
from emcsim.control.sampling import uniform_into
from emcsim.network.fleet import Fleet, build_fleet
from emcsim.rng import stream
from emcsim.sim.result import EpisodeTrace, NetworkCounters

__all__ = ["EmpcOutcome", "agent_phases", "agent_starts", "plan_many", "run_empc"]

#: SimPy processes events of equal time by priority; NORMAL is 1. The agent decides last.
DECISION_PRIORITY = 2

#: A computation that ends this much (s) before the send time is sent at once; the others
#: of a tick are sent together at the send time (rounding of event times stays below it).
_EARLY = 1e-9


class _Decision(Event):
    """A timeout processed after all normal events of the same instant."""

    def __init__(self, env: simpy.Environment, delay: float) -> None:
        super().__init__(env)
        self._ok = True  # the same two fields that simpy.Timeout sets
        self._value = None
        env.schedule(self, DECISION_PRIORITY, delay)


@nb.njit(cache=True)
def plan_many(a: EngineArrays, x: float, y: float, theta: float, idx: np.ndarray,
              offsets: np.ndarray, out_j: np.ndarray, out_cost: np.ndarray,
              out_allc: np.ndarray, sc: Scratch) -> None:
    """:func:`plan_tick` for several servers' sample sets at one broadcast state.

    ``idx[offsets[s]:offsets[s + 1]]`` are server ``s``'s samples (non-empty).
    """
    for s in range(offsets.shape[0] - 1):
        j, c, allc = plan_tick(a, x, y, theta, idx[offsets[s]:offsets[s + 1]], sc)
        out_j[s] = j
        out_cost[s] = c
        out_allc[s] = allc


@dataclass
class EmpcOutcome:
    """What one E-MPC agent process leaves behind."""

    ticks: int = 0
    reason: int = REASON_TIMEOUT
    cost_to_go: float = 0.0
    path_length: float = 0.0
    blind_ticks: int = 0
    min_clearance: float = math.inf
    samples: int = 0
    net: NetworkCounters = field(default_factory=NetworkCounters)
    region_ticks: list[int] = field(default_factory=lambda: [0, 0, 0])
    poses: list[tuple[float, float, float]] = field(default_factory=list)
    chosen: list[int] = field(default_factory=list)
    step_cost: list[float] = field(default_factory=list)
    replies_per_tick: list[int] = field(default_factory=list)
    server_requests: np.ndarray | None = None
    server_replies: np.ndarray | None = None


class _Tick:
    """The requests of one agent tick."""

    __slots__ = ("pose", "t0", "deadline", "t_send", "pending", "computed", "inbox", "decided",
                 "previous")

    def __init__(self, pose: tuple[float, float, float], t0: float, deadline: float,
                 t_send: float, previous: tuple[float, float, int] | None) -> None:
        self.pose = pose
        self.previous = previous  # (x, y, j) of the previous cost-optimal primitive
        self.t0 = t0
        self.deadline = deadline
        self.t_send = t_send
        self.pending = 0
        self.computed: list[tuple[int, int]] = []
        self.inbox: list[tuple[int, int, float, bool, int, float]] = []
        self.decided = False


class _Kernels:
    """The engine kernels of one episode, resolved to their compiled entry points once
    (:func:`emcsim.control.fastcall.entry_point`): the agent loop calls them with arguments
    of fixed types, and numba's per-call typing of the EngineArrays tuple would cost more
    than a 10-sample tick's evaluation."""

    def __init__(self, a: EngineArrays, agent: _Agent, fleet: Fleet) -> None:
        x, y, th = (float(v) for v in agent.pose0)
        row = agent.local[0]
        self.plan_tick = entry_point(plan_tick, a, x, y, th, row, agent.sc_agent)
        self.execute_step = entry_point(execute_step, a, x, y, th, 0, False, agent.sc_agent)
        idx, offs = agent._idx, agent._offsets
        self.plan_many = entry_point(plan_many, a, x, y, th, idx, offs[:1], agent._j,
                                     agent._cost, agent._allc, agent.sc_server)
        self.uniform_into = entry_point(uniform_into, agent._u[:1], fleet.K, idx[:1])
        self.plan_tick_regions = plan_tick_regions
        if fleet.known is not None and fleet.n:
            self.plan_tick_regions = entry_point(plan_tick_regions, a, fleet.known[0], x, y,
                                                 th, idx[:1], agent.sc_server)


class _Agent:
    """One agent's replan loop and its request callbacks."""

    def __init__(self, env: simpy.Environment, a: EngineArrays, fleet: Fleet,
                 pose0: np.ndarray, local: np.ndarray, period: float, trace: bool,
                 sc_agent: Scratch, sc_server: Scratch, kernels: _Kernels) -> None:
        self.env, self.a, self.fleet, self.kernels = env, a, fleet, kernels
        self.pose0, self.local, self.period, self.trace = pose0, local, period, trace
        self.sc_agent, self.sc_server = sc_agent, sc_server
        self.out = EmpcOutcome()
        n = max(fleet.n, 1)
        cap = fleet.max_samples * n
        self._idx = np.empty(max(cap, 1), dtype=np.int64)
        self._u = np.empty(max(cap, 1))
        self._offsets = np.zeros(n + 1, dtype=np.int64)
        self._j = np.empty(n, dtype=np.int64)
        self._cost = np.empty(n)
        self._allc = np.empty(n, dtype=np.bool_)

    # -- request path (callbacks, no generators) ---------------------------
    def _arrive_all(self, tick: _Tick, servers: list[int]) -> None:
        """Requests of ``tick`` reach ``servers`` now (in this order).

        The computations that end at the send time are one event (they were entered
        together, so it takes their place among the events of that instant); a reply whose
        budget is done earlier gets its own event; the event-driven processor gives one
        event per request."""
        fleet, env = self.fleet, self.env
        now = env.now
        t_send = tick.t_send
        batch = []
        for i in servers:
            if tick.previous is not None:  # alpha*_{t-1} joins the server's history
                fleet.observe(i, *tick.previous)
            r = fleet.request(i, t_send)
            if r.__class__ is tuple:
                t_end, code = r
                if t_end < t_send - _EARLY:
                    env.timeout(t_end - now).callbacks.append(
                        lambda e, i=i, c=code: self._computed(tick, i, c))
                else:
                    batch.append((i, code))
            else:
                r.callbacks.append(lambda e, i=i: self._computed(tick, i, e.value))
        if batch:
            env.timeout(max(t_send - now, 0.0)).callbacks.append(
                lambda e: self._computed_all(tick, batch))

    def _computed_all(self, tick: _Tick, batch: list[tuple[int, int]]) -> None:
        """:meth:`_computed` for computations that all end now, at the send time (the
        tick's replies cannot be complete before the last of them)."""
        net = self.out.net
        computed = tick.computed
        for i, code in batch:
            if code > 0:
                computed.append((i, code))
            else:
                tick.pending -= 1
                if code < 0:
                    net.queue_wait += 1
                else:
                    net.no_window += 1
        if computed and len(computed) == tick.pending:
            self._send(tick, computed)
            tick.computed = []
            tick.pending = 0

    def _computed(self, tick: _Tick, i: int, code: int) -> None:
        """Server ``i``'s computation for ``tick`` ended now with sample code ``code``.

        Replies that end at the send time are sent together when the last of the tick's
        requests has ended (one batched engine call); a reply whose sample budget was done
        earlier is sent at once."""
        if code <= 0:
            if code < 0:
                self.out.net.queue_wait += 1
            else:
                self.out.net.no_window += 1
            tick.pending -= 1
        elif self.env.now < tick.t_send - _EARLY:
            tick.pending -= 1
            self._send(tick, [(i, code)])
        else:
            tick.computed.append((i, code))
        if tick.computed and len(tick.computed) == tick.pending:
            self._send(tick, tick.computed)
            tick.computed = []
            tick.pending = 0

    def _send(self, tick: _Tick, computed: list[tuple[int, int]]) -> None:
        fleet, net = self.fleet, self.out.net
        servers, counts = [], []
        pos = 0
        offs = self._offsets
        x, y, th = tick.pose
        idx = self._idx
        if fleet.plain:  # uniform sampling: one mapping of every server's uniforms
            ubuf = self._u
            for i, n in computed:
                ubuf[pos:pos + n] = fleet.uniforms(i, n)
                servers.append(i)
                counts.append(n)
                pos += n
                offs[len(servers)] = pos
            self.kernels.uniform_into(ubuf[:pos], fleet.K, idx[:pos])
        else:
            for i, n in computed:
                fleet.server_samples(i, x, y, idx[pos:pos + n])
                servers.append(i)
                counts.append(n)
                pos += n
                offs[len(servers)] = pos
        if fleet.known is None:
            self.kernels.plan_many(self.a, x, y, th, self._idx, offs[: len(servers) + 1],
                                   self._j, self._cost, self._allc, self.sc_server)
        else:  # localized sensing: each server predicts with the regions it knows
            for s, i in enumerate(servers):
                self._j[s], self._cost[s], self._allc[s] = self.kernels.plan_tick_regions(
                    self.a, fleet.known[i], x, y, th, self._idx[offs[s]:offs[s + 1]],
                    self.sc_server)
        downs: dict[float, list[tuple[int, int, float, bool, int]]] = {}
        for s, i in enumerate(servers):
            reply = (i, int(self._j[s]), float(self._cost[s]), bool(self._allc[s]), counts[s])
            down = fleet.downlink(i)
            if not math.isfinite(down):
                net.downlink_lost += 1
            elif down == 0.0:
                self._deliver(tick, reply)
            elif down in downs:
                downs[down].append(reply)
            else:
                downs[down] = [reply]
        for down, replies in downs.items():  # replies arriving together: one event
            self.env.timeout(down).callbacks.append(
                lambda e, rs=replies: self._deliver_all(tick, rs))

    def _deliver_all(self, tick: _Tick, replies: list) -> None:
        now = self.env.now
        if tick.decided or now > tick.deadline:
            self.out.net.downlink_late += len(replies)  # discarded: too late to matter
            return
        rtt = now - tick.t0
        tick.inbox.extend((*r, rtt) for r in replies)

    def _deliver(self, tick: _Tick, reply: tuple[int, int, float, bool, int]) -> None:
        if tick.decided or self.env.now > tick.deadline:
            self.out.net.downlink_late += 1  # discarded: it cannot change the action
            return
        tick.inbox.append((*reply, self.env.now - tick.t0))

    # -- the replan loop -----------------------------------------------------
    def run(self, start_delay: float) -> simpy.events.Generator:
        env, a, fleet, out = self.env, self.a, self.fleet, self.out
        net = out.net
        if start_delay > 0:
            yield env.timeout(start_delay)
        x, y, th = (float(v) for v in self.pose0)
        if self.trace:
            out.poses.append((x, y, th))
        c_local = self.local.shape[1]
        previous = None
        uplinks = fleet.uplinks
        k_plan, k_step = self.kernels.plan_tick, self.kernels.execute_step
        requests = [0] * fleet.n  # per server, for the trace
        replies = [0] * fleet.n
        for t in range(self.local.shape[0]):
            t0 = env.now
            deadline = t0 + self.period
            tick = _Tick((x, y, th), t0, deadline, deadline - fleet.guard, previous)
            reach = fleet.reachable(x, y)
            avail = fleet.available(reach)
            net.unavailable += len(reach) - len(avail)
            net.requests += len(avail)
            ups: dict[float, list[int]] = {}
            for i in avail:
                requests[i] += 1
                up = uplinks[i].next()
                if not math.isfinite(up):
                    net.uplink_lost += 1
                elif t0 + up >= tick.t_send:
                    net.uplink_late += 1
                else:
                    tick.pending += 1
                    if up in ups:
                        ups[up].append(i)
                    else:
                        ups[up] = [i]
            # uplinks that arrive at the same instant are one event (the HARQ ladder makes
            # most of a tick's uplinks arrive together); the servers keep their order
            now_servers = ups.pop(0.0, None)
            if now_servers is not None:
                self._arrive_all(tick, now_servers)
            for up, servers in ups.items():
                env.timeout(up).callbacks.append(
                    lambda e, sv=servers, tk=tick: self._arrive_all(tk, sv))
            j, cost, blind = k_plan(a, x, y, th, self.local[t], self.sc_agent)
            out.samples += c_local
            yield _Decision(env, self.period)
            tick.decided = True
            if tick.inbox:
                net.ticks_with_reply += 1
            for ri, rj, rcost, rallc, n, rtt in tick.inbox:  # arrival order; ties keep earlier
                net.replies += 1
                replies[ri] += 1
                out.samples += n
                net.edge_samples += n
                net.rtts.append(rtt)
                blind = blind and rallc
                if rcost < cost:
                    j, cost = rj, rcost
            previous = (x, y, int(j))  # broadcast with the next state (paper II-B3)
            nx, ny, nth, c, clear, reason, region = k_step(a, x, y, th, j, blind,
                                                           self.sc_agent)
            out.region_ticks[region] += 1
            out.path_length += math.hypot(nx - x, ny - y)
            x, y, th = nx, ny, nth
            out.cost_to_go += c
            out.blind_ticks += int(blind)
            out.min_clearance = min(out.min_clearance, clear)
            out.ticks = t + 1
            if self.trace:
                out.poses.append((x, y, th))
                out.chosen.append(int(j))
                out.step_cost.append(float(c))
                out.replies_per_tick.append(len(tick.inbox))
            if reason != REASON_RUNNING:
                out.reason = reason
                break
        out.server_requests = np.array(requests, dtype=np.int64)
        out.server_replies = np.array(replies, dtype=np.int64)
        # replies still in flight when the agent stops would arrive after its last deadline
        accounted = (net.replies + net.uplink_lost + net.uplink_late + net.queue_wait
                     + net.no_window + net.downlink_lost + net.downlink_late)
        net.downlink_late += net.requests - accounted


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
            out[k] = stream(seed, "phase", k).random() * period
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

    Returns
    -------
    outcomes : list of EmpcOutcome
        One per agent, agent 0 first.
    trace : EpisodeTrace or None
    """
    env = simpy.Environment() if env is None else env
    fleet = build_fleet(env, scenario, world, seed, prior)
    if on_fleet is not None:
        on_fleet(fleet)
    h = world.library.H
    agents = []
    procs = []
    starts = agent_starts(scenario, seed, len(local))
    kernels = None
    for k, samples in enumerate(local):
        ag = _Agent(env, a, fleet, world.start_pose, samples, scenario.mpc.replan_period_s,
                    trace and k == 0, make_scratch(h, scenario.mpc.c),
                    make_scratch(h, fleet.max_samples), kernels)
        if kernels is None:
            kernels = ag.kernels = _Kernels(a, ag, fleet)
        agents.append(ag)
        procs.append(env.process(ag.run(float(starts[k]))))
    env.run(until=simpy.AllOf(env, procs))  # background streams never end by themselves
    tr = None
    if trace:
        o = agents[0].out
        tr = EpisodeTrace(np.array(o.poses), np.array(o.chosen, dtype=np.int64),
                          np.array(o.step_cost), o.server_requests, o.server_replies,
                          np.array(o.replies_per_tick, dtype=np.int64))
    return [ag.out for ag in agents], tr
