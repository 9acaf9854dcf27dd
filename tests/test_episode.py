"""Tests of whole episodes: determinism, record consistency, MPC against E-MPC."""

from __future__ import annotations

import math

import numpy as np
import pytest
import simpy
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from emcsim.config import Scenario
from emcsim.control.mpc import execute_step, make_scratch, plan_tick
from emcsim.network.fleet import build_fleet
from emcsim.sim.episode import engine_arrays, local_samples, run_episode
from emcsim.sim.result import EpisodeResult
from emcsim.world.world import world_for

#: Fields that standard MPC and E-MPC records share.
SHARED = ("valid", "reason", "ticks", "cost_to_go", "path_length", "blind_spot_ticks",
          "min_clearance", "samples_evaluated")
#: The outcome of every request sent: exactly one of these.
OUTCOMES = ("replies_in_time", "uplink_lost", "uplink_late", "queue_wait_misses",
            "no_window_misses", "downlink_lost", "downlink_late")


def _same(r1: dict, r2: dict) -> bool:
    """Record equality with NaN equal to NaN."""
    if r1.keys() != r2.keys():
        return False
    for k in r1:
        a, b = r1[k], r2[k]
        if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
            continue
        if a != b:
            return False
    return True


def _scenario(map_id: int = 160, **overrides: object) -> Scenario:
    return Scenario().with_overrides({"world.map_id": map_id, **overrides})


def _requests(sc: Scenario, res: EpisodeResult) -> int:
    """Requests the tagged agent sent (availability 1): reachable servers over its ticks."""
    assert res.trace is not None and sc.network.availability == 1.0
    fleet = build_fleet(simpy.Environment(), sc, world_for(sc), res.seed)
    return sum(len(fleet.reachable(float(p[0]), float(p[1]))) for p in res.trace.poses[:-1])


def _check_network_counters(sc: Scenario, res: EpisodeResult) -> None:
    """Counter relations of an E-MPC record of the tagged agent."""
    r = res.record()
    assert res.samples_evaluated == res.ticks * sc.mpc.c + res.edge_samples
    assert 0 <= res.ticks_with_reply <= min(res.ticks, res.replies_in_time)
    assert res.edge_samples <= res.replies_in_time * max(sc.network.capacities)
    assert all(r[k] >= 0 for k in OUTCOMES)
    if res.replies_in_time:
        assert 0.0 < res.rtt_mean_s <= res.rtt_p99_s <= sc.mpc.replan_period_s + 1e-12
    else:
        assert math.isnan(res.rtt_mean_s) and math.isnan(res.rtt_p99_s)
    if res.trace is not None and sc.network.availability == 1.0:
        sent = _requests(sc, res)
        accounted = sum(r[k] for k in OUTCOMES)
        # every request has one outcome, except late replies of the very last tick, which
        # are still in flight when the episode ends (reported: not in any counter)
        last = res.trace.poses[-2]
        fleet = build_fleet(simpy.Environment(), sc, world_for(sc), res.seed)
        assert 0 <= sent - accounted <= len(fleet.reachable(float(last[0]), float(last[1])))


# -- determinism ---------------------------------------------------------------------


@pytest.mark.parametrize("controller", ["mpc", "empc"])
def test_same_seed_same_record(controller: str) -> None:
    sc = _scenario(**{"network.latency": 1, "network.n_servers": 3, "mpc.max_ticks": 300})
    for seed in (0, 4):
        r1 = run_episode(sc, seed, controller=controller).record()
        r2 = run_episode(sc, seed, controller=controller).record()
        assert _same(r1, r2)
    a = run_episode(sc, 0, controller=controller).record()
    b = run_episode(sc, 1, controller=controller).record()
    assert a["cost_to_go"] != b["cost_to_go"]


def test_empc_determinism_with_load() -> None:
    sc = _scenario(**{"network.load_lambda": 50.0, "network.load_mu": 300.0,
                      "network.n_servers": 5, "network.latency": 1, "mpc.max_ticks": 100})
    for seed in (0, 1, 2):
        r1 = run_episode(sc, seed, controller="empc").record()
        r2 = run_episode(sc, seed, controller="empc").record()
        assert _same(r1, r2)
    assert run_episode(sc, 0, controller="empc").record() != run_episode(
        sc, 1, controller="empc").record()


# -- standard MPC record ------------------------------------------------------------


@pytest.mark.parametrize("map_id", [160, 878])
def test_mpc_record_consistency(map_id: int) -> None:
    sc = _scenario(map_id)
    w = world_for(sc)
    reasons = set()
    for seed in range(6):
        res = run_episode(sc, seed, trace=True)
        tr = res.trace
        assert tr is not None
        reasons.add(res.reason)
        assert res.ticks == len(tr.chosen) == len(tr.step_cost) == len(tr.poses) - 1
        np.testing.assert_array_equal(tr.poses[0], w.start_pose)
        assert res.cost_to_go == pytest.approx(float(tr.step_cost.sum()), rel=1e-9)
        steps = np.hypot(*np.diff(tr.poses[:, :2], axis=0).T)
        assert res.path_length == pytest.approx(float(steps.sum()), rel=1e-12)
        assert res.valid == (res.reason == "reached")
        assert res.samples_evaluated == res.ticks * sc.mpc.c
        assert res.controller == "mpc" and res.seed == seed and res.map_id == map_id
        assert res.scenario_hash == sc.content_hash
        assert res.replies_in_time == 0 and res.edge_samples == 0
        exact = w.map.exact_distance(tr.poses[1:, :2])
        assert res.min_clearance == pytest.approx(float(exact.min()), rel=1e-12, abs=1e-15)
        end = math.dist(tr.poses[-1, :2], w.map.goal)
        if res.reason == "reached":
            assert end <= sc.mpc.goal_tolerance
            assert exact.min() >= sc.vehicle.radius
        elif res.reason == "collision":
            assert exact[-1] < sc.vehicle.radius <= exact[:-1].min()
        else:
            assert res.ticks == sc.mpc.max_ticks
        assert 0 <= res.blind_spot_ticks <= res.ticks
    assert "reached" in reasons


def test_mpc_timeout_with_few_ticks() -> None:
    sc = _scenario(**{"mpc.max_ticks": 5})
    res = run_episode(sc, 0, trace=True)
    assert (res.reason, res.ticks, res.valid) == ("timeout", 5, False)
    assert len(res.trace.chosen) == 5


def test_trace_chosen_is_argmin_of_local_samples() -> None:
    """Replaying the trace with plan_tick / execute_step reproduces it exactly."""
    sc = _scenario(**{"mpc.max_ticks": 400})
    w = world_for(sc)
    a = engine_arrays(w, sc)
    for seed in (0, 3):
        res = run_episode(sc, seed, trace=True)
        idx = local_samples(sc, seed, w.library.K)
        scr = make_scratch(w.library.H, sc.mpc.c)
        blind = 0
        for t in range(res.ticks):
            x, y, th = (float(v) for v in res.trace.poses[t])
            j, cost, allc = plan_tick(a, x, y, th, idx[t], scr)
            assert j == res.trace.chosen[t]
            assert cost == scr.costs[: sc.mpc.c].min()
            assert j == idx[t][int(np.argmin(scr.costs[: sc.mpc.c]))]
            nx, ny, nth, c, _, _, _ = execute_step(a, x, y, th, j, allc, scr)
            assert (nx, ny, nth) == tuple(res.trace.poses[t + 1])
            assert c == res.trace.step_cost[t]
            blind += int(allc)
        assert blind == res.blind_spot_ticks


def test_local_samples_are_uniform_indices() -> None:
    sc = _scenario(**{"mpc.max_ticks": 2000})
    idx = local_samples(sc, 0, 1000)
    assert idx.shape == (2000, sc.mpc.c) and idx.dtype == np.int64
    assert idx.min() >= 0 and idx.max() <= 999
    counts = np.bincount(idx.ravel(), minlength=1000)
    assert counts.min() > 0  # 20000 draws over 1000 cells
    # another agent has its own stream
    assert not np.array_equal(local_samples(sc, 0, 1000, agent=1), idx)


# -- E-MPC against standard MPC -------------------------------------------------------


@pytest.mark.parametrize("overrides", [
    {"network.n_servers": 0},
    {"network.capacities": [0]},
    {"network.capacities": [0], "network.latency": 1, "network.n_servers": 4},
], ids=["no-servers", "zero-capacity", "zero-capacity-delta1"])
def test_empc_without_edge_help_equals_mpc(overrides: dict) -> None:
    """Common random numbers: with no edge samples E-MPC is standard MPC."""
    sc = _scenario(**overrides)
    for seed in range(3):
        m = run_episode(sc, seed).record()
        e = run_episode(sc, seed, controller="empc").record()
        assert {k: e[k] for k in SHARED} == {k: m[k] for k in SHARED}
        assert e["replies_in_time"] == 0 and e["edge_samples"] == 0


@pytest.mark.parametrize("latency", [1, 2])
def test_late_replies_never_change_the_action(latency: int) -> None:
    """With no downlink guard every reply arrives after the deadline and is discarded."""
    sc = _scenario(**{"network.latency": latency, "network.downlink_guard_s": 0.0,
                      "network.n_servers": 5, "mpc.max_ticks": 400})
    late = 0
    for seed in range(3):
        m = run_episode(sc, seed, trace=True)
        e = run_episode(sc, seed, controller="empc", trace=True)
        assert {k: e.record()[k] for k in SHARED} == {k: m.record()[k] for k in SHARED}
        np.testing.assert_array_equal(e.trace.chosen, m.trace.chosen)
        np.testing.assert_array_equal(e.trace.poses, m.trace.poses)
        assert e.replies_in_time == 0 and e.ticks_with_reply == 0
        late += e.downlink_late
        _check_network_counters(sc, e)
    assert late > 0


@pytest.mark.parametrize("overrides", [
    {"network.latency": 0, "network.n_servers": 1},
    {"network.latency": 2, "network.n_servers": 5},
    {"network.latency": 4, "network.n_servers": 8, "network.load_lambda": 50.0,
     "network.load_mu": 300.0},
    {"network.latency": 1, "network.n_servers": 3, "network.discipline": "ps",
     "network.load_lambda": 80.0, "network.load_mu": 200.0},
], ids=["delta0", "delta2", "delta4-load", "delta1-ps-load"])
def test_empc_request_accounting(overrides: dict) -> None:
    sc = _scenario(**{"mpc.max_ticks": 300, **overrides})
    some_late = 0
    for seed in range(3):
        e = run_episode(sc, seed, controller="empc", trace=True)
        _check_network_counters(sc, e)
        some_late += e.downlink_late + e.uplink_late
        if sc.network.latency == 0:
            # ideal link, whole map covered, one server: one request per tick, all in time
            assert e.replies_in_time == e.ticks_with_reply == e.ticks
            assert e.edge_samples == e.ticks * sc.network.capacities[0]
    if sc.network.latency == 2:
        assert some_late > 0


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10**6), latency=st.integers(1, 4), n_servers=st.integers(1, 10))
@example(seed=7, latency=1, n_servers=10)  # replies at nearly every tick
@example(seed=7, latency=2, n_servers=10)
def test_empc_choice_never_worse_than_local(seed: int, latency: int, n_servers: int) -> None:
    """E-MPC's candidates contain the local samples: its pick costs no more, every tick."""
    sc = _scenario(**{"network.latency": latency, "network.n_servers": n_servers,
                      "mpc.max_ticks": 80})
    w = world_for(sc)
    a = engine_arrays(w, sc)
    idx = local_samples(sc, seed, w.library.K)
    e = run_episode(sc, seed, controller="empc", trace=True)
    m = run_episode(sc, seed, trace=True)
    scr = make_scratch(w.library.H, sc.mpc.c)

    def cost(pose: np.ndarray, j: int) -> float:
        return plan_tick(a, *(float(v) for v in pose), np.array([j], dtype=np.int64), scr)[1]

    # first tick: same start pose, MPC's samples are a subset of E-MPC's candidates
    assert cost(w.start_pose, int(e.trace.chosen[0])) <= cost(w.start_pose,
                                                               int(m.trace.chosen[0]))
    helped = 0
    for t in range(e.ticks):
        pose = e.trace.poses[t]
        j_local, c_local, _ = plan_tick(a, *(float(v) for v in pose), idx[t], scr)
        c_chosen = cost(pose, int(e.trace.chosen[t]))
        assert c_chosen <= c_local
        helped += int(c_chosen < c_local)
    assert helped <= e.ticks_with_reply
    _check_network_counters(sc, e)


# -- several agents -------------------------------------------------------------------


def test_multi_agent_runs_and_counts() -> None:
    sc = _scenario(**{"network.agents": 3, "network.load_lambda": 50.0,
                      "network.load_mu": 300.0, "network.n_servers": 3,
                      "network.latency": 1, "network.capacities": [10, 20],
                      "network.agent_stagger_s": 0.3, "mpc.max_ticks": 150})
    for seed in (0, 1):
        e = run_episode(sc, seed, controller="empc", trace=True)
        assert e.controller == "empc" and e.ticks > 0
        assert e.valid == (e.reason == "reached")
        assert e.cost_to_go == pytest.approx(float(e.trace.step_cost.sum()), rel=1e-9)
        _check_network_counters(sc, e)
        again = run_episode(sc, seed, controller="empc").record()
        assert _same(e.record(), again)


def test_multi_agent_prefix_equals_single_agent() -> None:
    """Before the second agent starts, the tagged agent sees what it sees alone (FIFO)."""
    common = {"network.n_servers": 2, "network.latency": 0, "network.capacities": [10],
              "network.agent_stagger_s": 0.5, "mpc.max_ticks": 100}
    one = run_episode(_scenario(**common), 2, controller="empc", trace=True)
    three = run_episode(_scenario(**{**common, "network.agents": 3}), 2, controller="empc",
                        trace=True)
    n = 45  # ticks that end before 0.5 s
    np.testing.assert_array_equal(three.trace.chosen[:n], one.trace.chosen[:n])
    np.testing.assert_array_equal(three.trace.poses[: n + 1], one.trace.poses[: n + 1])
    # afterwards the servers are shared: never more edge samples than alone
    assert three.edge_samples <= one.edge_samples


def test_single_agent_ignores_stagger() -> None:
    base = _scenario(**{"network.latency": 1, "network.n_servers": 3, "mpc.max_ticks": 200})
    other = base.with_overrides({"network.agent_stagger_s": 7.0, "network.agents": 1})
    r1 = run_episode(base, 5, controller="empc").record()
    r2 = run_episode(other, 5, controller="empc").record()
    assert r1.pop("scenario_hash") != r2.pop("scenario_hash")
    assert _same(r1, r2)


def test_unknown_controller_is_refused() -> None:
    with pytest.raises(ValueError, match="controller"):
        run_episode(_scenario(), 0, controller="nope")
