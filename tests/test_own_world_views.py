"""Own worlds in the views and the messages: ``emcsim animate`` and ``emcsim map`` on a
site-placed district draw the servers the simulation placed, in map units over the
district's extent; a district's planning error speaks the units the scenario was written in."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import shapely
import simpy

from emcsim.cli import main
from emcsim.config import METRES_PER_MAP_UNIT, load_scenario
from emcsim.network.layout import fleet_for
from emcsim.plots.animate import animate_episode, fleet_layout, save_animation
from emcsim.plots.mapview import GIDS
from emcsim.sim.episode import run_episode
from emcsim.world.world import world_for

ROOT = Path(__file__).resolve().parents[1]
DISTRICT = ROOT / "scenarios" / "district.toml"
FAST = ["--set", "mpc.max_ticks=30"]


def _file_sites() -> dict[str, tuple[float, float]]:
    """The example district's sites as written in the file (metres), read with json."""
    doc = json.loads((ROOT / "scenarios" / "district_example.geojson").read_text())
    assert doc["emcsim"]["unit"] == "m"
    return {f["properties"]["name"]: tuple(f["geometry"]["coordinates"])
            for f in doc["features"] if f["properties"]["role"] == "site"}


def _drawn_servers(fig) -> np.ndarray:
    ax = fig.axes[0]
    got = [c for c in ax.collections if c.get_gid() == GIDS["servers"]]
    assert len(got) == 1
    return np.asarray(got[0].get_offsets(), dtype=np.float64)


@pytest.mark.parametrize("cmd", ["animate", "map"])
def test_animate_and_map_run_on_the_site_placed_district(tmp_path: Path, cmd: str,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    out = tmp_path / ("a.gif" if cmd == "animate" else "m.png")
    argv = ([cmd, str(DISTRICT), "--every", "15"] if cmd == "animate"
            else [cmd, "--scenario", str(DISTRICT)]) + FAST + ["-o", str(out)]
    rc = main(argv)
    _, err = capsys.readouterr()
    assert rc == 0, err
    assert out.stat().st_size > 0


def test_the_drawn_servers_are_the_named_sites_in_map_units(tmp_path: Path) -> None:
    # an explicit list: which sites, and where, is known from the file alone
    names = ["street-2-1", "corner-0-3", "corner-4-0"]
    sc = load_scenario(DISTRICT).with_overrides({"network.sites": names,
                                                 "network.n_servers": 3,
                                                 "mpc.max_ticks": 10})
    w = world_for(sc)
    lay = fleet_layout(sc, w, sc.seed)
    sites = _file_sites()
    want = np.array([sites[n] for n in names]) / METRES_PER_MAP_UNIT
    r = run_episode(sc, sc.seed, controller="empc", trace=True)
    fig = animate_episode(w, r.trace, servers=lay["positions"],
                          coverage_range=lay["coverage_range"], reach_fn=lay["reach_fn"],
                          capacities=lay["capacities"], regions=lay["regions"])
    np.testing.assert_allclose(_drawn_servers(fig._fig), want, rtol=0, atol=1e-12)
    save_animation(fig, tmp_path / "a.gif")  # it renders
    assert lay["names"] == tuple(names)
    # the Voronoi cells tile the district's extent (22 x 16.8 map units), not the unit square
    area = sum(c.area for c in lay["regions"])
    assert area == pytest.approx(220.0 * 168.0 / METRES_PER_MAP_UNIT**2, rel=1e-9)
    for c, p in zip(lay["regions"], want, strict=True):
        assert c.contains(shapely.Point(p))


def test_the_drawn_servers_are_the_simulations_ranked_sites() -> None:
    sc = load_scenario(DISTRICT).with_overrides({"mpc.max_ticks": 10})
    w = world_for(sc)
    lay = fleet_layout(sc, w, sc.seed)
    # the fleet the episode builds (engine frame) brought back to map units
    fleet = fleet_for(simpy.Environment(), sc, w, sc.seed)
    np.testing.assert_allclose(lay["positions"], np.asarray(fleet.positions) / w.frame.scale,
                               rtol=1e-12, atol=1e-12)
    sites = _file_sites()
    want = np.array([sites[n] for n in lay["names"]]) / METRES_PER_MAP_UNIT
    np.testing.assert_allclose(lay["positions"], want, rtol=0, atol=1e-12)
    assert len(lay["names"]) == sc.network.n_servers
    # reach at a map-unit point: within 80 m of the site, by plain distance at least
    x, y = want[0]
    assert 0 in lay["reach_fn"](float(x), float(y))


def test_the_title_names_the_file_route_and_range_as_written() -> None:
    from emcsim.plots.animate import scenario_title

    head = scenario_title(load_scenario(DISTRICT))
    assert head.startswith("district_example.geojson, route 'east', ")
    assert "coverage 80\u00a0m" in head and "map " not in head  # no line break in 80 m


def _closed_gap(tmp_path: Path, inflation: float) -> Path:
    """A 40 m x 40 m district whose one building leaves a 3 m gap below the top wall."""
    ring = [[10, 0], [20, 0], [20, 37], [10, 37], [10, 0]]
    doc = {"type": "FeatureCollection", "emcsim": {"unit": "m", "extent": [0, 0, 40, 40]},
           "features": [
               {"type": "Feature", "properties": {"role": "obstacle"},
                "geometry": {"type": "Polygon", "coordinates": [ring]}},
               {"type": "Feature", "properties": {"role": "start", "route": "east"},
                "geometry": {"type": "Point", "coordinates": [5, 5]}},
               {"type": "Feature", "properties": {"role": "goal", "route": "east"},
                "geometry": {"type": "Point", "coordinates": [35, 5]}}]}
    (tmp_path / "gap.geojson").write_text(json.dumps(doc))
    p = tmp_path / "s.toml"
    p.write_text('[world]\nkind = "file"\nsource = "gap.geojson"\nlength_unit = "m"\n'
                 f'[reference]\niterations = 500\nstep = 2.0\nrewire_radius = 6.0\n'
                 f'inflation = {inflation}\n[mpc]\nmax_ticks = 5\n')
    return p


def _refused(scenario: Path, capsys: pytest.CaptureFixture[str]) -> str:
    """The one line ``emcsim run`` refuses the scenario with (exit 2, no traceback)."""
    rc = main(["run", str(scenario), "--episodes", "1"])
    _, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_a_district_planning_error_speaks_metres(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    # 2 x 1.6 m > the 3 m gap: no way through (in map units: 0.16, start (0.5, 0.5))
    line = _refused(_closed_gap(tmp_path, 1.6), capsys)
    assert _refused(_closed_gap(tmp_path, 1.6), capsys) == line  # the failure, from disk
    for w in ["reference.inflation: 1.6 m leaves no collision-free path", "(5, 5) m",
              "(35, 5) m", "route 'east' in gap.geojson", "allowed: a smaller inflation"]:
        assert w in line, (w, line)
    for engine in ("0.16", "(0.5, 0.5)", "map 0", "world.map_id", "another map"):
        assert engine not in line, (engine, line)


def test_a_start_within_the_inflation_is_named_in_metres(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    p = _closed_gap(tmp_path, 1.5)
    doc = json.loads((tmp_path / "gap.geojson").read_text())
    doc["features"][1]["geometry"]["coordinates"] = [5, 1]  # 1 m from the bottom wall
    (tmp_path / "gap.geojson").write_text(json.dumps(doc))
    err = _refused(p, capsys)
    assert "reference.inflation: 1.5 m puts the start (5, 1) m of route 'east' in " \
        "gap.geojson within the inflation of a wall" in err, err


def test_a_gap_wider_than_twice_the_inflation_plans(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    # the control: 2 x 1 m < 3 m, so the same file plans (the refusal above is the gap's)
    rc = main(["run", str(_closed_gap(tmp_path, 1.0)), "--episodes", "1", "-q"])
    _, err = capsys.readouterr()
    assert rc == 0, err


def test_the_planning_error_survives_a_process_pool() -> None:
    import pickle

    from emcsim.world.reference import NoReferencePathError, Wording

    e = NoReferencePathError("disconnected", {"map_id": 3, "inflation": 0.16,
                                              "start": (0.5, 0.5), "goal": (3.5, 0.5)})
    e = e.worded(Wording(10.0, " m", "route 'east' in gap.geojson", seeded=False))
    back = pickle.loads(pickle.dumps(e))
    assert str(back) == str(e) and "1.6 m" in str(back)
    assert isinstance(back, RuntimeError) and isinstance(back, ValueError)


def test_a_district_too_large_is_refused_in_metres(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    # 6 km across, written in km: the 2048-cell raster holds at most 512 map units (5120 m)
    doc = {"type": "FeatureCollection", "emcsim": {"unit": "km", "extent": [0, 0, 6, 1]},
           "features": [
               {"type": "Feature", "properties": {"role": "start"},
                "geometry": {"type": "Point", "coordinates": [0.5, 0.5]}},
               {"type": "Feature", "properties": {"role": "goal"},
                "geometry": {"type": "Point", "coordinates": [5.5, 0.5]}}]}
    (tmp_path / "big.geojson").write_text(json.dumps(doc))
    p = tmp_path / "s.toml"
    p.write_text('[world]\nkind = "file"\nsource = "big.geojson"\nlength_unit = "m"\n')
    err = _refused(p, capsys)
    assert "world.source: big.geojson is 6000 m across; allowed: at most 5120 m" in err, err
