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
worker always sees its driver's environment as a spawned one would. Elsewhere than on Linux
pools are spawned (Windows has no fork server; on macOS forking a process that has loaded
the system's frameworks is not safe). ``EMCSIM_WORKER_START=spawn`` spawns every pool (and
``=forkserver`` refuses to run where the fork server cannot be used).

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

__all__ = ["PRELOAD", "START_VARIABLE", "forget_server_pipe", "forkserver_available",
           "pool_context", "start_fork_server", "start_method"]

#: The module the fork server imports before it forks any worker.
PRELOAD = "emcsim.experiments.fork_preload"

_lock = threading.Lock()
#: The environment the fork server was started with (None: not started by this module).
_server_env: dict[str, str] | None = None


def forkserver_available() -> bool:
    """Whether pools fork from the fork server here: on Linux (macOS has one too, but a
    fork of a process that has loaded its system frameworks, as numpy's Accelerate, is not
    safe there; Python spawns by default on macOS for that reason)."""
    return sys.platform.startswith("linux") and \
        "forkserver" in multiprocessing.get_all_start_methods()


def start_fork_server() -> bool:
    """Start the fork server now, with :data:`PRELOAD` and this process's environment, if
    it is not running yet; return whether pools can fork from it now (False: no fork
    server here, or it runs under another environment than this process's now)."""
    global _server_env
    if not forkserver_available():
        return False
    from multiprocessing import forkserver

    with _lock:
        if _server_env is None:
            forkserver.set_forkserver_preload([PRELOAD])
            forkserver.ensure_running()
            _server_env = dict(os.environ)
        return _server_env == dict(os.environ)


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
