"""A result store's episodes as a tidy table, and its sweeps by name: :func:`load_results`
(one row per episode, or per car, one column per quantity; or one sweep as an
:class:`xarray.Dataset`, :mod:`emcsim.experiments.dataset`), :func:`export_results` (CSV,
Parquet or NetCDF, written atomically), :func:`csv_frame` and :func:`resolve_sweep`. The rows
are read by :mod:`emcsim.experiments.frame`; the store itself is
:mod:`emcsim.experiments.store`.
"""

from __future__ import annotations

import contextlib
import json
import os
import typing
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from emcsim.atomic import atomic_path, check_output_path
from emcsim.experiments.frame import (
    CAR_KEY_COLUMNS,
    FLEET_COLUMNS,
    KEY_COLUMNS,
    LEVELS,
    RECORD_METRES,
    RECORD_RENAMED,
    episodes_frame,
    record_columns,
    resolve_sweep,
)
from emcsim.validation import check_path

if TYPE_CHECKING:
    import pandas as pd
    import xarray as xr

__all__ = ["CAR_KEY_COLUMNS", "EXPORT_FORMATS", "FLEET_COLUMNS", "KEY_COLUMNS", "LEVELS",
           "RECORD_METRES", "RECORD_RENAMED", "csv_frame", "export_results", "load_results",
           "record_columns", "resolve_sweep"]

#: The formats of :func:`export_results`, by file suffix.
EXPORT_FORMATS = {"csv": "csv", "parquet": "parquet", "nc": "netcdf", "netcdf": "netcdf"}


@typing.overload
def load_results(path: str | os.PathLike[str], scenario_hash: str | None = None,
                 level: Literal["episode", "car"] = "episode", *,
                 as_: Literal["pandas"] = "pandas") -> pd.DataFrame: ...


@typing.overload
def load_results(path: str | os.PathLike[str], scenario_hash: str | None = None,
                 level: Literal["episode"] = "episode", *,
                 as_: Literal["xarray"]) -> xr.Dataset: ...


def load_results(path: str | os.PathLike[str], scenario_hash: str | None = None,
                 level: Literal["episode", "car"] = "episode", *,
                 as_: Literal["pandas", "xarray"] = "pandas") -> pd.DataFrame | xr.Dataset:
    """The stored episodes (or cars) as a tidy :class:`pandas.DataFrame`, or one sweep as
    an :class:`xarray.Dataset`.

    ``level="episode"`` (default): one row per episode, one column per quantity
    (``docs/results-columns.md`` gives the unit and meaning of each): the key columns
    :data:`KEY_COLUMNS` (``sweep_hash`` is the base scenario's hash), one column per cell
    override named by its dotted key (``network.n_servers``; a list value such as
    ``network.capacities = [5, 10]`` is the tuple ``(5, 10)``), ``world.map_id`` (every
    episode's map, an axis or not), then every other record field (``valid``,
    ``cost_to_go``, ... of car 0, the tagged car; lengths in metres under names that say so,
    :data:`RECORD_METRES`: ``path_length_m``, ``min_clearance_m``) and the fleet's columns
    ``fleet.cars``, ``fleet.cost_mean``, ... (:data:`FLEET_COLUMNS`; a record stored before
    fleets is its one car).

    ``level="car"``: one row per car and episode: the key columns :data:`CAR_KEY_COLUMNS`,
    the overrides and ``world.map_id``, then the car's fields
    (:data:`emcsim.sim.result.CAR_FIELDS`, lengths in metres as above). An episode stored
    without cars (a store of schema version 1) gives one row, its car 0, from the episode's
    record (origin, destination and entry unknown: NaN).

    ``as_="xarray"``: one sweep's episodes on its grid, the swept axes, the replication and
    the controller as dimensions, units as attributes
    (:func:`emcsim.experiments.dataset.results_dataset`; ``scenario_hash`` is needed when
    the store holds several sweeps).

    Raises
    ------
    TypeError
        ``path`` is not a path, or ``scenario_hash`` not a string (checked first).
    FileNotFoundError
        No store at ``path``.
    ValueError
        A ``level`` or ``as_`` not allowed; (:class:`~emcsim.experiments.store.StoreError`)
        not a regular file, not an emcsim result store, or corrupted.
    """
    check_path("path", path, " of a result store")
    if scenario_hash is not None and not isinstance(scenario_hash, str):
        raise TypeError(f"scenario_hash: {scenario_hash!r} is not a string; allowed: a sweep "
                        "hash (16 hex digits) or None for every sweep")
    if level not in LEVELS:
        raise ValueError(f"level: {level!r} is not allowed; allowed: "
                         + ", ".join(map(repr, LEVELS)))
    if as_ == "xarray":
        if level != "episode":
            raise ValueError(f"level: {level!r} with as_='xarray'; allowed: 'episode' (a "
                             "grid of episodes; cars vary in number from one to the next)")
        from emcsim.experiments.dataset import results_dataset

        return results_dataset(path, scenario_hash)
    if as_ != "pandas":
        raise ValueError(f"as_: {as_!r} is not allowed; allowed: 'pandas', 'xarray'")
    return episodes_frame(path, scenario_hash, level)


def csv_frame(df: pd.DataFrame) -> pd.DataFrame:
    """The frame as CSV writes it: list values (tuples) as JSON arrays (``[5, 10]``)."""
    df = df.copy()
    for col in df.columns:
        if df[col].map(lambda v: isinstance(v, tuple)).any():
            df[col] = df[col].map(lambda v: json.dumps(list(v)) if isinstance(v, tuple)
                                  else v)
    return df


def export_results(path: str | os.PathLike[str], fmt: str, out: str | os.PathLike[str],
                   scenario_hash: str | None = None, level: str = "episode") -> Path:
    """Write :func:`load_results` (of ``level``: one row per episode, or per car) as
    ``csv``, ``parquet`` or ``netcdf``, atomically; return the path.

    List values (``network.capacities``) are JSON arrays in CSV (``[5, 10]``:
    ``json.loads`` reads them back) and list columns in Parquet. NetCDF holds one sweep's
    grid of episodes (:func:`emcsim.experiments.dataset.results_dataset`: the swept axes,
    the replication and the controller as dimensions, units as attributes); a store of
    several sweeps needs ``scenario_hash``. Missing parent folders of ``out`` are created (as
    for figures). ``out`` may not be a directory, a result store (or any SQLite file) or sit
    in a read-only folder: a ValueError naming it comes before anything is read or written.
    """
    if fmt not in ("csv", "parquet", "netcdf"):
        raise ValueError(f"fmt: {fmt!r} is not allowed; allowed: 'csv', 'parquet', 'netcdf'")
    if level not in LEVELS:
        raise ValueError(f"level: {level!r} is not allowed; allowed: "
                         + ", ".join(repr(v) for v in LEVELS))
    if fmt == "netcdf" and level != "episode":
        raise ValueError(f"level: {level!r} with NetCDF; allowed: 'episode' (the grid of "
                         "episodes; cars vary in number from one episode to the next), or "
                         "a .csv or .parquet file for the cars")
    dest = check_output_path(out)
    with contextlib.suppress(OSError):
        if dest.exists() and os.path.samefile(dest, path):
            raise ValueError(f"{dest}: is the result store itself; allowed: another file")
    if fmt == "netcdf":
        from emcsim.experiments.dataset import results_dataset, write_netcdf

        ds = results_dataset(path, scenario_hash)
        dest.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(dest) as tmp:
            write_netcdf(ds, tmp)
        return dest
    df = load_results(path, scenario_hash, level=level)  # type: ignore[arg-type]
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
