"""Tidy, self-describing results (issue 11).

``docs/results-columns.md`` is the generator's output and names every column that
``load_results`` and ``emcsim export`` (CSV and Parquet) give for real sweeps; one column per
quantity (no ``map_id`` beside ``world.map_id``); list axes are values (tuples; JSON arrays
in CSV); ``export --sweep NAME|HASH`` picks one sweep of a store (an unknown one is one
line and exit 2); the sweep's throughput counts only the episodes it simulated.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path
from types import SimpleNamespace

import pytest

from emcsim import load_results
from emcsim.cli import main
from emcsim.config import load_scenario
from emcsim.experiments.columns import results_columns_page
from emcsim.experiments.paired import PairedCell, paired_table
from emcsim.experiments.results import FLEET_COLUMNS
from emcsim.experiments.store import ResultStore
from emcsim.experiments.sweep import run_sweep

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "results-columns.md"

#: 2 cells that differ only in the network x 3 replications x 2 controllers = 12 rows, of
#: which standard MPC is simulated once per replication: 6 + 3 = 9 simulated, 3 copied.
CAPACITY = """name = "tiny-cap"
[mpc]
max_ticks = 20
[network]
n_servers = 1
latency = 0
[sweep]
replications = 3
[sweep.axes]
"network.capacities" = [[0], [10]]
"""
#: 2 maps x 2 latency settings x 1 replication x 2 controllers = 8 rows.
LATENCY = """name = "tiny-lat"
[mpc]
max_ticks = 15
[network]
n_servers = 2
[sweep]
replications = 1
[sweep.axes]
"world.map_id" = [160, 878]
"network.latency" = [1, 2]
"""


def _page_columns() -> set[str]:
    return set(re.findall(r"^\| `([^`]+)` \|", PAGE.read_text(), re.M))


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    tmp = tmp_path_factory.mktemp("columns")
    summaries = {}
    for name, text in (("cap", CAPACITY), ("lat", LATENCY)):
        (tmp / f"{name}.toml").write_text(text)
        summaries[name] = run_sweep(tmp / f"{name}.toml", tmp / "s.db", workers=0,
                                    progress=False)
    return tmp / "s.db", summaries


def test_the_page_is_the_generators_output() -> None:
    assert PAGE.read_text() == results_columns_page(), (
        "docs/results-columns.md is stale: run  python -m emcsim.experiments.columns > "
        "docs/results-columns.md")


def test_the_page_names_every_exported_column(store, tmp_path: Path, capsys) -> None:
    path, _ = store
    documented = _page_columns()
    df = load_results(path)
    assert len(df) == 12 + 8
    assert df.columns.is_unique and "map_id" not in df.columns and "scenario_hash" \
        not in df.columns
    assert set(df.columns) <= documented, set(df.columns) - documented
    assert {"network.capacities", "network.latency", "world.map_id", "cost_to_go",
            "rtt_mean_s", "cell_hash"} <= set(df.columns)
    for fmt in ("csv", "parquet"):
        out = tmp_path / f"r.{fmt}"
        assert main(["export", str(path), "-o", str(out)]) == 0
        if fmt == "csv":
            with out.open() as f:
                header = next(csv.reader(f))
        else:
            import pyarrow.parquet as pq

            header = pq.read_schema(out).names
        assert set(header) == set(df.columns) and len(header) == len(set(header))
    capsys.readouterr()


def test_every_record_field_and_scenario_field_is_documented(store) -> None:
    """Read what a real episode record holds, and every field of a scenario file."""
    path, _ = store
    with ResultStore(path, create=False) as s:
        record = s.records()[0]["record"]
    documented = _page_columns()
    # the record's own fields, less those the keys give (scenario_hash is cell_hash), the
    # fleet's under their column names (fleet_cars is fleet.cars), lengths in metres
    from emcsim.experiments.results import RECORD_METRES

    named = {FLEET_COLUMNS.get(k, RECORD_METRES.get(k, k)) for k in record}
    assert "fleet.cars" in named and "path_length_m" in named
    assert named - {"scenario_hash", "map_id", "seed", "controller"} <= documented
    cars = load_results(path, level="car")
    assert len(cars) == len(load_results(path)) and set(cars["car"]) == {0}
    assert set(cars.columns) <= documented
    assert {"seed", "controller", "cell_hash", "world.map_id"} <= documented
    sc = load_scenario(path.parent / "cap.toml").to_dict()
    fields = {f"{sec}.{k}" for sec, body in sc.items() if isinstance(body, dict)
              and sec != "sweep" for k in body} - {"prior.cache_dir"}
    assert fields <= documented, fields - documented


def test_the_record_columns_carry_units() -> None:
    rows = dict(re.findall(r"^\| `([^`]+)` \| ([^|]+) \|", PAGE.read_text(), re.M))
    assert rows["ticks"].strip() == "ticks" and rows["rtt_p99_s"].strip() == "s"
    assert rows["path_length_m"].strip() == rows["min_clearance_m"].strip() == "m"
    assert "path_length" not in rows and "min_clearance" not in rows
    assert rows["mpc.replan_period_s"].strip() == "s"
    assert rows["network.load_lambda"].strip() == "1/s"


def test_list_axes_are_values(store, tmp_path: Path, capsys) -> None:
    path, summaries = store
    df = load_results(path, summaries["cap"].scenario_hash)
    assert sorted(set(df["network.capacities"])) == [(0,), (10,)]
    assert df.groupby("network.capacities").size().to_dict() == {(0,): 6, (10,): 6}
    out = tmp_path / "cap.csv"
    assert main(["export", str(path), "--sweep", "tiny-cap", "-o", str(out)]) == 0
    capsys.readouterr()
    with out.open() as f:
        values = {row["network.capacities"] for row in csv.DictReader(f)}
    assert values == {"[0]", "[10]"} and {tuple(json.loads(v)) for v in values} == {(0,), (10,)}


# -- export --sweep ---------------------------------------------------------------------------
def _rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def test_export_sweep_by_name_hash_or_prefix(store, tmp_path: Path, capsys) -> None:
    path, summaries = store
    h = summaries["lat"].scenario_hash
    got = {}
    for key in ("tiny-lat", h, h[:6]):
        out = tmp_path / f"{key}.csv"
        assert main(["export", str(path), "--sweep", key, "-o", str(out)]) == 0
        got[key] = out.read_bytes()
        rows = _rows(out)
        assert len(rows) == 8 and {r["sweep_hash"] for r in rows} == {h}
        assert {r["world.map_id"] for r in rows} == {"160", "878"}
    assert len(set(got.values())) == 1
    assert main(["export", str(path), "-o", str(tmp_path / "all.csv")]) == 0
    assert len(_rows(tmp_path / "all.csv")) == 20
    assert capsys.readouterr().err == ""


def test_an_unknown_sweep_is_refused_in_one_line(store, tmp_path: Path, capsys) -> None:
    path, summaries = store
    out = tmp_path / "x.csv"
    assert main(["export", str(path), "--sweep", "nosuch", "-o", str(out)]) == 2
    _, err = capsys.readouterr()
    (line,) = err.splitlines()
    assert line.startswith("emcsim: error: --sweep: 'nosuch' is neither the name nor the "
                           "hash of a stored sweep; allowed: one of ")
    for s in summaries.values():
        assert s.scenario_hash in line
    assert "tiny-cap" in line and "tiny-lat" in line and not out.exists()


def test_a_name_of_several_sweeps_takes_the_latest_with_a_note(tmp_path: Path,
                                                               capsys) -> None:
    db = tmp_path / "two.db"
    hashes = []
    for ticks in (10, 12):
        toml = tmp_path / f"t{ticks}.toml"
        toml.write_text(f'name = "same"\n[mpc]\nmax_ticks = {ticks}\n[network]\n'
                        'n_servers = 0\n')
        hashes.append(run_sweep(toml, db, workers=0, progress=False).scenario_hash)
    out = tmp_path / "same.csv"
    assert main(["export", str(db), "--sweep", "same", "-o", str(out)]) == 0
    _, err = capsys.readouterr()
    assert err.splitlines() == [f"emcsim: note: --sweep: 'same' names 2 sweeps; the latest, "
                                f"{hashes[1]}, is used (others: {hashes[0]})"]
    assert {r["sweep_hash"] for r in _rows(out)} == {hashes[1]}
    assert {r["ticks"] for r in _rows(out)} == {"12"}


# -- throughput ---------------------------------------------------------------------------------
def test_throughput_counts_only_simulated_episodes(store, tmp_path: Path, capsys) -> None:
    _, summaries = store
    s = summaries["cap"]
    assert (s.total, s.ran, s.simulated, s.copied) == (12, 12, 9, 3)
    assert s.episodes_per_s == pytest.approx(9 / s.elapsed_s, rel=1e-12)
    lat = summaries["lat"]  # 4 cells, 2 maps: MPC simulated once per map
    assert (lat.ran, lat.simulated, lat.copied) == (8, 6, 2)
    toml = tmp_path / "cap.toml"
    toml.write_text(CAPACITY)
    assert main(["sweep", str(toml), "--store", str(tmp_path / "t.db"), "--workers", "0",
                 "-q"]) == 0
    line = capsys.readouterr().out.strip()
    assert "12 stored now (9 simulated, 3 copied from MPC-equivalent cells; " in line
    rate = float(re.search(r"; ([0-9.]+) simulated/s\)", line).group(1))
    assert rate > 0
    assert main(["sweep", str(toml), "--store", str(tmp_path / "t.db"), "--workers", "0",
                 "-q", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert (doc["already_stored"], doc["stored"], doc["simulated"], doc["copied"]) == \
        (12, 0, 0, 0)


# -- a reduction of exactly zero ------------------------------------------------------------------
def _episodes(costs: list[float]) -> list[SimpleNamespace]:
    return [SimpleNamespace(valid=True, cost_to_go=c) for c in costs]


def test_a_reduction_of_exactly_zero_prints_without_a_sign() -> None:
    same = PairedCell("c=10", {}, {"mpc": _episodes([100.0, 200.0, 300.0]),
                                   "empc": _episodes([100.0, 200.0, 300.0])})
    cheaper = PairedCell("c=40", {}, {"mpc": _episodes([100.0, 200.0, 300.0]),
                                      "empc": _episodes([90.0, 180.0, 270.0])})
    assert same.reduction() == 0.0 and str(same.reduction()) == "0.0"
    assert cheaper.reduction() == pytest.approx(0.1, rel=1e-12)
    table = paired_table([same, cheaper]).splitlines()
    assert table[1].rstrip().endswith(" 0.0%") and "-0.0%" not in table[1]
    assert table[2].rstrip().endswith(" 10.0%")
