"""A FIFO edge server by Lindley's workload recursion: exact and event-free.

Under FIFO, what an arriving request meets is the server's unfinished work ``V(t)`` (the
virtual waiting time): it starts after ``V`` and everything that arrives later waits behind
it. ``V`` jumps by each background job's exp(mu) work at its Poisson arrival, by the work
each request brings, and drains at rate 1 in between. So the queue needs no events of its
own: the background arrivals up to the present are drawn when a request arrives (in the
same order as :class:`emcsim.network.server.EdgeServer` draws them: gap, work, gap, work,
... after the same stationary start), and the request's start and end follow by
arithmetic. FIFO is non-preemptive and later arrivals never overtake, so everything about
a request is known when it arrives; the caller schedules the one event that matters (its
end, when the reply can be sent).

Three kinds of request (see :mod:`emcsim.network.requests`):

* :meth:`FifoWorkloadServer.anytime` -- an anytime computation: it holds the processor
  from its start until its work budget is done or its send time, whichever comes first;
* :meth:`FifoWorkloadServer.customer` -- an M/M/1 customer with its own service work: it
  waits ``V`` and is served, and later arrivals wait behind its work too; with a patience
  (a late request dropped at its send time) it reneges when its service has not ended by
  then, and adds only the work it received;
* :meth:`FifoWorkloadServer.virtual` -- a virtual customer: it experiences the wait ``V``
  and its own service, but adds no work (the delay of an M/M/1 queue loaded by the
  background alone).

This is the same FIFO M/M/1 model as the general event-driven processor (which serves the
processor-sharing and priority disciplines and the validation against theory); the tests
check that both give the same processor and departure times on the same streams.

This class is one server, interpreted: the reference. A fleet's servers run the same
recursion in arrays, a tick's requests in one kernel call
(:class:`emcsim.network.fifo_bank.FifoBank`, tested equal to this class on the same
streams).
"""

from __future__ import annotations

import math

import numpy as np
import simpy

__all__ = ["FifoWorkloadServer", "stationary_work"]

#: Standard exponentials drawn at a time from a server's load stream (numpy's
#: ``exponential(scale)`` is ``scale`` times a standard exponential: the same values as
#: one draw each, in the same order).
BLOCK = 512


def stationary_work(rng: np.random.Generator, lam: float, mu: float, start: str) -> float:
    """Unfinished work (s) of a FIFO M/M/1 queue whose background starts now: its
    stationary state when ``start == "stationary"`` and ``lam < mu`` (a geometric number
    of jobs in system, each with exp(mu) work left by memorylessness), else empty."""
    if start != "stationary" or lam >= mu:
        return 0.0
    n = int(rng.geometric(1.0 - lam / mu)) - 1
    return float(np.sum(rng.exponential(1.0 / mu, size=n))) if n else 0.0


class FifoWorkloadServer:
    """FIFO processor with M/M/1 background load, by the workload recursion.

    Parameters
    ----------
    env : simpy.Environment
    lam, mu : float
        Background arrival and service rates, 1/s (``lam = 0``: no background).
    rng : numpy.random.Generator, optional
        The server's load stream; required when ``lam > 0``.
    start : {"stationary", "empty"}
        The queue when the background starts (stationary M/M/1 state when ``lam < mu``).

    Attributes
    ----------
    agent_served : int
        Agent requests entered (any kind).
    agent_zero : int
        Anytime requests that received no processor time.
    agent_sojourns : list of float
        Sojourn (wait plus service, s) of every customer and virtual request, in arrival
        order.
    """

    def __init__(self, env: simpy.Environment, *, lam: float = 0.0, mu: float = 1.0,
                 rng: np.random.Generator | None = None, start: str = "stationary") -> None:
        if lam > 0.0 and rng is None:
            raise ValueError("rng: a numpy Generator is required when lam > 0")
        self.env, self.lam, self.mu, self.rng, self.start = env, float(lam), float(mu), rng, start
        self.v = 0.0  # unfinished work at time self.t
        self.t = 0.0
        self.next_arrival = math.inf
        self._started = False
        self._values: list[float] = []  # standard exponentials after the start, from _pos
        self._pos = 0
        self.agent_served = 0
        self.agent_zero = 0
        self.agent_sojourns: list[float] = []

    def start_background(self) -> None:
        """Start the background stream now (once), in the stationary state if stable."""
        if self._started:
            return
        self._started = True
        self.t = self.env.now
        if self.lam == 0.0:
            return
        rng = self.rng
        assert rng is not None
        self.v = stationary_work(rng, self.lam, self.mu, self.start)
        self.next_arrival = self.t + float(rng.exponential(1.0 / self.lam))
        self._new_block()

    def _new_block(self) -> None:
        """The next :data:`BLOCK` standard exponentials of the load stream."""
        assert self.rng is not None
        self._values = self.rng.standard_exponential(BLOCK).tolist()
        self._pos = 0

    def _advance(self, now: float) -> None:
        """Bring the workload to ``now``, absorbing the background arrivals before it.

        Works and gaps alternate on the load stream, exp(mu) and exp(lam): numpy's
        ``exponential(scale)`` is ``scale`` times a standard exponential, so they are taken
        from blocks of standard exponentials (the same values as one call each)."""
        mean_work, mean_gap = 1.0 / self.mu, 1.0 / self.lam
        v, t, na, pos, values = self.v, self.t, self.next_arrival, self._pos, self._values
        while na <= now:
            if pos == BLOCK:  # pairs never straddle a block (BLOCK is even)
                self._new_block()
                pos, values = 0, self._values
            a = na  # max(0.0, x) is x if x > 0.0 else 0.0
            d = v - (a - t)
            v = (d if d > 0.0 else 0.0) + mean_work * values[pos]
            t = a
            na = a + mean_gap * values[pos + 1]
            pos += 2
        self.v, self.t, self.next_arrival, self._pos = v, t, na, pos
        self.v = max(0.0, self.v - (now - self.t))
        self.t = now

    def _now(self) -> float:
        now = self.env.now
        if not self._started:
            self.start_background()
        if self.next_arrival <= now:
            self._advance(now)
        else:  # what _advance does without arrivals
            self.v = max(0.0, self.v - (now - self.t))
            self.t = now
        self.agent_served += 1
        return now

    def anytime(self, deadline_send: float, need: float = math.inf) -> tuple[float, float]:
        """Enter an anytime request now.

        Parameters
        ----------
        deadline_send : float
            The send time, s (absolute).
        need : float
            Processor time (s) that the request's sample budget takes; ``inf`` for an
            unbounded request, which holds the processor until its send time.

        Returns
        -------
        tau : float
            Processor time received, s.
        t_end : float
            When its computation ends (and the reply can be sent): ``deadline_send``, or
            earlier when the budget is done first.
        """
        now = self._now()
        start = now + self.v
        tau = max(0.0, min(deadline_send - start, need))
        self.v += tau  # it holds the processor until it is done
        self.agent_zero += tau == 0.0
        t_end = start + tau if (tau == need and start + tau < deadline_send) else deadline_send
        return tau, t_end

    def submit(self, deadline_send: float, need: float = math.inf) -> simpy.Event:
        """:meth:`anytime` as an event: it succeeds at the request's end with the
        processor time it received."""
        now = self.env.now
        tau, t_end = self.anytime(deadline_send, need)
        return self.env.timeout(max(t_end - now, 0.0), value=tau)

    def customer(self, work: float, patience: float = math.inf) -> float:
        """Enter an M/M/1 customer with ``work`` s of service now; return its departure
        time. It waits for the work ahead of it, and later arrivals wait behind it.

        With a finite ``patience`` (s; ``network.late_requests = "drop"``) the customer
        reneges: one whose service has not ended ``patience`` s after its arrival leaves
        then, and frees the processor, so it adds only the work it received,
        ``min(work, max(patience - V, 0))``, and departs at ``now + patience`` at the latest.
        """
        now = self.env.now  # _now(), inlined (the agent's hot path)
        if not self._started:
            self.start_background()
        if self.next_arrival <= now:
            self._advance(now)
        else:
            self.v = max(0.0, self.v - (now - self.t))
            self.t = now
        self.agent_served += 1
        if patience == math.inf:
            self.v += work
            sojourn = self.v
        else:
            wait = self.v
            self.v += min(work, max(patience - wait, 0.0))
            sojourn = min(wait + work, patience)
        self.agent_sojourns.append(sojourn)
        return now + sojourn

    def virtual(self, work: float) -> float:
        """The departure time of a customer with ``work`` s of service arriving now, without
        adding it to the queue (the virtual sojourn ``V(now) + work``)."""
        now = self._now()
        s = self.v + work
        self.agent_sojourns.append(s)
        return now + s
