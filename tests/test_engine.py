"""Tests of the numba MPC engine: primitive evaluation, blind spots, arrival, one step.

The numba kernels (:mod:`emcsim.control.cost`, :mod:`emcsim.control.mpc`) are checked
against the independent NumPy evaluation (:mod:`emcsim.control.numpy_cost`), against
features recomputed here from the formulas of docs/model.md, and against themselves run
as pure Python (``NUMBA_DISABLE_JIT=1``).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from emcsim.config import LibraryConfig, Scenario
from emcsim.control.cost import evaluate_primitives, nearest_reference_index, reference_segment
from emcsim.control.frechet import frechet_distance
from emcsim.control.mpc import (
    REASON_COLLISION,
    REASON_REACHED,
    REASON_RUNNING,
    REASON_TIMEOUT,
    EngineArrays,
    execute_step,
    make_scratch,
    plan_tick,
    run_mpc_episode,
    tick_weights,
)
from emcsim.control.numpy_cost import evaluate_numpy
from emcsim.control.vehicle import step
from emcsim.sim.episode import engine_arrays, local_samples
from emcsim.world.world import World, world_for

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return Scenario()


@pytest.fixture(scope="module")
def world(scenario: Scenario) -> World:
    return world_for(scenario)


@pytest.fixture(scope="module")
def arrays(world: World, scenario: Scenario) -> EngineArrays:
    return engine_arrays(world, scenario)


def _segment(a: EngineArrays, x: float, y: float, h: int) -> np.ndarray:
    n0, _ = nearest_reference_index(a.ref, x, y)
    seg = np.empty((h, 2))
    reference_segment(a.ref, a.spacing, n0, a.step_len, seg)
    return seg


def _straight(a: EngineArrays) -> int:
    (j,) = np.flatnonzero(np.all(a.actions == 0.0, axis=1))
    return int(j)


def _poses(world: World, n_random: int = 12) -> list[tuple[float, float, float]]:
    """Poses along the reference path (heading along it) and random poses in free space."""
    ref = world.reference.points
    out = [tuple(float(v) for v in world.start_pose)]
    for i in np.linspace(0, len(ref) - 2, 10).astype(int):
        d = ref[i + 1] - ref[i]
        out.append((float(ref[i, 0]), float(ref[i, 1]), math.atan2(d[1], d[0])))
    rng = np.random.default_rng(12345)
    while len(out) < 11 + n_random:
        p = rng.uniform(0.0, 1.0, 2)
        if world.map.exact_distance(p[None])[0] > 0.015:
            out.append((float(p[0]), float(p[1]), float(rng.uniform(-math.pi, math.pi))))
    # near the destination: arrivals inside the horizon
    g = world.map.goal
    out.append((float(g[0]) - 0.1, float(g[1]) - 0.08, 0.6))
    out.append((float(g[0]) - 0.05 / math.sqrt(2), float(g[1]) - 0.05 / math.sqrt(2),
                math.pi / 4))
    return out


# -- evaluate_primitives against the NumPy implementation ---------------------------


def test_plan_tick_matches_numpy_all_primitives(world: World, arrays: EngineArrays) -> None:
    a = arrays
    k, h = a.bx.shape
    idx = np.arange(k, dtype=np.int64)
    sc = make_scratch(h, k)
    n_coll = 0
    for x, y, th in _poses(world):
        best, cost, allc = plan_tick(a, x, y, th, idx, sc)
        seg = _segment(a, x, y, h)
        np.testing.assert_array_equal(sc.seg, seg)  # plan_tick used the same segment
        w = tick_weights(a, x, y)
        ref_costs, ref_coll = evaluate_numpy(a, x, y, th, idx, seg, w)
        np.testing.assert_allclose(sc.costs[:k], ref_costs, rtol=1e-9, atol=0.0)
        np.testing.assert_array_equal(sc.collides[:k], ref_coll)
        assert best == int(np.argmin(ref_costs))
        assert cost == sc.costs[best]
        assert allc == bool(ref_coll.all())
        n_coll += int(ref_coll.sum())
    assert n_coll > 0  # some poses exercise the collision feature


def test_evaluate_primitives_direct_subset(world: World, arrays: EngineArrays) -> None:
    """Direct call on a random subset with repeats, in sample order."""
    a = arrays
    k, h = a.bx.shape
    rng = np.random.default_rng(7)
    for x, y, th in _poses(world, n_random=4)[::3]:
        idx = rng.integers(0, k, 37).astype(np.int64)
        seg = _segment(a, x, y, h)
        w = tick_weights(a, x, y)
        costs = np.empty(idx.size)
        coll = np.empty(idx.size, dtype=np.bool_)
        evaluate_primitives(x, y, th, idx, a.bx, a.by, a.steer, seg, a.gx, a.gy, w, a.sdf,
                            a.res, a.d_safe, a.r_check, a.goal_tol, a.extra, costs, coll,
                            np.empty((h, 2)), np.empty(h))
        ref_costs, ref_coll = evaluate_numpy(a, x, y, th, idx, seg, w)
        np.testing.assert_allclose(costs, ref_costs, rtol=1e-9, atol=0.0)
        np.testing.assert_array_equal(coll, ref_coll)


def test_tick_weights_near_and_far(world: World, arrays: EngineArrays,
                                   scenario: Scenario) -> None:
    a = arrays
    far = np.array(scenario.cost.weights_far)
    near = np.array(scenario.cost.weights_near)
    np.testing.assert_array_equal(tick_weights(a, *world.start_pose[:2]), far)
    g = world.map.goal
    # 0.05 from the destination (free disc of radius clear_radius around it)
    np.testing.assert_array_equal(tick_weights(a, g[0] - 0.035, g[1] - 0.035), near)
    # beyond sight_range: far even in the open
    np.testing.assert_array_equal(tick_weights(a, g[0] - 0.25, g[1] - 0.25), far)


def test_plan_tick_matches_numpy_with_sensing(world: World) -> None:
    scen = Scenario().with_overrides({"sensing.kind": "mud"})
    a = engine_arrays(world_for(scen), scen)
    k, h = a.bx.shape
    idx = np.arange(k, dtype=np.int64)
    sc = make_scratch(h, k)
    x, y, th = (float(v) for v in world.start_pose)
    plan_tick(a, x, y, th, idx, sc)
    ref_costs, _ = evaluate_numpy(a, x, y, th, idx, _segment(a, x, y, h), tick_weights(a, x, y))
    np.testing.assert_allclose(sc.costs[:k], ref_costs, rtol=1e-9, atol=0.0)


# -- blind spots -------------------------------------------------------------------


@pytest.mark.parametrize("y", [0.3, 0.5])
def test_blind_spot_facing_wall(arrays: EngineArrays, y: float) -> None:
    """Every primitive from x=0.02 heading into the left wall collides: least-bad wins."""
    a = arrays
    k, h = a.bx.shape
    idx = np.arange(k, dtype=np.int64)
    sc = make_scratch(h, k)
    best, cost, allc = plan_tick(a, 0.02, y, math.pi, idx, sc)
    assert allc
    assert sc.collides[:k].all()
    assert best == int(np.argmin(sc.costs[:k]))
    assert cost == sc.costs[:k].min()
    # a permuted sample set picks the same least-bad primitive (ties aside)
    perm = np.random.default_rng(1).permutation(k).astype(np.int64)
    sc2 = make_scratch(h, k)
    best2, cost2, allc2 = plan_tick(a, 0.02, y, math.pi, perm, sc2)
    assert allc2 and cost2 == cost
    assert sc2.costs[:k][np.argsort(perm)].tolist() == sc.costs[:k].tolist()


def test_blind_flag_is_all_of_the_sample_set(world: World, arrays: EngineArrays) -> None:
    a = arrays
    k, h = a.bx.shape
    sc = make_scratch(h, k)
    idx = np.arange(k, dtype=np.int64)
    _, _, allc = plan_tick(a, *world.start_pose, idx, sc)
    assert not allc  # open space
    # a pose where some, but not all, primitives collide: the flag is False
    x, y, th = 0.035, 0.5, math.pi / 2  # along the left wall: left turns hit it
    _, _, allc = plan_tick(a, x, y, th, idx, sc)
    coll = sc.collides[:k].copy()
    assert coll.any() and not coll.all()
    assert not allc
    # restricted to the colliding samples it is a blind spot
    sub = idx[coll]
    sc2 = make_scratch(h, sub.size)
    j, _, allc_sub = plan_tick(a, x, y, th, sub, sc2)
    assert allc_sub and j in set(sub.tolist())


# -- arrival -----------------------------------------------------------------------


def test_arrival_stops_prediction_at_goal(world: World, arrays: EngineArrays,
                                          scenario: Scenario) -> None:
    """Straight primitive from 0.02 before the goal, into the corner (1, 1)."""
    a = arrays
    h = a.bx.shape[1]
    j = _straight(a)
    g = world.map.goal
    d = 0.02 / math.sqrt(2)
    x, y, th = float(g[0] - d), float(g[1] - d), math.pi / 4
    # without the arrival rule the straight run would leave the map through the corner
    px = x + math.cos(th) * a.bx[j] - math.sin(th) * a.by[j]
    py = y + math.sin(th) * a.bx[j] + math.cos(th) * a.by[j]
    assert (np.maximum(px, py) >= 1.0).any()
    sc = make_scratch(h, 1)
    _, cost, allc = plan_tick(a, x, y, th, np.array([j], dtype=np.int64), sc)
    assert not allc and not sc.collides[0]
    # independent cost: every pose after arrival repeats the arrival pose
    arrived = np.array([px[0], py[0]])
    assert math.dist(arrived, g) <= scenario.mpc.goal_tolerance
    traj = np.repeat(arrived[None], h, axis=0)
    seg = _segment(a, x, y, h)
    w = np.array(scenario.cost.weights_near)  # destination in clear sight
    np.testing.assert_array_equal(tick_weights(a, x, y), w)
    sdf = np.array([a.sdf[int(p[1] * a.res), int(p[0] * a.res)] for p in traj])
    clear = np.maximum(0.0, 1.0 - sdf / a.d_safe).mean()
    expected = (w[0] * frechet_distance(traj, seg) + w[1] * a.steer[j]
                + w[2] * math.dist(arrived, g) + w[3] * clear)
    assert cost == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_arrival_from_005_matches_numpy(world: World, arrays: EngineArrays) -> None:
    """0.05 from the goal heading at it: many predictions arrive and then stop."""
    a = arrays
    k, h = a.bx.shape
    g = world.map.goal
    d = 0.05 / math.sqrt(2)
    x, y, th = float(g[0] - d), float(g[1] - d), math.pi / 4
    c, s = math.cos(th), math.sin(th)
    px = x + c * a.bx - s * a.by
    py = y + s * a.bx + c * a.by
    near = (px - a.gx) ** 2 + (py - a.gy) ** 2 <= a.goal_tol**2
    arrives = near.any(axis=1)
    assert arrives.sum() > 10
    # some arriving predictions would leave the map if they did not stop
    assert (arrives & (np.maximum(px, py) >= 1.0).any(axis=1)).any()
    idx = np.arange(k, dtype=np.int64)
    sc = make_scratch(h, k)
    plan_tick(a, x, y, th, idx, sc)
    ref_costs, ref_coll = evaluate_numpy(a, x, y, th, idx, _segment(a, x, y, h),
                                         tick_weights(a, x, y))
    np.testing.assert_allclose(sc.costs[:k], ref_costs, rtol=1e-9, atol=0.0)
    np.testing.assert_array_equal(sc.collides[:k], ref_coll)
    # the straight primitive arrives (at its third pose) and does not collide
    j = _straight(a)
    assert arrives[j] and not sc.collides[j]


# -- execute_step ------------------------------------------------------------------


def _region(a: EngineArrays, x: float, y: float) -> int:
    """Region id of the nearest raster cell, clipped to the map."""
    ix = min(max(int(x * a.res), 0), a.res - 1)
    iy = min(max(int(y * a.res), 0), a.res - 1)
    return int(a.regions[iy, ix])


def _features(world: World, a: EngineArrays, nx: float, ny: float, delta: float,
              blind: bool) -> np.ndarray:
    """The one-pose features of docs/model.md, computed here."""
    ref = world.reference.points
    g = world.map.goal
    d_ref = float(np.min(np.hypot(ref[:, 0] - nx, ref[:, 1] - ny)))
    inside = 0.0 <= nx < 1.0 and 0.0 <= ny < 1.0
    sdf = float(a.sdf[int(ny * a.res), int(nx * a.res)]) if inside else -1.0
    exact = float(world.map.exact_distance(np.array([[nx, ny]]))[0])
    extra = float(blind) + float(a.region_penalty[_region(a, nx, ny)])
    return np.array([d_ref, abs(delta), math.hypot(nx - g[0], ny - g[1]),
                     max(0.0, 1.0 - sdf / a.d_safe), float(exact < a.r_car), extra])


def _check_step(world: World, a: EngineArrays, x: float, y: float, th: float, j: int,
                blind: bool) -> tuple[float, int]:
    h = a.bx.shape[1]
    sc = make_scratch(h, 1)
    nx, ny, nth, cost, clear, reason, region = execute_step(a, x, y, th, j, blind, sc)
    assert region == _region(a, nx, ny)
    delta = float(a.actions[j, 0])
    speed = float(a.region_speed[_region(a, x, y)])  # the region at the start of the step
    assert (nx, ny, nth) == step(x, y, th, delta, speed, a.wheelbase, a.period)
    exact = float(world.map.exact_distance(np.array([[nx, ny]]))[0])
    assert clear == exact
    f = _features(world, a, nx, ny, delta, blind)
    w = tick_weights(a, x, y)  # weights of s_t, the pose before the step
    assert cost == pytest.approx(float(w @ f), rel=1e-12, abs=1e-14)
    if exact < a.r_car:
        assert reason == REASON_COLLISION
    elif math.hypot(nx - a.gx, ny - a.gy) <= a.goal_tol:
        assert reason == REASON_REACHED
    else:
        assert reason == REASON_RUNNING
    return exact, reason


def test_execute_step_pose_and_cost(world: World, arrays: EngineArrays) -> None:
    a = arrays
    k = a.bx.shape[0]
    rng = np.random.default_rng(3)
    for i, (x, y, th) in enumerate(_poses(world, n_random=6)):
        for j in rng.integers(0, k, 4):
            _check_step(world, a, x, y, th, int(j), blind=bool(i % 2))


def test_execute_step_blind_adds_extra_penalty(world: World, arrays: EngineArrays) -> None:
    a = arrays
    x, y, th = (float(v) for v in world.start_pose)
    j = _straight(a)
    sc = make_scratch(a.bx.shape[1], 1)
    c0 = execute_step(a, x, y, th, j, False, sc)[3]
    c1 = execute_step(a, x, y, th, j, True, sc)[3]
    assert c1 - c0 == pytest.approx(tick_weights(a, x, y)[5], rel=1e-12)


def test_execute_step_in_icy_region(world: World) -> None:
    """Sensing: the true speed and penalty of the region drive the executed step."""
    scen = Scenario().with_overrides({"sensing.kind": "icy"})
    a = engine_arrays(world_for(scen), scen)
    iy, ix = np.argwhere(a.regions == 1)[len(np.argwhere(a.regions == 1)) // 2]
    x, y = (ix + 0.5) / a.res, (iy + 0.5) / a.res
    assert a.region_speed[1] != a.speed and a.region_penalty[1] > 0
    k = a.bx.shape[0]
    for j in (0, k // 2, k - 1):
        for th in (0.0, 2.0):
            _check_step(world, a, float(x), float(y), th, j, blind=False)
    sc = make_scratch(a.bx.shape[1], 1)
    assert execute_step(a, float(x), float(y), 0.0, 0, False, sc)[6] == 1


def test_execute_step_collision_with_wall(world: World, arrays: EngineArrays) -> None:
    a = arrays
    j = _straight(a)
    # 0.0115 from the left wall heading into it: the step ends 0.0095 from it
    exact, reason = _check_step(world, a, 0.0115, 0.5, math.pi, j, blind=False)
    assert exact < a.r_car and reason == REASON_COLLISION
    # the same step from 0.0125 ends 0.0105 away: no collision
    exact, reason = _check_step(world, a, 0.0125, 0.5, math.pi, j, blind=False)
    assert exact > a.r_car and reason == REASON_RUNNING


def test_execute_step_collision_with_obstacle(world: World, arrays: EngineArrays) -> None:
    a = arrays
    j = _straight(a)
    boxes = world.map.obstacles
    hits = 0
    for b in boxes[:10]:
        ymid = 0.5 * (b[1] + b[3])
        x0 = b[0] - 0.0115  # heading +x into the box's left side
        if x0 < 0.02:
            continue
        exact, reason = _check_step(world, a, float(x0), float(ymid), 0.0, j, blind=False)
        assert reason == REASON_COLLISION
        hits += 1
    assert hits >= 3


def test_collision_uses_exact_distance_not_raster(world: World, arrays: EngineArrays) -> None:
    """Positions where the raster and the exact distance disagree about r_car."""
    a = arrays
    j = _straight(a)  # a straight step of v T along +x
    rng = np.random.default_rng(11)
    pts = rng.uniform(0.03, 0.97, (200000, 2))
    exact = world.map.exact_distance(pts)
    ras = a.sdf[(pts[:, 1] * a.res).astype(int), (pts[:, 0] * a.res).astype(int)]
    safe = pts[(exact > a.r_car + 2e-4) & (ras < a.r_car)][:5]
    hit = pts[(exact < a.r_car - 2e-4) & (exact > 0) & (ras > a.r_car)][:5]
    assert len(safe) and len(hit)
    dx = a.speed * a.period
    for p in safe:
        _, reason = _check_step(world, a, float(p[0] - dx), float(p[1]), 0.0, j, blind=False)
        assert reason != REASON_COLLISION
    for p in hit:
        _, reason = _check_step(world, a, float(p[0] - dx), float(p[1]), 0.0, j, blind=False)
        assert reason == REASON_COLLISION


def test_execute_step_reached(world: World, arrays: EngineArrays) -> None:
    a = arrays
    j = _straight(a)
    g = world.map.goal
    d = (a.goal_tol + 0.001) / math.sqrt(2)  # a step of 0.002 ends 0.029 from the goal
    exact, reason = _check_step(world, a, float(g[0] - d), float(g[1] - d), math.pi / 4, j,
                                blind=False)
    assert reason == REASON_REACHED
    d = (a.goal_tol + 0.003) / math.sqrt(2)  # ends 0.031 away: still running
    _, reason = _check_step(world, a, float(g[0] - d), float(g[1] - d), math.pi / 4, j,
                            blind=False)
    assert reason == REASON_RUNNING


# -- the kernels as pure Python (NUMBA_DISABLE_JIT=1) -------------------------------

_CHILD = r"""
import json, sys
import numpy as np
from emcsim.control.mpc import EngineArrays, make_scratch, plan_tick, run_mpc_episode
z = np.load(sys.argv[1])
fields = {}
for name in EngineArrays._fields:
    v = z[name]
    fields[name] = v if v.ndim else (int(v) if name == "res" else float(v))
a = EngineArrays(**fields)
k, h = a.bx.shape
idx = np.arange(k, dtype=np.int64)
out = {"jit": hasattr(plan_tick, "py_func"), "plans": []}
for x, y, th in z["poses"]:
    sc = make_scratch(h, k)
    j, c, allc = plan_tick(a, float(x), float(y), float(th), idx, sc)
    out["plans"].append({"j": int(j), "cost": float(c), "allc": bool(allc),
                         "costs": sc.costs[:k].tolist(), "coll": sc.collides[:k].tolist()})
samples = z["samples"]
n = samples.shape[0]
tp, tj, tc = np.empty((n + 1, 3)), np.empty(n, np.int64), np.empty(n)
sc = make_scratch(h, samples.shape[1])
ep = run_mpc_episode(a, z["pose0"], samples, sc, tp, tj, tc, np.zeros(3, np.int64))
out["episode"] = [float(v) for v in ep]
out["trace_pose"] = tp[: int(ep[0]) + 1].tolist()
out["trace_j"] = tj[: int(ep[0])].tolist()
print(json.dumps(out))
"""


def test_pure_python_kernels_match_jit(tmp_path: Path) -> None:
    sc0 = Scenario(library=LibraryConfig(K=30, branches=5, segments=3))
    scen = sc0.with_overrides({"world.sdf_resolution": 128, "mpc.max_ticks": 60})
    w = world_for(scen)
    a = engine_arrays(w, scen)
    poses = np.array(_poses(w, n_random=3) + [(0.02, 0.5, math.pi)])
    samples = local_samples(scen, 5, w.library.K)
    path = tmp_path / "arrays.npz"
    np.savez(path, poses=poses, samples=samples, pose0=w.start_pose,
             **{name: np.asarray(getattr(a, name)) for name in EngineArrays._fields})
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(path)], capture_output=True,
                          text=True, env=env, cwd=ROOT, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    child = json.loads(proc.stdout)
    assert child["jit"] is False  # really ran as Python
    k, h = a.bx.shape
    idx = np.arange(k, dtype=np.int64)
    for (x, y, th), got in zip(poses, child["plans"], strict=True):
        sc = make_scratch(h, k)
        j, c, allc = plan_tick(a, float(x), float(y), float(th), idx, sc)
        np.testing.assert_allclose(got["costs"], sc.costs[:k], rtol=1e-12, atol=0.0)
        assert got["coll"] == sc.collides[:k].tolist()
        assert (got["j"], got["allc"]) == (j, allc)
        assert got["cost"] == pytest.approx(c, rel=1e-12)
    assert any(p["allc"] for p in child["plans"])
    n = samples.shape[0]
    tp, tj, tc = np.empty((n + 1, 3)), np.empty(n, np.int64), np.empty(n)
    ep = run_mpc_episode(a, w.start_pose, samples, make_scratch(h, samples.shape[1]), tp, tj,
                         tc, np.zeros(3, np.int64))
    ticks = int(ep[0])
    assert child["episode"][:2] == [float(ep[0]), float(ep[1])]
    np.testing.assert_allclose(child["episode"][2:], [float(v) for v in ep[2:]], rtol=1e-12)
    assert child["trace_j"] == tj[:ticks].tolist()
    np.testing.assert_allclose(child["trace_pose"], tp[: ticks + 1], rtol=1e-12, atol=1e-15)


def test_run_mpc_episode_timeout_reason(world: World, arrays: EngineArrays,
                                        scenario: Scenario) -> None:
    idx = local_samples(scenario.with_overrides({"mpc.max_ticks": 7}), 0, world.library.K)
    sc = make_scratch(arrays.bx.shape[1], idx.shape[1])
    e = np.empty((0, 3))
    region_ticks = np.zeros(3, np.int64)
    ticks, reason, *_ = run_mpc_episode(arrays, world.start_pose, idx, sc, e,
                                        np.empty(0, np.int64), np.empty(0), region_ticks)
    assert (ticks, reason) == (7, REASON_TIMEOUT)
    assert region_ticks.tolist() == [7, 0, 0]
