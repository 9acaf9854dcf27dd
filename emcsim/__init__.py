"""emcsim: a discrete-event simulator of edge-assisted MPC (E-MPC).

The public API, deliberately short::

    from emcsim import Scenario, load_scenario, make_world, run_episode, run_paired
    from emcsim import load_results, run_sweep, plan_capacity

The names are imported on first use (PEP 562): ``import emcsim.config`` in a sweep
worker loads the model, not the statistics, tables and plots that only the driver reads
(scipy.stats alone is about 45 MB a process).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: public name -> the module that defines it
_SOURCES = {
    "ConfigError": "emcsim.config",
    "Scenario": "emcsim.config",
    "load_scenario": "emcsim.config",
    "MpcEngine": "emcsim.control.engine",
    "frechet_distance": "emcsim.control.frechet",
    "PairedCell": "emcsim.experiments.paired",
    "paired_table": "emcsim.experiments.paired",
    "run_paired": "emcsim.experiments.paired",
    "load_results": "emcsim.experiments.results",
    "SweepSummary": "emcsim.experiments.sweep",
    "run_sweep": "emcsim.experiments.sweep",
    "PlanResult": "emcsim.planning.result",
    "plan_capacity": "emcsim.planning.search",
    "run_episode": "emcsim.sim.episode",
    "EpisodeResult": "emcsim.sim.result",
    "World": "emcsim.world.world",
    "make_world": "emcsim.world.world",
}

__all__ = [
    "ConfigError",
    "EpisodeResult",
    "MpcEngine",
    "PairedCell",
    "PlanResult",
    "Scenario",
    "SweepSummary",
    "World",
    "__version__",
    "frechet_distance",
    "load_results",
    "load_scenario",
    "make_world",
    "paired_table",
    "plan_capacity",
    "run_episode",
    "run_paired",
    "run_sweep",
]

if TYPE_CHECKING:  # the names as a type checker and an IDE see them
    from emcsim.config import ConfigError, Scenario, load_scenario
    from emcsim.control.engine import MpcEngine
    from emcsim.control.frechet import frechet_distance
    from emcsim.experiments.paired import PairedCell, paired_table, run_paired
    from emcsim.experiments.results import load_results
    from emcsim.experiments.sweep import SweepSummary, run_sweep
    from emcsim.planning.result import PlanResult
    from emcsim.planning.search import plan_capacity
    from emcsim.sim.episode import run_episode
    from emcsim.sim.result import EpisodeResult
    from emcsim.world.world import World, make_world


def __getattr__(name: str) -> Any:
    source = _SOURCES.get(name)
    if source is None:
        raise AttributeError(f"module 'emcsim' has no attribute {name!r}")
    value = getattr(importlib.import_module(source), name)
    globals()[name] = value  # the next lookup is a plain module attribute
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_SOURCES})
