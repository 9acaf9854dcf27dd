"""A district (file or city grid) as the engine's :class:`~emcsim.world.maps.Map`.

Obstacles that are axis-aligned rectangles stay boxes (the engine's exact box kernel, so a
district that holds a seeded map's rectangles in map units reproduces that map bit for bit);
every other polygon goes through the polygon kernels. The raster has at most
:data:`MAX_RASTER_CELLS` cells along the district's longer side: a district of ``L`` map
units uses ``min(world.sdf_resolution, MAX_RASTER_CELLS / L)`` cells per unit.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from pathlib import Path

import numpy as np
import shapely

from emcsim.config import ConfigError, WorldConfig
from emcsim.world.citygrid import city_grid
from emcsim.world.district import METRES_PER_MAP_UNIT, District, Route, load_district
from emcsim.world.maps import Map, signed_distance_raster

__all__ = ["MAX_RASTER_CELLS", "district_for", "district_map", "split_rectangles"]

#: The longest side of a district's signed-distance raster, cells.
MAX_RASTER_CELLS = 2048


def district_for(cfg: WorldConfig) -> District:
    """The district of a ``"file"`` or ``"grid"`` world."""
    if cfg.kind == "file":
        return load_district(cfg.source)
    if cfg.kind == "grid":
        return city_grid(blocks_x=cfg.grid_blocks_x, blocks_y=cfg.grid_blocks_y,
                         block_size=cfg.grid_block_m, street_width=cfg.grid_street_m,
                         irregularity=cfg.grid_irregularity, seed=cfg.map_id)
    raise ValueError(f"world.kind: {cfg.kind!r} has no district")


def _rectangle(p: shapely.Polygon) -> tuple[float, float, float, float] | None:
    """The bounds of an axis-aligned rectangle without holes (None otherwise)."""
    if p.interiors:
        return None
    c = np.asarray(p.exterior.coords)[:-1]
    if len(c) != 4:
        return None
    x0, y0, x1, y1 = p.bounds
    on_x = np.isin(c[:, 0], (x0, x1)).all()
    on_y = np.isin(c[:, 1], (y0, y1)).all()
    corners = {(float(a), float(b)) for a, b in c}
    return (x0, y0, x1, y1) if on_x and on_y and len(corners) == 4 else None


def split_rectangles(polygons) -> tuple[np.ndarray, tuple[shapely.Polygon, ...]]:
    """``(boxes (n, 4), other polygons)``, in the given order."""
    boxes, rest = [], []
    for p in polygons:
        r = _rectangle(p)
        (boxes if r is not None else rest).append(r if r is not None else p)
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 4), tuple(rest)


#: The last districts' rasters by (digest, extent, cells per unit): every route of a
#: district has the same raster (a site ranking builds the world of each route in turn).
_RASTERS: OrderedDict[tuple, np.ndarray] = OrderedDict()
_RASTERS_KEPT = 2


def _raster(d: District, boxes: np.ndarray, polygons: tuple, res: int) -> np.ndarray:
    """The district's signed-distance raster at ``res`` cells per unit, built once for all
    its routes (their maps share it; nothing writes to a map's raster)."""
    key = (d.digest, d.extent, res)
    sdf = _RASTERS.get(key)
    if sdf is None:
        sdf = signed_distance_raster(boxes, res, d.width, d.height, polygons, square=True)
        _RASTERS[key] = sdf
        while len(_RASTERS) > _RASTERS_KEPT:
            _RASTERS.popitem(last=False)
    else:
        _RASTERS.move_to_end(key)
    return sdf


def district_map(d: District, cfg: WorldConfig) -> tuple[Map, Route]:
    """The map of the district's route ``cfg.route`` (default: its first)."""
    route = d.route(cfg.route or None)
    boxes, polygons = split_rectangles(d.obstacles)
    longest = max(d.width, d.height)
    res = max(1, min(cfg.sdf_resolution, int(math.floor(MAX_RASTER_CELLS / longest))))
    if res < 4:
        k = METRES_PER_MAP_UNIT  # the file's own unit is converted: say metres
        what = (f"world.source: {Path(cfg.source).name}" if cfg.kind == "file"
                else "world.kind: the city grid")
        raise ConfigError(f"{what} is {longest * k:g} m across; allowed: at most "
                          f"{MAX_RASTER_CELLS // 4 * k:g} m")
    sdf = _raster(d, boxes, polygons, res)
    m = Map(cfg.map_id, boxes, np.asarray(route.start, dtype=np.float64),
            np.asarray(route.goal, dtype=np.float64), sdf, res, 0, polygons, d.width,
            d.height)
    return m, route
