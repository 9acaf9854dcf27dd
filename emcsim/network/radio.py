"""Radio model: server coverage (range and line of sight), and the latency settings' names.

The paper (IV-B) models the one-way air-interface delay of 5G NR mid-band
(3.5 GHz) as a hybrid-ARQ ladder: the first transmission arrives after about
2 ms with 99 % reliability, the first retransmission after 6 ms (99.9 %), the
second after 9 ms (99.99 %) and the third after 11 ms (99.999 %). The delay models are in
:mod:`emcsim.network.delays` (:class:`HarqProfile`, empirical histograms and samples,
distance bands) and the E2E latency settings ``delta`` (paper V-B), which combine them with
a coverage range, in :mod:`emcsim.network.profiles` (read from profile files; named here
too). :class:`Coverage` decides which edge servers reach an agent (range and line of sight
past obstacles).
"""

from __future__ import annotations

import math

import numpy as np
import shapely

from emcsim._jit import NO_REFCOUNTS, nb
from emcsim.network.delays import HarqProfile
from emcsim.network.profiles import LATENCY_SETTINGS, PROFILE_A, PROFILE_B, LatencySetting
from emcsim.world.maps import Map, raster_shape
from emcsim.world.polygons import segment_hits_some

__all__ = [
    "HarqProfile",
    "PROFILE_A",
    "PROFILE_B",
    "LatencySetting",
    "LATENCY_SETTINGS",
    "Coverage",
    "coverage_cell",
    "no_kernel_fields",
]


@nb.njit(cache=True)
def _segment_hits_box(x0: float, y0: float, x1: float, y1: float, b: np.ndarray) -> bool:
    """Whether the closed segment meets the closed box (Liang-Barsky clipping)."""
    t0, t1 = 0.0, 1.0
    dx, dy = x1 - x0, y1 - y0
    for p, q in ((-dx, x0 - b[0]), (dx, b[2] - x0), (-dy, y0 - b[1]), (dy, b[3] - y0)):
        if p == 0.0:
            if q < 0.0:
                return False
        else:
            r = q / p
            if p < 0.0:
                t0 = max(t0, r)
            else:
                t1 = min(t1, r)
            if t0 > t1:
                return False
    return True


@nb.njit(cache=True)
def _clear(sx: float, sy: float, cx: float, cy: float, boxes: np.ndarray, near: np.ndarray,
           lo: int, hi: int, edges: np.ndarray, offsets: np.ndarray, pbox: np.ndarray,
           pnear: np.ndarray, plo: int, phi: int) -> bool:
    """No box ``boxes[near[lo:hi]]`` and no polygon ``pnear[plo:phi]`` meets the segment."""
    for q in range(lo, hi):
        if _segment_hits_box(sx, sy, cx, cy, boxes[near[q]]):
            return False
    return phi == plo or not segment_hits_some(sx, sy, cx, cy, edges, offsets, pbox,
                                               pnear[plo:phi])


@nb.njit(cache=True)
def _coverage_raster(servers: np.ndarray, boxes: np.ndarray, coverage_range: float,
                     r: int, ny: int, nx: int, near: np.ndarray, near_start: np.ndarray,
                     edges: np.ndarray, offsets: np.ndarray, pbox: np.ndarray,
                     pnear: np.ndarray, pnear_start: np.ndarray) -> np.ndarray:
    """Exact coverage of every cell centre: in range and no obstacle meets the segment
    (the obstacles near each server, :func:`_near_obstacles`)."""
    out = np.zeros((servers.shape[0], ny, nx), dtype=np.bool_)
    r2 = coverage_range * coverage_range
    for i in range(servers.shape[0]):
        sx, sy = servers[i, 0], servers[i, 1]
        for iy in range(ny):
            cy = (iy + 0.5) / r
            for ix in range(nx):
                cx = (ix + 0.5) / r
                if (cx - sx) ** 2 + (cy - sy) ** 2 > r2:
                    continue
                out[i, iy, ix] = _clear(sx, sy, cx, cy, boxes, near, near_start[i],
                                        near_start[i + 1], edges, offsets, pbox, pnear,
                                        pnear_start[i], pnear_start[i + 1])
    return out


@nb.njit(cache=True)
def coverage_cell(servers: np.ndarray, boxes: np.ndarray, near: np.ndarray,
                  near_start: np.ndarray, coverage_range: float, r: int, ix: int,
                  iy: int, edges: np.ndarray, offsets: np.ndarray, pbox: np.ndarray,
                  pnear: np.ndarray, pnear_start: np.ndarray) -> np.ndarray:
    """The servers that cover the centre of cell ``(ix, iy)``, ascending: one cell of
    :func:`_coverage_raster`, by the same arithmetic (:func:`covering_into`)."""
    hit = np.empty(servers.shape[0], dtype=np.int64)
    n = covering_into(servers, boxes, near, near_start, coverage_range, r, ix, iy, edges,
                      offsets, pbox, pnear, pnear_start, hit)
    return hit[:n]


@nb.njit(cache=True, **NO_REFCOUNTS)
def covering_into(servers: np.ndarray, boxes: np.ndarray, near: np.ndarray,
                  near_start: np.ndarray, coverage_range: float, r: int, ix: int, iy: int,
                  edges: np.ndarray, offsets: np.ndarray, pbox: np.ndarray,
                  pnear: np.ndarray, pnear_start: np.ndarray, out: np.ndarray) -> int:
    """:func:`coverage_cell` into ``out`` (one place per server): how many servers."""
    r2 = coverage_range * coverage_range
    cy = (iy + 0.5) / r
    cx = (ix + 0.5) / r
    n = 0
    for i in range(servers.shape[0]):
        sx, sy = servers[i, 0], servers[i, 1]
        if (cx - sx) ** 2 + (cy - sy) ** 2 > r2:
            continue
        if _clear(sx, sy, cx, cy, boxes, near, near_start[i], near_start[i + 1], edges,
                  offsets, pbox, pnear, pnear_start[i], pnear_start[i + 1]):
            out[n] = i
            n += 1
    return n


@nb.njit(cache=True)
def _covers_points(servers: np.ndarray, points: np.ndarray, coverage_range: float,
                   boxes: np.ndarray, near: np.ndarray, near_start: np.ndarray,
                   edges: np.ndarray, offsets: np.ndarray, pbox: np.ndarray,
                   pnear: np.ndarray, pnear_start: np.ndarray) -> np.ndarray:
    """Exact coverage of arbitrary points, shape (N, P)."""
    out = np.zeros((servers.shape[0], points.shape[0]), dtype=np.bool_)
    r2 = coverage_range * coverage_range
    for i in range(servers.shape[0]):
        sx, sy = servers[i, 0], servers[i, 1]
        for k in range(points.shape[0]):
            cx, cy = points[k, 0], points[k, 1]
            if (cx - sx) ** 2 + (cy - sy) ** 2 > r2:
                continue
            out[i, k] = _clear(sx, sy, cx, cy, boxes, near, near_start[i], near_start[i + 1],
                               edges, offsets, pbox, pnear, pnear_start[i],
                               pnear_start[i + 1])
    return out


def _rows(hit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A boolean (N, M) table as per-row ascending column lists ``(cols, start)``."""
    rows, cols = np.nonzero(hit)  # row-major: per server, its obstacles ascending
    start = np.zeros(hit.shape[0] + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=hit.shape[0]), out=start[1:])
    return cols.astype(np.int64), start


def _near_obstacles(servers: np.ndarray, bounds: np.ndarray, coverage_range: float,
                    holds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per server, the obstacles (by their bounding boxes ``bounds``, (M, 4)) within
    ``coverage_range`` (+ 1e-9) of it, ascending, as ``(near, near_start)``: a segment from
    a server to a point within its range lies in the disc of that radius, so a farther
    obstacle cannot block it (the margin is far above the rounding of the clip). An
    obstacle that holds the server (``holds[i, k]``: a server on a rooftop) does not block
    it."""
    sx, sy = servers[:, :1], servers[:, 1:2]  # (N, 1) against the (M,) boxes
    dx = np.maximum(np.maximum(bounds[:, 0] - sx, sx - bounds[:, 2]), 0.0)
    dy = np.maximum(np.maximum(bounds[:, 1] - sy, sy - bounds[:, 3]), 0.0)
    hit = (np.sqrt(dx * dx + dy * dy) <= coverage_range + 1e-9) & ~holds
    return _rows(hit)


def no_kernel_fields() -> tuple:
    """:meth:`Coverage.kernel_fields` of no coverage (empty arrays of the same types)."""
    f8, i8 = np.float64, np.int64
    return (np.zeros((0, 2), f8), np.zeros((0, 4), f8), np.zeros(0, i8), np.zeros(1, i8), 0.0,
            np.zeros((0, 4), f8), np.zeros(1, i8), np.zeros((0, 4), f8), np.zeros(0, i8),
            np.zeros(1, i8))


class Coverage:
    """Which edge servers reach an agent: range and line of sight.

    Server ``i`` covers position ``p`` iff ``|p - s_i| <= coverage_range`` and
    the closed segment ``s_i p`` does not intersect an obstacle (a box or a polygon of the
    map; touching an obstacle's boundary blocks), except the obstacles that hold the server
    itself (a site on a rooftop sees over its own building). With ``coverage_range=None``
    every server covers the whole map.

    Built once per (map, servers, setting). The exact test (a numba Liang-Barsky clip of
    the segment against the boxes, an exact segment test against the polygons' edges,
    equivalent to shapely's ``intersects`` with their union) is evaluated at the centres
    ``((ix + 0.5) / R, (iy + 0.5) / R)`` of a raster of ``R`` cells per map unit over the
    map's extent (``R x R`` on the unit square); :meth:`covering` answers for the cell that
    contains the query point. The answer is therefore exact at cell centres and can
    differ from :meth:`exact_covers` only for points within about one cell of
    a range circle or of an obstacle's shadow edge. :meth:`covering` tests only
    the query's cell (an episode visits a few hundred of the cells);
    :attr:`raster` computes every cell on first use, by the same arithmetic.

    Parameters
    ----------
    m : Map
        The map.
    servers : ndarray, shape (N, 2)
        Server positions.
    coverage_range : float or None
        Reach in map units, or ``None`` for whole-map coverage.
    resolution : int
        ``R``, raster cells per map unit.

    Attributes
    ----------
    servers : ndarray, shape (N, 2)
    coverage_range : float or None
    resolution : int
    raster : ndarray of bool, shape (N, rows, columns)
        ``raster[i, iy, ix]``: server ``i`` covers the centre of cell ``(ix, iy)``
        (computed on first access); ``(rows, columns)`` is
        :func:`~emcsim.world.maps.raster_shape` of the extent.
    """

    def __init__(self, m: Map, servers: np.ndarray, coverage_range: float | None,
                 resolution: int = 128) -> None:
        servers = np.asarray(servers, dtype=np.float64).reshape(-1, 2)
        if coverage_range is not None and not coverage_range > 0.0:
            raise ValueError(
                f"coverage_range: {coverage_range!r} is not positive; "
                "allowed: a value > 0, or None for whole-map coverage"
            )
        if resolution < 1:
            raise ValueError(f"resolution: {resolution!r} is below 1; allowed: an int >= 1")
        self.map = m
        self.servers = servers
        self.coverage_range = coverage_range
        self.resolution = int(resolution)
        self.shape = raster_shape(self.resolution, m.width, m.height)
        self._all = np.arange(len(servers), dtype=np.int64)
        self._boxes = np.ascontiguousarray(m.obstacles, dtype=np.float64).reshape(-1, 4)
        self._edges, self._offsets = m.polygon_edges
        self._pbox = m.polygon_bounds
        self._raster: np.ndarray | None = None
        self._blocking: dict[int, shapely.Geometry] = {}
        if coverage_range is not None:
            b = self._boxes
            inside_box = ((servers[:, :1] > b[:, 0]) & (servers[:, :1] < b[:, 2])
                          & (servers[:, 1:2] > b[:, 1]) & (servers[:, 1:2] < b[:, 3]))
            self._near, self._near_start = _near_obstacles(servers, b, float(coverage_range),
                                                           inside_box)
            holds = np.array([[bool(shapely.contains_xy(p, *srv)) for p in m.polygons]
                              for srv in servers], dtype=bool).reshape(len(servers), -1)
            self._pnear, self._pnear_start = _near_obstacles(servers, self._pbox,
                                                             float(coverage_range), holds)
            self._holds = (inside_box, holds)

    @property
    def raster(self) -> np.ndarray:
        """Coverage of every cell centre, shape (N, rows, columns) (computed on first
        access)."""
        if self._raster is None:
            r, n = self.resolution, len(self.servers)
            ny, nx = self.shape
            if self.coverage_range is None:
                self._raster = np.ones((n, ny, nx), dtype=bool)
            else:
                self._raster = _coverage_raster(
                    self.servers, self._boxes, float(self.coverage_range), r, ny, nx,
                    self._near, self._near_start, self._edges, self._offsets, self._pbox,
                    self._pnear, self._pnear_start)
        return self._raster

    def kernel_fields(self) -> tuple:
        """The arrays of :func:`coverage_cell` (the servers, obstacle boxes, polygon edges
        and the per-server lists of obstacles near them, the range), for a kernel that
        finds a cell's servers itself (:func:`~emcsim.sim.agent_kernels.decide_up`); the
        same types with no coverage range, unused then (:func:`no_kernel_fields`)."""
        if self.coverage_range is None:
            return no_kernel_fields()
        c = np.ascontiguousarray
        return (c(self.servers), c(self._boxes), c(self._near), c(self._near_start),
                float(self.coverage_range), c(self._edges), c(self._offsets), c(self._pbox),
                c(self._pnear), c(self._pnear_start))

    def cell(self, x: float, y: float) -> tuple[int, int]:
        """Raster cell ``(ix, iy)`` that contains ``(x, y)``, clipped to the map."""
        r = self.resolution
        ny, nx = self.shape
        ix = min(max(int(math.floor(x * r)), 0), nx - 1)
        iy = min(max(int(math.floor(y * r)), 0), ny - 1)
        return ix, iy

    def covering(self, x: float, y: float) -> np.ndarray:
        """Indices of the servers that cover ``(x, y)`` (raster lookup).

        Returns
        -------
        ndarray of int64
            Sorted server indices.
        """
        if self.coverage_range is None:
            return self._all.copy()
        ix, iy = self.cell(x, y)
        return self.covering_cell(ix, iy)

    def covering_cell(self, ix: int, iy: int) -> np.ndarray:
        """Indices of the servers that cover the centre of cell ``(ix, iy)``, ascending
        (finite range)."""
        if self._raster is not None:
            return np.flatnonzero(self._raster[:, iy, ix]).astype(np.int64, copy=False)
        return coverage_cell(self.servers, self._boxes, self._near, self._near_start,
                              float(self.coverage_range), self.resolution, ix, iy,
                              self._edges, self._offsets, self._pbox, self._pnear,
                              self._pnear_start)

    def covers_points(self, points: np.ndarray) -> np.ndarray:
        """Exact coverage of ``points`` (P, 2) by every server, shape (N, P) bool."""
        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        if self.coverage_range is None:
            return np.ones((len(self.servers), len(pts)), dtype=bool)
        return _covers_points(self.servers, pts, float(self.coverage_range), self._boxes,
                              self._near, self._near_start, self._edges, self._offsets,
                              self._pbox, self._pnear, self._pnear_start)

    def exact_covers(self, i: int, x: float, y: float) -> bool:
        """Exact (shapely) test that server ``i`` covers ``(x, y)``."""
        if self.coverage_range is None:
            return True
        s = self.servers[i]
        if math.hypot(x - s[0], y - s[1]) > self.coverage_range:
            return False
        seg = shapely.LineString([(s[0], s[1]), (x, y)])
        return not bool(shapely.intersects(seg, self._blockers(i)))

    def _blockers(self, i: int) -> shapely.Geometry:
        """The obstacles that can block server ``i`` (all but those that hold it), prepared."""
        got = self._blocking.get(i)
        if got is None:
            inside_box, holds = self._holds
            m = self.map
            if not inside_box[i].any() and not holds[i].any():
                got = m.geometry
            else:
                parts = [shapely.box(*b) for b, h in zip(m.obstacles, inside_box[i],
                                                         strict=True) if not h]
                parts += [p for p, h in zip(m.polygons, holds[i], strict=True) if not h]
                got = shapely.union_all(parts) if parts else shapely.MultiPolygon()
            shapely.prepare(got)
            self._blocking[i] = got
        return got
