"""Results the ecosystem reads (issue 22): one sweep as an xarray Dataset and as NetCDF,
``to_frame()`` on PairedCell, PlanResult and a sweep's summary, the top-level API typed,
and the lengths of a results table in metres under names that say so."""

from __future__ import annotations

import inspect
import json
import math
import shutil
import sqlite3
import typing
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import emcsim
from emcsim import load_results
from emcsim.cli import main
from emcsim.experiments.results import RECORD_METRES
from emcsim.sim.result import RECORD_FIELDS

TINY = ('name = "tiny_grid"\n[mpc]\nmax_ticks = 15\n[network]\nn_servers = 1\n'
        '[sweep]\nreplications = 2\n[sweep.axes]\n"network.capacities" = [[10], [20]]\n'
        '"network.load_lambda,network.load_mu" = [[0, 1], [10, 100], [50, 300]]\n')


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("dataset")
    (tmp / "tiny.toml").write_text(TINY)
    assert main(["sweep", str(tmp / "tiny.toml"), "--store", str(tmp / "s.db"), "--workers",
                 "0", "-q"]) == 0
    return tmp / "s.db"


def test_the_dataset_is_the_grid_of_the_table(store) -> None:
    ds = load_results(store, as_="xarray")
    df = load_results(store)
    assert dict(ds.sizes) == {"network.capacities": 2,
                              "network.load_lambda,network.load_mu": 3,
                              "replication": 2, "controller": 2}
    assert list(ds["network.capacities"].values) == ["[10]", "[20]"]
    assert list(ds["network.load_lambda"].values) == [0, 10, 50]
    assert list(ds["seed"].values) == [0, 1]
    # every episode of the table sits where its values (not its cell index) put it
    for row in df.itertuples(index=False):
        r = row._asdict()
        d = dict(zip(df.columns, row, strict=True))
        at = ds.sel({"network.capacities": json.dumps(list(d["network.capacities"])),
                     "replication": r["replication"], "controller": r["controller"]})
        at = at.isel({"network.load_lambda,network.load_mu":
                      list(ds["network.load_lambda"].values).index(d["network.load_lambda"])})
        assert at["cost_to_go"].item() == d["cost_to_go"]
        assert at["reason"].item() == d["reason"] and bool(at["valid"]) == d["valid"]
        assert at["cell_hash"].item() == d["cell_hash"] and at["cell"].item() == d["cell"]
    assert ds.attrs["scenario"] == "tiny_grid" and "[sweep.axes]" in ds.attrs["scenario_toml"]


def test_units_are_attributes(store) -> None:
    ds = load_results(store, as_="xarray")
    assert ds["rtt_mean_s"].attrs["units"] == "s"
    assert ds["path_length_m"].attrs["units"] == "m"
    assert ds["network.load_lambda"].attrs["units"] == "1/s"
    assert "units" not in ds["cost_to_go"].attrs and ds["cost_to_go"].attrs["long_name"]
    assert "units" not in ds["valid"].attrs


def test_export_netcdf_reads_back_identical(store, tmp_path, capsys) -> None:
    out = tmp_path / "out" / "results.nc"
    assert main(["export", str(store), "-o", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "netcdf" and doc["dims"]["replication"] == 2
    back = xr.open_dataset(out, engine="h5netcdf").load()
    xr.testing.assert_identical(back, load_results(store, as_="xarray"))
    assert main(["export", str(store), "-o", str(tmp_path / "r.data"), "--format",
                 "netcdf"]) == 0


def test_a_missing_episode_is_nan_and_two_sweeps_need_a_choice(store, tmp_path,
                                                              capsys) -> None:
    part = tmp_path / "part.db"
    shutil.copy(store, part)
    with sqlite3.connect(part) as con:
        con.execute("DELETE FROM episodes WHERE cell = 4 AND replication = 1 AND "
                    "controller = 'empc'")
    ds = load_results(part, as_="xarray")
    cell = ds["cell"].values
    i, j = np.argwhere(cell == 4)[0]
    gone = ds.isel({"network.capacities": i, "network.load_lambda,network.load_mu": j,
                    "replication": 1}).sel(controller="empc")
    assert math.isnan(gone["cost_to_go"].item()) and math.isnan(gone["valid"].item())
    assert gone["reason"].item() == ""
    assert int(np.isnan(ds["cost_to_go"].values).sum()) == 1
    other = tmp_path / "other.toml"
    other.write_text(TINY.replace("tiny_grid", "tiny_other").replace("[[10], [20]]", "[[30]]"))
    assert main(["sweep", str(other), "--store", str(part), "--workers", "0", "-q"]) == 0
    assert main(["export", str(part), "-o", str(tmp_path / "x.nc")]) == 2
    line = capsys.readouterr().err.strip()
    assert line.startswith("emcsim: error: --sweep:") and "tiny_other" in line
    assert main(["export", str(part), "--sweep", "tiny_other", "-o",
                 str(tmp_path / "x.nc")]) == 0
    assert dict(xr.open_dataset(tmp_path / "x.nc", engine="h5netcdf").sizes)[
        "network.capacities"] == 1


def test_a_zipped_sweep_has_one_cell_dimension(tmp_path) -> None:
    toml = tmp_path / "zip.toml"
    toml.write_text('name = "z"\n[mpc]\nmax_ticks = 10\n[network]\nn_servers = 1\n[sweep]\n'
                    'mode = "zip"\nreplications = 1\ncontrollers = ["mpc"]\n[sweep.axes]\n'
                    '"world.map_id" = [160, 878]\n"mpc.c" = [10, 20]\n')
    emcsim.run_sweep(toml, tmp_path / "z.db", workers=0, progress=False)
    ds = load_results(tmp_path / "z.db", as_="xarray")
    assert dict(ds.sizes) == {"cell": 2, "replication": 1, "controller": 1}
    assert list(ds["world.map_id"].values) == [160, 878] and list(ds["mpc.c"].values) == [10, 20]


def test_lengths_in_a_table_are_in_metres_and_say_so(store) -> None:
    """No column of a results table is a map-unit length under a bare name: the record's
    lengths come as metres (``_m``), scenario fields in their declared unit."""
    df = load_results(store)
    from emcsim.experiments.frame import episodes_frame
    from emcsim.experiments.store import ResultStore

    with ResultStore(store, create=False) as s:
        rec = s.records()[0]["record"]
    map_unit_fields = {k for k, (unit, _) in RECORD_FIELDS.items() if unit == "map units"}
    assert map_unit_fields == set(RECORD_METRES)
    assert not map_unit_fields & set(df.columns)
    first = episodes_frame(store).iloc[0]
    assert first["path_length_m"] == pytest.approx(rec["path_length"] * 10, rel=1e-12)
    assert first["min_clearance_m"] == pytest.approx(rec["min_clearance"] * 10, rel=1e-12)


def test_to_frame_of_a_paired_run_a_plan_and_a_sweep(store) -> None:
    sc = emcsim.Scenario().with_overrides({"mpc.max_ticks": 15, "network.n_servers": 1})
    (cell,) = emcsim.run_paired(sc, range(2))
    f = cell.to_frame()
    assert len(f) == 4 and list(f["controller"]) == ["mpc", "mpc", "empc", "empc"]
    assert list(f["seed"]) == [0, 1, 0, 1]
    assert list(f["cost_to_go"]) == [r.cost_to_go for c in ("mpc", "empc")
                                     for r in cell.results[c]]
    assert "path_length_m" in f and "path_length" not in f
    summary = emcsim.run_sweep(store.parent / "tiny.toml", store, workers=0, progress=False)
    pd.testing.assert_frame_equal(summary.to_frame(), load_results(store, summary.scenario_hash))
    assert summary.to_dataset().sizes["replication"] == 2

    from collections import namedtuple

    ep = namedtuple("Ep", "valid cost_to_go")

    def ev(requests):
        return [[ep(True, 400 + 8000 / rq.scenario.network.n_servers) for _ in
                 range(rq.replications)] for rq in requests]

    plan = emcsim.plan_capacity(emcsim.Scenario(), max_cost=900, max_pof=None,
                                n_values=[5, 10, 20, 40], loads=[(10, 100), (50, 300)],
                                replications=4, evaluate=ev)
    pf = plan.to_frame()
    assert len(pf) == plan.evaluations and set(pf["decision"]) <= {"feasible", "infeasible",
                                                                  "undecided"}
    for ld in plan.loads:
        rows = pf[(pf["lambda"] == ld.load.lam) & (pf["mu"] == ld.load.mu)]
        assert set(rows["answer"].dropna()) <= {ld.answer}
        assert rows["is_answer"].sum() == (ld.answer is not None)
        assert sorted(rows["n_servers"]) == sorted(c.n_servers for c in ld.cells)


def test_the_public_api_is_at_the_top_and_typed() -> None:
    """run_sweep and plan_capacity at the top level; no function of the public API takes
    or returns ``Any``."""
    assert {"run_sweep", "plan_capacity", "load_results", "PlanResult",
            "SweepSummary"} <= set(emcsim.__all__)
    ns = {"pd": pd, "xr": xr, "np": np}

    def has_any(tp) -> bool:
        return tp is typing.Any or any(has_any(a) for a in typing.get_args(tp))

    checked = 0
    for name in emcsim.__all__:
        obj = getattr(emcsim, name)
        if not inspect.isfunction(obj):
            continue
        hints = typing.get_type_hints(obj, globalns={**obj.__globals__, **ns})
        assert set(inspect.signature(obj).parameters) <= set(hints), name  # all annotated
        assert "return" in hints, name
        assert not [k for k, t in hints.items() if has_any(t)], name
        checked += 1
    assert checked >= 8
    assert "empc" in emcsim.run_episode.__doc__
