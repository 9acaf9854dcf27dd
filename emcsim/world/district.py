"""Districts: an operator's own streets, read from GeoJSON (paper III-A2, V-B2, V-B5).

A district file is a GeoJSON ``FeatureCollection`` in a planar frame with a declared length
unit. Every feature has ``properties.role``:

``"obstacle"``
    A ``Polygon`` or ``MultiPolygon`` (holes allowed): a building or any area the car may
    not enter.
``"start"``, ``"goal"``
    ``Point`` features that pair by ``properties.route`` (a name; default ``""``, the only
    pair). A start may carry ``properties.heading`` (radians, counter-clockwise from +x)
    and ``properties.weight`` (a positive number, default 1: the route's share of a flow
    with ``traffic.od = "random"``, relative to the others'; a route line may carry it
    instead).
``"route"``
    A ``LineString`` to follow as the reference path instead of RRT*; ``properties.route``
    names the route (its first and last points are its start and goal unless a start or a
    goal of that name is given).
``"site"``
    A ``Point`` where a server can go, with optional ``properties.name`` (unique) and
    ``properties.capacity`` (samples per replan period, a positive integer).
``"road"``
    A ``LineString``: one direction of a road's centre line (the road network that traffic
    demand maps onto, :mod:`emcsim.world.roads`), with ``properties.id`` (unique),
    ``properties.from`` and ``properties.to`` (its end nodes). A ``route`` line may list the
    roads it follows in ``properties.edges``.

The collection has a top-level member ``"emcsim": {"unit": "m", "extent": [xmin, ymin,
xmax, ymax]}``; ``unit`` is one of :data:`UNITS`. Everything is converted here, once, to the
model's map units (1 map unit = :data:`METRES_PER_MAP_UNIT` m, docs/model.md) in a frame
whose origin is the extent's lower-left corner: :class:`District` holds map units. A file
in ``"map"`` units with its extent at the origin is taken as it is, bit for bit.

Every problem is a :class:`~emcsim.config.ConfigError` with one line naming the file, the
feature (by index and role) and what is allowed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import shapely
import shapely.affinity
from shapely.geometry import shape

from emcsim.config import MAX_DISTRICT_BYTES, MAX_DISTRICT_VERTICES, ConfigError, NetworkConfig
from emcsim.paths import read_input
from emcsim.validation import show

__all__ = ["METRES_PER_MAP_UNIT", "UNITS", "District", "Route", "Site", "load_district",
           "parse_district"]

#: Metres in one map unit (docs/model.md, "Units").
METRES_PER_MAP_UNIT = 10.0
#: Length units a district may declare, in metres.
UNITS = {"m": 1.0, "km": 1000.0, "ft": 0.3048, "map": METRES_PER_MAP_UNIT}
ROLES = ("obstacle", "start", "goal", "route", "site", "road")
#: The largest ``properties.capacity`` of a site: ``network.capacities``' bound.
MAX_CAPACITY = int(NetworkConfig.__dataclass_fields__["capacities"].metadata["hi"])


@dataclass(frozen=True)
class Route:
    """One route, map units: start and goal, an optional start heading, an optional line
    to follow, and its weight (the share of a flow that takes it with ``traffic.od =
    "random"``, relative to the other routes' weights)."""

    name: str
    start: tuple[float, float]
    goal: tuple[float, float]
    heading: float | None = None
    line: tuple[tuple[float, float], ...] | None = None
    weight: float = 1.0


@dataclass(frozen=True)
class Site:
    """A candidate server site, map units."""

    name: str
    position: tuple[float, float]
    capacity: int | None = None


def _point_feature(role: str, xy: tuple[float, float], **props: Any) -> dict[str, Any]:
    """A GeoJSON Point Feature of that role and properties."""
    return {"type": "Feature", "properties": {"role": role, **props},
            "geometry": {"type": "Point", "coordinates": list(xy)}}


@dataclass(frozen=True, eq=False)
class District:
    """A district in map units, its extent's lower-left corner at the origin.

    Attributes
    ----------
    extent : tuple of float
        ``(0, 0, width, height)``, map units.
    obstacles : tuple of shapely.Polygon
        Every obstacle polygon (MultiPolygons split), valid, inside the extent.
    routes : tuple of Route
        In the order of the file (pairs by name).
    sites : tuple of Site
    digest : str
        SHA-256 of the file's bytes (part of the scenario's content hash).
    """

    name: str
    extent: tuple[float, float, float, float]
    obstacles: tuple[shapely.Polygon, ...]
    routes: tuple[Route, ...]
    sites: tuple[Site, ...]
    digest: str

    @property
    def geometry(self) -> shapely.Geometry:
        """The union of the obstacles."""
        return shapely.union_all(list(self.obstacles)) if self.obstacles else \
            shapely.MultiPolygon()

    def route(self, name: str | None = None) -> Route:
        """The route of that name (default: the first)."""
        if name is None:
            return self.routes[0]
        for r in self.routes:
            if r.name == name:
                return r
        raise ConfigError(f"world.route: {name!r} is not a route of {self.name}; allowed: "
                          + ", ".join(repr(r.name) for r in self.routes))

    @property
    def width(self) -> float:
        """Extent along x, map units."""
        return self.extent[2]

    @property
    def height(self) -> float:
        """Extent along y, map units."""
        return self.extent[3]

    def to_geojson(self, unit: str = "map") -> dict[str, Any]:
        """The district as a GeoJSON document in ``unit`` (one of :data:`UNITS`), readable
        by :func:`parse_district`."""
        if unit not in UNITS:
            raise ConfigError(f"unit: {unit!r} is not allowed; allowed: one of "
                              + ", ".join(repr(u) for u in UNITS))
        f = METRES_PER_MAP_UNIT / UNITS[unit]
        if f != 1.0:
            return dataclasses.replace(self, extent=tuple(v * f for v in self.extent),
                                       obstacles=tuple(shapely.affinity.scale(
                                           p, f, f, origin=(0.0, 0.0))
                                           for p in self.obstacles),
                                       routes=tuple(_scaled_route(r, f) for r in self.routes),
                                       sites=tuple(dataclasses.replace(
                                           s, position=(s.position[0] * f, s.position[1] * f))
                                           for s in self.sites))._geojson(unit)
        return self._geojson(unit)

    def _geojson(self, unit: str) -> dict[str, Any]:
        feats: list[dict[str, Any]] = [
            {"type": "Feature", "properties": {"role": "obstacle"},
             "geometry": shapely.geometry.mapping(p)} for p in self.obstacles]
        for r in self.routes:
            heading = {} if r.heading is None else {"heading": r.heading}
            if r.weight != 1.0:
                heading["weight"] = r.weight
            feats.append(_point_feature("start", r.start, route=r.name, **heading))
            feats.append(_point_feature("goal", r.goal, route=r.name))
            if r.line is not None:
                feats.append({"type": "Feature", "properties": {"role": "route",
                                                                "route": r.name},
                              "geometry": {"type": "LineString",
                                           "coordinates": [list(p) for p in r.line]}})
        for s in self.sites:
            capacity = {} if s.capacity is None else {"capacity": s.capacity}
            feats.append(_point_feature("site", s.position, name=s.name, **capacity))
        return {"type": "FeatureCollection", "emcsim": {"unit": unit,
                                                        "extent": list(self.extent)},
                "features": feats}


def _scaled_route(r: Route, f: float) -> Route:
    def pt(p: tuple[float, float]) -> tuple[float, float]:
        return p[0] * f, p[1] * f

    return dataclasses.replace(r, start=pt(r.start), goal=pt(r.goal),
                               line=None if r.line is None else tuple(pt(p) for p in r.line))


def load_district(path: str | Path) -> District:
    """Read and validate a district file (see the module docstring).

    Raises
    ------
    ConfigError
        Unreadable or not UTF-8 JSON, or any problem of :func:`parse_district`.
    """
    p = Path(path)
    raw = read_input("world.source", p, MAX_DISTRICT_BYTES, "GeoJSON district file")
    try:
        doc = json.loads(raw.decode("utf-8"), parse_constant=_no_constant)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{p}: not a GeoJSON file ({type(exc).__name__}: "
                          f"{str(exc).splitlines()[0]})") from None
    except _Constant as exc:
        raise ConfigError(f"{p}: {exc.args[0]} is not a JSON number; allowed: finite "
                          "numbers (GeoJSON has no NaN or Infinity)") from None
    except RecursionError:
        raise ConfigError(f"{p}: not a GeoJSON file (nested too deeply)") from None
    return parse_district(doc, str(p), hashlib.sha256(raw).hexdigest())


class _Constant(ValueError):
    """``NaN``, ``Infinity`` or ``-Infinity`` in a JSON file (Python's json reads them)."""


def _no_constant(name: str) -> Any:
    raise _Constant(name)


def _check_coordinates(feats: list[Any], name: str) -> None:
    """Every coordinate of every feature's geometry is a finite number, and there are at
    most :data:`MAX_DISTRICT_VERTICES` positions in all: checked before shapely builds
    anything, so a huge file is refused at once."""
    total = 0
    for k, f in enumerate(feats):
        g = f.get("geometry") if isinstance(f, dict) else None
        stack = [g]
        while stack:
            node = stack.pop()
            if isinstance(node, dict):
                parts = node.get("geometries")
                stack += [node.get("coordinates"), *(parts if isinstance(parts, list) else [])]
            elif isinstance(node, list):
                if node and all(isinstance(v, int | float) and not isinstance(v, bool)
                                for v in node):  # a position
                    bad = next((v for v in node if not math.isfinite(v)), None)
                    if bad is not None:
                        role = f["properties"].get("role") if isinstance(
                            f.get("properties"), dict) else None
                        raise ConfigError(f"{name}: features[{k}] ({role}): coordinate {bad!r} "
                                          "is not allowed; allowed: finite numbers")
                    total += 1
                else:
                    stack += node
        if total > MAX_DISTRICT_VERTICES:
            raise ConfigError(f"{name}: more than {MAX_DISTRICT_VERTICES} vertices (by "
                              f"features[{k}]); allowed: at most {MAX_DISTRICT_VERTICES} "
                              "vertices in all (simplify the buildings, or crop the district)")


def _num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


class _Frame:
    """File coordinates to map units: subtract the extent's corner, then scale."""

    def __init__(self, x0: float, y0: float, scale: float, unit: str = "") -> None:
        self.x0, self.y0, self.scale, self.unit = x0, y0, scale, unit

    def point(self, x: float, y: float) -> tuple[float, float]:
        return (x - self.x0) * self.scale, (y - self.y0) * self.scale

    def show(self, p: tuple[float, float]) -> str:
        """A map-unit point as the file wrote it: ``(20, 20) m``."""
        x, y = p[0] / self.scale + self.x0, p[1] / self.scale + self.y0
        return f"({x:.6g}, {y:.6g}) " + ("map units" if self.unit == "map" else self.unit)

    def geometry(self, g: shapely.Geometry) -> shapely.Geometry:
        if self.x0 == 0.0 and self.y0 == 0.0 and self.scale == 1.0:
            return g  # bit for bit
        g = shapely.affinity.translate(g, -self.x0, -self.y0)
        return shapely.affinity.scale(g, self.scale, self.scale, origin=(0.0, 0.0))


def _point(f: dict, where: str, frame: _Frame) -> tuple[float, float]:
    g = f.get("geometry")
    if not isinstance(g, dict) or g.get("type") != "Point":
        raise ConfigError(f"{where}: geometry {_type(g)} is not allowed; allowed: a Point")
    c = g.get("coordinates")
    if not (isinstance(c, list) and len(c) in (2, 3) and all(_num(v) for v in c)):
        raise ConfigError(f"{where}: coordinates {c!r} are not allowed; allowed: [x, y]")
    return frame.point(float(c[0]), float(c[1]))


def _type(g: Any) -> str:
    return repr(g.get("type")) if isinstance(g, dict) else repr(g)


def _geometry(f: dict, where: str, frame: _Frame) -> shapely.Geometry:
    g = f.get("geometry")
    try:
        geom = shape(g)
    except Exception as exc:  # noqa: BLE001 - shapely raises several types here
        raise ConfigError(f"{where}: geometry {_type(g)} is malformed ({exc})") from None
    return frame.geometry(geom)


def _weight(props: dict, where: str, route: str, weights: dict[str, float]) -> None:
    """A route's ``properties.weight``, on its start or its line (once)."""
    w = props.get("weight")
    if w is None:
        return
    if not _num(w) or not 0.0 < float(w) <= 1e9:
        raise ConfigError(f"{where}: properties.weight {w!r} is not allowed; allowed: a "
                          "positive number (the route's share of a flow, relative)")
    if route in weights:
        raise ConfigError(f"{where}: a second weight for route {route!r}; allowed: one, on "
                          "its start or its line")
    weights[route] = float(w)


def parse_district(doc: Any, name: str = "district", digest: str = "") -> District:
    """Validate a parsed GeoJSON document and convert it to metres.

    Raises
    ------
    ConfigError
        One line: what is wrong, where, and what is allowed.
    """
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        got = doc.get("type") if isinstance(doc, dict) else type(doc).__name__
        raise ConfigError(f"{name}: type {got!r} is not allowed; allowed: a GeoJSON "
                          "FeatureCollection")
    meta = doc.get("emcsim")
    if not isinstance(meta, dict):
        raise ConfigError(f"{name}: the member 'emcsim' is missing; allowed: "
                          '"emcsim": {"unit": "m", "extent": [xmin, ymin, xmax, ymax]}')
    unit = meta.get("unit")
    if unit not in UNITS:
        raise ConfigError(f"{name}: emcsim.unit {unit!r} is not allowed; allowed: one of "
                          + ", ".join(repr(u) for u in UNITS))
    ext = meta.get("extent")
    if not (isinstance(ext, list) and len(ext) == 4 and all(_num(v) for v in ext)
            and ext[0] < ext[2] and ext[1] < ext[3]):
        raise ConfigError(f"{name}: emcsim.extent {ext!r} is not allowed; allowed: "
                          "[xmin, ymin, xmax, ymax] with xmin < xmax and ymin < ymax")
    frame = _Frame(float(ext[0]), float(ext[1]), UNITS[unit] / METRES_PER_MAP_UNIT, unit)
    extent = (0.0, 0.0, *frame.point(float(ext[2]), float(ext[3])))
    box = shapely.box(*extent)
    feats = doc.get("features")
    if not isinstance(feats, list):
        raise ConfigError(f"{name}: features {type(feats).__name__} is not allowed; allowed: "
                          "a list of Features")
    _check_coordinates(feats, name)
    obstacles: list[shapely.Polygon] = []
    starts: dict[str, tuple[tuple[float, float], float | None, str]] = {}
    goals: dict[str, tuple[tuple[float, float], str]] = {}
    lines: dict[str, tuple[tuple[tuple[float, float], ...], str]] = {}
    sites: list[Site] = []
    weights: dict[str, float] = {}
    for k, f in enumerate(feats):
        if not isinstance(f, dict) or f.get("type") != "Feature":
            raise ConfigError(f"{name}: features[{k}] is not a GeoJSON Feature")
        props = f.get("properties")
        role = props.get("role") if isinstance(props, dict) else None
        where = f"{name}: features[{k}] ({role})"
        if role not in ROLES:
            raise ConfigError(f"{name}: features[{k}]: properties.role {role!r} is not "
                              "allowed; allowed: one of " + ", ".join(map(repr, ROLES)))
        route = props.get("route", "")
        if not isinstance(route, str):
            raise ConfigError(f"{where}: properties.route {route!r} is not a name")
        if role == "road":  # the road network (emcsim.world.roads reads it)
            continue
        if role == "obstacle":
            geom = _geometry(f, where, frame)
            if geom.geom_type not in ("Polygon", "MultiPolygon"):
                raise ConfigError(f"{where}: geometry {geom.geom_type!r} is not allowed; "
                                  "allowed: a Polygon or MultiPolygon")
            if not geom.is_valid:
                raise ConfigError(f"{where}: the polygon is not valid "
                                  f"({shapely.is_valid_reason(geom)}); allowed: simple "
                                  "rings that do not cross themselves")
            if geom.is_empty or geom.area <= 0:
                raise ConfigError(f"{where}: the polygon has no area")
            if not box.contains(geom):
                raise ConfigError(f"{where}: the polygon leaves emcsim.extent {list(ext)}")
            obstacles += list(geom.geoms) if geom.geom_type == "MultiPolygon" else [geom]
        elif role in ("start", "goal"):
            p = _point(f, where, frame)
            if not box.contains(shapely.Point(p)):
                raise ConfigError(f"{where}: {frame.show(p)} is outside emcsim.extent "
                                  f"{list(ext)}")
            table: dict[str, Any] = starts if role == "start" else goals
            if route in table:
                raise ConfigError(f"{where}: a second {role} for route {route!r}; allowed: "
                                  "one start and one goal per route")
            if role == "start":
                h = props.get("heading")
                if h is not None and not _num(h):
                    raise ConfigError(f"{where}: properties.heading {h!r} is not allowed; "
                                      "allowed: radians, a finite number")
                starts[route] = (p, None if h is None else float(h), where)
                _weight(props, where, route, weights)
            else:
                goals[route] = (p, where)
        elif role == "route":
            geom = _geometry(f, where, frame)
            if geom.geom_type != "LineString" or len(geom.coords) < 2 or geom.length <= 0:
                raise ConfigError(f"{where}: geometry {geom.geom_type!r} is not allowed; "
                                  "allowed: a LineString of at least two distinct points")
            if route in lines:
                raise ConfigError(f"{where}: a second line for route {route!r}")
            if not box.contains(geom):
                raise ConfigError(f"{where}: the line leaves emcsim.extent {list(ext)}")
            lines[route] = (tuple((float(x), float(y)) for x, y, *_ in geom.coords), where)
            _weight(props, where, route, weights)
        else:
            p = _point(f, where, frame)
            sname = props.get("name", f"site{len(sites)}")
            cap = props.get("capacity")
            if not isinstance(sname, str) or any(s.name == sname for s in sites):
                raise ConfigError(f"{where}: properties.name {sname!r} is not allowed; "
                                  "allowed: a unique name")
            if cap is not None and (type(cap) is not int or not 1 <= cap <= MAX_CAPACITY):
                raise ConfigError(f"{where}: properties.capacity {show(cap)} is not allowed; "
                                  f"allowed: a positive integer up to {MAX_CAPACITY} "
                                  "(samples per period, as network.capacities)")
            if not box.contains(shapely.Point(p)):
                raise ConfigError(f"{where}: {frame.show(p)} is outside emcsim.extent "
                                  f"{list(ext)}")
            sites.append(Site(sname, p, cap))
    union = shapely.union_all(obstacles) if obstacles else shapely.MultiPolygon()
    routes: list[Route] = []
    for rname in dict.fromkeys([*starts, *goals, *lines]):
        line = lines.get(rname)
        s = starts.get(rname)
        g = goals.get(rname)
        start = s[0] if s else (line[0][0] if line else None)
        goal = g[0] if g else (line[0][-1] if line else None)
        if start is None or goal is None:
            which = "goal" if start is not None else "start"
            raise ConfigError(f"{name}: route {rname!r} has no {which}; allowed: a start and "
                              "a goal per route (or a route line)")
        for what, p in (("start", start), ("goal", goal)):
            if union.covers(shapely.Point(p)):
                where = (s if what == "start" else g)[-1] if (s if what == "start" else g) \
                    else lines[rname][1]
                raise ConfigError(f"{where}: the {what} {frame.show(p)} of route {rname!r} is "
                                  "inside an obstacle")
        if line is not None and shapely.LineString(line[0]).intersects(union):
            raise ConfigError(f"{line[1]}: route {rname!r} crosses an obstacle")
        routes.append(Route(rname, start, goal, None if s is None else s[1],
                            None if line is None else line[0], weights.get(rname, 1.0)))
    if not routes:
        raise ConfigError(f"{name}: no route; allowed: at least one start and goal (or a "
                          "route line)")
    return District(Path(name).stem, extent, tuple(obstacles), tuple(routes), tuple(sites),
                    digest)
