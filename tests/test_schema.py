"""The scenario schema (issue 22): generated from the sections, every scenario file
validates against it, it agrees with emcsim's own validation field by field, and
``emcsim config show`` prints a scenario that loads back as the same scenario."""

from __future__ import annotations

import dataclasses
import json
import re
import tomllib
import typing
from pathlib import Path

import jsonschema
import pytest

from emcsim.cli import main
from emcsim.config import ConfigError, Scenario, load_scenario
from emcsim.config_sections import SECTIONS
from emcsim.schema import scenario_schema, schema_text
from emcsim.validation import _Section, spec

ROOT = Path(__file__).resolve().parents[1]
FILES = sorted((ROOT / "scenarios").glob("*.toml"))


@pytest.fixture(scope="module")
def validator() -> jsonschema.Draft4Validator:
    schema = scenario_schema()
    jsonschema.Draft4Validator.check_schema(schema)
    return jsonschema.Draft4Validator(schema)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_every_scenario_file_validates(path: Path, validator) -> None:
    data = tomllib.loads(path.read_text())
    assert [e.message for e in validator.iter_errors(data)] == []


def test_the_schema_refuses_what_emcsim_refuses(validator) -> None:
    """For every bounded or choice field, a value just outside is refused by the schema
    and by the scenario's own validation, and the default is taken by both."""
    checked = 0
    for name, cls in SECTIONS.items():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            m = f.metadata
            tuple_ = typing.get_origin(hints[f.name]) is tuple
            bad = []
            if m.get("choices") is not None:
                bad.append("no-such-choice")
            if m.get("lo") is not None:
                bad.append(m["lo"] - 1)
            if m.get("hi") is not None:
                bad.append(m["hi"] + 1)
            for v in bad:
                value = [v] * (m.get("length") or 1) if tuple_ else v
                doc = {name: {f.name: value}}
                assert not validator.is_valid(doc), (name, f.name, value)
                with pytest.raises(ConfigError):
                    Scenario.from_dict(doc)
                checked += 1
            default = list(f.default) if isinstance(f.default, tuple) else f.default
            assert validator.is_valid({name: {f.name: default}}), (name, f.name)
    assert checked > 60
    for doc in ({"wrold": {}}, {"mpc": {"max_tick": 3}}, {"mpc": {"c": "ten"}},
                {"sweep": {"axes": {"network.n_server": [1, 2]}}},
                {"sweep": {"mode": "grid"}}, {"cost": {"weights_far": [1.0, 2.0]}}):
        assert not validator.is_valid(doc), doc
        with pytest.raises(ConfigError):
            Scenario.from_dict(doc)
    assert validator.is_valid({"sweep": {"axes": {"network.load_lambda, network.load_mu":
                                                  [[10, 100]]}}})


def test_a_section_added_later_is_in_the_schema(monkeypatch) -> None:
    """The schema walks SECTIONS: a new table (the coming [traffic]) needs no change."""

    @dataclasses.dataclass(frozen=True, kw_only=True)
    class TrafficLike(_Section):
        """Cars that enter over time."""

        _section: typing.ClassVar[str] = "traffic_like"
        flow_per_min: float = spec(0.0, lo=0.0, hi=600.0, doc="cars entering per minute")
        arrival: str = spec("periodic", choices=("periodic", "poisson"), doc="entry times")
        duration_s: float = spec(60.0, lo=0.0, doc="entry window, s")

    monkeypatch.setitem(SECTIONS, "traffic_like", TrafficLike)
    props = scenario_schema()["properties"]["traffic_like"]["properties"]
    assert props["flow_per_min"]["maximum"] == 600.0
    assert props["arrival"]["enum"] == ["periodic", "poisson"]
    assert props["duration_s"]["x-unit"] == "s"
    (pattern,) = scenario_schema()["properties"]["sweep"]["properties"]["axes"][
        "patternProperties"]
    assert re.match(pattern, "traffic_like.arrival") and re.match(pattern, "mpc.c, mpc.H") \
        is None


def test_units_docs_and_defaults_are_in_the_schema() -> None:
    props = scenario_schema()["properties"]
    assert props["mpc"]["properties"]["replan_period_s"]["x-unit"] == "s"
    assert props["network"]["properties"]["load_lambda"]["x-unit"] == "1/s"
    clearance = props["world"]["properties"]["clear_radius"]
    assert clearance["default"] == 0.07 and "0.7" in clearance["description"]
    assert props["network"]["properties"]["placement"]["enum"] == ["uniform", "voronoi",
                                                                  "sites"]
    assert props["network"]["properties"]["capacities"]["items"]["maximum"] == 100000


def test_the_shipped_schema_is_current_and_taplo_finds_it(capsys) -> None:
    shipped = ROOT / "docs" / "scenario.schema.json"
    assert shipped.read_text() == schema_text(), (
        "docs/scenario.schema.json is stale: run  emcsim schema -o docs/scenario.schema.json")
    assert main(["schema"]) == 0
    assert capsys.readouterr().out == schema_text()
    taplo = tomllib.loads((ROOT / ".taplo.toml").read_text())
    (rule,) = taplo["rule"]
    assert (ROOT / rule["schema"]["path"]).resolve() == shipped.resolve()
    assert "scenarios/*.toml" in rule["include"]


@pytest.mark.parametrize("path", [ROOT / "scenarios" / "latency.toml",
                                  ROOT / "scenarios" / "district.toml",
                                  ROOT / "scenarios" / "helsinki.toml"], ids=lambda p: p.name)
def test_config_show_prints_the_same_scenario_with_every_default(path: Path, tmp_path,
                                                                 capsys) -> None:
    out = path.parent / f"_config_show_{path.stem}.toml"  # beside it: its paths resolve
    try:
        assert main(["config", "show", str(path), "--set", "mpc.c=20", "--seed", "4", "-o",
                     str(out)]) == 0
        shown = load_scenario(out)
        text = out.read_text()
    finally:
        out.unlink(missing_ok=True)
    want = load_scenario(path).with_overrides({"mpc.c": 20, "seed": 4})
    assert shown.content_hash == want.content_hash and shown.name == want.name
    data = tomllib.loads(text)
    for name, cls in SECTIONS.items():  # every key, defaults filled in
        assert set(data[name]) >= {f.name for f in dataclasses.fields(cls)
                                   if getattr(want, name).to_dict().get(f.name) is not None}
    capsys.readouterr()
    assert main(["config", "show", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["mpc"]["max_ticks"] == \
        load_scenario(path).mpc.max_ticks
