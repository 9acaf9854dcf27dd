"""A tick's reply deliveries, the base of :class:`~emcsim.sim.agent.AgentProcess`
(:class:`Deliveries`).

Replies leave at the send time, together (one delivery event) or at the instants of their
downlink latencies (one event an instant, rows arriving together in one); a lone car's are
scheduled on its requests' arrival at the instants the send event would have given them
(:meth:`Deliveries._deliver_ahead`). A delivery at or before the deadline is in time: its
rows join the tick's arrival order and their round trips are kept; a later one is counted
and discarded.
"""

from __future__ import annotations

import math
from functools import partial

from simpy.events import NORMAL, Event

from emcsim.sim.tick import Call, Tick

__all__ = ["Deliveries"]

_INF = math.inf


class Deliveries:
    """The reply-delivery methods of :class:`~emcsim.sim.agent.AgentProcess` (a base
    class: they read the process's environment ``env``, its outcome ``out`` and round trips
    ``_rtts``, and its reply table ``_dlat``, ``_order``, ``_rows``)."""

    def _deliver_ahead(self, tick: Tick, m: int, down: float, now: float, wait: float) -> None:
        """The delivery of :meth:`_serve_ahead`'s ``m`` replies (downlink ``down``, -1:
        they do not arrive together, :meth:`_downlinks_ahead`), whose send time is
        ``wait`` s from now."""
        if down >= 0.0:
            at = (now + wait) + down
            delay = at - now
            if now + delay == at:
                if tick.callbacks is None:  # the tick is free to be the delivery's event
                    tick.sent = m
                    tick.callbacks = [self._deliver_rows]
                    self.env.schedule(tick, NORMAL, delay)
                else:
                    Call(self.env, delay, partial(self._deliver_rows, tick, 0, m))
                return
        elif self._downlinks_ahead(tick, m, now, wait):
            return
        Call(self.env, wait, partial(self._send_rows, tick, m, down))

    def _downlinks_ahead(self, tick: Tick, k: int, now: float, wait: float) -> bool:
        """:meth:`_downlinks` of reply rows ``0 .. k - 1`` done now, ``wait`` s before
        their send time, for :meth:`_deliver_ahead`, in the same order (nothing else is
        scheduled in between: one agent): the lost are counted, the replies with a zero
        downlink are one delivery at the send time (the send event's, which delivered
        them), and each later instant's delivery is scheduled at the instant the send
        event's would have, ``(now + wait) + down`` in SimPy's arithmetic. Returns False,
        having done nothing, where such an instant is not ``now`` plus a delay in floating
        point: the send time then keeps its own event. (The rows are grouped as
        :meth:`_downlinks` groups them, written out here: a shared helper's call cost 1.7 %
        of a Fig. 8 episode's instructions.)"""
        downs: dict[float, list[int]] = {}
        zero = []
        lost = 0
        for r, down in enumerate(self._dlat[:k].tolist()):
            if down == _INF:
                lost += 1
            elif down == 0.0:
                zero.append(r)
            elif down in downs:
                downs[down].append(r)
            else:
                downs[down] = [r]
        at_send = now + wait
        delays = []
        for down in downs:
            at = at_send + down
            delay = at - now
            if now + delay != at:
                return False
            delays.append(delay)
        if lost:
            self.out.net.downlink_lost += lost
        env = self.env
        if zero:
            n = len(zero)
            if tick.callbacks is None and zero[-1] == n - 1:  # rows 0 .. n - 1: the tick
                tick.sent = n  # is free to be their delivery's event
                tick.callbacks = [self._deliver_rows]
                env.schedule(tick, NORMAL, wait)
            else:
                Call(env, wait, partial(self._deliver_list, tick, zero))
        for delay, rows in zip(delays, downs.values(), strict=True):
            Call(env, delay, partial(self._deliver_list, tick, rows))
        return True

    def _send_rows(self, tick: Tick, m: int, down: float, _: Event | None = None) -> None:
        """The tick's ``m`` evaluated replies leave now: one delivery after ``down`` s (the
        usual case), or (``down < 0``) one per instant by :meth:`_downlinks`."""
        if down >= 0.0:
            Call(self.env, down, partial(self._deliver_rows, tick, 0, m))
        else:
            self._downlinks(tick, 0, m)

    def _downlinks(self, tick: Tick, o: int, k: int) -> None:
        """Deliveries of reply rows ``o .. o + k - 1`` whose downlink latencies
        (``dlat``) differ, are lost or zero: one event per instant (replies arriving
        together are one event), in row order."""
        downs: dict[float, list[int]] = {}
        for r, down in enumerate(self._dlat[o:o + k].tolist(), start=o):
            if down == _INF:
                self.out.net.downlink_lost += 1
            elif down == 0.0:
                self._deliver_rows(tick, r, r + 1)
            elif down in downs:
                downs[down].append(r)
            else:
                downs[down] = [r]
        for down, rows in downs.items():
            Call(self.env, down, partial(self._deliver_list, tick, rows))

    def _deliver_rows(self, tick: Tick, lo: int = 0, hi: int = -1,
                      _: Event | None = None) -> None:
        """Reply rows ``lo .. hi - 1`` of ``tick`` arrive now: in time, or discarded (too
        late to matter). Called with the tick alone, the tick is the delivery's event and
        brings its first ``sent`` rows (:meth:`_deliver_ahead`)."""
        if hi < 0:
            hi = tick.sent
        now = self.env._now  # _in_time, inlined (and Environment.now's value)
        n = hi - lo
        if tick.decided or now > tick.deadline:
            self.out.net.downlink_late += n
            return
        self._rtts.extend([now - tick.t0] * n)
        na = tick.na
        if na != lo:  # the kernels set order[r] = r for the rows they wrote
            self._order[na:na + n] = self._rows[lo:hi]
        tick.na = na + n

    def _deliver_list(self, tick: Tick, rows: list[int], _: Event | None = None) -> None:
        """:meth:`_deliver_rows` of the reply rows ``rows``."""
        if not self._in_time(tick, len(rows)):
            return
        na = tick.na
        for q, r in enumerate(rows, start=na):
            self._order[q] = r
        tick.na = na + len(rows)

    def _in_time(self, tick: Tick, n: int) -> bool:
        """``n`` replies of ``tick`` arrive now: in time (their round trips are kept), or
        too late to matter (counted and discarded)."""
        now = self.env.now
        if tick.decided or now > tick.deadline:
            self.out.net.downlink_late += n
            return False
        self.out.net.rtts.extend([now - tick.t0] * n)
        return True
