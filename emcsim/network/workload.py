"""A FIFO edge server by Lindley's workload recursion: exact and event-free.

Under FIFO, what an arriving request meets is the server's unfinished work ``V(t)`` (the
virtual waiting time): it starts after ``V``, holds the processor until its send time,
and everything that arrives later waits behind it. ``V`` jumps by each background job's
exp(mu) work at its Poisson arrival, by each request's processor time ``tau`` at the
request, and drains at rate 1 in between. So the queue needs no events of its own: the
background arrivals up to the present are drawn when a request arrives (in the same order
as :class:`emcsim.network.server.EdgeServer` draws them: gap, work, gap, work, ... after
the same stationary start), and the request's processor time follows by arithmetic.

This is the same FIFO M/M/1 model as the general event-driven processor (which serves the
processor-sharing and priority disciplines and the validation against theory); the tests
check that both give the same processor times on the same streams.
"""

from __future__ import annotations

import math

import numpy as np
import simpy

__all__ = ["FifoWorkloadServer"]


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
        self.agent_served = 0
        self.agent_zero = 0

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
        if self.start == "stationary" and self.lam < self.mu:
            n = int(rng.geometric(1.0 - self.lam / self.mu)) - 1
            self.v = float(np.sum(rng.exponential(1.0 / self.mu, size=n))) if n else 0.0
        self.next_arrival = self.t + float(rng.exponential(1.0 / self.lam))

    def _advance(self, now: float) -> None:
        """Bring the workload to ``now``, absorbing the background arrivals before it."""
        rng = self.rng
        while self.next_arrival <= now:
            a = self.next_arrival
            self.v = max(0.0, self.v - (a - self.t)) + float(rng.exponential(1.0 / self.mu))
            self.t = a
            self.next_arrival = a + float(rng.exponential(1.0 / self.lam))
        self.v = max(0.0, self.v - (now - self.t))
        self.t = now

    def submit(self, deadline_send: float) -> simpy.Event:
        """Enter an anytime request now; the event succeeds at ``deadline_send`` with the
        processor time it received."""
        now = self.env.now
        self.start_background()
        self._advance(now)
        tau = max(0.0, deadline_send - (now + self.v))
        self.v += tau  # it holds the processor until its send time
        self.agent_served += 1
        self.agent_zero += tau == 0.0
        return self.env.timeout(max(deadline_send - now, 0.0), value=tau)
