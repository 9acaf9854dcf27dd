"""Tests of the edge-server placement strategies."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from emcsim.config import WorldConfig
from emcsim.network.placement import (
    PLACEMENTS,
    place_uniform,
    place_voronoi,
    voronoi_regions,
)
from emcsim.rng import stream
from emcsim.world.maps import Map, generate_map


@pytest.fixture(scope="module")
def map160() -> Map:
    return generate_map(WorldConfig(map_id=160))


def _area_cv(points: np.ndarray) -> float:
    a = np.array([c.area for c in voronoi_regions(points)])
    return float(a.std() / a.mean())


@pytest.mark.parametrize("name", sorted(PLACEMENTS))
def test_points_free_and_deterministic(map160: Map, name: str) -> None:
    place = PLACEMENTS[name]
    p = place(map160, 20, stream(5, "placement"))
    assert p.shape == (20, 2)
    assert ((p > 0.0) & (p < 1.0)).all()
    assert (map160.exact_distance(p) > 0.0).all()
    q = place(map160, 20, stream(5, "placement"))
    np.testing.assert_array_equal(p, q)
    r = place(map160, 20, stream(6, "placement"))
    assert not np.array_equal(p, r)


def test_uniform_zero_and_negative(map160: Map) -> None:
    assert place_uniform(map160, 0, stream(0, "p")).shape == (0, 2)
    with pytest.raises(ValueError, match="^n:"):
        place_uniform(map160, -1, stream(0, "p"))


@pytest.mark.parametrize("n", [1, 2, 7, 20, 50])
def test_voronoi_regions_tile_square(n: int) -> None:
    pts = stream(n, "test-voronoi").random((n, 2))
    cells = voronoi_regions(pts)
    assert len(cells) == n
    assert sum(c.area for c in cells) == pytest.approx(1.0, abs=1e-9)
    for c, p in zip(cells, pts, strict=True):
        assert c.contains(shapely.Point(p))
        b = c.bounds
        assert b[0] >= 0.0 and b[1] >= 0.0 and b[2] <= 1.0 and b[3] <= 1.0
    # Each cell holds the points nearest to its site: check at the centroids.
    for k, c in enumerate(cells):
        z = np.array(c.centroid.coords[0])
        assert int(np.argmin(np.hypot(*(pts - z).T))) == k


def test_voronoi_regions_order_is_by_point() -> None:
    pts = np.array([[0.9, 0.9], [0.1, 0.1], [0.1, 0.9], [0.9, 0.1]])
    cells = voronoi_regions(pts)
    for c, p in zip(cells, pts, strict=True):
        assert np.allclose(c.centroid.coords[0], 0.5 + 0.25 * np.sign(p - 0.5))


def _matched_by_containment(pts: np.ndarray) -> list[shapely.Polygon]:
    """The cells of shapely's unordered diagram, clipped to the unit square, each found as
    the one that contains its site (the rule before GEOS's ``ordered`` output was used)."""
    box = shapely.box(0.0, 0.0, 1.0, 1.0)
    cells = shapely.intersection(
        np.asarray(shapely.get_parts(shapely.voronoi_polygons(shapely.multipoints(pts),
                                                              extend_to=box))), box)
    return [next(c for c in cells if c.contains(shapely.Point(p))) for p in pts]


@pytest.mark.parametrize("seed", range(4))
def test_voronoi_regions_are_the_cells_that_contain_their_sites(seed: int,
                                                                monkeypatch) -> None:
    """GEOS's ordered cells are, geometry for geometry, the cells found by containment;
    and when the ordered cells fail their check, or GEOS cannot order them, the matching
    gives the same cells."""
    import emcsim.network.placement as placement

    rng = stream(seed, "test-voronoi-order")
    for n in rng.integers(2, 60, 25):
        pts = rng.random((int(n), 2))
        want = _matched_by_containment(pts)
        got = voronoi_regions(pts)
        assert all(shapely.equals_identical(a, b) for a, b in zip(got, want, strict=True))
        with monkeypatch.context() as m:  # the ordered cells fail their check
            m.setattr(placement.shapely, "contains_xy",
                      lambda g, x, y: np.zeros(len(g), dtype=bool))
            matched = voronoi_regions(pts)
        with monkeypatch.context() as m:  # a GEOS before 3.12: no ordered cells
            m.setattr(placement, "_ORDERED", False)
            unordered = voronoi_regions(pts)
        for cells in (matched, unordered):
            assert all(shapely.equals_identical(a, b) for a, b in zip(cells, want, strict=True))


def test_voronoi_regions_rejects_bad_points() -> None:
    with pytest.raises(ValueError, match="^points"):
        voronoi_regions(np.array([[0.2, 0.2], [0.2, 0.2]]))
    with pytest.raises(ValueError, match="^points"):
        voronoi_regions(np.array([[0.2, 0.2], [1.2, 0.2]]))


def test_lloyd_equalises_cells(map160: Map) -> None:
    start = place_uniform(map160, 20, stream(160, "placement"))
    lloyd = place_voronoi(map160, 20, stream(160, "placement"))
    cv0, cv1 = _area_cv(start), _area_cv(lloyd)
    assert cv1 < cv0
    assert cv1 < 0.25


def test_voronoi_zero_iterations_is_uniform(map160: Map) -> None:
    a = place_voronoi(map160, 10, stream(1, "p"), iterations=0)
    b = place_uniform(map160, 10, stream(1, "p"))
    np.testing.assert_array_equal(a, b)


def test_centroid_inside_obstacle_is_projected() -> None:
    """One big central box: the single cell's centroid (0.5, 0.5) is projected out."""
    from emcsim.world.maps import signed_distance_raster

    obs = np.array([[0.3, 0.3, 0.7, 0.7]])
    m = Map(0, obs, np.array([0.05, 0.05]), np.array([0.95, 0.95]),
            signed_distance_raster(obs, 32), 32, 0)
    p = place_voronoi(m, 1, stream(0, "p"), iterations=3)
    d = m.exact_distance(p)
    assert (d > 0.0).all() and (d < 1e-3).all()
