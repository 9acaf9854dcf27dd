"""Edge-server placement strategies on a map.

Paper V-B places the servers "following a Voronoi diagram ... equally dividing
the 1 x 1 map into multiple edge cloud regions". :func:`place_voronoi` reads
that as a centroidal Voronoi tessellation (Lloyd's algorithm), started from
:func:`place_uniform`. Strategies are looked up by name in :data:`PLACEMENTS`. On a
district both work over its extent ``[0, width] x [0, height]`` (map units); servers on a
district's own sites are :mod:`emcsim.network.layout`'s (``network.placement = "sites"``).
"""

from __future__ import annotations

import weakref
from collections.abc import Callable

import numpy as np
import shapely

from emcsim.world.maps import Map

__all__ = ["place_uniform", "place_voronoi", "voronoi_regions", "PLACEMENTS", "FREE_MARGIN"]

FREE_MARGIN = 1e-4
"""Distance (map units) from obstacles and walls at which a centroid that fell
inside an obstacle is put back into free space."""

_UNIT = shapely.box(0.0, 0.0, 1.0, 1.0)

#: Whether GEOS can give a Voronoi diagram's cells in the order of its sites (GEOS >= 3.12,
#: shapely >= 2.1); without, :func:`voronoi_regions` matches cells to sites by containment.
_ORDERED = shapely.geos_version >= (3, 12, 0)


def place_uniform(m: Map, n: int, rng: np.random.Generator) -> np.ndarray:
    """Uniform positions in the free space of the map's extent.

    Candidates are drawn in rounds of ``max(n, 16)`` points, ``rng.random((k, 2))``
    (times ``(width, height)`` on a district); those with ``m.exact_distance > 0``
    (outside every obstacle, strictly inside the walls) are kept in draw order until ``n``
    are found.

    Parameters
    ----------
    m : Map
    n : int
        Number of points, ``>= 0``.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (n, 2)
    """
    if n < 0:
        raise ValueError(f"n: {n!r} is negative; allowed: an int >= 0")
    out = np.empty((0, 2))
    k = max(n, 16)
    for _round in range(10_000):
        if len(out) >= n:
            break
        cand = rng.random((k, 2))
        if not m.unit_square:
            cand *= (m.width, m.height)
        out = np.concatenate([out, cand[m.exact_distance(cand) > 0.0]])
    else:
        raise RuntimeError(f"place_uniform: found {len(out)} of {n} free points; "
                           f"map {m.map_id} has almost no free space")
    return out[:n].copy()


def voronoi_regions(points: np.ndarray, extent: tuple[float, float] = (1.0, 1.0)
                    ) -> list[shapely.Polygon]:
    """Voronoi cell of each point, clipped to ``[0, width] x [0, height]`` (``extent``, the
    unit square by default), in point order.

    GEOS gives the cells in the order of the points (``ordered``, GEOS >= 3.12); each point
    is checked to lie in the interior of its cell. Should one not (or with an older GEOS),
    the cells are matched to the points by containment instead, which finds every point in
    exactly one cell or raises.

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        Distinct points in the extent.
    extent : tuple of float
        ``(width, height)``, map units.

    Returns
    -------
    list of shapely.Polygon
        ``regions[k]`` is the cell of ``points[k]``.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    n = len(pts)
    w, h = extent
    box = _UNIT if (w, h) == (1.0, 1.0) else shapely.box(0.0, 0.0, w, h)
    if n and (pts.min() < 0.0 or pts[:, 0].max() > w or pts[:, 1].max() > h
              or not np.isfinite(pts).all()):
        raise ValueError(f"points: {pts!r} has a point outside [0, {w:g}] x [0, {h:g}]; "
                         "allowed: points in the extent")
    srt = pts[np.lexsort((pts[:, 1], pts[:, 0]))]
    if (srt[1:] == srt[:-1]).all(axis=1).any():
        raise ValueError("points: duplicate points; allowed: distinct points")
    if n == 0:
        return []
    if n == 1:
        return [box]
    # GEOS orders the cells as the sites (``ordered``): the cell of each site is then checked
    # by one containment test a site instead of matched through a tree (the same cells)
    diagram = shapely.voronoi_polygons(shapely.multipoints(pts), extend_to=box, ordered=_ORDERED)
    cells = shapely.intersection(np.asarray(shapely.get_parts(diagram)), box)
    if _ORDERED and len(cells) == n and shapely.contains_xy(cells, pts[:, 0], pts[:, 1]).all():
        return list(cells)
    sites = shapely.points(pts)
    tree = shapely.STRtree(cells)
    site_idx, cell_idx = tree.query(sites, predicate="within")
    found = np.bincount(site_idx, minlength=n)
    if (found != 1).any():
        bad = np.flatnonzero(found != 1)
        raise ValueError(f"points: {pts[bad]!r} not in exactly one Voronoi cell; "
                         "allowed: points separated by more than rounding error")
    order = np.empty(n, dtype=np.int64)
    order[site_idx] = cell_idx
    return [cells[j] for j in order]


#: :func:`_free_region` of each map (weak keys: a map's region lives as long as the map).
_FREE: weakref.WeakKeyDictionary[Map, shapely.Geometry] = weakref.WeakKeyDictionary()


def _free_region(m: Map) -> shapely.Geometry:
    """The extent minus obstacles, eroded by :data:`FREE_MARGIN` (mitred corners), prepared;
    built once a map (every episode of a cell places its servers on the same map)."""
    region = _FREE.get(m)
    if region is None:
        region = _FREE[m] = _eroded_free_space(m, FREE_MARGIN)
        shapely.prepare(region)
    return region


def _eroded_free_space(m: Map, margin: float) -> shapely.Geometry:
    inner = shapely.box(margin, margin, m.width - margin, m.height - margin)
    if m.geometry.is_empty:
        return inner
    return inner.difference(shapely.buffer(m.geometry, margin, join_style="mitre"))


def place_voronoi(m: Map, n: int, rng: np.random.Generator, iterations: int = 30
                  ) -> np.ndarray:
    """Centroidal Voronoi placement (Lloyd's algorithm).

    Starts from :func:`place_uniform`; each iteration computes
    :func:`voronoi_regions` of the points (cells clipped to the extent,
    obstacles ignored) and moves every point to its cell's centroid. A
    centroid that is not in free space (inside an obstacle, or closer than
    :data:`FREE_MARGIN` to one or to the border) is replaced by its nearest
    point of the free space eroded by :data:`FREE_MARGIN`, i.e. projected
    just outside the obstacle's boundary. Iteration stops early when no point
    moves by more than 1e-12.

    Parameters
    ----------
    m : Map
    n : int
        Number of servers.
    rng : numpy.random.Generator
        Consumed only by the uniform start.
    iterations : int
        Lloyd iterations, ``>= 0``.

    Returns
    -------
    ndarray, shape (n, 2)
        Points in free space.
    """
    if iterations < 0:
        raise ValueError(f"iterations: {iterations!r} is negative; allowed: an int >= 0")
    pts = place_uniform(m, n, rng)
    if n < 1:
        return pts
    free = _free_region(m)
    for _it in range(iterations):
        cells = voronoi_regions(pts, (m.width, m.height))
        cent = shapely.get_coordinates(shapely.centroid(cells))
        bad = np.flatnonzero(~shapely.contains_xy(free, cent[:, 0], cent[:, 1]))
        if len(bad):  # each one's nearest point of ``free``: its shortest line's first end
            lines = shapely.shortest_line(free, shapely.points(cent[bad]))
            if shapely.is_missing(lines).any():
                raise ValueError(f"map {m.map_id}: no free space {FREE_MARGIN:g} from its "
                                 "obstacles and walls to place servers in")
            cent[bad] = shapely.get_coordinates(lines)[0::2]
        moved = np.abs(cent - pts).max()
        pts = cent
        if moved <= 1e-12:
            break
    return pts


Placement = Callable[[Map, int, np.random.Generator], np.ndarray]

PLACEMENTS: dict[str, Placement] = {"uniform": place_uniform, "voronoi": place_voronoi}
"""Placement strategies by name: ``PLACEMENTS[name](m, n, rng) -> (n, 2)``."""
