"""Every car's record (issue 19): per-car results on the episode, the store's ``cars``
table, ``load_results(level="car")``, and fleet columns that agree with the cars."""

from __future__ import annotations

import dataclasses
import json
import math
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from emcsim import Scenario, load_results, run_episode
from emcsim.config import SweepConfig
from emcsim.experiments.results import FLEET_COLUMNS
from emcsim.experiments.store import ResultStore
from emcsim.experiments.sweep import run_sweep
from emcsim.sim.result import CarResult, fleet_defaults, fleet_summary

FLEET = Scenario().with_overrides({
    "network.agents": 3, "network.agent_stagger_s": 0.5, "mpc.max_ticks": 120,
    "network.n_servers": 4, "network.latency": 1, "network.capacities": [10, 40]})


def _car(k: int, valid: bool, cost: float, ticks: int = 10, edge: int = 0) -> CarResult:
    return CarResult(k, "", 0.0, 0.0, 1.0, 1.0, 0.5 * k, valid,
                     "reached" if valid else "collision", ticks, cost, 1.0, 0, 0.02, 0, edge)


def test_fleet_summary_is_over_the_cars_that_reached() -> None:
    cars = [_car(0, True, 100.0, 10, 50), _car(1, False, 10.0, 5, 5),
            _car(2, True, 300.0, 20, 0), _car(3, True, 200.0, 10, 10)]
    f = fleet_summary(cars)
    assert f["fleet_cars"] == 4 and f["fleet_failed"] == 1 and f["fleet_pof"] == 0.25
    assert f["fleet_cost_mean"] == pytest.approx(200.0)
    assert f["fleet_cost_worst"] == 300.0
    # numpy's linear quantile of [100, 200, 300] at 0.95: 200 + 0.9 * 100
    assert f["fleet_cost_p95"] == pytest.approx(290.0)
    assert f["fleet_edge_samples_per_tick"] == pytest.approx((5.0 + 1.0 + 0.0 + 1.0) / 4)
    none = fleet_summary([_car(0, False, 5.0)])
    assert none["fleet_pof"] == 1.0 and math.isnan(none["fleet_cost_mean"])


def test_a_record_from_before_fleets_is_its_one_car() -> None:
    rec = {"valid": True, "cost_to_go": 812.5, "ticks": 400, "edge_samples": 1000}
    f = fleet_defaults(rec)
    assert (f["fleet_cars"], f["fleet_failed"], f["fleet_pof"]) == (1, 0, 0.0)
    assert f["fleet_cost_mean"] == f["fleet_cost_worst"] == 812.5
    assert f["fleet_edge_samples_per_tick"] == 2.5
    assert fleet_defaults({**rec, "fleet_cars": 7})["fleet_cars"] == 7


@pytest.mark.parametrize("controller", ["mpc", "empc"])
def test_every_car_has_its_record_and_car_0_is_the_episode(controller: str) -> None:
    r = run_episode(FLEET, 4, controller=controller)
    assert [c.car for c in r.cars] == [0, 1, 2] and r.fleet_cars == 3
    assert [c.entry_s for c in r.cars] == [0.0, 0.5, 1.0]
    c0 = r.cars[0]
    assert (c0.valid, c0.reason, c0.ticks, c0.cost_to_go, c0.path_length) == \
        (r.valid, r.reason, r.ticks, r.cost_to_go, r.path_length)
    assert c0.edge_samples == r.edge_samples and c0.replies_in_time == r.replies_in_time
    assert {k: v for k, v in r.record().items() if k.startswith("fleet_")} == \
        pytest.approx(fleet_summary(r.cars), nan_ok=True)
    if controller == "empc":
        assert all(c.edge_samples > 0 for c in r.cars)
    else:  # each MPC car alone on its own local samples: car k's is car 0's of stream k
        assert all(c.edge_samples == 0 for c in r.cars)
        assert len({c.cost_to_go for c in r.cars}) == 3


def test_one_car_is_the_paper_s_single_car() -> None:
    sc = Scenario().with_overrides({"mpc.max_ticks": 150})
    for controller in ("mpc", "empc"):
        r = run_episode(sc, 2, controller=controller)
        assert r.fleet_cars == 1 and len(r.cars) == 1
        assert r.fleet_pof == float(not r.valid)
        assert r.fleet_edge_samples_per_tick == pytest.approx(r.edge_samples / r.ticks)


@pytest.fixture(scope="module")
def fleet_store(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("fleet") / "s.db"
    sc = dataclasses.replace(FLEET, name="fleet-rows", sweep=SweepConfig(
        axes=(("network.n_servers", (1, 4)),), replications=2))
    run_sweep(sc, path, workers=0, progress=False)
    return path


def test_car_rows_agree_with_the_fleet_columns_of_their_episode(fleet_store: Path) -> None:
    eps = load_results(fleet_store)
    cars = load_results(fleet_store, level="car")
    assert len(cars) == 3 * len(eps) and set(FLEET_COLUMNS.values()) <= set(eps.columns)
    key = ["cell", "replication", "controller"]
    for k, g in cars.groupby(key):
        ep = eps.set_index(key).loc[k]
        ok = g[g["valid"].astype(bool)]
        assert ep["fleet.cars"] == len(g)
        assert ep["fleet.failed"] == (~g["valid"].astype(bool)).sum()
        assert ep["fleet.pof"] == pytest.approx((~g["valid"].astype(bool)).mean())
        if len(ok):
            assert ep["fleet.cost_mean"] == pytest.approx(ok["cost_to_go"].mean())
            assert ep["fleet.cost_worst"] == pytest.approx(ok["cost_to_go"].max())
            assert ep["fleet.cost_p95"] == pytest.approx(
                np.quantile(ok["cost_to_go"].to_numpy(), 0.95))
        else:
            assert math.isnan(ep["fleet.cost_mean"])
        assert ep["fleet.edge_samples_per_tick"] == pytest.approx(
            (g["edge_samples"] / g["ticks"]).mean())
        car0 = g[g["car"] == 0].iloc[0]
        assert car0["cost_to_go"] == ep["cost_to_go"] and car0["ticks"] == ep["ticks"]


def test_copied_mpc_episodes_keep_their_cars(fleet_store: Path) -> None:
    """Cells that differ only in N share standard MPC's episodes; their cars too."""
    cars = load_results(fleet_store, level="car")
    mpc = cars[cars["controller"] == "mpc"].sort_values(["cell", "replication", "car"])
    a = mpc[mpc["cell"] == 0]["cost_to_go"].to_numpy()
    b = mpc[mpc["cell"] == 1]["cost_to_go"].to_numpy()
    assert len(a) == 6 and np.array_equal(a, b)


def test_a_version_1_store_is_read_and_gains_its_cars_table_when_written(
        tmp_path: Path) -> None:
    path = tmp_path / "old.db"
    with ResultStore(path) as st:
        st.conn.execute("DROP TABLE cars")
        st.conn.execute("UPDATE meta SET value = '1' WHERE key = 'schema_version'")
        st.conn.execute(
            "INSERT INTO episodes VALUES ('h', 0, 0, 'mpc', 'c', '{}', 5, '0', 0, 1, "
            "'reached', 400, 800.0, 1.3, 2, 0.02, 4000, 0, 0, ?)",
            (json.dumps({"valid": True, "reason": "reached", "ticks": 400, "cost_to_go": 800.0,
                         "map_id": 160, "edge_samples": 0}),))
    before = path.read_bytes()
    cars = load_results(path, level="car")  # read: nothing changes
    assert path.read_bytes() == before
    assert len(cars) == 1 and cars["car"].iloc[0] == 0 and cars["cost_to_go"].iloc[0] == 800.0
    eps = load_results(path)
    assert eps["fleet.cars"].iloc[0] == 1 and eps["fleet.cost_mean"].iloc[0] == 800.0
    with ResultStore(path) as st:  # opened for writing: the cars table is added
        assert st.has_cars
    con = sqlite3.connect(path)
    assert con.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone() == \
        ("2",)
    assert con.execute("SELECT count(*) FROM episodes").fetchone() == (1,)
    con.close()
