"""Localized sensing (paper II-B2, IV-C): regions, beliefs, edge estimates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from emcsim import Scenario, run_episode
from emcsim.control.cost import region_at
from emcsim.control.engine import engine_arrays
from emcsim.control.mpc import make_scratch, plan_tick, plan_tick_regions
from emcsim.control.vehicle import step
from emcsim.experiments.stats import paired_difference
from emcsim.world.regions import KIND_IDS, region_raster, scenario_regions
from emcsim.world.world import world_for

# one big custom region around the start of map 878's reference path
BOX = (0.0, 0.0, 0.45, 0.45)


def _scenario(kind: str) -> Scenario:
    return Scenario().with_overrides({"world.map_id": 878, "sensing.kind": kind,
                                      "sensing.boxes": list(BOX)})


def _true_motion(a, known, pose, actions) -> np.ndarray:
    """Open-loop truth: each action for its duration in 10 ms steps, speed by region."""
    x, y, th = pose
    sub = int(round(a.dt / a.period))
    out = []
    for delta in actions:
        for _ in range(sub):
            v = a.region_speed[region_at(known, a.res, x, y)]
            x, y, th = step(x, y, th, delta, v, a.wheelbase, a.period)
        out.append((x, y))
    return np.array(out)


def _edge_prediction(a, known, pose, j) -> np.ndarray:
    """The poses the edge's rollout kernel predicts (same stepping as evaluate_rollouts)."""
    x, y, th = pose
    out = []
    for delta in a.actions[j]:
        v = a.region_speed[region_at(known, a.res, x, y)]
        x, y, th = step(x, y, th, delta, v, a.wheelbase, a.dt)
        out.append((x, y))
    return np.array(out)


@pytest.mark.parametrize("kind", ["icy", "mud"])
def test_edge_prediction_equals_true_motion_inside_and_outside(kind: str) -> None:
    sc = _scenario(kind)
    w = world_for(sc)
    a = engine_arrays(w, sc)
    truth = a.regions
    rng = np.random.default_rng(5)
    inside_pose = (0.2, 0.2, 0.8)      # the whole horizon stays inside the box
    outside_pose = (0.75, 0.75, 0.8)   # the whole horizon stays on ordinary road
    for pose, rid in ((inside_pose, KIND_IDS[kind]), (outside_pose, 0)):
        for j in rng.integers(0, w.library.K, 20):
            true = _true_motion(a, truth, pose, a.actions[j])
            assert all(region_at(truth, a.res, px, py) == rid for px, py in true[:-1])
            edge = _edge_prediction(a, truth, pose, j)
            np.testing.assert_allclose(edge, true, rtol=0, atol=1e-12)
            c, s = math.cos(pose[2]), math.sin(pose[2])
            agent = np.stack([pose[0] + c * a.bx[j] - s * a.by[j],
                              pose[1] + s * a.bx[j] + c * a.by[j]], axis=1)
            err = np.abs(agent - true).max()
            if rid == 0:  # the pessimistic agent assumes the region's speed everywhere
                assert err > 1e-3
            else:         # inside a region of its kind the belief is the truth
                assert err < 1e-12


def test_agent_belief_is_pessimistic_and_edge_knows_the_regions() -> None:
    sc = _scenario("mud")
    w = world_for(sc)
    a = engine_arrays(w, sc)
    lib = w.library
    assert a.extra == sc.sensing.mud_penalty
    np.testing.assert_allclose(a.bx[:, -1].max(), lib.poses[:, -1, 0].max() * 0.5, rtol=1e-9)
    expected = region_raster(scenario_regions(sc.sensing, w.reference), w.map.resolution)
    np.testing.assert_array_equal(a.regions, expected)
    # an edge that knows the road is clear ahead predicts no penalty there
    sc_idx = np.arange(lib.K)
    scr = make_scratch(lib.H, lib.K)
    x, y, th = 0.75, 0.75, 0.8
    plan_tick(a, x, y, th, sc_idx, scr)
    agent_costs = scr.costs.copy()
    plan_tick_regions(a, a.regions, x, y, th, sc_idx, scr)
    edge_costs = scr.costs.copy()
    assert not np.allclose(agent_costs, edge_costs)


def test_default_regions_sit_on_the_reference_path() -> None:
    sc = Scenario().with_overrides({"sensing.kind": "icy"})
    w = world_for(sc)
    regs = scenario_regions(sc.sensing, w.reference)
    assert len(regs) == 2
    for reg, f in zip(regs, sc.sensing.fractions, strict=True):
        i = int(np.searchsorted(w.reference.cumlen, f * w.reference.length))
        px, py = w.reference.points[i]
        b = reg.box
        assert b[0] <= px <= b[2] and b[1] <= py <= b[3]
        assert math.isclose(b[2] - b[0], sc.sensing.region_size, rel_tol=1e-9) or b[0] == 0


@pytest.mark.parametrize("kind", ["icy", "mud"])
def test_edge_sensing_does_not_raise_the_true_cost(kind: str) -> None:
    """IV-C: on paired seeds E-MPC's true cost-to-go is not above MPC's (95% paired CI)."""
    sc = Scenario().with_overrides({"world.map_id": 878, "sensing.kind": kind,
                                    "network.n_servers": 1, "network.capacities": [10],
                                    "network.latency": 0})
    m = [run_episode(sc, s) for s in range(8)]
    e = [run_episode(sc, s, controller="empc") for s in range(8)]
    pairs = [(x.cost_to_go, y.cost_to_go) for x, y in zip(e, m, strict=True)
             if x.valid and y.valid]
    assert len(pairs) >= 6
    d = paired_difference(*np.array(pairs).T)
    assert d.high < 0.0
    assert sum(r.ticks_icy + r.ticks_mud for r in e) <= sum(r.ticks_icy + r.ticks_mud for r in m)
