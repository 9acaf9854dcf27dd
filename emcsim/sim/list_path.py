"""The per-request path of lists of an E-MPC agent's tick (:class:`ListPath`).

A tick whose requests do not all arrive together at servers known on arrival, or whose
samples are not drawn in the kernels, takes this path: each arrival instant is an event
(:meth:`ListPath._uplinks`), the requests enter the servers through
:meth:`~emcsim.network.fleet.Fleet.requests` (processor sharing and priority give an event
per request), the computations that end at the send time are one event, and the replies are
evaluated and sent together when the last of them has ended (:meth:`ListPath._send`). The
array path of :class:`~emcsim.sim.agent.AgentProcess` gives the same records (tested:
``test_the_array_path_gives_what_the_list_path_gives``).
"""

from __future__ import annotations

import math
from functools import partial

import simpy
from simpy.events import Event

from emcsim.sim.tick import Call, Tick

__all__ = ["EARLY", "ListPath"]

#: A computation that ends this much (s) before the send time is sent at once; the others
#: of a tick are sent together at the send time (rounding of event times stays below it).
EARLY = 1e-9

_INF = math.inf
_EARLY = EARLY


class ListPath:
    """The list path's methods of :class:`~emcsim.sim.agent.AgentProcess` (its base class:
    they read the process's environment, fleet, kernels and reply table, and deliver through
    its ``_deliver_rows`` and ``_downlinks``)."""

    def _uplinks(self, tick: Tick, avail: list[int], lat: list[float]) -> None:
        """Requests of ``tick`` to ``avail`` with uplink latencies ``lat``: lost, late (at or
        after the send time) or delivered; deliveries at the same instant are one event
        (the HARQ ladder makes most of a tick's uplinks arrive together), the servers in
        their order."""
        ups = self._by_arrival(tick, avail, lat)
        now_servers = ups.pop(0.0, None)
        if now_servers is not None:
            self._arrive_all(tick, now_servers)
        for up, servers in ups.items():
            Call(self.env, up, partial(self._arrive_all, tick, servers))

    def _by_arrival(self, tick: Tick, avail, lat: list[float]) -> dict[float, list[int]]:
        """The requests of ``tick`` to ``avail`` (uplink latencies ``lat``) that arrive
        before the send time, by latency in order of first appearance (the servers in
        their order); the lost and the late are counted, ``tick.pending`` set."""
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
        return ups

    def _arrive_all(self, tick: Tick, servers: list[int], _: Event | None = None) -> None:
        """Requests of ``tick`` reach ``servers`` now (in this order), through
        :meth:`~emcsim.network.fleet.Fleet.requests`."""
        now = self.env.now
        at_send, ends, events = self.fleet.requests(servers, tick.t_send, tick.previous,
                                                    _EARLY)
        self._schedule(tick, now, at_send, ends, events)

    def _schedule(self, tick: Tick, now: float, at_send: list[tuple[int, int]],
                  ends: list[tuple[float, int, int]],
                  events: list[tuple[int, simpy.Event]]) -> None:
        """The ends of computations entered now.

        The computations that end at the send time are one event (they were entered
        together, so it takes their place among the events of that instant); a reply whose
        budget is done earlier gets its own event; the event-driven processor gives one
        event per request."""
        env = self.env
        for t_end, i, code in ends:
            Call(env, t_end - now, partial(self._computed, tick, i, code))
        for i, ev in events:
            ev.callbacks.append(lambda e, i=i: self._computed(tick, i, e.value))
        if at_send:
            Call(env, max(tick.t_send - now, 0.0), partial(self._computed_all, tick, at_send))

    def _computed_all(self, tick: Tick, batch: list[tuple[int, int]],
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

    def _computed(self, tick: Tick, i: int, code: int, _: Event | None = None) -> None:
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

    def _send(self, tick: Tick, computed: list[tuple[int, int]]) -> None:
        """The servers of ``computed`` evaluate their samples at the broadcast pose and send
        their best, as the tick's next reply rows."""
        fleet, kern, ctx = self.fleet, self.kernels, self.ctx
        x, y, th = tick.pose
        k = len(computed)
        o = tick.nr
        tick.nr = o + k
        srv, cnt, idx, offs = self._srv, self._cnt, self._idx, self._offsets
        for s, (i, n) in enumerate(computed):
            srv[o + s] = i
            cnt[o + s] = n
        if self.kernel_samples and fleet.known is None:  # sampled and evaluated in one call
            while True:
                s = kern.serve(ctx, x, y, th, tick.near, tick.slot, o, k)
                if s < 0:
                    break
                fleet.sample_rows.refill(computed[s][0], computed[s][1])
        else:
            if self.kernel_samples:
                while True:
                    s = kern.take_samples(ctx, x, y, o, k)
                    if s < 0:
                        break
                    fleet.sample_rows.refill(computed[s][0], computed[s][1])
            else:
                pos = 0
                for s, (i, n) in enumerate(computed):
                    fleet.server_samples(i, x, y, idx[pos:pos + n])
                    pos += n
                    offs[s + 1] = pos
            if fleet.known is None:
                kern.serve_samples(ctx, x, y, th, tick.near, tick.slot, o, k)
            else:  # localized sensing: each server predicts with the regions it knows
                out_j, out_cost, out_allc, sc = self._j, self._cost, self._allc, self.sc_server
                for s, (i, _) in enumerate(computed):
                    out_j[o + s], out_cost[o + s], out_allc[o + s] = kern.plan_tick_regions(
                        self.a, fleet.known[i], x, y, th, idx[offs[s]:offs[s + 1]], sc)
        if self.banded_down:
            fleet.down.prepare(srv[o:o + k], x, y)
        while True:
            st, down = kern.downlinks(ctx, o, k)
            if st < 0:
                break
            fleet.down.refill(computed[st][0])
        if st == -1:  # the usual case: one delivery
            Call(self.env, down, partial(self._deliver_rows, tick, o, o + k))
        else:
            self._downlinks(tick, o, k)
