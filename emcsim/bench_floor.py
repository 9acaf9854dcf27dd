"""The SimPy floor of ``emcsim bench``: bare timeouts a second on this machine, the unit in
which every episode figure is also given (``event equivalents``: a tick costs as much time
as that many bare events), so that figures from machines of different speed, or from one
machine under different load, compare.

A ratio of two figures taken tens of seconds apart moves with the host's load, which drifts
on the scale of seconds; a ratio of an episode to a short floor run taken beside it (a
*paired* floor) moves much less.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import simpy

__all__ = ["PAIRED_FLOOR", "Paired", "between_floors", "floor_runs", "paired_floor",
           "simpy_floor"]

#: Bare timeouts of a paired floor run (about 20 ms, as long as an E-MPC episode).
PAIRED_FLOOR = 30_000


def simpy_floor(n: int = 100_000, repeats: int = 5) -> float:
    """SimPy's floor on this machine: bare timeouts per second.

    One process in a fresh :class:`simpy.Environment` yields ``n`` timeouts one after
    another (each is created, scheduled, processed and resumes the process: what the
    cheapest event of a simulation costs); the median rate of ``repeats`` runs.
    """
    return statistics.median(floor_runs(n, repeats))


def floor_runs(n: int, repeats: int) -> list[float]:
    """The rates (bare timeouts per second) of ``repeats`` floor runs of ``n`` timeouts."""
    rates = []
    for _ in range(repeats):
        env = simpy.Environment()

        def loop(env: simpy.Environment):
            for _ in range(n):
                yield env.timeout(1.0)

        env.process(loop(env))
        t = time.perf_counter()
        env.run()
        rates.append(n / (time.perf_counter() - t))
    return rates


def paired_floor() -> float:
    """One short floor run (:data:`PAIRED_FLOOR` timeouts), taken beside an episode."""
    return floor_runs(PAIRED_FLOOR, 1)[0]


class Paired(NamedTuple):
    """An episode timed between two floor runs (:func:`between_floors`)."""

    value: Any  #: what the episode returned
    seconds: float  #: its wall time
    before: float  #: the floor run before it, bare timeouts a second
    after: float  #: the floor run after it

    @property
    def floor(self) -> float:
        """The floor beside the episode: the mean of the runs on each side of it."""
        return (self.before + self.after) / 2


def between_floors(run: Callable[[], Any]) -> Paired:
    """``run()`` timed between two short floor runs, which see the load it saw."""
    before = paired_floor()
    t = time.perf_counter()
    value = run()
    seconds = time.perf_counter() - t
    return Paired(value, seconds, before, paired_floor())
