"""Own worlds end to end: a GeoJSON copy of map 160 reproduces its records bit for bit; the
engine's polygon clearance and the coverage's line of sight agree with shapely; the city
grid's worlds are connected, seeded and well planned; sites, routes and agents.

The reference-quality check runs on 20 seeds of the city grid (about 20 s).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from scipy import ndimage

from emcsim.config import ConfigError, Scenario
from emcsim.control.engine import engine_arrays
from emcsim.network.layout import chosen_sites, server_layout, site_ranking
from emcsim.network.placement import place_uniform
from emcsim.network.radio import Coverage
from emcsim.rng import stream
from emcsim.sim.episode import agent_setups, run_episode
from emcsim.world.citygrid import city_grid
from emcsim.world.maps import map_clearance
from emcsim.world.polygons import polygon_arrays, polygon_boxes, segment_hits_some
from emcsim.world.reference import visibility_shortest_path
from emcsim.world.world import world_for


# -- map 160 as a file ---------------------------------------------------------------------
def _write_collection(path: Path, unit: str, extent: list, feats: list) -> Path:
    """Write a district file: the features under the emcsim member."""
    path.write_text(json.dumps({"type": "FeatureCollection",
                                "emcsim": {"unit": unit, "extent": extent},
                                "features": feats}))
    return path


def _map160_file(tmp_path: Path, servers: np.ndarray, caps: np.ndarray | None) -> Path:
    """A GeoJSON file (map units) of map 160's rectangles, start, goal and ``servers``."""
    w = world_for(Scenario())
    feats = [{"type": "Feature", "properties": {"role": "obstacle"},
              "geometry": {"type": "Polygon", "coordinates": [[
                  [b[0], b[1]], [b[2], b[1]], [b[2], b[3]], [b[0], b[3]], [b[0], b[1]]]]}}
             for b in w.map.obstacles.tolist()]
    feats += [{"type": "Feature", "properties": {"role": "start"},
               "geometry": {"type": "Point", "coordinates": w.map.start.tolist()}},
              {"type": "Feature", "properties": {"role": "goal"},
               "geometry": {"type": "Point", "coordinates": w.map.goal.tolist()}}]
    for k, p in enumerate(servers.tolist()):
        props = {"role": "site", "name": f"s{k}"}
        if caps is not None:
            props["capacity"] = int(caps[k])
        feats.append({"type": "Feature", "properties": props,
                      "geometry": {"type": "Point", "coordinates": p}})
    return _write_collection(tmp_path / "map160.geojson", "map", [0, 0, 1, 1], feats)


def _record(r) -> str:
    """The record without its scenario hash, as exact text (NaN equals NaN, floats by
    their shortest round-trip repr)."""
    d = r.record()
    d.pop("scenario_hash")
    return json.dumps(d, sort_keys=True)


@pytest.mark.parametrize("seed, latency, own_caps", [(0, 1, False), (3, 2, True)])
def test_map160_as_a_file_reproduces_its_records_bit_for_bit(tmp_path: Path, seed: int,
                                                             latency: int,
                                                             own_caps: bool) -> None:
    seeded = Scenario.from_dict({"network": {"n_servers": 4, "latency": latency,
                                             "capacities": [10, 40], "agents": 2,
                                             "request_model": "anytime"},
                                 "mpc": {"max_ticks": 400}})
    m = world_for(seeded).map
    servers = place_uniform(m, 4, stream(seed, "placement"))  # the seeded servers
    caps = stream(seed, "capacity").choice(np.array([10, 40]), 4) if own_caps else None
    path = _map160_file(tmp_path, servers, caps)
    filed = seeded.with_overrides({"world.kind": "file", "world.source": str(path),
                                   "network.placement": "sites",
                                   "network.sites": ["s0", "s1", "s2", "s3"]})
    assert world_for(filed).map.unit_square
    for ctl in ("mpc", "empc"):
        a = run_episode(seeded, seed, controller=ctl, trace=True)
        b = run_episode(filed, seed, controller=ctl, trace=True)
        assert _record(a) == _record(b)
        np.testing.assert_array_equal(a.trace.poses, b.trace.poses)


# -- polygon geometry against shapely ------------------------------------------------------
@pytest.fixture(scope="module")
def district():
    return city_grid(blocks_x=3, blocks_y=3, irregularity=0.8, seed=7)


def test_engine_clearance_agrees_with_shapely(district) -> None:
    """The executed step's clearance kernel (walls, polygons, bounding-box pruning) and the
    engine frame's arrays, against shapely's distance to 1e-9 on random points."""
    polys = list(district.obstacles)
    edges, offs = polygon_arrays(polys)
    pbox = polygon_boxes(edges, offs)
    w, h = district.width, district.height
    union = shapely.union_all(polys)
    walls = shapely.box(0, 0, w, h).exterior
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 1, (3000, 2)) * (w, h)
    got = np.array([map_clearance(x, y, np.empty((0, 4)), w, h, edges, offs, pbox)
                    for x, y in pts])
    geo = shapely.points(pts)
    inside = shapely.covers(union, geo)
    want = np.where(inside, -shapely.distance(union.boundary, geo),
                    np.minimum(shapely.distance(union, geo), shapely.distance(walls, geo)))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    assert inside.sum() > 300  # many points inside buildings
    # the engine's arrays (in its frame) give the same clearance, in map units
    sc = Scenario.from_dict({"world": {"kind": "grid", "grid_blocks_x": 3, "grid_blocks_y": 3,
                                       "grid_irregularity": 0.8, "map_id": 7,
                                       "sdf_resolution": 32},
                             "reference": {"step": 1.0, "rewire_radius": 3.0,
                                           "iterations": 2000, "inflation": 0.1}})
    a = engine_arrays(world_for(sc), sc)
    s = a.scale
    assert s < 1.0 and a.width <= 1.0 and a.height <= 1.0
    framed = np.array([map_clearance(x * s, y * s, a.boxes, a.width, a.height, a.edges,
                                     a.offsets, a.pbox) for x, y in pts[:500]]) / s
    np.testing.assert_allclose(framed, want[:500], rtol=0, atol=1e-9)


def test_line_of_sight_agrees_with_shapely(district) -> None:
    polys = list(district.obstacles)
    edges, offs = polygon_arrays(polys)
    pbox = polygon_boxes(edges, offs)
    union = shapely.union_all(polys)
    rng = np.random.default_rng(2)
    a = rng.uniform(0, district.width, (3000, 2))
    b = a + rng.normal(0, 4.0, (3000, 2))
    want = shapely.intersects(shapely.linestrings(np.stack([a, b], axis=1)), union)
    every = np.arange(len(polys), dtype=np.int64)
    got = np.array([segment_hits_some(*p, *q, edges, offs, pbox, every)
                    for p, q in zip(a, b, strict=True)])
    assert (got == want).all() and 0.2 < want.mean() < 0.9


def test_coverage_sees_past_polygons_as_shapely_does(district) -> None:
    """Coverage (range and line of sight past the buildings) of random points from servers
    in the streets and on rooftops: a rooftop server is not blocked by its own building."""
    from emcsim.world.district_world import district_map

    cfg = Scenario.from_dict({"world": {"kind": "grid", "sdf_resolution": 32}}).world
    m, _ = district_map(district, cfg)
    roof = np.array(district.obstacles[4].representative_point().coords[0])
    servers = np.vstack([[s.position for s in district.sites[:5]], [roof]])
    cov = Coverage(m, servers, 6.0)
    pts = np.random.default_rng(3).uniform(0, district.width, (2000, 2))
    got = cov.covers_points(pts)
    union = shapely.union_all(list(district.obstacles))
    for i, s in enumerate(servers):
        own = [p for p in district.obstacles if p.contains(shapely.Point(s))]
        block = union.difference(shapely.union_all(own)) if own else union
        segs = shapely.linestrings(np.stack([np.broadcast_to(s, pts.shape), pts], axis=1))
        want = (np.hypot(*(pts - s).T) <= 6.0) & ~shapely.intersects(segs, block)
        assert (got[i] == want).all(), i
        assert all(cov.exact_covers(i, *p) == w for p, w in zip(pts[:200], want[:200],
                                                                 strict=True))
    assert got[-1].sum() > 0  # the rooftop server covers some points


# -- the city grid ---------------------------------------------------------------------------
def _grid(seed: int, iterations: int = 3000) -> Scenario:
    return Scenario.from_dict({"world": {"kind": "grid", "map_id": seed, "sdf_resolution": 32},
                               "reference": {"step": 1.0, "rewire_radius": 3.0,
                                             "iterations": iterations, "inflation": 0.1},
                               "vehicle": {"radius": 0.05}})


@pytest.mark.parametrize("seed", range(20))
def test_grid_worlds_are_connected_and_well_planned(seed: int) -> None:
    """Both routes connect (free space at the planner's inflation holds start and goal in
    one component), and RRT* with string pulling is within 5 % of the visibility-graph
    optimum (an independent exact planner)."""
    sc = _grid(seed)
    for route in ("A", "B"):
        w = world_for(sc.with_overrides({"world.route": route}))
        m = w.map
        labels, _ = ndimage.label(m.sdf > sc.reference.inflation)
        at = [labels[int(p[1] * m.resolution), int(p[0] * m.resolution)]
              for p in (m.start, m.goal)]
        assert at[0] != 0 and at[0] == at[1]
        _, opt = visibility_shortest_path(m, sc.reference.inflation)
        assert opt <= w.reference.length <= 1.05 * opt
        np.testing.assert_allclose(w.reference.points[[0, -1]], [m.start, m.goal])


def test_a_district_s_routes_share_one_raster_built_as_a_fresh_one() -> None:
    """The raster depends on the district, not the route: both routes' maps hold the one
    built for the first, equal to a fresh build; another district (seed) gets its own."""
    from emcsim.world.district_world import district_for, split_rectangles
    from emcsim.world.maps import signed_distance_raster

    sc = _grid(5, iterations=2500)  # worlds no other test built
    a, b = (world_for(sc.with_overrides({"world.route": r})).map for r in ("A", "B"))
    assert a.sdf is b.sdf and not np.array_equal(a.start, b.start)
    d = district_for(sc.world)
    boxes, polygons = split_rectangles(d.obstacles)
    fresh = signed_distance_raster(boxes, a.resolution, d.width, d.height, polygons,
                                   square=True)
    np.testing.assert_array_equal(a.sdf, fresh)
    other = world_for(_grid(6, iterations=2500).with_overrides({"world.route": "A"})).map
    assert other.sdf is not a.sdf and not np.array_equal(other.sdf, a.sdf)


def test_grid_worlds_are_deterministic_by_seed() -> None:
    a, b, c = city_grid(seed=11), city_grid(seed=11), city_grid(seed=12)
    assert [p.wkb for p in a.obstacles] == [p.wkb for p in b.obstacles]
    assert [p.wkb for p in a.obstacles] != [p.wkb for p in c.obstacles]
    assert a.digest == b.digest != c.digest


# -- sites, routes, agents -------------------------------------------------------------------
def _small(tmp_path: Path, *, sites=None, routes: int = 2) -> Scenario:
    """A 60 m x 60 m district: four buildings, ``routes`` routes, a few sites (metres)."""
    def box(x0, y0, x1, y1):
        return {"type": "Feature", "properties": {"role": "obstacle"},
                "geometry": {"type": "Polygon", "coordinates": [[[x0, y0], [x1, y0], [x1, y1],
                                                                 [x0, y1], [x0, y0]]]}}

    def pt(role, xy, **props):
        return {"type": "Feature", "properties": {"role": role, **props},
                "geometry": {"type": "Point", "coordinates": list(xy)}}

    feats = [box(10, 10, 25, 25), box(35, 10, 50, 25), box(10, 35, 25, 50),
             {"type": "Feature", "properties": {"role": "obstacle"},  # an L-shaped block
              "geometry": {"type": "Polygon", "coordinates": [[[35, 35], [50, 35], [50, 50],
                                                               [42, 50], [42, 42], [35, 42],
                                                               [35, 35]]]}},
             pt("start", (5, 5), route="a"), pt("goal", (55, 55), route="a")]
    if routes == 2:
        feats += [pt("start", (5, 55), route="b"), pt("goal", (55, 5), route="b")]
    for k, (xy, cap) in enumerate(sites if sites is not None else
                                  [((30, 5), None), ((30, 30), 40), ((5, 30), None),
                                   ((17, 17), 20), ((58, 58), None)]):
        feats.append(pt("site", xy, name=f"site-{k}", **({} if cap is None else
                                                           {"capacity": cap})))
    path = _write_collection(tmp_path / "small.geojson", "m", [0, 0, 60, 60], feats)
    return Scenario.from_dict({
        "world": {"kind": "file", "source": str(path), "length_unit": "m",
                  "sdf_resolution": 64},
        "reference": {"iterations": 2000, "step": 5.0, "rewire_radius": 15.0,
                      "inflation": 1.0, "spacing": 0.1},
        "vehicle": {"speed": 8.0, "wheelbase": 2.7, "radius": 1.0, "max_steer": 0.5},
        "library": {"steer_range": 0.5},
        "cost": {"sight_range": 30.0, "clearance_margin": 2.0},
        "mpc": {"max_ticks": 1500, "goal_tolerance": 3.0},
        "network": {"placement": "sites", "n_servers": 2, "coverage_range": 25.0,
                    "latency": 1, "request_model": "anytime"}})


def test_sites_are_ranked_by_greedy_route_coverage(tmp_path: Path) -> None:
    """The ranking, recomputed independently with shapely: each next site covers most of
    the route points that the earlier ones leave uncovered."""
    sc = _small(tmp_path)
    w = world_for(sc)
    order = site_ranking(w, sc)
    assert sorted(order) == list(range(5))
    union = w.district.geometry
    refs = [world_for(sc.with_overrides({"world.route": r})).reference for r in ("a", "b")]
    pts = np.vstack([q for ref in refs for q in (ref.points[::10], ref.points[-1:])])
    cover = []
    for s in w.district.sites:
        p = np.array(s.position)
        own = [o for o in w.district.obstacles if o.contains(shapely.Point(p))]
        block = union.difference(shapely.union_all(own)) if own else union
        segs = shapely.linestrings(np.stack([np.broadcast_to(p, pts.shape), pts], axis=1))
        cover.append((np.hypot(*(pts - p).T) <= 2.5) & ~shapely.intersects(segs, block))
    cover = np.array(cover)
    left = np.ones(len(pts), bool)
    for i in order[:2]:  # the first two picks are the greedy ones
        gains = (cover[:, left]).sum(axis=1)
        assert gains[i] == gains.max() > 0
        left &= ~cover[i]
    assert order[0] == int(np.argmax(cover.sum(axis=1)))


def test_sites_capacities_and_explicit_lists(tmp_path: Path) -> None:
    sc = _small(tmp_path)
    w = world_for(sc)
    lay = server_layout(sc.with_overrides({"network.sites": ["site-1", "site-0"]}), w, 0)
    assert lay.names == ("site-1", "site-0")
    np.testing.assert_allclose(lay.positions, [[3.0, 3.0], [3.0, 0.5]])
    drawn = stream(0, "capacity").choice(np.array(sc.network.capacities), 2)
    assert lay.capacities.tolist() == [40, int(drawn[1])]  # the file's, else drawn
    n3 = chosen_sites(w, sc.with_overrides({"network.n_servers": 3}))
    assert n3[:2] == chosen_sites(w, sc)  # N + 1 sites contain the N
    with pytest.raises(ConfigError, match=r"network.sites: 'nowhere' is not a site"):
        chosen_sites(w, sc.with_overrides({"network.sites": ["nowhere"]}))
    with pytest.raises(ConfigError, match=r"network.n_servers: 6 servers on the 5 sites"):
        chosen_sites(w, sc.with_overrides({"network.n_servers": 6}))
    with pytest.raises(ConfigError, match="network.sites"):
        Scenario.from_dict({"network": {"sites": ["a"]}})


def test_agents_take_the_routes_round_robin(tmp_path: Path) -> None:
    sc = _small(tmp_path).with_overrides({"network.agents": 3, "world.route": "b"})
    sc = sc.in_map_units()
    w = world_for(sc)
    setups = agent_setups(sc, w)
    s = w.frame.scale
    starts = [tuple(np.round(p[:2] / s, 9)) for _, p in setups]
    assert starts == [(0.5, 5.5), (0.5, 0.5)]  # agent 0 on its own route 'b', then 'a'
    assert agent_setups(sc.with_overrides({"network.agents": 1}), w) is None
    r = run_episode(_small(tmp_path).with_overrides({"network.agents": 3}), 0,
                    controller="empc")
    assert r.reason == "reached" and r.replies_in_time > 0


def test_a_district_episode_is_deterministic_and_in_map_units(tmp_path: Path) -> None:
    sc = _small(tmp_path)
    a = run_episode(sc, 1, controller="mpc", trace=True)
    b = run_episode(sc, 1, controller="mpc", trace=True)
    assert _record(a) == _record(b) and a.reason == "reached"
    poses = a.trace.poses
    assert poses[:, :2].max() <= 6.0 and np.allclose(poses[0, :2], [0.5, 0.5])
    steps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    assert math.isclose(steps.sum(), a.path_length, rel_tol=1e-9)
    assert a.min_clearance >= 0.1  # 1 m, the car's radius, in map units
    m = world_for(sc).map  # the recorded clearance is the exact one along the trace
    want = min(float(m.exact_distance(poses[1:, :2]).min()), np.inf)
    assert math.isclose(a.min_clearance, want, rel_tol=1e-9)


def test_sensing_is_refused_on_districts() -> None:
    with pytest.raises(ConfigError, match="sensing.kind"):
        Scenario.from_dict({"world": {"kind": "grid"}, "sensing": {"kind": "icy"}})


def test_the_shipped_scenario_loads_and_names_its_sites() -> None:
    from emcsim.config import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "district.toml")
    quick = sc.with_overrides({"reference.iterations": 3000, "world.sdf_resolution": 32})
    lay = server_layout(quick, world_for(quick), 0)
    assert len(lay.names) == sc.network.n_servers
    assert dataclasses.asdict(sc.network)["placement"] == "sites"


def test_map_view_draws_the_buildings_over_the_extent(tmp_path: Path) -> None:
    from emcsim.plots.mapview import plot_map

    w = world_for(_small(tmp_path))
    fig = plot_map(w.map, w.reference)
    ax = fig.axes[0]
    assert ax.get_xlim() == (0.0, 6.0) and ax.get_ylim() == (0.0, 6.0)
    (buildings,) = [c for c in ax.collections if c.get_gid() == "buildings"]
    assert len(buildings.get_paths()) == 1  # the L-shaped block; the boxes as rectangles
    assert len(w.map.obstacles) == 3


def test_nearest_on_path_is_the_plain_scan(tmp_path: Path) -> None:
    """The skipping search returns the linear scan's index and squared distance exactly
    (numpy's, the first of equals), on a long district route (in the engine frame) and on
    map 160; so does the plain scan of the cost features."""
    from emcsim.control.cost import nearest_on_path, nearest_reference_index

    rng = np.random.default_rng(5)
    for sc in (_small(tmp_path), Scenario()):
        a = engine_arrays(world_for(sc), sc)
        lo, hi = a.ref.min(axis=0) - 0.05, a.ref.max(axis=0) + 0.05
        queries = np.vstack([rng.uniform(lo, hi, (3000, 2)), a.ref[::7] + 1e-4,
                             a.ref[::11]])
        for x, y in queries:
            dx, dy = a.ref[:, 0] - x, a.ref[:, 1] - y
            d = dx * dx + dy * dy
            want = (int(np.argmin(d)), float(d.min()))
            assert nearest_on_path(a.ref, a.ref_gap, x, y) == want
            assert nearest_reference_index(a.ref, x, y) == want
        assert a.ref_gap > 0


def test_the_district_benchmark_runs_small(capsys: pytest.CaptureFixture[str]) -> None:
    from analysis import bench_district as script
    from emcsim.bench_district import district_document
    from emcsim.world.district import parse_district

    d = parse_district(district_document(4, 3, 10, seed=1))
    assert len(d.obstacles) == 12 and all(len(p.exterior.coords) == 11 for p in d.obstacles)
    assert script.main(["--columns", "4", "--rows", "3", "--episodes", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["buildings"] == 12 and out["vertices"] == 120
    assert out["district_ticks_per_s"] > 0 and out["tick_cost_ratio"] > 0


def test_the_plan_names_the_sites_of_each_n(tmp_path: Path) -> None:
    from types import SimpleNamespace

    from emcsim.network.layout import plan_sites
    from emcsim.planning.report import _sites

    sc = _small(tmp_path)
    got = plan_sites(sc, [0, 1, 3], [160])
    w = world_for(sc)
    names = [s.name for s in w.district.sites]
    order = [names[i] for i in site_ranking(w, sc)]
    assert got == {"sites": {"160": {"0": [], "1": order[:1], "3": order[:3]}}}
    assert plan_sites(sc.with_overrides({"network.placement": "uniform"}), [1], [160]) == {}
    result = SimpleNamespace(extra=got, loads=[SimpleNamespace(answer=1)])
    text = "\n".join(_sites(result))
    assert f"the answer N = 1 equips `{order[0]}`" in text
    assert "ranking up to N = 3: " + ", ".join(f"`{x}`" for x in order[:3]) in text
