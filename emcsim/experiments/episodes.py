"""Independent episodes, in this process or on spawned worker processes (``--workers`` of
``emcsim run`` and ``emcsim study``).

An episode depends only on its scenario, seed and controller (named random streams), so the
records are the same on any number of workers; they are returned in the order asked. Worker
processes are the sweep's (:func:`emcsim.experiments.executors.worker_pool`: they ignore
Ctrl-C and exit with their driver); on Ctrl-C or an error the pending episodes are cancelled
and the workers killed.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import as_completed

from emcsim.config import Scenario
from emcsim.sim.episode import run_episode
from emcsim.sim.result import EpisodeResult

__all__ = ["Episode", "run_episodes"]

#: One episode to run: (scenario, seed, controller).
Episode = tuple[Scenario, int, str]


def _one(scenario: Scenario, seed: int, controller: str) -> EpisodeResult:
    return run_episode(scenario, seed, controller=controller)


def run_episodes(episodes: Sequence[Episode], workers: int = 0,
                 progress: Callable[[int, int], None] | None = None) -> list[EpisodeResult]:
    """Run ``episodes``; return their results in the same order.

    Parameters
    ----------
    episodes : sequence of (Scenario, int, str)
        Scenario, seed and controller of each episode.
    workers : int
        Worker processes (at most one per episode is started); ``0`` runs them here, one
        after another.
    progress : callable, optional
        ``progress(done, total)``: before the first episode and after each one ends.
    """
    total = len(episodes)
    if progress is not None:
        progress(0, total)
    if workers <= 0 or total <= 1:
        out = []
        for sc, seed, ctrl in episodes:
            out.append(_one(sc, seed, ctrl))
            if progress is not None:
                progress(len(out), total)
        return out
    from emcsim.experiments.executors import _kill_workers, shutdown_pool, worker_pool

    pool = worker_pool(min(workers, total))
    futures = []
    try:
        futures = [pool.submit(_one, sc, seed, ctrl) for sc, seed, ctrl in episodes]
        for done, _ in enumerate(as_completed(futures), start=1):
            if progress is not None:
                progress(done, total)
        return [f.result() for f in futures]
    except BaseException:
        for f in futures:
            f.cancel()
        _kill_workers(pool)  # a running episode is not waited for
        raise
    finally:
        shutdown_pool(pool)
