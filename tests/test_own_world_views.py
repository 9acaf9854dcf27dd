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
from emcsim.plots.animate import animate_episode, fleet_layout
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


@pytest.mark.filterwarnings("ignore:Animation was deleted")
def test_the_drawn_servers_are_the_named_sites_in_map_units() -> None:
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
    assert "coverage 80 m" in head and "map " not in head
