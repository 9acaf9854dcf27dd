"""Running a capacity plan's episodes into a result store (resumable, on worker processes).

:class:`StoreEvaluator` is the planner's evaluator for ``emcsim plan --store``
(:class:`MeteredEvaluator` adds the progress meter to either evaluator): every request
becomes tasks of the plan's sweep (:attr:`emcsim.planning.search.PlanGrid.sweep`: maps x
loads x N, keyed independently of the replication cap), run by :func:`run_sweep` with only
the cells and replications the planner asks for. Stored episodes are never run again, so a
killed plan resumes, a plan with other thresholds or a higher cap reuses what is stored,
and :func:`emcsim.load_results` reads the store like any sweep's (one row per episode with
the map, the load and N as columns).
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor
from pathlib import Path
from typing import Any

from emcsim.experiments.executors import shutdown_pool, worker_pool
from emcsim.experiments.store import ResultStore
from emcsim.experiments.sweep import run_sweep
from emcsim.planning.grid import Request
from emcsim.progress import Progress
from emcsim.sim.result import EpisodeResult, fleet_defaults

__all__ = ["MeteredEvaluator", "StoreEvaluator"]

_FIELDS = [f for f in EpisodeResult.__dataclass_fields__ if f not in ("trace", "cars")]


class StoreEvaluator:
    """The planner's episodes through a result store.

    Parameters
    ----------
    store : path
        The SQLite result store (created when missing).
    workers : int
        Spawned worker processes (one pool for the whole plan, started at the first
        request); ``0`` runs the episodes in this process.
    """

    def __init__(self, store: str | Path, workers: int = 0) -> None:
        self.store, self.workers = Path(store), workers
        self._pool: ProcessPoolExecutor | None = None
        #: (sweep hash, cell, replication, controller) -> record: a plan's grid and its
        #: rich reference are two sweeps
        self._cache: dict[tuple[str, int, int, str], EpisodeResult] = {}
        self._hashes: set[str] = set()
        self.ran = 0

    def _executor(self) -> Executor | None:
        """The sweep workers' pool (spawned, exiting with this process), started once."""
        if self.workers > 0 and self._pool is None:
            self._pool = worker_pool(self.workers)
        return self._pool

    def __call__(self, requests: list[Request]) -> list[list[Any]]:
        """Run what is not stored yet; return each request's records in replication order."""
        if not requests:
            return []
        sweep = requests[0].sweep
        if any(rq.sweep is not sweep and rq.sweep.content_hash != sweep.content_hash
               for rq in requests):  # one sweep a call: the grid's, or the reference's
            raise ValueError("requests: all must belong to one plan sweep")
        h = sweep.content_hash
        want = {(rq.cell, r, rq.controller) for rq in requests
                for r in range(rq.replications)}
        missing = {k for k in want if (h, *k) not in self._cache}
        if missing:
            self._hashes.add(sweep.content_hash)
            summary = run_sweep(sweep, self.store, workers=self.workers,
                                executor=self._executor(),
                                replications=max(rq.replications for rq in requests),
                                progress=False, only=missing)
            self.ran += summary.ran
            with ResultStore(self.store, create=False, check=False) as st:
                rows = st.records(h, cells={k[0] for k in missing})
            for row in rows:
                key = (row["cell"], row["replication"], row["controller"])
                if key in missing:
                    rec = fleet_defaults(row["record"])  # a record from before: one car
                    self._cache[(h, *key)] = EpisodeResult(**{k: rec[k] for k in _FIELDS
                                                              if k in rec})
        return [[self._cache[(h, rq.cell, r, rq.controller)] for r in range(rq.replications)]
                for rq in requests]

    def stored(self) -> int:
        """Episodes of this plan's sweeps in the store (for the line after an interrupt)."""
        if not self._hashes or not self.store.exists():
            return 0
        with ResultStore(self.store, create=False, check=False) as st:
            return sum(st.count(h) for h in self._hashes)

    def close(self, terminate: bool = False) -> None:
        """Shut the worker pool down (idempotent); ``terminate``: stop the workers now."""
        pool, self._pool = self._pool, None
        if pool is not None:
            shutdown_pool(pool, terminate)


class MeteredEvaluator:
    """The planner's evaluator ``inner`` with progress on ``bar``: episodes asked for (a
    cell's new replications) counted as they are done. With ``per_request`` (in-process
    episodes) they are counted one request at a time; else (a store's, run in parallel)
    once the round of requests is done."""

    def __init__(self, inner: Callable[[list[Request]], list], bar: Progress,
                 per_request: bool) -> None:
        self.inner, self.bar, self.per_request = inner, bar, per_request
        self.have: dict[tuple[str, int, str], int] = {}

    def _count(self, requests: list) -> None:
        for rq in requests:
            key = (rq.sweep.content_hash, rq.cell, rq.controller)
            new = max(0, rq.replications - self.have.get(key, 0))
            self.have[key] = max(self.have.get(key, 0), rq.replications)
            self.bar.update(new)

    def __call__(self, requests: list) -> list:
        if not self.per_request:
            out = self.inner(requests)
            self._count(requests)
            return out
        out = []
        for rq in requests:
            out += self.inner([rq])
            self._count([rq])
        return out
