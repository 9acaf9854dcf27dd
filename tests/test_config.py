"""Tests of the validated scenario configuration."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path
from typing import Any

import pytest

from emcsim.config import (
    ConfigError,
    CostConfig,
    LibraryConfig,
    MpcConfig,
    NetworkConfig,
    ReferenceConfig,
    Scenario,
    VehicleConfig,
    WorldConfig,
    load_scenario,
    parse_literal,
)

SECTIONS = (WorldConfig, ReferenceConfig, VehicleConfig, LibraryConfig, CostConfig, MpcConfig,
            NetworkConfig)


def _round_trip(s: Scenario) -> Scenario:
    return Scenario.from_dict(tomllib.loads(s.to_toml()))


def test_defaults_are_valid() -> None:
    s = Scenario()
    for cls in SECTIONS:
        cls()  # each section's defaults pass its own validation
    assert s.world == WorldConfig() and s.mpc == MpcConfig()
    assert s.library.K <= s.library.branches ** s.library.segments
    assert s.library.steer_range <= s.vehicle.max_steer


def test_sections_are_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        MpcConfig().c = 3  # type: ignore[misc]


def test_toml_round_trip_defaults() -> None:
    s = Scenario()
    back = _round_trip(s)
    assert back == s
    assert back.content_hash == s.content_hash


def test_toml_round_trip_non_defaults() -> None:
    s = Scenario(
        name='odd "name" \\ with é', seed=12345, version=3,
        world=WorldConfig(map_id=878, obstacle_min_size=0.1 + 0.2, obstacle_max_size=0.4),
        cost=CostConfig(weights_far=(1e-5, 0.1, 2.0, 3.0, 4.0, 1e300)),
        library=LibraryConfig(K=7, selection="first", steer_range=1 / 3),
        vehicle=VehicleConfig(max_steer=0.5),
        mpc=MpcConfig(c=1, replan_period_s=0.02),
    )
    back = _round_trip(s)
    assert back == s
    assert back.content_hash == s.content_hash
    assert back.cost.weights_far == s.cost.weights_far
    assert isinstance(back.cost.weights_far, tuple)


def test_content_hash_changes_with_values_not_with_name() -> None:
    s = Scenario()
    assert s.content_hash == Scenario().content_hash
    assert len(s.content_hash) == 16 and int(s.content_hash, 16) >= 0
    assert Scenario(name="other").content_hash == s.content_hash
    assert Scenario(seed=1).content_hash != s.content_hash
    assert Scenario(mpc=MpcConfig(c=11)).content_hash != s.content_hash
    assert Scenario(world=WorldConfig(obstacle_max_size=0.1000001)).content_hash != s.content_hash


def test_int_given_for_float_is_accepted_as_float() -> None:
    v = VehicleConfig(speed=1)
    assert v.speed == 1.0 and isinstance(v.speed, float)
    assert Scenario(vehicle=v).content_hash == Scenario(
        vehicle=VehicleConfig(speed=1.0)).content_hash


def _raises(fn: Any, *fragments: str) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        fn()
    msg = str(info.value)
    for f in fragments:
        assert f in msg, f"{f!r} not in {msg!r}"
    return info.value


def test_unknown_keys() -> None:
    _raises(lambda: WorldConfig.from_dict({"map_id": 3, "obstacels": 4}), "world.obstacels",
            "unknown key", "n_obstacles")
    _raises(lambda: Scenario.from_dict({"wrold": {}}), "wrold", "unknown key")
    _raises(lambda: Scenario.from_dict({"mpc": {"cc": 5}}), "mpc.cc", "unknown key")
    _raises(lambda: Scenario.from_dict({"mpc": 5}), "mpc", "5", "not a table")


@pytest.mark.parametrize(("section", "key", "value", "shown"), [
    ("world", "map_id", "3", "'3'"),           # string for int
    ("world", "n_obstacles", True, "True"),     # bool for int
    ("library", "K", 10.0, "10.0"),             # float for int
    ("mpc", "c", 2.5, "2.5"),
    ("vehicle", "speed", "fast", "'fast'"),     # string for float
    ("vehicle", "speed", False, "False"),       # bool for float
    ("vehicle", "speed", float("nan"), "nan"),  # not finite
    ("library", "selection", 3, "3"),           # int for str
    ("library", "selection", "best", "'best'"),  # not a choice
    ("cost", "weights_far", 1.0, "1.0"),        # scalar for list
])
def test_wrong_type(section: str, key: str, value: Any, shown: str) -> None:
    _raises(lambda: Scenario.from_dict({section: {key: value}}), f"{section}.{key}", shown)


@pytest.mark.parametrize(("section", "key", "value", "shown"), [
    ("world", "n_obstacles", 401, "401"),
    ("world", "n_obstacles", -1, "-1"),
    ("world", "clear_radius", 3.1, "3.1"),  # lengths allow metre-declared districts
    ("vehicle", "speed", 0.0, "0.0"),
    ("library", "H", 65, "65"),
    ("mpc", "c", 0, "0"),
    ("reference", "goal_bias", 1.5, "1.5"),
])
def test_out_of_range(section: str, key: str, value: Any, shown: str) -> None:
    err = _raises(lambda: Scenario.from_dict({section: {key: value}}), f"{section}.{key}", shown,
                  "out of range")
    assert "allowed" in str(err)


def test_list_fields() -> None:
    _raises(lambda: CostConfig(weights_far=(1.0, 2.0)), "cost.weights_far", "[1.0, 2.0]",
            "2 values", "exactly 6")
    _raises(lambda: CostConfig(weights_near=(1.0,) * 7), "cost.weights_near", "7 values")
    _raises(lambda: CostConfig(weights_far=(1.0, "x", 1.0, 1.0, 1.0, 1.0)), "cost.weights_far[1]",
            "'x'")
    _raises(lambda: CostConfig(weights_far=(1.0, 1.0, 1.0, -2.0, 1.0, 1.0)),
            "cost.weights_far[3]", "-2.0", "out of range")
    # An integer list refuses a float element.
    _raises(lambda: Scenario.from_dict({"network": {"capacities": [10, 2.5]}}),
            "network.capacities[1]", "2.5")


def test_top_level_fields() -> None:
    _raises(lambda: Scenario(seed=-1), "seed", "-1")
    _raises(lambda: Scenario(version=1.5), "version", "1.5")
    _raises(lambda: Scenario(name=3), "name", "3")
    _raises(lambda: Scenario(world={"map_id": 3}), "world", "WorldConfig")


def test_cross_field_checks() -> None:
    _raises(lambda: WorldConfig(obstacle_min_size=0.2, obstacle_max_size=0.1),
            "world.obstacle_min_size", "0.2", "obstacle_max_size", "0.1")
    _raises(lambda: LibraryConfig(K=126, branches=5, segments=3), "library.K", "126", "125")
    LibraryConfig(K=125, branches=5, segments=3)  # the boundary is allowed
    _raises(lambda: LibraryConfig(K=1, segments=5, H=4), "library.segments", "5", "library.H")
    _raises(lambda: Scenario(library=LibraryConfig(steer_range=0.5)), "library.steer_range",
            "0.5", "vehicle.max_steer", "0.34")
    Scenario(library=LibraryConfig(steer_range=0.5), vehicle=VehicleConfig(max_steer=0.5))


def test_parse_literal() -> None:
    assert parse_literal("20") == 20
    assert parse_literal("0.5") == 0.5
    assert parse_literal("true") is True
    assert parse_literal("[1, 2.5]") == [1, 2.5]
    assert parse_literal('"first"') == "first"
    assert parse_literal("first") == "first"


def test_with_overrides() -> None:
    s = Scenario()
    t = s.with_overrides({"mpc.c": "20", "cost.weights_far": "[1, 2, 3, 4, 5, 6]",
                          "library.selection": "first", "world.obstacle_max_size": "0.2",
                          "seed": "7", "name": "x"})
    assert t.mpc.c == 20 and isinstance(t.mpc.c, int)
    assert t.cost.weights_far == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    assert all(isinstance(w, float) for w in t.cost.weights_far)
    assert t.library.selection == "first"
    assert t.world.obstacle_max_size == 0.2
    assert t.seed == 7 and t.name == "x"
    assert s.mpc.c == 10, "the original is unchanged"
    assert s.with_overrides({"mpc.c": 20}) == s.with_overrides({"mpc.c": "20"})
    assert s.with_overrides({}) == s


def test_with_overrides_errors() -> None:
    s = Scenario()
    _raises(lambda: s.with_overrides({"mpc.c": "true"}), "mpc.c", "True")
    _raises(lambda: s.with_overrides({"mpc.c": "1.5"}), "mpc.c", "1.5")
    _raises(lambda: s.with_overrides({"mpc.zzz": "1"}), "mpc.zzz", "unknown key")
    _raises(lambda: s.with_overrides({"foo.bar": "1"}), "foo.bar", "unknown key")
    _raises(lambda: s.with_overrides({"library.K": "2000"}), "library.K", "2000")


def test_load_scenario(tmp_path: Path) -> None:
    s = Scenario(name="file", mpc=MpcConfig(c=3))
    p = tmp_path / "s.toml"
    p.write_text(s.to_toml())
    assert load_scenario(p) == s
    assert load_scenario(str(p)) == s


def test_load_scenario_partial_file_uses_defaults(tmp_path: Path) -> None:
    p = tmp_path / "s.toml"
    p.write_text('name = "partial"\n[mpc]\nc = 4\n')
    s = load_scenario(p)
    assert s.mpc.c == 4 and s.mpc.max_ticks == MpcConfig().max_ticks and s.world == WorldConfig()


def test_load_scenario_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[mpc\nc = 4\n")
    _raises(lambda: load_scenario(bad), str(bad), "malformed TOML")
    missing = tmp_path / "missing.toml"
    _raises(lambda: load_scenario(missing), str(missing), "cannot read")
    wrong = tmp_path / "wrong.toml"
    wrong.write_text('[world]\nmap_id = "x"\n')
    _raises(lambda: load_scenario(wrong), "world.map_id", "'x'")


def test_toml_round_trip_non_bmp_name() -> None:
    # JSON's surrogate-pair escapes (\\ud83d...) are not valid TOML; the writer must avoid them.
    s = Scenario(name="map \U0001f600 \u00e9 tab")
    assert _round_trip(s) == s


def test_toml_writer_escapes_control_characters() -> None:
    # names are printable (issue 10), but the writer still escapes what TOML requires
    from emcsim.validation import dict_to_toml

    for text in ("a\x7fb", "tab\there", "x\u001b[2J", "\U0001f600"):
        assert tomllib.loads(dict_to_toml({"v": text}))["v"] == text
    for name in ("a\x7fb", "tab\there"):
        _raises(lambda n=name: Scenario(name=n), "name", "printable")
