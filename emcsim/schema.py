"""The JSON Schema of a scenario file, generated from the sections (``emcsim schema``).

:func:`scenario_schema` walks :data:`emcsim.config_sections.SECTIONS` (so a section added
later is in the schema without a change here) and the top-level keys and the ``[sweep]``
table of :class:`emcsim.config.Scenario`: one property per field with its JSON type, its
bounds (``minimum``, ``maximum``; for a list, of every element), its choices (``enum``),
its length, its default, its unit (``x-unit``, as ``docs/results-columns.md`` gives it) and
its one-line doc (``description``). Unknown keys are refused (``additionalProperties:
false``), and a sweep axis must name scenario fields (``patternProperties``).

The schema is draft 4, the newest that taplo (the TOML toolkit behind the Even Better TOML
editor extension) reads; validators of later drafts accept it too. It says what a single
field allows; what ties fields together (``world.obstacle_min_size`` at most
``obstacle_max_size``, ``library.K`` at most ``branches ** segments``, a district's sites)
is checked by emcsim when it loads the file, with a message naming the field.
``docs/scenario.schema.json`` is this module's output (``python -m emcsim.schema >
docs/scenario.schema.json``; a test checks it is current), and ``.taplo.toml`` associates
it with ``scenarios/*.toml``.
"""

from __future__ import annotations

import dataclasses
import json
import re
import typing
from typing import Any

from emcsim.config import MAX_NAME, MAX_SEED, MAX_SWEEP_REPLICATIONS, Scenario
from emcsim.config_sections import SECTIONS, in_metres
from emcsim.validation import _base_type

__all__ = ["scenario_schema", "schema_text"]

_JSON_TYPE = {int: "integer", float: "number", str: "string", bool: "boolean"}
_DIM_UNITS = {"length": "map units (m with world.length_unit = 'm')",
              "speed": "map units/s (m/s with world.length_unit = 'm')"}


def _unit(name: str, doc: str, dim: str | None) -> tuple[str | None, str]:
    """(unit or None, meaning without the unit) of a field, as the data dictionary says."""
    from emcsim.experiments.columns import _field_unit

    unit, meaning = _field_unit(name, doc, dim)
    if dim in _DIM_UNITS:
        return _DIM_UNITS[dim], meaning
    return (None if unit == "-" else unit), meaning


def _first_line(doc: str | None) -> str:
    return " ".join((doc or "").strip().split("\n\n")[0].split())


def _field_schema(section: str, f: dataclasses.Field, hint: Any) -> dict[str, Any]:
    meta = dict(f.metadata)
    kind, elem = _base_type(hint)
    scalar: dict[str, Any] = {"type": _JSON_TYPE[elem if kind is tuple else kind]}
    if meta.get("choices") is not None:
        scalar["enum"] = list(meta["choices"])
    if meta.get("lo") is not None:
        scalar["minimum"] = meta["lo"]
    if meta.get("hi") is not None:
        scalar["maximum"] = meta["hi"]
    doc = str(meta.get("doc", ""))
    out: dict[str, Any]
    if kind is tuple:
        out = {"type": "array", "items": scalar}
        if meta.get("length") is not None:
            out["minItems"] = out["maxItems"] = meta["length"]
    else:
        out = scalar
    default = list(f.default) if isinstance(f.default, tuple) else f.default
    out["default"] = default
    unit, meaning = _unit(f.name, doc, meta.get("dim"))
    text = meaning or f"{section}.{f.name}"
    if meta.get("dim") in _DIM_UNITS:
        metres = in_metres(f.default)
        metres = [float(f"{x:.12g}") for x in metres] if isinstance(metres, tuple) \
            else float(f"{metres:.12g}")
        per = "/s" if meta["dim"] == "speed" else ""
        text += f" [map units{per}; m{per} with world.length_unit = 'm', default {metres}]"
    elif unit:
        text += f" [{unit}]"
    out["description"] = text
    if unit:
        out["x-unit"] = unit
    return out


def _section_schema(name: str, cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    props = {f.name: _field_schema(name, f, hints[f.name]) for f in dataclasses.fields(cls)}
    return {"type": "object", "title": f"[{name}]", "description": _first_line(cls.__doc__),
            "properties": props, "additionalProperties": False}


def _axis_key_pattern() -> str:
    """A sweep axis key: one dotted field, or several joined by commas."""
    fields = sorted(f"{s}.{f.name}" for s, cls in SECTIONS.items()
                    for f in dataclasses.fields(cls) if f"{s}.{f.name}" != "prior.cache_dir")
    one = "(?:" + "|".join(re.escape(k) for k in fields) + ")"
    return f"^{one}(?:\\s*,\\s*{one})*$"


def _sweep_schema() -> dict[str, Any]:
    return {
        "type": "object", "title": "[sweep]",
        "description": "a grid of cells over the base scenario: axes combine as a product "
                       "or are zipped; replications per cell and controller, on common seeds",
        "properties": {
            "mode": {"type": "string", "enum": ["product", "zip"], "default": "product",
                     "description": "axes combine as a product, or are zipped (equal "
                                    "lengths)"},
            "replications": {"type": "integer", "minimum": 1,
                             "maximum": MAX_SWEEP_REPLICATIONS, "default": 20,
                             "description": "episodes per cell and controller"},
            "controllers": {"type": "array", "minItems": 1, "maxItems": 2,
                            "uniqueItems": True, "default": ["mpc", "empc"],
                            "items": {"type": "string", "enum": ["mpc", "empc"]},
                            "description": "the controllers run in every cell"},
            "axes": {"type": "object",
                     "description": "axis key -> its values; a key is a dotted scenario "
                                    "field, or several joined by commas whose values are "
                                    "lists with one entry per field",
                     "patternProperties": {_axis_key_pattern(): {"type": "array",
                                                                 "minItems": 1}},
                     "additionalProperties": False},
        },
        "additionalProperties": False,
    }


def scenario_schema() -> dict[str, Any]:
    """The JSON Schema (draft 4) of a scenario TOML file (see the module docstring)."""
    top = {f.name: f.default for f in dataclasses.fields(Scenario)}
    props: dict[str, Any] = {
        "name": {"type": "string", "maxLength": MAX_NAME, "default": top["name"],
                 "description": "the scenario's name (a store finds its sweeps by it)"},
        "version": {"type": "integer", "minimum": 0, "maximum": 2**31 - 1,
                    "default": top["version"],
                    "description": "bumped when the scenario's meaning changes, so stored "
                                   "results stay comparable"},
        "seed": {"type": "integer", "minimum": 0, "maximum": MAX_SEED, "default": top["seed"],
                 "description": "the first replication seed: replication r runs on seed + r"},
    }
    props.update((name, _section_schema(name, cls)) for name, cls in SECTIONS.items())
    props["sweep"] = _sweep_schema()
    return {"$schema": "http://json-schema.org/draft-04/schema#",
            "title": "emcsim scenario",
            "description": "A scenario file of emcsim (docs/howto-scenarios.md). Generated "
                           "by `emcsim schema` from the scenario's sections.",
            "type": "object", "properties": props, "additionalProperties": False}


def schema_text() -> str:
    """The schema as the JSON text ``emcsim schema`` prints (sorted keys, 2-space indent)."""
    return json.dumps(scenario_schema(), indent=2, ensure_ascii=False) + "\n"


if __name__ == "__main__":
    print(schema_text(), end="")
