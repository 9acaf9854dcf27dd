"""Tests of the motion-primitive library D_alpha."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.distance import directed_hausdorff

from emcsim.config import LibraryConfig, VehicleConfig
from emcsim.control.primitives import (
    PrimitiveLibrary,
    _dispersion_select,
    _rollout_all,
    build_library,
    candidate_actions,
)
from emcsim.control.vehicle import step

CFG = LibraryConfig(K=50, branches=5, segments=3)
VEH = VehicleConfig()


@pytest.fixture(scope="module")
def lib() -> PrimitiveLibrary:
    return build_library(CFG, VEH)


def _py_rollout(actions: np.ndarray, v: float, wheelbase: float, dt: float) -> np.ndarray:
    """Body-frame rollout with the pure-Python step, written here."""
    out = np.empty((*actions.shape, 3))
    for k, row in enumerate(actions):
        x = y = th = 0.0
        for h, delta in enumerate(row):
            x, y, th = step.py_func(x, y, th, float(delta), v, wheelbase, dt)
            out[k, h] = (x, y, th)
    return out


def _hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    return max(directed_hausdorff(a[:, :2], b[:, :2])[0], directed_hausdorff(b[:, :2],
                                                                             a[:, :2])[0])


def _polyline_length(poses: np.ndarray) -> np.ndarray:
    """Length of origin -> pose_1 -> ... -> pose_H for each primitive, shape (K,)."""
    pts = np.concatenate([np.zeros((poses.shape[0], 1, 2)), poses[:, :, :2]], axis=1)
    return np.linalg.norm(np.diff(pts, axis=1), axis=2).sum(axis=1)


def test_shapes_and_parameters(lib: PrimitiveLibrary) -> None:
    assert lib.actions.shape == (CFG.K, CFG.H)
    assert lib.poses.shape == (CFG.K, CFG.H, 3)
    assert lib.K == CFG.K and lib.H == CFG.H
    assert lib.dt == pytest.approx(CFG.horizon_s / CFG.H, rel=1e-15)
    assert lib.speed == VEH.speed and lib.wheelbase == VEH.wheelbase
    assert lib.arc_length == pytest.approx(VEH.speed * CFG.horizon_s, rel=1e-14)
    np.testing.assert_allclose(lib.steering_magnitude, np.abs(lib.actions).mean(axis=1))


def test_body_frame(lib: PrimitiveLibrary) -> None:
    for k in range(lib.K):
        first = step.py_func(0.0, 0.0, 0.0, float(lib.actions[k, 0]), lib.speed, lib.wheelbase,
                             lib.dt)
        np.testing.assert_allclose(lib.poses[k, 0], first, rtol=0, atol=1e-14)


def test_poses_are_rollouts_of_actions(lib: PrimitiveLibrary) -> None:
    expected = _py_rollout(lib.actions, lib.speed, lib.wheelbase, lib.dt)
    np.testing.assert_allclose(lib.poses, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize(("branches", "segments", "H"), [(5, 3, 10), (3, 4, 10), (4, 3, 7),
                                                         (2, 1, 5), (1, 2, 2)])
def test_candidate_actions(branches: int, segments: int, H: int) -> None:  # noqa: N803
    cfg = LibraryConfig(K=1, branches=branches, segments=segments, H=H, steer_range=0.3)
    cand = candidate_actions(cfg)
    assert cand.shape == (branches**segments, H)
    values = np.linspace(-0.3, 0.3, branches)
    pieces = np.array_split(np.arange(H), segments)
    seen = set()
    for row in cand:
        combo = []
        for idx in pieces:
            seg = row[idx]
            assert np.all(seg == seg[0]), "steering is constant within a segment"
            assert np.any(np.isclose(values, seg[0], rtol=0, atol=1e-15))
            combo.append(float(seg[0]))
        seen.add(tuple(combo))
    assert len(seen) == branches**segments
    # Lexicographic order of the branch indices.
    expected = [tuple(values[list(c)]) for c in itertools.product(range(branches),
                                                                  repeat=segments)]
    assert [tuple(row[[p[0] for p in pieces]]) for row in cand] == expected


def test_segment_lengths_follow_array_split() -> None:
    cfg = LibraryConfig(K=1, branches=2, segments=3, H=10, steer_range=0.3)
    cand = candidate_actions(cfg)
    # Row of branch indices (0, 1, 0): -0.3 x 4, +0.3 x 3, -0.3 x 3 (array_split: 4, 3, 3).
    np.testing.assert_array_equal(cand[2], [-0.3] * 4 + [0.3] * 3 + [-0.3] * 3)


def test_dispersion_selection_distinct_deterministic_straight(lib: PrimitiveLibrary) -> None:
    assert len({tuple(r) for r in lib.actions}) == CFG.K
    again = build_library(CFG, VEH)
    assert again.content_hash == lib.content_hash
    np.testing.assert_array_equal(again.actions, lib.actions)
    assert np.any(np.all(lib.actions == 0.0, axis=1)), "the straight candidate is kept"
    cand = candidate_actions(CFG)
    rows = {tuple(r) for r in cand}
    assert all(tuple(r) in rows for r in lib.actions)


def test_first_selection() -> None:
    cfg = LibraryConfig(K=17, branches=5, segments=3, selection="first")
    lib = build_library(cfg, VEH)
    np.testing.assert_array_equal(lib.actions, candidate_actions(cfg)[:17])


@pytest.mark.parametrize(("branches", "segments", "H", "K"), [(4, 2, 6, 12), (5, 3, 10, 50)])
def test_greedy_farthest_point_property(branches: int, segments: int, H: int,  # noqa: N803
                                        K: int) -> None:  # noqa: N803
    cfg = LibraryConfig(K=K, branches=branches, segments=segments, H=H, horizon_s=0.1 * H)
    cand = candidate_actions(cfg)
    if branches % 2 == 0:  # an even branch count has no exactly straight candidate
        assert not np.any(np.all(cand == 0.0, axis=1))
    dt = cfg.horizon_s / cfg.H
    poses = _py_rollout(cand, VEH.speed, VEH.wheelbase, dt)
    n = len(cand)
    straightest = int(np.argmin(np.abs(cand).sum(axis=1)))
    order = _dispersion_select(_rollout_all(cand, VEH.speed, VEH.wheelbase, dt), straightest, K)
    # Hausdorff distances (scipy) from every candidate to each chosen one but the last.
    D = np.full((n, n), np.nan)  # noqa: N806
    for j in order[:-1]:
        D[:, j] = [_hausdorff(poses[i], poses[j]) for i in range(n)]
    assert order[0] == straightest
    assert len(set(order.tolist())) == K
    for s in range(1, K):
        prev = order[:s]
        rest = np.setdiff1d(np.arange(n), prev)
        mind = D[np.ix_(rest, prev)].min(axis=1)
        chosen = D[order[s], prev].min()
        assert chosen >= mind.max() - 1e-12, f"step {s}: not the farthest candidate"
    lib = build_library(cfg, VEH)
    np.testing.assert_array_equal(lib.actions, cand[np.sort(order)])


def test_save_load_round_trip(lib: PrimitiveLibrary, tmp_path: Path) -> None:
    path = tmp_path / "lib.npz"
    lib.save(path)
    back = PrimitiveLibrary.load(path)
    assert back.content_hash == lib.content_hash
    np.testing.assert_array_equal(back.actions, lib.actions)
    np.testing.assert_array_equal(back.poses, lib.poses)
    assert (back.speed, back.dt, back.wheelbase) == (lib.speed, lib.dt, lib.wheelbase)
    assert [p.name for p in tmp_path.iterdir()] == ["lib.npz"], "no temp file left behind"


def test_content_hash_sees_every_field(lib: PrimitiveLibrary) -> None:
    assert lib.at_speed(lib.speed * 1.5).content_hash != lib.content_hash
    poses = lib.poses.copy()
    poses[3, 4, 1] += 1e-12
    other = PrimitiveLibrary(lib.actions, poses, lib.speed, lib.dt, lib.wheelbase)
    assert other.content_hash != lib.content_hash


@pytest.mark.parametrize("factor", [0.5, 1.5, 2.0])
def test_at_speed(lib: PrimitiveLibrary, factor: float) -> None:
    v2 = lib.speed * factor
    fast = lib.at_speed(v2)
    np.testing.assert_array_equal(fast.actions, lib.actions)
    assert fast.speed == v2 and fast.dt == lib.dt and fast.wheelbase == lib.wheelbase
    assert fast.arc_length / lib.arc_length == pytest.approx(factor, rel=1e-14)
    np.testing.assert_allclose(fast.poses, _py_rollout(lib.actions, v2, lib.wheelbase, lib.dt),
                               rtol=0, atol=1e-12)
    # Same as building at that speed: the selection is made at the nominal speed.
    built = build_library(CFG, VEH, speed=v2)
    np.testing.assert_array_equal(built.actions, lib.actions)
    np.testing.assert_allclose(built.poses, fast.poses, rtol=0, atol=0)
    # Chords of arcs shorter than pi R grow with the arc: longer trajectories when faster.
    chord_fast, chord = _polyline_length(fast.poses), _polyline_length(lib.poses)
    if factor > 1:
        assert np.all(chord_fast > chord)
    else:
        assert np.all(chord_fast < chord)
    # A straight primitive's chord is exactly its arc length.
    k = int(np.flatnonzero(np.all(lib.actions == 0.0, axis=1))[0])
    assert chord_fast[k] == pytest.approx(fast.arc_length, rel=1e-12)
    assert np.all(chord_fast <= fast.arc_length * (1 + 1e-12))


def test_at_nominal_speed_is_identity(lib: PrimitiveLibrary) -> None:
    assert lib.at_speed(lib.speed).content_hash == lib.content_hash


def test_straight_primitive_geometry(lib: PrimitiveLibrary) -> None:
    k = int(np.flatnonzero(np.all(lib.actions == 0.0, axis=1))[0])
    s = lib.speed * lib.dt * np.arange(1, lib.H + 1)
    np.testing.assert_allclose(lib.poses[k, :, 0], s, atol=1e-15)
    np.testing.assert_array_equal(lib.poses[k, :, 1:], 0.0)
    assert math.isclose(lib.poses[k, -1, 0], lib.arc_length, rel_tol=1e-14)
