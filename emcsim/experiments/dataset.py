"""One sweep of a result store as an :class:`xarray.Dataset`, and as NetCDF.

:func:`results_dataset` lays the sweep's episodes on its grid: one dimension per swept axis
(named by the axis key, ``network.n_servers``; a zipped sweep has one dimension ``cell``),
then ``replication`` and ``controller``. A multi-field axis
(``network.load_lambda,network.load_mu``) is one dimension whose index is the entry as JSON
(``[10, 100]``), with one coordinate per field along it; a list value
(``network.capacities = [10]``) is JSON text as well. Every record field of
:func:`emcsim.load_results` is a data variable over those dimensions; a cell, replication
or controller not stored is NaN (a string field: ``""``). ``cell`` and ``cell_hash`` are
coordinates over the axis dimensions, ``seed`` over ``replication``. Units and meanings are
attributes (``units``, ``long_name``), from the data dictionary (``docs/results-columns.md``):
the swept fields' units are the scenario's declared ones (map units, or metres for a
scenario with ``world.length_unit = "m"``). The dataset's attributes name the scenario, the
sweep hash and emcsim's version, and carry the sweep's scenario TOML.

:func:`write_netcdf` writes it as NetCDF-4 (HDF5) through h5netcdf, which reads back equal
(``tests/test_dataset.py``).
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from typing import TYPE_CHECKING, Any

import numpy as np

from emcsim.config import Scenario
from emcsim.experiments.frame import KEY_COLUMNS, episodes_frame, resolve_sweep
from emcsim.experiments.store import ResultStore

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["results_dataset", "write_netcdf"]

#: Units that are no unit (CF writes none for a flag or a dimensionless sum).
_DIMLESS = ("-", "bool")


def _coord_value(v: Any) -> Any:
    """A coordinate value: a scalar as it is, a list as its JSON text."""
    if isinstance(v, list | tuple):
        return json.dumps(list(v) if not isinstance(v, list) else v)
    return v


def _column_docs() -> dict[str, tuple[str, str]]:
    from emcsim.experiments.columns import results_columns

    groups = results_columns()
    return {c.name: (c.unit, c.meaning) for g in ("key", "scenario", "record", "fleet")
            for c in groups[g]}


def _attrs(name: str, docs: dict[str, tuple[str, str]], metres: bool) -> dict[str, str]:
    unit, meaning = docs.get(name, ("-", ""))
    if unit.startswith("map units or m"):
        unit = unit.replace("map units or m", "m" if metres else "map units")
    out = {"long_name": meaning} if meaning else {}
    if unit not in _DIMLESS and not unit.startswith("- "):
        out["units"] = unit
    return out


def _sweep_of(path: str | os.PathLike[str], scenario_hash: str | None) -> tuple[str, dict]:
    with ResultStore(path, create=False) as store:
        runs = store.runs()
    latest: dict[str, dict[str, Any]] = {}
    for r in runs:
        latest[r["scenario_hash"]] = r
    if scenario_hash is None:
        if len(latest) != 1:
            have = ", ".join(f"{r['name']} ({h})" for h, r in latest.items()) or "none"
            raise ValueError(f"{path}: holds {len(latest)} sweeps and a dataset is one grid; "
                             f"allowed: one sweep, chosen by its name or hash: {have}")
        scenario_hash = next(iter(latest))
    elif scenario_hash not in latest:
        scenario_hash, _ = resolve_sweep(path, scenario_hash)
    return scenario_hash, latest[scenario_hash]


def results_dataset(path: str | os.PathLike[str], scenario_hash: str | None = None
                    ) -> xr.Dataset:
    """One sweep of a store as a dataset (see the module docstring).

    Raises
    ------
    ValueError
        The store holds several sweeps and ``scenario_hash`` is not given, or no such sweep.
    """
    import xarray as xr

    h, run = _sweep_of(path, scenario_hash)
    sc = Scenario.from_dict(tomllib.loads(run["scenario_toml"]))
    df = episodes_frame(path, h)
    cells = sc.cells()
    sweep = sc.sweep
    controllers = list(sweep.controllers) if sweep is not None else \
        sorted(df["controller"].unique()) if len(df) else ["mpc"]
    reps = int(df["replication"].max()) + 1 if len(df) else 0
    docs = _column_docs()
    metres = sc.world.length_unit == "m"

    # the axis dimensions and their coordinates
    coords: dict[str, Any] = {}
    if sweep is None:
        dims: list[str] = []
        shape: list[int] = []
    elif sweep.mode == "zip":
        dims, shape = ["cell"], [len(cells)]
        for key, _ in sweep.axes:
            for f in (k.strip() for k in key.split(",")):
                coords[f] = ("cell", [_coord_value(o[f]) for o, _ in cells],
                             _attrs(f, docs, metres))
    else:
        dims, shape = [], []
        for key, values in sweep.axes:
            fields = [k.strip() for k in key.split(",")]
            dim = ",".join(fields)
            dims.append(dim)
            shape.append(len(values))
            coords[dim] = (dim, [_coord_value(v) for v in values],
                           _attrs(dim, docs, metres) if len(fields) == 1 else {})
            if len(fields) > 1:
                for i, f in enumerate(fields):
                    coords[f] = (dim, [_coord_value(v[i]) for v in values],
                                 _attrs(f, docs, metres))
    grid = tuple(shape)
    n_cells = int(np.prod(grid)) if grid else 1
    cell_ix = np.arange(n_cells).reshape(grid) if grid else np.array(0)
    coords["cell"] = (tuple(dims), cell_ix, {"long_name": docs["cell"][1]})
    if "world.map_id" not in coords:  # one map: a scalar coordinate
        coords["world.map_id"] = ((), sc.world.map_id, _attrs("world.map_id", docs, metres))
    coords["cell_hash"] = (tuple(dims), np.array([c.content_hash for _, c in cells],
                                                 dtype=object).reshape(grid),
                           {"long_name": docs["cell_hash"][1]})
    coords["replication"] = ("replication", np.arange(reps), {"long_name": docs["replication"][1]})
    coords["seed"] = ("replication", sc.seed + np.arange(reps), {"long_name": docs["seed"][1]})
    coords["controller"] = ("controller", controllers, {"long_name": docs["controller"][1]})

    # every record field as a variable over (axes..., replication, controller)
    full = (*grid, reps, len(controllers))
    axis_fields = {f.strip() for key, _ in (sweep.axes if sweep else ()) for f in key.split(",")}
    skip = set(KEY_COLUMNS) | set(coords) | axis_fields
    pos = np.unravel_index(df["cell"].to_numpy(dtype=np.int64), grid) if grid else ()
    at = (*pos, df["replication"].to_numpy(dtype=np.int64),
          df["controller"].map({c: i for i, c in enumerate(controllers)}).to_numpy())
    data_vars = {}
    for col in df.columns:
        if col in skip:
            continue
        values = df[col].to_numpy()
        complete = len(df) == math.prod(full)
        if values.dtype == object and all(isinstance(v, str) for v in values):
            arr = np.full(full, "", dtype=object)
        elif values.dtype == bool and complete:
            arr = np.zeros(full, dtype=bool)
        elif np.issubdtype(values.dtype, np.integer) and complete:
            arr = np.zeros(full, dtype=values.dtype)
        else:
            values = values.astype(float)
            arr = np.full(full, np.nan)
        arr[at] = values
        data_vars[col] = ((*dims, "replication", "controller"), arr, _attrs(col, docs, metres))
    ds = xr.Dataset(data_vars, coords={k: v for k, v in coords.items()})
    ds.attrs.update({"title": f"emcsim sweep {sc.name}", "scenario": sc.name,
                     "sweep_hash": h, "emcsim_version": run["emcsim_version"],
                     "scenario_toml": run["scenario_toml"],
                     "source": "emcsim result store (docs/results-columns.md)"})
    return ds


def write_netcdf(ds: xr.Dataset, path: str | os.PathLike[str]) -> None:
    """Write ``ds`` as NetCDF-4 through h5netcdf (strings as variable-length UTF-8)."""
    try:
        ds.to_netcdf(path, engine="h5netcdf", invalid_netcdf=False)
    except ImportError as exc:  # pragma: no cover - a dependency of emcsim
        raise ImportError(f"NetCDF export needs h5netcdf ({exc}); install it with: "
                          "pip install h5netcdf") from None
