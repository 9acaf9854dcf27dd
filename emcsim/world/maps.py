"""Seeded 1x1 maps with rectangular obstacles and their signed distance raster.

A map (paper III-A2) is the unit square with ``n_obstacles`` axis-aligned
rectangles of random size. The map id is the seed of the generator: map 160 is
the same map on every machine. The generator is versioned
(:data:`GENERATOR_VERSION`); a change of the generator is a new version and is
recorded with every result.

Rules (docs/model.md, "World"):

* start ``(0.05, 0.05)``, destination ``(0.95, 0.95)``; no obstacle overlaps
  the disc of radius ``clear_radius`` around either (such a draw is redrawn);
* the map border is a wall;
* if the start and the destination are not connected in the free space eroded
  by the clearance (the planner's inflation, at least the car radius),
  obstacles are removed last-drawn-first until they are;
  the count is kept in :attr:`Map.obstacles_removed` and a map with a non-zero
  count is not *solvable* in the paper's sense.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely

from emcsim._jit import NO_REFCOUNTS, nb
from emcsim.config import WorldConfig
from emcsim.rng import stream
from emcsim.world.polygons import boxed_polygon_distance, polygon_signed_distance

__all__ = ["GENERATOR_VERSION", "START", "GOAL", "Map", "box_signed_distance", "generate_map",
           "map_from_raster", "map_clearance", "raster_shape", "signed_distance",
           "signed_distance_raster"]

GENERATOR_VERSION = 1
START = (0.05, 0.05)
GOAL = (0.95, 0.95)


@dataclass(frozen=True, eq=False)
class Map:
    """A generated map.

    Attributes
    ----------
    map_id : int
        The seed.
    obstacles : ndarray, shape (n, 4)
        Rectangles ``(xmin, ymin, xmax, ymax)`` in map units.
    start, goal : ndarray, shape (2,)
        Start and destination positions.
    sdf : ndarray, shape (R, R) on the unit square, float64
        Signed distance to the nearest obstacle or wall at cell centres
        ``((ix + 0.5) / R, (iy + 0.5) / R)``, indexed ``sdf[iy, ix]``;
        negative inside obstacles. A district's raster is square, ``n x n`` cells for
        its longer side, the cells beyond its extent walls
        (:func:`signed_distance_raster` with ``square``).
    resolution : int
        ``R``, raster cells per map unit.
    obstacles_removed : int
        Obstacles dropped by the connectivity rule.
    """

    map_id: int
    obstacles: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    sdf: np.ndarray
    resolution: int
    obstacles_removed: int
    polygons: tuple[shapely.Polygon, ...] = ()
    width: float = 1.0
    height: float = 1.0

    @property
    def solvable(self) -> bool:
        """True when the map needed no obstacle removal to connect start and goal."""
        return self.obstacles_removed == 0

    @property
    def unit_square(self) -> bool:
        """The seeded maps' world: the unit square with box obstacles only."""
        return not self.polygons and self.width == 1.0 and self.height == 1.0

    @cached_property
    def geometry(self) -> shapely.Geometry:
        """The obstacles as one shapely geometry (union of the boxes and polygons)."""
        parts = list(shapely.box(*self.obstacles.T)) if len(self.obstacles) else []
        parts += list(self.polygons)
        return shapely.union_all(parts) if parts else shapely.MultiPolygon()

    @cached_property
    def polygon_edges(self) -> tuple[np.ndarray, np.ndarray]:
        """The polygons as ``(edges, offsets)`` (:func:`emcsim.world.polygons.polygon_arrays`)."""
        from emcsim.world.polygons import polygon_arrays

        return polygon_arrays(self.polygons)

    @cached_property
    def polygon_bounds(self) -> np.ndarray:
        """Bounding box of every polygon, shape (P, 4)
        (:func:`emcsim.world.polygons.polygon_boxes`)."""
        from emcsim.world.polygons import polygon_boxes

        return polygon_boxes(*self.polygon_edges)

    def exact_distance(self, points: np.ndarray) -> np.ndarray:
        """Exact signed distance of ``(n, 2)`` points to obstacles and walls."""
        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        if self.unit_square:
            return box_signed_distance(pts, self.obstacles)
        edges, offs = self.polygon_edges
        return signed_distance(pts, self.obstacles, self.width, self.height, edges, offs)


@nb.njit(cache=True)
def _box_sd(px: float, py: float, b: np.ndarray) -> float:
    cx = 0.5 * (b[0] + b[2])
    cy = 0.5 * (b[1] + b[3])
    hx = 0.5 * (b[2] - b[0])
    hy = 0.5 * (b[3] - b[1])
    dx = abs(px - cx) - hx
    dy = abs(py - cy) - hy
    ox = max(dx, 0.0)
    oy = max(dy, 0.0)
    return np.sqrt(ox * ox + oy * oy) + min(max(dx, dy), 0.0)


@nb.njit(cache=True)
def box_signed_distance(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Exact signed distance to the union of boxes and the unit-square walls.

    Parameters
    ----------
    points : ndarray, shape (n, 2)
    boxes : ndarray, shape (m, 4)
        ``(xmin, ymin, xmax, ymax)``.

    Returns
    -------
    ndarray, shape (n,)
        Distance to the nearest obstacle or wall; negative inside an obstacle
        or outside the square. (Inside overlapping boxes the value is the
        deepest single-box penetration, a lower bound of the union's depth.)
    """
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        px = points[i, 0]
        py = points[i, 1]
        d = min(min(px, 1.0 - px), min(py, 1.0 - py))
        for j in range(boxes.shape[0]):
            d = min(d, _box_sd(px, py, boxes[j]))
        out[i] = d
    return out


@nb.njit(cache=True)
def signed_distance(points: np.ndarray, boxes: np.ndarray, width: float, height: float,
                    edges: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Exact signed distance to boxes, polygons and the walls of ``[0, width] x [0,
    height]`` (polygons as :func:`emcsim.world.polygons.polygon_arrays`).

    With the unit square and no polygons it equals :func:`box_signed_distance`.
    """
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        px = points[i, 0]
        py = points[i, 1]
        d = min(min(px, width - px), min(py, height - py))
        for j in range(boxes.shape[0]):
            d = min(d, _box_sd(px, py, boxes[j]))
        if offsets.shape[0] > 1:
            d = min(d, polygon_signed_distance(px, py, edges, offsets))
        out[i] = d
    return out


@nb.njit(cache=True, **NO_REFCOUNTS)
def map_clearance(px: float, py: float, boxes: np.ndarray, width: float, height: float,
                  edges: np.ndarray, offsets: np.ndarray, pbox: np.ndarray) -> float:
    """Exact signed distance of one point to the walls of ``[0, width] x [0, height]``, the
    boxes (n, 4) and the polygons (``edges``, ``offsets`` of
    :func:`~emcsim.world.polygons.polygon_arrays`, their bounding boxes ``pbox``);
    negative inside an obstacle or outside the walls.

    With the unit square and no polygons it is, operation for operation,
    :func:`box_signed_distance` (the seeded maps' records); the polygons add
    :func:`~emcsim.world.polygons.boxed_polygon_distance`.
    """
    d = min(min(px, width - px), min(py, height - py))
    for j in range(boxes.shape[0]):
        d = min(d, _box_sd(px, py, boxes[j]))
    if offsets.shape[0] > 1:
        d = min(d, boxed_polygon_distance(px, py, edges, offsets, pbox))
    return d


def _draw_obstacles(cfg: WorldConfig) -> np.ndarray:
    rng = stream(cfg.map_id, "map", GENERATOR_VERSION)
    keep = np.array([START, GOAL])
    boxes = []
    for _ in range(cfg.n_obstacles):
        for _attempt in range(1000):
            w, h = rng.uniform(cfg.obstacle_min_size, cfg.obstacle_max_size, 2)
            cx, cy = rng.uniform(0.0, 1.0, 2)
            b = np.array([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])
            b = np.clip(b, 0.0, 1.0)
            if all(_box_sd(p[0], p[1], b) > cfg.clear_radius for p in keep):
                boxes.append(b)
                break
    return np.array(boxes, dtype=np.float64).reshape(-1, 4)


def raster_shape(resolution: int, width: float = 1.0, height: float = 1.0) -> tuple[int, int]:
    """``(rows, columns)`` of a raster of ``resolution`` cells per map unit over the world."""
    return int(math.ceil(height * resolution - 1e-9)), int(math.ceil(width * resolution - 1e-9))


def signed_distance_raster(obstacles: np.ndarray, resolution: int, width: float = 1.0,
                           height: float = 1.0,
                           polygons: tuple[shapely.Polygon, ...] = (),
                           square: bool = False) -> np.ndarray:
    """Signed distance raster by the Euclidean distance transform.

    Occupancy is sampled at cell centres (a centre on an obstacle's boundary is occupied);
    the border of ``[0, width] x [0, height]`` is a wall. Distances are from cell centre to
    the nearest occupied (or free) centre, shifted by half a cell so that they approximate
    the distance to the boundary; the error against the exact distance is below one cell
    (tested).

    With ``square``, the raster is padded to ``n x n`` cells, ``n`` the longer side's,
    and the padding is occupied (a wall beyond the extent): the raster then covers the
    square ``[0, n / resolution)^2`` that the engine's frame maps onto the unit square
    (:mod:`emcsim.world.frame`).

    Returns
    -------
    ndarray, shape :func:`raster_shape` (or ``(n, n)`` with ``square``)
        Indexed ``[iy, ix]``; ``resolution`` cells per map unit.
    """
    r = resolution
    ny, nx = raster_shape(r, width, height)
    x, y = np.meshgrid((np.arange(nx) + 0.5) / r, (np.arange(ny) + 0.5) / r)  # [iy, ix]
    n = max(nx, ny) if square else 0
    occ = np.zeros((max(ny, n) + 2, max(nx, n) + 2), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True  # walls one cell outside
    occ[ny + 1:, :] = True  # the padding beyond the extent (square only)
    occ[:, nx + 1:] = True
    inner = np.zeros((ny, nx), dtype=bool)
    for b in obstacles:
        w = _window(b, r, ny, nx)
        xs, ys = x[w], y[w]
        inner[w] |= (xs >= b[0]) & (xs <= b[2]) & (ys >= b[1]) & (ys <= b[3])
    for poly in polygons:
        x0, y0, x1, y1 = bounds = poly.bounds
        w = _window(bounds, r, ny, nx)
        xs, ys = x[w], y[w]
        win = (xs >= x0) & (xs <= x1) & (ys >= y0) & (ys <= y1)  # the bounding box only
        if win.any():
            inner[w][win] |= shapely.intersects_xy(poly, xs[win], ys[win])
    occ[1:ny + 1, 1:nx + 1] = inner
    from scipy import ndimage  # here, not at import: a process that loads its worlds from
    # the disk cache never builds a raster (scipy.ndimage and its array-API layer: about a
    # third of a worker's imports)

    h = 1.0 / r
    outside = ndimage.distance_transform_edt(~occ) * h - 0.5 * h
    inside = ndimage.distance_transform_edt(occ) * h - 0.5 * h
    sdf = np.where(occ, -inside, outside)[1:-1, 1:-1]
    return np.ascontiguousarray(sdf, dtype=np.float64)


def _window(bounds, r: int, ny: int, nx: int) -> tuple[slice, slice]:
    """The rows and columns of a raster of ``r`` cells per unit (centres ``(i + 0.5) / r``)
    whose centres may lie in ``bounds`` (x0, y0, x1, y1), a cell wider on each side than
    they can: the caller tests the centres in it exactly, so that a box or a polygon costs
    its own cells, not the raster's."""
    x0, y0, x1, y1 = (float(v) for v in bounds)
    cols = slice(max(0, math.floor(x0 * r - 0.5) - 1), max(0, min(nx, math.ceil(x1 * r) + 1)))
    rows = slice(max(0, math.floor(y0 * r - 0.5) - 1), max(0, min(ny, math.ceil(y1 * r) + 1)))
    return rows, cols


def _connected(sdf: np.ndarray, clearance: float, a: np.ndarray, b: np.ndarray,
               resolution: int | None = None) -> bool:
    from scipy import ndimage  # as in signed_distance_raster

    free = sdf > clearance
    labels, _ = ndimage.label(free)
    ny, nx = sdf.shape
    r = nx if resolution is None else resolution
    ia = labels[min(int(a[1] * r), ny - 1), min(int(a[0] * r), nx - 1)]
    ib = labels[min(int(b[1] * r), ny - 1), min(int(b[0] * r), nx - 1)]
    return bool(ia != 0 and ia == ib)


def map_from_raster(cfg: WorldConfig, removed: int, sdf: np.ndarray) -> Map:
    """The map :func:`generate_map` gives for ``cfg``, from the number of obstacles its
    connectivity rule removed and its raster ``sdf`` (both kept on disk by
    :mod:`emcsim.world.world`): the obstacles are drawn again (a seeded stream, cheap) and
    the last ``removed`` dropped, as the rule drops them."""
    obstacles = _draw_obstacles(cfg)
    if removed:
        obstacles = obstacles[:len(obstacles) - removed]
    return Map(cfg.map_id, obstacles, np.array(START), np.array(GOAL), sdf, cfg.sdf_resolution,
               removed)


def generate_map(cfg: WorldConfig, clearance: float = 0.025) -> Map:
    """Generate the map ``cfg.map_id``.

    Parameters
    ----------
    cfg : WorldConfig
        World parameters; ``cfg.map_id`` is the seed.
    clearance : float
        Clearance of the connectivity rule, map units: the larger of the car radius
        and the reference planner's obstacle inflation (0.025 by default), so that
        every kept map has a reference path.

    Returns
    -------
    Map
    """
    obstacles = _draw_obstacles(cfg)
    start, goal = np.array(START), np.array(GOAL)
    removed = 0
    # Connectivity is judged on a coarse raster (fast); the kept map gets the full one.
    coarse = min(cfg.sdf_resolution, 256)
    while len(obstacles) and not _connected(
        signed_distance_raster(obstacles, coarse), clearance + 1.0 / coarse, start, goal
    ):
        obstacles = obstacles[:-1]
        removed += 1
    sdf = signed_distance_raster(obstacles, cfg.sdf_resolution)
    return Map(cfg.map_id, obstacles, start, goal, sdf, cfg.sdf_resolution, removed)
