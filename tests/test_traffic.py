"""Cars that enter over time (issue 19, the ``[traffic]`` section): arrivals, physical
headways, refusals with the largest flow, seeded origin-destination pairs, district routes
round robin or by weight, and a one-car flow that is the paper's single car."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from emcsim import Scenario, load_scenario, run_episode
from emcsim.config import ConfigError
from emcsim.headways import min_headway_s
from emcsim.sim.traffic import car_entries, check_traffic
from emcsim.world.world import world_for

ROOT = Path(__file__).resolve().parents[1]
BASE = Scenario().with_overrides({"mpc.max_ticks": 120, "network.n_servers": 6,
                                  "network.latency": 1, "network.capacities": [10, 40]})


def _entries(sc: Scenario, seed: int = 0):
    return car_entries(sc.in_map_units(), world_for(sc), seed)


def test_the_least_headway_is_one_car_length_at_the_car_s_speed() -> None:
    # the MuSHR car: 1.5 x 0.33 m long at 2 m/s
    assert min_headway_s(BASE) == pytest.approx(1.5 * 0.33 / 2.0)
    assert min_headway_s(BASE.with_overrides({"traffic.min_gap_m": 2.0})) == 1.0
    metres = BASE.with_overrides({"world.length_unit": "m"})
    assert min_headway_s(metres) == pytest.approx(min_headway_s(BASE))


@pytest.mark.parametrize("overrides, allowed", [
    ({"network.agents": 3, "network.agent_stagger_s": 0.1}, "at least 0.2475 s"),
    ({"traffic.flow_per_min": 300, "traffic.duration_s": 10}, "at most 242.4 cars/min"),
    ({"traffic.flow_per_min": 300, "traffic.duration_s": 10, "traffic.arrival": "poisson"},
     "at most 242.4 cars/min"),
    ({"traffic.flow_per_min": 100, "traffic.duration_s": 10, "traffic.min_gap_m": 2.0},
     "at most 60 cars/min"),
    ({"traffic.min_gap_m": 0.3, "traffic.cars": 2}, "0 (one car length) or at least 0.495"),
    ({"traffic.cars": 2, "network.agents": 2}, "one of them"),
    ({"traffic.duration_s": 5.0}, "a flow to enter during it"),
    ({"traffic.flow_per_min": 10.0}, "how many cars enter"),
    ({"traffic.cars": 3, "traffic.od": "routes"}, "'shared' or 'random' on a seeded map"),
])
def test_a_fleet_that_cannot_exist_is_refused(overrides: dict, allowed: str) -> None:
    with pytest.raises(ConfigError, match="allowed: " + ".*" + allowed.replace("(", r"\(")
                       .replace(")", r"\)")):
        BASE.with_overrides(overrides)


def test_the_headway_refusal_is_one_line_and_exit_2(tmp_path: Path) -> None:
    store = tmp_path / "s.db"
    for args in (["run", "scenarios/standard_mpc.toml", "--set", "traffic.flow_per_min=300",
                  "--set", "traffic.duration_s=10"],
                 ["sweep", "scenarios/fleet_plan.toml", "--store", str(store),
                  "--set", "traffic.flow_per_min=300"],
                 ["sweep", "scenarios/standard_mpc.toml", "--store", str(store),
                  "--set", "network.agents=4", "--set", "network.agent_stagger_s=0.1"]):
        p = subprocess.run([sys.executable, "-m", "emcsim", *args], cwd=ROOT,
                           capture_output=True, text=True, timeout=120)
        assert p.returncode == 2, p.stderr
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
        assert "allowed: at most 242.4 cars/min" in lines[0] or \
            "allowed: at least 0.2475 s" in lines[0]
    assert not store.exists()


def test_periodic_flows_enter_on_time_and_a_car_waits_at_a_busy_entry() -> None:
    es = _entries(BASE.with_overrides({"traffic.flow_per_min": 60, "traffic.duration_s": 5}))
    assert [e.entry_s for e in es] == [0.0, 1.0, 2.0, 3.0, 4.0]
    # cars alone: as fast as the gap allows, one headway apart
    h = min_headway_s(BASE)
    es = _entries(BASE.with_overrides({"traffic.cars": 4}))
    assert [e.entry_s for e in es] == pytest.approx([0.0, h, 2 * h, 3 * h])
    assert all(e.arrival_s == 0.0 for e in es)


def test_poisson_entries_keep_the_gap_and_are_seeded() -> None:
    sc = BASE.with_overrides({"traffic.flow_per_min": 200, "traffic.duration_s": 30,
                              "traffic.arrival": "poisson"})
    h = min_headway_s(sc)
    a, b, c = _entries(sc, 1), _entries(sc, 1), _entries(sc, 2)
    assert [e.entry_s for e in a] == [e.entry_s for e in b]
    assert [e.entry_s for e in a] != [e.entry_s for e in c]
    entry = np.array([e.entry_s for e in a])
    arrival = np.array([e.arrival_s for e in a])
    assert arrival[0] == 0.0 and (np.diff(arrival) > 0).all() and arrival[-1] < 30
    assert (entry >= arrival).all() and (np.diff(entry) >= h * (1 - 1e-9)).all()
    assert (entry > arrival).any()  # at 200 cars/min some cars wait at the entry
    # about flow x duration cars (Poisson: 100 expected, sd 10)
    assert abs(len(a) - 100) < 40


def test_random_pairs_are_seeded_distinct_and_in_free_space() -> None:
    sc = BASE.with_overrides({"traffic.cars": 4, "traffic.od": "random"})
    a, b, c = _entries(sc, 3), _entries(sc, 3), _entries(sc, 4)
    pairs = [e.od for e in a]
    assert pairs == [e.od for e in b] and pairs != [e.od for e in c]
    assert len(set(pairs)) == 4 and all(e.route == "od" for e in a)
    world = world_for(sc)
    pts = np.array([p[:2] for p in pairs] + [p[2:] for p in pairs])
    # clearance: the planner's inflation plus the car's radius
    assert (world.map.exact_distance(pts) >= 0.025 + 0.01 - 1e-12).all()
    assert all(math.dist(p[:2], p[2:]) >= sc.traffic.od_min_distance for p in pairs)
    # every car drives its own pair: its record says where from and where to
    r = run_episode(sc, 3, controller="mpc")
    for car, p in zip(r.cars, pairs, strict=True):
        assert (car.origin_x, car.origin_y) == pytest.approx(p[:2], abs=1e-9)
        assert (car.destination_x, car.destination_y) == pytest.approx(p[2:])


@pytest.mark.parametrize("controller", ["mpc", "empc"])
def test_a_one_car_flow_is_the_paper_s_single_car_bit_for_bit(controller: str) -> None:
    for seed in (0, 5):
        a = run_episode(BASE, seed, controller=controller, trace=True)
        b = run_episode(BASE.with_overrides({"traffic.cars": 1}), seed, controller=controller,
                        trace=True)
        ra, rb = a.record(), b.record()
        ra.pop("scenario_hash"), rb.pop("scenario_hash")
        assert json.dumps(ra, sort_keys=True) == json.dumps(rb, sort_keys=True)
        np.testing.assert_array_equal(a.trace.poses, b.trace.poses)
        assert a.cars == b.cars


def test_cars_of_a_flow_drive_and_leave() -> None:
    """A car leaves when it arrives, collides or times out; the servers see the requests of
    every car present."""
    sc = BASE.with_overrides({"traffic.flow_per_min": 120, "traffic.duration_s": 1.5,
                              "mpc.max_ticks": 80})
    r = run_episode(sc, 2, controller="empc")
    assert [c.entry_s for c in r.cars] == [0.0, 0.5, 1.0]
    assert all(c.ticks == 80 and c.reason == "timeout" for c in r.cars)
    assert all(c.replies_in_time > 0 for c in r.cars)


def _district() -> Scenario:
    return load_scenario(ROOT / "scenarios" / "district.toml").with_overrides({
        "network.agents": 1, "mpc.max_ticks": 30, "network.n_servers": 4})


def test_district_routes_round_robin_or_by_their_weights(tmp_path: Path) -> None:
    d = _district()
    rr = _entries(d.with_overrides({"traffic.cars": 4, "traffic.od": "routes"}))
    assert [e.route for e in rr] == ["east", "south", "east", "south"]
    shared = _entries(d.with_overrides({"traffic.cars": 3}))
    assert [e.route for e in shared] == ["east"] * 3
    # weights from the file: a route of weight 9 takes about 90 % of a random flow
    doc = json.loads((ROOT / "scenarios" / "district_example.geojson").read_text())
    for f in doc["features"]:
        if f["properties"].get("role") == "start" and f["properties"].get("route") == "south":
            f["properties"]["weight"] = 9.0
    (tmp_path / "d.geojson").write_text(json.dumps(doc))
    (tmp_path / "d.toml").write_text((ROOT / "scenarios" / "district.toml").read_text()
                                     .replace("district_example.geojson", "d.geojson"))
    w = load_scenario(tmp_path / "d.toml").with_overrides({
        "network.agents": 1, "traffic.flow_per_min": 100, "traffic.duration_s": 120,
        "traffic.od": "random"})
    es = _entries(w, 1)
    share = sum(e.route == "south" for e in es) / len(es)
    assert len(es) == 200 and 0.84 < share < 0.96  # binomial(200, 0.9): sd 0.021
    assert world_for(w).district.route("south").weight == 9.0


def test_a_district_flow_its_entries_cannot_carry_is_refused_before_any_episode(
        tmp_path: Path) -> None:
    d = _district()
    with pytest.raises(ConfigError, match=r"allowed: at most 237 cars/min"):
        check_traffic(d.with_overrides({"traffic.flow_per_min": 600, "traffic.duration_s": 2,
                                        "traffic.od": "routes"}))
    with pytest.raises(ConfigError, match=r"allowed: at least 0.2531 s"):
        check_traffic(d.with_overrides({"network.agents": 4, "network.agent_stagger_s": 0.1}))
    check_traffic(d.with_overrides({"network.agents": 4, "network.agent_stagger_s": 0.3}))
    # two cars on two routes never share an entry: any stagger
    check_traffic(d.with_overrides({"network.agents": 2, "network.agent_stagger_s": 0.1}))
    # the sweep refuses it in its first task, before any episode is stored
    store = tmp_path / "s.db"
    p = subprocess.run([sys.executable, "-m", "emcsim", "sweep",
                        str(ROOT / "scenarios" / "district.toml"), "--store", str(store),
                        "--set", "network.agent_stagger_s=0.1", "--set", "network.agents=4",
                        "--workers", "1"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "allowed: at least 0.2531 s" in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert not store.exists()  # no empty store behind


def test_a_pair_s_reference_is_planned_once_per_machine(tmp_path: Path, monkeypatch) -> None:
    """The disk cache gives the planner's reference bit for bit, keeps a pair without a
    path, and plans again over a file it cannot read."""
    from emcsim.world import reference_cache
    from emcsim.world import world as W

    monkeypatch.setenv("EMCSIM_CACHE_DIR", str(tmp_path))
    sc = Scenario()
    world_for(sc)
    calls = []
    real = W.plan_reference

    def counting(m, cfg):
        if tuple(m.start) != (0.05, 0.05):  # the map's own route is not a pair's
            calls.append((tuple(m.start), tuple(m.goal)))
        return real(m, cfg)

    monkeypatch.setattr(W, "plan_reference", counting)
    pair = ((0.1, 0.8), (0.9, 0.2))
    W._od_world.cache_clear()
    before = set((tmp_path / "references").rglob("*.npz"))  # the map's own route, if built
    a = W.od_world(sc, *pair)
    W._od_world.cache_clear()
    b = W.od_world(sc, *pair)
    assert len(calls) == 1  # the second came from disk
    np.testing.assert_array_equal(a.reference.points, b.reference.points)
    np.testing.assert_array_equal(a.reference.waypoints, b.reference.waypoints)
    assert a.reference.length == b.reference.length
    files = list(set((tmp_path / "references").rglob("*.npz")) - before)
    assert len(files) == 1 and (files[0].stat().st_mode & 0o777) == 0o600
    files[0].write_bytes(b"not a zip")  # unreadable: planned again, the same path
    W._od_world.cache_clear()
    c = W.od_world(sc, *pair)
    assert len(calls) == 2
    np.testing.assert_array_equal(a.reference.points, c.reference.points)
    bad = ((0.15, 0.5), (0.85, 0.55))  # the start is within the planner's inflation
    for _ in range(2):
        W._od_world.cache_clear()
        with pytest.raises(reference_cache.NoReferencePathError):
            W.od_world(sc, *bad)
    assert len(calls) == 3
    W._od_world.cache_clear()


def test_a_swept_flow_needs_no_fixed_flow_and_a_valid_file_reads_as_before(tmp_path: Path
                                                                           ) -> None:
    """A [traffic] window whose flow is only swept: the base takes the first cell's flow
    (no 'fixed and also swept' note); a file valid as written reads exactly as before."""
    import tomllib
    import warnings

    from emcsim.config import Scenario, load_scenario

    f = tmp_path / "f.toml"
    f.write_text('name = "f"\n[traffic]\nduration_s = 10.0\n[sweep]\nreplications = 2\n'
                 '[sweep.axes]\n"traffic.flow_per_min" = [12, 30]\n')
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no note
        sc = load_scenario(f)
    assert sc.traffic.flow_per_min == 12.0
    assert [c.traffic.flow_per_min for _, c in sc.cells()] == [12.0, 30.0]
    for name in ("multi_agent_explicit.toml", "district_traffic.toml", "multi_agent.toml"):
        path = ROOT / "scenarios" / name
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            direct = load_scenario(path)
        data = tomllib.loads(path.read_text())
        if name == "district_traffic.toml":
            data["world"]["source"] = str(path.parent / data["world"]["source"])
        assert direct.content_hash == Scenario.from_dict(data).content_hash
    bad = tmp_path / "b.toml"
    bad.write_text('name = "b"\n[traffic]\nduration_s = 10.0\n')
    with pytest.raises(ConfigError, match="traffic.duration_s: 10.0 is given without"):
        load_scenario(bad)
    # the same rule for a document built in Python, and a first cell's own error is the one
    # shown (a flow the route cannot carry), not "no flow given"
    doc = tomllib.loads(f.read_text())
    assert Scenario.from_dict(doc).content_hash == sc.content_hash
    doc["sweep"]["axes"]["traffic.flow_per_min"] = [300, 30]
    with pytest.raises(ConfigError, match="allowed: at most 242.4 cars/min"):
        Scenario.from_dict(doc)


@pytest.mark.parametrize("discipline", ["fifo", "ps"])
def test_cars_of_a_flow_share_a_server_s_capacity(discipline: str) -> None:
    """An anytime server computes at most ``c_i`` samples per replan period of its
    processor's time, whoever asks (paper II-B1): all the cars of a flow together get at
    most ``c_i`` per period of the episode's span. With no background load one car has its
    server to itself, but a flow's cars compete (a fleet built as for one agent gave each
    of 12 cars the whole window: 48,000 samples where one server computes 15,040), and a
    flow's records are those of as many explicit agents entering at the same times."""
    c = 40
    base = Scenario().with_overrides({
        "mpc.max_ticks": 100, "network.n_servers": 1, "network.capacities": [c],
        "network.latency": 0, "network.request_model": "anytime",
        "network.discipline": discipline})
    r = run_episode(base.with_overrides({"traffic.flow_per_min": 240,
                                         "traffic.duration_s": 3.0}), 0, controller="empc")
    period = base.mpc.replan_period_s
    assert len(r.cars) == 12
    span = max(car.entry_s + car.ticks * period for car in r.cars)  # the first enters at 0
    total = sum(car.edge_samples for car in r.cars)
    assert 0 < total <= c * (span / period + 1)
    agents = run_episode(base.with_overrides({"network.agents": 12,
                                              "network.agent_stagger_s": 0.25}), 0,
                         controller="empc")
    assert [car.edge_samples for car in agents.cars] == [car.edge_samples for car in r.cars]


def test_a_seeded_world_is_built_from_its_parts_on_disk_bit_for_bit(tmp_path: Path,
                                                                     monkeypatch) -> None:
    """A seeded map's reference, its raster (and the count of obstacles removed) and the
    library's selection are computed once a machine (``<cache root>/references``,
    ``<cache root>/arrays``, files owner-only) and read back bit for bit; an unreadable
    file is computed again."""
    from emcsim.world import world as W

    monkeypatch.setenv("EMCSIM_CACHE_DIR", str(tmp_path))
    sc = Scenario().with_overrides({"world.map_id": 37, "library.K": 300})  # not cached yet
    W._world.cache_clear()
    W._library.cache_clear()
    built = world_for(sc)
    files = [*(tmp_path / "references").rglob("*.npz"), *(tmp_path / "arrays").rglob("*.npy")]
    assert len(files) == 4 and all((f.stat().st_mode & 0o777) == 0o600 for f in files)
    calls = []
    real_plan, real_select, real_map = W.plan_reference, W.library_selection, W.generate_map
    monkeypatch.setattr(W, "plan_reference", lambda *a: calls.append("plan") or real_plan(*a))
    monkeypatch.setattr(W, "library_selection",
                        lambda *a: calls.append("select") or real_select(*a))
    monkeypatch.setattr(W, "generate_map",
                        lambda *a, **k: calls.append("map") or real_map(*a, **k))
    for damaged in (False, True):
        if damaged:
            for f in files:
                f.write_bytes(b"not an array")
        W._world.cache_clear()
        W._library.cache_clear()
        again = world_for(sc)
        assert sorted(calls) == ([] if not damaged else ["map", "plan", "select"])
        calls.clear()
        assert again.map.sdf.tobytes() == built.map.sdf.tobytes()
        np.testing.assert_array_equal(again.map.obstacles, built.map.obstacles)
        for got in (again.reference.points, again.reference.waypoints, again.reference.cumlen):
            assert got.dtype == np.float64
        np.testing.assert_array_equal(again.reference.points, built.reference.points)
        np.testing.assert_array_equal(again.reference.cumlen, built.reference.cumlen)
        assert again.reference.length == built.reference.length
        np.testing.assert_array_equal(again.library.actions, built.library.actions)
        np.testing.assert_array_equal(again.library.poses, built.library.poses)
    W._world.cache_clear()
    W._library.cache_clear()
