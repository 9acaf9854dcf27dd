"""The fleet's layout on a world: where the servers are, what they can do, how far they reach.

:func:`fleet_for` is the episode's way to build its :class:`~emcsim.network.fleet.Fleet`.
On the seeded maps with the latency setting's own reach it is
:func:`~emcsim.network.fleet.build_fleet` itself (their records stay bit for bit). Else it
lays the fleet out here:

* positions: ``network.placement`` over the map's extent (:mod:`emcsim.network.placement`)
  or, with ``"sites"``, the district's own sites (:func:`chosen_sites`);
* capacities: drawn from ``network.capacities`` by the stream ``("capacity",)`` as always,
  then a site's own ``capacity`` (samples per replan period) where the file gives one;
* reach: ``network.coverage_range`` when it is set (> 0), else the latency setting's;
* all of it in the engine frame of :mod:`emcsim.world.frame` (positions and reach times
  ``s``; coverage cells per engine unit ``network.coverage_resolution / s``, at most 2048).

**Site ranking** (paper V-B2 places servers to divide the map into equal regions; an
operator has candidate sites instead). Without ``network.sites`` the servers are the first
``N`` sites of a greedy ranking by coverage of the routes: every route's reference path is
sampled every :data:`RANK_SPACING` map units; the next site is the one that covers most of
the points not yet covered (range and line of sight, :class:`~emcsim.network.radio.Coverage`;
ties: the earlier site of the file); once every point is covered, or no site adds any, the
rest follow by the number of points they cover, then by file order. So ``N`` means "the
``N`` sites that cover most of my routes", and ``N + 1`` sites contain the ``N``. With
``network.sites`` the servers are the first ``N`` of that list, in its order.
"""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import numpy as np

from emcsim.config import ConfigError, NetworkConfig, Scenario
from emcsim.network.fleet import Fleet, build_fleet
from emcsim.network.placement import PLACEMENTS
from emcsim.network.profiles import network_setting
from emcsim.network.radio import Coverage, LatencySetting
from emcsim.seed_words import named_stream

__all__ = ["RANK_SPACING", "ServerLayout", "chosen_sites", "fleet_for", "plan_sites",
           "server_layout", "setting_for", "site_ranking"]

#: Spacing of the route points that rank the sites, map units (1 m).
RANK_SPACING = 0.1

#: The most coverage cells per engine unit.
_MAX_COVERAGE_CELLS = 2048


@dataclasses.dataclass(frozen=True, eq=False)
class ServerLayout:
    """Where the servers are (map units), their capacities and their site names."""

    positions: np.ndarray
    capacities: np.ndarray
    names: tuple[str, ...] = ()


def setting_for(scenario: Scenario) -> LatencySetting:
    """The latency setting of ``network.latency_profile`` or ``network.latency``, with
    ``network.coverage_range`` as its reach when that is set (map units; the scenario in
    map units): :func:`~emcsim.network.profiles.network_setting`."""
    return network_setting(scenario.network)


def _route_points(world, scenario: Scenario) -> np.ndarray:
    """The reference paths of every route of the world's district, every RANK_SPACING."""
    from emcsim.world.world import world_for

    pts = []
    for r in world.district.routes:
        w = world_for(scenario.with_overrides({"world.route": r.name}))
        ref = w.reference
        k = max(1, int(round(RANK_SPACING / max(scenario.reference.spacing, 1e-12))))
        pts.append(ref.points[::k])
        pts.append(ref.points[-1:])
    return np.vstack(pts)


@lru_cache(maxsize=32)
def _ranking(world, scenario: Scenario) -> tuple[int, ...]:
    sites = world.district.sites
    if not sites:
        return ()
    pos = np.array([s.position for s in sites], dtype=np.float64)
    setting = setting_for(scenario)
    cov = Coverage(world.map, pos, setting.coverage_range)
    table = cov.covers_points(_route_points(world, scenario))  # (sites, points)
    order: list[int] = []
    left = np.ones(table.shape[1], dtype=bool)
    free = list(range(len(sites)))
    while free and left.any():
        gain = table[free][:, left].sum(axis=1)
        if gain.max() == 0:
            break
        best = free[int(np.argmax(gain))]  # argmax: the first of equals
        order.append(best)
        left &= ~table[best]
        free.remove(best)
    total = table.sum(axis=1)
    order += sorted(free, key=lambda i: (-int(total[i]), i))
    return tuple(order)


def site_ranking(world, scenario: Scenario) -> tuple[int, ...]:
    """Indices of the world's district sites in ranking order (module docstring)."""
    sc = scenario.in_map_units()
    net = sc.network
    key = dataclasses.replace(sc, name="ranking", sweep=None, network=NetworkConfig(
        latency=net.latency, latency_profile=net.latency_profile,
        coverage_range=net.coverage_range))  # all the ranking reads
    return _ranking(world, key)


def chosen_sites(world, scenario: Scenario) -> tuple[int, ...]:
    """The site indices of the ``network.n_servers`` servers (placement ``"sites"``).

    Raises
    ------
    ConfigError
        A named site that the district does not have, or more servers than sites.
    """
    net = scenario.network
    d = world.district
    names = [s.name for s in d.sites]
    n = net.n_servers
    if net.sites:
        for x in net.sites:
            if x not in names:
                shown = ", ".join(repr(v) for v in names[:12]) + (", ..." if len(names) > 12
                                                                   else "")
                raise ConfigError(f"network.sites: {x!r} is not a site of {d.name}; "
                                  f"allowed: {shown}")
        pool = [names.index(x) for x in net.sites]
        what = f"the {len(pool)} sites of network.sites"
    else:
        pool = list(site_ranking(world, scenario))
        what = f"the {len(pool)} sites of {d.name}"
    if n > len(pool):
        raise ConfigError(f"network.n_servers: {n} servers on {what}; allowed: at most "
                          f"{len(pool)}")
    return tuple(pool[:n])


def server_layout(scenario: Scenario, world, seed: int) -> ServerLayout:
    """Positions (map units), capacities and site names of an episode's servers."""
    sc = scenario.in_map_units()
    net = sc.network
    n = net.n_servers
    if n == 0:
        return ServerLayout(np.empty((0, 2)), np.empty(0, dtype=np.int64))
    names: tuple[str, ...] = ()
    if net.placement == "sites":
        if world.district is None:
            raise ConfigError("network.placement: 'sites' needs a district's sites; "
                              "allowed: with world.kind = 'file' or 'grid'")
        idx = chosen_sites(world, sc)
        sites = [world.district.sites[i] for i in idx]
        positions = np.array([s.position for s in sites], dtype=np.float64)
        names = tuple(s.name for s in sites)
    else:
        positions = PLACEMENTS[net.placement](world.map, n, named_stream(seed, "placement"))
    caps = named_stream(seed, "capacity").choice(np.array(net.capacities, dtype=np.int64), n)
    if names:
        own = [s.capacity for s in sites]
        caps = np.array([c if o is None else o for c, o in zip(caps, own, strict=True)],
                        dtype=np.int64)
    return ServerLayout(positions, caps, names)


def fleet_for(env, scenario: Scenario, world, seed: int, prior=None,
              agents: int | None = None) -> Fleet:
    """The episode's fleet (module docstring); ``world`` in map units; ``agents``: the
    episode's cars (:func:`~emcsim.network.fleet.build_fleet`)."""
    sc = scenario.in_map_units()
    net = sc.network
    frame = world.frame
    if frame.identity and net.placement != "sites" and net.coverage_range == 0.0:
        return build_fleet(env, sc, world, seed, prior, agents)
    lay = server_layout(sc, world, seed)
    s = frame.scale
    setting = setting_for(sc)
    if not frame.identity:
        setting = setting.scaled(s)
    if not frame.identity:
        cells = min(_MAX_COVERAGE_CELLS, int(math.ceil(net.coverage_resolution / s)))
        sc = dataclasses.replace(sc, network=dataclasses.replace(net,
                                                                 coverage_resolution=cells))
    return Fleet(env, sc, world.framed, seed, np.ascontiguousarray(lay.positions * s),
                 lay.capacities, setting, prior, agents)


def plan_sites(scenario: Scenario, n_values, maps) -> dict:
    """For a plan over ``N`` (``n_values``) with ``network.placement = "sites"``: which
    sites each ``N`` equips, ``{"sites": {"<map id>": {"<N>": [names]}}}``; ``{}`` with
    another placement. (The planner's N axis then means "how many of my sites".)"""
    from emcsim.world.world import world_for

    if scenario.network.placement != "sites":
        return {}
    out: dict[str, dict[str, list[str]]] = {}
    for m in maps:
        sc = scenario.with_overrides({"world.map_id": m}).in_map_units()
        w = world_for(sc)
        names = [s.name for s in w.district.sites]
        top = max(n_values)
        idx = chosen_sites(w, sc.with_overrides({"network.n_servers": top}))
        out[str(m)] = {str(n): [names[i] for i in idx[:n]] for n in n_values}
    return {"sites": out}
