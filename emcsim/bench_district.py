"""Benchmark: a district of 500 polygon buildings beside map 160.

:func:`district_document` generates, deterministically, a GeoJSON district in metres:
``columns x rows`` lots of 16 m on a 24 m pitch (8 m streets), each holding one star-shaped
building of ``vertices`` corners (radii 5-8 m around the lot's centre, angles jittered), a
route from the lower-left street corner to the upper-right one. :func:`bench_district`
times building its world (parse, raster, RRT* reference) and standard MPC's replan ticks
per second on it, beside map 160's (the default scenario), in this process, and returns
them with a one-line summary. ``analysis/bench_district.py`` prints it.

The tick rates are measured after a warm-up episode (compilation excluded), over whole
episodes (``run_episode``, controller ``"mpc"``), as executed ticks over wall time.
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from emcsim.config import Scenario
from emcsim.rng import stream

__all__ = ["DISTRICT_SCENARIO", "HELSINKI_CENTRE", "bench_district", "bench_osm",
           "district_document"]

#: The district's scenario (metres), beside it the default scenario on map 160.
DISTRICT_SCENARIO: dict[str, Any] = {
    "world": {"kind": "file", "length_unit": "m"},
    "reference": {"iterations": 12000, "step": 10.0, "rewire_radius": 30.0,
                  "inflation": 1.0, "spacing": 0.2},
    "vehicle": {"speed": 8.0, "wheelbase": 2.7, "radius": 1.0, "max_steer": 0.5},
    "library": {"steer_range": 0.5},
    "cost": {"sight_range": 30.0, "clearance_margin": 2.0},
    "mpc": {"c": 10, "max_ticks": 20000, "goal_tolerance": 3.0},
    "network": {"n_servers": 0, "request_model": "anytime"},
}


def district_document(columns: int = 25, rows: int = 20, vertices: int = 10,
                      seed: int = 0) -> dict[str, Any]:
    """The benchmark district as a GeoJSON document (metres); see the module docstring."""
    rng = stream(seed, "bench_district")
    pitch, lot, street = 24.0, 16.0, 8.0
    feats: list[dict[str, Any]] = []
    for j in range(rows):
        for i in range(columns):
            cx = street + i * pitch + lot / 2
            cy = street + j * pitch + lot / 2
            ang = (np.arange(vertices) + rng.uniform(-0.3, 0.3, vertices)) * (
                2 * math.pi / vertices)
            rad = rng.uniform(5.0, 8.0, vertices)
            ring = np.column_stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)])
            ring = np.vstack([ring, ring[:1]]).round(3).tolist()
            feats.append({"type": "Feature", "properties": {"role": "obstacle"},
                          "geometry": {"type": "Polygon", "coordinates": [ring]}})
    width = columns * pitch + street
    height = rows * pitch + street
    feats += [{"type": "Feature", "properties": {"role": "start"},
               "geometry": {"type": "Point", "coordinates": [street / 2, street / 2]}},
              {"type": "Feature", "properties": {"role": "goal"},
               "geometry": {"type": "Point",
                            "coordinates": [width - street / 2, height - street / 2]}}]
    return {"type": "FeatureCollection",
            "emcsim": {"unit": "m", "extent": [0.0, 0.0, width, height]}, "features": feats}


def _build(scenario: Scenario) -> tuple[Any, float, float]:
    """A fresh (uncached) world: ``(world, map seconds, reference seconds)``."""
    from emcsim.world.district_world import district_for, district_map
    from emcsim.world.maps import generate_map
    from emcsim.world.reference import plan_reference
    from emcsim.world.world import World, _library

    sc = scenario.in_map_units()
    t0 = time.perf_counter()
    if sc.world.kind == "random":
        m = generate_map(sc.world, clearance=max(sc.vehicle.radius, sc.reference.inflation))
        d = None
    else:
        d = district_for(sc.world)
        m, _ = district_map(d, sc.world)
    t1 = time.perf_counter()
    ref = plan_reference(m, sc.reference)
    t2 = time.perf_counter()
    return World(m, ref, _library(sc.library, sc.vehicle), district=d), t1 - t0, t2 - t1


def _ticks_per_s(scenario: Scenario, episodes: int, controller: str = "mpc"
                 ) -> tuple[float, int, str]:
    from emcsim.sim.episode import run_episode

    run_episode(scenario.with_overrides({"mpc.max_ticks": 50}), 0,
                controller=controller)  # warm-up, compile
    ticks, t0 = 0, time.perf_counter()
    reasons = []
    for s in range(episodes):
        r = run_episode(scenario, s, controller=controller)
        ticks += r.ticks
        reasons.append(r.reason)
    wall = time.perf_counter() - t0
    return ticks / wall, ticks, ",".join(sorted(set(reasons)))


def bench_district(*, columns: int = 25, rows: int = 20, vertices: int = 10, seed: int = 0,
                   episodes: int = 3) -> tuple[dict[str, Any], str]:
    """Time the benchmark district's world and standard MPC's ticks beside map 160's.

    Returns
    -------
    result : dict
        ``buildings``, ``vertices``, ``extent_m``, ``district_map_s`` (parse and raster),
        ``district_reference_s`` (RRT*), ``district_ticks_per_s``, ``map160_map_s``,
        ``map160_reference_s``, ``map160_ticks_per_s``, ``tick_cost_ratio`` (district tick
        cost over map 160's), the ticks and reasons of the timed episodes.
    line : str
        A one-line summary.
    """
    doc = district_document(columns, rows, vertices, seed)
    with tempfile.TemporaryDirectory(prefix="emcsim-bench-district-") as tmp:
        path = Path(tmp) / "district.geojson"
        path.write_text(json.dumps(doc))
        cfg = json.loads(json.dumps(DISTRICT_SCENARIO))
        cfg["world"]["source"] = str(path)
        district = Scenario.from_dict(cfg)
        world, d_map, d_ref = _build(district)
        default = Scenario()
        _, m_map, m_ref = _build(default)
        d_rate, d_ticks, d_why = _ticks_per_s(district, episodes)
        m_rate, m_ticks, m_why = _ticks_per_s(default, episodes)
    edges, _ = world.map.polygon_edges
    out = {
        "buildings": len(world.map.polygons) + len(world.map.obstacles),
        "vertices": int(len(edges)),
        "extent_m": list(doc["emcsim"]["extent"][2:]),
        "district_map_s": d_map, "district_reference_s": d_ref,
        "district_ticks_per_s": d_rate, "district_ticks": d_ticks, "district_reasons": d_why,
        "map160_map_s": m_map, "map160_reference_s": m_ref,
        "map160_ticks_per_s": m_rate, "map160_ticks": m_ticks, "map160_reasons": m_why,
        "tick_cost_ratio": m_rate / d_rate,
    }
    line = (f"district {out['buildings']} buildings / {out['vertices']} vertices "
            f"({out['extent_m'][0]:g} x {out['extent_m'][1]:g} m): world "
            f"{d_map:.2f} s + RRT* {d_ref:.2f} s, MPC {d_rate:,.0f} ticks/s; map 160: world "
            f"{m_map:.2f} s + RRT* {m_ref:.2f} s, MPC {m_rate:,.0f} ticks/s; tick cost x "
            f"{out['tick_cost_ratio']:.2f}")
    return out, line


#: The Helsinki extract's central square kilometre (W, S, E, N; docs/howto-real-place.md).
HELSINKI_CENTRE = (24.9353, 60.1672, 24.9533, 60.1761)


def bench_osm(*, episodes: int = 2, max_ticks: int = 3000) -> tuple[dict[str, Any], str]:
    """Time ``emcsim import osm`` of the Helsinki extract's central square kilometre (the
    extract pyrosm ships), its world, and the replan ticks of standard MPC and E-MPC on its
    route ``r2`` beside map 160's (episodes of at most ``max_ticks``).

    E-MPC on both: 6 servers, delta1's HARQ profile A, a reach of 0.4 of the map's side
    (delta1's 0.4 on the unit square; 0.4 x the district's side on the district, its
    rooftop sites). Returns the figures and a one-line summary; without the osm extra,
    ``{"skipped": ...}``.
    """
    try:
        import pyrosm
    except ImportError:
        return ({"skipped": "the osm extra is not installed"},
                "OSM district: skipped (pip install 'emcsim[osm]')")
    from emcsim.world.osm import OsmOptions, import_osm

    t0 = time.perf_counter()
    doc, summary = import_osm(pyrosm.get_data("helsinki_pbf"),
                              OsmOptions(bbox=HELSINKI_CENTRE))
    import_s = time.perf_counter() - t0
    side = max(summary["extent_m"])
    with tempfile.TemporaryDirectory(prefix="emcsim-bench-osm-") as tmp:
        path = Path(tmp) / "helsinki.geojson"
        path.write_text(json.dumps(doc))
        cfg = json.loads(json.dumps(DISTRICT_SCENARIO))
        cfg["world"].update(source=str(path), route="r2")
        cfg["mpc"]["max_ticks"] = max_ticks
        district = Scenario.from_dict(cfg)
        world, d_map, _ = _build(district)
        default = Scenario().with_overrides({"mpc.max_ticks": max_ticks})
        d_rate, d_ticks, d_why = _ticks_per_s(district, episodes)
        m_rate, m_ticks, m_why = _ticks_per_s(default, episodes)
        net = {"network.n_servers": 6, "network.latency": 1}
        d_empc = district.with_overrides({**net, "network.placement": "sites",
                                          "network.coverage_range": 0.4 * side})
        de_rate, _, _ = _ticks_per_s(d_empc, episodes, "empc")
        me_rate, _, _ = _ticks_per_s(default.with_overrides(net), episodes, "empc")
    out = {"import_s": import_s, "footprints": summary["footprints"],
           "buildings": summary["buildings"], "extent_m": summary["extent_m"],
           "vertices": int(len(world.map.polygon_edges[0])), "world_s": d_map,
           "mpc_ticks_per_s": d_rate, "mpc_ticks": d_ticks, "mpc_reasons": d_why,
           "map160_mpc_ticks_per_s": m_rate, "map160_mpc_ticks": m_ticks,
           "map160_mpc_reasons": m_why, "mpc_tick_cost_ratio": m_rate / d_rate,
           "empc_ticks_per_s": de_rate, "map160_empc_ticks_per_s": me_rate,
           "empc_tick_cost_ratio": me_rate / de_rate}
    line = (f"OSM district (Helsinki centre, {summary['extent_m'][0]:.0f} x "
            f"{summary['extent_m'][1]:.0f} m, {summary['footprints']} footprints -> "
            f"{summary['buildings']} buildings, {out['vertices']} vertices): import "
            f"{import_s:.1f} s, world {d_map:.1f} s; MPC {d_rate:,.0f} ticks/s (map 160 "
            f"{m_rate:,.0f}: tick cost x {out['mpc_tick_cost_ratio']:.2f}); E-MPC N=6 "
            f"{de_rate:,.0f} ticks/s (map 160 {me_rate:,.0f}: tick cost x "
            f"{out['empc_tick_cost_ratio']:.2f})")
    return out, line
