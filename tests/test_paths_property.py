"""Confinement of path-like fields, as a property (issue 21, group 1).

Random values of ``world.source`` (absolute, ``..``, symlinks in and out, devices, FIFOs,
directories, missing files) are given three ways: fixed in a scenario file, on a sweep
axis in a file, and through ``--set``. The property, each way: the value is refused with
one line naming the field, or it is accepted and then every value the scenario and its
cells hold is the absolute, fully resolved path of a regular file inside the scenario
file's folder, and it is the file the value names *relative to that folder* (the working
directory is elsewhere). Conversely a value that names a regular file inside the folder is
accepted. Nothing blocks (a FIFO is never opened for reading): each example has 2 s.
"""

from __future__ import annotations

import argparse
import os
import stat
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from emcsim.commands import _scenario
from emcsim.config import ConfigError, load_scenario
from emcsim.validation import dict_to_toml

PARTS = [".", "..", "sub", "d.geojson", "e.geojson", "in", "up", "dev", "fifo", "dir",
         "outside.geojson", "sub_link", "top_link", "missing.geojson", "~", "", "loop"]
PREFIXES = ["", "/", "./", "../", "{root}/", "{top}/", "/dev/", "/etc/", "{root}/sub/../"]


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    top = tmp_path_factory.mktemp("paths").resolve()
    root = top / "root"
    (root / "sub").mkdir(parents=True)
    (root / "dir").mkdir()
    (top / "elsewhere").mkdir()
    for p in (root / "d.geojson", root / "sub" / "e.geojson", top / "outside.geojson",
              top / "elsewhere" / "d.geojson"):
        p.write_text("{}")
    (root / "in").symlink_to("d.geojson")
    (root / "up").symlink_to(top / "outside.geojson")
    (root / "dev").symlink_to("/dev/zero")
    (root / "sub_link").symlink_to("sub")
    (root / "top_link").symlink_to(top)
    (root / "loop").symlink_to(root / "loop")
    os.mkfifo(root / "fifo")
    (root / "base.toml").write_text(dict_to_toml({"world": {"kind": "file",
                                                            "source": "d.geojson"}}))
    return top, root


values = st.builds(lambda pre, parts: pre + "/".join(parts), st.sampled_from(PREFIXES),
                   st.lists(st.sampled_from(PARTS), min_size=1, max_size=4))


def _expected(root: Path, value: str) -> Path | None:
    """The file ``value`` names relative to ``root`` if it is a regular file inside it."""
    try:
        target = (root / value).resolve()
    except (OSError, RuntimeError):
        return None
    if not target.is_relative_to(root) or not value:
        return None
    try:
        return target if stat.S_ISREG(os.stat(target).st_mode) else None
    except OSError:
        return None


def _sources(sc) -> list[str]:
    return [sc.world.source] + [c.world.source for _, c in sc.cells()]


def _check(outcome, root: Path, value: str, base: str | None = None) -> None:
    """``base``: the scenario's own value when ``value`` is only on its sweep axis (the
    fixed value the axis replaces: confined too, and the base keeps it)."""
    want = _expected(root, value)
    if isinstance(outcome, ConfigError):
        msg = str(outcome)
        assert len(msg.splitlines()) == 1 and "world.source" in msg, msg
        assert want is None, (value, msg)  # a good file inside the folder is accepted
        return
    assert want is not None, (value, _sources(outcome))
    for k, v in enumerate(_sources(outcome)):
        p = Path(v)
        assert p.is_absolute() and p == p.resolve(), v
        assert p.is_relative_to(root), v
        assert stat.S_ISREG(os.stat(p).st_mode), v
        assert p == (want if k or base is None else _expected(root, base)), (value, v, want)


def _run(fn):
    try:
        return fn()
    except ConfigError as exc:
        return exc


@settings(max_examples=120, deadline=2000,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(value=values)
def test_world_source_is_confined_fixed_swept_and_set(tree, value: str) -> None:
    top, root = tree
    value = value.format(root=root, top=top)
    if "\x00" in value:
        return
    cwd = os.getcwd()
    os.chdir(top / "elsewhere")  # a relative value must not resolve here
    try:
        fixed = root / "fixed.toml"
        fixed.write_text(dict_to_toml({"world": {"kind": "file", "source": value}}))
        _check(_run(lambda: load_scenario(fixed)), root, value)

        swept = root / "swept.toml"
        swept.write_text(dict_to_toml({
            "world": {"kind": "file", "source": "d.geojson"},
            "sweep": {"replications": 1, "axes": {"world.source": [value]}}}))
        _check(_run(lambda: load_scenario(swept)), root, value, base="d.geojson")

        args = argparse.Namespace(scenario=root / "base.toml", set=[f"world.source={value}"],
                                  map=None)
        _check(_run(lambda: _scenario(args)), root, value)
    finally:
        os.chdir(cwd)


def test_the_property_sees_both_outcomes(tree) -> None:
    """The examples above can fail: one value of each kind, checked by hand."""
    top, root = tree
    assert _expected(root, "sub/../in") == root / "d.geojson"
    assert _expected(root, "up") is None and _expected(root, "fifo") is None
    sc = load_scenario(root / "base.toml")
    assert sc.world.source == str(root / "d.geojson")
    (root / "bad.toml").write_text(dict_to_toml({"world": {"kind": "file",
                                                           "source": "top_link/outside.geojson"}}))
    with pytest.raises(ConfigError, match="leaves"):
        load_scenario(root / "bad.toml")
    # fixed and also swept: the cells take the axis's file, the base keeps its own (a
    # value the generator reaches only now and then; it failed the check before)
    (root / "both.toml").write_text(dict_to_toml({
        "world": {"kind": "file", "source": "d.geojson"},
        "sweep": {"replications": 1, "axes": {"world.source": ["sub/e.geojson"]}}}))
    _check(load_scenario(root / "both.toml"), root, "sub/e.geojson", base="d.geojson")
