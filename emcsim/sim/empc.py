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

Speed (docs/design.md, "Speed"): events of one agent that fall on the same instant are one
event, their order kept (the HARQ ladder makes most uplinks of a tick arrive together); link
deliveries are plain timeouts with callbacks (no generator per request); the servers'
computations of a tick that end at its send time are evaluated in one numba call, which
also maps their uniforms to samples, against the reference segment and weights that the
agent computed for the same broadcast pose; the agent's decision step and its next local
plan are one numba call; the kernels are called through their compiled entry points;
random draws come from per-stream blocks.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

import numpy as np
import simpy
from numba.core import types
from numba.experimental import structref
from simpy.events import NORMAL, Event

from emcsim._jit import nb
from emcsim.config import Scenario
from emcsim.control.fastcall import entry_point
from emcsim.control.mpc import (
    REASON_RUNNING,
    REASON_TIMEOUT,
    EngineArrays,
    Scratch,
    make_scratch,
    plan_at,
    plan_servers,
    plan_tick_regions,
    step_and_plan,
)
from emcsim.network.fleet import Fleet, take_samples
from emcsim.network.layout import fleet_for
from emcsim.rng import stream
from emcsim.sim.result import EpisodeTrace, NetworkCounters

__all__ = ["AgentArrays", "EmpcOutcome", "agent_phases", "agent_starts", "plan_servers_uniform",
           "run_empc"]

#: SimPy processes events of equal time by priority; NORMAL is 1. The agent decides last.
DECISION_PRIORITY = 2

#: A computation that ends this much (s) before the send time is sent at once; the others
#: of a tick are sent together at the send time (rounding of event times stays below it).
_EARLY = 1e-9

_INF = math.inf


class _Decision(Event):
    """A timeout processed after all normal events of the same instant."""

    def __init__(self, env: simpy.Environment, delay: float) -> None:
        self.env = env  # Event.__init__ inlined, and the two fields that Timeout sets
        self.callbacks = []
        self._ok = True
        self._value = None
        env.schedule(self, DECISION_PRIORITY, delay)


class _Call(Event):
    """``env.timeout(delay)`` with ``fn`` as its one callback (Timeout's fields, without
    its checks: the delays here are never negative)."""

    def __init__(self, env: simpy.Environment, delay: float, fn: Callable) -> None:
        self.env = env
        self.callbacks = [fn]
        self._ok = True
        self._value = None
        env.schedule(self, NORMAL, delay)


@nb.njit(cache=True)
def plan_servers_uniform(a: EngineArrays, x: float, y: float, theta: float, near: bool,
                         seg: np.ndarray, buf: np.ndarray, pos: np.ndarray, end: np.ndarray,
                         servers: np.ndarray, counts: np.ndarray, k: int, K: int,  # noqa: N803
                         idx: np.ndarray, offsets: np.ndarray, out_j: np.ndarray,
                         out_cost: np.ndarray, out_allc: np.ndarray, sc: Scratch) -> int:
    """:func:`~emcsim.network.fleet.take_samples` (uniform samples of ``k`` servers from
    their sample rows) and :func:`~emcsim.control.mpc.plan_servers` on them, in one call.

    Returns -1, or (having done nothing) the first server position whose row must be
    refilled first.
    """
    s = take_samples(buf, pos, end, servers, counts, k, K, idx, offsets)
    if s >= 0:
        return s
    plan_servers(a, x, y, theta, near, seg, idx, offsets[:k + 1], out_j, out_cost, out_allc,
                 sc)
    return -1


@structref.register
class AgentArraysType(types.StructRef):
    """numba type of :class:`AgentArrays`."""

    def preprocess_fields(self, fields):  # noqa: D102 - numba's hook
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class AgentArrays(structref.StructRefProxy):
    """Everything the agent's kernels read or write, behind one reference.

    numba unboxes a call's arguments one by one: the 26 fields of
    :class:`~emcsim.control.mpc.EngineArrays` and the scratch arrays cost about a
    microsecond a call, a structure reference about a tenth of it. Fields: the engine
    arrays ``a``, the agent's local samples ``local`` (T_max, c), the reference segments of
    two consecutive ticks ``segs`` (2, H, 2), the agent's and the servers' scratch ``sc``
    and ``ssc``, the fleet's sample rows ``buf``, ``pos``, ``end``
    (:class:`~emcsim.network.fleet.SampleRows`), a tick's servers ``srv`` and their
    sample counts ``cnt``, the samples ``idx`` with ``offs``, the replies ``out_j``,
    ``out_cost``, ``out_allc``, and the library size ``K``. Built by :func:`agent_arrays`.
    """


structref.define_proxy(AgentArrays, AgentArraysType,
                       ["a", "local", "segs", "sc", "ssc", "buf", "pos", "end", "srv", "cnt",
                        "idx", "offs", "out_j", "out_cost", "out_allc", "K"])


@nb.njit(cache=True)
def agent_arrays(a, local, segs, sc, ssc, buf, pos, end, srv, cnt, idx, offs, out_j,
                 out_cost, out_allc, K):  # noqa: N803
    """An :class:`AgentArrays` of these arrays (constructed in compiled, cached code)."""
    return AgentArrays(a, local, segs, sc, ssc, buf, pos, end, srv, cnt, idx, offs, out_j,
                       out_cost, out_allc, K)


@nb.njit(cache=True)
def _first_plan(ctx, x: float, y: float, theta: float) -> tuple[int, float, bool, bool]:
    """:func:`~emcsim.control.mpc.plan_at` of tick 0 (its segment into ``segs[0]``)."""
    return plan_at(ctx.a, x, y, theta, ctx.local[0], ctx.segs[0], ctx.sc)


@nb.njit(cache=True)
def _decide(ctx, x: float, y: float, theta: float, j: int, blind: bool, near: bool,
            t_next: int):
    """:func:`~emcsim.control.mpc.step_and_plan` of the tick before ``t_next``: its step,
    then tick ``t_next``'s local plan (none past the last tick), its segment into
    ``segs[t_next % 2]``."""
    local = ctx.local
    idx = local[t_next] if t_next < local.shape[0] else local[0, :0]
    return step_and_plan(ctx.a, x, y, theta, j, blind, near, idx, ctx.segs[t_next & 1],
                         ctx.sc)


@nb.njit(cache=True)
def _serve_samples(ctx, x: float, y: float, theta: float, near: bool, slot: int,
                   k: int) -> None:
    """:func:`~emcsim.control.mpc.plan_servers` on the samples already in ``ctx.idx``,
    ``ctx.offs`` (a prior's), at the pose of the tick whose segment is ``segs[slot]``."""
    plan_servers(ctx.a, x, y, theta, near, ctx.segs[slot], ctx.idx, ctx.offs[:k + 1],
                 ctx.out_j, ctx.out_cost, ctx.out_allc, ctx.ssc)


@nb.njit(cache=True)
def _serve(ctx, x: float, y: float, theta: float, near: bool, slot: int, k: int) -> int:
    """:func:`plan_servers_uniform` for the ``k`` servers of ``ctx.srv``, ``ctx.cnt`` at
    the pose of the tick whose segment is ``segs[slot]``."""
    return plan_servers_uniform(ctx.a, x, y, theta, near, ctx.segs[slot], ctx.buf, ctx.pos,
                                ctx.end, ctx.srv, ctx.cnt, k, ctx.K, ctx.idx, ctx.offs,
                                ctx.out_j, ctx.out_cost, ctx.out_allc, ctx.ssc)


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
    """The requests of one agent tick.

    ``segs[slot]`` of the agent and ``near`` are the reference segment and the weight
    choice of the broadcast pose (the agent's own plan computed them); ``inbox`` holds the
    replies that arrived in time as ``(rtt, replies)`` groups in arrival order, ``n_in``
    counts them; a reply is ``(j, cost, all_collide, (server, samples))``.
    """

    __slots__ = ("pose", "t0", "deadline", "t_send", "pending", "computed", "inbox", "n_in",
                 "decided", "previous", "slot", "near")

    def __init__(self, pose: tuple[float, float, float], t0: float, deadline: float,
                 t_send: float, previous: tuple[float, float, int] | None, slot: int,
                 near: bool) -> None:
        self.pose = pose
        self.previous = previous  # (x, y, j) of the previous cost-optimal primitive
        self.t0 = t0
        self.deadline = deadline
        self.t_send = t_send
        self.slot = slot
        self.near = near
        self.pending = 0
        self.computed: list[tuple[int, int]] = []
        self.inbox: list[tuple[float, list[tuple[int, float, bool, tuple[int, int]]]]] = []
        self.n_in = 0
        self.decided = False


class _Kernels:
    """The kernels of an episode, resolved to their compiled entry points
    (:func:`emcsim.control.fastcall.entry_point`): the agent loop calls them with arguments
    of fixed types, and numba's per-call typing of the arguments would cost more than a
    10-sample tick's evaluation. Resolving takes a few hundred microseconds, so the
    resolved kernels are kept per argument types (:func:`_kernels_for`)."""

    def __init__(self, a: EngineArrays, agent: _Agent, fleet: Fleet) -> None:
        x, y, th = (float(v) for v in agent.pose0)
        ctx = agent.ctx
        self.first_plan = entry_point(_first_plan, ctx, x, y, th)
        self.decide = entry_point(_decide, ctx, x, y, th, 0, False, False, 1)
        # the servers' kernels of this fleet's sampling and sensing only (each resolved
        # kernel is a compiled library in memory)
        self.serve = self.serve_samples = self.take_samples = None
        self.plan_tick_regions = plan_tick_regions
        if not fleet.n:
            return
        if fleet.known is None:
            if fleet.plain:
                self.serve = entry_point(_serve, ctx, x, y, th, False, 0, 0)
            else:
                self.serve_samples = entry_point(_serve_samples, ctx, x, y, th, False, 0, 0)
            return
        idx, offs, rows = agent._idx, agent._offsets, fleet.sample_rows
        if fleet.plain:
            self.take_samples = entry_point(take_samples, rows.buf, rows.pos, rows.end,
                                            agent._srv, agent._cnt, 0, fleet.K, idx, offs)
        self.plan_tick_regions = entry_point(plan_tick_regions, a, fleet.known[0], x, y, th,
                                             idx[:1], agent.sc_server)


#: Resolved kernels by the numba type of the agent's arrays (which holds every argument
#: type but the region maps'), the type of the servers' region maps (if any), and the
#: fleet's sampling (uniform or a prior) and size (none or some).
_KERNELS: dict[tuple, _Kernels] = {}


def _kernels_for(a: EngineArrays, agent: _Agent, fleet: Fleet) -> _Kernels:
    """The :class:`_Kernels` of an agent's argument types (resolved on first use)."""
    regions = fleet.known is not None and fleet.n > 0
    key = (nb.typeof(agent.ctx), nb.typeof(fleet.known[0]) if regions else None, fleet.plain,
           fleet.n > 0)
    got = _KERNELS.get(key)
    if got is None:
        got = _KERNELS[key] = _Kernels(a, agent, fleet)
    return got


class _Agent:
    """One agent's replan loop and its request callbacks."""

    def __init__(self, env: simpy.Environment, a: EngineArrays, fleet: Fleet,
                 pose0: np.ndarray, local: np.ndarray, period: float, trace: bool,
                 sc_agent: Scratch, sc_server: Scratch, kernels: _Kernels | None) -> None:
        self.env, self.a, self.fleet, self.kernels = env, a, fleet, kernels
        self.pose0, self.local, self.period, self.trace = pose0, local, period, trace
        self.sc_agent, self.sc_server = sc_agent, sc_server
        self.out = EmpcOutcome()
        n = max(fleet.n, 1)
        cap = fleet.max_samples * n
        h = a.bx.shape[1]
        self.segs = np.empty((2, h, 2))  # the reference segments of two consecutive ticks
        self._idx = np.empty(max(cap, 1), dtype=np.int64)
        self._offsets = np.zeros(n + 1, dtype=np.int64)
        self._srv = np.zeros(n, dtype=np.int64)
        self._cnt = np.zeros(n, dtype=np.int64)
        self._j = np.empty(n, dtype=np.int64)
        self._cost = np.empty(n)
        self._allc = np.empty(n, dtype=np.bool_)
        rows = fleet.sample_rows
        self.ctx = agent_arrays(a, np.ascontiguousarray(local), self.segs, sc_agent, sc_server,
                                rows.buf, rows.pos, rows.end, self._srv, self._cnt, self._idx,
                                self._offsets, self._j, self._cost, self._allc, fleet.K)

    # -- request path (callbacks, no generators) ---------------------------
    def _arrive_all(self, tick: _Tick, servers: list[int], _: Event | None = None) -> None:
        """Requests of ``tick`` reach ``servers`` now (in this order).

        The computations that end at the send time are one event (they were entered
        together, so it takes their place among the events of that instant); a reply whose
        budget is done earlier gets its own event; the event-driven processor gives one
        event per request."""
        env = self.env
        now = env.now
        at_send, ends, events = self.fleet.requests(servers, tick.t_send, tick.previous,
                                                    _EARLY)
        for t_end, i, code in ends:
            _Call(env, t_end - now, partial(self._computed, tick, i, code))
        for i, ev in events:
            ev.callbacks.append(lambda e, i=i: self._computed(tick, i, e.value))
        if at_send:
            _Call(env, max(tick.t_send - now, 0.0), partial(self._computed_all, tick, at_send))

    def _computed_all(self, tick: _Tick, batch: list[tuple[int, int]],
                      _: Event | None = None) -> None:
        """:meth:`_computed` for computations that all end now, at the send time (the
        tick's replies cannot be complete before the last of them)."""
        computed = tick.computed
        for i, code in batch:
            if code > 0:
                computed.append((i, code))
            else:
                tick.pending -= 1
                if code < 0:
                    self.out.net.queue_wait += 1
                else:
                    self.out.net.no_window += 1
        if computed and len(computed) == tick.pending:
            self._send(tick, computed)
            tick.computed = []
            tick.pending = 0

    def _computed(self, tick: _Tick, i: int, code: int, _: Event | None = None) -> None:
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
        """The servers of ``computed`` evaluate their samples at the broadcast pose and send
        their best; a downlink delivery per instant (replies arriving together are one
        event)."""
        fleet, kern = self.fleet, self.kernels
        x, y, th = tick.pose
        k = len(computed)
        srv, cnt, idx, offs = self._srv, self._cnt, self._idx, self._offsets
        out_j, out_cost, out_allc, sc = self._j, self._cost, self._allc, self.sc_server
        for s, (i, n) in enumerate(computed):
            srv[s] = i
            cnt[s] = n
        if fleet.plain and fleet.known is None:  # uniform samples, one call for all
            while True:
                s = kern.serve(self.ctx, x, y, th, tick.near, tick.slot, k)
                if s < 0:
                    break
                fleet.sample_rows.refill(computed[s][0], computed[s][1])
        else:
            if fleet.plain:
                rows = fleet.sample_rows
                while True:
                    s = kern.take_samples(rows.buf, rows.pos, rows.end, srv, cnt, k, fleet.K,
                                          idx, offs)
                    if s < 0:
                        break
                    rows.refill(computed[s][0], computed[s][1])
            else:
                pos = 0
                for s, (i, n) in enumerate(computed):
                    fleet.server_samples(i, x, y, idx[pos:pos + n])
                    pos += n
                    offs[s + 1] = pos
            if fleet.known is None:
                kern.serve_samples(self.ctx, x, y, th, tick.near, tick.slot, k)
            else:  # localized sensing: each server predicts with the regions it knows
                for s, (i, _) in enumerate(computed):
                    out_j[s], out_cost[s], out_allc[s] = kern.plan_tick_regions(
                        self.a, fleet.known[i], x, y, th, idx[offs[s]:offs[s + 1]], sc)
        js, costs, allcs = out_j[:k].tolist(), out_cost[:k].tolist(), out_allc[:k].tolist()
        downlinks = fleet.downlinks
        lat = [next(downlinks[i]) for i, _ in computed]
        down = lat[0]
        if 0.0 < down < _INF and lat.count(down) == k:  # the usual case: one delivery
            _Call(self.env, down, partial(self._deliver_all, tick,
                                          list(zip(js, costs, allcs, computed, strict=True))))
            return
        downs: dict[float, list[tuple[int, float, bool, tuple[int, int]]]] = {}
        for s, down in enumerate(lat):
            if down == _INF:
                self.out.net.downlink_lost += 1
            elif down == 0.0:
                self._deliver(tick, (js[s], costs[s], allcs[s], computed[s]))
            elif down in downs:
                downs[down].append((js[s], costs[s], allcs[s], computed[s]))
            else:
                downs[down] = [(js[s], costs[s], allcs[s], computed[s])]
        for down, replies in downs.items():  # replies arriving together: one event
            _Call(self.env, down, partial(self._deliver_all, tick, replies))

    def _deliver_all(self, tick: _Tick, replies: list, _: Event | None = None) -> None:
        now = self.env.now
        if tick.decided or now > tick.deadline:
            self.out.net.downlink_late += len(replies)  # discarded: too late to matter
            return
        tick.inbox.append((now - tick.t0, replies))
        tick.n_in += len(replies)

    def _deliver(self, tick: _Tick, reply: tuple[int, float, bool, tuple[int, int]]) -> None:
        if tick.decided or self.env.now > tick.deadline:
            self.out.net.downlink_late += 1  # discarded: it cannot change the action
            return
        tick.inbox.append((self.env.now - tick.t0, [reply]))
        tick.n_in += 1

    def _uplinks(self, tick: _Tick, avail: list[int], lat: list[float]) -> None:
        """Requests of ``tick`` to ``avail`` with uplink latencies ``lat``: lost, late (at or
        after the send time) or delivered; deliveries at the same instant are one event
        (the HARQ ladder makes most of a tick's uplinks arrive together), the servers in
        their order."""
        net, t0, t_send = self.out.net, tick.t0, tick.t_send
        ups: dict[float, list[int]] = {}
        pending = 0
        for i, up in zip(avail, lat, strict=True):
            if up == _INF:
                net.uplink_lost += 1
            elif t0 + up >= t_send:
                net.uplink_late += 1
            else:
                pending += 1
                if up in ups:
                    ups[up].append(i)
                else:
                    ups[up] = [i]
        tick.pending = pending
        now_servers = ups.pop(0.0, None)
        if now_servers is not None:
            self._arrive_all(tick, now_servers)
        for up, servers in ups.items():
            _Call(self.env, up, partial(self._arrive_all, tick, servers))

    # -- the replan loop -----------------------------------------------------
    def run(self, start_delay: float) -> simpy.events.Generator:
        env, fleet, out = self.env, self.fleet, self.out
        net = out.net
        if start_delay > 0:
            yield env.timeout(start_delay)
        x, y, th = (float(v) for v in self.pose0)
        trace = self.trace
        if trace:
            out.poses.append((x, y, th))
        local = self.local
        n_ticks = local.shape[0]
        c_local = local.shape[1]
        period, guard = self.period, fleet.guard
        previous = None
        uplinks = fleet.uplinks
        reachable, available, everyone = fleet.reachable, fleet.available, fleet.p >= 1.0
        arrive = self._arrive_all
        decide, ctx = self.kernels.decide, self.ctx
        rtts = net.rtts
        requests = [0] * fleet.n  # per server, for the trace
        replies = [0] * fleet.n
        # counters kept in locals in the loop, written to ``net`` / ``out`` at the end
        n_req = n_unavail = n_with_reply = n_replies = 0
        samples = edge_samples = blind_ticks = 0
        cost_to_go = path_length = 0.0
        min_clear = math.inf
        region_ticks = [0, 0, 0]
        t = 0
        if n_ticks:
            j, cost, blind, near = self.kernels.first_plan(ctx, x, y, th)
        for t in range(n_ticks):
            t0 = env.now
            deadline = t0 + period
            t_send = deadline - guard
            tick = _Tick((x, y, th), t0, deadline, t_send, previous, t & 1, near)
            reach = reachable(x, y)
            avail = reach if everyone else available(reach)
            n_unavail += len(reach) - len(avail)
            n_req += len(avail)
            if avail:
                for i in avail:
                    requests[i] += 1
                lat = [next(uplinks[i]) for i in avail]
                up = lat[0]
                if t0 + up < t_send and lat.count(up) == len(lat):  # the usual case
                    tick.pending = len(avail)
                    if up == 0.0:
                        self._arrive_all(tick, avail)
                    else:
                        _Call(env, up, partial(arrive, tick, avail))
                else:
                    self._uplinks(tick, avail, lat)
            samples += c_local
            yield _Decision(env, period)
            tick.decided = True
            if tick.inbox:
                n_with_reply += 1
                for rtt, group in tick.inbox:  # arrival order; ties keep the earlier
                    for rj, rcost, rallc, (ri, n) in group:
                        replies[ri] += 1
                        edge_samples += n
                        rtts.append(rtt)
                        blind = blind and rallc
                        if rcost < cost:
                            j, cost = rj, rcost
                n_replies += tick.n_in
            previous = (x, y, j)  # broadcast with the next state (paper II-B3)
            # the decision's step, and the next tick's local plan at the new pose
            nx, ny, nth, c, clear, reason, region, j2, cost, blind2, near = decide(
                ctx, x, y, th, j, blind, tick.near, t + 1)
            region_ticks[region] += 1
            path_length += math.hypot(nx - x, ny - y)
            x, y, th = nx, ny, nth
            cost_to_go += c
            blind_ticks += blind
            if clear < min_clear:
                min_clear = clear
            if trace:
                out.poses.append((x, y, th))
                out.chosen.append(j)
                out.step_cost.append(c)
                out.replies_per_tick.append(tick.n_in)
            j, blind = j2, blind2
            if reason != REASON_RUNNING:
                out.reason = reason
                t += 1
                break
        else:
            t = n_ticks
        out.ticks = t
        out.samples = samples + edge_samples
        out.cost_to_go = cost_to_go
        out.path_length = path_length
        out.blind_ticks = blind_ticks
        out.min_clearance = min_clear
        out.region_ticks = region_ticks
        net.requests, net.unavailable = n_req, n_unavail
        net.ticks_with_reply, net.replies, net.edge_samples = n_with_reply, n_replies, edge_samples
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
             routes: list[tuple[EngineArrays, np.ndarray]] | None = None,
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

    Returns
    -------
    outcomes : list of EmpcOutcome
        One per agent, agent 0 first.
    trace : EpisodeTrace or None
    """
    env = simpy.Environment() if env is None else env
    fleet = fleet_for(env, scenario, world, seed, prior)  # layout in the engine frame
    if on_fleet is not None:
        on_fleet(fleet)
    h = world.library.H
    agents = []
    procs = []
    starts = agent_starts(scenario, seed, len(local))
    kernels = None
    sc_server = make_scratch(h, fleet.max_samples * max(fleet.n, 1))  # shared: calls are
    for k, samples in enumerate(local):                                # synchronous
        ak, pose = (a, world.framed.start_pose) if routes is None else \
            routes[k % len(routes)]
        ag = _Agent(env, ak, fleet, pose, samples, scenario.mpc.replan_period_s,
                    trace and k == 0, make_scratch(h, scenario.mpc.c), sc_server, kernels)
        if kernels is None:
            kernels = ag.kernels = _kernels_for(a, ag, fleet)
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
