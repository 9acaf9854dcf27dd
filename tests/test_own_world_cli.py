"""Malformed district files and settings, refused by ``emcsim run`` with exit 2 and one line."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
from helpers import box, small_district

from emcsim.cli import main


def _feature(role: str, geometry: dict, **props) -> dict:
    return {"type": "Feature", "properties": {"role": role, **props}, "geometry": geometry}


def _with(change):
    def make() -> dict:
        doc = small_district()
        change(doc)
        return doc
    return make


def _add(*features):
    return _with(lambda d: d["features"].extend(copy.deepcopy(list(features))))


def _set(key, value):
    return _with(lambda d: d.update({key: value}))


def _meta(key, value):
    return _with(lambda d: d["emcsim"].update({key: value}))


def _feat(i, **changes):
    def change(d):
        d["features"][i].update(changes)
    return _with(change)


def _props(i, **changes):
    def change(d):
        d["features"][i]["properties"].update(changes)
    return _with(change)


def _drop(i):
    return _with(lambda d: d["features"].pop(i))


BOWTIE = {"type": "Polygon", "coordinates": [[[2, 20], [10, 28], [10, 20], [2, 28], [2, 20]]]}
WALL = {"type": "Polygon", "coordinates": box(18, 0, 22, 40)}

#: (case, document maker or raw text, extra --set, words the one line must hold)
CASES = [
    ("not JSON", "{ not json", [], ["not a GeoJSON file"]),
    ("not a FeatureCollection", _set("type", "Feature"), [], ["'Feature'", "FeatureCollection"]),
    ("no emcsim member", _with(lambda d: d.pop("emcsim")), [], ["'emcsim' is missing"]),
    ("unknown unit", _meta("unit", "furlong"), [], ["emcsim.unit", "'furlong'", "'m'"]),
    ("bad extent", _meta("extent", [0, 0, -1, 40]), [], ["emcsim.extent", "xmin < xmax"]),
    ("features not a list", _set("features", {}), [], ["features", "a list of Features"]),
    ("unknown role", _props(0, role="tree"), [], ["properties.role", "'tree'", "'obstacle'"]),
    ("obstacle is a point", _feat(0, geometry={"type": "Point", "coordinates": [1, 1]}), [],
     ["features[0]", "'Point'", "Polygon"]),
    ("self-intersecting polygon", _add(_feature("obstacle", BOWTIE)), [],
     ["features[4]", "not valid", "Self-intersection"]),
    ("polygon leaves the extent",
     _add(_feature("obstacle", {"type": "Polygon", "coordinates": box(30, 30, 50, 38)})), [],
     ["features[4]", "leaves emcsim.extent"]),
    ("start inside an obstacle", _feat(1, geometry={"type": "Point", "coordinates": [20, 20]}),
     [], ["start (20, 20) m", "inside an obstacle"]),  # as the file wrote it
    ("goal outside the extent", _feat(2, geometry={"type": "Point", "coordinates": [45, 35]}),
     [], ["(45, 35) m is outside emcsim.extent"]),
    ("two starts", _add(_feature("start", {"type": "Point", "coordinates": [6, 6]})), [],
     ["a second start"]),
    ("no goal", _drop(2), [], ["has no goal"]),
    ("route line through a building",
     _add(_feature("route", {"type": "LineString", "coordinates": [[5, 20], [35, 20]]},
                   route="x")), [], ["route 'x' crosses an obstacle"]),
    ("site capacity zero", _props(3, capacity=0), [], ["properties.capacity", "0",
                                                       "positive integer"]),
    ("duplicate site names",
     _add(_feature("site", {"type": "Point", "coordinates": [35, 5]}, name="a")), [],
     ["properties.name", "'a'", "unique"]),
    ("bad heading", _props(1, heading="north"), [], ["properties.heading", "'north'"]),
    ("no collision-free path", _add(_feature("obstacle", WALL)), [],
     ["reference.inflation", "not connected"]),
    ("unknown site name", None, ["network.placement='sites'", "network.sites=['roof']"],
     ["network.sites", "'roof'", "'a'"]),
    ("more servers than sites", None, ["network.placement='sites'", "network.n_servers=3"],
     ["network.n_servers", "3", "at most 1"]),
]


def _scenario(tmp_path: Path, source: str = "d.geojson") -> Path:
    p = tmp_path / "s.toml"
    p.write_text(f'[world]\nkind = "file"\nsource = "{source}"\nlength_unit = "m"\n'
                 '[reference]\niterations = 500\nstep = 2.0\nrewire_radius = 6.0\n'
                 '[mpc]\nmax_ticks = 5\n[network]\nrequest_model = "anytime"\n')
    return p


@pytest.mark.parametrize("case, doc, sets, words", CASES, ids=[c[0] for c in CASES])
def test_a_bad_district_is_refused_with_one_line(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str],
                                                 case, doc, sets, words) -> None:
    text = doc if isinstance(doc, str) else json.dumps((doc or small_district)())
    (tmp_path / "d.geojson").write_text(text)
    argv = ["run", str(_scenario(tmp_path)), "--episodes", "1", "--controller", "empc"]
    for s in sets:
        argv += ["--set", s]
    rc = main(argv)
    _, err = capsys.readouterr()
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], (w, lines[0])


def test_a_source_outside_the_scenario_folder_is_refused(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    inner = tmp_path / "inner"
    inner.mkdir()
    (tmp_path / "d.geojson").write_text(json.dumps(small_district()))
    rc = main(["run", str(_scenario(inner, "../d.geojson")), "--episodes", "1"])
    _, err = capsys.readouterr()
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert "world.source" in err and "leaves the folder" in err


def test_a_valid_district_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "d.geojson").write_text(json.dumps(small_district()))
    rc = main(["run", str(_scenario(tmp_path)), "--episodes", "1", "--controller", "empc",
               "--set", "network.placement='sites'"])
    out, err = capsys.readouterr()
    assert rc == 0, err
