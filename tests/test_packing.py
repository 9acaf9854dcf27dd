"""Batches of a sweep: guided on local workers, packed by duration on Dask (issue 24)."""

from __future__ import annotations

import math

import pytest

from emcsim.config import ConfigError
from emcsim.experiments.packing import DEFAULT_TASK_SECONDS, MAX_TASKS, Batches, make_batches


def _drain(b: Batches, parallelism: int = 4, episode_s: float | None = None) -> list[tuple]:
    """Hand out every batch; after each, report its tasks as timed at ``episode_s`` each."""
    out = []
    while b.more():
        batch = b.cut[b.next(parallelism)]
        out.append(batch)
        if episode_s is not None:
            b.measured(episode_s * len(batch), len(batch))
    return out


def test_guided_and_fixed_sizes_are_cut_at_once() -> None:
    tasks = list(range(100))
    b = Batches(tasks, parallelism=2)
    assert b.cut == make_batches(tasks, None, 2)  # every batch known before any result
    assert [t for batch in _drain(b) for t in batch] == tasks
    fixed = Batches(tasks, size=7, task_seconds=2.0)  # a fixed size wins
    assert [len(x) for x in _drain(fixed)] == [7] * 14 + [2]


def test_packed_batches_last_about_task_seconds() -> None:
    tasks = list(range(5000))
    b = Batches(tasks, parallelism=4, task_seconds=2.0)
    got = _drain(b, episode_s=0.02)  # 2 s / 0.02 s = 100 episodes a batch
    assert [t for batch in got for t in batch] == tasks  # each task once, in order
    assert len(got[0]) == 1  # nothing measured yet: the floor
    sizes = [len(x) for x in got]
    assert sizes[1:30] == [100] * 29
    # the tail shrinks (a quarter of the remaining tasks per worker): the last batches end
    # together
    assert sizes[-1] < 100 and all(a >= b for a, b in zip(sizes[1:-1], sizes[2:], strict=True))
    assert b.episode_s == pytest.approx(0.02)


def test_packed_batches_follow_the_measured_time() -> None:
    b = Batches(list(range(10_000)), parallelism=8, task_seconds=DEFAULT_TASK_SECONDS)
    b.next()
    b.measured(0.5, 1)  # a slow episode: 4 a batch
    assert len(b.cut[b.next(8)]) == 4
    b.measured(0.0, 0)  # nothing timed (a worker's first episode) changes nothing
    b.measured(math.nan, 3)
    assert len(b.cut[b.next(8)]) == 4
    b.measured(9.5, 99)  # 10 s over the 100 timed episodes: 20 a batch
    assert len(b.cut[b.next(8)]) == 20


@pytest.mark.parametrize("episode_s", [None, 1e-4, 0.02, 5.0])
def test_a_large_sweep_is_at_most_max_tasks_batches(episode_s: float | None) -> None:
    # 10^6 episodes are at most MAX_TASKS = 10^4 tasks whatever the episode time: every
    # batch holds at least ceil(10^6 / 10^4) = 100 tasks
    assert Batches(range(10**6), task_seconds=2.0).floor == 10**6 // MAX_TASKS
    b = Batches(range(20_000), task_seconds=2.0, parallelism=64, max_tasks=200)
    got = _drain(b, parallelism=64, episode_s=episode_s)
    assert len(got) <= 200
    assert all(len(x) >= 100 for x in got[:-1])
    assert sum(len(x) for x in got) == 20_000


def test_run_sweep_refuses_bad_task_seconds(tmp_path) -> None:
    from emcsim.config import Scenario
    from emcsim.experiments.sweep import run_sweep

    for bad in (0, -1.0, math.inf, math.nan, "2", True):
        with pytest.raises(ConfigError, match="task_seconds"):
            run_sweep(Scenario(), tmp_path / "s.db", task_seconds=bad, progress=False)
    with pytest.raises(ConfigError, match="at most one"):
        run_sweep(Scenario(), tmp_path / "s.db", task_seconds=2.0, batch_size=4,
                  progress=False)
    assert not (tmp_path / "s.db").exists()
