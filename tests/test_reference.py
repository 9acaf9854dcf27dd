"""Tests of the RRT* reference path and the exact visibility-graph optimum."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from emcsim.config import ReferenceConfig, WorldConfig
from emcsim.world.maps import Map, generate_map, signed_distance_raster
from emcsim.world.reference import (
    ReferencePath,
    inflated_geometry,
    plan_reference,
    visibility_shortest_path,
)

MAP_IDS = (160, 878, 0, 1, 2)
CFG = ReferenceConfig()


@pytest.fixture(scope="module")
def planned() -> dict[int, tuple[Map, ReferencePath]]:
    out = {}
    for mid in MAP_IDS:
        m = generate_map(WorldConfig(map_id=mid))
        out[mid] = (m, plan_reference(m, CFG))
    return out


def _hand_map(obstacles: list[tuple[float, float, float, float]], start: tuple[float, float],
              goal: tuple[float, float]) -> Map:
    obs = np.array(obstacles, dtype=np.float64).reshape(-1, 4)
    return Map(map_id=999_999, obstacles=obs, start=np.array(start), goal=np.array(goal),
               sdf=signed_distance_raster(obs, 64), resolution=64, obstacles_removed=0)


@pytest.mark.parametrize("mid", MAP_IDS)
def test_reference_is_collision_free(planned, mid):
    m, ref = planned[mid]
    w = ref.waypoints
    assert w.dtype == np.float64 and w.ndim == 2 and w.shape[1] == 2
    np.testing.assert_array_equal(w[0], m.start)
    np.testing.assert_array_equal(w[-1], m.goal)
    lines = shapely.linestrings(np.stack([w[:-1], w[1:]], axis=1))
    assert not shapely.intersects(m.geometry, lines).any()
    # Also clear of the inflated geometry it was planned in.
    assert not shapely.intersects(inflated_geometry(m, CFG.inflation), lines).any()
    assert (w >= CFG.inflation).all() and (w <= 1.0 - CFG.inflation).all()
    assert (ref.points >= 0.0).all() and (ref.points <= 1.0).all()


@pytest.mark.parametrize("mid", MAP_IDS)
def test_resampling(planned, mid):
    m, ref = planned[mid]
    np.testing.assert_array_equal(ref.points[0], m.start)
    np.testing.assert_array_equal(ref.points[-1], m.goal)
    assert ref.points.shape == (len(ref.cumlen), 2)
    assert ref.cumlen[0] == 0.0 and ref.cumlen[-1] == ref.length
    ds = np.diff(ref.cumlen)
    np.testing.assert_allclose(ds[:-1], CFG.spacing, rtol=0, atol=1e-12)
    assert 0.0 < ds[-1] <= CFG.spacing + 1e-12
    # Chords are at most the arc step (shorter only across a waypoint corner).
    chord = np.linalg.norm(np.diff(ref.points, axis=0), axis=1)
    assert (chord <= ds + 1e-12).all()
    assert np.median(chord[:-1]) == pytest.approx(CFG.spacing, abs=1e-12)
    seg = np.linalg.norm(np.diff(ref.waypoints, axis=0), axis=1)
    assert ref.length == pytest.approx(seg.sum(), abs=1e-12)
    # Every resampled point lies on the polyline.
    poly = shapely.LineString(ref.waypoints)
    assert shapely.distance(poly, shapely.points(ref.points)).max() < 1e-12


def test_deterministic(planned):
    m, ref = planned[160]
    again = plan_reference(generate_map(WorldConfig(map_id=160)), CFG)
    for name in ("waypoints", "points", "cumlen"):
        np.testing.assert_array_equal(getattr(ref, name), getattr(again, name))
    assert ref.length == again.length


@pytest.mark.parametrize("mid", MAP_IDS)
def test_rrt_star_against_optimum(planned, mid):
    m, ref = planned[mid]
    path, opt = visibility_shortest_path(m, CFG.inflation)
    np.testing.assert_array_equal(path[0], m.start)
    np.testing.assert_array_equal(path[-1], m.goal)
    assert ref.length >= opt - 1e-9
    assert ref.length / opt <= 1.5


def test_visibility_one_corner():
    inf = 0.025
    m = _hand_map([(0.4, 0.4, 0.6, 0.6)], (0.05, 0.05), (0.95, 0.95))
    path, length = visibility_shortest_path(m, inf)
    corner = np.array([0.4 - inf, 0.6 + inf])  # or its mirror image: the same length
    expect = np.linalg.norm(m.start - corner) + np.linalg.norm(corner - m.goal)
    assert length == pytest.approx(expect, abs=1e-12)
    assert len(path) == 3
    assert np.allclose(path[1], corner) or np.allclose(path[1], corner[::-1])


def test_visibility_two_corners_and_free_line():
    inf = 0.025
    m = _hand_map([(0.3, 0.2, 0.7, 0.8)], (0.05, 0.5), (0.95, 0.5))
    _, length = visibility_shortest_path(m, inf)
    c1 = np.array([0.3 - inf, 0.8 + inf])
    expect = 2 * np.linalg.norm(m.start - c1) + (0.4 + 2 * inf)
    assert length == pytest.approx(expect, abs=1e-12)
    # No obstacles: the straight line.
    empty = _hand_map([], (0.05, 0.05), (0.95, 0.95))
    path, length = visibility_shortest_path(empty, inf)
    assert len(path) == 2 and length == pytest.approx(0.9 * math.sqrt(2), abs=1e-12)


def test_visibility_blocked_raises():
    wall = _hand_map([(0.5, 0.0, 0.52, 1.0)], (0.05, 0.05), (0.95, 0.95))
    with pytest.raises(ValueError, match="no path"):
        visibility_shortest_path(wall, 0.025)
    with pytest.raises(RuntimeError, match="map 999999"):
        plan_reference(wall, CFG)


def _grid_shortest(m: Map, inflation: float, n: int) -> float:
    """16-connected grid Dijkstra on nodes ``(i, j) / n``; independent of shapely."""
    sub = 4  # edges are checked at quarter steps on a 4x finer raster
    f = n * sub
    c = np.arange(f + 1) / f
    x, y = np.meshgrid(c, c, indexing="ij")
    blocked = (x < inflation) | (x > 1 - inflation) | (y < inflation) | (y > 1 - inflation)
    for b in m.obstacles:
        blocked |= ((x > b[0] - inflation) & (x < b[2] + inflation)
                    & (y > b[1] - inflation) & (y < b[3] + inflation))
    moves = [(1, 0), (0, 1), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1)]
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    rows, cols, w = [], [], []
    for dx, dy in moves:
        i0, i1 = max(0, -dx), n + 1 - max(0, dx)
        j0, j1 = max(0, -dy), n + 1 - max(0, dy)
        ii, jj = np.meshgrid(np.arange(i0, i1), np.arange(j0, j1), indexing="ij")
        ok = np.ones(ii.shape, dtype=bool)
        for k in range(sub + 1):  # the points at quarter steps are fine-raster nodes
            ok &= ~blocked[ii * sub + k * dx, jj * sub + k * dy]
        rows.append(idx[ii, jj][ok])
        cols.append(idx[ii + dx, jj + dy][ok])
        w.append(np.full(ok.sum(), math.hypot(dx, dy) / n))
    r, cc, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
    g = coo_matrix((ww, (r, cc)), shape=(idx.size, idx.size)).tocsr()
    s = idx[round(m.start[0] * n), round(m.start[1] * n)]
    t = idx[round(m.goal[0] * n), round(m.goal[1] * n)]
    return float(dijkstra(g, directed=False, indices=s)[t])


def test_visibility_against_grid_dijkstra(planned):
    m, _ = planned[160]
    n = 400
    assert m.start[0] * n == round(m.start[0] * n) and m.goal[1] * n == round(m.goal[1] * n)
    _, opt = visibility_shortest_path(m, CFG.inflation)
    grid = _grid_shortest(m, CFG.inflation, n)
    assert math.isfinite(grid)
    # The grid path is a feasible path (checked on a raster 4x finer than its step), so
    # it cannot be much shorter than the optimum; 16-connectivity costs at most ~2.7 %.
    assert grid >= opt - 2.0 / n
    assert grid <= opt * 1.04
