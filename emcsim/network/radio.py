"""Radio model: HARQ latency profiles, E2E latency settings and server coverage.

The paper (IV-B) models the one-way air-interface delay of 5G NR mid-band
(3.5 GHz) as a hybrid-ARQ ladder: the first transmission arrives after about
2 ms with 99 % reliability, the first retransmission after 6 ms (99.9 %), the
second after 9 ms (99.99 %) and the third after 11 ms (99.999 %). A
:class:`HarqProfile` stores that ladder as the probability of delivery at each
step and the residual loss probability. The E2E latency settings ``delta``
(paper V-B) combine a profile with a coverage range; :class:`Coverage` decides
which edge servers reach an agent (range and line of sight past obstacles).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np
import shapely

from emcsim.world.maps import Map

__all__ = [
    "HarqProfile",
    "PROFILE_A",
    "PROFILE_B",
    "LatencySetting",
    "LATENCY_SETTINGS",
    "Coverage",
]


@dataclass(frozen=True)
class HarqProfile:
    """A HARQ latency ladder: where a message arrives, or that it is lost.

    Attributes
    ----------
    name : str
        Label, e.g. ``"A"``.
    latencies_s : tuple of float
        One-way latency (s) of the first transmission and of each
        retransmission; non-negative, finite and strictly increasing.
    probs : tuple of float
        ``probs[k]`` is the probability that the message is delivered at
        ``latencies_s[k]`` (not cumulative); same length as ``latencies_s``.
    loss : float
        Probability that the message is never delivered.
        ``sum(probs) + loss`` must be 1 within 1e-9.

    Examples
    --------
    A user-defined mmWave ladder (lower latencies, same reliability):

    >>> mm = HarqProfile("mmWave", (0.5e-3, 1.5e-3), (0.99, 0.0099), 0.0001)
    >>> float(mm.sample(np.random.default_rng(0))) in (0.5e-3, 1.5e-3, float("inf"))
    True
    """

    name: str
    latencies_s: tuple[float, ...]
    probs: tuple[float, ...]
    loss: float

    def __post_init__(self) -> None:
        lat = tuple(float(v) for v in self.latencies_s)
        probs = tuple(float(v) for v in self.probs)
        object.__setattr__(self, "latencies_s", lat)
        object.__setattr__(self, "probs", probs)
        object.__setattr__(self, "loss", float(self.loss))
        if len(lat) == 0:
            raise ValueError(f"latencies_s: {lat!r} is empty; allowed: at least one latency")
        if len(probs) != len(lat):
            raise ValueError(
                f"probs: {probs!r} has {len(probs)} entries; allowed: exactly "
                f"len(latencies_s) = {len(lat)} entries"
            )
        if any(not math.isfinite(v) or v < 0.0 for v in lat):
            raise ValueError(
                f"latencies_s: {lat!r} has a negative or non-finite value; "
                "allowed: finite values >= 0"
            )
        if any(b <= a for a, b in zip(lat, lat[1:], strict=False)):
            raise ValueError(
                f"latencies_s: {lat!r} is not strictly increasing; allowed: "
                "first transmission first, each retransmission later than the previous"
            )
        if any(not math.isfinite(p) or p < 0.0 or p > 1.0 for p in probs):
            raise ValueError(f"probs: {probs!r} has a value outside [0, 1]; allowed: [0, 1]")
        if not math.isfinite(self.loss) or not 0.0 <= self.loss <= 1.0:
            raise ValueError(f"loss: {self.loss!r} is outside [0, 1]; allowed: [0, 1]")
        total = math.fsum(probs) + self.loss
        if abs(total - 1.0) > 1e-9:
            raise ValueError(
                f"probs: sum(probs) + loss = {total!r} (probs={probs!r}, loss={self.loss!r}); "
                "allowed: sum(probs) + loss == 1 within 1e-9"
            )

    @property
    def reliability(self) -> float:
        """Probability that a message is delivered at all, ``1 - loss``."""
        return 1.0 - self.loss

    def sample(self, rng: np.random.Generator, size: int | tuple[int, ...] | None = None
               ) -> float | np.ndarray:
        """Draw one-way latencies by inverse CDF.

        Exactly one uniform ``rng.random()`` is consumed per message (so
        ``size`` messages consume ``prod(size)`` uniforms), whatever the
        outcome; streams therefore stay aligned across profiles.

        Parameters
        ----------
        rng : numpy.random.Generator
            The named stream to draw from.
        size : int or tuple of int, optional
            Number (shape) of messages; ``None`` draws one and returns a float.

        Returns
        -------
        float or ndarray
            Latencies in seconds; ``np.inf`` for a lost message.
        """
        u = rng.random(size)
        cum = np.cumsum(self.probs)
        values = np.append(np.asarray(self.latencies_s), np.inf)
        # u < cum[0] -> first transmission; u >= cum[-1] (prob. = loss) -> lost.
        idx = np.searchsorted(cum, u, side="right")
        out = values[idx]
        return float(out) if size is None else out


PROFILE_A = HarqProfile(
    name="A",
    latencies_s=(2e-3, 6e-3, 9e-3, 11e-3),
    probs=(0.99, 0.009, 0.0009, 0.00009),
    loss=0.00001,
)
"""5G NR mid-band (paper IV-B): 1 % first-attempt block error, 10x fewer per step."""

PROFILE_B = HarqProfile(
    name="B",
    latencies_s=(2e-3, 6e-3, 9e-3, 11e-3),
    probs=(0.9, 0.09, 0.009, 0.0009),
    loss=0.0001,
)
"""Worse channel: 10 % first-attempt block error, 10x fewer per step."""


@dataclass(frozen=True)
class LatencySetting:
    """An E2E latency setting ``delta``: a HARQ profile and a coverage range.

    Attributes
    ----------
    name : str
        Label, e.g. ``"delta1"``.
    profile : HarqProfile or None
        ``None`` is the ideal channel: zero latency, no loss.
    coverage_range : float or None
        Server reach in map units; ``None`` covers the whole map with no
        line-of-sight test.
    """

    name: str
    profile: HarqProfile | None
    coverage_range: float | None

    def __post_init__(self) -> None:
        r = self.coverage_range
        if r is not None and (not math.isfinite(r) or r <= 0.0):
            raise ValueError(
                f"coverage_range: {r!r} is not a positive finite number; "
                "allowed: a value > 0, or None for whole-map coverage"
            )

    @property
    def ideal(self) -> bool:
        """True when the channel has zero latency and no loss."""
        return self.profile is None

    def sample(self, rng: np.random.Generator, size: int | tuple[int, ...] | None = None
               ) -> float | np.ndarray:
        """Draw one-way latencies (s) with :meth:`HarqProfile.sample`.

        The ideal setting returns zeros and still consumes one uniform per
        message, so that a stream advances identically under every setting.
        """
        if self.profile is None:
            rng.random(size)
            return 0.0 if size is None else np.zeros(size)
        return self.profile.sample(rng, size)


LATENCY_SETTINGS: dict[int, LatencySetting] = {
    0: LatencySetting("delta0", None, None),
    1: LatencySetting("delta1", PROFILE_A, 0.4),
    2: LatencySetting("delta2", PROFILE_B, 0.2),
    3: LatencySetting("delta3", PROFILE_A, 0.2),
    4: LatencySetting("delta4", PROFILE_B, 0.4),
}
"""The E2E latency settings ``delta`` of paper V-B (Table I: values 0-4).

``delta0`` is the perfect network of scenario 1 (ideal channel, whole map
covered). ``delta1`` (profile A, range 0.4, the default) and ``delta2``
(profile B, range 0.2, "higher re-transmission probability and shorter
coverage") follow the paper's text; ``delta3`` (A, 0.2) and ``delta4``
(B, 0.4) complete the 2x2 combination, which the paper does not spell out.
"""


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
def _covers(sx: float, sy: float, cx: float, cy: float, r2: float, boxes: np.ndarray) -> bool:
    """Whether the server at ``(sx, sy)`` covers the point ``(cx, cy)``: within the squared
    range ``r2`` and no box meets the segment between them."""
    if (cx - sx) ** 2 + (cy - sy) ** 2 > r2:
        return False
    for k in range(boxes.shape[0]):
        if _segment_hits_box(sx, sy, cx, cy, boxes[k]):
            return False
    return True


@nb.njit(cache=True)
def _coverage_raster(servers: np.ndarray, boxes: np.ndarray, coverage_range: float,
                     r: int) -> np.ndarray:
    """Exact coverage of every cell centre: in range and no box meets the segment."""
    out = np.zeros((servers.shape[0], r, r), dtype=np.bool_)
    r2 = coverage_range * coverage_range
    for i in range(servers.shape[0]):
        sx, sy = servers[i, 0], servers[i, 1]
        for iy in range(r):
            cy = (iy + 0.5) / r
            for ix in range(r):
                cx = (ix + 0.5) / r
                out[i, iy, ix] = _covers(sx, sy, cx, cy, r2, boxes)
    return out


@nb.njit(cache=True)
def _coverage_cell(servers: np.ndarray, boxes: np.ndarray, near: np.ndarray,
                   near_start: np.ndarray, coverage_range: float, r: int, ix: int,
                   iy: int) -> np.ndarray:
    """The servers that cover the centre of cell ``(ix, iy)``, ascending: one cell of
    :func:`_coverage_raster`, by the same arithmetic, testing for server ``i`` only the
    boxes ``boxes[near[near_start[i]:near_start[i + 1]]]`` (:func:`_near_boxes`)."""
    r2 = coverage_range * coverage_range
    cy = (iy + 0.5) / r
    cx = (ix + 0.5) / r
    hit = np.empty(servers.shape[0], dtype=np.int64)
    n = 0
    for i in range(servers.shape[0]):
        sx, sy = servers[i, 0], servers[i, 1]
        if (cx - sx) ** 2 + (cy - sy) ** 2 > r2:  # _covers, over the near boxes
            continue
        clear = True
        for q in range(near_start[i], near_start[i + 1]):
            if _segment_hits_box(sx, sy, cx, cy, boxes[near[q]]):
                clear = False
                break
        if clear:
            hit[n] = i
            n += 1
    return hit[:n]


def _near_boxes(servers: np.ndarray, boxes: np.ndarray, coverage_range: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Per server, the boxes within ``coverage_range`` (+ 1e-9) of it, ascending, as
    ``(near, near_start)``: a segment from a server to a point within its range lies in
    the disc of that radius, so a farther box cannot block it (the margin is far above
    the rounding of the clip)."""
    sx, sy = servers[:, :1], servers[:, 1:2]  # (N, 1) against the (M,) boxes
    dx = np.maximum(np.maximum(boxes[:, 0] - sx, sx - boxes[:, 2]), 0.0)
    dy = np.maximum(np.maximum(boxes[:, 1] - sy, sy - boxes[:, 3]), 0.0)
    hit = np.sqrt(dx * dx + dy * dy) <= coverage_range + 1e-9
    rows, cols = np.nonzero(hit)  # row-major: per server, its boxes ascending
    start = np.zeros(len(servers) + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=len(servers)), out=start[1:])
    return cols.astype(np.int64), start


class Coverage:
    """Which edge servers reach an agent: range and line of sight.

    Server ``i`` covers position ``p`` iff ``|p - s_i| <= coverage_range`` and
    the closed segment ``s_i p`` does not intersect the obstacle geometry
    ``m.geometry`` (touching an obstacle's boundary blocks). With
    ``coverage_range=None`` every server covers the whole map.

    Built once per (map, servers, setting). The exact test (a numba
    Liang-Barsky clip of the segment against every obstacle box, equivalent to
    shapely's ``intersects`` with their union) is evaluated at
    the centres ``((ix + 0.5) / R, (iy + 0.5) / R)`` of an ``R x R`` raster
    (cell size ``1 / R``); :meth:`covering` answers for the cell that contains
    the query point. The answer is therefore exact at cell centres and can
    differ from :meth:`exact_covers` only for points within about one cell of
    a range circle or of an obstacle's shadow edge. :meth:`covering` tests only
    the query's cell (an episode visits a few hundred of the ``R x R`` cells);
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
    raster : ndarray of bool, shape (N, R, R)
        ``raster[i, iy, ix]``: server ``i`` covers the centre of cell ``(ix, iy)``
        (computed on first access).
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
        self._all = np.arange(len(servers), dtype=np.int64)
        self._geometry = m.geometry
        shapely.prepare(self._geometry)
        self._boxes = np.ascontiguousarray(m.obstacles, dtype=np.float64).reshape(-1, 4)
        self._raster: np.ndarray | None = None
        if coverage_range is not None:
            self._near, self._near_start = _near_boxes(servers, self._boxes,
                                                       float(coverage_range))

    @property
    def raster(self) -> np.ndarray:
        """Coverage of every cell centre, shape (N, R, R) (computed on first access)."""
        if self._raster is None:
            r, n = self.resolution, len(self.servers)
            if self.coverage_range is None:
                self._raster = np.ones((n, r, r), dtype=bool)
            else:
                self._raster = _coverage_raster(self.servers, self._boxes,
                                                float(self.coverage_range), r)
        return self._raster

    def cell(self, x: float, y: float) -> tuple[int, int]:
        """Raster cell ``(ix, iy)`` that contains ``(x, y)``, clipped to the map."""
        r = self.resolution
        ix = min(max(int(math.floor(x * r)), 0), r - 1)
        iy = min(max(int(math.floor(y * r)), 0), r - 1)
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
        return _coverage_cell(self.servers, self._boxes, self._near, self._near_start,
                              float(self.coverage_range), self.resolution, ix, iy)

    def exact_covers(self, i: int, x: float, y: float) -> bool:
        """Exact (shapely) test that server ``i`` covers ``(x, y)``."""
        if self.coverage_range is None:
            return True
        s = self.servers[i]
        if math.hypot(x - s[0], y - s[1]) > self.coverage_range:
            return False
        seg = shapely.LineString([(s[0], s[1]), (x, y)])
        return not bool(shapely.intersects(seg, self._geometry))
