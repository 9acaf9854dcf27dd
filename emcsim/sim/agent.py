"""One E-MPC agent as a SimPy process: its replan loop and its requests' events (paper
II-B1, III-B, IV-B, IV-E).

At each tick ``t0`` the agent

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
deliveries are plain timeouts with callbacks (no generator per request); a tick's
per-server bookkeeping lives in arrays (:mod:`emcsim.sim.agent_kernels`), so each of its
four events costs one kernel call: the uplink draws and request counts, the computations
on arrival (servers known on arrival), the servers' samples, their evaluation against the
reference segment and weights that the agent computed for the same broadcast pose and the
downlink draws, and the merge of the replies in time with the decision's step and the next
local plan; the kernels are called through their compiled entry points; random draws come
from per-stream blocks. A lone agent's servers see nothing else before the send time, so its
replies are evaluated on arrival and the send time is no event of its own: the delivery is
scheduled at the instant it would have had (:meth:`AgentProcess._serve_ahead`), three events
a tick; replies that do not arrive together get each instant's delivery scheduled then too
(:meth:`~emcsim.sim.deliveries.Deliveries._downlinks_ahead`; the replies' deliveries are
:mod:`emcsim.sim.deliveries`). The deadline's event is one object for all of an agent's ticks,
scheduled anew each tick.
"""

from __future__ import annotations

import math
from functools import partial

import numpy as np
import simpy
from simpy.events import NORMAL, Event

from emcsim.control.engine_ref import engine_ref, scratch_ref
from emcsim.control.mpc import (
    REASON_RUNNING,
    EngineArrays,
    Scratch,
)
from emcsim.network.fleet import Fleet, split_ends
from emcsim.sim import agent_kernels as ak
from emcsim.sim.agent_arrays import agent_arrays, prior_fields
from emcsim.sim.agent_entries import AgentKernels, bank_decide_entry, bank_entries
from emcsim.sim.deliveries import Deliveries
from emcsim.sim.list_path import EARLY as _EARLY
from emcsim.sim.list_path import ListPath
from emcsim.sim.tick import DECISION_PRIORITY, Call, Decision, EmpcOutcome, Tick

__all__ = ["DECISION_PRIORITY", "AgentProcess", "EmpcOutcome"]  # two from emcsim.sim.tick


class AgentProcess(ListPath, Deliveries):
    """One agent's replan loop (:meth:`run`, a SimPy process) and its requests' callbacks.

    Parameters
    ----------
    env : simpy.Environment
    a : EngineArrays
        The engine arrays of the agent's route.
    fleet : Fleet
        The servers, shared by every agent of the episode.
    pose0 : ndarray, shape (3,)
        Start pose (engine frame).
    local : ndarray, shape (T_max, c)
        The agent's local samples, tick by tick.
    period : float
        Replan period ``T``, s.
    trace : bool
        Keep the per-tick trace in :attr:`out`.
    sc_agent, sc_server : Scratch
        The agent's scratch, and the servers' (shared: kernel calls are synchronous).
    kernels : AgentKernels or None
        The episode's resolved kernels (:func:`~emcsim.sim.agent_entries.kernels_for`);
        None for the first agent, which resolves them.

    Attributes
    ----------
    out : EmpcOutcome
        Filled when :meth:`run` ends.
    """

    def __init__(self, env: simpy.Environment, a: EngineArrays, fleet: Fleet,
                 pose0: np.ndarray, local: np.ndarray, period: float, trace: bool,
                 sc_agent: Scratch, sc_server: Scratch, kernels: AgentKernels | None) -> None:
        self.env, self.a, self.fleet, self.kernels = env, a, fleet, kernels
        self.pose0, self.local, self.period, self.trace = pose0, local, period, trace
        self.sc_agent, self.sc_server = sc_agent, sc_server
        self.out = EmpcOutcome()
        self._rtts = self.out.net.rtts  # the replies' round trips, s
        #: the servers' samples are drawn inside the kernels: uniform, or from the
        #: observation history (the Laplace rule's counts live in Python)
        self.kernel_samples = fleet.laplace is None and (fleet.plain or fleet.prior is not None)
        #: a tick whose requests all arrive together at servers known on arrival
        #: (exclusive or FIFO), sampled in the kernels and without region maps, takes the
        #: array path end to end
        self.array_path = fleet.arrays and self.kernel_samples and fleet.known is None
        #: the episode's only agent: on the array path its replies are evaluated on arrival
        #: (:meth:`_serve_ahead`), and without distance bands on the downlink (whose rows
        #: are prepared in Python before the replies are served) a tick's requests are
        #: entered and served in one kernel call (:meth:`_arrive_alone`)
        self.alone = fleet.agents == 1
        self._enter_bank = self._enter_serve = None  # resolved at the first FIFO arrival
        #: the FIFO servers' bank (None: exclusive servers)
        self._bank = None if fleet.exclusive else fleet.bank
        n = max(fleet.n, 1)
        cap = fleet.max_samples * n
        h = a.bx.shape[1]
        #: a link's latency depends on the distance to the server (distance bands): its
        #: rows are prepared at the broadcast pose before a kernel reads them
        self.banded_up, self.banded_down = fleet.up.banded, fleet.down.banded
        self.segs = np.empty((2, h, 2))  # the reference segments of two consecutive ticks
        self._idx = np.empty(max(cap, 1), dtype=np.int64)
        self._offsets = np.zeros(n + 1, dtype=np.int64)
        self._srv = np.zeros(n, dtype=np.int64)
        self._cnt = np.zeros(n, dtype=np.int64)
        self._j = np.empty(n, dtype=np.int64)
        self._cost = np.empty(n)
        self._allc = np.empty(n, dtype=np.bool_)
        self._lat = np.empty(n)
        self._dlat = np.empty(n)
        self._order = np.zeros(n, dtype=np.int64)
        self._req = np.zeros(n, dtype=np.int64)
        self._rep = np.zeros(n, dtype=np.int64)
        self._stats = np.zeros(ak.N_STATS, dtype=np.int64)
        self._acc = np.zeros(ak.N_ACC)
        self._acc[ak.MIN_CLEAR] = math.inf
        self._a_srv = np.zeros(n, dtype=np.int64)
        self._a_code = np.zeros(n, dtype=np.int64)
        self._a_tend = np.zeros(n)
        self._rows = np.arange(n, dtype=np.int64)
        rows, up, down = fleet.sample_rows, fleet.up, fleet.down
        self.ctx = agent_arrays(
            engine_ref(a), np.ascontiguousarray(local), self.segs, scratch_ref(sc_agent),
            scratch_ref(sc_server),
            rows.buf, rows.pos, rows.end, self._srv, self._cnt, self._idx, self._offsets,
            self._j, self._cost, self._allc, fleet.K, up.buf, up.pos, up.end, down.buf,
            down.pos, down.end, self._lat, self._dlat, self._order, self._req, self._rep,
            self._stats, self._a_srv, self._a_code, self._a_tend, self._acc, fleet.caps,
            fleet.needs,
            float(fleet.period), int(fleet.budget), *prior_fields(fleet), fleet.cell_r,
            fleet.cell_at, fleet.cell_n, fleet.cell_srv, fleet.cell_fill,
            np.empty(n, dtype=np.int64), *fleet.cell_cov)

    # -- request path (callbacks, no generators) ---------------------------
    def _arrive(self, tick: Tick) -> None:
        """The requests of ``tick`` reach its servers (``tick.servers``, ``tick.srv``) now,
        all together (the tick is this event): on the array path their computations are
        entered in one call and, when all end at the send time, sent in one event
        (:meth:`_send_batch`)."""
        servers, srv = tick.servers, tick.srv
        if not self.array_path:
            self._arrive_all(tick, servers)
            return
        now = self.env.now
        t_send = tick.t_send
        limit = t_send - _EARLY
        bank = self._bank
        if bank is None:
            n_early = self.kernels.arrive_exclusive(self.ctx, srv, now, t_send, limit)
        else:  # entered into the bank, and (none early) copied into a_srv, a_code
            arrays = bank.ctx if bank.ctx is not None else bank.arrays()
            if self._enter_bank is None:
                self._enter_bank, self._enter_serve = bank_entries(self.ctx, arrays)
            n_early = self._enter_bank(self.ctx, arrays, srv, now, t_send, limit)
        self._entered(tick, servers, srv, now, t_send, limit, n_early)

    def _entered(self, tick: Tick, servers: list[int], srv: np.ndarray, now: float,
                 t_send: float, limit: float, n_early: int) -> None:
        """The rest of an arrival on the array path whose requests a kernel entered and
        found ``n_early`` of them ending before ``limit``; below 0 (FIFO servers) a draw is
        needed first (:meth:`~emcsim.network.fifo_bank.FifoBank.resume`). None early: the
        replies are sent together at the send time (a lone agent's evaluated now,
        :meth:`_serve_ahead`); else each computation's end is its event."""
        k = len(servers)
        bank = self._bank
        if bank is None:
            code, tend = self._a_code, self._a_tend
        else:
            if n_early < 0:
                n_early = bank.resume(n_early, k, now, t_send, limit)
                if not n_early:
                    self._a_srv[:k] = srv
                    self._a_code[:k] = bank.code[:k]
            code, tend = bank.code, bank.tend
        if not n_early:
            wait = max(t_send - now, 0.0)
            if self.alone:
                self._serve_ahead(tick, k, now, wait)
            else:
                Call(self.env, wait, partial(self._send_batch, tick, k))
            return
        self._schedule(tick, now, *split_ends(servers, code, tend, limit), [])

    def _arrive_alone(self, tick: Tick) -> None:
        """:meth:`_arrive` of a lone agent: the computations entered and,
        when all end at the send time, served (:meth:`_serve_ahead`) in one kernel call
        (:func:`~emcsim.sim.agent_kernels.arrive_serve` for exclusive servers,
        :func:`~emcsim.sim.agent_kernels.enter_serve` for FIFO ones); on the array path,
        without distance bands on the downlink."""
        now = self.env.now
        t_send = tick.t_send
        limit = t_send - _EARLY
        x, y, th = tick.pose
        srv = tick.srv
        bank = self._bank
        if bank is None:
            r, st, m, down, qw, nw = self._arrive_serve(
                self.ctx, srv, now, t_send, limit, x, y, th, tick.near, tick.slot)
        else:
            arrays = bank.ctx if bank.ctx is not None else bank.arrays()
            if self._enter_serve is None:
                self._enter_bank, self._enter_serve = bank_entries(self.ctx, arrays)
            r, st, m, down, qw, nw = self._enter_serve(
                self.ctx, arrays, srv, now, t_send, limit, x, y, th, tick.near, tick.slot)
        self._served(tick, now, r, st, m, down, qw, nw)

    def _arrive_served(self, tick: Tick, _: Event | None = None) -> None:
        """:meth:`_arrive_alone` of requests whose kernel call the decision before made
        (:func:`~emcsim.sim.agent_kernels.decide_serve` for exclusive servers,
        :func:`~emcsim.sim.agent_kernels.decide_enter` for FIFO ones; its values in
        ``tick.served``).

        Where nothing is left to enter, count or refill (the usual case), this is
        :meth:`_served`'s last step inlined: the replies' delivery
        (:meth:`_deliver_ahead`)."""
        now = self.env._now  # Environment.now's value, without its property call
        r, st, m, down, qw, nw = tick.served
        if r or st >= 0 or qw or nw:
            self._served(tick, now, r, st, m, down, qw, nw)
            return
        tick.pending = 0
        tick.nr = m
        if m:
            t_send = tick.t_send
            self._deliver_ahead(tick, m, down if st == -1 else -1.0, now,
                                t_send - now if t_send > now else 0.0)

    def _arrive_groups(self, tick: Tick, lat: list[float]) -> None:
        """Requests of ``tick`` with uplink latencies ``lat`` that differ, whose computations
        the decision's kernel entered at their arrivals and served
        (:func:`~emcsim.sim.agent_kernels.arrive_groups`, its values in ``tick.served``):
        the lost and late are counted now, as :meth:`_uplinks` counts them
        (:meth:`_by_arrival`); each other arrival instant is an event, the last of them
        the one that sends (:meth:`_arrive_served`)."""
        ups = self._by_arrival(tick, range(len(lat)), lat)
        if not ups:
            return
        *before, last = sorted(ups)
        env = self.env
        for up in before:
            if up != 0.0:
                Call(env, up, self._arrived)
        if last == 0.0:
            self._arrive_served(tick)
        else:
            tick.callbacks = [self._arrive_served]
            env.schedule(tick, NORMAL, last)

    def _arrived(self, _: Event) -> None:
        """An arrival of :meth:`_arrive_groups` before the last: what it starts was entered
        with its instant in the decision's kernel."""

    def _served(self, tick: Tick, now: float, r: int, st: int, m: int, down: float, qw: int,
                nw: int) -> None:
        """The rest of :meth:`_arrive_alone` after its kernel call returned ``r, st, m,
        down, qw, nw`` (:func:`~emcsim.sim.agent_kernels.arrive_serve`'s values) at
        ``now``."""
        t_send = tick.t_send
        if r:  # not served: some end early, or (FIFO) a draw is needed first
            self._entered(tick, tick.servers, tick.srv, now, t_send, t_send - _EARLY, r)
            return
        if qw or nw:
            net = self.out.net
            net.queue_wait += qw
            net.no_window += nw
        if st >= 0:  # a row to refill first: the rest as the send event would
            m, down = self._serve_batch(tick, m, st)
        else:
            tick.pending = 0
            tick.nr = m
            if st != -1:
                down = -1.0
        if m:
            self._deliver_ahead(tick, m, down, now, t_send - now if t_send > now else 0.0)

    def _send_batch(self, tick: Tick, k: int, _: Event | None = None) -> None:
        """At the send time, the computations of :meth:`_arrive` (all of the tick's) end:
        their replies are the tick's rows, evaluated and sent in one kernel call
        (:func:`~emcsim.sim.agent_kernels.serve_batch`)."""
        m, down = self._serve_batch(tick, k)
        if m:
            self._send_rows(tick, m, down)

    def _serve_ahead(self, tick: Tick, k: int, now: float, wait: float) -> None:
        """:meth:`_send_batch` for a lone agent, on arrival: its computations are known
        (nothing else reaches its servers before the send time, and nothing else draws
        from their sample and downlink rows), so the replies are evaluated now and their
        delivery, the event that matters, is scheduled at the instant the send event's
        delivery would have: ``(now + wait) + down``, in SimPy's arithmetic. Where that
        instant is not ``now`` plus a delay in floating point, or the replies do not
        arrive together, the send time keeps its own event."""
        m, down = self._serve_batch(tick, k)
        if m:
            self._deliver_ahead(tick, m, down, now, wait)

    def _serve_batch(self, tick: Tick, k: int, refill: int = -1) -> tuple[int, float]:
        """The kernel calls of :meth:`_send_batch` (refilling rows as asked): the replies,
        and their common downlink latency (-1 where they do not arrive together:
        :func:`~emcsim.sim.agent_kernels.serve_batch`'s status -2). ``refill >= 0``: a
        call before returned that status for ``k`` replies (its misses dropped)."""
        x, y, th = tick.pose
        serve, ctx, net = self.kernels.serve_batch, self.ctx, self.out.net
        if self.banded_down:
            self.fleet.down.prepare(self._a_srv[:k], x, y)
        st, m = refill, k
        while True:
            if st >= 0:
                k = m  # the misses are gone: calling again repeats nothing
                if st < m:
                    self.fleet.sample_rows.refill(int(self._a_srv[st]), int(self._a_code[st]))
                else:
                    self.fleet.down.refill(int(self._a_srv[st - m]))
            st, m, down, qw, nw = serve(ctx, x, y, th, tick.near, tick.slot, k)
            net.queue_wait += qw
            net.no_window += nw
            if st < 0:
                break
        tick.pending = 0
        tick.nr = m
        return m, (down if st == -1 else -1.0)

    # -- the replan loop -----------------------------------------------------
    def run(self, start_delay: float) -> simpy.events.Generator:
        """The replan loop from ``start_delay`` s on, until the agent stops (goal,
        collision, timeout or its last tick); then :attr:`out` holds its outcome."""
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
        reach_of, available, everyone = fleet.reach, fleet.available, fleet.p >= 1.0
        fused = self.array_path and self.alone and not self.banded_down
        arrive, lat = (self._arrive_alone if fused else self._arrive), self._lat
        kernels = self.kernels  # each resolved (compiled on a cold cache) when first read
        self._arrive_serve = kernels.arrive_serve
        uplinks, ctx = kernels.uplinks, self.ctx
        has_servers, banded_up = fleet.n > 0, self.banded_up
        # the next tick's requests drawn in the decision's kernel where the fleet keeps its
        # table of cells (Fleet._cell_table); ``key`` >= 0: they were
        fused_up = has_servers and fleet.cell_r != 0
        cells, table_cell, key = fleet.cells, fleet.table_cell, -1
        # a lone agent's exclusive servers: the next tick's arrival served in the
        # decision's kernel too (decide_serve); ``early`` >= 0: it was, with these values
        ahead = (fused and fused_up and self._bank is None
                 and kernels.decide_serve is not None)
        decide_serve = kernels.decide_serve if ahead else None
        # and a lone agent's FIFO servers: the next tick's requests entered into the bank
        # in the decision's kernel (decide_enter); the bank's arrays read at each call
        # (a longer sojourn log rebuilds them)
        bank = self._bank
        ahead_bank = fused and fused_up and bank is not None
        decide_enter = bank_decide_entry(ctx, bank.arrays()) if ahead_bank else None
        decide_up = kernels.decide_up if fused_up and not (ahead or ahead_bank) else None
        decide = None if fused_up else kernels.decide
        arrive_served = self._arrive_served
        early = st = m = qw = nw = -1
        entered = False  # the next tick's requests were entered in the decision's kernel
        down = 0.0
        schedule = env.schedule
        decision = None  # the deadline's event, one object for every tick
        no_servers: list[int] = []
        no_srv = self._srv[:0]
        # counters kept in locals in the loop (and the decisions' in the kernels' ``stats``,
        # ``acc``), written to ``net`` / ``out`` at the end
        n_req = n_unavail = samples = 0
        path_length = 0.0
        t = 0
        if n_ticks:
            near = kernels.first_plan(ctx, x, y, th)
        for t in range(n_ticks):
            t0 = env._now  # Environment.now's value, without its property call
            deadline = t0 + period
            t_send = deadline - guard
            if has_servers:
                if key >= 0:  # the requests drawn with the decision before (decide_up)
                    got = cells.get(key)  # (or the kernel found the cell: Fleet.table_cell)
                    avail, srv = got if got is not None else table_cell(key)
                else:
                    reach, srv = reach_of(x, y)
                    if everyone:
                        avail = reach
                    else:
                        avail = available(reach)
                        srv = np.array(avail, dtype=np.int64)
                        n_unavail += len(reach) - len(avail)
                tick = Tick(env, (x, y, th), t0, deadline, t_send, previous, t & 1, near,
                            avail, srv)
                k = len(avail)
                if k:
                    n_req += k
                    if key < 0:
                        entered = False
                        if banded_up:
                            fleet.up.prepare(srv, x, y)
                        code, up = uplinks(ctx, srv, t0, t_send)
                    while code >= 0:
                        fleet.up.refill(avail[code])
                        code, up = uplinks(ctx, srv, t0, t_send)
                    if code == -1:  # the usual case: one arrival for all
                        tick.pending = k
                        if entered:  # entered (and served) in the decision's kernel
                            tick.served = early, st, m, down, qw, nw
                            if up == 0.0:
                                arrive_served(tick)
                            else:
                                tick.callbacks = [arrive_served]
                                schedule(tick, NORMAL, up)
                        elif up == 0.0:
                            arrive(tick)
                        else:  # the tick is the arrival's event
                            tick.callbacks = [arrive]
                            schedule(tick, NORMAL, up)
                    elif entered and early == 0:  # served in the decision's kernel
                        # (arrive_groups)
                        tick.served = early, st, m, down, qw, nw
                        self._arrive_groups(tick, lat[:k].tolist())
                    else:
                        self._uplinks(tick, avail, lat[:k].tolist())
            else:
                tick = Tick(env, (x, y, th), t0, deadline, t_send, previous, t & 1, near,
                            no_servers, no_srv)
            samples += c_local
            if decision is None:
                decision = Decision(env, period)
            else:  # the tick before's, processed: scheduled anew (a new one, as Decision says)
                decision.callbacks = []
                schedule(decision, DECISION_PRIORITY, period)
            yield decision
            tick.decided = True
            na = tick.na
            # the replies in time, the decision's step, and the next tick's local plan at
            # the new pose
            if ahead:  # and the next tick's requests, and their arrival (decide_serve)
                t1 = env._now
                (j, nx, ny, nth, c, reason, near, key, code, up, early, st, m, down, qw,
                 nw) = decide_serve(ctx, x, y, th, tick.near, t + 1, na, t1,
                                    (t1 + period) - guard)
                entered = early >= 0
            elif ahead_bank:  # and their entry into the FIFO bank (decide_enter)
                t1 = env._now
                (j, nx, ny, nth, c, reason, near, key, code, up, entered, early, st, m, down,
                 qw, nw) = decide_enter(ctx, bank.ctx, x, y, th, tick.near, t + 1, na, t1,
                                        (t1 + period) - guard)
            elif fused_up:  # and the next tick's requests, to a cell of the fleet's table
                t1 = env._now
                j, nx, ny, nth, c, reason, near, key, code, up = decide_up(
                    ctx, x, y, th, tick.near, t + 1, na, t1, (t1 + period) - guard)
            else:
                j, nx, ny, nth, c, reason, near = decide(ctx, x, y, th, tick.near, t + 1, na)
            previous = (x, y, j)  # broadcast with the next state (paper II-B3)
            path_length += math.hypot(nx - x, ny - y)
            x, y, th = nx, ny, nth
            if trace:
                out.poses.append((x, y, th))
                out.chosen.append(j)
                out.step_cost.append(c)
                out.replies_per_tick.append(na)
            if reason != REASON_RUNNING:
                out.reason = reason
                t += 1
                break
        else:
            t = n_ticks
        edge_samples = int(self._stats[ak.EDGE_SAMPLES])
        out.ticks = t
        out.samples = samples + edge_samples
        stats, acc = self._stats.tolist(), self._acc.tolist()
        out.cost_to_go = acc[ak.COST_TO_GO]
        out.path_length = path_length
        out.blind_ticks = stats[ak.BLIND_TICKS]
        out.min_clearance = acc[ak.MIN_CLEAR]
        out.region_ticks = stats[ak.REGIONS:ak.REGIONS + 3]
        net.requests, net.unavailable = n_req, n_unavail
        net.ticks_with_reply, net.replies = stats[ak.WITH_REPLY], stats[ak.REPLIES]
        net.edge_samples = edge_samples
        out.server_requests = self._req[:fleet.n].copy()
        out.server_replies = self._rep[:fleet.n].copy()
        # replies still in flight when the agent stops would arrive after its last deadline
        accounted = (net.replies + net.uplink_lost + net.uplink_late + net.queue_wait
                     + net.no_window + net.downlink_lost + net.downlink_late)
        net.downlink_late += net.requests - accounted
