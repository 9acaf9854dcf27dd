"""The speed work changes no record (issue 12).

``tests/data/golden_speed.json`` holds records of the code before it (commit 95fc927,
``tests/data/make_golden_speed.py``): standard MPC, every request model under FIFO,
processor sharing and priority, sample budgets, random phases with several agents (every
agent's outcome), the Laplace and history priors, localized sensing with servers, the
ideal channel, availability below 1 and no servers. Each must come out bit for bit, traces
included. The optimised pieces are also checked against plain references here: the
per-cell coverage against the whole raster, the lane-batched engine against the
one-sample-at-a-time kernel.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from emcsim import Scenario
from emcsim.world.world import world_for

DATA = Path(__file__).parent / "data"
sys.path.insert(0, str(DATA))

from make_golden_speed import outcomes_digest, record, same_record  # noqa: E402


def _cases() -> list[dict]:
    return json.loads((DATA / "golden_speed.json").read_text())


@pytest.mark.parametrize("case", _cases(), ids=lambda c: f"{c['name']}-{c['seed']}")
def test_records_are_those_before_the_speed_work(case: dict, tmp_path: Path) -> None:
    sc = Scenario.from_dict(case["scenario"])
    if sc.prior.mode == "history":
        sc = sc.with_overrides({"prior.cache_dir": str(tmp_path)})
    if case["controller"] == "empc-agents":
        assert outcomes_digest(sc, case["seed"]) == case["outcomes"]
        return
    rec, dig = record(sc, case["seed"], case["controller"])
    assert same_record(rec, case["record"])
    assert dig == case["trace"]


def test_coverage_by_cell_equals_the_whole_raster() -> None:
    from emcsim.network.radio import Coverage

    rng = np.random.default_rng(3)
    for map_id, n, reach, res in ((160, 20, 0.4, 128), (878, 7, 0.2, 64), (160, 3, 0.9, 50)):
        m = world_for(Scenario().with_overrides({"world.map_id": map_id})).map
        servers = rng.random((n, 2))
        whole = Coverage(m, servers, reach, res).raster.copy()
        lazy = Coverage(m, servers, reach, res)
        for iy in range(res):
            for ix in range(res):
                x, y = (ix + 0.5) / res, (iy + 0.5) / res
                np.testing.assert_array_equal(lazy.covering(x, y),
                                              np.flatnonzero(whole[:, iy, ix]))
        np.testing.assert_array_equal(lazy.raster, whole)


def _occupancy_whole_raster(boxes, polygons, r, width, height) -> np.ndarray:
    """The occupied cell centres, every box and polygon tested on every cell (the code
    before the windows of ``maps._window``)."""
    import shapely

    from emcsim.world.maps import raster_shape

    ny, nx = raster_shape(r, width, height)
    x, y = np.meshgrid((np.arange(nx) + 0.5) / r, (np.arange(ny) + 0.5) / r)
    inner = np.zeros((ny, nx), dtype=bool)
    for b in boxes:
        inner |= (x >= b[0]) & (x <= b[2]) & (y >= b[1]) & (y <= b[3])
    for poly in polygons:
        x0, y0, x1, y1 = poly.bounds
        win = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        if win.any():
            inner[win] |= shapely.intersects_xy(poly, x[win], y[win])
    return inner


def test_the_raster_s_windows_occupy_what_the_whole_raster_does() -> None:
    """Each box and polygon is tested on the cells of its bounding box only: the same
    occupancy as testing every cell, for edges on cell centres, beyond the extent and
    anywhere between (random extents, resolutions, boxes and polygons; seed 1)."""
    import shapely

    from emcsim.world.maps import signed_distance_raster

    rng = np.random.default_rng(1)
    for _ in range(200):
        r = int(rng.integers(5, 60))
        w, h = float(rng.uniform(0.3, 2.5)), float(rng.uniform(0.3, 2.5))
        nb = int(rng.integers(0, 6))
        c = rng.integers(-3, int(w * r) + 3, size=(nb, 2))
        d = rng.integers(0, 5, size=(nb, 2))
        boxes = np.column_stack([(c + 0.5) / r, (c + 0.5 + d) / r]).reshape(nb, 4)
        boxes[:nb // 2] += rng.uniform(-0.05, 0.05, size=(nb // 2, 4))  # off the centres
        polygons = []
        for _ in range(int(rng.integers(0, 4))):
            cx, cy = rng.uniform(-0.2, w + 0.2), rng.uniform(-0.2, h + 0.2)
            p = shapely.MultiPoint(rng.uniform(-0.3, 0.3, (5, 2)) + (cx, cy)).convex_hull
            if p.area > 0:
                polygons.append(p)
        sdf = signed_distance_raster(boxes, r, w, h, tuple(polygons))
        want = _occupancy_whole_raster(boxes, polygons, r, w, h)
        np.testing.assert_array_equal(sdf < 0, want)


# -- the simulator's kernels against plan_tick / execute_step ------------------------------

def _engine(sensing: str = "none"):
    from emcsim.sim.episode import engine_arrays

    sc = Scenario().with_overrides({"sensing.kind": sensing})
    world = world_for(sc)
    return world, engine_arrays(world, sc)


def _test_poses(world, rng: np.random.Generator, n: int) -> list[tuple[float, float, float]]:
    """Poses along the reference path, near the destination, near obstacles and anywhere."""
    ref = world.reference.points
    gx, gy = world.map.goal
    out = []
    for _ in range(n):
        kind = rng.integers(4)
        if kind == 0:
            x, y = ref[rng.integers(len(ref))] + rng.normal(0.0, 0.01, 2)
        elif kind == 1:
            x, y = np.array([gx, gy]) + rng.normal(0.0, 0.12, 2)
        elif kind == 2:
            b = world.map.obstacles[rng.integers(len(world.map.obstacles))]
            x, y = rng.uniform(b[0] - 0.03, b[2] + 0.03), rng.uniform(b[1] - 0.03, b[3] + 0.03)
        else:
            x, y = rng.uniform(-0.02, 1.02, 2)
        out.append((float(x), float(y), float(rng.uniform(-math.pi, math.pi))))
    return out


def _argmin_reference(a, x, y, th, idx, w):
    from emcsim.control.cost import evaluate_primitives
    from emcsim.control.mpc import make_scratch

    sc = make_scratch(a.bx.shape[1], idx.shape[0])
    from emcsim.control.cost import nearest_reference_index, reference_segment

    seg = np.empty((a.bx.shape[1], 2))
    reference_segment(a.ref, a.spacing, nearest_reference_index(a.ref, x, y)[0], a.step_len,
                      seg)
    evaluate_primitives(x, y, th, idx, a.bx, a.by, a.steer, seg, a.gx, a.gy, w, a.sdf, a.res,
                        a.d_safe, a.r_check, a.goal_tol, a.extra, sc.costs, sc.collides,
                        sc.traj, sc.row)
    costs, coll = sc.costs[: idx.shape[0]], sc.collides[: idx.shape[0]]
    k = 0
    for i in range(idx.shape[0]):
        if costs[i] < costs[k]:
            k = i
    return int(idx[k]), float(costs[k]), bool(coll.all()), seg


def test_a_scratch_holds_what_its_horizon_and_batch_can_need() -> None:
    from emcsim.control.argmin import SCAN
    from emcsim.control.mpc import make_scratch

    assert make_scratch(10, SCAN).row is None and make_scratch(10, SCAN).rank is None
    assert make_scratch(12, 1).row.shape == (12,)
    assert make_scratch(10, SCAN + 1).rank.shape == (2 * (SCAN + 1),)
    assert make_scratch(10, 1, sort=True).rank.shape == (2,)
    assert make_scratch(10, 100, sort=False).rank is None


def test_without_the_general_row_and_the_sort_the_kernels_give_the_same_values() -> None:
    """A scratch of H = 10 and at most SCAN samples (``row`` and ``rank`` None: the kernels
    compiled without the general Frechet program and the sort) gives the values of one with
    both arrays, sample by sample and for the argmin."""
    from emcsim.control.argmin import SCAN, best_primitive
    from emcsim.control.cost import evaluate_primitives

    world, a = _engine()
    h = a.bx.shape[1]
    assert h == 10
    rng = np.random.default_rng(7)
    traj, row, low = np.empty((h, 2)), np.empty(h), np.empty(3 * SCAN)
    rank = np.empty(2 * SCAN, dtype=np.int64)
    costs, coll = np.empty((2, SCAN)), np.empty((2, SCAN), dtype=np.bool_)
    for x, y, th in _test_poses(world, rng, 200):
        w = a.weights[rng.integers(2)]
        n = int(rng.integers(1, SCAN + 1))
        idx = rng.integers(0, a.bx.shape[0], n)
        j, c, allc, seg = _argmin_reference(a, x, y, th, idx, w)
        args = (a.bx, a.by, a.steer, seg, a.gx, a.gy, w, a.sdf, a.res, a.d_safe, a.r_check,
                a.goal_tol, a.extra)
        for i, r in enumerate((row, None)):
            evaluate_primitives(x, y, th, idx, *args, costs[i], coll[i], traj, r)
        assert np.array_equal(costs[0, :n], costs[1, :n], equal_nan=True)
        assert np.array_equal(coll[0, :n], coll[1, :n])
        arrays = best_primitive(x, y, th, idx, 0, n, *args, a.reach, traj, row, low, rank)
        nones = best_primitive(x, y, th, idx, 0, n, *args, a.reach, traj, None, low, None)
        assert arrays == nones == (j, c, allc)


@pytest.mark.parametrize("weights", ["scenario", "zeros", "frechet only", "negative",
                                     "infinite"])
def test_best_primitive_is_the_argmin_of_every_cost(weights: str) -> None:
    from emcsim.control.argmin import best_primitive

    world, a = _engine()
    rng = np.random.default_rng({"scenario": 1, "zeros": 2, "frechet only": 3,
                                 "negative": 4, "infinite": 5}[weights])
    h = a.bx.shape[1]
    traj, row, low = np.empty((h, 2)), np.empty(h), np.empty(900)
    rank = np.empty(600, dtype=np.int64)
    checked = 0
    for x, y, th in _test_poses(world, rng, 300):
        w = a.weights[rng.integers(2)].copy()
        if weights == "zeros":
            w[rng.integers(6, size=3)] = 0.0
        elif weights == "frechet only":
            w[1:] = 0.0
        elif weights == "negative":
            w[rng.integers(6)] = -1.5
        elif weights == "infinite":
            w[rng.integers(6)] = np.inf
        n = int(rng.choice([1, 2, 5, 10, 40, 300]))
        idx = rng.integers(0, a.bx.shape[0], n)
        if rng.random() < 0.3:  # duplicates: equal costs, the first must win
            idx[rng.integers(n, size=n // 2)] = idx[0]
        j, c, allc, seg = _argmin_reference(a, x, y, th, idx, w)
        got = best_primitive(x, y, th, idx, 0, n, a.bx, a.by, a.steer, seg, a.gx, a.gy, w,
                             a.sdf, a.res, a.d_safe, a.r_check, a.goal_tol, a.extra, a.reach,
                             traj, row, low, rank)
        assert got[0] == j and got[2] == allc
        assert got[1] == c or (math.isnan(c) and math.isnan(got[1]))
        checked += allc
    assert weights != "scenario" or checked > 0  # some blind spots were among them


@pytest.mark.parametrize("weights", ["scenario", "negative", "infinite"])
def test_best_primitives_is_best_primitive_of_each_slice(weights: str) -> None:
    # one call for several servers' slices at one pose: the inputs' checks and the visiting
    # rule are decided once for the pose, the values those of one call a slice
    from emcsim.control.argmin import best_primitive, best_primitives

    world, a = _engine()
    rng = np.random.default_rng({"scenario": 11, "negative": 12, "infinite": 13}[weights])
    h = a.bx.shape[1]
    traj, row, low = np.empty((h, 2)), np.empty(h), np.empty(3000)
    rank = np.empty(2000, dtype=np.int64)
    for x, y, th in _test_poses(world, rng, 200):
        w = a.weights[rng.integers(2)].copy()
        if weights == "negative":
            w[rng.integers(6)] = -1.5
        elif weights == "infinite":
            w[rng.integers(6)] = np.inf
        counts = rng.choice([1, 2, 5, 33, 40, 300], rng.integers(1, 6))
        offs = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        idx = rng.integers(0, a.bx.shape[0], offs[-1])
        *_, seg = _argmin_reference(a, x, y, th, idx[:1], w)
        k = len(counts)
        out_j, out_c, out_b = np.empty(k, np.int64), np.empty(k), np.empty(k, np.bool_)
        best_primitives(x, y, th, idx, offs, a.bx, a.by, a.steer, seg, a.gx, a.gy, w, a.sdf,
                        a.res, a.d_safe, a.r_check, a.goal_tol, a.extra, a.reach, traj, row,
                        low, rank, out_j, out_c, out_b)
        for s in range(k):
            j, c, allc = best_primitive(x, y, th, idx, offs[s], offs[s + 1], a.bx, a.by,
                                        a.steer, seg, a.gx, a.gy, w, a.sdf, a.res, a.d_safe,
                                        a.r_check, a.goal_tol, a.extra, a.reach, traj, row,
                                        low, rank)
            assert out_j[s] == j and out_b[s] == allc
            assert out_c[s] == c or (math.isnan(c) and math.isnan(out_c[s]))


def test_the_visiting_order_is_numpy_s_stable_argsort() -> None:
    from emcsim.control.argmin import _stable_order

    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 33, 64, 65, 100, 257, 1000, 1001):
        for trial in range(6):  # ties (few distinct keys) and distinct keys
            key = rng.integers(0, 4, n).astype(float) if trial % 2 else rng.random(n)
            buf = np.concatenate([key, rng.random(5)])  # only key[:n] counts
            rank, keys = np.empty(2 * n + 3, dtype=np.int64), np.empty(2 * n + 3)
            at = _stable_order(buf, n, rank, keys)
            assert at in (0, n)
            np.testing.assert_array_equal(rank[at:at + n], np.argsort(key, kind="stable"))


def test_plan_servers_and_step_and_plan_equal_plan_tick_and_execute_step() -> None:
    """One scratch type a kernel (a server's scratch, ``sort=True``, for the kernels under
    test; one of 50 samples for the reference): each compiled once on a cold cache. A
    scratch without ``row`` and ``rank`` gives the same values (the test above)."""
    from emcsim.control.mpc import (
        execute_step,
        make_scratch,
        plan_at,
        plan_servers,
        plan_tick,
        step_and_plan,
    )

    for sensing in ("none", "icy"):
        world, a = _engine(sensing)
        rng = np.random.default_rng(7)
        h = a.bx.shape[1]
        for x, y, th in _test_poses(world, rng, 200):
            counts = rng.integers(1, 41, rng.integers(1, 6))
            offs = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
            idx = rng.integers(0, a.bx.shape[0], offs[-1])
            sc = make_scratch(h, max(int(offs[-1]), 10), sort=True)
            seg = np.empty((h, 2))
            j0, c0, b0, near = plan_at(a, x, y, th, idx[: offs[1]], seg, sc)
            assert (j0, c0, b0) == plan_tick(a, x, y, th, idx[: offs[1]], make_scratch(h, 50))
            k = len(counts)
            out_j, out_c, out_b = np.empty(k, np.int64), np.empty(k), np.empty(k, np.bool_)
            plan_servers(a, x, y, th, near, seg, idx, offs, out_j, out_c, out_b, sc)
            for s in range(k):
                ref = plan_tick(a, x, y, th, idx[offs[s]:offs[s + 1]], make_scratch(h, 50))
                assert (out_j[s], out_c[s], out_b[s]) == ref
            nxt = rng.integers(0, a.bx.shape[0], 10)
            got = step_and_plan(a, x, y, th, j0, b0, near, nxt, seg, sc)
            stepped = execute_step(a, x, y, th, j0, b0, make_scratch(h, 10))
            assert got[:7] == stepped
            if stepped[5] == -1:  # still running: the next plan at the new pose
                assert got[7:10] == plan_tick(a, *stepped[:3], nxt, make_scratch(h, 50))


def test_frechet_with_the_row_in_registers_is_the_rolling_row() -> None:
    from emcsim.control.frechet import frechet_sq, frechet_sq_m10

    rng = np.random.default_rng(11)
    row = np.empty(64)
    for _ in range(3000):
        n = int(rng.integers(1, 14))
        p = rng.normal(0.0, rng.choice([1e-3, 0.1, 10.0]), (n, 2))
        q = rng.normal(0.0, 0.1, (10, 2))
        if rng.random() < 0.2:  # ties: repeated points
            p[rng.integers(n)] = q[rng.integers(10)]
        assert frechet_sq_m10(p, q, row) == frechet_sq(p, q, row)


def test_frechet_of_curves_side_by_side_is_the_rolling_row() -> None:
    from emcsim.control.frechet import (
        LANE_POINTS,
        LANES,
        LANES_OUT,
        frechet_sq,
        frechet_sq_lanes,
        lanes_buffer,
    )

    rng = np.random.default_rng(12)
    row = np.empty(64)
    n = LANE_POINTS
    for _ in range(300):
        q = rng.normal(0.0, 0.1, (n, 2))
        ps = rng.normal(0.0, rng.choice([1e-3, 0.1, 10.0]), (LANES, n, 2))
        if rng.random() < 0.3:  # ties: repeated points
            ps[rng.integers(LANES), rng.integers(n)] = q[rng.integers(n)]
        if rng.random() < 0.1:  # a NaN in one curve stays in its own lane
            ps[rng.integers(LANES), rng.integers(n), 0] = np.nan
        buf = lanes_buffer()
        buf[: n * LANES] = ps[:, :, 0].T.ravel()
        buf[n * LANES: 2 * n * LANES] = ps[:, :, 1].T.ravel()
        frechet_sq_lanes(buf, q)
        for lane in range(LANES):
            want = frechet_sq(ps[lane], q, row)
            got = buf[LANES_OUT + lane]
            assert got == want or (math.isnan(got) and math.isnan(want))


@pytest.mark.parametrize("weights", ["scenario", "infinite", "nan"])
def test_whole_sets_of_lanes_cost_what_one_sample_at_a_time_costs(weights: str) -> None:
    """``evaluate_primitives`` on 100 samples (3 sets of 32 side by side and 4 more) gives
    every cost and collision flag that it gives each sample alone (the scalar path)."""
    from emcsim.control.cost import (
        evaluate_primitives,
        nearest_reference_index,
        reference_segment,
    )
    from emcsim.control.mpc import tick_weights

    world, a = _engine("icy")
    rng = np.random.default_rng(21)
    h = a.bx.shape[1]
    traj, row = np.empty((h, 2)), np.empty(h)
    for x, y, th in _test_poses(world, rng, 60):
        w = tick_weights(a, x, y).copy()
        if weights == "infinite":
            w[rng.integers(6)] = np.inf
        elif weights == "nan":
            w[rng.integers(6)] = np.nan
        seg = np.empty((h, 2))
        reference_segment(a.ref, a.spacing, nearest_reference_index(a.ref, x, y)[0],
                          a.step_len, seg)
        idx = rng.integers(0, a.bx.shape[0], 100).astype(np.int64)
        costs, coll = np.empty(100), np.empty(100, np.bool_)
        evaluate_primitives(x, y, th, idx, a.bx, a.by, a.steer, seg, a.gx, a.gy, w, a.sdf,
                            a.res, a.d_safe, a.r_check, a.goal_tol, a.extra, costs, coll,
                            traj, row)
        one_c, one_b = np.empty(1), np.empty(1, np.bool_)
        for k in range(100):
            evaluate_primitives(x, y, th, idx[k:k + 1], a.bx, a.by, a.steer, seg, a.gx, a.gy,
                                w, a.sdf, a.res, a.d_safe, a.r_check, a.goal_tol, a.extra,
                                one_c, one_b, traj, row)
            assert costs[k] == one_c[0] or (math.isnan(costs[k]) and math.isnan(one_c[0]))
            assert coll[k] == one_b[0]


#: Scenarios of the array path (exclusive or FIFO servers, uniform samples) with what makes
#: a tick leave it: early replies (budgets), mixed and lost links (delta2), unavailable
#: servers, the ideal channel, several agents on the bank.
_ARRAY_PATH = [
    {"network.request_model": "anytime"},
    {"network.request_model": "anytime", "network.request_samples": 3},
    {"network.request_model": "anytime", "network.latency": 2, "network.availability": 0.6},
    {"network.request_model": "anytime", "network.latency": 0, "network.n_servers": 5},
    {"network.request_model": "mm1", "network.load_lambda": 80.0, "network.load_mu": 200.0,
     "network.request_samples": 6},
    {"network.request_model": "anytime", "network.load_lambda": 50.0,
     "network.load_mu": 300.0, "network.latency": 4},
    {"network.request_model": "mm1_virtual", "network.agents": 4,
     "network.agent_stagger_s": 0.253, "network.agent_phase": "random",
     "network.load_lambda": 30.0, "network.load_mu": 250.0},
]


#: History priors: the kernels map the uniforms (``take_samples``), the reference path
#: ``Fleet.server_samples`` and ``PriorSampler.indices_into``
_HISTORY = [
    {"network.request_model": "anytime", "prior.mode": "history", "prior.beta": 0.7,
     "prior.omega": 6, "prior.source_capacities": [10, 40]},
    {"network.request_model": "mm1", "network.load_lambda": 40.0, "network.load_mu": 300.0,
     "network.latency": 2, "prior.mode": "history", "prior.beta": 1.0, "prior.omega": 6,
     "prior.source_capacities": [10, 40]},
]


@pytest.mark.parametrize("overrides", _ARRAY_PATH + _HISTORY, ids=lambda o: "-".join(
    f"{k.split('.')[-1]}={v}" for k, v in o.items()))
def test_the_array_path_gives_what_the_list_path_gives(overrides: dict, monkeypatch,
                                                        tmp_path: Path) -> None:
    """A tick whose requests all arrive together takes the array path
    (``emcsim.sim.agent_kernels``), its samples drawn in the kernels; the per-request path
    of lists (``Fleet.requests``, ``ListPath._send``, ``Fleet.server_samples``)
    handles every tick too. Both give the same outcomes of every agent, and the same
    record and trace."""
    from emcsim.sim.agent import AgentProcess

    history = overrides.get("prior.mode") == "history"
    sc = Scenario().with_overrides({"network.n_servers": 12, "network.capacities": [3, 10, 40],
                                    "network.latency": 1, "network.placement": "uniform",
                                    "prior.cache_dir": str(tmp_path), **overrides,
                                    # a history is collected from runs that reach the goal
                                    **({} if history else {"mpc.max_ticks": 150})})

    def outcomes() -> tuple:
        if history:
            return record(sc, 3, "empc")
        return None, outcomes_digest(sc, 3)

    rec, dig = outcomes()
    init = AgentProcess.__init__

    def listed(self, *args, **kwargs) -> None:
        init(self, *args, **kwargs)
        self.array_path = self.kernel_samples = False

    monkeypatch.setattr(AgentProcess, "__init__", listed)
    rec2, dig2 = outcomes()
    assert dig2 == dig
    assert rec is None or same_record(rec2, rec)
    if history:  # the prior was drawn from: the history holds the anchors of the route
        assert rec["edge_samples"] > 0 and rec["ticks"] > 150


@pytest.mark.parametrize("overrides", [
    {"network.n_servers": 1, "network.latency": 0, "network.capacities": [20]},
    {"network.n_servers": 20, "network.latency": 4, "network.capacities": [5, 10, 20, 40]},
    {"network.n_servers": 20, "network.latency": 2, "network.capacities": [5, 10, 20, 40]},
], ids=["ideal server", "20 servers, latency 4", "20 servers, latency 2"])
def test_a_lone_cars_downlinks_scheduled_on_arrival_are_the_send_events(
        overrides: dict, monkeypatch) -> None:
    """A lone car's replies that do not arrive together (zero downlinks, lost ones, several
    instants) are scheduled on the requests' arrival
    (``AgentProcess._downlinks_ahead``), at the instants their send event would give them:
    the outcomes are those of the send event's own deliveries (``_send_rows``), and the
    zero downlinks, several instants and lost replies were all met."""
    from emcsim.sim import agent as agent_mod

    sc = Scenario().with_overrides({"network.placement": "uniform", "mpc.max_ticks": 300,
                                    **overrides})
    ahead = agent_mod.AgentProcess._downlinks_ahead
    met = {"ahead": 0, "zero": 0, "instants": 0, "lost": 0}

    def counted(self, tick, k: int, now: float, wait: float) -> bool:
        dl = self._dlat[:k].tolist()
        done = ahead(self, tick, k, now, wait)
        met["ahead"] += done
        met["zero"] += 0.0 in dl
        met["instants"] += len({d for d in dl if 0.0 < d < math.inf}) > 1
        met["lost"] += math.inf in dl
        return done

    monkeypatch.setattr(agent_mod.AgentProcess, "_downlinks_ahead", counted)
    digs = [outcomes_digest(sc, seed) for seed in range(3)]
    assert met["ahead"] > 50
    if overrides["network.latency"] == 0:
        assert met["zero"] == met["ahead"]
    else:
        assert met["instants"] > 10 and met["lost"] > 0
    monkeypatch.setattr(agent_mod.AgentProcess, "_downlinks_ahead",
                        lambda self, tick, k, now, wait: False)  # the send event's path
    assert [outcomes_digest(sc, seed) for seed in range(3)] == digs


@pytest.mark.parametrize("overrides", [
    {"network.coverage_range": 0.35, "network.latency": 1},
    {"network.coverage_range": 0.35, "network.agents": 3, "network.agent_stagger_s": 0.5,
     "network.request_model": "anytime"},
], ids=["one car", "three cars"])
def test_the_kernels_cell_table_holds_what_reach_found(overrides: dict, monkeypatch) -> None:
    """The next tick's requests are drawn in the decision's kernel for a cell in the fleet's
    table (``Fleet._cell_table``), and a cell not yet in it is found by the kernel itself:
    the table holds for every cell what the coverage answers Python
    (``Coverage.covering_cell``, which ``Fleet.reach`` asks), Python asked ``reach`` only for
    each car's first cell, and an episode whose table is full after a few cells
    (``TABLE_ROOM``: the other cells answered in Python) has the same outcomes."""
    import emcsim.network.fleet as fleet_mod
    from emcsim.sim import agent as agent_mod

    sc = Scenario().with_overrides({"network.n_servers": 12, "network.capacities": [3, 10, 40],
                                    "network.placement": "uniform", "mpc.max_ticks": 200,
                                    **overrides})
    fleets = []
    init = agent_mod.AgentProcess.__init__

    def keep(self, env, a, fleet, *args, **kwargs) -> None:
        init(self, env, a, fleet, *args, **kwargs)
        fleets.append(fleet)

    monkeypatch.setattr(agent_mod.AgentProcess, "__init__", keep)
    asked = []
    reach = fleet_mod.Fleet.reach

    def counted(self, x: float, y: float):
        asked.append((x, y))
        return reach(self, x, y)

    monkeypatch.setattr(fleet_mod.Fleet, "reach", counted)
    dig = outcomes_digest(sc, 5)
    fleet = fleets[-1]
    r = fleet.cell_r
    found = np.flatnonzero(fleet.cell_at >= 0)
    assert r > 0 and len(found) > 10
    assert len(asked) <= sc.network.agents  # each car's first cell; the kernel found the rest
    for key in found.tolist():
        lo, n = fleet.cell_at[key], fleet.cell_n[key]
        want = fleet.coverage.covering_cell(key % r, key // r).tolist()
        assert fleet.cell_srv[lo:lo + n].tolist() == want
    for key, (servers, srv) in fleet.cells.items():  # Python's answers, from the table
        assert servers == srv.tolist() == fleet.coverage.covering_cell(key % r, key // r).tolist()
    monkeypatch.setattr(fleet_mod, "TABLE_ROOM", 1)  # room for 12 servers: a cell or a few
    assert outcomes_digest(sc, 5) == dig
    small = fleets[-1]
    assert 0 < int((small.cell_at >= 0).sum()) < len(small.cells)


def test_quantile_linear_is_numpy_s_quantile() -> None:
    from emcsim.sim.result import quantile_linear

    rng = np.random.default_rng(17)
    for _ in range(3000):
        n = int(rng.integers(1, 300))
        r = rng.random(n) * rng.choice([1e-3, 1.0, 1e6])
        if rng.random() < 0.2:
            r = np.round(r, 2)  # ties
        for bad in (np.inf, -np.inf, np.nan):
            if rng.random() < 0.05:
                r[rng.integers(n)] = bad
        q = float(rng.choice([0.99, 0.5, 0.0, 1.0, 0.999, rng.random()]))
        with np.errstate(invalid="ignore"):
            want = float(np.quantile(r, q))
        got = quantile_linear(r, q)
        assert got == want or (math.isnan(got) and math.isnan(want)), (n, q)
