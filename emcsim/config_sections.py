"""The scenario's sections: one frozen, keyword-only, validated dataclass per TOML table.

``[world]``, ``[reference]``, ``[vehicle]``, ``[library]``, ``[cost]``, ``[mpc]``,
``[network]``, ``[sensing]``, ``[prior]`` and ``[traffic]``: every field declares its allowed
values with :func:`~emcsim.validation.spec`, and a bad value raises
:class:`~emcsim.validation.ConfigError` naming the field. :class:`emcsim.config.Scenario`
holds one of each; :mod:`emcsim.config` names them all.
"""

from __future__ import annotations

import re
import typing
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from emcsim.network.requests import REQUEST_MODELS
from emcsim.validation import (
    ConfigError,
    UnstableQueueWarning,
    _Section,
    show,
    spec,
)

__all__ = ["AGENT_PHASES", "CACHE_ALLOWED", "LATE_RULES", "LENGTH_PER_WHEELBASE",
           "MAX_CANDIDATES", "MAX_CARS", "MAX_DEMAND_BYTES", "MAX_DISPERSION_WORK",
           "MAX_DISTRICT_BYTES", "MAX_DISTRICT_VERTICES", "MAX_LOCAL_SAMPLES", "MAX_OMEGA",
           "MAX_PROFILE_BYTES", "MAX_RRT_ITERATIONS", "METRES_PER_MAP_UNIT", "OD_RULES",
           "SECTIONS", "CostConfig", "LibraryConfig", "MpcConfig", "NetworkConfig", "PriorConfig",
           "ReferenceConfig", "SensingConfig", "TrafficConfig", "VehicleConfig", "WorldConfig",
           "in_metres"]


#: Metres in one map unit (docs/model.md, "Units").
METRES_PER_MAP_UNIT = 10.0


def in_metres(default: Any) -> Any:
    """A map-unit default as metres."""
    if isinstance(default, tuple):
        return tuple(v * METRES_PER_MAP_UNIT for v in default)
    return default * METRES_PER_MAP_UNIT


#: The largest district file (``world.source``), bytes.
MAX_DISTRICT_BYTES = 16 << 20
#: The largest latency profile file (``network.latency_profile``), bytes.
MAX_PROFILE_BYTES = 1 << 20
#: The largest SUMO route file (``traffic.source``), bytes.
MAX_DEMAND_BYTES = 64 << 20
#: The most polygon vertices a district file may hold (every ring of every obstacle and
#: every route line together): above it the district's pre-work (validity, raster,
#: polygon kernels) takes tens of seconds.
MAX_DISTRICT_VERTICES = 50_000

#: The most candidate primitives a library may be chosen from (``branches ** segments``):
#: they are built and rolled out before the first episode.
MAX_CANDIDATES = 100_000
#: The most point pairs of the dispersion selection (``K x candidates x H^2``): about 2.3 ns
#: each on one core, so this limit is about 25 s before the first episode (the default
#: library: 1.3e8, 0.3 s).
MAX_DISPERSION_WORK = 10**10
#: The most local samples drawn before an episode starts (cars x ``mpc.max_ticks x
#: mpc.c``): each car's indices are held for the episode, 8 bytes each (400 MB), and 16
#: while they are drawn. 5000 cars (``traffic.cars``' bound) of 1000 ticks at c = 10 fit.
MAX_LOCAL_SAMPLES = 5 * 10**7

#: The most RRT* samples (``reference.iterations``): about 30 s of planning on map 160 at
#: the limit (4000: 2 s; the time grows faster than linearly).
MAX_RRT_ITERATIONS = 50_000
#: The most collection runs of a history prior (``prior.omega``): at about 22 ms a run on
#: map 160 (4 servers) about 7 minutes, shown as progress (the paper's 3600: 80 s).
MAX_OMEGA = 20_000

#: The values of ``network.agent_phase``.
AGENT_PHASES = ("random", "locked")
#: The values of ``network.late_requests`` (docs/model.md, "Late work").
LATE_RULES = ("keep", "drop")
#: The values of ``traffic.od`` (docs/model.md, "Traffic").
OD_RULES = ("shared", "random", "routes")
#: The most cars of one episode (``traffic.cars``, a flow's expected count).
MAX_CARS = 5000
#: A car's overall length per wheelbase when ``vehicle.length = 0``: the MuSHR car is about
#: 0.5 m long on its 0.33 m wheelbase (a sedan's 4.5 m on 2.7 m is 1.67).
LENGTH_PER_WHEELBASE = 1.5

#: A folder name inside the emcsim cache directory (``prior.cache_dir``): parts of letters,
#: digits, ``.``, ``_`` and ``-`` (not ``.`` or ``..``) joined by ``/``.
_CACHE_PART = re.compile(r"[A-Za-z0-9._-]+")
CACHE_ALLOWED = ("a folder under the emcsim cache directory: names of letters, digits, "
                  "'.', '_' and '-' joined by '/' (no '..')")


def _check_cache_dir(value: str) -> None:
    """``prior.cache_dir``: a relative folder confined to the cache directory, or (from code
    and the command line only, see :func:`load_scenario`) an absolute folder."""
    name = "prior.cache_dir"
    if not value.isprintable() or len(value) > 4096:
        raise ConfigError(f"{name}: {show(value)} is not allowed; allowed: {CACHE_ALLOWED}")
    if Path(value).is_absolute() and value.startswith("/"):
        return
    parts = value.split("/")
    if any(not _CACHE_PART.fullmatch(p) or p in (".", "..") for p in parts):
        raise ConfigError(f"{name}: {show(value)} is not allowed; allowed: {CACHE_ALLOWED}")


@dataclass(frozen=True, kw_only=True)
class WorldConfig(_Section):
    """The static world (paper III-A2). Lengths in map units (1 map unit = 10 m).

    ``kind = "random"``: the paper's seeded 1 x 1 maps of rectangles (``map_id`` is the
    seed); ``"file"``: a GeoJSON district (``source``, docs/howto-own-world.md);
    ``"grid"``: a generated city grid (``grid_*``, seeded by ``map_id``).
    """

    _section: typing.ClassVar[str] = "world"
    kind: str = spec("random", choices=("random", "file", "grid"),
                     doc="seeded rectangles, a GeoJSON district file, or a city grid")
    source: str = spec("", path="file", max_bytes=MAX_DISTRICT_BYTES,
                       doc="the district file (kind 'file'), relative to the scenario file's "
                           "folder and inside it")
    route: str = spec("", doc="the district's route to drive (default: its first)")
    grid_blocks_x: int = spec(4, lo=1, hi=50, doc="city grid: blocks along x")
    grid_blocks_y: int = spec(4, lo=1, hi=50, doc="city grid: blocks along y")
    grid_block_m: float = spec(40.0, lo=1.0, hi=1000.0, doc="city grid: block side, metres")
    grid_street_m: float = spec(10.0, lo=1.0, hi=200.0, doc="city grid: street width, metres")
    grid_irregularity: float = spec(0.5, lo=0.0, hi=1.0,
                                    doc="city grid: setbacks and L-shaped buildings")
    map_id: int = spec(160, lo=0, hi=2**31 - 1, doc="map seed (the grid's seed; a label for a "
                                                     "district file)")
    length_unit: str = spec("map", choices=("map", "m"),
                            doc="unit of every length and speed of the scenario: map units "
                                "(1 = 10 m) or metres")
    n_obstacles: int = spec(50, lo=0, hi=400, doc="number of rectangular obstacles")
    obstacle_min_size: float = spec(0.03, lo=0.001, hi=5.0, doc="smallest side, map units",
                                    dim="length")
    obstacle_max_size: float = spec(0.10, lo=0.001, hi=5.0, doc="largest side, map units",
                                    dim="length")
    clear_radius: float = spec(0.07, lo=0.0, hi=3.0, doc="obstacle-free disc at start/goal",
                               dim="length")
    sdf_resolution: int = spec(512, lo=32, hi=4096, doc="signed-distance raster cells per unit")

    def _check(self) -> None:
        if self.obstacle_min_size > self.obstacle_max_size:
            raise ConfigError(f"world.obstacle_min_size: {self.obstacle_min_size} is above "
                              f"world.obstacle_max_size = {self.obstacle_max_size}; allowed: "
                              "a value <= obstacle_max_size")
        if self.kind == "file" and not self.source:
            raise ConfigError("world.source: '' is empty with world.kind = 'file'; allowed: "
                              "the path of a GeoJSON district file")
        if self.kind != "file" and self.source:
            raise ConfigError(f"world.source: {show(self.source)} is given with world.kind = "
                              f"{self.kind!r}, which does not read it; allowed: world.kind = "
                              "'file' with a source (or no source)")

    def place(self, map_id: int | None = None) -> str:
        """The world as a reader names it: ``map 160``, ``city grid 3``, or the district
        file and its route; ``map_id`` in place of this world's (a plan's map axis)."""
        m = self.map_id if map_id is None else map_id
        route = f", route {self.route!r}" if self.route else ""
        if self.kind == "file":
            return Path(self.source).name + route
        if self.kind == "grid":
            return f"city grid {m}{route}"
        return f"map {m}"


@dataclass(frozen=True, kw_only=True)
class ReferenceConfig(_Section):
    """RRT* global planner of the reference path (paper III-A2)."""

    _section: typing.ClassVar[str] = "reference"
    iterations: int = spec(4000, lo=10, hi=MAX_RRT_ITERATIONS,
                           doc="RRT* samples (pre-work: about 30 s at the limit)")
    step: float = spec(0.05, lo=0.001, hi=500.0, doc="steer distance, map units", dim="length")
    rewire_radius: float = spec(0.12, lo=0.001, hi=500.0, doc="RRT* neighbourhood radius",
                                dim="length")
    goal_bias: float = spec(0.05, lo=0.0, hi=1.0, doc="probability of sampling the goal")
    inflation: float = spec(0.025, lo=0.0, hi=2.0, doc="obstacle inflation for planning",
                            dim="length")
    spacing: float = spec(0.005, lo=0.0005, hi=1.0, doc="resampling step of the path",
                          dim="length")


@dataclass(frozen=True, kw_only=True)
class VehicleConfig(_Section):
    """MuSHR kinematic car scaled to map units (1 unit = 10 m; docs/model.md)."""

    _section: typing.ClassVar[str] = "vehicle"
    wheelbase: float = spec(0.033, lo=1e-4, hi=5.0, doc="L, map units", dim="length")
    speed: float = spec(0.2, lo=1e-3, hi=50.0, doc="v, map units per second", dim="speed")
    max_steer: float = spec(0.34, lo=0.01, hi=1.2, doc="steering limit, rad")
    radius: float = spec(0.01, lo=0.0, hi=2.0, doc="collision radius, map units", dim="length")
    length: float = spec(0.0, lo=0.0, hi=5.0, dim="length", added=True,
                         doc="overall length of the car, bumper to bumper, map units: the "
                             "least distance between two cars on one route (0: "
                             "LENGTH_PER_WHEELBASE x the wheelbase, 0.5 m for the MuSHR car)")

    @property
    def car_length(self) -> float:
        """The car's length (``length``, or the wheelbase's multiple when 0), map units."""
        return self.length if self.length > 0.0 else LENGTH_PER_WHEELBASE * self.wheelbase

    def _check(self) -> None:
        if 0.0 < self.length < self.wheelbase:
            raise ConfigError(f"vehicle.length: {self.length} is shorter than "
                              f"vehicle.wheelbase = {self.wheelbase}; allowed: 0 (derived "
                              "from the wheelbase) or a value >= the wheelbase")


@dataclass(frozen=True, kw_only=True)
class LibraryConfig(_Section):
    """The motion-primitive library D_alpha (paper III-A1, V-A)."""

    _section: typing.ClassVar[str] = "library"
    K: int = spec(1000, lo=1, hi=100000, doc="number of primitives")
    H: int = spec(10, lo=2, hi=64, doc="actions (and predicted poses) per primitive")
    horizon_s: float = spec(1.0, lo=0.05, hi=10.0, doc="look-ahead time, s")
    segments: int = spec(3, lo=1, hi=8, doc="piecewise-constant steering pieces")
    branches: int = spec(11, lo=1, hi=64, doc="steering choices per segment")
    steer_range: float = spec(0.34, lo=0.0, hi=1.2, doc="steering range +/-, rad")
    selection: str = spec("dispersion", choices=("dispersion", "first"),
                          doc="rule that keeps K of branches**segments candidates")

    def _check(self) -> None:
        if self.segments > self.H:
            raise ConfigError(f"library.segments: {self.segments} exceeds library.H = "
                              f"{self.H}; allowed: a value <= H")
        n = self.branches**self.segments
        if n < self.K:
            raise ConfigError(f"library.K: {self.K} exceeds branches**segments = {n} "
                              f"candidates; allowed: a value <= {n}")
        if n > MAX_CANDIDATES:
            raise ConfigError(f"library.branches: {self.branches} ** library.segments "
                              f"{self.segments} = {n} candidates; allowed: at most "
                              f"{MAX_CANDIDATES} candidates (branches ** segments), built "
                              "before the first episode")
        work = self.K * n * self.H**2
        if self.selection == "dispersion" and work > MAX_DISPERSION_WORK:
            raise ConfigError(f"library.K: {self.K} x {n} candidates x H^2 = {self.H}^2 is "
                              f"{work:.3g} point pairs for the dispersion selection; allowed: "
                              f"at most {MAX_DISPERSION_WORK:.0e} (about 25 s before the first "
                              "episode; fewer primitives K, branches or segments, a shorter "
                              "H, or selection = 'first')")


@dataclass(frozen=True, kw_only=True)
class CostConfig(_Section):
    """C(s,a) = w^T f(s,a) with the six features of paper III-A3 (docs/model.md).

    Feature order: (Frechet distance, steering magnitude, distance from destination,
    obstacle clearance, collision probability, extra penalty).
    """

    _section: typing.ClassVar[str] = "cost"
    weights_far: tuple[float, ...] = spec(
        (20.0, 0.5, 1.0, 4.0, 60.0, 20.0), lo=0.0, length=6,
        doc="w when the destination is not in clear sight")
    weights_near: tuple[float, ...] = spec(
        (4.0, 0.5, 8.0, 4.0, 60.0, 20.0), lo=0.0, length=6,
        doc="w when the destination is in clear sight")
    sight_range: float = spec(0.3, lo=0.0, hi=200.0, doc="clear-sight range, map units",
                              dim="length")
    clearance_margin: float = spec(0.03, lo=1e-4, hi=5.0, doc="d_safe of the clearance feature",
                                   dim="length")


@dataclass(frozen=True, kw_only=True)
class MpcConfig(_Section):
    """The agent's sampling-based MPC loop (paper II-A, III-A3, V-A)."""

    _section: typing.ClassVar[str] = "mpc"
    c: int = spec(10, lo=1, hi=100000, doc="agent samples per replan period")
    replan_period_s: float = spec(0.01, lo=1e-4, hi=1.0, doc="T, s")
    max_ticks: int = spec(1000, lo=1, hi=10**7, doc="episode limit in replan periods")
    goal_tolerance: float = spec(0.03, lo=1e-4, hi=5.0, doc="arrival distance, map units",
                                 dim="length")


@dataclass(frozen=True, kw_only=True)
class NetworkConfig(_Section):
    """Edge servers, radio and load (paper II-B1, IV-B, IV-E, V-B)."""

    _section: typing.ClassVar[str] = "network"
    n_servers: int = spec(1, lo=0, hi=1000, doc="N, number of edge servers")
    capacities: tuple[int, ...] = spec((10,), lo=0, hi=100000,
                                       doc="c_i values; each server draws one uniformly")
    latency: int = spec(0, lo=0, hi=4, doc="E2E latency setting delta (0 = ideal)")
    latency_profile: str = spec("", path="file", max_bytes=MAX_PROFILE_BYTES,
                                doc="a latency profile file (TOML: each link's delays, "
                                    "reach, guard), relative to the scenario file's folder "
                                    "and inside it; replaces network.latency "
                                    "(emcsim/network/profiles.py)")
    placement: str = spec("uniform", choices=("uniform", "voronoi", "sites"),
                          doc="server placement: uniform, centroidal Voronoi, or the "
                              "district's sites (docs/howto-own-world.md)")
    sites: tuple[str, ...] = spec((), doc="placement 'sites': the site names to equip, in "
                                          "order (default: the district's sites ranked by "
                                          "greedy coverage of its routes)")
    availability: float = spec(1.0, lo=0.0, hi=1.0, doc="p, Bernoulli availability per move")
    load_lambda: float = spec(0.0, lo=0.0, hi=1e6, doc="background arrival rate, 1/s")
    load_mu: float = spec(1.0, lo=1e-9, hi=1e6, doc="background service rate, 1/s")
    discipline: str = spec("fifo", choices=("fifo", "ps", "priority"),
                           doc="processor discipline")
    downlink_guard_s: float = spec(0.002, lo=0.0, hi=1.0,
                                   doc="reply sent this long before the deadline")
    coverage_resolution: int = spec(128, lo=8, hi=2048, doc="coverage raster cells per unit")
    coverage_range: float = spec(0.0, lo=0.0, hi=1e4, dim="length",
                                 doc="reach of a server (0: the latency setting's)")
    agents: int = spec(1, lo=1, hi=1000, doc="agents on the map sharing the servers")
    agent_stagger_s: float = spec(0.5, lo=0.0, hi=1e4, doc="start time of agent a is a times this")
    agent_phase: str = spec("random", choices=AGENT_PHASES,
                            doc="replan clocks: random phase in [0, T) per agent, or locked")
    request_model: str = spec("auto", choices=REQUEST_MODELS,
                              doc="what a request asks of a server (auto: mm1 with "
                                  "background load, anytime without)")
    request_samples: int = spec(0, lo=0, hi=10**6,
                                doc="samples a request asks for at most (0 = unbounded)")
    late_requests: str = spec("keep", choices=LATE_RULES, added=True,
                              doc="an M/M/1 request still unserved at its send time stays in "
                                  "the queue until served (keep) or leaves it then, freeing "
                                  "the processor (drop)")

    def _check(self) -> None:
        if self.latency_profile and self.latency != 0:
            raise ConfigError(f"network.latency: {self.latency} is given with "
                              f"network.latency_profile = {self.latency_profile!r}; allowed: "
                              "one of them (the profile file replaces the setting; its "
                              "shipped copies are emcsim/network/latency_profiles/delta*.toml)")
        if self.request_model == "mm1_virtual" and self.discipline != "fifo":
            raise ConfigError(f"network.request_model: 'mm1_virtual' is not defined with "
                              f"network.discipline = {self.discipline!r}; allowed: "
                              "discipline 'fifo', or request_model 'mm1' / 'anytime'")
        if self.sites and self.placement != "sites":
            raise ConfigError(f"network.sites: {list(self.sites)!r} is given with "
                              f"network.placement = {self.placement!r}; allowed: placement "
                              "'sites' (or no sites)")
        if len(set(self.sites)) != len(self.sites):
            dup = sorted({x for x in self.sites if self.sites.count(x) > 1})
            raise ConfigError(f"network.sites: {dup!r} named twice; allowed: distinct site "
                              "names")
        if len(self.capacities) == 0:
            raise ConfigError("network.capacities: [] is empty; allowed: at least one value")
        if self.load_lambda > 0 and self.load_lambda >= self.load_mu:
            warnings.warn(f"network.load_lambda: {self.load_lambda} >= network.load_mu = "
                          f"{self.load_mu}: the M/M/1 queue is unstable (it grows without "
                          "bound over the episode)", UnstableQueueWarning, stacklevel=2)


@dataclass(frozen=True, kw_only=True)
class TrafficConfig(_Section):
    """Cars that enter over time (issue 19; docs/model.md, "Traffic").

    Inactive by default (``cars = 0`` and ``flow_per_min = 0``): the episode's cars are then
    ``network.agents`` cars ``network.agent_stagger_s`` apart, one car by default (the
    paper's). Active, it gives ``cars`` cars, or a flow of ``flow_per_min`` cars a minute
    entering during ``duration_s`` s (or ``cars`` of them at that flow), each on its own
    origin-destination pair or route (``od``); car 0 enters at 0 s. Two cars whose entry
    points are closer than ``min_gap_m`` never enter less than ``min_gap_m / v`` s apart:
    a car that would waits at its entry; a periodic flow that cannot keep the gap, or any
    flow above what its entry carries, is refused with the largest flow that can.
    """

    _section: typing.ClassVar[str] = "traffic"
    #: added after scenarios were first stored: left out of the content hash when unused
    _added: typing.ClassVar[bool] = True
    cars: int = spec(0, lo=0, hi=MAX_CARS, added=True,
                     doc="cars that drive (0: by flow_per_min, or network.agents)")
    flow_per_min: float = spec(0.0, lo=0.0, hi=1e5, added=True,
                               doc="cars entering per minute (0: cars enter as fast as the "
                                   "gap allows)")
    duration_s: float = spec(0.0, lo=0.0, hi=1e5, added=True,
                             doc="the flow enters during [0, duration_s) s (with "
                                 "flow_per_min, instead of cars)")
    arrival: str = spec("periodic", choices=("periodic", "poisson"), added=True,
                        doc="entries flow_per_min apart (periodic) or a Poisson stream")
    min_gap_m: float = spec(0.0, lo=0.0, hi=1e4, added=True,
                            doc="least distance between two cars entering at one point, "
                                "metres (0: one car length, vehicle.length)")
    od: str = spec("shared", choices=OD_RULES, added=True,
                   doc="every car on the scenario's route (shared); each its own random "
                       "origin and destination, or on a district a route drawn by the "
                       "routes' weights (random); the district's routes round robin "
                       "(routes)")
    od_min_distance: float = spec(0.5, lo=0.0, hi=1e4, dim="length", added=True,
                                  doc="od = random on a seeded map: least distance between "
                                      "a car's origin and destination, map units")
    source: str = spec("", added=True, path="file", max_bytes=MAX_DEMAND_BYTES,
                       doc="a SUMO route file (.rou.xml), relative to the scenario file's "
                           "folder and inside it: its vehicles are the cars, entering at "
                           "their depart times on their roads of the district "
                           "(emcsim/world/roads.py)")

    @property
    def active(self) -> bool:
        """Whether the section defines the fleet (else ``network.agents`` does)."""
        return self.cars > 0 or self.flow_per_min > 0.0 or bool(self.source)

    def _check(self) -> None:
        if self.source and (self.cars or self.flow_per_min or self.duration_s):
            raise ConfigError(f"traffic.source: {self.source!r} is given with traffic.cars, "
                              "flow_per_min or duration_s; allowed: one of them (the route "
                              "file's vehicles are the cars)")
        if self.duration_s > 0.0 and self.flow_per_min == 0.0:
            raise ConfigError(f"traffic.duration_s: {self.duration_s} is given without "
                              "traffic.flow_per_min; allowed: a flow to enter during it "
                              "(or duration_s = 0)")
        if self.duration_s > 0.0 and self.cars > 0:
            raise ConfigError(f"traffic.duration_s: {self.duration_s} is given with "
                              f"traffic.cars = {self.cars}; allowed: one of them (cars at the "
                              "flow, or the flow during duration_s)")
        if self.flow_per_min > 0.0 and self.cars == 0 and self.duration_s == 0.0:
            raise ConfigError(f"traffic.flow_per_min: {self.flow_per_min} is given without "
                              "traffic.cars or traffic.duration_s; allowed: how many cars "
                              "enter (cars) or for how long (duration_s)")
        if self.arrival == "poisson" and self.flow_per_min == 0.0 and self.cars > 0:
            raise ConfigError("traffic.arrival: 'poisson' needs traffic.flow_per_min, its "
                              "rate; allowed: a flow, or arrival 'periodic'")
        expected = self.flow_per_min * self.duration_s / 60.0
        if expected > MAX_CARS:
            raise ConfigError(f"traffic.duration_s: {self.flow_per_min:g} cars/min during "
                              f"{self.duration_s:g} s is {expected:.0f} cars; allowed: at "
                              f"most {MAX_CARS} cars an episode")


@dataclass(frozen=True, kw_only=True)
class SensingConfig(_Section):
    """Localized sensing: icy roads and mud (paper II-B2, IV-C, V-B3).

    With ``kind`` other than ``"none"`` the agent assumes the whole map is a region of that
    kind (pessimistic); edge servers know the true regions inside their coverage.
    """

    _section: typing.ClassVar[str] = "sensing"
    kind: str = spec("none", choices=("none", "icy", "mud"), doc="high-cost region kind")
    icy_speed_factor: float = spec(1.2, lo=0.05, hi=10.0, doc="speed inside icy regions / v")
    mud_speed_factor: float = spec(0.5, lo=0.05, hi=10.0, doc="speed inside mud / v")
    icy_penalty: float = spec(0.25, lo=0.0, hi=1e6, doc="extra-penalty feature per step, icy")
    mud_penalty: float = spec(0.25, lo=0.0, hi=1e6, doc="extra-penalty feature per step, mud")
    region_size: float = spec(0.12, lo=0.0, hi=100.0, doc="side of the default regions",
                              dim="length")
    fractions: tuple[float, ...] = spec((1 / 3, 2 / 3), lo=0.0, hi=1.0,
                                        doc="arc fractions of the default regions' centres")
    boxes: tuple[float, ...] = spec((), lo=0.0, hi=1e4, dim="length",
                                    doc="custom regions, flat [xmin, ymin, xmax, ymax, ...]")

    def _check(self) -> None:
        if len(self.boxes) % 4:
            raise ConfigError(f"sensing.boxes: {list(self.boxes)!r} has {len(self.boxes)} "
                              "values; allowed: a multiple of 4 (xmin, ymin, xmax, ymax)")


@dataclass(frozen=True, kw_only=True)
class PriorConfig(_Section):
    """Localized observation histories at the edge (paper II-B3, IV-D, V-B4)."""

    _section: typing.ClassVar[str] = "prior"
    mode: str = spec("none", choices=("none", "history", "laplace"),
                     doc="edge sampling prior: none (uniform), history (P_optimal), laplace")
    beta: float = spec(0.0, lo=0.0, hi=1.0, doc="weight of the empirical distribution")
    decimals: int = spec(2, lo=0, hi=6, doc="anchor precision of f_mapping")
    omega: int = spec(3600, lo=1, hi=MAX_OMEGA,
                      doc="Omega: prior runs collected before the first episode")
    trim: float = spec(0.10, lo=0.0, hi=0.49, doc="fraction dropped at each cost end")
    source_seed_offset: int = spec(1_000_000, lo=0, hi=2**31 - 1,
                                   doc="seeds of the collection runs start here")
    source_capacities: tuple[int, ...] = spec((0, 10, 20, 40, 80, 100), lo=0, hi=100000,
                                              doc="edge capacities the collection runs cycle "
                                                  "through (scenario 1's options)")
    cache_dir: str = spec("histories",
                          doc="where built histories are kept: a folder under the emcsim "
                              "cache directory (docs/design.md, \"Hardening, concurrency and "
                              "caches\")")

    def _check(self) -> None:
        _check_cache_dir(self.cache_dir)


#: The sections by their TOML table name.
SECTIONS: dict[str, type[_Section]] = {
    "world": WorldConfig,
    "reference": ReferenceConfig,
    "vehicle": VehicleConfig,
    "library": LibraryConfig,
    "cost": CostConfig,
    "mpc": MpcConfig,
    "network": NetworkConfig,
    "sensing": SensingConfig,
    "prior": PriorConfig,
    "traffic": TrafficConfig,
}
