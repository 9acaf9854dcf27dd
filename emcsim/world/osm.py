"""Districts from OpenStreetMap: ``emcsim import osm EXTRACT.osm.pbf --bbox W,S,E,N``.

:func:`import_osm` reads an offline ``.osm.pbf`` extract with pyrosm and writes a district
document (:mod:`emcsim.world.district`) of the box:

* **Projection.** The box (longitude and latitude, WGS 84) is projected to its UTM zone
  (pyproj); the district's extent is the projected box's bounding rectangle, rounded out to
  the centimetre, in metres (``"emcsim": {"unit": "m", "extent"}``), and the file keeps the
  UTM coordinates (its ``crs`` member names the zone, so GIS tools overlay it).
* **Buildings** (pyrosm's footprints, repaired with ``shapely.make_valid``) are clipped to
  the extent and merged (``shapely.union_all``): overlapping footprints and footprints that
  share a wall are one obstacle, courtyards stay holes. Route and site coordinates are on a
  1 cm grid.
* **Roads.** pyrosm's drivable network (``network_type="driving"``, ways split at their
  nodes) becomes a directed networkx graph (one-way streets one way), clipped to the extent
  shrunk by the lane offset and the clearance; ways in tunnels and building passages and
  ways that come closer than the clearance to a building are left out. Routes are
  shortest paths (by length) in its largest strongly connected part between origin and
  destination nodes, seeded (at least ``min_route_m`` apart) or chosen (the nodes nearest
  to given points), offset to the right-hand lane by ``lane_offset_m``; a route is kept
  when its line keeps ``clearance_m`` from every building and from the extent's border.
* **The road network** itself is kept as ``road`` features (one per direction, centre
  lines, ids ``e<k>`` between nodes ``n<k>``; ``"emcsim": {"lane_offset"}``), and each route
  lists the roads it follows (``edges``): traffic demand maps onto them
  (:mod:`emcsim.world.roads`).
* **Sites**: the rooftops of the ``site_count`` tallest buildings (OSM ``height``, else
  ``building:levels`` x 3 m; buildings without either follow by footprint area), or
  road-side points every ``site_spacing_m`` along the network; with ``capacity`` each
  site's samples per replan period.
* **Source and licence** in the document's ``properties``: the extract's name and SHA-256,
  the box, the projection, the options, and the ODbL attribution (OpenStreetMap data is
  (c) OpenStreetMap contributors, under the Open Database License 1.0).

A box with no drivable road, no building, or no route that fits, and an extract that
cannot be read, are refused with one :class:`~emcsim.validation.ConfigError` line.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from emcsim.rng import stream
from emcsim.validation import ConfigError
from emcsim.world.district import parse_district

__all__ = ["ATTRIBUTION", "LICENSE", "MAX_SIDE_M", "OsmOptions", "import_osm"]

#: The licence of OpenStreetMap data, and the attribution it requires.
LICENSE = "ODbL-1.0"
ATTRIBUTION = "© OpenStreetMap contributors"
LICENSE_URL = "https://opendatacommons.org/licenses/odbl/1-0/"
#: The longest side of a box, metres (a district's raster limit, docs/howto-own-world.md).
MAX_SIDE_M = 5120.0
#: The shortest side of a box, metres.
MIN_SIDE_M = 50.0
#: Metres per building level where a building gives levels but no height.
LEVEL_M = 3.0
#: OSM ``oneway`` values of a way driven in its direction only, and against it only.
_FORWARD = {"yes", "true", "1"}
_BACKWARD = {"-1", "reverse"}
#: ``tunnel`` values of ways that are not on the surface among the buildings.
_UNDER = {"yes", "building_passage", "culvert", "covered"}
_GRID = 0.01  # coordinates on a 1 cm grid


@dataclass(frozen=True, kw_only=True)
class OsmOptions:
    """What :func:`import_osm` builds (metres; see the module docstring).

    Attributes
    ----------
    bbox : tuple of float
        ``(west, south, east, north)``, degrees (WGS 84).
    routes : int
        Seeded routes to find (ignored with ``od``).
    od : tuple of tuple of float
        Chosen routes, each ``(lon0, lat0, lon1, lat1)``: from the road node nearest to the
        first point to the one nearest to the second.
    seed : int
        Seed of the origin-destination draws.
    min_route_m : float or None
        The least straight-line distance between a seeded origin and destination (None:
        half the box's shorter side).
    lane_offset_m : float
        Routes run this far right of the road's centre line.
    clearance_m : float
        The least distance of a route from a building and from the extent's border (the
        car's radius and a margin).
    sites : {"rooftops", "roadside"}
    site_count : int
        Rooftop sites: the tallest buildings, this many.
    site_spacing_m : float
        Road-side sites: one every this many metres of road.
    capacity : int or None
        Every site's capacity (samples per replan period); None: drawn from
        ``network.capacities``.
    """

    bbox: tuple[float, float, float, float]
    routes: int = 4
    od: tuple[tuple[float, float, float, float], ...] = ()
    seed: int = 0
    min_route_m: float | None = None
    lane_offset_m: float = 1.5
    clearance_m: float = 1.5
    sites: str = "rooftops"
    site_count: int = 20
    site_spacing_m: float = 50.0
    capacity: int | None = None

    def __post_init__(self) -> None:
        w, s, e, n = self.bbox
        if not all(math.isfinite(v) for v in self.bbox) or not (
                -180 <= w < e <= 180 and -80 <= s < n <= 84):
            raise ConfigError(f"--bbox: {','.join(f'{v:g}' for v in self.bbox)} is not "
                              "allowed; allowed: W,S,E,N in degrees with W < E, S < N, "
                              "latitudes in [-80, 84] (the UTM zones)")
        checks = [("--routes", self.routes, 1, 100), ("--site-count", self.site_count, 1, 10000)]
        for name, v, lo, hi in checks:
            if not lo <= v <= hi:
                raise ConfigError(f"{name}: {v} is out of range; allowed: {lo} to {hi}")
        for name, v in (("--lane-offset", self.lane_offset_m), ("--clearance", self.clearance_m)):
            if not (math.isfinite(v) and 0.0 <= v <= 20.0):
                raise ConfigError(f"{name}: {v:g} is out of range; allowed: 0 to 20 m")
        if not (math.isfinite(self.site_spacing_m) and 5.0 <= self.site_spacing_m <= 5000.0):
            raise ConfigError(f"--site-spacing: {self.site_spacing_m:g} is out of range; "
                              "allowed: 5 to 5000 m")
        if self.min_route_m is not None and not (math.isfinite(self.min_route_m)
                                                 and self.min_route_m >= 0):
            raise ConfigError(f"--min-route: {self.min_route_m:g} is not allowed; allowed: a "
                              "distance >= 0 m")
        if self.sites not in ("rooftops", "roadside"):
            raise ConfigError(f"--sites: {self.sites!r} is not allowed; allowed: 'rooftops', "
                              "'roadside'")
        if self.capacity is not None and not 1 <= self.capacity <= 100000:
            raise ConfigError(f"--capacity: {self.capacity} is out of range; allowed: 1 to "
                              "100000 samples per replan period")


@dataclass
class _Box:
    """The UTM frame of a box: transformers, the extent and the routes' inner rectangle."""

    epsg: int
    fwd: Any
    inv: Any
    extent: tuple[float, float, float, float]
    read_bbox: tuple[float, float, float, float]

    def project(self, lon, lat) -> tuple[np.ndarray, np.ndarray]:
        return self.fwd.transform(lon, lat)


def _utm_box(bbox: tuple[float, float, float, float]) -> _Box:
    """The box's UTM zone, its extent (metres, 1 cm grid, outwards)
    and the WGS 84 box to read that covers the extent."""
    import pyproj

    w, s, e, n = bbox
    # the standard UTM zone of the box's centre (the Norway and Svalbard exceptions of the
    # military grid are not applied: the standard zone is as good a projection there)
    zone = min(int((((w + e) / 2) + 180) // 6) + 1, 60)
    epsg = (32600 if (s + n) / 2 >= 0 else 32700) + zone
    crs = pyproj.CRS.from_epsg(epsg)
    fwd = pyproj.Transformer.from_crs(4326, crs, always_xy=True)
    inv = pyproj.Transformer.from_crs(crs, 4326, always_xy=True)
    x0, y0, x1, y1 = fwd.transform_bounds(w, s, e, n, densify_pts=21)
    x0, y0 = math.floor(x0 / _GRID) * _GRID, math.floor(y0 / _GRID) * _GRID
    x1, y1 = math.ceil(x1 / _GRID) * _GRID, math.ceil(y1 / _GRID) * _GRID
    x0, y0, x1, y1 = (round(v, 2) for v in (x0, y0, x1, y1))
    side = max(x1 - x0, y1 - y0)
    if side > MAX_SIDE_M or min(x1 - x0, y1 - y0) < MIN_SIDE_M:
        raise ConfigError(f"--bbox: the box is {x1 - x0:.0f} m x {y1 - y0:.0f} m; allowed: "
                          f"sides from {MIN_SIDE_M:g} m to {MAX_SIDE_M:g} m")
    rw, rs, re_, rn = inv.transform_bounds(x0, y0, x1, y1, densify_pts=21)
    return _Box(epsg, fwd, inv, (x0, y0, x1, y1), (rw, rs, re_, rn))


def _read(extract: Path, box: _Box):
    """pyrosm's reader of the extract, restricted to the box to read."""
    try:
        import pyrosm
    except ImportError:
        raise ConfigError("emcsim import osm needs pyrosm: pip install 'emcsim[osm]'") \
            from None
    try:
        with open(extract, "rb") as fh:
            fh.read(1)
    except OSError as exc:
        raise ConfigError(f"EXTRACT: cannot read {str(extract)!r} ({exc.strerror})") \
            from None
    try:
        return pyrosm.OSM(str(extract), bounding_box=list(box.read_bbox))
    except Exception as exc:  # noqa: BLE001 - pyrosm raises its own and plain exceptions
        raise ConfigError(f"EXTRACT: {str(extract)!r} is not a readable OpenStreetMap PBF "
                          f"extract ({type(exc).__name__})") from None


def _quiet(call):
    """A pyrosm call without its warnings (deprecations of its dependencies)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return call()
        except ConfigError:
            raise
        except Exception as exc:  # noqa: BLE001 - a malformed extract fails anywhere inside
            raise ConfigError(f"EXTRACT: the extract could not be parsed "
                              f"({type(exc).__name__}: {str(exc).splitlines()[0][:120]})"
                              if str(exc) else f"EXTRACT: the extract could not be parsed "
                              f"({type(exc).__name__})") from None


def _height(tags: dict[str, Any]) -> float | None:
    """A building's height in metres from its ``height`` or ``building:levels`` tag."""
    for key, factor in (("height", 1.0), ("building:levels", LEVEL_M)):
        v = tags.get(key)
        if isinstance(v, str):
            m = re.match(r"\s*([0-9]+(?:[.,][0-9]+)?)", v)
            if m:
                return float(m.group(1).replace(",", ".")) * factor
        elif isinstance(v, int | float) and math.isfinite(v):
            return float(v) * factor
    return None


@dataclass(frozen=True)
class _Footprint:
    osm_id: int
    polygon: shapely.Geometry
    height_m: float | None


def _footprints(osm, box: _Box) -> list[_Footprint]:
    """Every building's footprint in the extent (metres), repaired and clipped."""
    import geopandas as gpd

    gdf = _quiet(osm.get_buildings)
    if gdf is None or len(gdf) == 0:
        raise ConfigError("--bbox: the box has no building in the extract; allowed: a box "
                          "with buildings (obstacles)")
    gdf = gdf.to_crs(epsg=box.epsg)
    rect = shapely.box(*box.extent)
    geoms = shapely.make_valid(np.asarray(gpd.GeoSeries(gdf.geometry).values))
    out = []
    cols = [c for c in ("height", "building:levels") if c in gdf.columns]
    tags = gdf[cols].to_dict("records") if cols else [{}] * len(gdf)
    for osm_id, g, t in zip(gdf["id"].tolist(), geoms, tags, strict=True):
        polys = [p for p in shapely.get_parts(shapely.intersection(g, rect))
                 if p.geom_type == "Polygon" and p.area > 0.0]
        if polys:
            poly = polys[0] if len(polys) == 1 else shapely.MultiPolygon(polys)
            out.append(_Footprint(int(osm_id), poly, _height(t)))
    if not out:
        raise ConfigError("--bbox: the box has no building in the extract; allowed: a box "
                          "with buildings (obstacles)")
    return out


def _merged(footprints: list[_Footprint]) -> list[shapely.Polygon]:
    """The union of the footprints as polygons with holes (exact: no snapping, so every
    piece of the union is an obstacle, however thin)."""
    u = shapely.union_all([f.polygon for f in footprints])
    return sorted((p for p in shapely.get_parts(u) if p.geom_type == "Polygon"
                   and p.area > 0.0), key=lambda p: (p.bounds[1], p.bounds[0]))


def _oneway(v: Any) -> str:
    v = str(v).strip().lower() if v is not None and v == v else ""
    return "forward" if v in _FORWARD else "backward" if v in _BACKWARD else "both"


def _road_graph(osm, box: _Box, obstacles: shapely.STRtree, opts: OsmOptions):
    """The drivable network as a directed graph on 1 cm node keys (metres), clipped to
    the extent shrunk by the lane offset and the clearance; edges keep their lines."""
    import networkx as nx

    nodes, edges = _quiet(lambda: osm.get_network(network_type="driving", nodes=True))
    if edges is None or len(edges) == 0:
        raise ConfigError("--bbox: the box has no drivable road in the extract; allowed: a "
                          "box with roads that cars may drive (OSM highway ways)")
    edges = edges.to_crs(epsg=box.epsg)
    x0, y0, x1, y1 = box.extent
    m = opts.lane_offset_m + opts.clearance_m
    inner = shapely.box(x0 + m, y0 + m, x1 - m, y1 - m)
    tunnel = edges["tunnel"].tolist() if "tunnel" in edges.columns else [None] * len(edges)
    covered = edges["covered"].tolist() if "covered" in edges.columns else [None] * len(edges)
    names = edges["name"].tolist() if "name" in edges.columns else [None] * len(edges)
    ways = edges["oneway"].tolist() if "oneway" in edges.columns else [None] * len(edges)
    lines = shapely.intersection(np.asarray(edges.geometry.values), inner)
    near = set(obstacles.query(lines, predicate="dwithin",
                               distance=opts.clearance_m)[0].tolist())
    g = nx.DiGraph()
    for k, (line, way, t, c, name) in enumerate(zip(lines, ways, tunnel, covered, names,
                                                    strict=True)):
        if k in near or str(t).lower() in _UNDER or str(c).lower() == "yes":
            continue
        for piece in shapely.get_parts(line):
            if piece.geom_type != "LineString" or piece.length <= 0.0:
                continue
            xy = np.round(np.asarray(piece.coords)[:, :2] / _GRID) * _GRID
            a, b = tuple(xy[0]), tuple(xy[-1])
            if a == b:
                continue
            direction = _oneway(way)
            label = name if isinstance(name, str) else ""
            for u, v, pts in ((a, b, xy), (b, a, xy[::-1])):
                if (direction == "forward" and u != a) or (direction == "backward" and u == a):
                    continue
                if not g.has_edge(u, v) or g[u][v]["length"] > piece.length:
                    g.add_edge(u, v, length=float(piece.length), xy=pts, name=label)
    if g.number_of_edges() == 0:
        raise ConfigError("--bbox: no drivable road of the box keeps "
                          f"{opts.clearance_m:g} m from the buildings and the box's border; "
                          "allowed: a larger box, or a smaller --clearance or --lane-offset")
    part = max(nx.strongly_connected_components(g), key=len)
    return g.subgraph(part).copy()


def _path_line(g, path: list) -> tuple[np.ndarray, list[str]]:
    pts = [g[u][v]["xy"] for u, v in zip(path, path[1:], strict=False)]
    xy = np.vstack([pts[0]] + [p[1:] for p in pts[1:]])
    names = []
    for u, v in zip(path, path[1:], strict=False):
        n = g[u][v]["name"]
        if n and (not names or names[-1] != n):
            names.append(n)
    return xy, names


def _route(g, path: list, opts: OsmOptions, obstacles: shapely.STRtree,
           walls: shapely.Geometry) -> tuple[shapely.LineString, list[str]] | None:
    """The path's line offset to the right-hand lane, on the 1 cm grid, or None when it
    does not keep the clearance."""
    xy, names = _path_line(g, path)
    line = shapely.LineString(xy)
    if opts.lane_offset_m > 0:
        line = shapely.offset_curve(line, -opts.lane_offset_m, quad_segs=4, join_style="round")
    if line.geom_type != "LineString" or line.is_empty or line.length <= 0:
        return None
    line = shapely.set_precision(line, _GRID)
    if line.geom_type != "LineString" or len(line.coords) < 2:
        return None
    if obstacles.query(line, predicate="dwithin", distance=opts.clearance_m).size:
        return None
    if line.distance(walls) < opts.clearance_m:
        return None
    return line, names


def _routes(g, box: _Box, opts: OsmOptions, obstacles: shapely.STRtree,
            walls: shapely.Geometry) -> list[tuple[shapely.LineString, list[str], list]]:
    """The routes: chosen, or seeded origin-destination pairs (module docstring)."""
    import networkx as nx

    nodes = sorted(g.nodes)
    xy = np.asarray(nodes)
    out: list[tuple[shapely.LineString, list[str], list]] = []
    if opts.od:
        for k, (lo0, la0, lo1, la1) in enumerate(opts.od):
            ends = []
            for lon, lat in ((lo0, la0), (lo1, la1)):
                px, py = box.project(lon, lat)
                ends.append(nodes[int(np.argmin(np.hypot(xy[:, 0] - px, xy[:, 1] - py)))])
            path = None if ends[0] == ends[1] else nx.shortest_path(g, ends[0], ends[1],
                                                                      weight="length")
            got = None if path is None else _route(g, path, opts, obstacles, walls)
            if got is None:
                raise ConfigError(f"--od[{k}]: {lo0:g},{la0:g},{lo1:g},{la1:g} has no route that "
                                  f"keeps {opts.clearance_m:g} m from the buildings between "
                                  "the road nodes nearest to its points; allowed: points "
                                  "near two different roads of the box")
            out.append((*got, path))
        return out
    x0, y0, x1, y1 = box.extent
    least = opts.min_route_m if opts.min_route_m is not None else min(x1 - x0, y1 - y0) / 2
    rng = stream(opts.seed, "osm-routes")
    seen: set[tuple] = set()
    for _ in range(50 * opts.routes):
        if len(out) == opts.routes:
            break
        i, j = rng.choice(len(nodes), 2, replace=False).tolist()
        if math.dist(nodes[i], nodes[j]) < least or (i, j) in seen:
            continue
        seen.add((i, j))
        path = nx.shortest_path(g, nodes[i], nodes[j], weight="length")
        got = _route(g, path, opts, obstacles, walls)
        if got is not None and all(not got[0].equals(r[0]) for r in out):
            out.append((*got, path))
    if not out:
        raise ConfigError(f"--bbox: no route of at least {least:.0f} m keeps "
                          f"{opts.clearance_m:g} m from the buildings in the box's road "
                          "network; allowed: a larger box, a smaller --min-route or "
                          "--clearance")
    return out


def _sites(footprints: list[_Footprint], g, opts: OsmOptions,
           obstacles: shapely.STRtree) -> list[dict[str, Any]]:
    """The candidate sites as GeoJSON properties and points."""
    cap = {} if opts.capacity is None else {"capacity": opts.capacity}
    out = []
    if opts.sites == "rooftops":
        ranked = sorted(footprints, key=lambda f: (f.height_m is None, -(f.height_m or 0.0),
                                                  -f.polygon.area, f.osm_id))
        seen: set[int] = set()
        for f in ranked:
            if len(out) == opts.site_count:
                break
            if f.osm_id in seen:
                continue
            seen.add(f.osm_id)
            p = shapely.set_precision(f.polygon.point_on_surface(), _GRID)
            extra = {} if f.height_m is None else {"height_m": round(f.height_m, 2)}
            out.append({"name": f"roof-{f.osm_id}", "kind": "rooftop", **extra, **cap,
                        "xy": (p.x, p.y)})
        return out
    spacing = opts.site_spacing_m
    done: set[frozenset] = set()
    kept: list[tuple[float, float]] = []
    for u, v, data in sorted(g.edges(data=True), key=lambda e: (e[0], e[1])):
        if frozenset((u, v)) in done:
            continue
        done.add(frozenset((u, v)))
        line = shapely.LineString(data["xy"])
        side = shapely.offset_curve(line, -2 * opts.lane_offset_m) if opts.lane_offset_m \
            else line
        if side.geom_type != "LineString" or side.is_empty:
            side = line
        for s in np.arange(spacing / 2, line.length, spacing):
            p = side.interpolate(s * side.length / line.length)
            if obstacles.query(p, predicate="intersects").size:
                p = line.interpolate(s)
            xy = (round(p.x, 2), round(p.y, 2))
            if all(math.dist(xy, q) >= 0.75 * spacing for q in kept):
                kept.append(xy)
    for k, xy in enumerate(kept):
        out.append({"name": f"road-{k}", "kind": "roadside", **cap, "xy": xy})
    return out


def _feature(role: str, geometry: dict[str, Any], **props: Any) -> dict[str, Any]:
    return {"type": "Feature", "properties": {"role": role, **props}, "geometry": geometry}


def import_osm(extract: str | Path, opts: OsmOptions) -> tuple[dict[str, Any], dict[str, Any]]:
    """A district document of ``opts.bbox`` from an OpenStreetMap extract.

    Returns
    -------
    doc : dict
        The GeoJSON district (metres, UTM coordinates), already accepted by
        :func:`~emcsim.world.district.parse_district`.
    summary : dict
        ``footprints`` (pyrosm's buildings in the box), ``buildings`` (after merging),
        ``holes``, ``routes`` (name, length in metres, streets), ``sites``, ``extent_m``
        (width, height) and ``epsg``.

    Raises
    ------
    ConfigError
        One line: an unreadable extract, a bad box, no building, no drivable road, no route.
    """
    extract = Path(extract)
    box = _utm_box(opts.bbox)
    osm = _read(extract, box)
    footprints = _footprints(osm, box)
    buildings = _merged(footprints)
    tree = shapely.STRtree(buildings)
    x0, y0, x1, y1 = box.extent
    walls = shapely.box(x0, y0, x1, y1).exterior
    g = _road_graph(osm, box, tree, opts)
    routes = _routes(g, box, opts, tree, walls)
    sites = _sites(footprints, g, opts, tree)
    feats = [_feature("obstacle", shapely.geometry.mapping(p)) for p in buildings]
    node_id = {v: f"n{k}" for k, v in enumerate(sorted(g.nodes))}
    edge_id = {(u, v): f"e{k}" for k, (u, v) in enumerate(sorted(g.edges))}
    summary_routes = []
    for k, (line, streets, path) in enumerate(routes):
        name = f"r{k + 1}"
        feats.append(_feature("route", {"type": "LineString",
                                        "coordinates": [list(c) for c in line.coords]},
                              route=name, length_m=round(line.length, 1), streets=streets,
                              edges=[edge_id[e] for e in zip(path, path[1:], strict=False)]))
        summary_routes.append({"name": name, "length_m": line.length, "streets": streets})
    for (u, v), eid in edge_id.items():
        data = g[u][v]
        feats.append(_feature("road", {"type": "LineString", "coordinates": [
            [float(x), float(y)] for x, y in data["xy"]]}, id=eid, **{
            "from": node_id[u], "to": node_id[v]}, name=data["name"],
            length_m=round(data["length"], 2)))
    for s in sites:
        props = {k: v for k, v in s.items() if k != "xy"}
        feats.append(_feature("site", {"type": "Point", "coordinates": list(s["xy"])}, **props))
    digest = hashlib.sha256(extract.read_bytes()).hexdigest()
    options = {k: (list(map(list, v)) if k == "od" else list(v) if isinstance(v, tuple)
                   else v) for k, v in dataclasses.asdict(opts).items()}
    doc = {
        "type": "FeatureCollection",
        "crs": {"type": "name", "properties": {"name": f"urn:ogc:def:crs:EPSG::{box.epsg}"}},
        "emcsim": {"unit": "m", "extent": list(box.extent), "lane_offset": opts.lane_offset_m},
        "properties": {
            "source": {"extract": extract.name, "sha256": digest, "bbox": list(opts.bbox),
                       "reader": "pyrosm"},
            "license": LICENSE, "license_url": LICENSE_URL, "attribution": ATTRIBUTION,
            "crs": f"EPSG:{box.epsg}", "generator": "emcsim import osm",
            "options": options, "footprints": len(footprints), "buildings": len(buildings),
        },
        "features": feats,
    }
    parse_district(doc, "the imported district")  # what emcsim reads back, checked here
    summary = {"footprints": len(footprints), "buildings": len(buildings),
               "holes": sum(len(p.interiors) for p in buildings), "routes": summary_routes,
               "roads": len(edge_id),
               "sites": len(sites), "extent_m": [x1 - x0, y1 - y0], "epsg": box.epsg}
    return doc, summary
