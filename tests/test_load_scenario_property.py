"""Property: any TOML document built from the schema's own keys, with random values of random
types, either loads as a valid Scenario or raises ConfigError, and nothing else (issue 10)."""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import math
import warnings
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from emcsim.config import ConfigError, Scenario, load_scenario
from emcsim.config_sections import SECTIONS

FIELDS = {name: [f.name for f in dataclasses.fields(cls)] for name, cls in SECTIONS.items()}
DOTTED = [f"{s}.{k}" for s, ks in FIELDS.items() for k in ks]
SWEEP_KEYS = ["axes", "mode", "replications", "controllers"]


def _toml_str(s: str) -> str:
    return json.dumps(s, ensure_ascii=True).replace("\\/", "/")


def _toml(v) -> str:
    """A TOML literal (inline tables and arrays of anything)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, dt.datetime | dt.date | dt.time):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_str(k)} = {_toml(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.integers(min_value=-3, max_value=3000),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-2.0, max_value=2.0),
    st.text(max_size=12),
    st.sampled_from(["none", "history", "fifo", "mm1", "anytime", "voronoi", "mpc", "empc",
                     "zip", "product", "icy", "../x", "/tmp/x", "a/b"]),
    st.datetimes(min_value=dt.datetime(1970, 1, 1), max_value=dt.datetime(2100, 1, 1)),
    st.dates(min_value=dt.date(1970, 1, 1), max_value=dt.date(2100, 1, 1)),
)
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=6),
    st.dictionaries(st.sampled_from(["c", "x", "mode", *FIELDS["mpc"]]), inner, max_size=3)),
    max_leaves=12)
keys_of_axes = st.one_of(
    st.sampled_from(DOTTED),
    st.lists(st.sampled_from(DOTTED), min_size=2, max_size=3).map(",".join),
    st.sampled_from(["name", "seed", "mpc", "bogus.key", "", " network.latency", "sweep.mode"]),
)


@st.composite
def documents(draw) -> str:
    lines = []
    for key in draw(st.lists(st.sampled_from(["name", "version", "seed", "bogus"]),
                             unique=True, max_size=3)):
        lines.append(f"{key} = {_toml(draw(values))}")
    for section in draw(st.lists(st.sampled_from(sorted(FIELDS)), unique=True, max_size=4)):
        lines.append(f"[{section}]")
        pool = FIELDS[section] + ["unknown_key"]
        for key in draw(st.lists(st.sampled_from(pool), unique=True, max_size=4)):
            lines.append(f"{key} = {_toml(draw(values))}")
    if draw(st.booleans()):
        lines.append("[sweep]")
        for key in draw(st.lists(st.sampled_from(SWEEP_KEYS[1:]), unique=True, max_size=3)):
            lines.append(f"{key} = {_toml(draw(values))}")
        if draw(st.booleans()):
            lines.append("[sweep.axes]")
            for key in draw(st.lists(keys_of_axes, unique=True, max_size=3)):
                axis = draw(st.one_of(st.lists(values, max_size=4), values))
                lines.append(f"{_toml_str(key)} = {_toml(axis)}")
    return "\n".join(lines) + "\n"


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(text=documents())
def test_random_documents_load_or_raise_config_error(tmp_path: Path, text: str) -> None:
    p = tmp_path / "random.toml"
    p.write_text(text)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sc = load_scenario(p)
    except ConfigError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg, msg
        return
    assert isinstance(sc, Scenario)
    assert load_scenario(p) == sc  # a valid document loads the same every time
