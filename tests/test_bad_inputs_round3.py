"""Table-driven bad input, third round (issue 21), one table per group of the issue.

Every case must exit 2 with exactly one line on stderr naming what was typed, no
traceback, the existing store's bytes unchanged (sha256), no new store or other file in
the folder, and (groups 1-5) the refusal within 2 s of the call: no case runs an episode
before it is refused. The groups: 1 paths, 2 bounded pre-work, 3 numbers, 4 outputs,
5 silently ignored inputs, 9 messages that name what was typed (6 Dask and 7 endings
are in tests/test_endings.py, 8 the Python API in tests/test_api_arguments.py).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import time
from pathlib import Path
from typing import NamedTuple

import pytest
from helpers import check_one_line_exit_2, small_district

from emcsim.cli import main


class Case(NamedTuple):
    group: int
    argv: tuple[str, ...]
    names: tuple[str, ...]  # each must appear in the error line


def _c(group: int, argv: str, *names: str) -> Case:
    return Case(group, tuple(argv.split("|")), names)


SW = "sweep|{F}/{0}|--store|{good}"
RUN = "run|{F}/{0}"
CASES: dict[str, Case] = {
    # 1. paths: fixed, swept, --set; confined to the scenario's folder; regular files only
    "source absolute outside": _c(1, "run|{F}/abs.toml", "world.source", "leaves"),
    "source with ..": _c(1, "run|{F}/up.toml", "world.source", "leaves the folder"),
    "source a symlink out": _c(1, "run|{F}/link_out.toml", "world.source", "leaves"),
    "source a FIFO": _c(1, "run|{F}/fifo.toml", "world.source", "a FIFO"),
    "source /dev/zero": _c(1, "run|{F}/devzero.toml", "world.source", "/dev/zero", "leaves"),
    "source a symlink to /dev/zero": _c(1, "run|{F}/link_dev.toml", "world.source", "leaves"),
    "source a directory": _c(1, "run|{F}/dir.toml", "world.source", "directory"),
    "source missing": _c(1, "run|{F}/missing.toml", "world.source", "cannot read"),
    "source a symlink loop": _c(1, "run|{F}/loop.toml", "world.source"),
    "source over the size limit": _c(1, "run|{F}/big.toml", "world.source", "bytes"),
    "source with a NUL": _c(1, "run|{F}/nul.toml", "world.source", "NUL"),
    "swept source absolute": _c(1, "sweep|{F}/axis_abs.toml|--store|{good}",
                                "sweep.axes.world.source[1]", "leaves"),
    "swept source ..": _c(1, "sweep|{F}/axis_up.toml|--store|{new}",
                          "sweep.axes.world.source[0]", "leaves"),
    "swept source a FIFO": _c(1, "sweep|{F}/axis_fifo.toml|--store|{new}",
                              "sweep.axes.world.source[1]", "FIFO"),
    "swept source in a multi-field axis": _c(1, "sweep|{F}/axis_multi.toml|--store|{good}",
                                             "sweep.axes.world.kind,world.source[1]",
                                             "leaves"),
    "--set source /etc/passwd": _c(1, "run|{F}/good_district.toml|--set|world.source="
                                      "/etc/passwd", "--set world.source", "leaves"),
    "--set source ..": _c(1, "run|{F}/good_district.toml|--set|world.source=../x.geojson",
                          "--set world.source", "leaves"),
    "library --set source /etc/passwd": _c(1, "library|--scenario|{F}/good_district.toml|--set|"
                                              "world.source=/etc/passwd|-o|{F}/l.png",
                                              "--set world.source", "leaves"),
    "library --set source ..": _c(1, "library|--scenario|{F}/good_district.toml|--set|"
                                     "world.source=../x.geojson|-o|{F}/l.png",
                                  "--set world.source", "leaves"),
    "--set source a FIFO": _c(1, "run|{F}/good_district.toml|--set|world.source=fifo",
                              "--set world.source", "FIFO"),
    "--set source a device link": _c(1, "run|{F}/good_district.toml|--set|world.source="
                                        "zero", "--set world.source", "leaves"),
    "--set source quoted TOML": _c(1, "run|{F}/good_district.toml|--set|"
                                      "world.source=\"/dev/zero\"", "--set world.source"),
    "--set source replacing an axis": _c(1, "sweep|{F}/axis_good.toml|--store|{good}|--set|"
                                            "world.source=/etc/hosts", "--set world.source"),
    "map --set source, no scenario": _c(1, "map|--set|world.kind='file'|--set|world.source="
                                           "/etc/passwd|-o|{tmp}/m.png", "--set world.source",
                                        "working directory"),
    "scenario file a FIFO": _c(1, "run|{F}/fifo", "cannot read", "FIFO"),
    "scenario file /dev/zero": _c(1, "run|/dev/zero", "cannot read", "character device"),
    "import osm of /dev/zero": _c(1, "import|osm|/dev/zero|--bbox|24.94,60.16,24.95,60.17|-o|"
                                     "{tmp}/d.geojson", "EXTRACT", "character device"),
    "import sumo-demand of a FIFO": _c(1, "import|sumo-demand|{F}/fifo|--flow-per-min|5|"
                                          "--duration|10|-o|{tmp}/d.rou.xml", "DISTRICT",
                                       "FIFO"),
    "plan with a swept source outside": _c(1, "plan|{F}/axis_abs.toml|--max-cost|10",
                                           "sweep.axes.world.source[1]"),
    # 2. bounded pre-work: refused under a second, naming the limit
    "64^8 candidates": _c(2, RUN.format("lib.toml", F="{F}"), "library.branches",
                          "100000 candidates"),
    "dispersion work": _c(2, RUN.format("lib_work.toml", F="{F}"), "library.K", "1e+10"),
    "omega 10^6": _c(2, RUN.format("omega.toml", F="{F}"), "prior.omega", "1000000"),
    "omega 10^6 as an axis": _c(2, SW.format("omega_axis.toml", F="{F}", good="{good}"),
                                "sweep.axes.prior.omega", "20000"),
    "RRT* 200000 iterations": _c(2, RUN.format("rrt.toml", F="{F}"), "reference.iterations",
                                 "50000"),
    "10^7 ticks of local samples": _c(2, RUN.format("ticks.toml", F="{F}"), "mpc.max_ticks",
                                      "local samples"),
    "local samples over the cars": _c(2, "run|{F}/good.toml|--set|network.agents=1000|--set|"
                                         "mpc.max_ticks=100000", "--set", "local samples"),
    "district of 60000 vertices": _c(2, RUN.format("many_district.toml", F="{F}"),
                                     "many.geojson", "50000 vertices"),
    "district of 60000 vertices into a new store": _c(
        2, "sweep|{F}/many_district.toml|--store|{new}", "50000 vertices"),
    "district nested 100000 deep": _c(2, RUN.format("deep_district.toml", F="{F}"),
                                      "deep.geojson", "nested"),
    # 3. numbers
    "site capacity 10^30": _c(3, RUN.format("cap_district.toml", F="{F}"),
                              "properties.capacity", "100000"),
    "site capacity 10^30 into a new store": _c(3, "sweep|{F}/cap_district.toml|--store|{new}",
                                               "properties.capacity"),
    "NaN vertex": _c(3, RUN.format("nan_district.toml", F="{F}"), "NaN"),
    "Infinity vertex": _c(3, RUN.format("inf_district.toml", F="{F}"), "Infinity"),
    "1e999 vertex": _c(3, RUN.format("huge_district.toml", F="{F}"), "coordinate", "inf"),
    "capacity 10^30 in the scenario": _c(3, "run|{F}/good.toml|--set|"
                                            "network.capacities=[1000000000000000000000000000000]",
                                         "network.capacities[0]"),
    "--seed 2^63": _c(3, "run|{F}/good.toml|--seed|9223372036854775808", "--seed"),
    "--map 2^31": _c(3, "run|{F}/good.toml|--map|2147483648", "--map", "world.map_id"),
    "--map negative on sweep": _c(3, SW.format("good.toml", F="{F}", good="{good}")
                                  + "|--map|-1", "--map"),
    "--worker-wait 0": _c(3, SW.format("good.toml", F="{F}", good="{good}")
                          + "|--scheduler|tcp://127.0.0.1:1|--worker-wait|0", "--worker-wait"),
    "--task-seconds 0": _c(3, SW.format("good.toml", F="{F}", good="{good}")
                           + "|--task-seconds|0", "--task-seconds"),
    "study --capacities 10^30": _c(3, "study|--capacities|10,1000000000000000000000000000000|"
                                      "-o|{tmp}/s.png", "--capacities"),
    # 4. outputs checked before work
    "plot -o f.txt": _c(4, "plot|{good}|--figure|7|-o|{tmp}/f.txt", "-o/--output", "'.txt'"),
    "study -o s.txt": _c(4, "study|-o|{tmp}/s.txt", "-o/--output", "'.txt'"),
    "map -o m.jpgx": _c(4, "map|160|-o|{tmp}/m.jpgx", "-o/--output", "'.jpgx'"),
    "map -o without a suffix": _c(4, "map|160|-o|{tmp}/m", "-o/--output", "has no suffix"),
    "library -o l.txt": _c(4, "library|-o|{tmp}/l.txt", "-o/--output"),
    "animate -o a.png": _c(4, "animate|{F}/good.toml|-o|{tmp}/a.png", "-o/--output", ".gif"),
    "plan -o p.txt": _c(4, "plan|{F}/plan.toml|--max-cost|10|-o|{tmp}/p.txt", "-o/--output"),
    "plan --report r.png": _c(4, "plan|{F}/plan.toml|--max-cost|10|--report|{tmp}/r.png",
                              "--report", ".md"),
    "map -o /dev/null": _c(4, "map|160|-o|/dev/null", "-o/--output", "character device"),
    "map -o a FIFO": _c(4, "map|160|-o|{F}/fifo", "-o/--output", "FIFO"),
    "--store /dev/null": _c(4, "sweep|{F}/good.toml|--store|/dev/null", "--store",
                            "character device"),
    "--store a FIFO": _c(4, "sweep|{F}/good.toml|--store|{F}/fifo", "--store", "FIFO"),
    "plan --store /dev/null": _c(4, "plan|{F}/plan.toml|--max-cost|10|--store|/dev/null",
                                 "--store", "character device"),
    "plan --store a directory": _c(4, "plan|{F}/plan.toml|--max-cost|10|--store|{F}/dir",
                                   "--store", "directory"),
    "plan --store in a file's folder": _c(4, "plan|{F}/plan.toml|--max-cost|10|--store|"
                                             "{F}/plain/s.db", "--store", "not a directory"),
    "export STORE a FIFO": _c(4, "export|{F}/fifo|-o|{tmp}/x.csv", "STORE", "FIFO"),
    "plot --store /dev/null": _c(4, "plot|--store|/dev/null|--figure|7|-o|{tmp}/f.png",
                                 "--store", "character device"),
    "import osm -o d.png": _c(4, "import|osm|{F}/d.geojson|--bbox|24.94,60.16,24.95,60.17|-o|"
                                 "{tmp}/d.png", "-o/--output", ".geojson"),
    "export -o /dev/null": _c(4, "export|{good}|-o|/dev/null|--format|csv", "-o/--output"),
    # 5. silently ignored inputs
    "source with kind random": _c(5, RUN.format("source_random.toml", F="{F}"),
                                  "world.source", "world.kind = 'random'"),
    "source with kind grid": _c(5, RUN.format("source_grid.toml", F="{F}"), "world.source",
                                "'grid'"),
    "--until-ci on a sweep": _c(5, "run|{F}/good.toml|--controller|mpc|--until-ci|0.1",
                                "--until-ci", "sweep"),
    "--until-ci with both controllers": _c(5, "run|{F}/plan.toml|--until-ci|0.1",
                                           "--until-ci", "both controllers"),
    "--set =5": _c(5, "run|{F}/good.toml|--set|=5", "--set", "'=5'", "no key"),
    "--set  =5": _c(5, "run|{F}/good.toml|--set| =5", "--set", "no key"),
    "--set a key twice": _c(5, "run|{F}/good.toml|--set|mpc.c=5|--set|mpc.c=6", "--set",
                            "mpc.c", "twice"),
    "--set an unknown key": _c(5, "run|{F}/good.toml|--set|mpc.cc=5", "--set mpc.cc",
                               "unknown key"),
    "plan --servers 1,,2": _c(5, "plan|{F}/plan.toml|--max-cost|10|--servers|1,,2",
                              "--servers", "empty entry"),
    "plan --servers 1,2,": _c(5, "plan|{F}/plan.toml|--max-cost|10|--servers|1,2,",
                              "--servers", "empty entry"),
    "plan --servers 1,1": _c(5, "plan|{F}/plan.toml|--max-cost|10|--servers|1,1",
                             "--servers", "twice"),
    "plan --maps 160,,161": _c(5, "plan|{F}/plan.toml|--max-cost|10|--maps|160,,161",
                               "--maps", "empty entry"),
    "plan --map 160,x": _c(5, "plan|{F}/plan.toml|--max-cost|10|--map|160,x", "--map", "'x'"),
    "plan --agents ,": _c(5, "plan|{F}/plan.toml|--max-cost|10|--agents|,", "--agents"),
    "study --capacities 10,,40": _c(5, "study|--capacities|10,,40|-o|{tmp}/s.png",
                                    "--capacities", "empty entry"),
    "--worker-wait without --scheduler": _c(5, SW.format("good.toml", F="{F}", good="{good}")
                                            + "|--worker-wait|5", "--worker-wait",
                                            "without --scheduler"),
    # 9. messages name what was typed
    "plan without a threshold": _c(9, "plan|{F}/plan.toml|--servers|0,1", "--max-cost"),
    "plan --max-pof out of reach": _c(9, "plan|{F}/plan.toml|--max-cost|10|--max-pof|0.001|"
                                         "--servers|0,1|--replications|2|--max-replications|4",
                                      "--max-pof", "--max-replications"),
    "plan --episodes typed": _c(9, "plan|{F}/plan.toml|--max-cost|10|--servers|0,1|"
                                   "--episodes|0", "--episodes"),
    "plan --max-replications below": _c(9, "plan|{F}/plan.toml|--max-cost|10|--servers|0,1|"
                                           "--replications|8|--max-replications|4",
                                        "--max-replications",
                                        "--replications"),
    "plan --confidence 1": _c(9, "plan|{F}/plan.toml|--max-cost|10|--servers|0,1|"
                                 "--confidence|1",
                              "--confidence"),
    "TOML with a BOM": _c(9, RUN.format("bom.toml", F="{F}"), "bom.toml", "byte-order mark"),
}


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _file_world(source: str) -> str:
    return f'[world]\nkind = "file"\nsource = "{source}"\nlength_unit = "m"\n'


AXES = "[mpc]\nmax_ticks = 20\n[sweep]\nreplications = 1\n[sweep.axes]\n"


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory):
    from emcsim.experiments.sweep import run_sweep

    top = tmp_path_factory.mktemp("round3")
    d = top / "f"
    d.mkdir()
    (top / "outside.geojson").write_text(json.dumps(small_district()))
    (d / "d.geojson").write_text(json.dumps(small_district()))
    (d / "d2.geojson").write_text(json.dumps(small_district(capacity=5)))
    os.mkfifo(d / "fifo")
    (d / "zero").symlink_to("/dev/zero")
    (d / "out").symlink_to(top / "outside.geojson")
    (d / "loop").symlink_to(d / "loop")
    (d / "dir").mkdir()
    (d / "plain").write_text("x")
    with open(d / "big.geojson", "wb") as fh:  # sparse: 17 MiB on paper, no disk
        fh.truncate(17 << 20)
    ring = [[20 + 10 * (k % 7) / 7, 20 + 10 * (k % 11) / 11] for k in range(60_000)]
    many = small_district()
    many["features"][0]["geometry"]["coordinates"] = [ring + [ring[0]]]
    (d / "many.geojson").write_text(json.dumps(many, separators=(",", ":")))
    (d / "deep.geojson").write_text("[" * 100_000 + "]" * 100_000)
    (d / "cap.geojson").write_text(json.dumps(small_district(capacity=10**30)))
    for name, bad in (("nan", "NaN"), ("inf", "Infinity"), ("huge", "1e999")):
        (d / f"{name}.geojson").write_text(json.dumps(small_district()).replace(
            "[5, 35]", f"[5, {bad}]"))
    for name, source in (("abs", str(top / "outside.geojson")), ("up", "../outside.geojson"),
                         ("link_out", "out"), ("fifo", "fifo"), ("devzero", "/dev/zero"),
                         ("link_dev", "zero"), ("dir", "dir"), ("missing", "nothing.geojson"),
                         ("loop", "loop"), ("big", "big.geojson"), ("nul", "d\\u0000.geojson"),
                         ("good_district", "d.geojson"), ("many_district", "many.geojson"),
                         ("deep_district", "deep.geojson"), ("cap_district", "cap.geojson"),
                         ("nan_district", "nan.geojson"), ("inf_district", "inf.geojson"),
                         ("huge_district", "huge.geojson")):
        (d / f"{name}.toml").write_text(_file_world(source) + "[mpc]\nmax_ticks = 5\n")
    world = _file_world("d.geojson")
    (d / "axis_abs.toml").write_text(world + AXES + f'"world.source" = ["d.geojson", '
                                     f'"{top / "outside.geojson"}"]\n')
    (d / "axis_up.toml").write_text(world + AXES + '"world.source" = ["../outside.geojson"]\n')
    (d / "axis_fifo.toml").write_text(world + AXES + '"world.source" = ["d.geojson", "fifo"]\n')
    (d / "axis_good.toml").write_text(world + AXES + '"world.source" = ["d.geojson", '
                                      '"d2.geojson"]\n')
    (d / "axis_multi.toml").write_text(AXES + '"world.kind,world.source" = [["random", ""], '
                                       '["file", "../outside.geojson"]]\n')
    (d / "lib.toml").write_text("[library]\nbranches = 64\nsegments = 8\nH = 64\n")
    (d / "lib_work.toml").write_text("[library]\nK = 20000\nbranches = 30\nsegments = 3\n")
    (d / "omega.toml").write_text('[prior]\nmode = "history"\nomega = 1000000\n')
    (d / "omega_axis.toml").write_text('[prior]\nmode = "history"\n' + AXES
                                       + '"prior.omega" = [60, 1000000]\n')
    (d / "rrt.toml").write_text("[reference]\niterations = 200000\n")
    (d / "ticks.toml").write_text("[mpc]\nmax_ticks = 10000000\n")
    (d / "source_random.toml").write_text('[world]\nsource = "d.geojson"\n')
    (d / "source_grid.toml").write_text('[world]\nkind = "grid"\nsource = "d.geojson"\n')
    (d / "bom.toml").write_bytes(b"\xef\xbb\xbf[world]\nmap_id = 3\n")
    (d / "plan.toml").write_text("[mpc]\nmax_ticks = 20\n[network]\nn_servers = 1\n")
    scenario = d / "good.toml"
    scenario.write_text('[mpc]\nmax_ticks = 20\n[network]\nn_servers = 0\n[sweep]\n'
                        'replications = 1\ncontrollers = ["mpc"]\n[sweep.axes]\n'
                        '"network.latency" = [0]\n')
    run_sweep(scenario, top / "good.db", workers=0, progress=False)
    _warm_up()
    yield d, top / "good.db"
    os.unlink(d / "fifo")


def _warm_up() -> None:
    """Import what the commands import, so that a case's time is its own refusal's."""
    import matplotlib.pyplot  # noqa: F401

    import emcsim.experiments.paired  # noqa: F401
    import emcsim.experiments.plan_eval  # noqa: F401
    import emcsim.experiments.plan_report  # noqa: F401
    import emcsim.experiments.report  # noqa: F401
    import emcsim.experiments.study  # noqa: F401
    import emcsim.plots.animate  # noqa: F401
    import emcsim.plots.paper  # noqa: F401
    import emcsim.plots.plan  # noqa: F401
    import emcsim.plots.study  # noqa: F401
    import emcsim.world.district  # noqa: F401


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_exits_2_with_one_line_within_2_s(case: str, files, tmp_path: Path,
                                                     capfd: pytest.CaptureFixture[str],
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    folder, stored = files
    c = CASES[case]
    good = tmp_path / "s.db"
    shutil.copy(stored, good)
    monkeypatch.chdir(tmp_path)
    before, listing = _sha(good), sorted(os.listdir(tmp_path))
    folder_listing = sorted(os.listdir(folder))
    env = {"F": str(folder), "good": str(good), "new": str(tmp_path / "new.db"),
           "tmp": str(tmp_path)}
    argv = [a.format(**env) for a in c.argv]
    capfd.readouterr()
    t0 = time.monotonic()
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code if isinstance(exc.code, int) else 1
    elapsed = time.monotonic() - t0
    _, err = capfd.readouterr()
    check_one_line_exit_2(rc, err, c.names, argv)
    assert _sha(good) == before
    assert sorted(os.listdir(tmp_path)) == listing  # no new store, -wal, -shm or temp file
    assert sorted(os.listdir(folder)) == folder_listing
    if c.group <= 5:  # the issue: every refusal of groups 1-5 within 2 s
        assert elapsed < 2.0, (case, elapsed)


def test_the_tables_have_60_cases_or_more() -> None:
    groups = {g: sum(c.group == g for c in CASES.values()) for g in (1, 2, 3, 4, 5, 9)}
    assert all(n >= 4 for n in groups.values()), groups
    assert len(CASES) >= 60


def test_a_fixed_and_swept_field_gets_one_note(tmp_path: Path,
                                               capfd: pytest.CaptureFixture[str]) -> None:
    """Group 5: the fixed value a sweep axis replaces is named, once (and not refused)."""
    import warnings

    from emcsim.config import load_scenario
    from emcsim.validation import ScenarioNote

    p = tmp_path / "s.toml"
    p.write_text("[network]\nn_servers = 3\n" + AXES + '"network.n_servers" = [1, 2]\n'
                 '"network.latency" = [0]\n')
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sc = load_scenario(p)
    notes = [w for w in caught if issubclass(w.category, ScenarioNote)]
    assert len(notes) == 1, [str(w.message) for w in caught]
    text = str(notes[0].message)
    assert "network.n_servers = 3" in text and "[1, 2]" in text and "not used" in text
    assert [c.network.n_servers for _, c in sc.cells()] == [1, 2]
    p.write_text(AXES + '"network.n_servers" = [1, 2]\n')  # swept only: no note
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        load_scenario(p)
    assert not [w for w in caught if issubclass(w.category, ScenarioNote)]


def test_the_map_option_is_named_in_its_note(tmp_path: Path) -> None:
    """Group 9: ``--map 160`` on a map sweep says ``--map:``, not ``--set:``."""
    import argparse

    from emcsim.commands import _scenario

    p = tmp_path / "s.toml"
    p.write_text(AXES + '"world.map_id" = [160, 878]\n')
    args = argparse.Namespace(scenario=p, set=["mpc.c=5"], map=160)
    sc = _scenario(args)
    assert args.note == "--map: world.map_id = 160 replaces the sweep axis world.map_id = " \
                        "[160, 878]"
    assert [c.world.map_id for _, c in sc.cells()] == [160]


def test_the_figure_suffixes_are_matplotlib_formats() -> None:
    """Group 4: every suffix the figure commands accept is one matplotlib writes."""
    from matplotlib.backend_bases import FigureCanvasBase

    from emcsim.cli import FIGURE_SUFFIXES

    assert set(FIGURE_SUFFIXES) <= set(FigureCanvasBase.get_supported_filetypes())


def test_plan_writes_no_figure_unless_asked(tmp_path: Path, files,
                                            monkeypatch: pytest.MonkeyPatch,
                                            capfd: pytest.CaptureFixture[str]) -> None:
    """Group 4: ``emcsim plan`` without ``-o`` leaves the working directory as it was."""
    folder, _ = files
    monkeypatch.chdir(tmp_path)
    (tmp_path / "frontier.png").write_bytes(b"mine")
    rc = main(["plan", str(folder / "plan.toml"), "--max-cost", "1e9", "--servers", "0",
               "--replications", "2", "--max-replications", "2", "-q"])
    out, err = capfd.readouterr()
    assert rc == 0, err
    assert sorted(os.listdir(tmp_path)) == ["frontier.png"]
    assert (tmp_path / "frontier.png").read_bytes() == b"mine"
    assert "wrote" not in out + err


def test_every_integer_field_states_its_bounds() -> None:
    """Group 3: every integer field of the schema (scalars and lists) has a lower and an
    upper bound in its spec, so no integer reaches the kernels unbounded (a capacity of
    10^30 was an OverflowError after the store was created)."""
    import dataclasses
    import typing

    from emcsim.config import SECTIONS

    unbounded = []
    for key, sec in SECTIONS.items():
        hints = typing.get_type_hints(sec)
        for f in dataclasses.fields(sec):
            if "int" in str(hints[f.name]) and (f.metadata.get("lo") is None
                                                or f.metadata.get("hi") is None):
                unbounded.append(f"{key}.{f.name}")
    assert unbounded == []


def test_a_path_field_is_confined_by_its_declaration_alone(tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    """Group 1: the mechanism is declarative. A section added with a field declared
    ``spec("", path="file")`` (as ``traffic.source`` will be) is confined, fixed, swept and
    through ``--set``, with no other line of code; the fields declared today are listed."""
    import dataclasses

    from emcsim import paths
    from emcsim.config import SECTIONS, ConfigError
    from emcsim.validation import _Section, spec

    assert {"world.source", "network.latency_profile"} <= set(paths.path_fields())
    assert all(m.get("max_bytes") for m in paths.path_fields().values())

    @dataclasses.dataclass(frozen=True, kw_only=True)
    class Demo(_Section):
        _section = "demo"
        source: str = spec("", path="file", max_bytes=10)

    monkeypatch.setitem(SECTIONS, "demo", Demo)
    paths._path_fields.cache_clear()
    try:
        assert "demo.source" in paths.path_fields()
        (tmp_path / "in.csv").write_text("1,2\n")
        (tmp_path / "big.csv").write_text("x" * 11)
        doc = paths.confine_document({"demo": {"source": "in.csv"}}, tmp_path, "the folder")
        assert doc["demo"]["source"] == str((tmp_path / "in.csv").resolve())
        for bad, word in (({"demo": {"source": "../x"}}, "leaves"),
                          ({"demo": {"source": "big.csv"}}, "at most 10 bytes"),
                          ({"sweep": {"axes": {"demo.source": ["in.csv", "/etc/hosts"]}}},
                           "sweep.axes.demo.source[1]")):
            with pytest.raises(ConfigError, match=re.escape(word)):
                paths.confine_document(bad, tmp_path, "the folder")
        with pytest.raises(ConfigError, match="--set demo.source"):
            paths.confine_overrides({"demo.source": "/etc/hosts"}, tmp_path, "the folder")
    finally:
        monkeypatch.undo()
        paths._path_fields.cache_clear()
