"""Traffic demand from SUMO route files (issue 23, item 2): a district's road network, route
files read with sumolib and mapped onto it, and ``emcsim import sumo-demand`` (SUMO's
netconvert, randomTrips and duarouter from the eclipse-sumo wheel).

The district is ``scenarios/helsinki_kluuvi.geojson`` (``emcsim import osm`` of the
Helsinki extract, docs/howto-real-place.md); its road ids and route edges are read from the
file itself here, with json, independently of :mod:`emcsim.world.roads`.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest
import shapely

from emcsim.cli import main
from emcsim.config import ConfigError
from emcsim.world.district import load_district
from emcsim.world.roads import load_roads, read_demand

ROOT = Path(__file__).resolve().parents[1]
KLUUVI = ROOT / "scenarios" / "helsinki_kluuvi.geojson"


@pytest.fixture(scope="module")
def doc() -> dict:
    return json.loads(KLUUVI.read_text())


def _route_edges(doc: dict, name: str) -> list[str]:
    return next(f["properties"]["edges"] for f in doc["features"]
                if f["properties"]["role"] == "route" and f["properties"]["route"] == name)


def _write(tmp: Path, body: str, name: str = "d.rou.xml") -> Path:
    p = tmp / name
    p.write_text(f'<?xml version="1.0"?>\n<routes>\n{body}\n</routes>\n')
    return p


def test_three_vehicles_give_three_cars_with_their_departs_and_routes(
        tmp_path: Path, doc: dict) -> None:
    r1, r2 = _route_edges(doc, "r1"), _route_edges(doc, "r2")
    mine = r1[:4]
    p = _write(tmp_path, f'  <route id="main" edges="{" ".join(r1)}"/>\n'
                         f'  <vehicle id="bus" depart="0.0" route="main"/>\n'
                         f'  <vehicle id="taxi" depart="7.25"><route edges="{" ".join(r2)}"/>'
                         '</vehicle>\n'
                         f'  <vehicle id="van" depart="3"><route edges="{" ".join(mine)}"/>'
                         '</vehicle>')
    cars = read_demand(p, load_roads(KLUUVI))
    assert [(c.vehicle, c.depart_s) for c in cars] == [("bus", 0.0), ("van", 3.0),
                                                       ("taxi", 7.25)]
    assert [list(c.edges) for c in cars] == [r1, mine, r2]
    assert [c.route for c in cars] == ["r1", "", "r2"]
    # the line of r1's edges is the district's own r1 (cm rounding of the file aside)
    want = shapely.LineString(load_district(KLUUVI).route("r1").line)
    got = shapely.LineString(cars[0].line)
    assert shapely.hausdorff_distance(got, want) * 10 < 0.05  # metres
    # and runs 1.5 m right of the roads' centre lines
    roads = {f["properties"]["id"]: f for f in doc["features"]
             if f["properties"]["role"] == "road"}
    x0, y0 = doc["emcsim"]["extent"][:2]
    centre = shapely.LineString([((x - x0) / 10, (y - y0) / 10)
                                 for e in mine for x, y in roads[e]["geometry"]["coordinates"]])
    assert shapely.LineString(cars[1].line).hausdorff_distance(centre) * 10 == \
        pytest.approx(1.5, abs=0.05)


def test_a_flow_departs_evenly(tmp_path: Path, doc: dict) -> None:
    e = " ".join(_route_edges(doc, "r3"))
    p = _write(tmp_path, f'  <flow id="f" begin="10" end="30" period="5"><route edges="{e}"/>'
                         '</flow>\n  <flow id="g" begin="0" vehsPerHour="360" number="2">'
                         f'<route edges="{e}"/></flow>')
    cars = read_demand(p, load_roads(KLUUVI))
    assert [(c.vehicle, c.depart_s) for c in cars] == [
        ("g.0", 0.0), ("f.0", 10.0), ("g.1", 10.0), ("f.1", 15.0), ("f.2", 20.0),
        ("f.3", 25.0)]  # equal departs in the file's order
    assert {c.route for c in cars} == {"r3"}


@pytest.mark.parametrize("body, names", [
    ('<vehicle id="v7" depart="0"><route edges="e0 nosuch"/></vehicle>',
     ["vehicle 'v7'", "edge 'nosuch'", "not a road"]),
    ('<vehicle id="v8" depart="0"><route edges="e0 e0"/></vehicle>',
     ["vehicle 'v8'", "does not start where 'e0' ends"]),
    ('<vehicle id="v9" depart="-2"><route edges="e0"/></vehicle>',
     ["vehicle 'v9'", "depart '-2'", ">= 0"]),
    ('<vehicle id="v10" depart="triggered"><route edges="e0"/></vehicle>',
     ["vehicle 'v10'", "'triggered'"]),
    ('<trip id="t1" depart="0" from="e0" to="e3"/>', ["trip 't1'", "duarouter"]),
    ('<flow id="f1" begin="0" end="9" probability="0.2"><route edges="e0"/></flow>',
     ["flow 'f1'", "at random"]),
    ('<vehicle id="v11" depart="0" route="later"/>', ["vehicle 'v11'", "'later'"]),
    ('<vehicle id="a" depart="0"><route edges="e0"/></vehicle>'
     '<vehicle id="a" depart="1"><route edges="e0"/></vehicle>', ["'a'", "twice"]),
    ('<vehicle id="v12" depart="0"><route edges="e0"/>', ["not a SUMO route file"]),
])
def test_malformed_demand_is_refused_in_one_line(tmp_path: Path, body: str,
                                                 names: list[str]) -> None:
    p = _write(tmp_path, body)
    with pytest.raises(ConfigError) as exc:
        read_demand(p, load_roads(KLUUVI))
    msg = str(exc.value)
    assert "\n" not in msg
    for n in names:
        assert n in msg, (n, msg)


def test_a_district_without_roads_is_refused() -> None:
    with pytest.raises(ConfigError, match="no road network"):
        load_roads(ROOT / "scenarios" / "district_example.geojson")


def test_sumo_demand_makes_a_file_that_maps_onto_the_district(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    here = tmp_path / "cwd"
    here.mkdir()
    monkeypatch.chdir(here)  # SUMO's tools write files of their own: never here
    out = tmp_path / "flow.rou.xml"
    argv = ["import", "sumo-demand", str(KLUUVI), "-o", str(out), "--flow-per-min", "10",
            "--duration", "60", "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    cars = read_demand(out, load_roads(KLUUVI))
    assert summary["trips"] == 10 and len(cars) == summary["vehicles"] == 10 - \
        summary["dropped"]
    departs = [c.depart_s for c in cars]  # one every 6 s (dropped ones leave a gap)
    assert departs == sorted(departs) and set(departs) <= {6.0 * k for k in range(10)}
    x = {(c.edges[0], c.edges[-1]) for c in cars}
    assert len(x) > 5  # randomTrips drew different origins and destinations
    first = out.read_text()
    assert main(argv) == 0 and out.read_text() == first  # seeded: the same file
    capsys.readouterr()
    assert main([*argv[:-1], "--seed", "1"]) == 0 and out.read_text() != first
    for c in cars:  # randomTrips kept its first and last roads apart (--min-distance)
        assert math.dist(c.line[0], c.line[-1]) * 10 > 50
    assert list(here.iterdir()) == []


def test_without_sumo_the_command_says_how_to_install(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "sumo", None)  # import sumo raises ImportError
    rc = main(["import", "sumo-demand", str(KLUUVI), "-o", str(tmp_path / "x.rou.xml"),
               "--flow-per-min", "5", "--duration", "30"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err
    (line,) = err.strip().splitlines()
    assert "pip install 'emcsim[sumo]'" in line and not (tmp_path / "x.rou.xml").exists()


# -- traffic.source: the route file's vehicles are the episode's cars --------------------

def _flow_scenario(tmp: Path, body: str) -> Path:
    (tmp / "kluuvi.geojson").write_bytes(KLUUVI.read_bytes())
    _write(tmp, body, "cars.rou.xml")
    p = tmp / "flow.toml"
    p.write_text('[world]\nkind = "file"\nsource = "kluuvi.geojson"\nlength_unit = "m"\n'
                 '[reference]\ninflation = 1.0\nspacing = 0.2\n'
                 '[vehicle]\nspeed = 8.0\nwheelbase = 2.7\nradius = 1.0\nmax_steer = 0.5\n'
                 '[library]\nsteer_range = 0.5\n[cost]\nsight_range = 30.0\n'
                 'clearance_margin = 2.0\n[mpc]\nmax_ticks = 120\ngoal_tolerance = 3.0\n'
                 '[network]\nn_servers = 0\nrequest_model = "anytime"\n'
                 '[traffic]\nsource = "cars.rou.xml"\n')
    return p


def test_a_route_file_of_three_vehicles_drives_three_cars(tmp_path: Path, doc: dict) -> None:
    from emcsim import load_scenario, run_episode

    r1, r2 = _route_edges(doc, "r1"), _route_edges(doc, "r2")
    sc = load_scenario(_flow_scenario(tmp_path, (
        f'  <vehicle id="bus" depart="10.0"><route edges="{" ".join(r1)}"/></vehicle>\n'
        f'  <vehicle id="van" depart="13.0"><route edges="{" ".join(r1[:5])}"/></vehicle>\n'
        f'  <vehicle id="taxi" depart="17.25"><route edges="{" ".join(r2)}"/></vehicle>')))
    assert sc.traffic.source == str(tmp_path / "cars.rou.xml")
    mpc = run_episode(sc, 0, controller="mpc")
    empc = run_episode(sc, 0, controller="empc")  # no servers: every car is MPC's
    for r in (mpc, empc):
        assert [c.route for c in r.cars] == ["r1", "vehicle:van", "r2"]
        assert [c.entry_s for c in r.cars] == [0.0, 3.0, 7.25]  # less the first depart
        assert r.fleet_cars == 3
    assert [c.cost_to_go for c in mpc.cars] == [c.cost_to_go for c in empc.cars]
    roads = load_roads(KLUUVI)
    van = read_demand(tmp_path / "cars.rou.xml", roads)[1]
    assert (mpc.cars[1].origin_x, mpc.cars[1].origin_y) == pytest.approx(van.line[0])
    assert (mpc.cars[1].destination_x, mpc.cars[1].destination_y) == pytest.approx(
        van.line[-1])


def test_a_bad_route_file_is_refused_by_run_in_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sc = _flow_scenario(tmp_path, '<vehicle id="v7" depart="0"><route edges="e0 nosuch"/>'
                                  '</vehicle>')
    rc = main(["run", str(sc), "--episodes", "1", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err
    (line,) = err.strip().splitlines()
    assert "vehicle 'v7'" in line and "edge 'nosuch'" in line


def test_the_tagged_car_drives_its_own_pair_under_both_controllers() -> None:
    """traffic.od = 'random' on a seeded map: standard MPC drives car 0 on its own pair (as
    E-MPC does), so with no server the two give car 0 the same episode."""
    from emcsim import Scenario, run_episode

    sc = Scenario().with_overrides({"traffic.cars": 2, "traffic.od": "random",
                                    "mpc.max_ticks": 60, "network.n_servers": 0})
    mpc = run_episode(sc, 3, controller="mpc", trace=True)
    empc = run_episode(sc, 3, controller="empc", trace=True)
    c = mpc.cars[0]
    assert tuple(mpc.trace.poses[0][:2]) == pytest.approx((c.origin_x, c.origin_y))
    assert mpc.cost_to_go == empc.cost_to_go and mpc.ticks == empc.ticks
