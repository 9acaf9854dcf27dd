"""A district's road network, and traffic demand from SUMO route files mapped onto it.

A district file may hold its road network as ``road`` features (:mod:`emcsim.world.district`;
``emcsim import osm`` writes them): one ``LineString`` per direction of a road, its centre
line, with ``properties.id``, ``properties.from`` and ``properties.to``; the top-level
``"emcsim": {"lane_offset"}`` (the file's unit) says how far right of the centre line cars
drive. :func:`load_roads` reads them in map units, in the district's frame.

:func:`read_demand` reads a SUMO route file (``.rou.xml``) with sumolib: every ``vehicle``
(its own ``route`` element or a ``route`` by id) and every ``flow`` with a ``period``,
``vehsPerHour`` or ``number`` (expanded as SUMO departs them, evenly from ``begin``)
becomes a :class:`DemandCar`: its id, its depart time and its edges, mapped onto the
network. The edges must be roads of the district, each starting where the previous one
ends; the car's line is their centre lines joined and offset to the lane, and must not
cross a building or leave the extent. A car whose edges are those of a district route
(``properties.edges`` of a route line) names that route. Anything else (an unknown or a
disconnected edge, a ``trip`` without a route, a depart that is not a time, a flow drawn
at random) is refused with one :class:`~emcsim.validation.ConfigError` line naming the file
and the vehicle's id.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import shapely

from emcsim.config_sections import MAX_DEMAND_BYTES
from emcsim.paths import InputTooLarge, check_input
from emcsim.validation import ConfigError
from emcsim.world.district import METRES_PER_MAP_UNIT, UNITS, District, load_district

__all__ = ["MAX_DEMAND_BYTES", "DemandCar", "Road", "RoadNetwork", "load_roads",
           "read_demand"]


@dataclass(frozen=True)
class Road:
    """One direction of a road: its id, end nodes and centre line (map units)."""

    id: str
    src: str
    dst: str
    line: tuple[tuple[float, float], ...]
    name: str = ""


@dataclass(frozen=True, eq=False)
class RoadNetwork:
    """A district's roads (map units), the lane offset and the routes' edges."""

    district: District
    roads: dict[str, Road]
    lane_offset: float
    route_edges: dict[str, tuple[str, ...]]

    def line(self, edges: tuple[str, ...], where: str) -> tuple[tuple[float, float], ...]:
        """The lane line of a sequence of edges (map units), checked (module docstring)."""
        if not edges:
            raise ConfigError(f"{where}: the route has no edges; allowed: road ids of the "
                              "district")
        pts: list[tuple[float, float]] = []
        prev: Road | None = None
        for e in edges:
            r = self.roads.get(e)
            if r is None:
                raise ConfigError(f"{where}: edge {e!r} is not a road of "
                                  f"{self.district.name}; allowed: its road ids (e.g. "
                                  + ", ".join(repr(k) for k in list(self.roads)[:3]) + ")")
            if prev is not None and prev.dst != r.src:
                raise ConfigError(f"{where}: edge {e!r} does not start where {prev.id!r} ends "
                                  f"(node {prev.dst!r}, not {r.src!r}); allowed: edges that "
                                  "follow each other")
            pts += list(r.line if not pts else r.line[1:])
            prev = r
        line = shapely.LineString(pts)
        if self.lane_offset > 0:
            line = shapely.offset_curve(line, -self.lane_offset, quad_segs=4,
                                        join_style="round")
        if line.geom_type != "LineString" or line.is_empty:
            raise ConfigError(f"{where}: the route's lane line cannot be drawn "
                              f"{self.lane_offset * METRES_PER_MAP_UNIT:g} m right of its "
                              "roads; allowed: a route without a turn back on itself")
        if line.intersects(self.district.geometry):
            raise ConfigError(f"{where}: the route's lane line crosses a building; allowed: "
                              "roads clear of the district's obstacles")
        if not shapely.box(*self.district.extent).contains(line):
            raise ConfigError(f"{where}: the route's lane line leaves the district's extent")
        return tuple((float(x), float(y)) for x, y, *_ in line.coords)

    def route_of(self, edges: tuple[str, ...]) -> str:
        """The district route whose edges these are, or ``""``."""
        return next((n for n, e in self.route_edges.items() if e == edges), "")


def _num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def load_roads(path: str | Path) -> RoadNetwork:
    """The road network of a district file (module docstring).

    Raises
    ------
    ConfigError
        A file without roads, or a malformed road feature (one line naming it).
    """
    p = Path(path)
    district = load_district(p)  # every other problem of the file is refused here
    doc = json.loads(p.read_text(encoding="utf-8"))
    meta = doc["emcsim"]
    x0, y0 = float(meta["extent"][0]), float(meta["extent"][1])
    k = UNITS[meta["unit"]] / METRES_PER_MAP_UNIT
    off = meta.get("lane_offset", 0.0)
    if not _num(off) or not 0.0 <= off <= 20.0 / UNITS[meta["unit"]]:
        raise ConfigError(f"{p.name}: emcsim.lane_offset {off!r} is not allowed; allowed: a "
                          "distance from 0 to 20 m in the file's unit")
    roads: dict[str, Road] = {}
    route_edges: dict[str, tuple[str, ...]] = {}
    for i, f in enumerate(doc["features"]):
        props = f["properties"]
        where = f"{p.name}: features[{i}] ({props['role']})"
        if props["role"] == "route" and "edges" in props:
            e = props["edges"]
            if not isinstance(e, list) or not all(isinstance(x, str) for x in e):
                raise ConfigError(f"{where}: properties.edges {e!r} is not allowed; allowed: "
                                  "a list of road ids")
            route_edges[props.get("route", "")] = tuple(e)
        if props["role"] != "road":
            continue
        rid, src, dst = props.get("id"), props.get("from"), props.get("to")
        if not all(isinstance(v, str) and v for v in (rid, src, dst)) or rid in roads:
            raise ConfigError(f"{where}: properties id {rid!r}, from {src!r}, to {dst!r} are "
                              "not allowed; allowed: a unique id and two node names")
        g = f.get("geometry") or {}
        c = g.get("coordinates")
        if g.get("type") != "LineString" or not isinstance(c, list) or len(c) < 2 or not all(
                isinstance(q, list) and len(q) >= 2 and _num(q[0]) and _num(q[1]) for q in c):
            raise ConfigError(f"{where}: geometry is not allowed; allowed: a LineString of at "
                              "least two points")
        line = tuple(((q[0] - x0) * k, (q[1] - y0) * k) for q in c)
        name = props.get("name", "")
        roads[rid] = Road(rid, src, dst, line, name if isinstance(name, str) else "")
    if not roads:
        raise ConfigError(f"{p.name}: the district has no road network (no 'road' features); "
                          "allowed: a district written by emcsim import osm, or one with "
                          "'road' LineStrings")
    for name, edges in route_edges.items():
        bad = [e for e in edges if e not in roads]
        if bad:
            raise ConfigError(f"{p.name}: route {name!r} lists edge {bad[0]!r}, which is not a "
                              "road of the file")
    return RoadNetwork(district, roads, float(off) * k, route_edges)


@dataclass(frozen=True)
class DemandCar:
    """One vehicle of a route file: its id, depart time (s), edges, lane line (map units)
    and the district route of those edges (``""`` when none has them)."""

    vehicle: str
    depart_s: float
    edges: tuple[str, ...]
    line: tuple[tuple[float, float], ...]
    route: str = ""


def _time(v: Any, where: str, key: str) -> float:
    try:
        t = float(v)
    except (TypeError, ValueError):
        t = math.nan
    if not math.isfinite(t) or t < 0:
        raise ConfigError(f"{where}: {key} {v!r} is not allowed; allowed: a time in seconds "
                          ">= 0 (not 'triggered', 'now' or 'begin')")
    return t


def _flow_departs(el, where: str) -> list[float]:
    """A flow's depart times as SUMO departs them: evenly from begin."""
    a = dict(el.getAttributes())
    begin = _time(a.get("begin", "0"), where, "begin")
    if "probability" in a or str(a.get("period", "")).startswith("exp"):
        raise ConfigError(f"{where}: a flow drawn at random (probability, exp period) is not "
                          "allowed; allowed: period, vehsPerHour or number (or expand it with "
                          "duarouter first)")
    end = _time(a["end"], where, "end") if "end" in a else None
    if "period" in a:
        period = _time(a["period"], where, "period")
    elif "vehsPerHour" in a:
        period = 3600.0 / max(_time(a["vehsPerHour"], where, "vehsPerHour"), 1e-9)
    elif "number" in a and end is not None:
        n = int(_time(a["number"], where, "number"))
        period = (end - begin) / max(n, 1)
    else:
        raise ConfigError(f"{where}: a flow needs period, vehsPerHour or number with end")
    if period <= 0:
        raise ConfigError(f"{where}: period {period!r} is not allowed; allowed: > 0 s")
    n = int(_time(a["number"], where, "number")) if "number" in a else None
    if end is None and n is None:
        raise ConfigError(f"{where}: a flow needs end or number")
    out, t = [], begin
    while (end is None or t < end - 1e-9) and (n is None or len(out) < n):
        out.append(t)
        t = begin + len(out) * period
        if len(out) > 100000:
            raise ConfigError(f"{where}: more than 100000 vehicles; allowed: at most 100000")
    return out


def read_demand(path: str | Path, network: RoadNetwork) -> tuple[DemandCar, ...]:
    """The cars of a SUMO route file on ``network``, by depart time (module docstring).

    Raises
    ------
    ConfigError
        One line naming the file and the vehicle (or flow, or route) and what is allowed.
    """
    try:
        import sumolib
    except ImportError:
        raise ConfigError("reading a SUMO route file needs sumolib: pip install "
                          "'emcsim[sumo]'") from None
    p = Path(path)
    try:  # a regular file only (a FIFO would block the parser), within the limit
        check_input("", p, MAX_DEMAND_BYTES, "route file")
    except InputTooLarge:
        raise ConfigError(f"{p}: the route file is larger than {MAX_DEMAND_BYTES >> 20} MiB") \
            from None
    try:
        roots = list(sumolib.xml.parse(str(p), "routes"))
    except Exception as exc:  # noqa: BLE001 - the XML parser's errors, whatever their type
        raise ConfigError(f"{p}: not a SUMO route file ({type(exc).__name__}: "
                          f"{str(exc).splitlines()[0][:120] if str(exc) else ''})") from None
    if len(roots) != 1:
        raise ConfigError(f"{p}: not a SUMO route file (no <routes> root element)")
    named: dict[str, tuple[str, ...]] = {}
    cars: list[tuple[float, int, DemandCar]] = []
    order = 0
    for el in roots[0].getChildList():
        a = dict(el.getAttributes())
        ident = a.get("id", "")
        where = f"{p.name}: {el.name} {ident!r}"
        if el.name == "route":
            if not ident or "edges" not in a:
                raise ConfigError(f"{where}: a route needs an id and edges")
            named[ident] = tuple(str(a["edges"]).split())
            continue
        if el.name in ("vType", "vTypeDistribution", "routeDistribution", "person",
                       "personFlow", "container", "interval"):
            continue
        if el.name == "trip":
            raise ConfigError(f"{where}: a trip has no route; allowed: vehicles with routes "
                              "(route the trips with SUMO's duarouter first)")
        if el.name not in ("vehicle", "flow"):
            continue
        inner = [c for c in el.getChildList() if c.name == "route"]
        if inner:
            edges = tuple(str(dict(inner[0].getAttributes()).get("edges", "")).split())
        elif a.get("route") in named:
            edges = named[a["route"]]
        else:
            raise ConfigError(f"{where}: route {a.get('route')!r} is not defined before it; "
                              "allowed: a <route> element, inside the vehicle or before it")
        line = network.line(edges, where)
        route = network.route_of(edges)
        departs = [_time(a.get("depart"), where, "depart")] if el.name == "vehicle" \
            else _flow_departs(el, where)
        for k, t in enumerate(departs):
            vid = ident if el.name == "vehicle" else f"{ident}.{k}"
            cars.append((t, order, DemandCar(vid, t, edges, line, route)))
            order += 1
    if not cars:
        raise ConfigError(f"{p}: the route file has no vehicle; allowed: at least one "
                          "<vehicle> or <flow>")
    ids = [c.vehicle for _, _, c in cars]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise ConfigError(f"{p.name}: vehicle {dup!r} is given twice; allowed: unique ids")
    return tuple(c for _, _, c in sorted(cars, key=lambda x: (x[0], x[1])))
