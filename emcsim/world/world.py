"""The World: map, reference path and primitive library, built once per config.

Everything static an episode needs. :func:`make_world` caches worlds in the
process (keyed by the frozen config sections), so a sweep builds each map's
reference path and the shared library once per worker.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np

from emcsim.config import (
    METRES_PER_MAP_UNIT,
    LibraryConfig,
    ReferenceConfig,
    Scenario,
    VehicleConfig,
    WorldConfig,
    source_digest,
)
from emcsim.control.primitives import PrimitiveLibrary, build_library, library_selection
from emcsim.validation import check_int
from emcsim.world.district import District
from emcsim.world.district_world import district_for, district_map
from emcsim.world.frame import Frame, frame_of, framed_map, framed_reference
from emcsim.world.maps import GENERATOR_VERSION, Map, generate_map, map_from_raster
from emcsim.world.reference import (
    NoReferencePathError,
    ReferencePath,
    Wording,
    plan_reference,
    reference_from_line,
)
from emcsim.world.reference_cache import cached_array, cached_reference

__all__ = ["World", "line_world", "make_world", "od_world", "require_scenario", "world_for"]

#: Arc length along the reference path that sets the start heading, map units.
HEADING_LOOKAHEAD = 0.05


@dataclass(frozen=True, eq=False)
class World:
    """The static world of one map.

    Attributes
    ----------
    map : Map
    reference : ReferencePath
    library : PrimitiveLibrary
        The shared library D_alpha at the nominal speed.
    generator_version : int
        Version of the map generator.
    """

    map: Map
    reference: ReferencePath
    library: PrimitiveLibrary
    generator_version: int = GENERATOR_VERSION
    district: District | None = None
    heading: float | None = None

    @property
    def start_pose(self) -> np.ndarray:
        """Start pose: at the start, heading along the reference path.

        The heading points at the reference point ``HEADING_LOOKAHEAD`` map
        units of arc length ahead of the start (or is the district route's own heading).
        """
        ref = self.reference
        if self.heading is not None:
            return np.array([ref.points[0, 0], ref.points[0, 1], self.heading])
        i = int(np.searchsorted(ref.cumlen, HEADING_LOOKAHEAD))
        i = min(max(i, 1), len(ref.points) - 1)
        d = ref.points[i] - ref.points[0]
        return np.array([ref.points[0, 0], ref.points[0, 1], math.atan2(d[1], d[0])])

    @property
    def frame(self) -> Frame:
        """The engine frame of this world's map (:mod:`emcsim.world.frame`)."""
        return frame_of(self.map)

    @cached_property
    def framed(self) -> World:
        """This world in the engine frame (itself for the unit square): map and reference
        scaled, the start heading kept; the library stays in map units (the engine scales
        its poses)."""
        f = self.frame
        if f.identity:
            return self
        return World(framed_map(self.map, f), framed_reference(self.reference, f),
                     self.library, self.generator_version, self.district,
                     float(self.start_pose[2]))


@lru_cache(maxsize=64)
def _library(cfg: LibraryConfig, vehicle: VehicleConfig) -> PrimitiveLibrary:
    keep = cached_array(("library selection", cfg, vehicle),
                        lambda: library_selection(cfg, vehicle))  # on disk: once a machine
    return build_library(cfg, vehicle, keep=keep)


def _random_map(world: WorldConfig, clearance: float) -> Map:
    """:func:`~emcsim.world.maps.generate_map`, generated once a machine: its raster and
    the count of obstacles its connectivity rule removed are kept on disk
    (:func:`~emcsim.world.reference_cache.cached_array`, keyed by the configuration and
    emcsim's source) and read back bit for bit, so that a worker does not build the raster
    again (nor import scipy.ndimage, about a third of its imports)."""
    made: list[Map] = []

    def make() -> Map:
        if not made:
            made.append(generate_map(world, clearance=clearance))
        return made[0]

    parts = ("random map", world, clearance, GENERATOR_VERSION)
    removed = int(cached_array(parts + ("removed",), lambda: np.int64(make().obstacles_removed)))
    sdf = cached_array(parts + ("sdf",), lambda: make().sdf)
    return made[0] if made else map_from_raster(world, removed, sdf)


@lru_cache(maxsize=256)
def _world(world: WorldConfig, reference: ReferenceConfig, library: LibraryConfig,
           vehicle: VehicleConfig, digest: str = "") -> World:
    if world.kind == "random":
        # connectivity is judged at the planner's inflation, so every kept map has a
        # reference
        m = _random_map(world, max(vehicle.radius, reference.inflation))
        ref = cached_reference((world, reference, vehicle, GENERATOR_VERSION, "route"),
                               lambda: plan_reference(m, reference))  # once a machine
        return World(m, ref, _library(library, vehicle))
    d = district_for(world)
    m, route = district_map(d, world)
    if route.line is not None:  # the route given as a line: it is the reference
        ref = reference_from_line(np.asarray(route.line, dtype=np.float64),
                                  reference.spacing)
    else:
        try:  # the file's bytes (digest) and the whole configuration key the cached route
            ref = cached_reference((world, reference, vehicle, digest, GENERATOR_VERSION,
                                    "district route"), lambda: plan_reference(m, reference))
        except NoReferencePathError as e:  # name the route and the file, not a map id
            where = (f"in {Path(world.source).name}" if world.kind == "file"
                     else f"of the city grid of world.map_id {world.map_id}")
            raise e.worded(Wording(place=f"route {route.name!r} {where}", seeded=False)
                           ) from None
    return World(m, ref, _library(library, vehicle), district=d, heading=route.heading)


def require_scenario(scenario: object) -> None:
    """Raise a TypeError naming the argument unless ``scenario`` is a
    :class:`~emcsim.config.Scenario` (a dict or a path is a common slip)."""
    if not isinstance(scenario, Scenario):
        hint = "Scenario.from_dict(d)" if isinstance(scenario, dict) else "load_scenario(path)"
        raise TypeError(f"scenario: a {type(scenario).__name__} is not a Scenario; allowed: "
                        f"a Scenario (build one with {hint})")


def world_for(scenario: Scenario) -> World:
    """The (cached) world of a scenario.

    Raises
    ------
    TypeError
        ``scenario`` is not a :class:`~emcsim.config.Scenario` (a dict, a path).
    """
    require_scenario(scenario)
    sc = scenario.in_map_units()  # a metre scenario's lengths, converted once
    w = sc.world
    digest = source_digest(w.source) if w.kind == "file" else ""  # an edited file rebuilds
    try:
        return _world(w, sc.reference, sc.library, sc.vehicle, digest)
    except NoReferencePathError as e:
        if scenario.world.length_unit != "m":
            raise
        # say it in the metres the scenario was written in
        raise e.worded(dataclasses.replace(e.wording, per_map_unit=METRES_PER_MAP_UNIT,
                                           unit=" m")) from None


@lru_cache(maxsize=1024)
def _od_world(world: WorldConfig, reference: ReferenceConfig, library: LibraryConfig,
              vehicle: VehicleConfig, origin: tuple[float, float],
              destination: tuple[float, float]) -> World:
    base = _world(world, reference, library, vehicle, "")  # world_for's cache entry
    m = dataclasses.replace(base.map, start=np.array(origin, dtype=np.float64),
                            goal=np.array(destination, dtype=np.float64))
    # the map is the world's config's (with the vehicle's and the planner's clearance)
    ref = cached_reference((world, reference, vehicle, base.generator_version, origin,
                            destination), lambda: plan_reference(m, reference))
    return World(m, ref, base.library, base.generator_version)


def od_world(scenario: Scenario, origin: tuple[float, float],
             destination: tuple[float, float]) -> World:
    """The (cached) world of a seeded map driven from ``origin`` to ``destination`` (map
    units): the map of :func:`world_for` with its own RRT* reference path (issue 19, a car
    of ``traffic.od = "random"``), planned once per machine
    (:mod:`emcsim.world.reference_cache`) and kept in the process.

    Raises
    ------
    NoReferencePathError
        An endpoint within the inflation of an obstacle, or no path between them.
    """
    require_scenario(scenario)
    sc = scenario.in_map_units()
    if sc.world.kind != "random":
        raise ValueError("od_world: a seeded map's own origin and destination "
                         "(world.kind = 'random'); a district's cars drive its routes")
    return _od_world(sc.world, sc.reference, sc.library, sc.vehicle,
                     (float(origin[0]), float(origin[1])),
                     (float(destination[0]), float(destination[1])))


@lru_cache(maxsize=1024)
def _line_world(world: WorldConfig, reference: ReferenceConfig, library: LibraryConfig,
                vehicle: VehicleConfig, digest: str,
                line: tuple[tuple[float, float], ...]) -> World:
    base = _world(world, reference, library, vehicle, digest)  # world_for's cache entry
    pts = np.asarray(line, dtype=np.float64)
    m = dataclasses.replace(base.map, start=pts[0].copy(), goal=pts[-1].copy())
    return World(m, reference_from_line(pts, reference.spacing), base.library,
                 base.generator_version, district=base.district)


def line_world(scenario: Scenario, line: tuple[tuple[float, float], ...]) -> World:
    """The (cached) world of a district driven along ``line`` (map units): the map of
    :func:`world_for`, the line as the reference path (a car of a route file,
    ``traffic.source``, on roads that are not one of the file's routes)."""
    require_scenario(scenario)
    sc = scenario.in_map_units()
    w = sc.world
    if w.kind == "random":
        raise ValueError("line_world: a district's line (world.kind = 'file' or 'grid')")
    digest = source_digest(w.source) if w.kind == "file" else ""
    return _line_world(w, sc.reference, sc.library, sc.vehicle, digest,
                       tuple((float(x), float(y)) for x, y in line))


def make_world(map_id: int, scenario: Scenario | None = None) -> World:
    """Build (or fetch from the cache) the world of map ``map_id``.

    Parameters
    ----------
    map_id : int
        Map seed.
    scenario : Scenario, optional
        Supplies every other world, reference, library and vehicle parameter;
        the defaults otherwise.

    Raises
    ------
    TypeError
        ``map_id`` is not an integer, or ``scenario`` is not a Scenario.
    ConfigError
        ``map_id`` outside ``[0, 2**31 - 1]``.
    """
    if scenario is not None:
        require_scenario(scenario)
    check_int("map_id", map_id, 0, 2**31 - 1)
    sc = scenario if scenario is not None else Scenario()
    return world_for(sc.with_overrides({"world.map_id": int(map_id)}))
