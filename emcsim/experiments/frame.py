"""A store's episodes as rows and its sweeps by name, read (the layer under
:mod:`emcsim.experiments.results` and :mod:`emcsim.experiments.dataset`): the key columns,
the record's fields as the tables name them (:func:`record_columns`), the tidy frame of
episodes or cars (:func:`episodes_frame`) and :func:`resolve_sweep`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Collection
from typing import TYPE_CHECKING, Any

from emcsim.config import METRES_PER_MAP_UNIT
from emcsim.experiments.store import ResultStore, StoreError, load_record
from emcsim.sim.result import FLEET_FIELDS, fleet_defaults
from emcsim.suggest import did_you_mean

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["CAR_KEY_COLUMNS", "FLEET_COLUMNS", "KEY_COLUMNS", "LEVELS", "RECORD_METRES",
           "RECORD_RENAMED", "episodes_frame", "record_columns", "resolve_sweep"]

#: The columns of :func:`emcsim.load_results` that identify an episode, in order.
KEY_COLUMNS = ("sweep_hash", "cell", "replication", "controller", "seed", "cell_hash")
#: Record fields that the table does not repeat: they are key columns already
#: (``scenario_hash`` is ``cell_hash``) or a scenario field's column (``map_id``).
RECORD_RENAMED = {"scenario_hash": None, "controller": None, "seed": None,
                  "map_id": "world.map_id"}
#: The record's fleet fields as columns: ``fleet_cars`` is ``fleet.cars``, ...
FLEET_COLUMNS = {k: "fleet." + k.removeprefix("fleet_") for k in FLEET_FIELDS}
#: The key columns of a car row (``level="car"``): the episode's, then the car's index.
CAR_KEY_COLUMNS = (*KEY_COLUMNS, "car")
#: The levels of :func:`emcsim.load_results`.
LEVELS = ("episode", "car")
#: Record (and car) lengths, map units in the record, that the table gives in metres under
#: a name that says so: a scenario's own columns are in its declared unit (map units or
#: metres), so a bare ``path_length`` beside them could be read in either.
RECORD_METRES = {"path_length": "path_length_m", "min_clearance": "min_clearance_m"}


def _immutable(value: Any) -> bool:
    """Whether the rows of a frame can share ``value``: a scalar, or a tuple of such (a
    dict is decoded again for each row, so that changing one row's cannot change
    another's)."""
    if isinstance(value, tuple):
        return all(_immutable(v) for v in value)
    return value is None or isinstance(value, str | int | float)


def _proper(value: Any) -> Any:
    """An axis value as a value: lists as tuples (hashable, so ``groupby`` and ``unique``
    work on them), scalars as they are."""
    if isinstance(value, list | tuple):
        return tuple(_proper(v) for v in value)
    return value


def _metres(value: Any) -> Any:
    return value * METRES_PER_MAP_UNIT if isinstance(value, int | float) \
        and not isinstance(value, bool) else value


def record_columns(record: dict[str, Any], skip: Collection[str] = ()) -> dict[str, Any]:
    """An episode record's fields as the table names them: lengths in metres
    (:data:`RECORD_METRES`), fleet fields as ``fleet.*`` (:data:`FLEET_COLUMNS`),
    ``map_id`` as ``world.map_id``, the key fields dropped (and the names in ``skip``)."""
    out: dict[str, Any] = {}
    for k, v in record.items():
        if k in RECORD_METRES:
            out[RECORD_METRES[k]] = _metres(v)
            continue
        name = FLEET_COLUMNS.get(k, RECORD_RENAMED.get(k, k))
        if name is not None and name not in skip:
            out[name] = v
    return out


def _car_columns(car: dict[str, Any]) -> dict[str, Any]:
    return {RECORD_METRES.get(k, k): _metres(v) if k in RECORD_METRES else v
            for k, v in car.items()}


def episodes_frame(path: str | os.PathLike[str], scenario_hash: str | None = None,
                   level: str = "episode") -> pd.DataFrame:
    """The stored episodes (or cars) of a store, or of one sweep, as
    :func:`emcsim.load_results` gives them."""
    import pandas as pd

    if level not in LEVELS:
        raise ValueError(f"level: {level!r} is not allowed; allowed: "
                         + ", ".join(repr(v) for v in LEVELS))
    out = []
    # a sweep's overrides are one JSON text a cell: each decoded once, its values proper
    # (tuples for lists), and shared by the cell's rows when every value is immutable
    cells: dict[str, tuple[tuple[str, Any], ...]] = {}
    with ResultStore(path, create=False) as store:
        cars = store.car_records(scenario_hash) if level == "car" else {}
        for h, cell, rep, ctrl, seed, ch, _version, ov, text in store.raw_records(
                scenario_hash):
            items = cells.get(ov)
            if items is None:
                items = tuple((k, _proper(v)) for k, v in json.loads(ov).items())
                if all(_immutable(v) for _, v in items):
                    cells[ov] = items
            row: dict[str, Any] = dict(zip(KEY_COLUMNS, (h, cell, rep, ctrl, seed, ch),
                                           strict=True))
            row.update(items)
            rec = fleet_defaults(load_record(text))
            if level == "car":
                if "world.map_id" not in row:
                    row["world.map_id"] = rec.get("map_id")
                for car in cars.get((h, cell, rep, ctrl)) or [_car_zero(rec)]:
                    out.append({**row, **_car_columns(car)})
                continue
            row.update(record_columns(rec, skip=row))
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
