"""Jobs on worker processes (emcsim.experiments.jobs.map_jobs): results in the order asked,
an endless argument stream closed early, a job whose worker died run again, a job's own
exception raised as it is, and no worker left behind."""

from __future__ import annotations

import contextlib
import itertools
import multiprocessing
from pathlib import Path

import pytest
from helpers import no_worker_left

from emcsim.config import ConfigError
from emcsim.experiments import executors
from emcsim.experiments.batch import _test_hooks
from emcsim.experiments.jobs import map_jobs
from emcsim.experiments.sweep import SweepError, kept_pools


@pytest.mark.timeout(120)
def test_results_come_in_order_on_any_number_of_workers() -> None:
    args = [(i, 2) for i in range(20)]
    assert list(map_jobs(pow, args, workers=0)) == [i * i for i in range(20)]
    assert list(map_jobs(pow, args, workers=2)) == [i * i for i in range(20)]
    no_worker_left()


@pytest.mark.timeout(120)
def test_an_endless_stream_closed_early_keeps_the_pool() -> None:
    with kept_pools():
        with contextlib.closing(map_jobs(pow, ((i, 2) for i in itertools.count()),
                                         workers=2)) as squares:
            assert list(itertools.islice(squares, 7)) == [i * i for i in range(7)]
        pids = {p.pid for p in multiprocessing.active_children()}
        assert len(pids) == 2 and len(executors._KEEPER.get().idle[2]) == 1
        assert list(map_jobs(abs, [(-3,), (4,)], workers=2)) == [3, 4]
        assert {p.pid for p in multiprocessing.active_children()} == pids
    no_worker_left()


@pytest.mark.timeout(120)
def test_a_job_whose_worker_died_runs_again(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("EMCSIM_TEST_CRASH_ONCE", str(tmp_path / "crashed"))
    assert list(map_jobs(_test_hooks, [()] * 5, workers=2)) == [None] * 5
    assert (tmp_path / "crashed").exists()
    no_worker_left()
    (tmp_path / "crashed").unlink()
    with pytest.raises(SweepError, match=r"^job 0 \(_test_hooks\) failed 1 times .*; run again"):
        list(map_jobs(_test_hooks, [()], workers=1, max_retries=0))
    no_worker_left()


@pytest.mark.timeout(120)
def test_a_jobs_own_error_is_raised_as_it_is() -> None:
    with pytest.raises(ValueError, match="invalid literal"):
        list(map_jobs(int, [("1",), ("x",), ("3",)], workers=2))
    no_worker_left()


def test_bad_arguments_are_refused_at_the_call() -> None:
    with pytest.raises(ConfigError, match=r"^workers: -1 is not allowed; allowed: an integer "
                                          r"0 to \d+$"):
        map_jobs(pow, [], workers=-1)
    with pytest.raises(ConfigError, match="^max_retries: 1.5 is not allowed"):
        map_jobs(pow, [], max_retries=1.5)
    with pytest.raises(TypeError, match="^fn: 3 is not callable"):
        map_jobs(3, [])
    assert multiprocessing.active_children() == []  # nothing was spawned
