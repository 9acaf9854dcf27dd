"""The engine's frame: a district scaled into the unit square.

The numba engine (its raster lookups, ``emcsim/control/cost.py``) and the fleet's coverage
cells (``emcsim/network/fleet.py``) work in the unit square, the seeded maps' world. A
district of ``W x H`` map units runs in a frame scaled by ``s = resolution / n``, where the
district's square raster has ``n`` cells along its longer side at ``resolution`` cells per
map unit: the district then spans ``[0, W s] x [0, H s]`` within the unit square, and its
raster has ``n`` cells per engine unit (an integer, as the engine's lookups need).

Every length the engine, the network layout and the records see is multiplied by ``s`` at
that boundary (positions, obstacles, the raster's values, speed, wheelbase, radii,
tolerances, ranges), and the weights of the two length features of the cost (Frechet
distance and distance to the destination, paper III-A3) are divided by it, so that every
cost ``w^T f`` is the map-unit cost (up to rounding). Times, counts and costs need no
conversion; path lengths, clearances and traced positions are divided by ``s`` on the way
out. A seeded map, and any district of the unit square, has ``s = 1`` and is not touched
(bit for bit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
import shapely.affinity

from emcsim.world.maps import Map
from emcsim.world.reference import ReferencePath

__all__ = ["Frame", "frame_of", "framed_map", "framed_reference"]


@dataclass(frozen=True)
class Frame:
    """Engine units per map unit (``scale``) and raster cells per engine unit (``cells``)."""

    scale: float
    cells: int

    @property
    def identity(self) -> bool:
        """True when the engine works in map units (the unit square)."""
        return self.scale == 1.0


def frame_of(m: Map) -> Frame:
    """The engine frame of a map (identity for the unit square)."""
    if m.unit_square:
        return Frame(1.0, m.resolution)
    n = max(m.sdf.shape)
    return Frame(m.resolution / n, n)


def framed_map(m: Map, f: Frame) -> Map:
    """The map in the engine frame ``f`` (itself for the identity)."""
    if f.identity:
        return m
    s = f.scale
    polys = tuple(shapely.affinity.scale(p, s, s, origin=(0.0, 0.0)) for p in m.polygons)
    return Map(m.map_id, np.ascontiguousarray(m.obstacles * s), m.start * s, m.goal * s,
               np.ascontiguousarray(m.sdf * s), f.cells, m.obstacles_removed, polys,
               m.width * s, m.height * s)


def framed_reference(ref: ReferencePath, f: Frame) -> ReferencePath:
    """The reference path in the engine frame ``f`` (itself for the identity)."""
    if f.identity:
        return ref
    s = f.scale
    return ReferencePath(waypoints=ref.waypoints * s, points=np.ascontiguousarray(
        ref.points * s), cumlen=ref.cumlen * s, length=ref.length * s)
