"""emcsim: a discrete-event simulator of edge-assisted MPC (E-MPC).

The public API, deliberately short::

    from emcsim import Scenario, load_scenario, make_world, run_episode, run_paired
"""

from emcsim._numba_cache import configure_cache

configure_cache()  # before any kernel is defined

from emcsim.config import ConfigError, Scenario, load_scenario  # noqa: E402
from emcsim.control.engine import MpcEngine  # noqa: E402
from emcsim.control.frechet import frechet_distance  # noqa: E402
from emcsim.experiments.paired import PairedCell, paired_table, run_paired  # noqa: E402
from emcsim.experiments.store import load_results  # noqa: E402
from emcsim.sim.episode import run_episode  # noqa: E402
from emcsim.sim.result import EpisodeResult  # noqa: E402
from emcsim.world.world import World, make_world  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "EpisodeResult",
    "MpcEngine",
    "PairedCell",
    "Scenario",
    "World",
    "__version__",
    "frechet_distance",
    "load_results",
    "load_scenario",
    "make_world",
    "paired_table",
    "run_episode",
    "run_paired",
]
