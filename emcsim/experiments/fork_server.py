"""Where a sweep's local workers come from: forked from a warm fork server, or spawned.

A spawned worker imports numpy, scipy, numba, SimPy, shapely and emcsim and loads the
kernels from numba's cache before its first episode: about a second of CPU a worker, paid
again by every pool (``emcsim bench --sweep``: the start-up that kept 2 workers under 1.8x
one). On Linux a pool's workers are instead forked from Python's fork server
(:mod:`multiprocessing.forkserver`), which this module starts once a process with
:mod:`emcsim.experiments.fork_preload` loaded (the imports and the kernels of a short
standard-MPC and E-MPC episode): a worker then starts in milliseconds with all of that in
memory, shared with its pool's other workers until written.

The fork server is a single-threaded process that forks nothing but workers, so no lock of
another thread can be copied held (the reason the driver itself is never forked: it has
threads and numba/LLVM state). It was started with the driver's environment of that time; a
pool asked for under another environment (a variable set or changed since) is spawned, so a
worker always sees its driver's environment as a spawned one would. The variables of
:data:`INERT` configure nothing at a worker's start (pytest's ``PYTEST_CURRENT_TEST``, the
running test's id, rewritten at each phase of every test, and emcsim's fault-injection
variables, read when a task starts): a change of them alone keeps the fork server, and a
forked worker takes the driver's values of them when it starts (:func:`adopt_inert`), so its
environment is still its driver's. Without that exception every pool after a test suite's
first spawned its workers (74 spawned workers in emcsim's own suite, 109 CPU s; 24 more
under the fault-injection variables). Elsewhere than on Linux pools are spawned (Windows
has no fork server; on macOS forking a process that has loaded the system's frameworks is
not safe). ``EMCSIM_WORKER_START=spawn`` spawns every pool (and ``=forkserver`` refuses to
run where the fork server cannot be used).

The driver-death guarantees of :func:`~emcsim.experiments.executors.worker_init` hold for
forked workers too: a forked worker closes its copy of the fork server's liveness pipe
(:func:`forget_server_pipe`), so the fork server sees the driver's death at once and exits,
and the worker's parent-death signal (the fork server is its parent) kills it.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.context
import os
import sys
import threading

from emcsim.validation import ConfigError

__all__ = ["FAULT_HOOKS", "INERT", "PRELOAD", "START_VARIABLE", "adopt_inert", "forget_server_pipe",
           "forkserver_available", "inert_values", "pool_context", "start_fork_server",
           "start_method"]

#: The module the fork server imports before it forks any worker.
PRELOAD = "emcsim.experiments.fork_preload"

_lock = threading.Lock()
#: The environment the fork server was started with (None: not started by this module),
#: without the :data:`INERT` variables.
_server_env: dict[str, str] | None = None
#: emcsim's fault-injection variables (:func:`emcsim.experiments.batch._test_hooks`): a
#: worker reads them from ``os.environ`` when a task starts, never at import.
FAULT_HOOKS = ("EMCSIM_TEST_CRASH_ONCE", "EMCSIM_TEST_TASK_DELAY_S", "EMCSIM_TEST_TASK_GATE",
               "EMCSIM_TEST_PREPARE_S")
#: Environment variables that configure nothing a worker does at its start, so a change of
#: them alone does not make the driver's environment another one than the fork server's:
#: pytest sets ``PYTEST_CURRENT_TEST`` to the running test's id and phase (for introspection
#: only), and the :data:`FAULT_HOOKS` are read when they are used (a forked worker has the
#: driver's values of them by then, :func:`adopt_inert`).
INERT = frozenset({"PYTEST_CURRENT_TEST", *FAULT_HOOKS})


def _configuring() -> dict[str, str]:
    """This process's environment without the :data:`INERT` variables."""
    return {k: v for k, v in os.environ.items() if k not in INERT}


def inert_values() -> dict[str, str]:
    """This process's values of the :data:`INERT` variables that are set."""
    return {k: os.environ[k] for k in INERT if k in os.environ}


def adopt_inert(values: dict[str, str]) -> None:
    """In a forked worker: take the driver's :data:`INERT` variables (``values``, from
    :func:`inert_values`; one unset there is removed here), so that the worker's
    environment is its driver's, as a spawned worker's is."""
    for k in INERT:
        if k in values:
            os.environ[k] = values[k]
        else:
            os.environ.pop(k, None)


def forkserver_available() -> bool:
    """Whether pools fork from the fork server here: on Linux (macOS has one too, but a
    fork of a process that has loaded its system frameworks, as numpy's Accelerate, is not
    safe there; Python spawns by default on macOS for that reason)."""
    return sys.platform.startswith("linux") and \
        "forkserver" in multiprocessing.get_all_start_methods()


def start_fork_server() -> bool:
    """Start the fork server now, with :data:`PRELOAD` and this process's environment, if
    it is not running yet; return whether pools can fork from it now (False: no fork
    server here, or it runs under another environment than this process's now, the
    :data:`INERT` variables aside)."""
    global _server_env
    if not forkserver_available():
        return False
    from multiprocessing import forkserver

    with _lock:
        if _server_env is None:
            forkserver.set_forkserver_preload([PRELOAD])
            forkserver.ensure_running()
            _server_env = _configuring()
        return _server_env == _configuring()


#: The environment variable that chooses how local workers start by default.
START_VARIABLE = "EMCSIM_WORKER_START"
_METHODS = ("forkserver", "spawn")


def start_method() -> str | None:
    """The default start method: ``$EMCSIM_WORKER_START`` (``forkserver`` or ``spawn``)
    when set and not empty, else None (the fork server where it can be used)."""
    given = os.environ.get(START_VARIABLE, "")
    if given and given not in _METHODS:
        raise ConfigError(f"{START_VARIABLE}: {given!r} is not allowed; allowed: "
                          "'forkserver', 'spawn', or unset")
    return given or None


def pool_context(method: str | None = None) -> multiprocessing.context.BaseContext:
    """The multiprocessing context a worker pool starts its workers with.

    Parameters
    ----------
    method : {None, "forkserver", "spawn"}
        None: :func:`start_method`'s, and without one the fork server where it can be used
        (:func:`start_fork_server`), else spawn; ``"spawn"``: spawned always;
        ``"forkserver"``: the fork server, or a ``ConfigError`` where it cannot be used.
    """
    if method is not None and method not in _METHODS:
        raise ConfigError(f"method: {method!r} is not allowed; allowed: None, 'forkserver', "
                          "'spawn'")
    wanted = method or start_method()
    if wanted != "spawn" and start_fork_server():
        return multiprocessing.get_context("forkserver")
    if wanted == "forkserver":
        raise ConfigError("forkserver: the fork server cannot be used here (none on this "
                          "platform, or the environment changed since it started); allowed: "
                          "spawn")
    return multiprocessing.get_context("spawn")


def forget_server_pipe() -> None:
    """In a worker forked by the fork server: close the worker's copy of the write end of
    the pipe by which the fork server learns that its driver is gone (every forked child
    inherits one; while any is open the server outlives the driver, and with it the
    workers it forked). Nothing happens in a spawned worker, or in a process that started
    a fork server itself (it knows the server's process id: its copy is the original)."""
    from multiprocessing import forkserver

    fd = getattr(forkserver._forkserver, "_forkserver_alive_fd", None)
    if fd is not None and getattr(forkserver._forkserver, "_forkserver_pid", 0) is None:
        with contextlib.suppress(OSError):
            os.close(fd)
        forkserver._forkserver._forkserver_alive_fd = None
