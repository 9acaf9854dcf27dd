"""``emcsim warmup``: compile numba's kernels ahead of time, so that no later run waits.

The first episode of an emcsim install compiles its kernels (tens of seconds; numba keeps
them in the cache, :mod:`emcsim._numba_cache`, and every later process loads them in about
a second). :func:`warm_kernels` runs one short episode of each code path that has kernels of
its own: standard MPC, E-MPC with an ideal link, with HARQ links to several servers, with an
M/M/1 background load (the FIFO bank), under processor sharing, with two cars, on icy roads,
with a Laplace sampling prior and on a city grid. Nothing is stored; the episodes' records
are not returned.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["WARMUP_PATHS", "WarmupStep", "warm_kernels"]

_SHORT = {"mpc.max_ticks": 25}

#: (what, controller, overrides) of each warm-up episode.
WARMUP_PATHS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("standard MPC", "mpc", {}),
    ("E-MPC, one ideal-link server", "empc", {"network.n_servers": 1}),
    ("E-MPC, HARQ links to 4 servers", "empc", {"network.n_servers": 4,
                                               "network.latency": 1}),
    ("E-MPC, M/M/1 background load", "empc", {"network.n_servers": 2,
                                              "network.load_lambda": 10.0,
                                              "network.load_mu": 100.0}),
    ("E-MPC, processor sharing", "empc", {"network.n_servers": 2, "network.discipline": "ps",
                                          "network.load_lambda": 10.0,
                                          "network.load_mu": 100.0}),
    ("E-MPC, two cars", "empc", {"network.n_servers": 2, "network.agents": 2}),
    ("E-MPC, icy roads", "empc", {"network.n_servers": 2, "sensing.kind": "icy"}),
    ("E-MPC, Laplace prior", "empc", {"network.n_servers": 2, "prior.mode": "laplace"}),
    ("standard MPC on a city grid", "mpc", {"world.kind": "grid", "world.grid_blocks_x": 2,
                                            "world.grid_blocks_y": 2}),
)


@dataclass(frozen=True)
class WarmupStep:
    """One warm-up episode: what it exercised and its wall time, s."""

    what: str
    seconds: float


def warm_kernels(progress: Callable[[int, int], None] | None = None) -> list[WarmupStep]:
    """Run :data:`WARMUP_PATHS`; return each step's wall time (``progress(done, total)``
    before the first and after each)."""
    from emcsim.config import Scenario
    from emcsim.sim.episode import run_episode

    steps = []
    if progress is not None:
        progress(0, len(WARMUP_PATHS))
    for what, controller, overrides in WARMUP_PATHS:
        sc = Scenario(name="warmup").with_overrides({**_SHORT, **overrides})
        t0 = time.perf_counter()
        run_episode(sc, 0, controller=controller)
        steps.append(WarmupStep(what, time.perf_counter() - t0))
        if progress is not None:
            progress(len(steps), len(WARMUP_PATHS))
    return steps
