""""Did you mean" (issue 22): commands, options, --set keys, figure names, sweep names and
--cell labels; the --set KEY VALUE hint; --workers on run and study gives the same records
as in-process."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from emcsim.cli import main
from emcsim.config import Scenario
from emcsim.suggest import closest, did_you_mean

ROOT = Path(__file__).resolve().parents[1]
STANDARD = str(ROOT / "scenarios" / "standard_mpc.toml")
LATENCY = str(ROOT / "scenarios" / "latency.toml")


def _err(capsys) -> str:
    (line,) = capsys.readouterr().err.splitlines()
    return line


def test_closest_and_its_limits() -> None:
    assert closest("swep", ["run", "sweep", "study"]) == ["sweep"]
    assert closest("SWEEP", ["run", "sweep"]) == ["sweep"]  # case does not matter
    assert closest("n_servers", ["network.n_servers", "mpc.c"]) == ["network.n_servers"]
    assert closest("5g", ["5a", "5b", "5c"]) == []  # a tie is no suggestion
    assert closest("qqqq", ["run", "sweep"]) == []
    assert did_you_mean("plto", ["plot", "plan"]) == "; did you mean 'plot'?"


@pytest.mark.parametrize("argv, want", [
    (["swep"], "did you mean 'sweep'?"),
    (["run", STANDARD, "--controller", "emcp"], "did you mean 'empc'?"),
    (["run", STANDARD, "--replicatons", "3"], "did you mean '--replications'?"),
    (["run", STANDARD, "--set", "mpc.max_tick=300"], "did you mean 'mpc.max_ticks'?"),
    (["run", STANDARD, "--set", "mcp.c=3"], "did you mean 'mpc.c'?"),
    (["run", STANDARD, "--set", "max_ticks=3"], "did you mean 'mpc.max_ticks'?"),
    (["run", STANDARD, "--set", "network.n_server=3"], "did you mean 'network.n_servers'?"),
    (["run", STANDARD, "--set", "mpc.c", "20"], "did you mean --set mpc.c=20?"),
    (["run", STANDARD, "--set", "mpc.c"], "write it as --set mpc.c=VALUE"),
    (["map", "--scenario", LATENCY, "--set", "world.map_id", "878"],
     "did you mean --set world.map_id=878?"),
    (["map", "--scenario", LATENCY, "--cell", "network.latncy=4", "-o", "m.png"],
     "did you mean 'network.latency=4'?"),
    (["plot", "s.db", "--figure", "5h", "-o", "f.png"], "choose from '5a'"),
])
def test_a_typo_gets_a_suggestion_on_one_line(argv, want, capsys, tmp_path,
                                             monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    line = _err(capsys)
    assert want in line, line
    assert line.startswith("emcsim"), line


def test_a_scenario_file_typo_gets_a_suggestion_too(tmp_path) -> None:
    from emcsim.config import ConfigError, load_scenario

    bad = tmp_path / "typo.toml"
    bad.write_text("[netwrok]\nn_servers = 3\n")
    with pytest.raises(ConfigError, match="did you mean 'network'"):
        load_scenario(bad)
    bad.write_text("[sweep.axes]\n\"network.n_server\" = [1, 2]\n")
    with pytest.raises(ConfigError, match="did you mean 'network.n_servers'"):
        load_scenario(bad)


def test_figure_names_as_a_reader_writes_them(tmp_path, capsys) -> None:
    """Fig. 5c, fig5c and 5C name figure 5c (the store is then the error)."""
    for name in ("Fig. 5c", "fig5c", "5C"):
        assert main(["plot", str(tmp_path / "none.db"), "--figure", name, "-o",
                     str(tmp_path / "f.png")]) == 2
        assert "does not exist" in _err(capsys)


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("suggest")
    toml = tmp / "tiny_capacity.toml"
    toml.write_text('name = "tiny_capacity"\n[mpc]\nmax_ticks = 15\n[network]\nn_servers = 1\n'
                    '[sweep]\nreplications = 2\n[sweep.axes]\n'
                    '"network.capacities" = [[10], [20]]\n')
    assert main(["sweep", str(toml), "--store", str(tmp / "s.db"), "--workers", "0",
                 "-q"]) == 0
    return tmp / "s.db"


def test_a_sweep_name_typo_gets_a_suggestion(store, tmp_path, capsys) -> None:
    assert main(["export", str(store), "--sweep", "tiny_capacty", "-o",
                 str(tmp_path / "x.csv")]) == 2
    line = _err(capsys)
    assert "did you mean 'tiny_capacity'?" in line and line.startswith("emcsim: error: --sweep")


def test_cell_by_label(tmp_path, capsys) -> None:
    """--cell takes the label a table prints, or key=value pairs, as well as the index."""
    out = tmp_path / "m.png"
    base = ["map", "--scenario", LATENCY, "--set", "mpc.max_ticks=10", "-o", str(out),
            "--json", "-q"]
    picks = []
    for cell in ("5", "map 878, δ2", "network.latency=2,world.map_id=878"):
        assert main([*base, "--cell", cell]) == 0
        picks.append(json.loads(capsys.readouterr().out)["cell"])
    assert picks == [5, 5, 5]
    assert main([*base, "--cell", "δ2"]) == 2  # on two maps
    assert "names 2 cells" in _err(capsys)


def test_run_on_workers_gives_the_records_of_one_process(capsys) -> None:
    """--workers 2 spreads the episodes over two processes; the records are the same."""
    argv = ["run", LATENCY, "--set", "mpc.max_ticks=20", "--set", "world.map_id=160",
            "--set", "network.latency=1", "--episodes", "2", "--json", "-q"]
    assert main([*argv, "--workers", "0"]) == 0
    here = json.loads(capsys.readouterr().out)
    assert main([*argv, "--workers", "2"]) == 0
    there = json.loads(capsys.readouterr().out)
    assert here == there
    assert [len(v) for v in here["cells"][0]["episodes"].values()] == [2, 2]


def test_run_refuses_workers_with_until_ci(capsys) -> None:
    assert main(["run", STANDARD, "--until-ci", "0.1", "--workers", "2"]) == 2
    assert "--workers: 2 with --until-ci" in _err(capsys)


def test_study_takes_set(capsys, tmp_path) -> None:
    assert main(["study", "--episodes", "2", "--capacities", "10", "--set",
                 "mpc.max_ticks=15", "-o", str(tmp_path / "s.png"), "--json", "-q"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {e["ticks"] for e in doc["cells"][0]["episodes"]["mpc"]} <= set(range(16))
    assert Scenario().mpc.max_ticks != 15
