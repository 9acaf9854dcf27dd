"""Imported by the sweep's fork server (:mod:`emcsim.experiments.fork_server`) before it
forks any worker, and nowhere else: the modules an episode needs, and the kernels of a short
standard-MPC and E-MPC episode (loaded from numba's cache, or compiled once here instead of
in every worker), so that a forked worker starts with them in memory.

Importing it runs those two episodes (about 0.4 s with the kernels cached). On a cold cache
(numba has no kernels of this source on disk) their compilation is shared with a forked
helper process (:func:`_compile_beside`): the helper compiles the E-MPC decision's kernel
(the largest, about 10 s) into numba's cache while this process compiles standard MPC's and
the E-MPC arrival's, then loads the helper's; about 20 s instead of 36 on two cores. It never
raises: the fork server would die of an error here and take every later pool with it; an
episode that fails leaves its kernels to be loaded by the workers, as a spawned worker would.
"""

from __future__ import annotations

import contextlib
import os
import warnings

import emcsim.experiments.batch  # noqa: F401 - the worker's task code, imported once here
import emcsim.sim.episode as _episode

__all__: list[str] = []

#: The warm-up episodes: (controller, overrides of the default scenario).
WARM = (("mpc", {"mpc.max_ticks": 3}),
        ("empc", {"mpc.max_ticks": 3, "network.n_servers": 2, "network.latency": 1}))


def _scenario(overrides: dict):
    from emcsim.config import Scenario

    return Scenario(name="fork-server").with_overrides(overrides)


@contextlib.contextmanager
def _quiet():
    with contextlib.suppress(Exception), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def _compile_beside() -> int | None:
    """On a cold cache and where a process can fork: fork a helper that compiles the warm
    E-MPC episode's decision kernel (:func:`~emcsim.sim.agent_kernels.decide_serve`) into
    numba's cache and exits; this process compiles the arrival's
    (:func:`~emcsim.sim.agent_kernels.arrive_serve`) meanwhile. Returns the helper's pid
    (None: none was started)."""
    from emcsim._numba_cache import kernels_cached

    if not hasattr(os, "fork") or kernels_cached():
        return None
    try:
        pid = os.fork()
    except OSError:
        return None
    if pid == 0:  # the helper: never returns, and dies with this process (Linux)
        code = 1
        with _quiet():
            from emcsim.experiments.executors import die_with_parent

            die_with_parent()
            _episode_kernels().decide_serve  # noqa: B018 - resolved: compiled and cached
            code = 0
        os._exit(code)
    return pid


def _episode_kernels():
    """The warm E-MPC episode's kernels, unresolved (:func:`~emcsim.sim.empc.episode_kernels`)."""
    from emcsim.sim.empc import episode_kernels
    from emcsim.world.world import world_for

    sc = _scenario(WARM[1][1]).in_map_units()
    world = world_for(sc)
    return episode_kernels(sc, _episode.engine_arrays(world, sc), world, 0,
                           _episode.local_samples(sc, 0, world.library.K))


def _warm() -> None:
    helper = _compile_beside()
    for controller, overrides in WARM:
        if controller == "empc" and helper is not None:
            with _quiet():
                _episode_kernels().arrive_serve  # noqa: B018 - compiled beside the helper
            with contextlib.suppress(OSError):
                os.waitpid(helper, 0)  # its decision kernel is in the cache now
        with _quiet():
            _episode.run_episode(_scenario(overrides), 0, controller=controller)


_warm()
