"""A car arrives at its destination at the end of its route (issue 23's looping routes):
a route that passes near its own destination earlier drives on."""

from __future__ import annotations

import json
from pathlib import Path

from emcsim import load_scenario, run_episode

#: A district in map units: the route goes north past its own destination (0.04 east of the
#: way up, within the 0.05 tolerance), around a block and back to it from the east.
LOOP = {"type": "FeatureCollection", "emcsim": {"unit": "map", "extent": [0, 0, 3, 2.2]},
        "features": [{"type": "Feature", "properties": {"role": "route", "route": "loop"},
                      "geometry": {"type": "LineString", "coordinates": [
                          [1.0, 0.3], [1.0, 1.7], [2.2, 1.7], [2.2, 1.0], [1.04, 1.0]]}}]}


def test_a_route_that_passes_its_destination_early_drives_on(tmp_path: Path) -> None:
    (tmp_path / "loop.geojson").write_text(json.dumps(LOOP))
    (tmp_path / "loop.toml").write_text('[world]\nkind = "file"\nsource = "loop.geojson"\n'
                                        "[mpc]\nmax_ticks = 3000\ngoal_tolerance = 0.05\n")
    sc = load_scenario(tmp_path / "loop.toml")
    for controller in ("mpc", "empc"):
        r = run_episode(sc, 0, controller=controller)
        # the whole route is 4.22 map units; passing the destination is 0.7 into it
        assert r.reason == "reached" and r.path_length > 3.8, (controller, r.path_length)
