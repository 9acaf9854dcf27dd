"""Overrides win: ``--set`` values that replace a sweep's axes instead of being shadowed.

:meth:`emcsim.config.Scenario.with_overrides` changes the base scenario; a sweep axis over
the same field then sets it again in every cell, so on a sweep the override alone changes
nothing. :func:`apply_overrides` is what the command line's ``--set`` means: the base gets
the value, and every axis that sets the field gets that single value instead of its list
(one field of a multi-field axis is replaced inside each entry; entries that become equal
are merged, so no cell is repeated). It returns what it replaced, for the one note the
command prints.

Examples
--------
>>> from emcsim.config import Scenario, SweepConfig
>>> sc = Scenario(sweep=SweepConfig(axes=(("world.map_id", (160, 878)),
...                                       ("network.latency", (1, 2)))))
>>> pinned, notes = apply_overrides(sc, {"world.map_id": "42"})
>>> [o for o, _ in pinned.cells()]
[{'world.map_id': 42, 'network.latency': 1}, {'world.map_id': 42, 'network.latency': 2}]
>>> print(notes[0])
world.map_id = 42 replaces the sweep axis world.map_id = [160, 878]
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from emcsim.config import Scenario
from emcsim.validation import parse_literal

__all__ = ["PinnedAxis", "apply_overrides", "pinned_note"]


@dataclass(frozen=True)
class PinnedAxis:
    """A sweep axis that an override replaced.

    Attributes
    ----------
    field : str
        The dotted field that was set (``"world.map_id"``).
    value : Any
        The value it now has in every cell.
    axis : str
        The axis key as the scenario writes it (``"network.load_lambda,network.load_mu"``).
    before : tuple
        The axis values before.
    """

    field: str
    value: Any
    axis: str
    before: tuple[Any, ...]

    def __str__(self) -> str:
        return (f"{self.field} = {_show(self.value)} replaces the sweep axis {self.axis} = "
                f"{_show(list(self.before))}")


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        value = list(value)
    if isinstance(value, list):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    return repr(value) if isinstance(value, str) else str(value)


def _unique(rows: list[Any]) -> list[Any]:
    out: list[Any] = []
    for r in rows:
        if r not in out:
            out.append(r)
    return out


def apply_overrides(scenario: Scenario, overrides: Mapping[str, Any]
                    ) -> tuple[Scenario, list[PinnedAxis]]:
    """The scenario with ``overrides`` applied to its base and to its sweep's axes.

    Parameters
    ----------
    scenario : Scenario
    overrides : mapping of dotted keys to values
        Values may be TOML literals given as strings (as from ``--set``).

    Returns
    -------
    scenario : Scenario
        The base with the overrides; every axis over an overridden field holds that one
        value (in ``zip`` mode every row gets it, and rows that became equal are merged).
    pinned : list of PinnedAxis
        The axes replaced, in axis order.

    Raises
    ------
    ConfigError
        An unknown key or a bad value (as :meth:`~emcsim.config.Scenario.with_overrides`).
    """
    values = {k.strip() if isinstance(k, str) else k:
              parse_literal(v) if isinstance(v, str) else v for k, v in overrides.items()}
    base = dataclasses.replace(scenario, sweep=None).with_overrides(values)
    sweep = scenario.sweep
    if sweep is None or not values:
        return dataclasses.replace(base, sweep=sweep), []
    fields = [[f.strip() for f in key.split(",")] for key, _ in sweep.axes]
    pinned = [PinnedAxis(f, values[f], key, tuple(vals))
              for (key, vals), fs in zip(sweep.axes, fields, strict=True)
              for f in fs if f in values]
    if not pinned:
        return dataclasses.replace(base, sweep=sweep), []

    def entry(fs: list[str], v: Any) -> Any:
        parts = list(v) if len(fs) > 1 else [v]
        parts = [values.get(f, p) for f, p in zip(fs, parts, strict=True)]
        return parts if len(fs) > 1 else parts[0]

    if sweep.mode == "zip":  # rows are cells: replace in every row, merge equal rows
        rows = _unique([[entry(fs, v) for fs, v in zip(fields, row, strict=True)]
                        for row in zip(*(vals for _, vals in sweep.axes), strict=True)])
        axes = tuple((key, tuple(r[i] for r in rows)) for i, (key, _) in enumerate(sweep.axes))
    else:
        axes = tuple((key, tuple(_unique([entry(fs, v) for v in vals])))
                     for (key, vals), fs in zip(sweep.axes, fields, strict=True))
    return dataclasses.replace(base, sweep=dataclasses.replace(sweep, axes=axes)), pinned


def pinned_note(pinned: list[PinnedAxis], sources: Mapping[str, str] | None = None
                ) -> str | None:
    """The one line a command prints about replaced axes (``None`` when there are none).

    ``sources`` names the option that set a field (``{"world.map_id": "--map"}``; default
    ``--set``), so the note names what the user typed:

    >>> print(pinned_note([PinnedAxis("world.map_id", 42, "world.map_id", (160, 878))],
    ...                   {"world.map_id": "--map"}))
    --map: world.map_id = 42 replaces the sweep axis world.map_id = [160, 878]
    """
    if not pinned:
        return None
    groups: dict[str, list[str]] = {}
    for p in pinned:
        groups.setdefault((sources or {}).get(p.field, "--set"), []).append(str(p))
    return "; ".join(f"{src}: " + "; ".join(parts) for src, parts in groups.items())
