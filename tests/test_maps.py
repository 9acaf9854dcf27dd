"""Tests of the seeded maps, the exact distance and the signed-distance raster."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from scipy import ndimage

from emcsim.config import WorldConfig
from emcsim.rng import stream
from emcsim.world.maps import (
    GOAL,
    START,
    Map,
    _draw_obstacles,
    box_signed_distance,
    generate_map,
)

UNIT_SQUARE = shapely.box(0.0, 0.0, 1.0, 1.0)


@pytest.fixture(scope="module")
def map160() -> Map:
    return generate_map(WorldConfig(map_id=160))


def _boxes(obstacles: np.ndarray) -> np.ndarray:
    return shapely.box(*obstacles.T)


def test_deterministic(map160: Map) -> None:
    again = generate_map(WorldConfig(map_id=160))
    np.testing.assert_array_equal(again.obstacles, map160.obstacles)
    np.testing.assert_array_equal(again.sdf, map160.sdf)
    other = generate_map(WorldConfig(map_id=161))
    assert other.obstacles.shape != map160.obstacles.shape or not np.array_equal(
        other.obstacles, map160.obstacles)


@pytest.mark.parametrize("mid", [160, 878])
def test_known_maps_are_solvable(mid: int) -> None:
    m = generate_map(WorldConfig(map_id=mid))
    assert m.obstacles.shape == (50, 4)
    assert m.obstacles_removed == 0 and m.solvable
    assert m.map_id == mid
    np.testing.assert_array_equal(m.start, START)
    np.testing.assert_array_equal(m.goal, GOAL)
    assert m.sdf.shape == (512, 512) and m.resolution == 512


@pytest.mark.parametrize("mid", [160, 878, 0, 1, 2])
def test_obstacles_are_valid_boxes_inside_the_square(mid: int) -> None:
    cfg = WorldConfig(map_id=mid)
    obs = generate_map(cfg).obstacles
    assert np.all(obs[:, 2] > obs[:, 0]) and np.all(obs[:, 3] > obs[:, 1])
    assert np.all(obs >= 0.0) and np.all(obs <= 1.0)
    # Sides are at most the largest size (clipping at the walls can only shrink them).
    assert np.all(obs[:, 2:] - obs[:, :2] <= cfg.obstacle_max_size + 1e-15)


@pytest.mark.parametrize("mid", [160, 878, 0, 1, 2, 3])
@pytest.mark.parametrize("clear", [0.07, 0.2])
def test_clear_disc_around_start_and_goal(mid: int, clear: float) -> None:
    m = generate_map(WorldConfig(map_id=mid, clear_radius=clear, sdf_resolution=64))
    boxes = _boxes(m.obstacles)
    for p in (START, GOAL):
        d = shapely.distance(shapely.Point(p), boxes)
        assert d.min() > clear


def test_raster_agrees_with_exact_distance(map160: Map) -> None:
    m = map160
    h = 1.0 / m.resolution
    pts = stream(11, "test-maps").uniform(0.0, 1.0, (4000, 2))
    exact = box_signed_distance(pts, m.obstacles)
    free = exact > 0
    assert free.mean() > 0.5
    ix = np.minimum((pts[:, 0] * m.resolution).astype(int), m.resolution - 1)
    iy = np.minimum((pts[:, 1] * m.resolution).astype(int), m.resolution - 1)
    raster = m.sdf[iy, ix]
    err = np.abs(raster[free] - exact[free])
    assert err.max() <= 1.5 * h, f"max error {err.max() / h:.3f} cells"
    # At the cell centres themselves the documented bound is one cell.
    centres = np.stack([(ix + 0.5) * h, (iy + 0.5) * h], axis=1)
    exact_c = box_signed_distance(centres, m.obstacles)
    free_c = exact_c > 0
    assert np.abs(raster[free_c] - exact_c[free_c]).max() <= 1.0 * h
    # The sign agrees away from the boundary.
    far = np.abs(exact_c) > 2 * h
    assert np.all(np.sign(raster[far]) == np.sign(exact_c[far]))


@pytest.mark.parametrize("mid", [160, 5])
def test_box_signed_distance_against_shapely(mid: int) -> None:
    m = generate_map(WorldConfig(map_id=mid, sdf_resolution=64))
    boxes = _boxes(m.obstacles)
    union = shapely.union_all(boxes)
    walls = UNIT_SQUARE.exterior
    pts = stream(12, "test-maps", mid).uniform(0.0, 1.0, (1500, 2))
    ours = box_signed_distance(pts, m.obstacles)
    geoms = shapely.points(pts)
    inside = shapely.contains_xy(boxes[:, None], pts[:, 0], pts[:, 1])  # (n_boxes, n_points)
    covered = shapely.intersects(union, geoms)
    outside = ~covered
    expected = np.minimum(shapely.distance(union, geoms), shapely.distance(walls, geoms))
    np.testing.assert_allclose(ours[outside], expected[outside], rtol=0, atol=1e-12)
    # Inside exactly one box: minus the distance to that box's boundary.
    one = inside.sum(axis=0) == 1
    assert one.any()
    which = inside.argmax(axis=0)
    depth = shapely.distance(shapely.get_exterior_ring(boxes[which]), geoms)
    np.testing.assert_allclose(ours[one], -depth[one], rtol=0, atol=1e-12)
    # Anywhere inside: negative, and not deeper than the union's depth (a lower bound).
    union_depth = shapely.distance(shapely.boundary(union), geoms)
    assert np.all(ours[covered & inside.any(axis=0)] <= 1e-12)
    assert np.all(-ours[covered] <= union_depth[covered] + 1e-12)


def test_box_signed_distance_outside_the_square() -> None:
    pts = np.array([[-0.1, 0.5], [0.5, 1.2], [0.5, 0.5]])
    d = box_signed_distance(pts, np.zeros((0, 4)))
    np.testing.assert_allclose(d, [-0.1, -0.2, 0.5], atol=1e-15)


def _independently_connected(obstacles: np.ndarray, clearance: float, res: int) -> bool:
    """Start-goal connectivity on an exact (shapely) clearance raster, 4-connected."""
    c = (np.arange(res) + 0.5) / res
    x, y = np.meshgrid(c, c)  # [iy, ix]
    pts = shapely.points(np.stack([x.ravel(), y.ravel()], axis=1))
    d = shapely.distance(UNIT_SQUARE.exterior, pts)
    if len(obstacles):
        union = shapely.union_all(_boxes(obstacles))
        d = np.minimum(d, np.where(shapely.intersects(union, pts), -1.0,
                                   shapely.distance(union, pts)))
    free = (d > clearance).reshape(res, res)
    labels, _ = ndimage.label(free)
    a = labels[int(START[1] * res), int(START[0] * res)]
    b = labels[int(GOAL[1] * res), int(GOAL[0] * res)]
    return bool(a != 0 and a == b)


def test_connectivity_rule_removes_obstacles_until_connected() -> None:
    removed = []
    for mid in (0, 1):
        cfg = WorldConfig(map_id=mid, n_obstacles=200, obstacle_min_size=0.1,
                          obstacle_max_size=0.2, sdf_resolution=64)
        m = generate_map(cfg, clearance=0.01)
        drawn = _draw_obstacles(cfg)
        assert len(m.obstacles) + m.obstacles_removed == len(drawn)
        # Removal is last-drawn-first: the kept obstacles are a prefix of the draw.
        np.testing.assert_array_equal(m.obstacles, drawn[: len(m.obstacles)])
        assert _independently_connected(m.obstacles, 0.01, 256)
        assert not _independently_connected(drawn, 0.01, 256), "the full draw is blocked"
        assert m.solvable == (m.obstacles_removed == 0)
        removed.append(m.obstacles_removed)
    assert max(removed) > 0


# -- a random map generated once a machine (emcsim.world.world._random_map) -------------------
@pytest.mark.parametrize("map_id", [160, 11, 0])  # 11: 16 obstacles removed
def test_a_random_map_read_from_disk_is_the_generated_one(map_id: int, tmp_path,
                                                          monkeypatch) -> None:
    from emcsim.config import Scenario
    from emcsim.world.world import _random_map

    monkeypatch.setenv("EMCSIM_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(_numba_folder()))  # the kernels as cached
    sc = Scenario().with_overrides({"world.map_id": map_id})
    clearance = max(sc.vehicle.radius, sc.reference.inflation)
    want = generate_map(sc.world, clearance=clearance)
    made = _random_map(sc.world, clearance)  # generated, and kept on disk
    assert any(tmp_path.rglob("*.npy"))
    read = _random_map(sc.world, clearance)  # read back
    for m in (made, read):
        assert (m.map_id, m.resolution, m.obstacles_removed) == \
            (want.map_id, want.resolution, want.obstacles_removed)
        assert m.obstacles.tobytes() == want.obstacles.tobytes()
        assert m.sdf.tobytes() == want.sdf.tobytes() and m.sdf.flags.c_contiguous
        assert np.array_equal(m.start, want.start) and np.array_equal(m.goal, want.goal)


def _numba_folder():
    from emcsim._numba_cache import cache_folder

    return cache_folder()


def test_a_world_read_from_disk_does_not_import_scipy_ndimage(tmp_path, monkeypatch) -> None:
    """A process that finds the map's raster on disk (written here) neither builds it nor
    imports scipy.ndimage (a third of a worker's imports)."""
    import os
    import subprocess
    import sys

    from emcsim.config import Scenario
    from emcsim.world.world import _random_map

    env = {**os.environ, "EMCSIM_CACHE_DIR": str(tmp_path),
           "NUMBA_CACHE_DIR": str(_numba_folder())}
    monkeypatch.setenv("EMCSIM_CACHE_DIR", str(tmp_path))
    sc = Scenario()
    _random_map(sc.world, max(sc.vehicle.radius, sc.reference.inflation))  # onto the disk
    code = ("import sys\nfrom emcsim.config import Scenario\n"
            "from emcsim.world.world import world_for\nworld_for(Scenario())\n"
            "print('scipy.ndimage' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=120, check=True).stdout.split()
    assert out[-1] == "False"
