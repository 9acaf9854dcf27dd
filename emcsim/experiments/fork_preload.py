"""Imported by the sweep's fork server (:mod:`emcsim.experiments.fork_server`) before it
forks any worker, and nowhere else: the modules an episode needs, and the kernels of a short
standard-MPC and E-MPC episode (loaded from numba's cache, or compiled once here instead of
in every worker), so that a forked worker starts with them in memory.

Importing it runs those two episodes (about 0.4 s with the kernels cached). It never raises:
the fork server would die of an error here and take every later pool with it; an episode
that fails leaves its kernels to be loaded by the workers, as a spawned worker would.
"""

from __future__ import annotations

import contextlib
import warnings

import emcsim.experiments.batch  # noqa: F401 - the worker's task code, imported once here
import emcsim.sim.episode as _episode

__all__: list[str] = []

#: The warm-up episodes: (controller, overrides of the default scenario).
WARM = (("mpc", {"mpc.max_ticks": 3}),
        ("empc", {"mpc.max_ticks": 3, "network.n_servers": 2, "network.latency": 1}))


def _warm() -> None:
    from emcsim.config import Scenario

    for controller, overrides in WARM:
        with contextlib.suppress(Exception), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _episode.run_episode(Scenario(name="fork-server").with_overrides(overrides), 0,
                                 controller=controller)


_warm()
