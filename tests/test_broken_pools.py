"""A sweep survives CPython's process-pool races around a crashed worker.

CPython 3.11's ``ProcessPoolExecutor`` spawns workers inside ``submit`` while its manager
thread marks the pool broken without the lock ``submit`` holds. Each test below forces one
of the states this race leaves (a slow spawn, or a manager thread that dies while breaking
the pool) and checks that the sweep still ends, with the records of an undisturbed run, and
leaves no worker process behind. Before the fix the first two hung for ever (the CI run of
2026-12-15 stopped after 90 minutes in ``test_crashed_worker_is_retried``).
"""

from __future__ import annotations

import concurrent.futures.process as cf_process
import multiprocessing
import multiprocessing.context as mp_context
import threading
import time
from pathlib import Path

import pytest
from helpers import no_worker_left, stored_records, tiny_sweep

from emcsim.experiments import executors
from emcsim.experiments.sweep import run_sweep


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple, str]:
    path = tmp_path_factory.mktemp("ref") / "ref.db"
    run_sweep(tiny_sweep(), path, workers=0, progress=False)
    return stored_records(path)


def _spawn_during_the_crash(monkeypatch: pytest.MonkeyPatch, marker: Path, where: str) -> None:
    """Every worker spawned after the first one waits for the crash (``marker`` exists, at
    most 5 s) and 0.3 s more, so that the pool's manager thread breaks the pool meanwhile:
    ``before`` its process exists, or ``after`` (it exists, the pool has not listed it)."""
    spawns = [0]

    def wait_for_the_crash() -> None:
        spawns[0] += 1
        if spawns[0] > 1:
            deadline = time.monotonic() + 5
            while not marker.exists() and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(0.3)

    def slowed(orig: object) -> object:
        def start(process_obj: object) -> object:
            if where == "before":
                wait_for_the_crash()
            popen = orig(process_obj)
            if where == "after":
                wait_for_the_crash()
            return popen
        return staticmethod(start)

    # spawned or forked from the fork server (emcsim.experiments.fork_server), alike
    for kind in (mp_context.SpawnProcess, getattr(mp_context, "ForkServerProcess", None)):
        if kind is not None:
            monkeypatch.setattr(kind, "_Popen", slowed(kind._Popen))


@pytest.mark.timeout(240)
@pytest.mark.parametrize("where", ["before", "after"])
@pytest.mark.parametrize("start_all", [True, False], ids=["start-all", "spawn-on-submit"])
def test_a_crash_while_a_worker_is_spawned(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                           reference: dict, where: str,
                                           start_all: bool) -> None:
    # spawn-on-submit: the pool as CPython makes it, without the sweep's own start-up of
    # every worker, so that the second worker is spawned while the first one crashes.
    # "after" then leaves a worker that was spawned too late to be terminated (joined for
    # ever without the kill in _Pool.retire); "before" makes submit fail with an OSError.
    if not start_all:
        monkeypatch.setattr(executors, "_start_all", lambda ex, workers: None)
    _spawn_during_the_crash(monkeypatch, tmp_path / "crashed", where)
    monkeypatch.setenv("EMCSIM_TEST_CRASH_ONCE", str(tmp_path / "crashed"))
    summary = run_sweep(tiny_sweep(), tmp_path / "c.db", workers=2, batch_size=2, progress=False)
    assert (tmp_path / "crashed").exists() and summary.restarts >= 1
    assert summary.ran == 12
    assert stored_records(tmp_path / "c.db") == reference
    no_worker_left()


@pytest.mark.timeout(240)
def test_a_pool_whose_manager_thread_died_is_replaced(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch,
                                                      reference: dict) -> None:
    # The manager thread dies while it breaks the pool (as "dictionary changed size during
    # iteration" can kill it when a submit races with it): no future of that pool is ever
    # set. The sweep takes the pool for broken after STALL_S (5 s; 1 s here, the test is of
    # what follows, not of the wait) and goes on.
    def dies(self: object, cause: object) -> None:
        raise RuntimeError("injected: the manager thread died")

    monkeypatch.setattr(executors, "STALL_S", 1.0)

    monkeypatch.setattr(cf_process._ExecutorManagerThread, "terminate_broken", dies)
    seen: list[BaseException] = []
    monkeypatch.setattr(threading, "excepthook", lambda args: seen.append(args.exc_value))
    monkeypatch.setenv("EMCSIM_TEST_CRASH_ONCE", str(tmp_path / "crashed"))
    summary = run_sweep(tiny_sweep(), tmp_path / "m.db", workers=2, batch_size=2, progress=False)
    assert [str(e) for e in seen] == ["injected: the manager thread died"]
    assert summary.restarts >= 1 and summary.ran == 12
    assert stored_records(tmp_path / "m.db") == reference
    no_worker_left()


def test_a_worker_pool_starts_every_worker_at_once() -> None:
    # The defence against the race at its root: no submit is left to spawn a worker.
    before = set(multiprocessing.active_children())
    ex = executors.worker_pool(3)
    try:
        started = set(multiprocessing.active_children()) - before
        assert len(started) == 3
        assert ex.submit(int, "7").result(timeout=60) == 7
        assert set(multiprocessing.active_children()) - before == started  # none spawned
    finally:
        executors.shutdown_pool(ex)
    no_worker_left()


@pytest.mark.timeout(240)
def test_a_passed_pool_that_breaks_stops_the_sweep_with_one_error(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, reference: dict) -> None:
    # A passed executor is not the sweep's to restart: the sweep waits for its futures,
    # then stops; the caller's shutdown_pool still returns, and a rerun resumes.
    monkeypatch.setenv("EMCSIM_TEST_CRASH_ONCE", str(tmp_path / "crashed"))
    ex = executors.worker_pool(2)
    try:
        with pytest.raises(RuntimeError, match="the executor broke .* run the sweep again"):
            run_sweep(tiny_sweep(), tmp_path / "p.db", executor=ex, workers=2, batch_size=2,
                      progress=False)
    finally:
        executors.shutdown_pool(ex)
    no_worker_left()
    run_sweep(tiny_sweep(), tmp_path / "p.db", workers=0, progress=False)
    assert stored_records(tmp_path / "p.db") == reference
