"""How a sweep's tasks are cut into batches: the unit a worker runs, the store writes in one
transaction, and a Dask scheduler schedules.

Two rules (:class:`Batches`):

- **guided** (local worker pools, by default; :func:`make_batches`): each batch takes a
  quarter of the remaining tasks per worker, at most 16, so early batches keep the per-batch
  cost small and the last ones are short enough that no worker waits long for another;
- **packed** (a Dask cluster, by default, or ``task_seconds`` given): batches of about
  ``task_seconds`` of simulation (default :data:`DEFAULT_TASK_SECONDS`), from the episode
  time the workers measure (:func:`~emcsim.experiments.batch.run_batch` times its warm
  episodes; a worker process's first episode, which builds the world and loads or compiles
  the kernels, is not counted), and never fewer than ``ceil(tasks / max_tasks)`` tasks a
  batch, so a sweep gives the scheduler at most :data:`MAX_TASKS` tasks. Dask spends 0.2-1
  ms of scheduling a task and its scheduler is known to struggle past about 10^6 tasks: a
  10^6-episode sweep as one task an episode would schedule longer than it simulates on a
  large cluster. Until an episode has been timed, batches hold that floor (one task when
  the sweep has at most ``max_tasks``); towards the end they shrink to a quarter of the
  remaining tasks per worker, never below the floor.

The batches do not change the records: each task's seed and cell are fixed by the grid.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from emcsim.experiments.batch import Task

__all__ = ["DEFAULT_TASK_SECONDS", "MAX_TASKS", "Batches", "make_batches"]

#: The target duration of a packed batch, s.
DEFAULT_TASK_SECONDS = 2.0

#: The most batches a packed sweep cuts (Dask's scheduler: see the module's docstring).
MAX_TASKS = 10_000


def make_batches(tasks: Sequence[Task], size: int | None = None,
                 parallelism: int = 1) -> list[tuple[Task, ...]]:
    """Consecutive chunks of tasks.

    With ``size``, chunks of that many tasks. By default the sizes are *guided*: each
    batch takes a quarter of the remaining tasks per worker, at most 16 and at least 1, so
    early batches keep the per-task overhead small and the last ones are short enough that
    no worker waits long for another at the end.
    """
    n, p = len(tasks), max(1, parallelism)
    out, i = [], 0
    while i < n:
        step = size or max(1, min(16, math.ceil((n - i) / (4 * p))))
        out.append(tuple(tasks[i:i + step]))
        i += step
    return out


class Batches:
    """A sweep's batches, cut as they are submitted.

    Parameters
    ----------
    tasks : sequence of Task
        The tasks to run, in order.
    size : int, optional
        Fixed batches of this many tasks.
    parallelism : int
        Workers (the guided rule's and the packed tail's divisor).
    task_seconds : float, optional
        Pack batches of about this long (the packed rule); without it and without
        ``size``, the guided rule.
    max_tasks : int
        The packed rule's most batches.

    Attributes
    ----------
    cut : list of tuple of Task
        The batches cut so far; a batch's index is its identity (a failed batch is
        resubmitted by index).
    """

    def __init__(self, tasks: Sequence[Task], *, size: int | None = None,
                 parallelism: int = 1, task_seconds: float | None = None,
                 max_tasks: int = MAX_TASKS) -> None:
        self.tasks = tasks
        self.task_seconds = task_seconds if size is None else None
        self.cut: list[tuple[Task, ...]] = []
        self.floor = max(1, math.ceil(len(tasks) / max_tasks))
        self._i = 0
        self._seconds = 0.0
        self._timed = 0
        if self.task_seconds is None:  # guided or fixed: every batch now
            self.cut = make_batches(tasks, size, parallelism)
            self._i = len(tasks)
        self._given = 0

    @property
    def episode_s(self) -> float | None:
        """The mean time of a warm episode measured so far, s (None before the first)."""
        return self._seconds / self._timed if self._timed else None

    def more(self) -> bool:
        """Whether a batch is left to hand out."""
        return self._given < len(self.cut) or self._i < len(self.tasks)

    def next(self, parallelism: int = 1) -> int:
        """Hand out the next batch (cutting it now under the packed rule); its index."""
        if self._given == len(self.cut):
            self.cut.append(self._pack(parallelism))
        self._given += 1
        return self._given - 1

    def measured(self, seconds: float, episodes: int) -> None:
        """A batch's worker timed ``episodes`` warm episodes in ``seconds``."""
        if episodes > 0 and math.isfinite(seconds) and seconds >= 0.0:
            self._seconds += seconds
            self._timed += episodes

    def _pack(self, parallelism: int) -> tuple[Task, ...]:
        left = len(self.tasks) - self._i
        size = self.floor
        ep = self.episode_s
        if ep is not None and self.task_seconds is not None:
            size = max(size, round(self.task_seconds / max(ep, 1e-9)))
            size = min(size, max(self.floor, math.ceil(left / (4 * max(1, parallelism)))))
        size = max(1, min(size, left))
        out = tuple(self.tasks[self._i:self._i + size])
        self._i += size
        return out
