"""Districts from OpenStreetMap (issue 23, item 1): ``emcsim import osm`` on the Helsinki
extract that pyrosm ships.

The buildings are checked against pyrosm's own footprints merged independently with
geopandas (the whole extract read, projected with geopandas' UTM estimate, clipped to the
district's extent, unioned): the same count and the same area. Routes are checked against
the buildings with shapely; the district then runs standard MPC and E-MPC episodes.
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pyrosm  # the test extra installs the osm extra: a missing one fails, never skips
import pytest
import shapely

from emcsim import Scenario, run_episode
from emcsim.cli import main
from emcsim.world.district import load_district

HELSINKI = Path(pyrosm.get_data("helsinki_pbf"))
#: the extract's central square kilometre (docs/howto-real-place.md)
CENTRE = "24.9353,60.1672,24.9533,60.1761"
#: a box of buildings without a road, and one of roads without a building
NO_ROAD = "24.93678,60.17266,24.93798,60.17326"
NO_BUILDING = "24.93618,60.17446,24.93738,60.17506"
CLEARANCE_M = 1.5


def _import(tmp: Path, *extra: str, bbox: str = CENTRE, name: str = "d.geojson"
            ) -> tuple[int, dict | None]:
    out = tmp / name
    rc = main(["import", "osm", str(HELSINKI), "--bbox", bbox, "-o", str(out), "--quiet",
               *extra])
    return rc, (json.loads(out.read_text()) if rc == 0 else None)


@pytest.fixture(scope="module")
def centre(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    tmp = tmp_path_factory.mktemp("osm")
    rc, doc = _import(tmp)
    assert rc == 0
    return tmp / "d.geojson", doc


def _pyrosm_union(extent: list[float]) -> shapely.Geometry:
    import geopandas as gpd

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        b = pyrosm.OSM(str(HELSINKI)).get_buildings()
    b = b.to_crs(b.estimate_utm_crs())
    g = gpd.GeoSeries(shapely.make_valid(b.geometry.values), crs=b.crs)
    return shapely.union_all(g.clip(shapely.box(*extent)).values)


def test_buildings_match_pyrosms_footprints(centre: tuple[Path, dict]) -> None:
    path, doc = centre
    x0, y0, x1, y1 = doc["emcsim"]["extent"]
    assert doc["crs"]["properties"]["name"].endswith("EPSG::32635")  # UTM 35N: Helsinki
    assert 1000 < x1 - x0 < 1060 and 1000 < y1 - y0 < 1060  # the square kilometre
    ref = _pyrosm_union(doc["emcsim"]["extent"])
    ref_parts = [p for p in shapely.get_parts(ref) if p.geom_type == "Polygon"]
    d = load_district(path)
    area_m2 = sum(p.area for p in d.obstacles) * 100.0  # map units (10 m) squared
    assert len(d.obstacles) == len(ref_parts)
    assert area_m2 == pytest.approx(ref.area, rel=0.01)
    assert sum(len(p.interiors) for p in d.obstacles) == sum(len(p.interiors)
                                                            for p in ref_parts) > 0
    assert doc["properties"]["footprints"] > len(d.obstacles)  # footprints were merged


def test_routes_lie_in_free_space_with_the_clearance(centre: tuple[Path, dict]) -> None:
    path, doc = centre
    x0, y0, x1, y1 = doc["emcsim"]["extent"]
    buildings = shapely.union_all([shapely.geometry.shape(f["geometry"])
                                   for f in doc["features"]
                                   if f["properties"]["role"] == "obstacle"])
    walls = shapely.box(x0, y0, x1, y1)
    lines = [shapely.geometry.shape(f["geometry"]) for f in doc["features"]
             if f["properties"]["role"] == "route"]
    assert len(lines) == 4
    for line in lines:
        assert line.length > 500  # half the box's side at least
        assert line.distance(buildings) >= CLEARANCE_M - 1e-9
        assert walls.contains(line) and line.distance(walls.exterior) >= CLEARANCE_M - 1e-9
    assert [r.name for r in load_district(path).routes] == ["r1", "r2", "r3", "r4"]


def test_routes_drive_on_the_right(centre: tuple[Path, dict]) -> None:
    """A route runs 1.5 m right of a road's centre line: at its midpoint the road's line
    is 1.5 m away, on the left of the direction of travel."""
    _, doc = centre
    line = next(shapely.geometry.shape(f["geometry"]) for f in doc["features"]
                if f["properties"]["role"] == "route")
    mid = line.interpolate(0.5, normalized=True)
    ahead = line.interpolate(line.project(mid) + 0.5)
    tx, ty = ahead.x - mid.x, ahead.y - mid.y
    left = shapely.Point(mid.x - ty / math.hypot(tx, ty) * 1.5,
                         mid.y + tx / math.hypot(tx, ty) * 1.5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        roads = pyrosm.OSM(str(HELSINKI)).get_network(network_type="driving")
    roads = roads.to_crs(epsg=32635)
    assert float(roads.distance(left).min()) < 0.05


def test_sites_are_the_tallest_rooftops(centre: tuple[Path, dict]) -> None:
    _, doc = centre
    sites = [f for f in doc["features"] if f["properties"]["role"] == "site"]
    assert len(sites) == 20 and all(s["properties"]["kind"] == "rooftop" for s in sites)
    heights = [s["properties"].get("height_m", -1.0) for s in sites]
    assert heights == sorted(heights, reverse=True) and heights[0] > 0
    buildings = shapely.union_all([shapely.geometry.shape(f["geometry"])
                                   for f in doc["features"]
                                   if f["properties"]["role"] == "obstacle"])
    assert all(buildings.buffer(0.01).contains(shapely.geometry.shape(s["geometry"]))
               for s in sites)


def test_the_source_and_its_licence_are_recorded(centre: tuple[Path, dict]) -> None:
    _, doc = centre
    props = doc["properties"]
    assert props["license"] == "ODbL-1.0" and "OpenStreetMap contributors" in \
        props["attribution"]
    assert props["source"]["extract"] == "Helsinki.osm.pbf"
    import hashlib

    assert props["source"]["sha256"] == hashlib.sha256(HELSINKI.read_bytes()).hexdigest()
    assert props["source"]["bbox"] == [float(v) for v in CENTRE.split(",")]


def test_the_district_runs_mpc_and_empc(centre: tuple[Path, dict]) -> None:
    path, _ = centre
    sc = Scenario.from_dict({
        "world": {"kind": "file", "source": str(path), "route": "r2", "length_unit": "m"},
        "vehicle": {"speed": 8.0, "wheelbase": 2.7, "radius": 1.0, "max_steer": 0.5},
        "library": {"steer_range": 0.5},
        "cost": {"sight_range": 30.0, "clearance_margin": 2.0},
        "mpc": {"max_ticks": 300, "goal_tolerance": 3.0},
        "network": {"placement": "sites", "n_servers": 4, "coverage_range": 150.0,
                    "latency": 1, "request_model": "anytime"}})
    mpc = run_episode(sc, 0, controller="mpc")
    empc = run_episode(sc, 0, controller="empc")
    for r in (mpc, empc):
        assert r.ticks == 300 and r.reason == "timeout" and r.min_clearance > 0
        assert r.path_length * 10 == pytest.approx(300 * 0.01 * 8.0, rel=0.05)
    assert empc.replies_in_time > 0


def test_the_same_seed_gives_the_same_file(tmp_path: Path, centre: tuple[Path, dict]) -> None:
    _, doc = centre
    _, again = _import(tmp_path)
    assert again == doc
    _, other = _import(tmp_path, "--seed", "1", name="s1.geojson")
    lines = {json.dumps(f["geometry"]) for f in doc["features"]
             if f["properties"]["role"] == "route"}
    assert lines != {json.dumps(f["geometry"]) for f in other["features"]
                     if f["properties"]["role"] == "route"}


def test_chosen_routes_and_roadside_sites(tmp_path: Path) -> None:
    # from the west end of Kaivokatu (by the station) to Unioninkatu
    rc, doc = _import(tmp_path, "--od", "24.9400,60.1705,24.9500,60.1700", "--sites",
                      "roadside", "--site-spacing", "80", "--capacity", "40")
    assert rc == 0
    routes = [f for f in doc["features"] if f["properties"]["role"] == "route"]
    assert len(routes) == 1
    import pyproj

    fwd = pyproj.Transformer.from_crs(4326, 32635, always_xy=True)
    start, end = routes[0]["geometry"]["coordinates"][0], routes[0]["geometry"][
        "coordinates"][-1]
    assert math.dist(start, fwd.transform(24.9400, 60.1705)) < 60
    assert math.dist(end, fwd.transform(24.9500, 60.1700)) < 60
    sites = [f for f in doc["features"] if f["properties"]["role"] == "site"]
    xy = np.array([s["geometry"]["coordinates"] for s in sites])
    assert len(sites) > 20 and all(s["properties"]["capacity"] == 40 for s in sites)
    gaps = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    assert gaps[np.triu_indices(len(xy), 1)].min() >= 0.75 * 80


@pytest.mark.parametrize("argv, names", [
    (["--bbox", NO_ROAD], ["--bbox", "no drivable road"]),
    (["--bbox", NO_BUILDING], ["--bbox", "no building"]),
    (["--bbox", "24.95,60.17,24.94,60.18"], ["--bbox", "W < E"]),
    (["--bbox", "24.90,60.10,25.10,60.30"], ["--bbox", "5120 m"]),
    (["--bbox", "24.94,60.17"], ["--bbox", "4 numbers"]),
    (["--bbox", CENTRE, "--clearance", "-1"], ["--clearance", "0 to 20 m"]),
    (["--bbox", CENTRE, "--map", "3"], ["--map", "not taken"]),
])
def test_bad_boxes_are_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                           argv: list[str], names: list[str]) -> None:
    out = tmp_path / "d.geojson"
    rc = main(["import", "osm", str(HELSINKI), "-o", str(out), *argv])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and not out.exists()
    (line,) = err.strip().splitlines()
    for n in names:
        assert n in line, (n, line)


def test_an_unreadable_extract_is_refused_in_one_line(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    bad = tmp_path / "x.osm.pbf"
    bad.write_bytes(b"not a protobuf " * 64)
    for extract, what in ((bad, "not a readable OpenStreetMap PBF extract"),
                          (tmp_path / "missing.osm.pbf", "cannot read")):
        rc = main(["import", "osm", str(extract), "--bbox", CENTRE, "-o",
                   str(tmp_path / "d.geojson")])
        err = capsys.readouterr().err
        assert rc == 2 and "Traceback" not in err
        (line,) = err.strip().splitlines()
        assert "EXTRACT" in line and what in line, line
    assert not (tmp_path / "d.geojson").exists()


def test_the_road_network_is_kept_for_traffic_demand(centre: tuple[Path, dict]) -> None:
    from emcsim.world.roads import load_roads

    path, doc = centre
    net = load_roads(path)
    assert net.lane_offset * 10 == pytest.approx(1.5)
    assert set(net.route_edges) == {"r1", "r2", "r3", "r4"}
    for name, edges in net.route_edges.items():  # each route is a chain of its roads
        for a, b in zip(edges, edges[1:], strict=False):
            assert net.roads[a].dst == net.roads[b].src, (name, a, b)
