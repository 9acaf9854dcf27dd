"""The global reference path: RRT* with shortcut smoothing, and its exact optimum.

Paper section III-A2: "The reference path is established using the RRT*
algorithm". :func:`plan_reference` implements RRT* (Karaman & Frazzoli, 2011)
from the map's start to its destination in the unit square:

* **Configuration space.** Every obstacle box is grown by ``inflation`` on
  each side (the set ``shapely.buffer(box, inflation, join_style="mitre")``:
  square corners, not the rounded Minkowski sum with a disc). The walls are
  respected by keeping every node in the convex square
  ``[inflation, 1 - inflation]^2``, so every edge stays in it too.
* **Collision tests are exact.** A node is tested with
  :func:`shapely.intersects_xy` and an edge with :func:`shapely.intersects` of
  a :class:`shapely.LineString` against the prepared union of the grown boxes
  (GEOS robust predicates, no sampling along the edge). Touching the grown
  boundary counts as a collision.
* **Parameters** (:class:`~emcsim.config.ReferenceConfig`): ``iterations``
  samples; a sample is the destination with probability ``goal_bias``, else
  uniform in the free square; the nearest node is *steered* towards it by at
  most ``step``; the new node takes the cheapest collision-free parent among
  the nodes within ``rewire_radius`` (fixed radius, not the shrinking
  ``gamma (log n / n)^(1/2)`` ball), and then rewires those neighbours through
  itself where that is cheaper (the cost change is propagated to the
  rewired subtree).
* **Goal connection.** After the iterations, the node with the least
  ``cost + |node - goal|`` whose straight segment to the destination is
  collision-free is joined to the destination.
* **Shortcut smoothing** (deterministic, one pass): starting at waypoint
  ``i = 0``, the farthest later waypoint ``j`` that ``i`` sees with a
  collision-free segment is kept and the search continues from ``j``.
* **Retries.** If no node reaches the destination, the tree keeps growing
  until it has had twice the samples, up to three times (``iterations * 2**k``
  samples in all, ``k = 1..3``); then :class:`NoReferencePathError` (a
  ``ConfigError`` naming ``reference.iterations``, and a ``RuntimeError``). If
  start and destination are not connected at all in the inflated space (checked
  first with :func:`visibility_shortest_path`), it comes at once.
* **Determinism.** All draws come from ``stream(map_id, "reference")``: the
  same map gives the same path on every run and machine.

The smoothed polyline is resampled at constant arc-length spacing
``spacing`` (:attr:`ReferencePath.points`).

:func:`visibility_shortest_path` computes the exact shortest path in the same
configuration space (grown boxes as polygons, the same walls) on the
visibility graph; it is a lower bound of the RRT* length and is used to judge
its quality (``analysis/reference_quality.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.polygon import orient

from emcsim.config import ConfigError, ReferenceConfig
from emcsim.rng import stream
from emcsim.world.maps import Map

__all__ = ["NoReferencePathError", "ReferencePath", "Wording", "inflated_geometry",
           "plan_reference", "visibility_shortest_path"]


@dataclass(frozen=True)
class Wording:
    """How a planning error names lengths and the world: in the units the scenario was
    written in (:meth:`emcsim.config.Scenario.in_map_units` converts them for the planner).

    ``per_map_unit`` declared units per map unit and ``unit`` their suffix (``" m"``);
    ``place`` names the world (``"route 'east' in district.geojson"``; by default
    ``"map <id> (world.map_id)"``); ``seeded`` tells whether another seeded map is a way out.
    """

    per_map_unit: float = 1.0
    unit: str = ""
    place: str = ""
    seeded: bool = True

    def length(self, v: float) -> str:
        """A map-unit length as declared."""
        return f"{v}" if self.per_map_unit == 1.0 else f"{v * self.per_map_unit:g}{self.unit}"

    def point(self, p) -> str:
        """A map-unit point as declared."""
        return "(" + ", ".join(f"{float(v) * self.per_map_unit:g}" for v in p) + ")" \
            + self.unit

    def where(self, map_id: int) -> str:
        """The world named."""
        return self.place or f"map {map_id} (world.map_id)"


class NoReferencePathError(ConfigError, RuntimeError):
    """The scenario's map and ``[reference]`` settings give no reference path.

    A :class:`~emcsim.config.ConfigError` (bad input: the message names the field to
    change), and a :class:`RuntimeError` as it was before, for callers that catch that.
    It keeps what went wrong (``kind``, map-unit ``values``) so that :meth:`worded` can
    say it again in the scenario's own units.
    """

    def __init__(self, kind: str, values: dict, wording: Wording = Wording()) -> None:
        self.kind, self.values, self.wording = kind, values, wording
        super().__init__(_no_path_message(kind, values, wording))

    def __reduce__(self):  # pickled by its parts (process pools send it back)
        return (type(self), (self.kind, self.values, self.wording))

    def worded(self, wording: Wording) -> NoReferencePathError:
        """The same error, its message in ``wording``."""
        return type(self)(self.kind, self.values, wording)


def _no_path_message(kind: str, v: dict, w: Wording) -> str:
    where = w.where(v["map_id"])
    inflation = w.length(v["inflation"])
    if kind == "endpoint":
        more = ", a larger world.clear_radius or another map" if w.seeded else ""
        return (f"reference.inflation: {inflation} puts the {v['name']} {w.point(v['point'])} "
                f"of {where} within the inflation of a wall or an obstacle; allowed: a "
                f"smaller inflation{more}")
    if kind == "disconnected":
        more = " or another map" if w.seeded else ""
        return (f"reference.inflation: {inflation} leaves no collision-free path from the "
                f"start {w.point(v['start'])} to the destination {w.point(v['goal'])} of "
                f"{where} (not connected with obstacles inflated this much); allowed: a "
                f"smaller inflation{more}")
    more = " or another map" if w.seeded else ""
    return (f"reference.iterations: {v['iterations']} is too few for {where}: RRT* found no "
            f"path from {w.point(v['start'])} to {w.point(v['goal'])} with inflation "
            f"{inflation} in {_MAX_RETRIES} retries (up to {v['tried']} iterations); "
            f"allowed: more iterations (the default 4000){more}")


_MAX_RETRIES = 3
_EPS = 1e-12


@dataclass(frozen=True, eq=False)
class ReferencePath:
    """A planned reference path.

    Attributes
    ----------
    waypoints : ndarray, shape (n, 2), float64
        Vertices of the planner's (shortcut-smoothed) polyline, ``waypoints[0]``
        is the start and ``waypoints[-1]`` the destination.
    points : ndarray, shape (m, 2), float64
        The polyline resampled at constant arc-length spacing ``cfg.spacing``;
        ``points[0]`` is the start and ``points[-1]`` the destination exactly
        (the last spacing may be shorter).
    cumlen : ndarray, shape (m,), float64
        Arc length along the polyline at each of ``points``; ``cumlen[0] == 0``
        and ``cumlen[-1] == length``.
    length : float
        Total length of the polyline, map units.
    """

    waypoints: np.ndarray
    points: np.ndarray
    cumlen: np.ndarray
    length: float


def inflated_geometry(m: Map, inflation: float) -> shapely.Geometry:
    """Return the union of the obstacles (boxes and polygons) grown by ``inflation``.

    Parameters
    ----------
    m : Map
        The map.
    inflation : float
        Growth of every side, map units (square corners: mitre join).

    Returns
    -------
    shapely.Geometry
        A (Multi)Polygon, possibly empty; not clipped to the unit square.
    """
    parts = []
    if len(m.obstacles):
        grown = m.obstacles + np.array([-inflation, -inflation, inflation, inflation])
        parts = list(shapely.box(*grown.T))
    # polygons grow with mitred corners, as the boxes do
    parts += [shapely.buffer(p, inflation, join_style="mitre") for p in m.polygons]
    if not parts:
        return shapely.MultiPolygon()
    return shapely.union_all(parts)


def _segments(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """LineStrings from ``a`` (k, 2) or (2,) to ``b`` (k, 2)."""
    a = np.broadcast_to(a, b.shape)
    return shapely.linestrings(np.stack([a, b], axis=1))


def _free(geom: shapely.Geometry, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact test of segments ``a -> b``: True where they miss ``geom``."""
    return ~shapely.intersects(geom, _segments(a, b)) if len(b) else np.zeros(0, bool)


def _check_endpoints(m: Map, geom: shapely.Geometry, inflation: float) -> None:
    for name, p in (("start", m.start), ("goal", m.goal)):
        inside = np.all(p >= inflation) and p[0] <= m.width - inflation and \
            p[1] <= m.height - inflation
        if not inside or shapely.intersects_xy(geom, p[0], p[1]):
            raise NoReferencePathError("endpoint", {
                "map_id": m.map_id, "inflation": inflation, "name": name,
                "point": tuple(float(v) for v in p)})


def _xy(p: np.ndarray) -> tuple[float, ...]:
    return tuple(float(v) for v in p)


class _Tree:
    """An RRT* tree in arrays; :meth:`grow` may be called again to extend it."""

    def __init__(self, m: Map, geom: shapely.Geometry, cfg: ReferenceConfig,
                 rng: np.random.Generator) -> None:
        self.geom, self.cfg, self.rng = geom, cfg, rng
        self.width, self.height = m.width, m.height
        self.goal = np.asarray(m.goal, dtype=np.float64)
        self.nodes = np.asarray(m.start, dtype=np.float64).reshape(1, 2).copy()
        self.parent = np.full(1, -1, dtype=np.int64)
        self.cost = np.zeros(1)
        self.children: list[list[int]] = [[]]
        self.n = 1

    def _reserve(self, extra: int) -> None:
        pad = self.n + extra - len(self.cost)
        if pad > 0:
            self.nodes = np.vstack([self.nodes, np.empty((pad, 2))])
            self.parent = np.append(self.parent, np.full(pad, -1, dtype=np.int64))
            self.cost = np.append(self.cost, np.zeros(pad))

    def grow(self, iterations: int) -> None:
        """Draw ``iterations`` samples; extend and rewire the tree."""
        cfg, geom, rng = self.cfg, self.geom, self.rng
        lo = cfg.inflation
        if self.width == self.height:  # the square (the seeded maps): scalar bounds
            hi: float | np.ndarray = self.width - cfg.inflation
        else:
            hi = np.array([self.width, self.height]) - cfg.inflation
        radius = cfg.rewire_radius
        self._reserve(iterations)
        nodes, parent, cost, children = self.nodes, self.parent, self.cost, self.children
        for _ in range(iterations):
            n = self.n
            q = self.goal if rng.random() < cfg.goal_bias else rng.uniform(lo, hi, 2)
            diff = nodes[:n] - q
            d2 = np.einsum("ij,ij->i", diff, diff)
            near = int(np.argmin(d2))
            dist = float(np.sqrt(d2[near]))
            if dist < _EPS:
                continue
            t = min(1.0, cfg.step / dist)
            new = nodes[near] + (q - nodes[near]) * t
            if shapely.intersects_xy(geom, new[0], new[1]):
                continue
            # Neighbours of `new` lie within radius + |q - new| of q (one pass over nodes).
            reach = radius + (1.0 - t) * dist + 1e-9
            pre = np.flatnonzero(d2 <= reach * reach)
            dn_pre = np.linalg.norm(nodes[pre] - new, axis=1)
            sel = ((dn_pre <= radius) | (pre == near)) & (dn_pre > _EPS)
            nb, dn = pre[sel], dn_pre[sel]
            if len(nb) == 0:
                continue
            # Choose parent: cheapest candidate first, exact edge tests in chunks.
            through = cost[nb] + dn
            order = np.argsort(through, kind="stable")
            best = -1
            for s in range(0, len(order), 16):
                chunk = order[s:s + 16]
                ok = np.flatnonzero(_free(geom, new, nodes[nb[chunk]]))
                if len(ok):
                    best = int(chunk[ok[0]])
                    break
            if best < 0:
                continue
            k = n
            nodes[k] = new
            parent[k] = nb[best]
            cost[k] = through[best]
            children[nb[best]].append(k)
            children.append([])
            self.n = n + 1
            # Rewire the neighbours that become cheaper through the new node.
            better = cost[k] + dn < cost[nb] - _EPS
            better[best] = False
            cand, dc = nb[better], dn[better]
            if len(cand) == 0:
                continue
            ok = _free(geom, new, nodes[cand])
            for j, d in zip(cand[ok].tolist(), dc[ok].tolist(), strict=True):
                delta = cost[k] + d - cost[j]
                children[parent[j]].remove(j)
                parent[j] = k
                children[k].append(j)
                stack = [j]
                while stack:
                    u = stack.pop()
                    cost[u] += delta
                    stack.extend(children[u])

    def connect_goal(self) -> np.ndarray | None:
        """Join the cheapest node that sees the goal; return the path or None."""
        n, nodes, goal = self.n, self.nodes[:self.n], self.goal
        dg = np.linalg.norm(nodes - goal, axis=1)
        ok = dg <= _EPS
        ok[~ok] = _free(self.geom, goal, nodes[~ok])
        if not ok.any():
            return None
        i = int(np.argmin(np.where(ok, self.cost[:n] + dg, np.inf)))
        path = [goal] if dg[i] > _EPS else []
        while i >= 0:
            path.append(nodes[i])
            i = int(self.parent[i])
        out = np.array(path[::-1], dtype=np.float64)
        out[-1] = goal
        return out


def _shortcut(geom: shapely.Geometry, w: np.ndarray) -> np.ndarray:
    """Greedy farthest-visible shortcut pass over a collision-free polyline."""
    keep, i = [0], 0
    while i < len(w) - 1:
        js = np.arange(i + 1, len(w))
        ok = _free(geom, w[i], w[js])
        ok[0] = True  # an edge of the planner's path, already tested
        i = int(js[np.flatnonzero(ok)[-1]])
        keep.append(i)
    return w[keep].copy()


def _tighten(geom: shapely.Geometry, w: np.ndarray, spacing: float,
             rounds: int = 3) -> np.ndarray:
    """String pulling: densify the polyline at ``spacing`` and shortcut it again, a few
    rounds (each never lengthens it; the path tends to the taut one within ``spacing``).
    Used for districts, whose long straight streets leave RRT*'s zig-zags that one
    shortcut pass cannot remove; the seeded maps keep the single pass (their records)."""
    for _ in range(rounds):
        dense, _, _ = _resample(w, spacing)
        shorter = _shortcut(geom, dense)
        if _length(shorter) >= _length(w) - 1e-12:
            break
        w = shorter
    return w


def _length(w: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(w, axis=0), axis=1)))


def _resample(w: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray, float]:
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    vert = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(vert[-1])
    s = spacing * np.arange(int(np.floor(length / spacing)) + 1)
    s = s[s < length - 1e-9 * max(spacing, 1.0)]
    s = np.append(s, length)
    pts = np.column_stack([np.interp(s, vert, w[:, 0]), np.interp(s, vert, w[:, 1])])
    pts[0], pts[-1] = w[0], w[-1]
    return pts, s, length


def reference_from_line(line: np.ndarray, spacing: float) -> ReferencePath:
    """A given polyline (a district's route) as the reference path, resampled at
    ``spacing`` (no planning)."""
    keep = np.r_[True, np.linalg.norm(np.diff(line, axis=0), axis=1) > 0]
    waypoints = np.ascontiguousarray(line[keep], dtype=np.float64)
    points, cumlen, length = _resample(waypoints, spacing)
    return ReferencePath(waypoints=waypoints, points=points, cumlen=cumlen, length=length)


def plan_reference(m: Map, cfg: ReferenceConfig) -> ReferencePath:
    """Plan the reference path of a map with RRT* and shortcut smoothing.

    Parameters
    ----------
    m : Map
        The map; ``m.map_id`` seeds the stream ``"reference"``.
    cfg : ReferenceConfig
        ``iterations``, ``step``, ``rewire_radius``, ``goal_bias``,
        ``inflation`` (growth of every obstacle side; nodes stay in the world's extent
        shrunk by it) and ``spacing`` of the resampling.

    Returns
    -------
    ReferencePath
        Waypoints ``(n, 2)`` of the smoothed path, its resampling ``(m, 2)``,
        the arc lengths ``(m,)`` and the total length.

    Raises
    ------
    NoReferencePathError
        (a ConfigError and a RuntimeError) if the start or the destination lies
        within the inflation of an obstacle or a wall, the start and the
        destination are not connected in the inflated space, or no path is found
        with ``iterations * 2**k`` samples, ``k = 0..3``. The message names the
        field to change and the map id.
    """
    geom = inflated_geometry(m, cfg.inflation)
    shapely.prepare(geom)
    _check_endpoints(m, geom, cfg.inflation)
    # Fail fast where even the exact optimum (which may touch the grown
    # boundary) finds no way through: no number of samples would help.
    try:
        if m.unit_square:
            visibility_shortest_path(m, cfg.inflation)
        else:  # a district: O(corners^2) visibility is too dear; the free space's pieces
            _connected_free(m, geom, cfg.inflation)
    except ValueError:
        raise NoReferencePathError("disconnected", {
            "map_id": m.map_id, "inflation": cfg.inflation, "start": _xy(m.start),
            "goal": _xy(m.goal)}) from None
    rng = stream(m.map_id, "reference")
    tree = _Tree(m, geom, cfg, rng)
    tree.grow(cfg.iterations)
    path = tree.connect_goal()
    iterations = cfg.iterations
    for _retry in range(_MAX_RETRIES):
        if path is not None:
            break
        tree.grow(iterations)  # the tree keeps growing: its budget doubles
        iterations *= 2
        path = tree.connect_goal()
    if path is None:
        raise NoReferencePathError("iterations", {
            "map_id": m.map_id, "inflation": cfg.inflation, "iterations": cfg.iterations,
            "tried": iterations, "start": _xy(m.start), "goal": _xy(m.goal)})
    waypoints = _shortcut(geom, path)
    if not m.unit_square:  # districts: pull the path taut around the building corners
        waypoints = _tighten(geom, waypoints, cfg.step / 10, rounds=5)
    points, cumlen, length = _resample(waypoints, cfg.spacing)
    return ReferencePath(waypoints=waypoints, points=points, cumlen=cumlen, length=length)


def _connected_free(m: Map, geom: shapely.Geometry, inflation: float) -> None:
    """Raise ValueError unless one piece of the free space (the extent shrunk by
    ``inflation`` less the grown obstacles ``geom``) holds both the start and the goal."""
    room = shapely.box(inflation, inflation, m.width - inflation, m.height - inflation)
    for piece in shapely.get_parts(shapely.difference(room, geom)):
        if shapely.intersects_xy(piece, *m.start):
            if shapely.intersects_xy(piece, *m.goal):
                return
            break
    raise ValueError(f"map {m.map_id}: no path from start to goal with inflation {inflation}")


def _reflex_vertices(free: shapely.Geometry) -> np.ndarray:
    """Vertices where the free space's interior angle exceeds 180 degrees.

    These are the convex corners of the blocked set (grown obstacles and walls),
    including the points where a grown obstacle meets the wall square.
    """
    out = [np.zeros((0, 2))]
    for poly in shapely.get_parts(free):
        poly = orient(poly, sign=1.0)  # exterior CCW, holes CW: free side on the left
        for ring in [poly.exterior, *poly.interiors]:
            c = np.asarray(ring.coords)[:-1]
            if len(c) < 3:
                continue
            prev = c - np.roll(c, 1, axis=0)
            nxt = np.roll(c, -1, axis=0) - c
            cross = prev[:, 0] * nxt[:, 1] - prev[:, 1] * nxt[:, 0]
            out.append(c[cross < 0.0])
    return np.concatenate(out)


def visibility_shortest_path(m: Map, inflation: float) -> tuple[np.ndarray, float]:
    """Exact shortest start-to-goal path among the grown obstacles.

    The configuration space is that of :func:`plan_reference`: obstacle boxes
    grown by ``inflation`` (square corners) and the wall square
    ``[inflation, 1 - inflation]^2``. The free space ``F`` is that square less
    the grown boxes; the nodes of the visibility graph are the start, the goal
    and the reflex vertices of ``F`` (the convex corners of the grown obstacle
    union, of its holes, and where it meets the walls); two nodes are joined
    when ``F`` covers the segment between them (exact GEOS predicate: touching
    a vertex or running along an edge is allowed), weighted by its Euclidean
    length. Dijkstra (:func:`networkx.shortest_path`) gives the optimum, a
    lower bound of every path that keeps out of the grown boxes.

    Parameters
    ----------
    m : Map
        The map.
    inflation : float
        Growth of every obstacle side and distance kept from the walls.

    Returns
    -------
    path : ndarray, shape (k, 2), float64
        The polyline from ``m.start`` to ``m.goal``.
    length : float
        Its length, map units.

    Raises
    ------
    ValueError
        If the start or the goal is blocked or no path exists.
    """
    geom = inflated_geometry(m, inflation)
    _check_endpoints(m, geom, inflation)
    room = shapely.box(inflation, inflation, m.width - inflation, m.height - inflation)
    free = shapely.difference(room, geom)
    shapely.prepare(free)
    corners = np.unique(_reflex_vertices(free), axis=0)
    pts = np.vstack([m.start, m.goal, corners]).astype(np.float64)  # start 0, goal 1
    iu, ju = np.triu_indices(len(pts), k=1)
    vis = shapely.covers(free, _segments(pts[iu], pts[ju]))
    w = np.linalg.norm(pts[iu] - pts[ju], axis=1)
    import networkx as nx  # here, not at import: a reference path is built once a map and
    # then read from the disk cache, and networkx is a tenth of a worker's imports

    g = nx.Graph()
    g.add_nodes_from(range(len(pts)))
    g.add_weighted_edges_from(np.column_stack([iu[vis], ju[vis], w[vis]]).tolist())
    try:
        idx = nx.shortest_path(g, 0, 1, weight="weight", method="dijkstra")
    except nx.NetworkXNoPath:
        raise ValueError(f"map {m.map_id}: no path from start to goal with inflation "
                         f"{inflation}") from None
    path = pts[[int(i) for i in idx]]
    length = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    return path, length
