"""``emcsim bench --quick --json``: the figures the speed issue asks for are there and
consistent with each other (no wall-clock value is asserted: a benchmark is not a test)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest


@pytest.fixture(scope="module")
def bench() -> dict:
    out = subprocess.run([sys.executable, "-m", "emcsim", "bench", "--quick", "--json"],
                         capture_output=True, text=True, check=True, timeout=600)
    return json.loads(out.stdout)


def test_the_floor_and_every_ratio_to_it(bench: dict) -> None:
    floor = bench["simpy_floor"]
    assert floor["min"] <= floor["timeouts_per_s"] <= floor["max"] and floor["runs"] >= 6
    for name in ("W1", "W2"):
        w = bench["empc"][name]
        assert w["ticks_per_s_median"] > 0 and w["events_per_tick"] >= 1.0
        # the ratio is the floor's rate over the tick rate, recomputed here
        assert math.isclose(w["event_equivalents_per_tick"],
                            floor["timeouts_per_s"] / w["ticks_per_s_median"], rel_tol=1e-12)
        # the paired ratio: the median of each episode's floor (the mean of the runs on
        # each side of it) over its tick rate; and against the run before it only
        for f, b, a in zip(w["paired_floor_timeouts_per_s"], w["floor_before_timeouts_per_s"],
                           w["floor_after_timeouts_per_s"], strict=True):
            assert math.isclose(f, (b + a) / 2, rel_tol=1e-12)
        pairs = sorted(f / r for f, r in zip(w["paired_floor_timeouts_per_s"],
                                            w["ticks_per_s"], strict=True))
        assert len(pairs) == w["repeats"] and min(w["paired_floor_timeouts_per_s"]) > 0
        assert math.isclose(w["event_equivalents_per_tick_paired"], pairs[len(pairs) // 2],
                            rel_tol=1e-12)
        before = sorted(f / r for f, r in zip(w["floor_before_timeouts_per_s"],
                                              w["ticks_per_s"], strict=True))
        assert math.isclose(w["event_equivalents_per_tick_paired_before"],
                            before[len(before) // 2], rel_tol=1e-12)
        assert math.isclose(w["ticks_per_s_median"], sorted(w["ticks_per_s"])[len(pairs) // 2],
                            rel_tol=1e-12)
    for v in bench["agents"].values():
        for k, rate in v["agent_ticks_per_s_median"].items():
            assert math.isclose(v["event_equivalents_per_agent_tick"][k],
                                floor["timeouts_per_s"] / rate, rel_tol=1e-12)
            # paired: each episode against the floor runs beside it, a ratio of the same
            # order as the global one (the host's speed within one run moves it by less
            # than a factor of 4)
            paired = v["event_equivalents_per_agent_tick_paired"][k]
            assert 0.25 < paired / v["event_equivalents_per_agent_tick"][k] < 4.0
        assert set(v["event_equivalents_per_agent_tick_paired"]) == set(
            v["agent_ticks_per_s_median"])
    assert set(bench["agents"]["anytime"]["agent_ticks_per_s_median"]) == {"1", "16", "64"}


def test_engine_figures_are_one_batch_measured_three_ways(bench: dict) -> None:
    e = bench["engine"]
    assert e["H"] == 10 and e["batch"] == 1000
    assert math.isclose(e["evals_per_s"], 1e9 / e["ns_per_eval"], rel_tol=1e-12)
    assert math.isclose(e["numpy_over_argmin"], e["numpy_ns_per_eval"] / e["argmin_ns_per_sample"],
                        rel_tol=1e-12)


def test_the_district_beside_map_160(bench: dict) -> None:
    d = bench["district"]
    assert d["buildings"] >= 50 and d["district_ticks_per_s"] > 0 and d["map160_ticks_per_s"] > 0
    assert math.isclose(d["tick_cost_ratio"],
                        d["map160_ticks_per_s"] / d["district_ticks_per_s"], rel_tol=1e-9)
    assert "district" in bench["_table"] and "SimPy floor" in bench["_table"]


def test_the_osm_district_beside_map_160(bench: dict) -> None:
    """The imported Helsinki square kilometre (issue 23): its import, world and ticks."""
    d = bench["osm_district"]
    assert d["buildings"] >= 100 and d["footprints"] > d["buildings"]
    assert d["import_s"] > 0 and d["world_s"] > 0
    for k in ("mpc", "empc"):
        assert math.isclose(d[f"{k}_tick_cost_ratio"],
                            d[f"map160_{k}_ticks_per_s"] / d[f"{k}_ticks_per_s"], rel_tol=1e-9)
    assert "OSM district (Helsinki centre" in bench["_table"]


def test_traffic_flows_count_every_car_s_ticks(bench: dict) -> None:
    t = bench["traffic"]
    floor = bench["simpy_floor"]["timeouts_per_s"]
    assert set(t["flows"]) == {"1", "16"}  # --quick: 1 and 16 cars (full: 1, 16, 64, 200)
    for n, v in t["flows"].items():
        assert v["cars"] == int(n) and v["agent_ticks"] >= int(n)
        assert math.isclose(v["agent_ticks_per_s"], v["agent_ticks"] / v["wall_s"],
                            rel_tol=1e-12)
        assert math.isclose(v["event_equivalents_per_agent_tick"],
                            floor / v["agent_ticks_per_s"], rel_tol=1e-12)
        assert math.isclose(v["event_equivalents_per_agent_tick_paired"],
                            v["paired_floor_timeouts_per_s"] / v["agent_ticks_per_s"],
                            rel_tol=1e-12)
    assert math.isclose(t["cost_16_over_16"], 1.0)
    assert math.isclose(t["cost_16_over_16_paired"], 1.0)
    assert "traffic flows" in bench["_table"]


def test_the_sweep_speedup_pairs_each_two_worker_run_with_its_neighbours() -> None:
    from emcsim.bench_sweep import _paired

    runs = {1: [{"r": 10.0}, {"r": 30.0}, {"r": 20.0}, {"r": 20.0}],
            2: [{"r": 38.0}, {"r": 50.0}, {"r": 36.0}]}
    # 38 / 20, 50 / 25, 36 / 20: the median of 1.9, 2.0, 1.8
    assert math.isclose(_paired(runs, "r"), 1.9, rel_tol=1e-12)
