"""A ``[traffic]`` flow as a plan axis (``emcsim plan --flows``, a ``traffic.flow_per_min``
sweep axis): its cells, its references (one per map and flow), labels and JSON, refusals
before any episode, the dry run, and plans without flows unchanged (same sweep, same keys,
a store that resumes)."""

from __future__ import annotations

import json
import re
import sqlite3
from collections import namedtuple
from pathlib import Path

import numpy as np
import pytest

from emcsim.cli import main
from emcsim.config import ConfigError, Scenario, load_scenario
from emcsim.planning.grid import FLOW_KEY
from emcsim.planning.report import plan_report
from emcsim.planning.search import Unachievable, plan_capacity, prepare_plan
from emcsim.plots.plan import plan_heatmap

ROOT = Path(__file__).resolve().parents[1]
Ep = namedtuple("Ep", "valid cost_to_go")

#: A one-route flow on map 160: 2 cars at 30 cars/min, 4 at 60 during 4 s.
FLOWS = Scenario().with_overrides({"traffic.flow_per_min": 30.0, "traffic.duration_s": 4.0})

#: The plan store scenario of :func:`test_a_plan_without_flows_builds_todays_sweep`.
BEFORE = """name = "plan_store_before_flows"
seed = 0
[mpc]
max_ticks = 30
[network]
request_model = "mm1"
load_mu = 500.0
capacities = [5, 10, 20]
latency = 1
agent_stagger_s = 0.5
[sweep]
replications = 2
[sweep.axes]
"network.n_servers" = [2, 6]
"network.agents" = [2]
"""


class ByFlow:
    """Standard MPC costs 1000 at 30 cars/min and 2000 at 60; E-MPC 0.7 of that at N >= 10
    (30 cars/min) or N >= 20 (60), else 0.95; noise shared by a seed across cells."""

    def __init__(self) -> None:
        self.z = np.random.default_rng(7).standard_normal(4096)
        self.seen: list[tuple[str, float]] = []

    def __call__(self, requests):
        out = []
        for rq in requests:
            f, n = rq.scenario.traffic.flow_per_min, rq.scenario.network.n_servers
            self.seen.append((rq.controller, f))
            mpc = {30.0: 1000.0, 60.0: 2000.0}[f]
            share = 1.0 if rq.controller == "mpc" else \
                0.7 if n >= {30.0: 10, 60.0: 20}[f] else 0.95
            out.append([Ep(True, share * mpc + 20.0 * v) for v in self.z[:rq.replications]])
        return out


def test_flows_are_a_load_axis_with_a_reference_per_flow() -> None:
    ev = ByFlow()
    res = plan_capacity(FLOWS, max_cost=None, max_pof=None, relative_cost=0.8,
                        n_values=[5, 10, 20, 40], flows=[60, 30], replications=10,
                        max_replications=40, evaluate=ev)
    # each flow's limit is 0.8 x its own MPC: one reference for both would miss at 60
    assert [(ld.load.flow, ld.answer) for ld in res.loads] == [(30.0, 10), (60.0, 20)]
    assert {c for c, _ in ev.seen} == {"empc", "mpc"}
    assert {f for c, f in ev.seen if c == "mpc"} == {30.0, 60.0}
    lim = res.limits()
    assert lim[(160, 30.0)] == pytest.approx(800, abs=15)
    assert lim[(160, 60.0)] == pytest.approx(1600, abs=15)
    assert res.sla.fleet_metric == "mean"  # a flow drives more than one car
    assert [res.label(ld.load) for ld in res.loads] == ["30 cars/min", "60 cars/min"]
    assert re.match(r"cost limit map 160, 30 cars/min: 79\d\.\d, map 160, 60 cars/min: "
                    r"159\d\.\d; ", res.table().splitlines()[1])
    doc = res.as_json()
    assert [ld["load"]["flow_per_min"] for ld in doc["loads"]] == [30.0, 60.0]
    assert [ld["label"] for ld in doc["loads"]] == ["30 cars/min", "60 cars/min"]
    assert set(doc["mpc_reference"]) == {"160/30", "160/60"}
    assert list(res.to_frame()["flow_per_min"].unique()) == [30.0, 60.0]
    report = plan_report(res, figure=None, command="emcsim plan ... --flows 30,60")
    assert "### 30 cars/min" in report and "- 60 cars/min: N* = 20;" in report
    assert "map 160, 60 cars/min: 159" in report  # its own cost limit
    fig = plan_heatmap(res)
    ax = fig.axes[0]
    ticks = [t.get_text() for t in ax.get_xticklabels()]
    assert ticks[0].startswith("30 cars/min\n") and ticks[1].startswith("60 cars/min\n")
    assert ax.get_xlabel() == "load: traffic flow (cars/min)"


def test_a_flow_cell_is_the_scenario_at_that_flow() -> None:
    spec = prepare_plan(FLOWS, max_cost=1000.0, max_pof=None, n_values=[2, 6],
                        flows=[45.0, 30.0], loads=[(10, 100)], replications=2)
    g = spec.grid
    assert [ld.flow for ld in g.loads] == [30.0, 45.0]
    cell = g.scenario(0, 1, 1)
    assert cell == FLOWS.with_overrides({FLOW_KEY: 45.0, "network.n_servers": 6,
                                         "network.load_lambda": 10.0,
                                         "network.load_mu": 100.0})
    keys = [k for k, _ in g.sweep.sweep.axes]
    assert keys[1] == "network.load_lambda,network.load_mu,network.agents," + FLOW_KEY
    # the sweep's cells are the grid's cells, in its order
    assert [sc.content_hash for _, sc in g.sweep.cells()] == [
        g.scenario(0, j, i).content_hash for j in range(2) for i in range(2)]
    assert spec.flows_axis and not spec.cars_axis
    assert [ld.label(spec.mm1_axis, False, True) for ld in g.loads] == \
        ["(10, 100) 30 cars/min", "(10, 100) 45 cars/min"]


def test_a_scenario_flow_axis_is_read_as_the_plans_flows(tmp_path: Path) -> None:
    (tmp_path / "f.toml").write_text("""name = "flows"
seed = 0
[traffic]
flow_per_min = 30.0
duration_s = 4.0
[sweep.axes]
"traffic.flow_per_min" = [30.0, 60.0]
"network.n_servers" = [2, 6]
""")
    spec = prepare_plan(load_scenario(tmp_path / "f.toml"), max_cost=1000.0, max_pof=None,
                        replications=2)
    assert [ld.flow for ld in spec.grid.loads] == [30.0, 60.0] and spec.flows_axis
    assert spec.grid.scenario(0, 1, 0).traffic.flow_per_min == 60.0
    assert spec.sla.fleet_metric == "mean"


def test_agents_with_flows_are_refused_in_one_line(capsys) -> None:
    with pytest.raises(ConfigError, match=r"flows: 30 cars/min are given with agents = 2"):
        prepare_plan(FLOWS, max_cost=1.0, max_pof=None, n_values=[1], flows=[30.0],
                     agents=[1, 2])
    prepare_plan(FLOWS, max_cost=1.0, max_pof=None, n_values=[1], flows=[30.0], agents=[1])
    for bad in ([0.0], [-3.0], [float("nan")], [30.0, 30.0]):
        with pytest.raises(ConfigError, match="flows"):
            prepare_plan(FLOWS, max_cost=1.0, max_pof=None, n_values=[1], flows=bad)
    argv = ["plan", str(ROOT / "scenarios" / "multi_agent.toml"), "--max-cost", "900",
            "--servers", "2,6", "--set", "traffic.flow_per_min=30",
            "--set", "traffic.duration_s=4", "--quiet"]
    assert main([*argv, "--flows", "30,60", "--agents", "1,2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--flows: 30, 60 cars/min are given with " \
        "--agents = 2" in err and "Traceback" not in err
    for flows in ("30,x", "0", "30,30", ""):
        assert main([*argv, "--flows", flows]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--flows" in err


def test_a_flow_the_route_cannot_carry_is_refused_before_anything(tmp_path: Path,
                                                                  capsys) -> None:
    """One car length at 2 m/s is 0.2475 s: one route carries at most 242.4 cars/min."""
    toml = tmp_path / "f.toml"
    toml.write_text("name = 'f'\n[traffic]\nflow_per_min = 30.0\nduration_s = 4.0\n")
    db = tmp_path / "plan.db"
    base = ["plan", str(toml), "--max-cost", "900", "--servers", "2,6", "--quiet",
            "--flows", "30,300"]
    for extra in (["--store", str(db)], ["--dry-run"]):
        assert main([*base, *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1, err
        assert "--flows: 300 cars/min is refused: traffic.flow_per_min: 300 cars/min" in err
        assert "allowed: at most 242.4 cars/min" in err
    assert not db.exists()  # nothing stored, no empty store


def test_a_district_flow_is_checked_against_its_entries_before_any_episode() -> None:
    d = load_scenario(ROOT / "scenarios" / "district.toml").with_overrides({
        "network.agents": 1, "mpc.max_ticks": 30, "traffic.flow_per_min": 30,
        "traffic.duration_s": 2, "traffic.od": "routes"})
    ran = []
    with pytest.raises(ConfigError, match=r"traffic.flow_per_min: 600 cars/min puts cars .* "
                                          r"of district_example .*allowed: at most 237 "
                                          r"cars/min"):
        plan_capacity(d, max_cost=1e4, max_pof=None, n_values=[2], flows=[30, 600],
                      replications=2, evaluate=lambda rq: ran.append(rq))
    assert ran == []


def test_the_achievability_refusal_names_the_flow() -> None:
    class Never:
        def __call__(self, requests):
            return [[Ep(True, 2000.0 + v) for v in range(rq.replications)]
                    for rq in requests]

    with pytest.raises(Unachievable, match=r"best achievable: cost 20[0-9]{2}\.[0-9] at "
                                           r"N = 40 \(30 cars/min; mean\)"):
        plan_capacity(FLOWS, max_cost=1000.0, max_pof=None, n_values=[10, 40],
                      flows=[30, 60], replications=5, evaluate=Never())


def test_a_plan_without_flows_builds_todays_sweep(tmp_path: Path) -> None:
    """The content hashes a plan's store keys its episodes by, as emcsim made them before
    the flow axis (main at ae498eb: the plan sweep, its cells, the rich reference's sweep
    and scenario), for K = 2 and for a K axis [1, 2]; and such a store resumes without a
    new episode."""
    (tmp_path / "p.toml").write_text(BEFORE)
    sc = load_scenario(tmp_path / "p.toml")
    before = {None: ("557f9786332a44df", ["6d858232c67b59a4", "addd5ff2dacffc70"]),
              (1, 2): ("46a702008b6e435b", ["f1d9eb608f222836", "0e29559beeacbbaa",
                                            "6d858232c67b59a4", "addd5ff2dacffc70"])}
    for agents, (sweep, cells) in before.items():
        g = prepare_plan(sc, relative_gain=0.5, max_pof=0.95, max_cost=None, replications=2,
                         max_replications=2, agents=None if agents is None else
                         list(agents)).grid
        assert g.sweep.content_hash == sweep
        assert [g.scenario(0, j, i).content_hash for j in range(len(g.loads))
                for i in range(2)] == cells
        assert g.rich_sweep(1000).content_hash == "6849bf134b71b70c"
        assert g.rich_scenario(0, 1000).content_hash == "61ae850cda367f23"
    db = tmp_path / "p.db"
    argv = ["plan", str(tmp_path / "p.toml"), "--relative-cost", "2", "--max-pof", "0.95",
            "--max-replications", "2", "--store", str(db), "--quiet", "--json"]
    assert main(argv) == 0

    def stored() -> list:
        with sqlite3.connect(db) as con:
            return con.execute("SELECT * FROM episodes ORDER BY scenario_hash, cell, "
                               "replication, controller").fetchall()

    first = stored()
    assert len(first) == 12  # 2 N x 2 seeds of E-MPC and 4 x 2 seeds of MPC
    assert main(argv) == 0
    assert stored() == first


def test_dry_run_with_flows_measures_each_flow_and_stores_nothing(tmp_path: Path,
                                                                  capsys) -> None:
    toml = tmp_path / "f.toml"
    toml.write_text("name = 'f'\n[mpc]\nmax_ticks = 30\n[traffic]\nflow_per_min = 30.0\n"
                    "duration_s = 4.0\n")
    db = tmp_path / "plan.db"
    argv = ["plan", str(toml), "--relative-cost", "0.9", "--servers", "2,6", "--flows",
            "30,60", "--replications", "2", "--max-replications", "4", "--store", str(db),
            "--quiet", "--dry-run", "--json"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert not db.exists()
    assert doc["cells"] == 4
    # E-MPC: 2 flows x 2 N x 4; standard MPC: 4 x 4 per flow
    assert doc["worst_case_episodes"] == 2 * 2 * 4 + 2 * 4 * 4
    assert [w["world"] for w in doc["worlds"]] == ["map 160, 30 cars/min",
                                                   "map 160, 60 cars/min"]
    assert all(set(w["episode_s"]) == {"empc", "mpc"} for w in doc["worlds"])


def test_a_real_flow_plan_stores_each_flows_cars(tmp_path: Path, capsys) -> None:
    """Map 160, 30 ticks: 2 cars at 30 cars/min and 4 at 60 during 4 s; the store's
    episodes are of the flow's cells, and both controllers drive every car."""
    from emcsim import load_results

    toml = tmp_path / "f.toml"
    toml.write_text("name = 'f'\n[mpc]\nmax_ticks = 30\n[network]\nrequest_model = 'mm1'\n"
                    "load_mu = 500.0\ncapacities = [5, 10]\nlatency = 1\n[traffic]\n"
                    "flow_per_min = 30.0\nduration_s = 4.0\n")
    db = tmp_path / "plan.db"
    argv = ["plan", str(toml), "--relative-cost", "2", "--max-pof", "0.99", "--servers",
            "2,6", "--flows", "30,60", "--replications", "2", "--max-replications", "2",
            "--store", str(db), "--quiet", "--json", "--report", str(tmp_path / "r.md")]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [(ld["label"], ld["load"]["flow_per_min"]) for ld in doc["loads"]] == [
        ("30 cars/min", 30.0), ("60 cars/min", 60.0)]
    assert doc["sla"]["fleet_metric"] == "mean"
    df = load_results(db)
    cars = df.groupby(["traffic.flow_per_min", "controller"])["fleet.cars"].unique()
    assert {k: list(v) for k, v in cars.items()} == {
        (30.0, "empc"): [2], (30.0, "mpc"): [2], (60.0, "empc"): [4], (60.0, "mpc"): [4]}
    assert "## Evidence" in (tmp_path / "r.md").read_text()
    assert "60 cars/min" in (tmp_path / "r.md").read_text()
