"""Polygon obstacles for the numba kernels: edge arrays, exact distance, line of sight.

Districts (``emcsim/world/district.py``) have polygon buildings, with holes. The kernels
take them as flat arrays, built once by :func:`polygon_arrays`:

- ``edges``, shape (E, 4): every ring edge ``(x0, y0, x1, y1)`` of every polygon, exterior
  and holes;
- ``offsets``, shape (P + 1,): polygon ``p``'s edges are ``edges[offsets[p]:offsets[p+1]]``.

A point is inside polygon ``p`` when a ray from it crosses that polygon's edges an odd number
of times (even-odd rule over all its rings, so a hole is outside). The signed distance is
the distance to the nearest edge, negative inside an obstacle.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely

from emcsim._jit import nb

__all__ = ["boxed_polygon_distance", "polygon_arrays", "polygon_boxes", "polygon_signed_distance",
           "polygons_signed_distance", "segment_hits_polygons", "segment_hits_some"]


def polygon_arrays(polygons: Sequence[shapely.Polygon]) -> tuple[np.ndarray, np.ndarray]:
    """The ``(edges, offsets)`` arrays of ``polygons`` (see the module docstring)."""
    edges: list[np.ndarray] = []
    offsets = [0]
    for p in polygons:
        for ring in (p.exterior, *p.interiors):
            c = np.asarray(ring.coords, dtype=np.float64)[:, :2]
            edges.append(np.hstack([c[:-1], c[1:]]))
        offsets.append(offsets[-1] + sum(len(r.coords) - 1 for r in (p.exterior,
                                                                       *p.interiors)))
    e = np.vstack(edges) if edges else np.empty((0, 4))
    return np.ascontiguousarray(e), np.asarray(offsets, dtype=np.int64)


def polygon_boxes(edges: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Bounding box ``(xmin, ymin, xmax, ymax)`` of every polygon, shape (P, 4)."""
    out = np.empty((len(offsets) - 1, 4))
    for p in range(len(offsets) - 1):
        e = edges[offsets[p]:offsets[p + 1]]
        out[p] = (min(e[:, 0].min(), e[:, 2].min()), min(e[:, 1].min(), e[:, 3].min()),
                  max(e[:, 0].max(), e[:, 2].max()), max(e[:, 1].max(), e[:, 3].max()))
    return np.ascontiguousarray(out)


@nb.njit(cache=True)
def _segment_distance2(px: float, py: float, x0: float, y0: float, x1: float,
                       y1: float) -> float:
    dx, dy = x1 - x0, y1 - y0
    ll = dx * dx + dy * dy
    t = 0.0 if ll == 0.0 else ((px - x0) * dx + (py - y0) * dy) / ll
    t = min(max(t, 0.0), 1.0)
    qx, qy = x0 + t * dx - px, y0 + t * dy - py
    return qx * qx + qy * qy


@nb.njit(cache=True)
def _scan(px: float, py: float, edges: np.ndarray, lo: int, hi: int,
          best: float) -> tuple[float, bool]:
    """The least squared edge distance of ``edges[lo:hi]`` (at most ``best``) and whether
    a ray from the point crosses them an odd number of times."""
    crossing = False
    for k in range(lo, hi):
        x0, y0, x1, y1 = edges[k, 0], edges[k, 1], edges[k, 2], edges[k, 3]
        d2 = _segment_distance2(px, py, x0, y0, x1, y1)
        if d2 < best:
            best = d2
        if (y0 > py) != (y1 > py):
            xc = x0 + (py - y0) * (x1 - x0) / (y1 - y0)
            if px < xc:
                crossing = not crossing
    return best, crossing


@nb.njit(cache=True)
def polygon_signed_distance(px: float, py: float, edges: np.ndarray,
                            offsets: np.ndarray) -> float:
    """Signed distance of ``(px, py)`` to the polygons (inf without any); negative inside."""
    best = np.inf
    inside = False
    for p in range(offsets.shape[0] - 1):
        best, crossing = _scan(px, py, edges, offsets[p], offsets[p + 1], best)
        inside = inside or crossing
    d = np.sqrt(best)
    return -d if inside else d


@nb.njit(cache=True)
def polygons_signed_distance(points: np.ndarray, edges: np.ndarray,
                             offsets: np.ndarray) -> np.ndarray:
    """:func:`polygon_signed_distance` of every row of ``points`` (n, 2)."""
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        out[i] = polygon_signed_distance(points[i, 0], points[i, 1], edges, offsets)
    return out


@nb.njit(cache=True)
def _orient(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> float:
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@nb.njit(cache=True)
def _on_segment(ax: float, ay: float, bx: float, by: float, px: float, py: float) -> bool:
    return min(ax, bx) <= px <= max(ax, bx) and min(ay, by) <= py <= max(ay, by)


@nb.njit(cache=True)
def _segments_meet(ax: float, ay: float, bx: float, by: float, cx: float, cy: float,
                   dx: float, dy: float) -> bool:
    d1 = _orient(cx, cy, dx, dy, ax, ay)
    d2 = _orient(cx, cy, dx, dy, bx, by)
    d3 = _orient(ax, ay, bx, by, cx, cy)
    d4 = _orient(ax, ay, bx, by, dx, dy)
    if ((d1 > 0 and d2 < 0) or (d1 < 0 and d2 > 0)) and \
            ((d3 > 0 and d4 < 0) or (d3 < 0 and d4 > 0)):
        return True
    if d1 == 0 and _on_segment(cx, cy, dx, dy, ax, ay):
        return True
    if d2 == 0 and _on_segment(cx, cy, dx, dy, bx, by):
        return True
    if d3 == 0 and _on_segment(ax, ay, bx, by, cx, cy):
        return True
    return d4 == 0 and _on_segment(ax, ay, bx, by, dx, dy)


@nb.njit(cache=True)
def segment_hits_polygons(ax: float, ay: float, bx: float, by: float, edges: np.ndarray,
                          offsets: np.ndarray) -> bool:
    """Whether the closed segment meets a polygon (crosses or touches an edge, or lies
    inside one): shapely's ``intersects`` of the segment and the polygons."""
    for k in range(edges.shape[0]):
        if _segments_meet(ax, ay, bx, by, edges[k, 0], edges[k, 1], edges[k, 2],
                          edges[k, 3]):
            return True
    return polygon_signed_distance(ax, ay, edges, offsets) < 0.0


@nb.njit(cache=True)
def _box_distance2(px: float, py: float, b: np.ndarray) -> float:
    dx = max(b[0] - px, 0.0, px - b[2])
    dy = max(b[1] - py, 0.0, py - b[3])
    return dx * dx + dy * dy


@nb.njit(cache=True)
def boxed_polygon_distance(px: float, py: float, edges: np.ndarray, offsets: np.ndarray,
                            pbox: np.ndarray) -> float:
    """:func:`polygon_signed_distance` that skips the polygons whose bounding box
    ``pbox`` (:func:`polygon_boxes`) is farther than the nearest edge found so far (and
    does not hold the point): the polygon of the nearest box is scanned first."""
    n = offsets.shape[0] - 1
    first = 0
    lb = np.inf
    for p in range(n):
        d2 = _box_distance2(px, py, pbox[p])
        if d2 < lb:
            lb = d2
            first = p
    best, inside = _scan(px, py, edges, offsets[first], offsets[first + 1], np.inf)
    for p in range(n):
        if p == first:
            continue
        d2 = _box_distance2(px, py, pbox[p])
        if d2 > 0.0 and d2 > best:
            continue  # no nearer edge, and the point is outside it
        best, crossing = _scan(px, py, edges, offsets[p], offsets[p + 1], best)
        inside = inside or crossing
    d = np.sqrt(best)
    return -d if inside else d


@nb.njit(cache=True)
def segment_hits_some(ax: float, ay: float, bx: float, by: float, edges: np.ndarray,
                      offsets: np.ndarray, pbox: np.ndarray, which: np.ndarray) -> bool:
    """:func:`segment_hits_polygons` against the polygons ``which`` only (indices), each
    first rejected by its bounding box."""
    x0, x1 = min(ax, bx), max(ax, bx)
    y0, y1 = min(ay, by), max(ay, by)
    for q in range(which.shape[0]):
        p = which[q]
        b = pbox[p]
        if b[0] > x1 or b[2] < x0 or b[1] > y1 or b[3] < y0:
            continue
        for k in range(offsets[p], offsets[p + 1]):
            if _segments_meet(ax, ay, bx, by, edges[k, 0], edges[k, 1], edges[k, 2],
                              edges[k, 3]):
                return True
        _, crossing = _scan(ax, ay, edges, offsets[p], offsets[p + 1], np.inf)
        if crossing:
            return True  # wholly inside it
    return False
