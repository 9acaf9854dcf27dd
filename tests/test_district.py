"""District files (GeoJSON) and the city-grid generator: parsing, validation, units."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
import shapely

from emcsim.config import ConfigError
from emcsim.world.citygrid import city_grid
from emcsim.world.district import load_district, parse_district


def _doc(**meta) -> dict:
    square = [[[20, 20], [40, 20], [40, 40], [20, 40], [20, 20]]]
    holed = [[[60, 60], [90, 60], [90, 90], [60, 90], [60, 60]],
             [[70, 70], [80, 70], [80, 80], [70, 80], [70, 70]]]
    feats = [
        {"type": "Feature", "properties": {"role": "obstacle"},
         "geometry": {"type": "Polygon", "coordinates": square}},
        {"type": "Feature", "properties": {"role": "obstacle"},
         "geometry": {"type": "MultiPolygon", "coordinates": [holed]}},
        {"type": "Feature", "properties": {"role": "start", "route": "r1", "heading": 0.5},
         "geometry": {"type": "Point", "coordinates": [5, 5]}},
        {"type": "Feature", "properties": {"role": "goal", "route": "r1"},
         "geometry": {"type": "Point", "coordinates": [95, 95]}},
        {"type": "Feature", "properties": {"role": "route", "route": "r2"},
         "geometry": {"type": "LineString", "coordinates": [[5, 95], [50, 50], [95, 5]]}},
        {"type": "Feature", "properties": {"role": "site", "name": "roof", "capacity": 40},
         "geometry": {"type": "Point", "coordinates": [50, 10]}},
        {"type": "Feature", "properties": {"role": "site"},
         "geometry": {"type": "Point", "coordinates": [10, 50]}},
    ]
    return {"type": "FeatureCollection",
            "emcsim": {"unit": "m", "extent": [0, 0, 100, 100], **meta}, "features": feats}


def test_a_valid_district_parses_with_holes_routes_and_sites(tmp_path: Path) -> None:
    p = tmp_path / "d.geojson"
    p.write_text(json.dumps(_doc()))
    d = load_district(p)
    assert d.extent == (0, 0, 10, 10) and len(d.obstacles) == 2  # 100 m = 10 map units
    assert len(d.obstacles[1].interiors) == 1  # the hole survives
    r1, r2 = d.routes
    assert (r1.name, r1.start, r1.goal, r1.heading, r1.line) == ("r1", (0.5, 0.5),
                                                                 (9.5, 9.5), 0.5, None)
    assert r2.start == (0.5, 9.5) and r2.goal == (9.5, 0.5) and len(r2.line) == 3
    assert [(s.name, s.capacity) for s in d.sites] == [("roof", 40), ("site1", None)]
    assert len(d.digest) == 64
    again = parse_district(d.to_geojson(), "again")  # round trip
    assert [o.equals(p2) for o, p2 in zip(d.obstacles, again.obstacles, strict=True)] == \
        [True, True]
    assert again.routes == d.routes and again.sites == d.sites


def test_units_and_the_frame_convert_to_map_units() -> None:
    doc = _doc()
    doc["emcsim"]["unit"] = "km"
    d = parse_district(doc)
    assert d.extent == (0, 0, 10_000, 10_000)  # 100 km
    assert d.routes[0].start == (500, 500)
    assert d.obstacles[0].area == pytest.approx(4e6)
    shifted = _doc()
    shifted["emcsim"]["extent"] = [-50, 0, 100, 100]  # the origin moves to the corner
    assert parse_district(shifted).routes[0].start == (5.5, 0.5)
    mapunits = _doc()
    mapunits["emcsim"]["unit"] = "map"
    m = parse_district(mapunits)
    assert m.routes[0].start == (5.0, 5.0) and m.obstacles[0].bounds == (20, 20, 40, 40)


def _mutate(fn):
    doc = copy.deepcopy(_doc())
    fn(doc)
    return doc


BOWTIE = [[[20, 20], [40, 40], [40, 20], [20, 40], [20, 20]]]
BAD = {
    "not a collection": (lambda d: d.update(type="Feature"), "FeatureCollection"),
    "no emcsim member": (lambda d: d.pop("emcsim"), "'emcsim' is missing"),
    "unknown unit": (lambda d: d["emcsim"].update(unit="furlong"), "emcsim.unit"),
    "bad extent": (lambda d: d["emcsim"].update(extent=[0, 0, -1, 5]), "emcsim.extent"),
    "features not a list": (lambda d: d.update(features={}), "features"),
    "not a feature": (lambda d: d["features"].append([1, 2]), "not a GeoJSON Feature"),
    "unknown role": (lambda d: d["features"][0]["properties"].update(role="tree"),
                     "properties.role 'tree'"),
    "self-intersecting polygon": (
        lambda d: d["features"][0]["geometry"].update(coordinates=BOWTIE), "not valid"),
    "obstacle outside the extent": (
        lambda d: d["features"][0]["geometry"].update(
            coordinates=[[[90, 90], [120, 90], [120, 120], [90, 120], [90, 90]]]),
        "leaves emcsim.extent"),
    "obstacle is a point": (lambda d: d["features"][0].update(
        geometry={"type": "Point", "coordinates": [1, 1]}), "Polygon or MultiPolygon"),
    "start inside an obstacle": (lambda d: d["features"][2]["geometry"].update(
        coordinates=[30, 30]), "inside an obstacle"),
    "start outside the extent": (lambda d: d["features"][2]["geometry"].update(
        coordinates=[-5, 30]), "outside emcsim.extent"),
    "goal missing": (lambda d: d["features"].pop(3), "has no goal"),
    "two starts": (lambda d: d["features"].append(copy.deepcopy(d["features"][2])),
                   "a second start"),
    "route crosses a building": (lambda d: d["features"][4]["geometry"].update(
        coordinates=[[5, 95], [30, 30], [95, 5]]), "crosses an obstacle"),
    "route is a point": (lambda d: d["features"][4].update(
        geometry={"type": "Point", "coordinates": [1, 1]}), "LineString"),
    "duplicate site names": (lambda d: d["features"][6]["properties"].update(name="roof"),
                             "unique name"),
    "bad capacity": (lambda d: d["features"][5]["properties"].update(capacity=-3),
                     "properties.capacity"),
    "bad heading": (lambda d: d["features"][2]["properties"].update(heading="north"),
                    "properties.heading"),
    "no route at all": (lambda d: d.update(features=d["features"][:2]), "no route"),
    "malformed geometry": (lambda d: d["features"][0].update(geometry={"type": "Polygon"}),
                           "malformed"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_districts_are_refused_with_one_line(case: str) -> None:
    fn, needle = BAD[case]
    with pytest.raises(ConfigError) as exc:
        parse_district(_mutate(fn), "d.geojson")
    msg = str(exc.value)
    assert needle in msg and "\n" not in msg and msg.startswith("d.geojson")


def test_unreadable_files_are_refused(tmp_path: Path) -> None:
    bad = tmp_path / "x.geojson"
    bad.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ConfigError, match="not a GeoJSON file"):
        load_district(bad)
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match="not a GeoJSON file"):
        load_district(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_district(tmp_path / "missing.geojson")


def test_city_grid_is_deterministic_valid_and_polygonal() -> None:
    a, b = city_grid(seed=3), city_grid(seed=3)
    assert [p.wkb for p in a.obstacles] == [p.wkb for p in b.obstacles]
    assert [p.wkb for p in city_grid(seed=4).obstacles] != [p.wkb for p in a.obstacles]
    assert all(p.is_valid and p.area > 0 for p in a.obstacles)
    assert any(len(p.exterior.coords) > 5 for p in a.obstacles)  # some L-shapes
    box = shapely.box(*a.extent)
    assert all(box.contains(p) for p in a.obstacles)
    streets = box.difference(a.geometry)
    for r in a.routes:  # start and goal lie on the streets, and the streets connect them
        assert streets.contains(shapely.Point(r.start))
        assert streets.contains(shapely.Point(r.goal))
    assert streets.geom_type == "Polygon"  # one connected street network
    assert len(a.sites) == 25 and len({s.name for s in a.sites}) == 25
    again = parse_district(a.to_geojson(), "grid")
    assert len(again.obstacles) == len(a.obstacles)


@pytest.mark.parametrize("kw, name", [({"blocks_x": 0}, "world.blocks_x"),
                                      ({"street_width": 0.1}, "world.street_width"),
                                      ({"irregularity": 2}, "world.irregularity")])
def test_city_grid_refuses_bad_parameters(kw, name) -> None:
    with pytest.raises(ConfigError, match=name):
        city_grid(**kw)
