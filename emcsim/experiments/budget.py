"""A budget before running (``emcsim sweep --dry-run``, ``emcsim plan --dry-run``): the
episodes a run could take and how long, from one measured episode per distinct world and
controller.

A *world* is what :func:`emcsim.world.world.world_for` builds once and caches: the map or
district, the reference path and the library (the world, reference, library and vehicle
sections); cells that differ only in their network share it. :func:`time_worlds` builds
each distinct world (timed: a run's workers each build it once) and runs one episode of
each controller on it (timed), after one untimed episode that loads the compiled kernels.
:func:`estimate_s` turns episode counts into a wall time on ``workers`` processes:
``sum(count x episode time) / workers`` plus the world builds, which every worker repeats.
Nothing is stored: the episodes' records are dropped (the world and kernel caches on disk
are filled as any run would fill them).
"""

from __future__ import annotations

import math
import time
from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from emcsim.config import Scenario

__all__ = ["SweepBudget", "WorldTiming", "estimate_s", "sweep_budget", "time_worlds",
           "world_key"]


def world_key(scenario: Scenario) -> Hashable:
    """What makes two scenarios share their world."""
    sc = scenario.in_map_units()
    return (sc.world, sc.reference, sc.library, sc.vehicle)


@dataclass(frozen=True)
class WorldTiming:
    """One distinct world: its label, its build time and one episode's time per
    controller, seconds."""

    label: str
    world_s: float
    episode_s: dict[str, float]


def time_worlds(samples: Sequence[tuple[str, Scenario, Sequence[str]]]) -> list[WorldTiming]:
    """Build each sample's world and run one episode of each of its controllers (seed
    ``scenario.seed``), timed; samples are ``(label, scenario, controllers)``, one per
    distinct world."""
    from emcsim.sim.episode import run_episode
    from emcsim.world.world import world_for

    out, warm = [], False
    for label, sc, controllers in samples:
        t0 = time.perf_counter()
        world_for(sc)
        built = time.perf_counter() - t0
        if not warm:  # the compiled kernels load on the first episode: not a cost per episode
            for c in controllers:
                run_episode(sc, sc.seed + 1, controller=c)
            warm = True
        per = {}
        for c in controllers:
            t0 = time.perf_counter()
            run_episode(sc, sc.seed, controller=c)
            per[c] = time.perf_counter() - t0
        out.append(WorldTiming(label, built, per))
    return out


def estimate_s(counts: Iterable[tuple[int, str, int]], timings: Sequence[WorldTiming],
               workers: int) -> float:
    """Wall seconds for ``counts`` (``(world index, controller, episodes)``) on
    ``workers`` processes (0: this one)."""
    p = max(1, workers)
    work = sum(n * timings[w].episode_s[c] for w, c, n in counts)
    return work / p + sum(t.world_s for t in timings)


def minutes(seconds: float) -> str:
    """``3 min 05 s`` or ``42 s``."""
    if not math.isfinite(seconds):
        return "unbounded"
    s = int(round(seconds))
    return f"{s // 60} min {s % 60:02d} s" if s >= 60 else f"{s} s"


@dataclass(frozen=True)
class SweepBudget:
    """What ``emcsim sweep`` would run: the grid's cells and episodes, those already
    stored, those it would simulate (standard MPC once per MPC-equivalent cells), the
    distinct worlds with their timings, and the estimated wall time."""

    cells: int
    total: int
    stored: int
    simulate: int
    worlds: list[WorldTiming]
    estimate_s: float

    def lines(self, workers: int) -> list[str]:
        """The dry run's printout."""
        out = [f"{self.cells} cells, {self.total} episodes: {self.stored} already stored, "
               f"{self.total - self.stored} to store ({self.simulate} to simulate; standard "
               "MPC runs once per MPC-equivalent cells)",
               f"{len(self.worlds)} distinct world{'s' * (len(self.worlds) != 1)}, one "
               "measured episode each:"]
        for w in self.worlds:
            out.append(f"  {w.label}: world {w.world_s:.2f} s, " + ", ".join(
                f"{c} {s:.3f} s" for c, s in w.episode_s.items()))
        out.append(f"estimate: {minutes(self.estimate_s)} with {max(workers, 1)} "
                   f"worker{'s' * (max(workers, 1) != 1)}; nothing stored (dry run)")
        return out


def sweep_budget(scenario: Scenario, store: str | Path | None, replications: int | None,
                 workers: int) -> SweepBudget:
    """The dry run of :func:`emcsim.experiments.sweep.run_sweep` (read-only on the store)."""
    from emcsim.experiments.store import ResultStore
    from emcsim.experiments.sweep import plan_tasks, share_mpc_tasks

    tasks = plan_tasks(scenario, replications)
    done: set = set()
    if store is not None and Path(store).is_file():
        with ResultStore(store, create=False, check=False) as st:
            done = st.done_keys(scenario.content_hash)
    pending = [t for t in tasks if t.key not in done]
    dispatch, _ = share_mpc_tasks(scenario, pending)
    cells = scenario.cells()
    keys: dict[Hashable, int] = {}
    samples = []
    ctrl_of: dict[int, set[str]] = {}
    for t in dispatch:
        ctrl_of.setdefault(t.cell, set()).add(t.controller)
    world_of = []
    for ci, (_, sc) in enumerate(cells):
        k = world_key(sc)
        if k not in keys:
            keys[k] = len(samples)
            samples.append([sc.world.place(sc.world.map_id), sc, set()])
        samples[keys[k]][2] |= ctrl_of.get(ci, set())
        world_of.append(keys[k])
    timed = time_worlds([(lab, sc, sorted(c)) for lab, sc, c in samples if c])
    index = {}
    j = 0
    for i, (_, _, c) in enumerate(samples):
        if c:
            index[i] = j
            j += 1
    counts: dict[tuple[int, str], int] = {}
    for t in dispatch:
        key = (index[world_of[t.cell]], t.controller)
        counts[key] = counts.get(key, 0) + 1
    est = estimate_s([(w, c, n) for (w, c), n in counts.items()], timed, workers) \
        if dispatch else 0.0
    return SweepBudget(len(cells), len(tasks), len(tasks) - len(pending), len(dispatch),
                       timed, est)
