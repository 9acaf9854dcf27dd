"""Jobs on worker processes: a function mapped over arguments, the results in order, a job
whose worker died resubmitted.

A sweep's episodes go to its workers in batches (:func:`emcsim.experiments.sweep.run_sweep`);
the other work a driver hands to workers goes through :class:`Jobs`: on a sweep's own pool
the tasks before its batches (:mod:`emcsim.experiments.prepare`: the first cell's world, the
observation histories' collection runs), and through :func:`map_jobs` on local workers of
its own (kept between calls under :func:`~emcsim.experiments.executors.kept_pools`), such as
the screening of Fig. 8's maps in ``analysis/reproduce_paper.py``.

The crash rules are the sweep's (:mod:`emcsim.experiments.executors`): a pool that breaks
(a worker killed, out of memory) is retired at once, every job it left unset is
resubmitted on a new pool, and a job that fails more than ``max_retries`` times stops the
work with :class:`~emcsim.experiments.executors.SweepError`. An exception a job raises
itself is raised by the iterator as it is, at once.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, BrokenExecutor, Future, wait
from typing import Any

from emcsim.config import ConfigError
from emcsim.endings import interrupt_of
from emcsim.experiments.executors import SweepError, _Pool, _sigint_ignored, max_workers
from emcsim.validation import show

__all__ = ["Jobs", "map_jobs"]


class Jobs:
    """Jobs on a sweep's pool (:class:`~emcsim.experiments.executors._Pool`), in a bounded
    window (``pool.window`` in flight), retried after crashes.

    Attributes
    ----------
    restarts : int
        Pool replacements and resubmissions so far (a sweep's summary counts them).
    """

    def __init__(self, pool: _Pool, max_retries: int) -> None:
        self.pool, self.max_retries, self.restarts = pool, max_retries, 0

    def one(self, fn: Callable[..., Any], args: tuple[Any, ...],
            describe: Callable[[tuple[Any, ...]], str] | None = None,
            advice: str = "run again") -> Any:
        """``fn(*args)`` on a worker (:meth:`ordered` of one job)."""
        (value,) = self.ordered(fn, [args], describe, advice)
        return value

    def ordered(self, fn: Callable[..., Any], args: Iterable[tuple[Any, ...]],
                describe: Callable[[tuple[Any, ...]], str] | None = None,
                advice: str = "run again") -> Iterator[Any]:
        """``fn(*a)`` for each ``a`` of ``args`` (consumed lazily, a window ahead), yielded
        in the order of ``args``.

        ``describe(a)`` names a job in the :class:`SweepError` of one that failed more than
        ``max_retries`` times, followed by ``advice``. Closing the iterator early cancels
        the jobs not yet started (those running finish on their workers).
        """
        pool = self.pool
        source = iter(args)
        jobs: dict[int, tuple[Any, ...]] = {}  # the arguments of every job not yet yielded
        queue: deque[int] = deque()  # jobs to resubmit
        attempts: Counter[int] = Counter()
        inflight: dict[Future[Any], int] = {}
        results: dict[int, Any] = {}
        given = done = 0
        exhausted = False
        broken: BaseException | None = None
        retired: BaseException | None = None  # the pool retired, renewed at the next submit

        def retry(i: int, exc: BaseException) -> None:
            attempts[i] += 1
            if attempts[i] > self.max_retries:
                what = describe(jobs[i]) if describe is not None else \
                    f"job {i} ({getattr(fn, '__name__', fn)})"
                raise SweepError(f"{what} failed {attempts[i]} times ({exc!r}); "
                                 f"{advice}") from exc
            queue.appendleft(i)

        def take(fut: Future[Any], i: int) -> None:
            nonlocal broken
            try:
                results[i] = fut.result()
            except pool.retryable as exc:
                if isinstance(exc, BrokenExecutor):
                    broken = broken or exc
                else:
                    self.restarts += 1
                retry(i, exc)

        try:
            while True:
                while done in results:
                    value = results.pop(done)
                    del jobs[done]
                    done += 1
                    yield value
                while broken is None and len(inflight) < pool.window \
                        and (queue or not exhausted):
                    if queue:
                        i = queue.popleft()
                    else:
                        try:
                            jobs[given] = tuple(next(source))
                        except StopIteration:
                            exhausted = True
                            break
                        i, given = given, given + 1
                    try:
                        if retired is not None:
                            pool.renew(retired)
                            retired = None
                            self.restarts += 1
                        inflight[pool.submit(fn, *jobs[i])] = i
                    except BrokenExecutor as exc:
                        queue.appendleft(i)
                        broken = exc
                if broken is not None and (pool.owned or not inflight):
                    pool.settle(inflight, take, retry, broken)
                    retired, broken = broken, None
                    continue
                if not inflight:
                    if done in results:
                        continue
                    return
                finished, _ = wait(inflight, timeout=1.0, return_when=FIRST_COMPLETED)
                pool.check_workers()
                for fut in finished:
                    take(fut, inflight.pop(fut))
                if broken is None and not finished:
                    broken = pool.stalled()
        finally:
            for fut in inflight:
                fut.cancel()


def map_jobs(fn: Callable[..., Any], args: Iterable[tuple[Any, ...]], *, workers: int = 1,
             max_retries: int = 3,
             describe: Callable[[tuple[Any, ...]], str] | None = None) -> Iterator[Any]:
    """``fn(*a)`` for each ``a`` of ``args`` on ``workers`` local worker processes; an
    iterator of the results, in the order of ``args``.

    The workers are a sweep's (:func:`~emcsim.experiments.executors.worker_pool`: they
    ignore Ctrl-C and die with this process), spawned at the first ``next`` or, under
    :func:`~emcsim.experiments.executors.kept_pools`, taken from the context and handed
    back at the end. ``args`` is read lazily, a window of twice the workers ahead, so it
    may be endless: close the iterator (``contextlib.closing``) when enough results are in;
    the jobs not yet started are then cancelled, and the pool is shut down or handed back.
    A job whose worker died is resubmitted (at most ``max_retries`` times, then
    :class:`~emcsim.experiments.executors.SweepError`, its message naming the job by
    ``describe(a)``); an exception ``fn`` raises comes out of the iterator as it is.

    Parameters
    ----------
    fn : callable
        A function the workers can import (a module-level function).
    args : iterable of tuple
        The arguments of each job.
    workers : int
        Worker processes, at most :func:`~emcsim.experiments.executors.max_workers`;
        ``0`` runs every job in this process, in order.
    max_retries : int
        Resubmissions of a job whose worker died.
    describe : callable, optional
        ``describe(a) -> str``: the job's name in an error message.

    Raises
    ------
    ConfigError
        ``workers`` or ``max_retries`` out of range (at the call, before any job).
    TypeError
        ``fn`` or ``describe`` not callable.
    """
    if not callable(fn) or (describe is not None and not callable(describe)):
        bad = "fn" if not callable(fn) else "describe"
        raise TypeError(f"{bad}: {show(fn if bad == 'fn' else describe)} is not callable; "
                        "allowed: a function")
    for name, value, hi in (("workers", workers, max_workers()), ("max_retries", max_retries,
                                                                   None)):
        if type(value) is not int or value < 0 or (hi is not None and value > hi):
            top = f" to {hi}" if hi is not None else " or more"
            raise ConfigError(f"{name}: {show(value)} is not allowed; allowed: an integer "
                              f"0{top}")
    return _mapped(fn, args, workers, max_retries, describe)


def _mapped(fn: Callable[..., Any], args: Iterable[tuple[Any, ...]], workers: int,
            max_retries: int, describe: Callable[[tuple[Any, ...]], str] | None
            ) -> Iterator[Any]:
    pool = _Pool(workers, None, None)  # at the first next(): an unstarted iterator holds none
    try:
        yield from Jobs(pool, max_retries).ordered(fn, args, describe)
    except GeneratorExit:  # closed early: a normal end (the pool is kept or shut down)
        pool.close(cancel=False)
        raise
    except BaseException as caught:  # Ctrl-C or SIGTERM (emcsim.endings): stop the workers now
        with _sigint_ignored():
            pool.close(cancel=True, terminate=interrupt_of(caught) is not None)
        raise
    pool.close(cancel=False)
