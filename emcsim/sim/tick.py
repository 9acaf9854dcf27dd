"""One agent tick's events and records (:mod:`emcsim.sim.agent`'s process uses them).

- :class:`Decision`, the deadline's timeout, processed after every normal event of its instant
  (:data:`DECISION_PRIORITY`), so a reply that arrives exactly at the deadline is in time;
- :class:`Call`, a timed delivery or computation end with one callback (SimPy's ``Timeout``
  without its checks and without a lambda);
- :class:`Tick`, the requests of one tick and their reply rows;
- :class:`EmpcOutcome`, what an agent process leaves behind.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import simpy
from simpy.events import NORMAL, Event

from emcsim.control.mpc import REASON_TIMEOUT
from emcsim.sim.result import NetworkCounters

__all__ = ["DECISION_PRIORITY", "Call", "Decision", "EmpcOutcome", "Tick"]

#: SimPy processes events of equal time by priority; NORMAL is 1. The agent decides last.
DECISION_PRIORITY = 2


class Decision(Event):
    """A timeout processed after all normal events of the same instant.

    One object can serve an agent's every tick: once SimPy has processed it (``callbacks``
    is None again), setting ``callbacks = []`` and scheduling it at
    :data:`DECISION_PRIORITY` makes it a new one (its place among the events of an instant
    is its scheduling's, not its creation's)."""

    def __init__(self, env: simpy.Environment, delay: float) -> None:
        self.env = env  # Event.__init__ inlined, and the two fields that Timeout sets
        self.callbacks = []
        self._ok = True
        self._value = None
        env.schedule(self, DECISION_PRIORITY, delay)


class Call(Event):
    """``env.timeout(delay)`` with ``fn`` as its one callback (Timeout's fields, without
    its checks: the delays here are never negative)."""

    def __init__(self, env: simpy.Environment, delay: float, fn: Callable) -> None:
        self.env = env
        self.callbacks = [fn]
        self._ok = True
        self._value = None
        env.schedule(self, NORMAL, delay)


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


class Tick(Event):
    """The requests of one agent tick, and the event of their arrival and of their replies'
    delivery where each is one event (a tick's usual case).

    ``segs[slot]`` of the agent and ``near`` are the reference segment and the weight
    choice of the broadcast pose (the agent's own plan computed them); ``servers`` (a list)
    and ``srv`` (an array) the servers it requests. The tick's replies are rows
    ``0 .. nr - 1`` of the agent's reply table (:mod:`emcsim.sim.agent_kernels`); those
    that arrived in time are ``order[:na]``. ``pending`` counts the requests whose
    computation has not ended, ``computed`` those that ended at the send time and wait for
    the others.

    As an event (SimPy's ``Timeout`` fields; the agent sets ``callbacks`` to its one
    callback and calls ``env.schedule``), the tick is first the arrival of all its
    requests, then (once that was processed: ``callbacks`` is None again) the delivery of
    all its replies: one object a tick instead of an event and a
    ``functools.partial`` for each. SimPy processes each scheduling as its own event, in
    the order of its insertion among events of the same instant, as it would a new one.
    ``sent``: the reply rows ``0 .. sent - 1`` its delivery brings.
    """

    __slots__ = ("pose", "t0", "deadline", "t_send", "pending", "computed", "nr", "na",
                 "decided", "previous", "slot", "near", "servers", "srv", "sent", "served",
                 "env", "callbacks")
    _ok = True  # SimPy's Timeout fields, the same for every tick
    _value = None

    def __init__(self, env: simpy.Environment, pose: tuple[float, float, float], t0: float,
                 deadline: float, t_send: float, previous: tuple[float, float, int] | None,
                 slot: int, near: bool, servers: list[int], srv: np.ndarray) -> None:
        self.env = env
        self.callbacks = None  # not scheduled
        self.pose = pose
        self.previous = previous  # (x, y, j) of the previous cost-optimal primitive
        self.t0 = t0
        self.deadline = deadline
        self.t_send = t_send
        self.slot = slot
        self.near = near
        self.servers = servers
        self.srv = srv
        self.pending = 0
        self.computed: list[tuple[int, int]] = []
        self.nr = 0
        self.na = 0
        self.sent = 0
        self.decided = False
