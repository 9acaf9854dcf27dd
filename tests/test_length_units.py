"""Scenarios in metres: lengths and speeds converted once to map units (1 map unit = 10 m)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from emcsim.config import METRES_PER_MAP_UNIT, Scenario, load_scenario

SECTIONS = ("world", "reference", "vehicle", "cost", "mpc", "sensing", "network")


def _fields(sc: Scenario) -> dict:
    return {(k, f.name): getattr(getattr(sc, k), f.name) for k in SECTIONS
            for f in dataclasses.fields(getattr(sc, k))}


def test_a_metre_scenario_of_defaults_is_the_default_scenario() -> None:
    m = Scenario().with_overrides({"world.length_unit": "m"})
    assert m.vehicle.speed == 2.0 and m.vehicle.wheelbase == 0.33  # shown in metres
    assert _fields(m.in_map_units()) == _fields(Scenario())  # exactly
    assert Scenario().in_map_units() is not None
    assert Scenario().in_map_units() == Scenario()


def test_given_metres_are_converted_and_the_identity_is_the_declared_one(tmp_path: Path
                                                                         ) -> None:
    p = tmp_path / "m.toml"
    p.write_text('[world]\nlength_unit = "m"\n[vehicle]\nspeed = 3.0\nwheelbase = 0.29\n'
                 '[network]\ncoverage_range = 120.0\n[reference]\nstep = 5.0\n')
    sc = load_scenario(p)
    mu = sc.in_map_units()
    assert mu.world.length_unit == "map"
    got = (mu.vehicle.speed, mu.vehicle.wheelbase, mu.network.coverage_range, mu.reference.step)
    assert got == (3.0 / 10, 0.29 / 10, 120.0 / 10, 5.0 / 10)  # one division, as documented
    assert mu.vehicle.radius == Scenario().vehicle.radius  # a default stays a default
    assert mu.content_hash != sc.content_hash  # records keep the declared scenario's hash
    assert METRES_PER_MAP_UNIT == 10.0


def test_switching_the_unit_keeps_the_quantities() -> None:
    base = Scenario().with_overrides({"vehicle.speed": 0.25})
    m = base.with_overrides({"world.length_unit": "m"})
    assert m.vehicle.speed == 2.5
    back = m.with_overrides({"world.length_unit": "map"})
    assert back.vehicle.speed == 0.25
