"""emcsim: a discrete-event simulator of edge-assisted MPC (E-MPC).

The public API, deliberately short::

    from emcsim import Scenario, load_scenario, make_world, run_episode, frechet_distance
"""

from emcsim.config import ConfigError, Scenario, load_scenario
from emcsim.control.engine import MpcEngine
from emcsim.control.frechet import frechet_distance
from emcsim.sim.episode import run_episode
from emcsim.sim.result import EpisodeResult
from emcsim.world.world import World, make_world

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "EpisodeResult",
    "MpcEngine",
    "Scenario",
    "World",
    "__version__",
    "frechet_distance",
    "load_scenario",
    "make_world",
    "run_episode",
]
