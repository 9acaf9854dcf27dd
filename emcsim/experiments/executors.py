"""The executors a sweep submits to: local worker processes, a Dask cluster, or any
``concurrent.futures.Executor`` (used by :mod:`emcsim.experiments.sweep`).

Local workers are forked from the warm fork server or spawned
(:mod:`emcsim.experiments.fork_server`), and start with :func:`worker_init`, so they ignore
Ctrl-C (the driver stops them) and exit within about a second of their driver's death, even
a ``kill -9`` (a parent-death signal on Linux, a watch thread everywhere). A Dask cluster is
checked before it is used: a malformed or unreachable scheduler, or a worker that cannot run
this emcsim (missing, another version or source), raises :class:`ClusterError`
(:mod:`emcsim.experiments.dask_cluster`'s checks); a cluster left without workers stops the
sweep with :class:`SweepError`.

Under :func:`kept_pools` a process keeps its local pools between sweeps: a sweep takes a
healthy kept pool of its worker count instead of starting one (the world and the kernels
not preloaded cost a forked pool about 0.1 s, a spawned one about a second), recovers from
crashes as always, and hands the pool back at its normal end; leaving the context shuts the
kept pools down.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import BrokenExecutor, Executor, Future
from concurrent.futures.process import BrokenProcessPool, ProcessPoolExecutor
from contextvars import ContextVar
from typing import Any

import emcsim
from emcsim.endings import signals_ignored
from emcsim.experiments.dask_cluster import (
    FIRST_WORKER_S,
    ClusterError,
    _connect,
    _first_worker,
    _identity,
    _probe,
    _require_dask,
    check_scheduler,
)
from emcsim.experiments.fork_server import (
    adopt_inert,
    forget_server_pipe,
    inert_values,
    pool_context,
)

__all__ = ["FIRST_WORKER_S", "ClusterError", "SweepError", "check_scheduler", "die_with_parent",
           "kept_pools", "max_workers", "shutdown_pool", "worker_init", "worker_pool"]


def max_workers() -> int:
    """The most local worker processes a sweep starts: 4 per CPU."""
    return 4 * (os.cpu_count() or 1)


class SweepError(RuntimeError):
    """A batch failed more often than the retry limit allows, or the cluster has no
    workers left."""


# -- worker processes ---------------------------------------------------------------------
def worker_init(driver_pid: int, parent_signal: bool = True, forked: bool = False,
                inert: dict[str, str] | None = None) -> None:
    """Initializer of a sweep's worker processes.

    Ctrl-C is ignored (a terminal sends it to the whole process group; the driver stops
    its workers itself), and the worker exits as soon as its driver is gone, however the
    driver ended: on Linux the kernel sends it SIGKILL when its parent dies
    (``PR_SET_PDEATHSIG``): the driver itself when the worker was spawned (when
    ``parent_signal``: the pool is used from the thread that spawns the workers), or, when
    ``forked`` from the fork server (:mod:`emcsim.experiments.fork_server`), the fork
    server, which exits as soon as the driver is gone; and on every platform a daemon
    thread checks every 0.5 s that the parent and the driver are alive (it runs whenever
    the worker's Python code does, between numba calls). A forked worker takes the
    driver's values of the variables that do not keep it from forking (``inert``:
    :func:`~emcsim.experiments.fork_server.adopt_inert`).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    parent = os.getppid() if forked else driver_pid
    if forked:
        forget_server_pipe()  # else the fork server would outlive the driver
        adopt_inert(inert or {})
    if parent_signal or forked:
        die_with_parent()
    if not _alive(parent, driver_pid):  # gone before the signal was set up
        os._exit(1)
    threading.Thread(target=_watch_driver, args=(parent, driver_pid), daemon=True,
                     name="emcsim-driver-watch").start()


def die_with_parent() -> None:
    """On Linux, have the kernel send this process SIGKILL when its parent dies
    (``PR_SET_PDEATHSIG``); elsewhere, or where that fails, nothing."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)


def _alive(parent: int, driver_pid: int) -> bool:
    """Whether this process's parent is still ``parent`` and the driver still exists."""
    if os.getppid() != parent:
        return False
    if parent == driver_pid:
        return True
    try:
        os.kill(driver_pid, 0)
    except OSError:  # gone, or another user's process (not ours: a reused process id)
        return False
    return True


def _watch_driver(parent: int, driver_pid: int) -> None:
    while _alive(parent, driver_pid):
        time.sleep(0.5)
    os._exit(1)


def worker_pool(workers: int, method: str | None = None) -> ProcessPoolExecutor:
    """A process pool of ``workers`` sweep workers (:func:`worker_init`), forked from the
    warm fork server where it can be used, else spawned (``method``:
    :func:`~emcsim.experiments.fork_server.pool_context`).

    Use it from one thread (the one that submits: Python starts the workers there). A
    pool passed to :func:`run_sweep` as ``executor`` is not shut down by it.
    """
    ctx = pool_context(method)
    forked = ctx.get_start_method() == "forkserver"
    ex = ProcessPoolExecutor(workers, mp_context=ctx, initializer=worker_init,
                             initargs=(os.getpid(),
                                       threading.current_thread() is threading.main_thread(),
                                       forked, inert_values()))
    with _sigint_blocked():
        _start_all(ex, workers)  # every worker now: see "a broken local pool" below
    return ex


def shutdown_pool(ex: ProcessPoolExecutor, terminate: bool = False) -> None:
    """Shut a :func:`worker_pool` down and wait for it; a broken pool's workers are killed
    first (else its manager thread may wait for one of them forever), and with
    ``terminate`` (after Ctrl-C or SIGTERM) every worker, without waiting for its task."""
    if terminate or _pool_broken(ex):
        _kill_workers(ex)
    ex.shutdown(wait=True, cancel_futures=terminate)


# -- a broken local pool ---------------------------------------------------------------------
# CPython's ProcessPoolExecutor (3.11 at least) spawns its workers in ``submit``, while its
# manager thread marks the pool broken without the lock that ``submit`` holds. A worker that
# dies while ``submit`` spawns another can thus leave a worker spawned too late to be
# terminated, which the manager thread then joins forever (``shutdown(wait=True)`` never
# returns); a ``submit`` that fails with ``OSError`` (the call queue is already closed)
# instead of ``BrokenProcessPool``; or, when the manager thread dies, futures that nobody
# will ever set (each state is forced in ``tests/test_broken_pools.py``). The sweep's own
# pools therefore start all their workers at once (:func:`_start_all`), kill a broken
# pool's workers before it is shut down (:func:`_kill_workers`), drop the futures a retired
# pool left unset, and take a pool whose worker died unnoticed for broken after
# :data:`STALL_S` seconds (:meth:`_Pool.stalled`).
STALL_S = 5.0


def _start_all(ex: ProcessPoolExecutor, workers: int) -> None:
    """Spawn all ``workers`` processes now: no spawn is left for a ``submit`` that could race
    with a crash (each ``submit`` with no idle worker spawns one)."""
    for _ in range(workers):
        ex.submit(int)


def _workers(ex: ProcessPoolExecutor) -> list[multiprocessing.process.BaseProcess]:
    """The worker processes of ``ex`` (those its manager thread would join; none once it
    has been shut down)."""
    return list((getattr(ex, "_processes", None) or {}).values())


def _kill_workers(ex: ProcessPoolExecutor) -> None:
    """SIGKILL every worker process of ``ex``."""
    for p in _workers(ex):
        with contextlib.suppress(Exception):
            p.kill()


def _pool_broken(ex: ProcessPoolExecutor) -> bool:
    """Whether ``ex``'s manager thread has marked it broken."""
    return bool(getattr(ex, "_broken", False))


@contextlib.contextmanager
def _sigint_blocked():
    """Block SIGINT in this thread while workers may be spawned: a child inherits the mask,
    so a Ctrl-C before its :func:`worker_init` ran cannot print a traceback from it; the
    driver gets the signal once the mask is restored."""
    if not hasattr(signal, "pthread_sigmask") or \
            threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


#: Ignore a second Ctrl-C (or SIGTERM) while an interrupted sweep cleans up.
_sigint_ignored = signals_ignored


# -- pools kept between sweeps --------------------------------------------------------------
def _healthy(ex: ProcessPoolExecutor) -> bool:
    """Whether ``ex`` can take work: not shut down or broken, its manager thread (once
    started) alive, and every one of its workers alive."""
    procs = _workers(ex)
    manager = getattr(ex, "_executor_manager_thread", None)
    return (not getattr(ex, "_shutdown_thread", False) and not _pool_broken(ex)
            and len(procs) == getattr(ex, "_max_workers", -1)
            and all(p.exitcode is None for p in procs)
            and (manager is None or manager.is_alive()))


class _Keeper:
    """The idle local pools of one :func:`kept_pools` context, by worker count."""

    def __init__(self) -> None:
        self.idle: dict[int, list[ProcessPoolExecutor]] = {}
        self.open = True

    def take(self, workers: int) -> ProcessPoolExecutor | None:
        """A healthy kept pool of ``workers`` workers, no longer kept (None: spawn one). A
        kept pool that broke meanwhile (a worker killed) is shut down, its workers killed."""
        kept = self.idle.get(workers, [])
        while kept:
            ex = kept.pop()
            if _healthy(ex):
                return ex
            shutdown_pool(ex, terminate=True)
        return None

    def give(self, ex: ProcessPoolExecutor, workers: int) -> None:
        """Keep ``ex`` for the next sweep; one that is no longer healthy, or a context that
        has ended, gets it shut down instead (a pool that is not healthy, killed)."""
        healthy = _healthy(ex)
        if self.open and healthy:
            self.idle.setdefault(workers, []).append(ex)
        else:
            shutdown_pool(ex, terminate=not healthy)

    def close(self, terminate: bool) -> None:
        """Shut every kept pool down (``terminate``: kill the workers, wait for nothing)."""
        self.open = False
        pools = [ex for kept in self.idle.values() for ex in kept]
        self.idle.clear()
        for ex in pools:
            shutdown_pool(ex, terminate=terminate)


#: The :func:`kept_pools` context of this thread (None: every sweep spawns its own pool).
_KEEPER: ContextVar[_Keeper | None] = ContextVar("emcsim_kept_pools", default=None)


@contextlib.contextmanager
def kept_pools() -> Iterator[None]:
    """Keep this thread's local worker pools between sweeps while the context lasts.

    Inside it, a sweep (:func:`~emcsim.experiments.sweep.run_sweep` with ``workers >= 1``
    and neither ``executor`` nor ``scheduler``; also
    :func:`~emcsim.experiments.jobs.map_jobs`) takes a kept pool of the same worker count,
    when one is healthy, instead of spawning one: its workers have imported emcsim and
    loaded the kernels already (about a second a pool). The sweep owns the pool while it
    runs: a pool that breaks is replaced exactly as without the context, and at the
    sweep's normal end the pool is handed back to the context instead of being shut down.
    After Ctrl-C, SIGTERM or any error the pool is shut down as it is without the context
    (its workers stopped) and not kept. A kept pool whose worker died between sweeps is
    shut down (its workers killed) when the next sweep asks for one, and that sweep spawns
    a new pool.

    Leaving the context shuts every kept pool down and waits for it; on an exception
    (Ctrl-C included) the workers are killed first. Records do not depend on it: what a
    worker keeps between tasks (worlds, kernels) never changes what an episode computes.

    The pools are this thread's (workers are tied to the thread that spawns them,
    :func:`worker_init`). A nested ``kept_pools()`` shares the outer context's pools; only
    the outermost one shuts them down.

    Examples
    --------
    >>> from emcsim.experiments.sweep import kept_pools, run_sweep
    >>> with kept_pools():  # doctest: +SKIP
    ...     run_sweep("scenarios/latency.toml", "paper.db", workers=2)
    ...     run_sweep("scenarios/density.toml", "paper.db", workers=2)  # the same workers
    """
    if _KEEPER.get() is not None:  # nested: the outer context keeps and closes the pools
        yield
        return
    keeper = _Keeper()
    token = _KEEPER.set(keeper)
    try:
        yield
    except BaseException:
        with _sigint_ignored():
            _KEEPER.reset(token)
            keeper.close(terminate=True)
        raise
    _KEEPER.reset(token)
    keeper.close(terminate=False)


class _InlineExecutor(Executor):
    """``workers=0``: run each batch at once in the calling thread (so that Ctrl-C and a
    debugger reach the episode itself)."""

    _max_workers = 1

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        fut: Future[Any] = Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except Exception as exc:  # noqa: BLE001 - handed over like any executor's
            fut.set_exception(exc)
        return fut


class _Pool:
    """The executor a sweep submits to; replaces its own process pool when it breaks.

    With a Dask scheduler it also checks every worker's emcsim (at connection and as workers
    join) and stops the sweep when the cluster has had no workers for
    ``no_worker_timeout_s``.
    """

    def __init__(self, workers: int, executor: Executor | None, scheduler: str | None,
                 no_worker_timeout_s: float = 120.0,
                 first_worker_s: float = FIRST_WORKER_S) -> None:
        self.workers = workers
        self.client: Any = None
        self.address = scheduler
        self.owned = executor is None and scheduler is None
        self.retryable: tuple[type[BaseException], ...] = (BrokenExecutor,)
        self.no_worker_timeout_s = no_worker_timeout_s
        self._checked: set[str] = set()
        self._check_at = -math.inf
        self._no_workers_since: float | None = None
        self._bad_since: float | None = None
        self._keeper: _Keeper | None = None
        self._closed = False
        if executor is not None:
            self.ex = executor
        elif scheduler is not None:
            import warnings

            distributed = _require_dask(scheduler)
            self.client, said = _connect(distributed, scheduler)
            try:
                _first_worker(self.client, scheduler, first_worker_s)
                self.check_workers(force=True)
            except BaseException:
                self.client.close()
                raise
            if said:  # the workers run this emcsim: Dask's own warnings may be said now
                warnings.warn("Dask: " + "; ".join(said), RuntimeWarning, stacklevel=2)
            self.ex = self.client.get_executor(pure=False)
            self.retryable += (distributed.KilledWorker,)
        else:
            # under kept_pools(): a kept pool of this size, handed back at a normal end
            self._keeper = _KEEPER.get() if workers > 0 else None
            kept = self._keeper.take(workers) if self._keeper is not None else None
            self.ex = kept if kept is not None else self._new_pool()
        self._at = -math.inf

    @property
    def window(self) -> int:
        """Batches in flight at most."""
        return 1 if isinstance(self.ex, _InlineExecutor) else 2 * self.parallelism()

    def _new_pool(self) -> Executor:
        if self.workers == 0:  # this process, this thread
            return _InlineExecutor()
        # forked from the fork server or spawned: the driver (threads, numba/LLVM state)
        # is never forked
        return worker_pool(self.workers)

    def submit(self, *args: Any) -> Future[Any]:
        """``self.ex.submit``; a local pool that broke meanwhile raises BrokenProcessPool."""
        if not isinstance(self.ex, ProcessPoolExecutor):
            return self.ex.submit(*args)
        try:
            with _sigint_blocked():  # workers may be spawned here
                return self.ex.submit(*args)
        except (OSError, RuntimeError) as exc:
            if _pool_broken(self.ex):  # the manager thread broke it during this submit
                raise BrokenProcessPool(f"the process pool broke during a submit ({exc!r})") \
                    from exc
            raise

    def stalled(self) -> BrokenProcessPool | None:
        """Our own local pool that has been broken, or has had a dead worker, for
        :data:`STALL_S` seconds: the exception to treat it with (its futures may never be
        set); else None."""
        ex = self.ex
        if not (self.owned and isinstance(ex, ProcessPoolExecutor)):
            return None
        procs = _workers(ex)
        manager = getattr(ex, "_executor_manager_thread", None)
        bad = (_pool_broken(ex) or any(p.exitcode is not None for p in procs)
               or (manager is not None and not manager.is_alive()))
        now = time.monotonic()
        if not bad:
            self._bad_since = None
            return None
        self._bad_since = self._bad_since or now
        if now - self._bad_since < STALL_S:
            return None
        return BrokenProcessPool(f"a worker process ended {STALL_S:g} s ago and its pool "
                                 "has not failed the batches in flight")

    def parallelism(self) -> int:
        """Workers (a Dask cluster's threads, looked up every 5 s)."""
        if self.client is not None and time.monotonic() - self._at > 5.0:
            self._at, self.workers = time.monotonic(), sum(self.client.nthreads().values())
        return max(1, int(getattr(self.ex, "_max_workers", self.workers)))

    def check_workers(self, force: bool = False) -> None:
        """Dask only: every worker runs this emcsim; the cluster still has workers.

        Raises
        ------
        ClusterError
            A worker without emcsim, or with another version or source.
        SweepError
            No worker for ``no_worker_timeout_s`` seconds.
        """
        now = time.monotonic()
        if self.client is None or (not force and now - self._check_at < 2.0):
            return
        self._check_at = now
        workers = set(self.client.scheduler_info(n_workers=-1).get("workers", {}))
        if workers:
            self._no_workers_since = None
        else:
            since = self._no_workers_since = self._no_workers_since or now
            if now - since > self.no_worker_timeout_s:
                raise SweepError(f"the Dask cluster at {self.address} has had no workers for "
                                 f"{self.no_worker_timeout_s:g} s; start workers (with emcsim "
                                 f"{emcsim.__version__}), then run again to resume")
        new = sorted(workers - self._checked)
        if not new:
            return
        version, source = _identity()
        got = self.client.run(_probe(), workers=new, on_error="return")
        for addr in new:
            res = got.get(addr)
            if res is None:  # the worker left meanwhile
                continue
            if isinstance(res, BaseException) or res[0] != "ok":
                why = f"{type(res).__name__}: {res}" if isinstance(res, BaseException) \
                    else res[1]
                raise ClusterError(self.address, f"has a worker, {addr}, that cannot run "
                                   f"emcsim ({why}); allowed: workers with emcsim {version} "
                                   "installed")
            if (res[1], res[2]) != (version, source):
                raise ClusterError(self.address, f"has a worker, {addr}, with emcsim {res[1]} "
                                   f"(source {res[2]}); allowed: workers with this emcsim, "
                                   f"{version} (source {source}): records would differ")
            self._checked.add(addr)

    def retire(self) -> None:
        """Shut our own broken pool down: its futures are final afterwards (those still
        unset never will be). A passed executor is left as it is."""
        if not self.owned:
            return
        if isinstance(self.ex, ProcessPoolExecutor):
            _kill_workers(self.ex)  # a worker spawned too late to be terminated, if any
        self.ex.shutdown(wait=True, cancel_futures=True)

    def settle(self, inflight: dict[Future[Any], int],
               take: Callable[[Future[Any], int], None],
               retry: Callable[[int, BaseException], None], broken: BaseException) -> None:
        """After ``broken``: :meth:`retire` (then every future our own pool will ever set is
        set), and each future of ``inflight`` (emptied) to ``take(future, i)`` when it is
        done, to ``retry(i, broken)`` when it was left unset or cancelled by the shutdown."""
        self.retire()
        for fut, i in list(inflight.items()):
            del inflight[fut]
            if fut.done() and not fut.cancelled():
                take(fut, i)
            else:
                retry(i, broken)

    def renew(self, exc: BaseException) -> None:
        """A new pool in place of the retired one, broken by ``exc``. A passed executor is
        not ours to restart: RuntimeError."""
        if not self.owned:
            raise RuntimeError(f"the executor broke ({exc!r}); the completed episodes are "
                               "stored: run the sweep again to resume") from exc
        self.ex, self._bad_since = self._new_pool(), None

    def replace(self, exc: BaseException) -> None:
        """:meth:`retire`, then :meth:`renew`."""
        self.retire()
        self.renew(exc)

    def close(self, *, cancel: bool, terminate: bool = False) -> None:
        """Shut the pool down; ``terminate``: stop the worker processes now.

        Under :func:`kept_pools`, a normal end (neither ``cancel`` nor ``terminate``) hands
        a local pool back to the context instead (shut down there if it is not healthy).
        """
        if self._closed:
            return
        self._closed = True
        keeper, self._keeper = self._keeper, None
        if keeper is not None and self.owned and not (cancel or terminate) \
                and isinstance(self.ex, ProcessPoolExecutor):
            keeper.give(self.ex, self.workers)
        elif self.owned:
            if isinstance(self.ex, ProcessPoolExecutor) and _pool_broken(self.ex):
                _kill_workers(self.ex)  # else its manager thread may wait for one forever
            if terminate and isinstance(self.ex, ProcessPoolExecutor):
                procs = _workers(self.ex)
                for p in procs:
                    with contextlib.suppress(Exception):
                        p.terminate()
                for p in procs:
                    with contextlib.suppress(Exception):
                        p.join(timeout=5)
                        if p.is_alive():
                            p.kill()
            self.ex.shutdown(wait=not cancel, cancel_futures=cancel)
        if self.client is not None:
            with contextlib.suppress(Exception):
                self.client.close()
