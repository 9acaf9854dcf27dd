"""The cars of an episode: who enters when, on which route, from where to where.

An episode's cars are :class:`CarEntry` rows, car 0 first (the tagged car, whose record is
the episode's own fields): :func:`car_entries` draws them from the scenario and the seed,
and :func:`car_setups` gives each car its world (map, reference path) and engine arrays.

Today's fleet is ``network.agents`` cars on one route (on a district: the file's routes
round robin from ``world.route``), car ``k`` entering at ``k * network.agent_stagger_s``.
Every car adds its replan phase (:func:`emcsim.sim.empc.agent_phases`) to its entry time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from emcsim.config import Scenario
from emcsim.control.mpc import EngineArrays
from emcsim.world.world import World, world_for

__all__ = ["CarEntry", "CarSetup", "car_entries", "car_setups", "route_label"]


@dataclass(frozen=True)
class CarEntry:
    """One car of an episode: its index, nominal entry time (s, before its replan phase),
    route label (:func:`route_label`) and the district route it drives (``None`` on a
    seeded map)."""

    car: int
    entry_s: float
    route: str
    district_route: str | None = None


@dataclass(frozen=True, eq=False)
class CarSetup:
    """A car ready to drive: its entry, its world (map units) and engine arrays (engine
    frame), and its start pose (engine frame)."""

    entry: CarEntry
    world: World
    arrays: EngineArrays
    pose: np.ndarray

    @property
    def origin(self) -> tuple[float, float]:
        """Origin, map units."""
        p = self.world.reference.points[0]
        return float(p[0]), float(p[1])

    @property
    def destination(self) -> tuple[float, float]:
        """Destination, map units."""
        g = self.world.map.goal
        return float(g[0]), float(g[1])


def route_label(world: World, scenario: Scenario) -> str:
    """The route label of the scenario's own route: the district route's name, or ``""``
    for a seeded map's one route."""
    d = world.district
    if d is None:
        return ""
    return d.route(scenario.world.route or None).name


def _district_routes(scenario: Scenario, world: World, n: int) -> list[str | None]:
    """Round robin over the district's routes from ``world.route`` (car 0 keeps the
    scenario's own route); ``None`` for every car on a seeded map."""
    d = world.district
    if d is None:
        return [None] * n
    names = [r.name for r in d.routes]
    r0 = names.index(route_label(world, scenario))
    return [names[(r0 + k) % len(names)] for k in range(n)]


def car_entries(scenario: Scenario, world: World, seed: int) -> list[CarEntry]:
    """The episode's cars in order of entry (car 0 first); ``scenario`` in map units."""
    net = scenario.network
    n = net.agents
    routes = _district_routes(scenario, world, n)
    return [CarEntry(k, k * net.agent_stagger_s, "" if r is None else r, r)
            for k, r in enumerate(routes)]


def car_setups(scenario: Scenario, world: World, seed: int, arrays_of) -> list[CarSetup]:
    """Each car's world, engine arrays and start pose (``arrays_of(world, scenario)``
    gives a world's engine arrays); car 0 drives ``world`` itself."""
    out = []
    own = route_label(world, scenario)
    worlds: dict[str | None, World] = {}
    for e in car_entries(scenario, world, seed):
        r = e.district_route
        if r is None or r == own:
            w = world
        elif r in worlds:
            w = worlds[r]
        else:
            w = worlds[r] = world_for(scenario.with_overrides({"world.route": r}))
        out.append(CarSetup(e, w, arrays_of(w, scenario), w.framed.start_pose))
    return out
