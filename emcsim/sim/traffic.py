"""The cars of an episode: who enters when, on which route, from where to where (issue 19;
docs/model.md, "Traffic").

An episode's cars are :class:`CarEntry` rows in order of arrival, car 0 first (the tagged
car, whose record is the episode's own fields): :func:`car_entries` draws them from the
scenario and the seed, and :func:`car_setups` gives each car its world (map, reference
path) and engine arrays. Two sources:

* ``network.agents`` cars ``network.agent_stagger_s`` apart (the ``[traffic]`` section
  inactive): car ``k`` enters at ``k * agent_stagger_s``, on the map's one route, or on a
  district the file's routes round robin from ``world.route``. A stagger that puts two cars
  of one route closer than the gap is refused.
* ``traffic.source``: a SUMO route file's vehicles (:mod:`emcsim.world.roads`), entering
  at their depart times (less the first one's) by the entry rule below, each on its district
  route, or on its own line along the district's roads;
* the ``[traffic]`` section: arrivals (periodic at ``flow_per_min``, a Poisson stream of
  that rate from the stream ``("traffic",)``, or all at once when only ``cars`` is given),
  each car's route or origin-destination pair by ``traffic.od``, and the **entry rule**: a
  car enters at its arrival, or later when an earlier car that entered within ``h`` s (the
  least headway, :mod:`emcsim.headways`) stands at an entry point closer than the gap: it
  waits there. A periodic flow whose cars are assigned deterministically (``shared``,
  ``routes``) and cannot keep the gap is refused, as is any flow above what one entry
  carries (the message gives the largest flow that can).

Every car adds its replan phase (:func:`emcsim.sim.empc.agent_phases`) to its entry time.
Randomness: arrivals from ``("traffic",)``, routes and origin-destination pairs from
``("od",)``, both of the replication seed, so the same seed gives the same cars and every
controller sees them (common random numbers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from emcsim.config import ConfigError, Scenario
from emcsim.control.mpc import EngineArrays
from emcsim.headways import check_flow, check_stagger, min_gap_m, min_headway_s
from emcsim.seed_words import named_stream
from emcsim.world.reference import NoReferencePathError
from emcsim.world.world import World, line_world, od_world, world_for

__all__ = ["OD_DRAWS", "CarEntry", "CarSetup", "car_entries", "car_setups", "check_traffic",
           "route_label"]

#: Draws of an origin-destination pair (``traffic.od = "random"``) before giving up.
OD_DRAWS = 200


@dataclass(frozen=True)
class CarEntry:
    """One car of an episode: its index (order of arrival), when it arrived and entered
    (s, before its replan phase), its route label (:func:`route_label`, ``"od"`` for its
    own pair), the district route it drives (``None`` on a seeded map) and its own
    origin-destination pair (map units; ``None`` for the map's one route)."""

    car: int
    entry_s: float
    route: str
    district_route: str | None = None
    od: tuple[float, float, float, float] | None = None
    arrival_s: float = 0.0
    #: its own line on the district's roads (map units; a route file's vehicle whose roads
    #: are not one of the file's routes, ``traffic.source``), or None
    line: tuple[tuple[float, float], ...] | None = None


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


# -- entry points and the gap ------------------------------------------------------------
def _gap_units(scenario: Scenario) -> float:
    """The gap in map units (``scenario`` in map units)."""
    return min_gap_m(scenario) / 10.0 if scenario.world.length_unit == "map" else \
        min_gap_m(scenario)


def _clusters(points: np.ndarray, gap: float) -> list[int]:
    """Each point's entry: points closer than ``gap`` (transitively) share one."""
    n = len(points)
    label = list(range(n))

    def find(i: int) -> int:
        while label[i] != i:
            label[i] = label[label[i]]
            i = label[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if math.dist(points[i], points[j]) < gap:
                label[find(i)] = find(j)
    roots = [find(i) for i in range(n)]
    ids = {r: k for k, r in enumerate(dict.fromkeys(roots))}
    return [ids[r] for r in roots]


def _route_starts(world: World) -> tuple[list[str], np.ndarray, np.ndarray]:
    """A district's route names, start points and weights."""
    d = world.district
    names = [r.name for r in d.routes]
    starts = np.array([r.start for r in d.routes], dtype=np.float64)
    weights = np.array([getattr(r, "weight", 1.0) for r in d.routes], dtype=np.float64)
    return names, starts, weights


def _enter(arrivals: list[float], points: list[tuple[float, float]], gap: float,
           headway: float) -> list[float]:
    """The entry rule: each car enters at its arrival, or once every earlier car whose
    entry point is closer than ``gap`` entered at least ``headway`` s before (cars queue at
    their entry, first come first served)."""
    out: list[float] = []
    recent: list[tuple[float, tuple[float, float]]] = []  # entries within headway of now
    for t, p in zip(arrivals, points, strict=True):
        recent = [(e, q) for e, q in recent if e + headway > t]
        e = t
        for e2, q in recent:
            if math.dist(p, q) < gap and e2 + headway > e:
                e = e2 + headway
        out.append(e)
        recent.append((e, p))
    return out


# -- arrivals ------------------------------------------------------------------------------
def _arrivals(scenario: Scenario, seed: int) -> list[float]:
    """Arrival times of the flow, s; car 0 arrives at 0."""
    tr = scenario.traffic
    f = tr.flow_per_min
    if f <= 0.0:
        return [0.0] * tr.cars  # as fast as the gap allows: the entry rule spaces them
    mean = 60.0 / f
    if tr.arrival == "periodic":
        n = tr.cars if tr.cars else max(1, math.ceil(tr.duration_s / mean - 1e-9))
        return [k * mean for k in range(n)]
    rng = named_stream(seed, "traffic")
    out = [0.0]
    if tr.cars:
        if tr.cars > 1:
            out += np.cumsum(rng.exponential(mean, tr.cars - 1)).tolist()
        return out
    while True:
        t = out[-1] + float(rng.exponential(mean))
        if t >= tr.duration_s:
            return out
        out.append(t)


# -- the cars ------------------------------------------------------------------------------
def _agents(scenario: Scenario, world: World) -> list[CarEntry]:
    """``network.agents`` cars ``agent_stagger_s`` apart (the section inactive)."""
    net = scenario.network
    n = net.agents
    d = world.district
    if d is None:
        return [CarEntry(k, k * net.agent_stagger_s, "", None, None, k * net.agent_stagger_s)
                for k in range(n)]
    names, starts, _ = _route_starts(world)
    r0 = names.index(route_label(world, scenario))
    order = [(r0 + k) % len(names) for k in range(n)]
    if n > 1:
        ent = _clusters(starts, _gap_units(scenario))
        # two cars of one entry are at least this many staggers apart
        last: dict[int, int] = {}
        fewest = n
        for k, r in enumerate(order):
            c = ent[r]
            if c in last:
                fewest = min(fewest, k - last[c])
            last[c] = k
        if fewest < n:
            check_stagger(scenario, fewest, f" of {world.district.name}")
    return [CarEntry(k, k * net.agent_stagger_s, names[r], names[r], None,
                     k * net.agent_stagger_s) for k, r in enumerate(order)]


def _od_pair(scenario: Scenario, world: World, rng: np.random.Generator
             ) -> tuple[float, float, float, float]:
    """A random origin-destination pair of a seeded map: an origin uniform over the free
    space with room for the car (exact clearance at least ``reference.inflation +
    vehicle.radius``: the car's body outside the planner's grown obstacles), then a
    destination likewise at least ``traffic.od_min_distance`` from it, each by rejection;
    a pair without a reference path is drawn again, both points."""
    m = world.map
    clear = scenario.reference.inflation + scenario.vehicle.radius
    dmin = scenario.traffic.od_min_distance
    size = np.array([m.width, m.height])

    def point(away: np.ndarray | None) -> np.ndarray | None:
        for _ in range(OD_DRAWS):
            p = rng.random(2) * size
            if away is not None and math.dist(p, away) < dmin:
                continue
            if m.exact_distance(p[None])[0] >= clear:
                return p
        return None

    for _ in range(OD_DRAWS):
        o = point(None)
        d = None if o is None else point(o)
        if d is None:
            break
        oo, dd = (float(o[0]), float(o[1])), (float(d[0]), float(d[1]))
        try:
            od_world(scenario, oo, dd)
        except NoReferencePathError:
            continue
        return (*oo, *dd)
    raise ConfigError(f"traffic.od: no origin-destination pair {dmin:g} map units apart with "
                      f"a reference path found on {scenario.world.place()} in {OD_DRAWS} "
                      "draws; allowed: a smaller traffic.od_min_distance, or od = 'shared'")


def _demand(scenario: Scenario, world: World) -> list[CarEntry]:
    """The cars of ``traffic.source``: a route file's vehicles in depart order, entering at
    their depart times less the first one's (the episode starts with the first car), by the
    entry rule; a vehicle on a district route drives it, any other on its own line."""
    from emcsim.config_sections import MAX_CARS
    from emcsim.world.roads import load_roads, read_demand

    cars = read_demand(scenario.traffic.source, load_roads(scenario.world.source))
    if len(cars) > MAX_CARS:
        raise ConfigError(f"traffic.source: {len(cars)} vehicles; allowed: at most "
                          f"{MAX_CARS} cars an episode")
    t0 = cars[0].depart_s
    arrivals = [c.depart_s - t0 for c in cars]
    enter = _enter(arrivals, [c.line[0] for c in cars], _gap_units(scenario),
                   min_headway_s(scenario))
    return [CarEntry(k, e, c.route or f"vehicle:{c.vehicle}", c.route or None, None, a,
                     None if c.route else c.line)
            for k, (e, a, c) in enumerate(zip(enter, arrivals, cars, strict=True))]


def _traffic(scenario: Scenario, world: World, seed: int) -> list[CarEntry]:
    """The ``[traffic]`` section's cars."""
    tr = scenario.traffic
    if tr.source:
        return _demand(scenario, world)
    arrivals = _arrivals(scenario, seed)
    n = len(arrivals)
    gap, headway = _gap_units(scenario), min_headway_s(scenario)
    d = world.district
    own = route_label(world, scenario)
    if d is None:
        if tr.od == "shared":
            entries = [(own, None, None)] * n
            points = [tuple(world.reference.points[0])] * n
        else:  # random pairs, drawn in car order
            rng = named_stream(seed, "od")
            pairs = [_od_pair(scenario, world, rng) for _ in range(n)]
            entries = [("od", None, p) for p in pairs]
            points = [(p[0], p[1]) for p in pairs]
    else:
        names, starts, weights = _route_starts(world)
        ent = _clusters(starts, gap)
        r0 = names.index(own)
        if tr.od == "shared":
            order = [r0] * n
        elif tr.od == "routes":
            order = [(r0 + k) % len(names) for k in range(n)]
        else:
            order = named_stream(seed, "od").choice(len(names), n,
                                                    p=weights / weights.sum()).tolist()
        entries = [(names[r], names[r], None) for r in order]
        points = [tuple(starts[r]) for r in order]
        _check_district_flow(scenario, world, names, ent, weights, r0)
    enter = _enter(arrivals, [tuple(map(float, p)) for p in points], gap, headway)
    return [CarEntry(k, e, lab, dr, od, a) for k, (e, a, (lab, dr, od))
            in enumerate(zip(enter, arrivals, entries, strict=True))]


def _check_district_flow(scenario: Scenario, world: World, names: list[str], ent: list[int],
                         weights: np.ndarray, r0: int) -> None:
    """A district's flow against what its entries carry (module docstring)."""
    tr = scenario.traffic
    k = len(names)
    where = f" of {world.district.name}"
    if tr.od == "shared":
        check_flow(scenario, [1.0], [1], where)
        return
    share = np.zeros(max(ent) + 1)
    if tr.od == "routes":
        for r in range(k):
            share[ent[r]] += 1.0 / k
        # round robin: the fewest flow periods between two cars of one entry
        order = [(r0 + j) % k for j in range(2 * k)]
        fewest = min((j - i for i in range(2 * k) for j in range(i + 1, 2 * k)
                      if ent[order[i]] == ent[order[j]]), default=k)
        check_flow(scenario, share.tolist(), [fewest], where)
    else:
        for r in range(k):
            share[ent[r]] += weights[r] / weights.sum()
        check_flow(scenario, share.tolist(), None, where)


def car_entries(scenario: Scenario, world: World, seed: int) -> list[CarEntry]:
    """The episode's cars in order of arrival (car 0 first); ``scenario`` in map units.

    Raises
    ------
    ConfigError
        A stagger or a flow that the roads cannot carry (the message gives the largest
        that they can); no random origin-destination pair found.
    """
    if scenario.traffic.active:
        return _traffic(scenario, world, seed)
    return _agents(scenario, world)


def check_traffic(scenario: Scenario) -> None:
    """Refuse, before any episode, a fleet that a scenario's world cannot carry (a
    district's routes, for the checks :class:`~emcsim.config.Scenario` cannot make
    without them); cheap: the cars' own pairs are not drawn."""
    sc = scenario.in_map_units()
    if sc.world.kind == "random":
        return  # every check of a seeded map's one route is the scenario's own
    world = world_for(sc)
    if sc.traffic.source:  # read and map the route file: its refusals before any episode
        _demand(sc, world)
    elif sc.traffic.active:
        names, starts, weights = _route_starts(world)
        _check_district_flow(sc, world, names, _clusters(starts, _gap_units(sc)), weights,
                             names.index(route_label(world, sc)))
    else:
        _agents(sc, world)


@lru_cache(maxsize=64)
def _route_world(scenario: Scenario, route: str) -> World:
    return world_for(scenario.with_overrides({"world.route": route}))


def car_setups(scenario: Scenario, world: World, seed: int, arrays_of) -> list[CarSetup]:
    """Each car's world, engine arrays and start pose (``arrays_of(world, scenario)``
    gives a world's engine arrays); a car on the scenario's own route drives ``world``
    itself. ``scenario`` in map units."""
    out = []
    own = route_label(world, scenario)
    for e in car_entries(scenario, world, seed):
        if e.od is not None:
            w = od_world(scenario, e.od[:2], e.od[2:])
        elif e.line is not None:
            w = line_world(scenario, e.line)
        elif e.district_route is None or e.district_route == own:
            w = world
        else:
            w = _route_world(scenario, e.district_route)
        out.append(CarSetup(e, w, arrays_of(w, scenario), w.framed.start_pose))
    return out
