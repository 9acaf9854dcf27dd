"""Local worker pools kept between sweeps (:func:`emcsim.experiments.sweep.kept_pools`).

Two sweeps in one context run on the same worker processes and store the records of
separate sweeps; a worker killed between them is replaced; an error shuts the pool down
instead of keeping it; and no worker outlives the context, however it ends.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import signal
import time
from pathlib import Path

import pytest
from helpers import no_worker_left

from emcsim.config import Scenario, SweepConfig
from emcsim.experiments import executors
from emcsim.experiments.store import ResultStore
from emcsim.experiments.sweep import SweepError, kept_pools, run_sweep


def tiny(name: str, servers: tuple[int, ...]) -> Scenario:
    """40 ticks, len(servers) cells x 2 replications x 2 controllers."""
    base = Scenario().with_overrides({"mpc.max_ticks": 40})
    sweep = SweepConfig(axes=(("network.n_servers", servers),), replications=2)
    return dataclasses.replace(base, name=name, sweep=sweep)


A, B = tiny("kept-a", (0, 2)), tiny("kept-b", (1,))


def records(path: Path) -> dict[tuple, str]:
    with ResultStore(path, create=False) as store:
        return {(r["scenario_hash"], r["cell"], r["replication"], r["controller"]):
                json.dumps(r["record"], sort_keys=True) for r in store.records()}


@pytest.fixture(scope="module")
def separate(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple, str]:
    """The records of the two sweeps run separately (in this process: records do not
    depend on the executor)."""
    path = tmp_path_factory.mktemp("separate") / "s.db"
    run_sweep(A, path, workers=0, progress=False)
    run_sweep(B, path, workers=0, progress=False)
    return records(path)


def _pids() -> set[int]:
    return {p.pid for p in multiprocessing.active_children()}


@pytest.mark.timeout(240)
def test_two_sweeps_share_the_workers_and_store_the_records_of_separate_sweeps(
        tmp_path: Path, separate: dict) -> None:
    assert _pids() == set()
    with kept_pools():
        run_sweep(A, tmp_path / "k.db", workers=2, progress=False)
        first = _pids()  # the pool is kept: its two workers are still there
        assert len(first) == 2
        with kept_pools():  # nested: the outer context's pools
            run_sweep(B, tmp_path / "k.db", workers=2, progress=False)
        assert _pids() == first  # the same two processes ran the second sweep
    no_worker_left()
    assert records(tmp_path / "k.db") == separate


@pytest.mark.timeout(240)
def test_a_worker_killed_between_sweeps_is_replaced(tmp_path: Path, separate: dict) -> None:
    with kept_pools():
        run_sweep(A, tmp_path / "k.db", workers=2, progress=False)
        first = _pids()
        victim = min(first)
        os.kill(victim, signal.SIGKILL)
        deadline = time.monotonic() + 10
        while victim in _pids() and time.monotonic() < deadline:
            time.sleep(0.02)
        summary = run_sweep(B, tmp_path / "k.db", workers=2, progress=False)
        assert summary.ran == 4
        second = _pids()
        assert len(second) == 2 and not second & first  # a new pool, the old one gone
    no_worker_left()
    assert records(tmp_path / "k.db") == separate


@pytest.mark.timeout(240)
def test_a_sweep_that_fails_does_not_keep_its_pool(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("EMCSIM_TEST_CRASH_ONCE", str(tmp_path / "crashed"))
    with kept_pools():
        with pytest.raises(SweepError, match="failed 1 times"):
            run_sweep(A, tmp_path / "f.db", workers=2, batch_size=2, max_retries=0,
                      progress=False)
        no_worker_left()  # shut down as without the context, not kept
        assert executors._KEEPER.get().idle == {}


@pytest.mark.timeout(240)
def test_no_worker_outlives_a_context_left_by_an_exception(tmp_path: Path) -> None:
    with pytest.raises(KeyboardInterrupt), kept_pools():
        run_sweep(B, tmp_path / "e.db", workers=2, progress=False)
        assert len(_pids()) == 2
        raise KeyboardInterrupt
    no_worker_left()
    assert executors._KEEPER.get() is None
