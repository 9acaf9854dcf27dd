"""Run a scenario's sweep grid in parallel into a result store, resumably.

A sweep is the grid ``cells x replications x controllers`` of a scenario with a
``[sweep]`` table (one cell when there is none). Replication r runs on seed
``scenario.seed + r`` in every cell and for every controller (common random
numbers). :func:`run_sweep` drops the tasks already stored and submits the rest in
batches to an executor (local process pool, Dask cluster, any Executor). Workers
rebuild the cells from the base scenario's TOML text and return records; only the
driver writes the store, one transaction per batch, so an interrupted sweep resumes
where it stopped. Records do not depend on the executor or the number of workers.

Processes (:mod:`emcsim.experiments.executors`): local workers ignore Ctrl-C and exit
within about a second of their driver's death, even a ``kill -9``. Ctrl-C in the driver
stops the workers and raises :class:`SweepInterrupted` with the count of stored episodes.
A Dask cluster is checked before any store is created: an unreachable scheduler or a
worker that cannot run this emcsim raises :class:`ClusterError`, and a cluster left
without workers stops the sweep. Under :func:`kept_pools` (re-exported here) the sweeps of
one process share their local worker pools instead of spawning one each.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import time
import tomllib
from collections import Counter, deque
from collections.abc import Callable, Collection
from concurrent.futures import FIRST_COMPLETED, BrokenExecutor, Executor, Future, wait
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import emcsim
from emcsim.config import MAX_SEED, ConfigError, Scenario, load_scenario
from emcsim.endings import interrupt_of, signum_of
from emcsim.experiments.batch import Task, run_batch
from emcsim.experiments.executors import (
    FIRST_WORKER_S,
    ClusterError,
    SweepError,
    _Pool,
    _require_dask,
    _sigint_ignored,
    check_scheduler,
    kept_pools,
    max_workers,
    worker_init,
    worker_pool,
)
from emcsim.experiments.packing import DEFAULT_TASK_SECONDS, Batches, make_batches
from emcsim.experiments.prepare import prepare_on
from emcsim.experiments.results import export_results, load_results
from emcsim.experiments.store import EpisodeRow, ResultStore, check_store_path
from emcsim.progress import first_run_note
from emcsim.progress import progress as progress_meter
from emcsim.sim.controllers import CONTROLLERS, mpc_equivalence_key
from emcsim.validation import check_bool, check_path, show

if TYPE_CHECKING:
    import pandas as pd
    import xarray as xr

__all__ = ["DEFAULT_TASK_SECONDS", "FIRST_WORKER_S", "MAX_EPISODES", "ClusterError",
           "SweepError", "SweepInterrupted", "SweepSummary", "Task", "check_scheduler",
           "export_results", "kept_pools", "load_results", "make_batches", "max_workers",
           "plan_tasks", "run_sweep", "worker_init", "worker_pool"]

#: The most episodes one sweep may plan (cells x replications x controllers): a clear
#: bound instead of minutes of planning and then a MemoryError.
MAX_EPISODES = 10**6


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM) stopped a sweep: the workers are stopped, the stored episodes
    kept.

    Attributes ``stored`` and ``total`` count the sweep's episodes in the store and in
    its grid; ``store`` is the store's path (``None``: no store was created); ``signum``
    the signal (:mod:`emcsim.endings`); ``what`` names the work (``"sweep"``, ``"plan"``).
    """

    def __init__(self, stored: int, total: int | None, store: Path | None,
                 signum: int = signal.SIGINT, what: str = "sweep") -> None:
        how = "terminated (SIGTERM)" if signum == signal.SIGTERM else "interrupted"
        of = f" of {total}" if total is not None else ""
        if store is None:
            text = f"{what} {how} before any episode was stored; no store was created"
        elif total is not None and stored >= total:
            text = (f"{what} {how} after every episode was stored: {stored}{of} episodes in "
                    f"{store}; nothing is left to run")
        else:
            text = (f"{what} {how}: {stored}{of} episodes stored in {store}; run the same "
                    "command to resume")
        super().__init__(text)
        self.stored, self.total, self.store, self.signum = stored, total, store, signum

    def __str__(self) -> str:
        return str(self.args[0])


@dataclass(frozen=True)
class SweepSummary:
    """What :func:`run_sweep` did: the sweep's key (the base scenario's content hash)
    and store, the grid's ``cells`` and ``total`` episodes, the episodes ``skipped``
    (stored before) and ``ran`` (stored now), of which ``simulated`` were computed by the
    workers and the rest :attr:`copied` from MPC-equivalent cells, the ``restarts`` after
    worker crashes (pool replacements and resubmissions), the wall time ``elapsed_s``
    and the ``batches`` submitted (the tasks a Dask scheduler saw;
    :mod:`emcsim.experiments.packing`).
    """

    scenario_hash: str
    store: Path
    cells: int
    total: int
    skipped: int
    ran: int
    restarts: int
    elapsed_s: float
    simulated: int = 0
    batches: int = 0

    @property
    def copied(self) -> int:
        """Episodes stored as copies of a standard-MPC episode of an MPC-equivalent cell
        (:func:`share_mpc_tasks`): ``ran - simulated``."""
        return self.ran - self.simulated

    @property
    def episodes_per_s(self) -> float:
        """Throughput of this run: episodes *simulated* per second (copies excluded)."""
        return self.simulated / self.elapsed_s if self.elapsed_s > 0 else float("nan")

    def to_frame(self) -> pd.DataFrame:
        """The sweep's stored episodes, one row per episode
        (:func:`emcsim.load_results` of this sweep)."""
        return load_results(self.store, self.scenario_hash)

    def to_dataset(self) -> xr.Dataset:
        """The sweep's grid as an :class:`xarray.Dataset` (``load_results(...,
        as_="xarray")``): the swept axes, the replication and the controller as
        dimensions."""
        return load_results(self.store, self.scenario_hash, as_="xarray")


# -- planning -------------------------------------------------------------------
def plan_tasks(scenario: Scenario, replications: int | None = None, *,
               only: Collection[tuple[int, int, str]] | None = None) -> list[Task]:
    """Every task of a sweep, cell-major, then replication, then controller.

    Parameters
    ----------
    scenario : Scenario
        The base scenario; its ``[sweep]`` table gives the cells, replications and
        controllers (one cell, one replication and both controllers without one).
    replications : int, optional
        Replications per cell and controller, instead of ``sweep.replications``.
    only : collection of (cell, replication, controller), optional
        Just these tasks of the grid (keys outside it are dropped), in the same order;
        the bounds then apply to them, not to the whole grid.

    Raises
    ------
    ConfigError
        Replications below 1, more than :data:`MAX_EPISODES` episodes, or a last seed
        ``seed + replications - 1`` above :data:`emcsim.config.MAX_SEED`.
    """
    sweep = scenario.sweep
    reps = replications if replications is not None else sweep.replications if sweep else 1
    if type(reps) is not int or reps < 1:
        raise ConfigError(f"replications: {show(reps)} is not allowed; allowed: an integer "
                          ">= 1")
    n_cells = len(sweep.overrides()) if sweep is not None else 1
    controllers = tuple(sweep.controllers if sweep is not None else CONTROLLERS)
    if only is not None:
        rank = {k: i for i, k in enumerate(controllers)}
        keys = sorted({(c, r, k) for c, r, k in only
                       if 0 <= c < n_cells and 0 <= r < reps and k in rank},
                      key=lambda key: (key[0], key[1], rank[key[2]]))
        last = max((r for _, r, _ in keys), default=0)
        total, what = len(keys), "the tasks asked for"
    else:
        keys, last = None, reps - 1
        total = n_cells * reps * len(controllers)
        what = f"{n_cells} cells x {reps} replications x {len(controllers)} controllers"
    if total > MAX_EPISODES:
        raise ConfigError(f"replications: {reps} gives {total} episodes ({what}); allowed: "
                          f"at most {MAX_EPISODES} episodes per sweep")
    if scenario.seed + last > MAX_SEED:
        raise ConfigError(f"replications: {reps} replications from seed {scenario.seed} reach "
                          f"seed {scenario.seed + last}; allowed: seed + replications - 1 "
                          f"<= {MAX_SEED} (seeds are stored as SQLite integers)")
    if keys is not None:
        return [Task(c, r, k, scenario.seed + r) for c, r, k in keys]
    return [Task(c, r, k, scenario.seed + r)
            for c in range(n_cells) for r in range(reps) for k in controllers]


# -- the driver --------------------------------------------------------------------------
def _scenario_text(scenario: Scenario) -> str:
    text = scenario.to_toml()
    back = Scenario.from_dict(tomllib.loads(text))
    if back.content_hash != scenario.content_hash:
        raise RuntimeError(f"scenario {scenario.name!r} does not survive its TOML round "
                           f"trip ({scenario.content_hash} -> {back.content_hash})")
    return text


def run_sweep(scenario: Scenario | str | os.PathLike[str], store_path: str | os.PathLike[str],
              *, workers: int = 1, executor: Executor | None = None,
              scheduler: str | None = None, replications: int | None = None,
              progress: bool = True, batch_size: int | None = None,
              task_seconds: float | None = None, max_retries: int = 3,
              only: Collection[tuple[int, int, str]] | None = None,
              no_worker_timeout_s: float = 120.0,
              first_worker_s: float = FIRST_WORKER_S) -> SweepSummary:
    """Run (or resume) a scenario's sweep into a result store; return a summary.

    Parameters
    ----------
    scenario : Scenario or path
        The base scenario, or a scenario TOML file (validated first: bad input raises
        before the store is opened).
    store_path : path
        The SQLite result store (created when missing, once the scenario, the first cell's
        world and the cluster have been checked).
    workers : int
        Local worker processes, at most :func:`max_workers` (``0``: run in this process).
        With ``executor``, a hint of its parallelism. Under :func:`kept_pools` the sweep
        takes a kept pool of this many workers when there is one, and hands it back.
    executor : concurrent.futures.Executor, optional
        Submit to this executor instead (it is not shut down).
    scheduler : str, optional
        Address of a Dask scheduler (``"tcp://host:port"``); needs ``dask.distributed``.
    replications : int, optional
        Replications per cell and controller instead of ``sweep.replications``.
    progress : bool
        Show progress on stderr (:mod:`emcsim.progress`: a tqdm bar on a terminal, else a
        line every few seconds): episodes simulated, rate, ETA, cells done, stored.
    batch_size : int, optional
        Tasks per batch (default: guided sizes, at most 16, shrinking towards the end, on
        local workers; packed by ``task_seconds`` on a Dask cluster).
    task_seconds : float, optional
        Pack batches of about this long, from the episode time the workers measure, and
        at most :data:`~emcsim.experiments.packing.MAX_TASKS` of them
        (:mod:`emcsim.experiments.packing`). Default: :data:`DEFAULT_TASK_SECONDS` with
        ``scheduler``, else the guided sizes. At most one of ``batch_size`` and
        ``task_seconds``.
    max_retries : int
        Resubmissions of a batch whose worker died before the sweep gives up.
    only : collection of (cell, replication, controller), optional
        Run only these tasks of the grid (the capacity planner asks for the cells and
        replications it needs); ``replications`` must cover them.
    no_worker_timeout_s : float
        With ``scheduler``: stop when the cluster has had no workers this long.
    first_worker_s : float
        With ``scheduler``: how long to wait for the cluster's first worker before the
        sweep is refused (:class:`ClusterError`, no store created); 30 s by default.

    Raises
    ------
    ConfigError
        Bad scenario or arguments, or no reference path on the first cell's map
        (:class:`~emcsim.world.reference.NoReferencePathError`); nothing is written.
    ClusterError
        (a ConfigError) A malformed or unreachable scheduler, or a worker that cannot run
        this emcsim; no store is created.
    ValueError
        (:class:`~emcsim.experiments.store.StoreError`) The store path cannot be used: a
        directory, read-only, not an emcsim result store, corrupted, or in use by another
        sweep (:class:`~emcsim.experiments.store.StoreBusyError`).
    SweepError
        A batch kept failing, or the cluster lost every worker; the completed episodes are
        stored.
    SweepInterrupted
        (a KeyboardInterrupt) Ctrl-C or SIGTERM (:class:`emcsim.endings.Terminated`),
        wherever it comes: the workers are stopped, the completed episodes stored, and a
        store this call created and left empty removed.
    """
    if not isinstance(scenario, Scenario | str | os.PathLike):
        raise TypeError(f"scenario: a {type(scenario).__name__} is not a Scenario or a path; "
                        "allowed: a Scenario, or a scenario TOML file")
    check_path("store_path", store_path, " of a result store")
    if executor is not None and not isinstance(executor, Executor):
        raise TypeError(f"executor: a {type(executor).__name__} is not a "
                        "concurrent.futures.Executor; allowed: an Executor, or None")
    if only is not None and (isinstance(only, str | bytes) or not isinstance(only, Collection)
                             or not all(isinstance(k, tuple) and len(k) == 3 for k in only)):
        raise TypeError(f"only: {show(only)} is not a collection of (cell, replication, "
                        "controller) tuples; allowed: such a set, or None")
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    tasks = plan_tasks(sc, replications, only=only)
    for name, value, lo in (("workers", workers, 0), ("batch_size", batch_size, 1),
                            ("max_retries", max_retries, 0)):
        if value is not None and (type(value) is not int or value < lo):
            raise ConfigError(f"{name}: {show(value)} is not allowed; allowed: an integer "
                              f">= {lo}")
    if task_seconds is not None:
        if batch_size is not None:
            raise ConfigError("batch_size, task_seconds: give at most one of them")
        if isinstance(task_seconds, bool) or not isinstance(task_seconds, int | float) \
                or not 0 < task_seconds <= 3600:
            raise ConfigError(f"task_seconds: {show(task_seconds)} is not allowed; allowed: "
                              "seconds in (0, 3600]")
    for name, value in (("no_worker_timeout_s", no_worker_timeout_s),
                        ("first_worker_s", first_worker_s)):
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not 0 < value <= 86400:
            raise ConfigError(f"{name}: {show(value)} is not allowed; allowed: seconds in "
                              "(0, 86400]")
    check_bool("progress", progress)
    if executor is None and scheduler is None and workers > max_workers():
        raise ConfigError(f"workers: {workers} is out of range; allowed: 0 to {max_workers()} "
                          f"(4 per CPU)")
    if executor is not None and scheduler is not None:
        raise ConfigError("executor, scheduler: give at most one of them")
    if scheduler is not None:
        check_scheduler(scheduler)
        _require_dask(scheduler)
    text, h = _scenario_text(sc), sc.content_hash
    cells = sc.cells()
    cell_hashes = [c.content_hash for _, c in cells]
    _check_districts(cells)
    t0 = time.monotonic()
    # an existing store is opened (checked and locked) now; a new one is created only
    # once the work can start, so bad input leaves no empty store behind
    store = ResultStore(store_path) if check_store_path(store_path, write=True) else None
    keys = {t.key for t in tasks}
    pool: _Pool | None = None
    created = False  # this call created the store: removed again if nothing gets into it
    count = {"ran": 0, "simulated": 0}
    meter = None
    try:
        if store is not None:
            store.lock()
        done = store.done_keys(h) if store is not None else set()
        pending = [t for t in tasks if t.key not in done]
        summary = dict(scenario_hash=h, store=Path(store_path), cells=len(cell_hashes),
                       total=len(tasks), skipped=len(tasks) - len(pending))
        if not pending:
            if store is None:
                store, created = _new_store(store_path), True
            store.add_run(h, sc.name, text, emcsim.__version__)
            created = False
            return SweepSummary(**summary, ran=0, restarts=0, elapsed_s=0.0)
        dispatch, followers = share_mpc_tasks(sc, pending)
        meter = progress_meter(f"sweep {sc.name} {h}", total=len(dispatch), unit="ep",
                               enabled=progress,
                               first_note=first_run_note() if progress else None)
        meter.set_postfix("preparing: the first cell's world"
                          + (" and the observation histories (prior.omega runs)"
                             if any(c.prior.mode == "history" for _, c in cells) else ""))
        pool = _Pool(workers, executor, scheduler, no_worker_timeout_s,
                     first_worker_s)  # before any write
        # no reference path: a ConfigError, now; histories: collected on every worker
        prepared = prepare_on(pool, text, h, pending[0].cell, max_retries)
        if store is None:
            store, created = _new_store(store_path), True
        cells_left = Counter(t.cell for t in pending)
        run_added = False

        def on_rows(version: str, rows: list[EpisodeRow]) -> None:
            nonlocal run_added
            if version != emcsim.__version__:
                raise RuntimeError(f"a worker runs emcsim {version}, the driver "
                                   f"{emcsim.__version__}; records would not be comparable")
            for r in rows:
                if r.cell_hash != cell_hashes[r.cell]:
                    raise RuntimeError(f"cell {r.cell}: a worker built scenario "
                                       f"{r.cell_hash}, expected {cell_hashes[r.cell]}")
            simulated = len(rows)
            rows = rows + [_follow(r, c, cells) for r in rows
                           for c in followers.get((r.cell, r.replication, r.controller), ())]
            if not run_added:  # the sweep's scenario goes in with its first episodes
                store.add_run(h, sc.name, text, emcsim.__version__)
                run_added = True
            store.add(rows)
            count["ran"] += len(rows)
            count["simulated"] += simulated
            cells_left.subtract(r.cell for r in rows)
            done = len(cell_hashes) - sum(1 for v in cells_left.values() if v > 0)
            meter.set_postfix(f"cells {done}/{len(cell_hashes)}, stored "
                              f"{len(tasks) - len(pending) + count['ran']}/{len(tasks)}")
            meter.update(simulated)

        meter.set_postfix(f"cells 0/{len(cell_hashes)}, stored "
                          f"{len(tasks) - len(pending)}/{len(tasks)}")
        if task_seconds is None and batch_size is None and scheduler is not None:
            task_seconds = DEFAULT_TASK_SECONDS
        batches = Batches(dispatch, size=batch_size, parallelism=pool.parallelism(),
                          task_seconds=task_seconds)
        restarts = prepared + _drive(pool, text, h, batches, on_rows, max_retries)
        pool.close(cancel=False)
        pool = None
        meter.finish()
        return SweepSummary(**summary, ran=count["ran"], restarts=restarts,
                            elapsed_s=time.monotonic() - t0, simulated=count["simulated"],
                            batches=len(batches.cut))
    except BaseException as caught:
        exc = interrupt_of(caught)  # Ctrl-C or SIGTERM (emcsim.endings), anywhere above
        with _sigint_ignored():
            if pool is not None:
                pool.close(cancel=True, terminate=exc is not None)
                pool = None
            if meter is not None:
                meter.abort()  # an interrupt's one line says what is stored
            stored = len(store.done_keys(h) & keys) if store is not None and exc else 0
            if created and count["ran"] == 0:  # no empty store is left behind
                _remove_store(store)
                store = None
            path = store.path if store is not None else None
        if exc is None:
            raise
        raise SweepInterrupted(stored, len(tasks), path, signum_of(exc)) from None
    finally:
        if pool is not None:
            pool.close(cancel=True)
        if store is not None:
            store.close()


def _check_districts(cells: list[tuple[dict[str, Any], Scenario]]) -> None:
    """Read every district file of the cells once, in the driver (shapely, not the
    kernels): a bad file is refused before any worker starts or any store is created."""
    from emcsim.world.district import load_district

    for source in dict.fromkeys(c.world.source for _, c in cells if c.world.kind == "file"):
        load_district(source)


def _remove_store(store: ResultStore) -> None:
    """Close a store this sweep created and that holds no episode, and delete its files."""
    path = store.path
    store.close()
    for p in (path, *(path.with_name(path.name + s) for s in ("-wal", "-shm", "-journal"))):
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


def _new_store(path: str | os.PathLike[str]) -> ResultStore:
    """Create (or open, when another process just created it) the store, and lock it."""
    store = ResultStore(path)
    try:
        store.lock()
    except BaseException:
        store.close()
        raise
    return store


def share_mpc_tasks(sc: Scenario, pending: list[Task]
               ) -> tuple[list[Task], dict[tuple[int, int, str], list[int]]]:
    """Dispatch one standard-MPC task per (MPC-equivalent cells, replication).

    Cells that differ only in the network or prior sections have identical MPC episodes
    (:func:`emcsim.sim.episode.mpc_equivalence_key`); the first pending one runs and the
    driver stores copies for the others (``followers``).
    """
    keys = [mpc_equivalence_key(c) for _, c in sc.cells()]
    lead: dict[tuple[str, int], Task] = {}
    followers: dict[tuple[int, int, str], list[int]] = {}
    dispatch = []
    for t in pending:
        if t.controller != "mpc":
            dispatch.append(t)
            continue
        first = lead.setdefault((keys[t.cell], t.replication), t)
        if first is t:
            dispatch.append(t)
        else:
            followers.setdefault(first.key, []).append(t.cell)
    return dispatch, followers


def _follow(row: EpisodeRow, cell: int, cells: list[tuple[dict[str, Any], Scenario]]
            ) -> EpisodeRow:
    """The row of an MPC-equivalent cell: the same record (and cars) under that cell's
    identity."""
    overrides, sc = cells[cell]
    record = {**row.record, "scenario_hash": sc.content_hash}
    return dataclasses.replace(row, cell=cell, cell_hash=sc.content_hash,
                               overrides=overrides, record=record)


def _drive(pool: _Pool, text: str, h: str, batches: Batches,
           on_rows: Callable[[str, list[EpisodeRow]], None], max_retries: int) -> int:
    """Submit batches (a bounded window in flight), retry after crashes; return restarts.

    Our own broken pool is retired at once (:meth:`_Pool.retire`): then every future it
    will ever set is set, and those it left unset or cancelled are resubmitted like the
    failed ones. A passed executor that broke is waited for until its futures are in.
    """
    queue: deque[int] = deque()  # batches to resubmit, by index
    attempts: Counter[int] = Counter()
    inflight: dict[Future[Any], int] = {}
    error: BaseException | None = None
    broken: BaseException | None = None
    restarts = 0

    def take(fut: Future[Any], i: int) -> None:
        """Store a finished future's rows, or count its failure and queue it again."""
        nonlocal error, broken, restarts
        try:
            version, rows, (seconds, timed) = fut.result()
        except pool.retryable as exc:
            if isinstance(exc, BrokenExecutor):
                broken = broken or exc
            elif error is None:
                restarts += 1
            retry(i, exc)
            return
        except Exception as exc:  # noqa: BLE001 - re-raised once the window drains
            error = error or exc
            return
        batches.measured(seconds, timed)
        on_rows(version, rows)  # a store error or a mismatched worker stops at once

    def retry(i: int, exc: BaseException | None) -> None:
        nonlocal error
        attempts[i] += 1
        if attempts[i] > max_retries and error is None:
            t = batches.cut[i][0]
            error = SweepError(
                f"a batch of {len(batches.cut[i])} tasks from cell {t.cell}, "
                f"replication {t.replication} failed {attempts[i]} times ({exc!r}); "
                "the completed episodes are stored: run again to resume")
        queue.appendleft(i)

    while True:
        while error is None and broken is None and (queue or batches.more()) \
                and len(inflight) < pool.window:
            i = queue.popleft() if queue else batches.next(pool.parallelism())
            try:
                inflight[pool.submit(run_batch, text, h, batches.cut[i])] = i
            except BrokenExecutor as exc:
                queue.appendleft(i)
                broken = exc
        if broken is not None and (pool.owned or not inflight):
            pool.settle(inflight, take, retry, broken)
            if error is None and (queue or batches.more()):
                pool.renew(broken)
                restarts += 1
            broken = None
            continue
        if not inflight:
            break
        finished, _ = wait(inflight, timeout=1.0, return_when=FIRST_COMPLETED)
        pool.check_workers()  # Dask (every 2 s): new workers run this emcsim; some are left
        for fut in finished:
            take(fut, inflight.pop(fut))
        if broken is None and not finished:
            broken = pool.stalled()
    if error is not None:
        raise error
    return restarts
