"""A sweep's preparation, the tasks before its first batch, on the sweep's own workers.

1. :func:`~emcsim.experiments.batch.prepare_sweep` (one task): the first pending cell's
   world (a scenario without a reference path fails here, before any store is created)
   and every cell's fleet against its roads; it returns the collection runs each history
   group of the cells still needs (:func:`~emcsim.sim.history.history_groups`).
2. The collection runs of each group that needs some, in chunks on every worker
   (:func:`~emcsim.experiments.batch.collect_runs`); each chunk comes back as
   :class:`~emcsim.sim.collection.CollectionRun` records (the poses and chosen primitives of
   a valid run's trace, about 10-20 kB a run, not the whole result).
3. The group's histories assembled from all its runs, in order, and saved, in one task
   (:func:`~emcsim.experiments.batch.save_group_histories`): the same runs in the same
   order as :func:`~emcsim.sim.history.build_histories` gives
   :func:`~emcsim.control.priors.collect_history` in one process, so the files are the
   same byte for byte. The assembly is a worker's, not the driver's: ``collect_history``'s
   module defines numba kernels, and the driver loads none (issue 12's memory).

Every worker then loads the cached files at its first episode. A task whose worker died is
resubmitted like a batch (:class:`~emcsim.experiments.jobs.Jobs`); one that keeps failing
stops the sweep with :class:`~emcsim.experiments.executors.SweepError` before any episode.
"""

from __future__ import annotations

import math

from emcsim.experiments.batch import collect_runs, prepare_sweep, save_group_histories
from emcsim.experiments.executors import _Pool
from emcsim.experiments.jobs import Jobs

__all__ = ["MAX_CHUNK", "chunk_size", "prepare_on"]

#: The most collection runs one task runs (about 0.3-0.7 s of a worker, 0.5-1 MB back).
MAX_CHUNK = 50


def chunk_size(runs: int, parallelism: int) -> int:
    """Collection runs a task: about 8 chunks a worker, 1 to :data:`MAX_CHUNK` runs."""
    return max(1, min(MAX_CHUNK, math.ceil(runs / (8 * max(1, parallelism)))))


def prepare_on(pool: _Pool, text: str, h: str, cell: int, max_retries: int) -> int:
    """Prepare a sweep on its pool (the steps of the module doc); return the restarts
    (pool replacements and resubmissions) it took.

    Raises
    ------
    ConfigError
        No reference path on the first cell's map, or a fleet its roads cannot carry.
    SweepError
        A task failed more than ``max_retries`` times; no episode was run.
    """
    jobs = Jobs(pool, max_retries)
    advice = "no episode was run: run again"
    needs = jobs.one(prepare_sweep, (text, h, cell),
                     lambda a: f"preparing the sweep (cell {cell}'s world)", advice)
    for group, n in enumerate(needs):
        if n == 0:
            continue
        size = chunk_size(n, pool.parallelism())
        chunks = ((text, h, group, a, min(a + size, n)) for a in range(0, n, size))
        runs = [r for part in jobs.ordered(
            collect_runs, chunks,
            lambda a: f"collection runs {a[3]}..{a[4] - 1} of the observation histories",
            advice) for r in part]
        jobs.one(save_group_histories, (text, h, group, runs),
                 lambda a: f"saving the observation histories ({len(a[3])} collection runs)",
                 advice)
    return jobs.restarts
