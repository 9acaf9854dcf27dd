"""``emcsim import sumo-demand``: a SUMO route file for a district, made by SUMO itself.

:func:`make_demand` writes the district's road network (:mod:`emcsim.world.roads`) as SUMO
plain nodes and edges (metres, the district's frame, one lane a direction, 50 km/h), builds
a network with ``netconvert`` (no turnarounds), draws trips with SUMO's ``randomTrips.py``
(a departure every ``60 / flow_per_min`` s over ``duration_s``, seeded, start and end
edges at least ``min_distance_m`` apart) and routes them with ``duarouter`` (fastest routes
in the empty network). The routes use the district's own road ids, so
:func:`~emcsim.world.roads.read_demand` maps them back; a vehicle whose lane line would
cross a building or leave the extent is dropped and counted. SUMO comes from the
``eclipse-sumo`` wheel (``pip install 'emcsim[sumo]'``); without it the command says so.
"""

from __future__ import annotations

import math
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from emcsim.validation import ConfigError
from emcsim.world.district import METRES_PER_MAP_UNIT
from emcsim.world.roads import RoadNetwork, load_roads

__all__ = ["SPEED_MPS", "make_demand", "sumo_home"]

#: The speed limit the network's edges get, m/s (50 km/h): routing is by travel time.
SPEED_MPS = 13.89
_INSTALL = "pip install 'emcsim[sumo]' (the eclipse-sumo wheel: netconvert, duarouter, " \
           "randomTrips)"


def sumo_home() -> Path:
    """SUMO's folder (``SUMO_HOME``) of the installed eclipse-sumo wheel."""
    try:
        import sumo
    except ImportError:
        raise ConfigError(f"emcsim import sumo-demand needs SUMO: {_INSTALL}") from None
    home = Path(sumo.__file__).parent
    if not (home / "tools" / "randomTrips.py").exists():
        raise ConfigError(f"emcsim import sumo-demand: the SUMO at {home} has no "
                          f"tools/randomTrips.py; {_INSTALL}")
    return home


def _tool(home: Path, name: str) -> str:
    for p in (home / "bin" / name, Path(sys.executable).parent / name):
        if p.exists():
            return str(p)
    raise ConfigError(f"emcsim import sumo-demand: SUMO's {name} is missing; {_INSTALL}")


def _run(cmd: list[str], what: str, folder: Path) -> None:
    """Run a SUMO tool in ``folder`` (randomTrips writes files of its own there)."""
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False,
                          cwd=folder)
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()
        last = tail[-1][:160] if tail else f"exit {proc.returncode}"
        raise ConfigError(f"emcsim import sumo-demand: {what} failed ({last})")


def _plain_network(net: RoadNetwork, folder: Path) -> tuple[Path, Path]:
    """The roads as SUMO plain XML: nodes and edges in metres."""
    k = METRES_PER_MAP_UNIT
    nodes: dict[str, tuple[float, float]] = {}
    edges = ET.Element("edges")
    for r in net.roads.values():
        nodes.setdefault(r.src, r.line[0])
        nodes.setdefault(r.dst, r.line[-1])
        ET.SubElement(edges, "edge", id=r.id, attrib={
            "from": r.src, "to": r.dst, "numLanes": "1", "speed": f"{SPEED_MPS}",
            "shape": " ".join(f"{x * k:.2f},{y * k:.2f}" for x, y in r.line)})
    root = ET.Element("nodes")
    for nid, (x, y) in sorted(nodes.items()):
        ET.SubElement(root, "node", id=nid, x=f"{x * k:.2f}", y=f"{y * k:.2f}")
    n, e = folder / "district.nod.xml", folder / "district.edg.xml"
    ET.ElementTree(root).write(n, encoding="utf-8", xml_declaration=True)
    ET.ElementTree(edges).write(e, encoding="utf-8", xml_declaration=True)
    return n, e


def make_demand(district: str | Path, *, flow_per_min: float, duration_s: float,
                seed: int = 0, min_distance_m: float = 100.0) -> tuple[str, dict[str, Any]]:
    """A SUMO route file (its text) of a flow on a district's roads, and a summary.

    Returns
    -------
    text : str
        The ``.rou.xml``: one ``vehicle`` per kept trip, with its ``route`` of road ids.
    summary : dict
        ``trips`` (drawn by randomTrips), ``vehicles`` (kept), ``dropped`` (lane line
        through a building or out of the extent), ``period_s``, ``roads``.

    Raises
    ------
    ConfigError
        SUMO missing, a district without roads, bad arguments, a SUMO tool failing, or no
        vehicle kept.
    """
    if not (math.isfinite(flow_per_min) and 0 < flow_per_min <= 6000):
        raise ConfigError(f"--flow-per-min: {flow_per_min:g} is out of range; allowed: "
                          "above 0 and at most 6000 cars per minute")
    if not (math.isfinite(duration_s) and 0 < duration_s <= 86400):
        raise ConfigError(f"--duration: {duration_s:g} is out of range; allowed: above 0 s "
                          "and at most a day")
    if not (math.isfinite(min_distance_m) and min_distance_m >= 0):
        raise ConfigError(f"--min-distance: {min_distance_m:g} is not allowed; allowed: a "
                          "distance >= 0 m")
    if seed < 0:
        raise ConfigError(f"--seed: {seed} is negative; allowed: an integer >= 0")
    home = sumo_home()
    net = load_roads(district)
    period = 60.0 / flow_per_min
    with tempfile.TemporaryDirectory(prefix="emcsim-sumo-") as tmp:
        folder = Path(tmp)
        nod, edg = _plain_network(net, folder)
        netfile, trips, routes = (folder / "district.net.xml", folder / "trips.xml",
                                  folder / "routes.rou.xml")
        _run([_tool(home, "netconvert"), "--node-files", str(nod), "--edge-files", str(edg),
              "--no-turnarounds", "true", "--output-file", str(netfile), "--no-warnings"],
             "netconvert", folder)
        _run([sys.executable, str(home / "tools" / "randomTrips.py"), "-n", str(netfile),
              "-o", str(trips), "--begin", "0", "--end", f"{duration_s:g}", "--period",
              f"{period:.6g}", "--seed", str(seed), "--min-distance", f"{min_distance_m:g}"],
             "randomTrips.py", folder)
        _run([_tool(home, "duarouter"), "-n", str(netfile), "--route-files", str(trips),
              "-o", str(routes), "--seed", str(seed), "--no-step-log", "true",
              "--no-warnings", "true", "--ignore-errors", "true"], "duarouter", folder)
        tree = ET.parse(routes)
        n_trips = len(ET.parse(trips).getroot().findall("trip"))
    out = ET.Element("routes")
    kept = dropped = 0
    for v in tree.getroot().findall("vehicle"):
        r = v.find("route")
        edges = tuple((r.get("edges") or "").split()) if r is not None else ()
        try:
            net.line(edges, f"vehicle {v.get('id')!r}")
        except ConfigError:
            dropped += 1
            continue
        car = ET.SubElement(out, "vehicle", id=f"v{kept}", depart=v.get("depart", "0"))
        ET.SubElement(car, "route", edges=" ".join(edges))
        kept += 1
    if not kept:
        raise ConfigError(f"emcsim import sumo-demand: none of the {n_trips} trips drawn has "
                          "a lane line clear of the buildings; allowed: a district whose "
                          "roads keep the car's clearance (emcsim import osm)")
    ET.indent(out)
    text = ("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<!-- emcsim import sumo-demand: "
            f"{flow_per_min:g} cars/min over {duration_s:g} s, seed {seed}; SUMO's "
            "randomTrips and duarouter on the district's roads -->\n"
            + ET.tostring(out, encoding="unicode") + "\n")
    return text, {"trips": n_trips, "vehicles": kept, "dropped": dropped,
                  "period_s": period, "roads": len(net.roads)}
