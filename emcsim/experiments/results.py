"""A result store's episodes as a tidy table, and its sweeps by name: :func:`load_results`
(one row per episode, one column per quantity), :func:`export_results` (CSV or Parquet,
written atomically), :func:`csv_frame` and :func:`resolve_sweep`. The store itself is
:mod:`emcsim.experiments.store`.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import Any

from emcsim.atomic import atomic_path, check_output_path
from emcsim.experiments.store import ResultStore, StoreError
from emcsim.sim.result import FLEET_FIELDS, fleet_defaults
from emcsim.suggest import did_you_mean

__all__ = ["CAR_KEY_COLUMNS", "FLEET_COLUMNS", "KEY_COLUMNS", "LEVELS", "RECORD_RENAMED",
           "csv_frame", "export_results", "load_results", "resolve_sweep"]

#: The columns of :func:`load_results` that identify an episode, in order.
KEY_COLUMNS = ("sweep_hash", "cell", "replication", "controller", "seed", "cell_hash")
#: Record fields that :func:`load_results` does not repeat: they are key columns already
#: (``scenario_hash`` is ``cell_hash``) or a scenario field's column (``map_id``).
RECORD_RENAMED = {"scenario_hash": None, "controller": None, "seed": None,
                  "map_id": "world.map_id"}
#: The record's fleet fields as columns: ``fleet_cars`` is ``fleet.cars``, ...
FLEET_COLUMNS = {k: "fleet." + k.removeprefix("fleet_") for k in FLEET_FIELDS}
#: The key columns of a car row (``level="car"``): the episode's, then the car's index.
CAR_KEY_COLUMNS = (*KEY_COLUMNS, "car")
#: The levels of :func:`load_results`.
LEVELS = ("episode", "car")


def _proper(value: Any) -> Any:
    """An axis value as a value: lists as tuples (hashable, so ``groupby`` and ``unique``
    work on them), scalars as they are."""
    if isinstance(value, list | tuple):
        return tuple(_proper(v) for v in value)
    return value


def load_results(path: str | os.PathLike[str], scenario_hash: str | None = None,
                 level: str = "episode") -> Any:
    """The stored episodes (or cars) as a tidy :class:`pandas.DataFrame`.

    ``level="episode"`` (default): one row per episode, one column per quantity
    (``docs/results-columns.md`` gives the unit and meaning of each): the key columns
    :data:`KEY_COLUMNS` (``sweep_hash`` is the base scenario's hash), one column per cell
    override named by its dotted key (``network.n_servers``; a list value such as
    ``network.capacities = [5, 10]`` is the tuple ``(5, 10)``), ``world.map_id`` (every
    episode's map, an axis or not), then every other record field (``valid``,
    ``cost_to_go``, ... of car 0, the tagged car) and the fleet's columns ``fleet.cars``,
    ``fleet.cost_mean``, ... (:data:`FLEET_COLUMNS`; a record stored before fleets is its
    one car).

    ``level="car"``: one row per car and episode: the key columns :data:`CAR_KEY_COLUMNS`,
    the overrides and ``world.map_id``, then the car's fields
    (:data:`emcsim.sim.result.CAR_FIELDS`). An episode stored without cars (a store of
    schema version 1) gives one row, its car 0, from the episode's record (origin,
    destination and entry unknown: NaN).
    """
    import pandas as pd

    if level not in LEVELS:
        raise ValueError(f"level: {level!r} is not allowed; allowed: "
                         + ", ".join(repr(v) for v in LEVELS))
    with ResultStore(path, create=False) as store:
        rows = store.records(scenario_hash)
        cars = store.car_records(scenario_hash) if level == "car" else {}
    out = []
    for r in rows:
        row: dict[str, Any] = {"sweep_hash": r["scenario_hash"],
                               **{k: r[k] for k in KEY_COLUMNS[1:]}}
        row.update((k, _proper(v)) for k, v in r["overrides"].items())
        rec = fleet_defaults(r["record"])
        if level == "car":
            if "world.map_id" not in row:
                row["world.map_id"] = rec.get("map_id")
            key = (r["scenario_hash"], r["cell"], r["replication"], r["controller"])
            for car in cars.get(key) or [_car_zero(rec)]:
                out.append({**row, **car})
            continue
        for k, v in rec.items():
            name = FLEET_COLUMNS.get(k, RECORD_RENAMED.get(k, k))
            if name is not None and name not in row:
                row[name] = v
        out.append(row)
    keys = CAR_KEY_COLUMNS if level == "car" else KEY_COLUMNS
    return pd.DataFrame(out) if out else pd.DataFrame(columns=list(keys))


def _car_zero(rec: dict[str, Any]) -> dict[str, Any]:
    """Car 0 of an episode stored without its cars, from the episode's record."""
    nan = float("nan")
    ticks = int(rec.get("ticks", 0) or 0)
    edge = int(rec.get("edge_samples", 0) or 0)
    return {"car": 0, "route": "", "origin_x": nan, "origin_y": nan, "destination_x": nan,
            "destination_y": nan, "entry_s": nan,
            **{k: rec.get(k) for k in ("valid", "reason", "ticks", "cost_to_go", "path_length",
                                       "blind_spot_ticks", "min_clearance",
                                       "replies_in_time", "edge_samples")},
            "edge_samples_per_tick": edge / ticks if ticks else 0.0}


def csv_frame(df: Any) -> Any:
    """The frame as CSV writes it: list values (tuples) as JSON arrays (``[5, 10]``)."""
    df = df.copy()
    for col in df.columns:
        if df[col].map(lambda v: isinstance(v, tuple)).any():
            df[col] = df[col].map(lambda v: json.dumps(list(v)) if isinstance(v, tuple)
                                  else v)
    return df


def resolve_sweep(path: str | os.PathLike[str], sweep: str) -> tuple[str, str | None]:
    """The hash of the sweep named ``sweep`` in a store: a hash, a unique hash prefix (at
    least 4 digits) or a scenario name (its most recently created sweep).

    Returns
    -------
    scenario_hash : str
    note : str or None
        Set when a name matched several sweeps (which one was taken, and the others).

    Raises
    ------
    StoreError
        No sweep matches, or a prefix matches several; the message lists the stored sweeps.
    """
    with ResultStore(path, create=False) as store:
        runs = store.runs()
    latest: dict[str, dict[str, Any]] = {}
    for r in runs:  # one entry per sweep (a sweep may be stored by several versions)
        h = r["scenario_hash"]
        if h not in latest or r["created"] > latest[h]["created"]:
            latest[h] = r
    have = ", ".join(f"{r['name']} ({h})" for h, r in latest.items()) or "none"
    if sweep in latest:
        return sweep, None
    named = sorted((r for r in latest.values() if r["name"] == sweep),
                   key=lambda r: r["created"])
    if named:
        pick = named[-1]["scenario_hash"]
        note = None if len(named) == 1 else (
            f"{sweep!r} names {len(named)} sweeps; the latest, {pick}, is used (others: "
            + ", ".join(r["scenario_hash"] for r in named[:-1]) + ")")
        return pick, note
    prefix = [h for h in latest if len(sweep) >= 4 and h.startswith(sweep)]
    if len(prefix) == 1:
        return prefix[0], None
    what = f"is the start of {len(prefix)} sweep hashes" if prefix else \
        "is neither the name nor the hash of a stored sweep"
    hint = "" if prefix else did_you_mean(sweep, [*(r["name"] for r in latest.values()),
                                                  *latest])
    raise StoreError(f"{sweep!r} {what}{hint or ';'} allowed: one of {have}")


def export_results(path: str | os.PathLike[str], fmt: str, out: str | os.PathLike[str],
                   scenario_hash: str | None = None, level: str = "episode") -> Path:
    """Write :func:`load_results` (of ``level``: one row per episode, or per car) as ``csv``
    or ``parquet``, atomically; return the path.

    List values (``network.capacities``) are JSON arrays in CSV (``[5, 10]``:
    ``json.loads`` reads them back) and list columns in Parquet. Missing parent folders of
    ``out`` are created (as for figures). ``out`` may not be a directory, a result store (or
    any SQLite file) or sit in a read-only folder: a ValueError naming it comes before
    anything is read or written.
    """
    if fmt not in ("csv", "parquet"):
        raise ValueError(f"fmt: {fmt!r} is not allowed; allowed: 'csv', 'parquet'")
    if level not in LEVELS:
        raise ValueError(f"level: {level!r} is not allowed; allowed: "
                         + ", ".join(repr(v) for v in LEVELS))
    dest = check_output_path(out)
    with contextlib.suppress(OSError):
        if dest.exists() and os.path.samefile(dest, path):
            raise ValueError(f"{dest}: is the result store itself; allowed: another file")
    df = load_results(path, scenario_hash, level=level)
    dest.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(dest) as tmp:
        if fmt == "csv":
            csv_frame(df).to_csv(tmp, index=False)
        else:
            try:
                df.to_parquet(tmp, index=False)
            except ImportError as exc:
                raise ImportError(f"parquet export needs pyarrow ({exc}); install it with: "
                                  "pip install pyarrow") from None
    return dest
