"""Polygon kernels against shapely: exact distance to 1e-9, line of sight exactly."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from emcsim.world.citygrid import city_grid
from emcsim.world.polygons import (
    polygon_arrays,
    polygons_signed_distance,
    segment_hits_polygons,
)


@pytest.fixture(scope="module")
def polys():
    d = city_grid(blocks_x=3, blocks_y=3, irregularity=0.8, seed=5)
    holed = shapely.Polygon([(20, 1), (28, 1), (28, 9), (20, 9)],
                            [[(22, 3), (26, 3), (26, 7), (22, 7)]])  # beside the grid
    return [*d.obstacles, holed]


def test_signed_distance_matches_shapely(polys) -> None:
    """Non-overlapping polygons (the generator's buildings and a holed square): inside,
    the depth is the distance to the boundary; overlapping obstacles would give the
    deepest single-polygon depth, a lower bound (as for boxes)."""
    edges, offs = polygon_arrays(polys)
    union = shapely.union_all(polys)
    boundary = union.boundary
    pts = np.random.default_rng(0).uniform(0, 30, (4000, 2))
    pts = np.vstack([pts, [[24.0, 5.0], [21.0, 2.0]]])  # inside the hole, inside the ring
    got = polygons_signed_distance(pts, edges, offs)
    geo = shapely.points(pts)
    inside = shapely.covers(union, geo)
    want = np.where(inside, -shapely.distance(boundary, geo), shapely.distance(union, geo))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    assert got[-2] > 0 and got[-1] < 0  # the hole is free, the ring is not


def test_line_of_sight_matches_shapely(polys) -> None:
    edges, offs = polygon_arrays(polys)
    union = shapely.union_all(polys)
    rng = np.random.default_rng(1)
    a = rng.uniform(0, 30, (3000, 2))
    b = a + rng.normal(0, 2.5, (3000, 2))
    segs = shapely.linestrings(np.stack([a, b], axis=1))
    want = shapely.intersects(segs, union)
    got = np.array([segment_hits_polygons(*p, *q, edges, offs) for p, q in zip(a, b,
                                                                                   strict=True)])
    assert (got == want).all()
    assert want.any() and (~want).any()


def test_no_polygons_is_free_everywhere() -> None:
    edges, offs = polygon_arrays([])
    assert np.isinf(polygons_signed_distance(np.array([[0.3, 0.4]]), edges, offs)[0])
    assert not segment_hits_polygons(0, 0, 1, 1, edges, offs)
