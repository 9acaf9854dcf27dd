"""A sweep's unit of work and the worker side: :class:`Task` (one episode of a sweep),
:func:`run_batch` (a batch of tasks run in a worker, the rows it returns),
:func:`prepare_sweep` (the sweep's first task: the first cell's world, the fleet checks and
the observation histories still to build), :func:`collect_runs` (a chunk of a history's
collection runs) and :func:`save_group_histories` (a history group assembled and saved).
Workers rebuild the cells from the base scenario's TOML text, cached per process, so a
batch is a few kilobytes to send. The driver is :mod:`emcsim.experiments.sweep` (and
:mod:`emcsim.experiments.prepare` for the tasks before the batches).
"""

from __future__ import annotations

import contextlib
import os
import time
import tomllib
from functools import lru_cache
from typing import TYPE_CHECKING, Any, NamedTuple

import emcsim
from emcsim.config import Scenario
from emcsim.experiments.store import EpisodeRow

if TYPE_CHECKING:
    from emcsim.sim.collection import CollectionRun

__all__ = ["Task", "collect_runs", "prepare_sweep", "run_batch", "save_group_histories"]


class Task(NamedTuple):
    """One episode of a sweep: a cell, a replication and a controller, and its seed."""

    cell: int
    replication: int
    controller: str
    seed: int

    @property
    def key(self) -> tuple[int, int, str]:
        """``(cell, replication, controller)``, the key of its store row."""
        return self.cell, self.replication, self.controller


@lru_cache(maxsize=8)
def _base(scenario_toml: str) -> Scenario:
    return Scenario.from_dict(tomllib.loads(scenario_toml))


@lru_cache(maxsize=8)
def _cells(scenario_toml: str) -> tuple[str, list[tuple[dict[str, Any], Scenario]]]:
    base = _base(scenario_toml)
    return base.content_hash, base.cells()


def _plain(value: Any) -> Any:
    """A record value as a plain Python scalar (NumPy scalars unwrapped)."""
    return value if value is None or isinstance(value, bool | int | float | str) \
        else value.item()


def _test_hooks() -> None:
    """Fault injection, for the tests only (inactive unless the variables are set).

    ``EMCSIM_TEST_CRASH_ONCE=<path>``: the first task (or chunk of collection runs,
    :func:`collect_runs`) to run while ``<path>`` does not exist creates it and kills its
    worker process (``os._exit(1)``).
    ``EMCSIM_TEST_TASK_DELAY_S=<s>``: every task (and chunk) sleeps this long first.
    ``EMCSIM_TEST_PREPARE_S=<path>:<s>``: :func:`prepare_sweep` creates ``<path>`` and then
    sleeps ``<s>`` seconds (a long preparation, to interrupt).
    ``EMCSIM_TEST_TASK_GATE=<path>``: every batch (and chunk) of a process but its first
    waits until ``<path>`` exists before its first task (at most two minutes): a sweep held
    running for as long as a test needs, and no longer (:func:`_gate`).
    """
    marker = os.environ.get("EMCSIM_TEST_CRASH_ONCE")
    if marker:
        with contextlib.suppress(FileExistsError):
            os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            os._exit(1)
    time.sleep(float(os.environ.get("EMCSIM_TEST_TASK_DELAY_S", 0)))


def _gate() -> None:
    """``EMCSIM_TEST_TASK_GATE`` (:func:`_test_hooks`), at the start of a batch or chunk."""
    gate = os.environ.get("EMCSIM_TEST_TASK_GATE")
    if gate:
        if _GATE_PASSED[0]:
            deadline = time.monotonic() + 120.0
            while not os.path.exists(gate) and time.monotonic() < deadline:
                time.sleep(0.02)
        _GATE_PASSED[0] = True


#: Whether this process has started a batch past ``EMCSIM_TEST_TASK_GATE`` (:func:`_gate`).
_GATE_PASSED = [False]


#: Whether this process has run an episode (its first builds the world and loads or
#: compiles the kernels: not a measure of the episodes to come).
_WARM = [False]


def run_batch(scenario_toml: str, scenario_hash: str, tasks: tuple[Task, ...]
              ) -> tuple[str, list[EpisodeRow], tuple[float, int]]:
    """Run a batch of tasks in a worker; return (emcsim version, rows, timing).

    The cell scenarios are rebuilt from the base scenario's TOML text (cached per
    process), so a batch is a few kilobytes to send. ``timing`` is ``(seconds, episodes)``
    of the batch's warm episodes (all but this process's first), from which the driver
    packs the next batches (:class:`~emcsim.experiments.packing.Batches`).
    """
    from emcsim.sim.episode import run_episode  # the kernels: in the workers only

    cells = _worker_cells(scenario_toml, scenario_hash)
    rows = []
    seconds, timed = 0.0, 0
    _gate()
    for t in tasks:
        _test_hooks()
        overrides, cell = cells[t.cell]
        t0 = time.perf_counter()
        res = run_episode(cell, t.seed, controller=t.controller)
        if _WARM[0]:
            seconds += time.perf_counter() - t0
            timed += 1
        _WARM[0] = True
        cars = tuple({k: _plain(v) for k, v in c.record().items()} for c in res.cars)
        rows.append(EpisodeRow(scenario_hash, t.cell, t.replication, t.controller,
                               cell.content_hash, overrides, t.seed,
                               {k: _plain(v) for k, v in res.record().items()},
                               emcsim.__version__, cars))
    return emcsim.__version__, rows, (seconds, timed)


def _worker_cells(scenario_toml: str, scenario_hash: str
                  ) -> list[tuple[dict[str, Any], Scenario]]:
    h, cells = _cells(scenario_toml)
    if h != scenario_hash:
        raise RuntimeError(f"worker rebuilt scenario {h}, expected {scenario_hash}: the "
                           "worker's emcsim differs from the driver's")
    return cells


def prepare_sweep(scenario_toml: str, scenario_hash: str, cell: int) -> tuple[int, ...]:
    """Run in a worker before any batch: build the world of ``cell`` (a scenario without a
    reference path fails here, with its :class:`~emcsim.config.ConfigError`) and check every
    cell's fleet against its roads (:func:`~emcsim.sim.traffic.check_traffic`). Returns, per
    history group of the cells (:func:`~emcsim.sim.history.history_groups`), the collection
    runs its histories not yet cached need (0: all are cached).

    The driver then has the runs collected in chunks on every worker (:func:`collect_runs`)
    and each group assembled and saved by one (:func:`save_group_histories`); every worker
    loads the cached files at its first episode (:mod:`emcsim.experiments.prepare`). The
    driver itself never loads the kernels: its memory is the store's and the scheduling's,
    not numba's (issue 12's memory figure).
    """
    from emcsim.sim.history import runs_needed
    from emcsim.sim.traffic import check_traffic
    from emcsim.world.world import world_for

    cells = _worker_cells(scenario_toml, scenario_hash)
    world_for(cells[cell][1])
    for _, sc in cells:  # a flow a district's routes cannot carry: refused before any episode
        check_traffic(sc)
    prepare = os.environ.get("EMCSIM_TEST_PREPARE_S")  # fault injection: _test_hooks
    if prepare:
        mark, _, seconds = prepare.rpartition(":")
        open(mark, "w").close()  # noqa: SIM115 - a marker file, created empty
        time.sleep(float(seconds))
    return tuple(runs_needed(sc, oms) for sc, oms in _groups(scenario_toml, scenario_hash))


@lru_cache(maxsize=8)
def _groups(scenario_toml: str, scenario_hash: str) -> list[tuple[Scenario, list[int]]]:
    from emcsim.sim.history import history_groups

    _worker_cells(scenario_toml, scenario_hash)  # the same emcsim as the driver's
    return history_groups(_base(scenario_toml))


def collect_runs(scenario_toml: str, scenario_hash: str, group: int, start: int, stop: int
                 ) -> list[CollectionRun]:
    """Run collection runs ``start .. stop - 1`` of history group ``group`` (its index in
    the list whose run counts :func:`prepare_sweep` returned) in a worker; return them as
    :class:`~emcsim.sim.collection.CollectionRun` (what a history reads of a run)."""
    from emcsim.sim.episode import run_episode
    from emcsim.sim.history import collection_runs

    _gate()
    _test_hooks()
    sc, _ = _groups(scenario_toml, scenario_hash)[group]
    return collection_runs(sc, start, stop, run_episode)


def save_group_histories(scenario_toml: str, scenario_hash: str, group: int,
                         runs: list[CollectionRun]) -> int:
    """Assemble and save the histories of group ``group`` not yet cached from its
    collection runs (all of them, in order: :func:`collect_runs`' chunks joined) in a
    worker; return how many were saved. The assembly is
    :func:`~emcsim.control.priors.collect_history`, whose module defines numba kernels:
    it runs here, not in the driver."""
    from emcsim.sim.history import save_histories

    sc, omegas = _groups(scenario_toml, scenario_hash)[group]
    return len(save_histories(sc, omegas, runs))
