"""The data dictionary of exported results (``docs/results-columns.md``), from the schemas.

Every column of :func:`emcsim.load_results` (and so of ``emcsim export``) is one of: a key
column (:data:`emcsim.experiments.results.KEY_COLUMNS`), a scenario field that a sweep varies
(named by its dotted key; every field of every section is listed, with the meaning and
unit its :func:`~emcsim.validation.spec` declares), or a field of the episode record
(:data:`emcsim.sim.result.RECORD_FIELDS`). ``python -m emcsim.experiments.columns >
docs/results-columns.md`` writes the page; ``tests/test_results_columns.py`` checks that the
page is this module's output and that it names every column of a real export.
"""

from __future__ import annotations

import dataclasses
import re
from typing import NamedTuple

from emcsim.config import Scenario
from emcsim.experiments.frame import FLEET_COLUMNS, KEY_COLUMNS, RECORD_METRES, RECORD_RENAMED
from emcsim.sim.result import CAR_FIELDS, RECORD_FIELDS

__all__ = ["Column", "results_columns", "results_columns_page"]


class Column(NamedTuple):
    """One column: its name, unit (``-`` for none) and meaning."""

    name: str
    unit: str
    meaning: str


_KEYS = {
    "sweep_hash": ("-", "content hash of the sweep's base scenario (its [sweep] table "
                        "included, the name excluded): which sweep the episode belongs to"),
    "cell": ("-", "index of the cell in the sweep's grid (0 without a sweep)"),
    "replication": ("-", "replication index r; the seed is the scenario's seed + r"),
    "controller": ("-", "'mpc' (standard MPC) or 'empc' (edge-assisted MPC)"),
    "seed": ("-", "replication seed: the same in every cell and for both controllers "
                  "(common random numbers)"),
    "cell_hash": ("-", "content hash of the cell scenario (the record's scenario_hash)"),
}

#: Units written at the end of a field's doc (``"T, s"``, ``"smallest side, map units"``).
_UNIT = re.compile(r",\s*(s|rad|1/s|map units(?: per second)?|metres)\s*$")


#: The unit of a field declared as a length or a speed (``spec(dim=...)``): the scenario's
#: length unit, as the scenario declares it.
_DIM_UNITS = {"length": "map units or m", "speed": "map units/s or m/s"}


def _field_unit(name: str, doc: str, dim: str | None) -> tuple[str, str]:
    """(unit, meaning) of a scenario field from its name, declared doc line and dimension
    (a name ending in ``_s`` is in seconds, ``_m`` in metres)."""
    m = _UNIT.search(doc)
    meaning = doc[: m.start()].strip() if m else doc
    if dim in _DIM_UNITS:
        return _DIM_UNITS[dim], meaning
    if m:
        return m.group(1), meaning
    for suffix, unit in (("_s", "s"), ("_m", "metres")):
        if name.endswith(suffix):
            return unit, doc
    return "-", doc


def _scenario_columns() -> list[Column]:
    out = [Column("world.map_id", "-", "map seed (for every episode, whether the map is "
                                       "a sweep axis or not)")]
    for sec in dataclasses.fields(Scenario):
        if sec.default_factory is dataclasses.MISSING:  # name, version, seed, sweep
            continue
        section = sec.default_factory()
        for f in dataclasses.fields(section):
            name = f"{sec.name}.{f.name}"
            if name == "world.map_id" or name == "prior.cache_dir":  # listed / not an axis
                continue
            unit, meaning = _field_unit(f.name, str(f.metadata.get("doc", "")),
                                        f.metadata.get("dim"))
            if isinstance(f.default, tuple):
                meaning += " (a list: a tuple in load_results, a JSON array in CSV)"
            out.append(Column(name, unit, meaning))
    return out


def _metres_column(name: str, unit_meaning: tuple[str, str]) -> Column:
    """A record field's column: a length (map units in the record) in metres, named so
    (:data:`~emcsim.experiments.frame.RECORD_METRES`)."""
    if name in RECORD_METRES:
        meaning = unit_meaning[1].replace(" (1 map unit = 10 m)", "")
        return Column(RECORD_METRES[name], "m", meaning + ", in metres")
    return Column(name, *unit_meaning)


def results_columns() -> dict[str, list[Column]]:
    """Every column an export may have, by group: ``key``, ``scenario``, ``record``,
    ``fleet`` (the episode rows), and ``car`` (the rows of ``level="car"``)."""
    keys = [Column(k, *_KEYS[k]) for k in KEY_COLUMNS]
    record = [_metres_column(k, RECORD_FIELDS[k]) for k in RECORD_FIELDS
              if k not in RECORD_RENAMED and k not in FLEET_COLUMNS]
    fleet = [Column(name, *RECORD_FIELDS[k]) for k, name in FLEET_COLUMNS.items()]
    car = [_metres_column(k, CAR_FIELDS[k]) for k in CAR_FIELDS]
    return {"key": keys, "scenario": _scenario_columns(), "record": record, "fleet": fleet,
            "car": car}


def _table(cols: list[Column]) -> list[str]:
    rows = ["| column | unit | meaning |", "|---|---|---|"]
    rows += [f"| `{c.name}` | {c.unit} | {c.meaning} |" for c in cols]
    return rows


def results_columns_page() -> str:
    """The Markdown page ``docs/results-columns.md``."""
    groups = results_columns()
    out = [
        "# Result columns: the data dictionary",
        "",
        "Generated from the schemas by `python -m emcsim.experiments.columns` (the tests "
        "check that this page is its output and that it names every column of an export).",
        "",
        "`emcsim export STORE -o results.csv` (or `.parquet`) and "
        "`emcsim.load_results(STORE)` give one row per episode and one column per quantity. "
        "A scenario field's column is in the scenario's declared unit (map units, 1 map unit "
        "= 10 m, or metres); the episode's lengths are in metres and say so in their names "
        "(`path_length_m`, `min_clearance_m`; the record keeps them in map units), times "
        "are in seconds, a tick is one replan period "
        "`mpc.replan_period_s` (10 ms by default), and `cost_to_go` is dimensionless. Missing "
        "values are empty in CSV and NaN in pandas (`rtt_*_s` of an episode without replies, "
        "a scenario field that only some of the exported sweeps vary).",
        "",
        "List values (`network.capacities = [5, 10]`) are tuples in `load_results` (so "
        "`groupby` works on them), list columns in Parquet, and JSON arrays in CSV "
        "(`[5, 10]`; read them back with `json.loads`).",
        "",
        "`emcsim export STORE --sweep NAME -o results.nc` (and `load_results(STORE, HASH, "
        "as_=\"xarray\")`) give one sweep as NetCDF / an `xarray.Dataset`: one dimension per "
        "swept axis (named by its key; a zipped sweep has one dimension `cell`), then "
        "`replication` and `controller`; every record column below is a variable over them "
        "(NaN, or \"\" for text, where an episode is not stored), `cell`, `cell_hash` and "
        "`seed` are coordinates, and each variable's `units` and `long_name` attributes are "
        "this page's unit and meaning (no `units` where the unit is `-`).",
        "",
        "## Keys: which episode",
        "",
        *_table(groups["key"]),
        "",
        "## Scenario fields: the sweep's axes",
        "",
        "An export has a column for each field that its sweeps vary, named by the dotted key, "
        "and always `world.map_id`. Any of these may appear. A column holds the value as the "
        "scenario declares it: lengths and speeds in map units, or in metres (m/s) for a "
        "scenario with `world.length_unit = \"m\"`.",
        "",
        *_table(groups["scenario"]),
        "",
        "## The episode record",
        "",
        "Every field of `emcsim.EpisodeResult.record()` except those the keys already give "
        "(`scenario_hash` is `cell_hash`; `seed`, `controller`) and `map_id` (the column "
        "`world.map_id`); `path_length` and `min_clearance` (map units in the record) are "
        "`path_length_m` and `min_clearance_m`, in metres. Network counters are 0, and "
        "`rtt_*_s` NaN, for standard MPC.",
        "",
        *_table(groups["record"]),
        "",
        "## The fleet",
        "",
        "Every car that drove in the episode (the fields above are car 0's, the tagged car). "
        "Costs are over the cars that reached their destination: a failed car's cost-to-go "
        "stops where it failed. A record stored before fleets existed is its one car.",
        "",
        *_table(groups["fleet"]),
        "",
        "## Cars: `level=\"car\"`",
        "",
        "`emcsim export STORE --level car -o cars.csv` and `emcsim.load_results(STORE, "
        "level=\"car\")` give one row per car and episode: the key columns above and `car`, "
        "the sweep's scenario fields and `world.map_id`, then these. An episode of a store "
        "written before cars were stored gives one row, its car 0 (origin, destination and "
        "entry NaN).",
        "",
        *_table(groups["car"]),
    ]
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    print(results_columns_page(), end="")
