"""A city-grid district generator: Manhattan-like blocks of irregular buildings.

Sizes are in metres; the district is returned in map units (1 map unit = 10 m).

``blocks_x x blocks_y`` square blocks of side ``block_size`` separated by streets of width
``street_width`` (metres), the outer ring of streets included. Each block is cut into one to
four lots; each lot holds one building, set back from the lot edges by a random margin and,
with probability ``irregularity``, notched at one corner (an L-shaped footprint), so the
obstacles are polygons, not only rectangles. Two routes cross the district between
opposite corner intersections ("A": lower left to upper right, "B": upper left to lower
right), and every street intersection is a candidate server site. The same seed gives the
same district on every machine (the named stream ``("citygrid", seed)``).
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import shapely
import shapely.affinity

from emcsim.config import ConfigError
from emcsim.rng import stream
from emcsim.world.district import METRES_PER_MAP_UNIT, District, Route, Site

__all__ = ["city_grid"]


def _lots(rng: np.random.Generator, x0: float, y0: float, size: float) -> list[tuple]:
    """Cut a block into 1, 2 or 4 lots ``(xmin, ymin, xmax, ymax)``."""
    k = int(rng.integers(0, 3))
    if k == 0:
        return [(x0, y0, x0 + size, y0 + size)]
    cut = size * float(rng.uniform(0.35, 0.65))
    if k == 1:
        if rng.random() < 0.5:
            return [(x0, y0, x0 + cut, y0 + size), (x0 + cut, y0, x0 + size, y0 + size)]
        return [(x0, y0, x0 + size, y0 + cut), (x0, y0 + cut, x0 + size, y0 + size)]
    cy = size * float(rng.uniform(0.35, 0.65))
    return [(x0, y0, x0 + cut, y0 + cy), (x0 + cut, y0, x0 + size, y0 + cy),
            (x0, y0 + cy, x0 + cut, y0 + size), (x0 + cut, y0 + cy, x0 + size, y0 + size)]


def _building(rng: np.random.Generator, lot: tuple, irregularity: float) -> shapely.Polygon:
    xmin, ymin, xmax, ymax = lot
    w, h = xmax - xmin, ymax - ymin
    m = rng.uniform(0.04, 0.04 + 0.12 * irregularity, 4) * np.array([w, h, w, h])
    b = shapely.box(xmin + m[0], ymin + m[1], xmax - m[2], ymax - m[3])
    if rng.random() < irregularity:  # an L-shaped footprint: cut one corner away
        bx0, by0, bx1, by1 = b.bounds
        cw = (bx1 - bx0) * float(rng.uniform(0.25, 0.5))
        ch = (by1 - by0) * float(rng.uniform(0.25, 0.5))
        corner = int(rng.integers(0, 4))
        cx = bx0 if corner in (0, 3) else bx1 - cw
        cy = by0 if corner in (0, 1) else by1 - ch
        b = b.difference(shapely.box(cx, cy, cx + cw, cy + ch))
    return shapely.normalize(b)


def city_grid(*, blocks_x: int = 4, blocks_y: int = 4, block_size: float = 40.0,
              street_width: float = 10.0, irregularity: float = 0.5,
              seed: int = 0) -> District:
    """Generate a city-grid district (sizes in metres; the district in map units, see the
    module docstring).

    Raises
    ------
    ConfigError
        A parameter out of range (named).
    """
    for nm, v, lo, hi in (("blocks_x", blocks_x, 1, 50), ("blocks_y", blocks_y, 1, 50)):
        if type(v) is not int or not lo <= v <= hi:
            raise ConfigError(f"world.{nm}: {v!r} is not allowed; allowed: an integer in "
                              f"[{lo}, {hi}]")
    for nm, v, lo, hi in (("block_size", block_size, 1.0, 1000.0),
                          ("street_width", street_width, 1.0, 200.0),
                          ("irregularity", irregularity, 0.0, 1.0)):
        if not (isinstance(v, int | float) and lo <= v <= hi):
            raise ConfigError(f"world.{nm}: {v!r} is out of range; allowed: a value in "
                              f"[{lo}, {hi}]")
    rng = stream(seed, "citygrid")
    pitch = block_size + street_width
    width = blocks_x * pitch + street_width
    height = blocks_y * pitch + street_width
    buildings = []
    for j in range(blocks_y):
        for i in range(blocks_x):
            x0, y0 = street_width + i * pitch, street_width + j * pitch
            buildings += [_building(rng, lot, irregularity)
                          for lot in _lots(rng, x0, y0, block_size)]

    def corner(i: int, j: int) -> tuple[float, float]:  # centre of a street intersection
        return (i * pitch + 0.5 * street_width, j * pitch + 0.5 * street_width)

    routes = (Route("A", corner(0, 0), corner(blocks_x, blocks_y)),
              Route("B", corner(0, blocks_y), corner(blocks_x, 0)))
    sites = tuple(Site(f"x{i}y{j}", corner(i, j)) for j in range(blocks_y + 1)
                  for i in range(blocks_x + 1))
    spec = json.dumps([blocks_x, blocks_y, block_size, street_width, irregularity, seed])
    f = 1.0 / METRES_PER_MAP_UNIT  # metres to map units, once

    def pt(p: tuple[float, float]) -> tuple[float, float]:
        return p[0] * f, p[1] * f

    polys = tuple(shapely.affinity.scale(b, f, f, origin=(0.0, 0.0)) for b in buildings)
    return District(f"citygrid-{seed}", (0.0, 0.0, width * f, height * f), polys,
                    tuple(Route(r.name, pt(r.start), pt(r.goal)) for r in routes),
                    tuple(Site(s.name, pt(s.position)) for s in sites),
                    hashlib.sha256(spec.encode()).hexdigest())
