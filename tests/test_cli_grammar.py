"""One CLI grammar (issue 11): ``--version``, aliases that behave identically, help text on
every option, ``choices`` where the values are a set, ``--json`` wherever results are
printed, one ``--seed`` meaning, and a top-level help that is prose, not a docstring."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from emcsim.cli import COMMON, build_parser, commands, main, refused
from emcsim.cli_options import _Refused

ROOT = Path(__file__).resolve().parents[1]
STANDARD = str(ROOT / "scenarios" / "standard_mpc.toml")

#: Options that take free text on purpose (no set of values to choose from), and why.
FREE_TEXT = {
    "set": "SECTION.KEY=VALUE pairs",
    "capacities": "a comma list of integers",
    "scheduler": "a Dask address",
    "maps": "a comma list of map ids",
    "servers": "a comma list of server counts",
    "agents": "a comma list of car counts",
    "flows": "a comma list of flows in cars per minute",
    "sweep": "a scenario name or a sweep hash of the store",
    "store": "a path",
    "cell": "a cell index or label",
    "x": "a result column or a swept field",
    "y": "a result column or a swept field",
    "z": "a result column",
    "hue": "a result column or a swept field",
    "bbox": "four comma-separated degrees",
    "od": "four comma-separated degrees",
    "tolerance": "an absolute cost or a percentage of the limit",
    "pof_tolerance": "an absolute probability or a percentage of the limit",
}


def _subparsers(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """Every command, nested ones by their full name (``"import osm"``)."""
    return commands(p)


def _options(sp: argparse.ArgumentParser) -> list[argparse.Action]:
    """The options a command takes (not --help, not the common options it refuses)."""
    return [a for a in sp._actions if not isinstance(a, argparse._HelpAction | _Refused)]


def grammar_gaps(parser: argparse.ArgumentParser) -> list[str]:
    """Every (command, common option) that the command neither takes nor refuses with a
    reason of its own."""
    gaps = []
    for name, sp in _subparsers(parser).items():
        have = {s: a for a in sp._actions for s in a.option_strings}
        for opt in COMMON:
            a = have.get(opt)
            if a is None:
                gaps.append(f"{name} {opt}: missing")
            elif isinstance(a, _Refused) and len(a.reason.split()) < 4:
                gaps.append(f"{name} {opt}: refused without a reason")
    return gaps


def test_every_command_takes_or_refuses_each_common_option() -> None:
    """The README's one grammar, enforced: --quiet, --json, --set, --seed, --workers and
    --map on every command, or refused with a declared reason (issue 22)."""
    assert grammar_gaps(build_parser()) == []
    subs = _subparsers(build_parser())
    for name, sp in subs.items():  # --quiet everywhere; --json wherever a result prints
        assert "--quiet" not in refused(sp), name
        assert ("--json" in refused(sp)) == (name == "schema"), name  # JSON already
    for name in ("run", "study", "sweep", "plan"):  # the commands that run many episodes
        assert "--workers" not in refused(subs[name]), name
    assert {"--set", "--quiet"} <= {s for a in _options(subs["library"])
                                    for s in a.option_strings}


def test_the_walk_finds_a_command_without_a_common_option() -> None:
    p = argparse.ArgumentParser()
    sub = p.add_subparsers()
    bare = sub.add_parser("bare")
    bare.add_argument("--quiet", action="store_true")
    bare.add_argument("--map", action=_Refused, reason="no")
    gaps = grammar_gaps(p)
    assert "bare --json: missing" in gaps and "bare --quiet: missing" not in gaps
    assert "bare --map: refused without a reason" in gaps


@pytest.mark.parametrize("argv, option", [
    (["library", "--seed", "3"], "--seed"),
    (["library", "--map=878"], "--map"),
    (["bench", "--workers", "2"], "--workers"),
    (["export", "s.db", "-o", "x.csv", "--set", "mpc.c=3"], "--set"),
    (["plot", "s.db", "--figure", "5a", "-o", "x.png", "--seed", "1"], "--seed"),
    (["animate", STANDARD, "--workers", "2"], "--workers"),
])
def test_a_refused_common_option_is_one_line_with_its_reason(argv, option, capsys) -> None:
    assert main(argv) == 2
    (line,) = capsys.readouterr().err.splitlines()
    cmd = argv[0]
    reason = refused(_subparsers(build_parser())[cmd])[option]
    assert line == (f"emcsim {cmd}: error: {option}: not taken by emcsim {cmd}: {reason} "
                    f"(see emcsim {cmd} --help)")
    assert main([cmd, "--help"]) == 0
    assert reason.split()[0] in capsys.readouterr().out  # --help lists the refusal


@pytest.mark.parametrize("argv, command", [
    (["run"], "run"),
    (["run", STANDARD, "--replications", "x"], "run"),
    (["run", STANDARD, "--nosuch"], "run"),
    (["run", STANDARD, "--workers", "999"], "run"),
    (["sweep", STANDARD, "--store", "s.db", "extra"], "sweep"),
])
def test_errors_point_to_the_commands_own_help(argv, command, capsys) -> None:
    assert main(argv) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.endswith(f"(see emcsim {command} --help)"), line


def test_version_prints_the_packaged_version(capsys) -> None:
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"emcsim {version}"
    proc = subprocess.run([sys.executable, "-m", "emcsim", "--version"], capture_output=True,
                          text=True, timeout=60, check=False)
    assert proc.returncode == 0 and proc.stdout.strip() == f"emcsim {version}"


def test_top_level_help_is_prose_with_every_command(capsys) -> None:
    import emcsim.cli

    assert main(["--help"]) == 0
    text = capsys.readouterr().out
    assert "``" not in text and "The ``emcsim`` command line" not in text
    assert emcsim.cli.__doc__.splitlines()[0] not in text
    assert "E-MPC" in text and "--version" in text
    for name in _subparsers(build_parser()):
        assert f"\n    {name.split()[0]} " in text, name


def test_every_command_and_option_has_help_text() -> None:
    p = build_parser()
    for a in _options(p):
        if not isinstance(a, argparse._SubParsersAction):
            assert a.help, a.option_strings
    subs = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    assert {c.dest for c in subs._choices_actions if c.help} == set(subs.choices)
    for name, sp in _subparsers(p).items():
        assert sp.description, name
        for a in _options(sp):
            assert a.help and len(a.help) > 10, (name, a.dest)
            assert "%s" not in a.help, (name, a.dest)
            sp._get_formatter()._expand_help(a)  # every %(...)s expands


def test_options_with_a_set_of_values_have_choices() -> None:
    """An option that takes text is either a choice from a set (argparse choices, so a typo
    is refused and --help lists them) or free text on purpose (FREE_TEXT)."""
    seen = set()
    for name, sp in _subparsers(build_parser()).items():
        for a in _options(sp):
            if a.nargs == 0 or not a.option_strings or a.type not in (None, str):
                continue
            if a.choices is None:
                assert a.dest in FREE_TEXT, (name, a.option_strings)
                seen.add(a.dest)
    assert seen == set(FREE_TEXT), "FREE_TEXT lists an option that no longer exists"
    subs = _subparsers(build_parser())
    choices = {(n, a.dest): tuple(a.choices) for n, sp in subs.items() for a in _options(sp)
               if a.choices is not None}
    assert choices[("plot", "figure")] == ("5a", "5b", "5c", "5d", "5e", "5f", "6", "7", "8")
    assert choices[("run", "controller")] == ("mpc", "empc", "both")
    assert choices[("export", "format")] == ("csv", "parquet", "netcdf")


def test_the_same_names_for_the_same_things() -> None:
    """--replications (alias --episodes), --store, --seed, --set, --json and -q/--quiet
    mean the same in every command that has them."""
    subs = _subparsers(build_parser())
    names = {n: {s for a in _options(sp) for s in a.option_strings} for n, sp in subs.items()}
    for n in ("run", "study", "sweep", "plan"):
        assert {"--replications", "--episodes"} <= names[n], n
    for n in ("sweep", "plan", "export", "plot"):
        assert "--store" in names[n], n
    for n in ("run", "map", "animate", "study", "sweep", "plan"):
        assert {"--seed"} <= names[n], n
    for n in subs:
        assert {"-q", "--quiet"} <= names[n], n
    for n in ("run", "map", "animate", "study", "sweep", "plan"):
        assert {"--set", "--map"} <= names[n], n
    for n in subs:  # every command prints a result (the schema is JSON already)
        assert ("--json" in names[n]) == (n != "schema"), n
    for n in ("run", "plan"):
        assert {"--max-replications", "--max-episodes"} <= names[n], n
    # plan's --max-episodes is the plan's budget (all its episodes), not a cell's cap


def _parse(*argv: str) -> dict:
    ns = vars(build_parser().parse_args(list(argv)))
    ns.pop("typed_flags", None)
    return ns


@pytest.mark.parametrize("command, a, b", [
    (["run", STANDARD], ["--replications", "3"], ["--episodes", "3"]),
    (["run", STANDARD, "--until-ci", "0.1"], ["--max-replications", "9"],
     ["--max-episodes", "9"]),
    (["study"], ["--replications", "4"], ["--episodes", "4"]),
    (["sweep", STANDARD, "--store", "s.db"], ["--replications", "2"], ["--episodes", "2"]),
    (["plan", STANDARD, "--max-cost", "9"], ["--replications", "2"], ["--episodes", "2"]),
    (["plan", STANDARD, "--max-cost", "9"], ["--maps", "1,2"], ["--map", "1,2"]),
    (["plot", "--figure", "5a", "-o", "f.png"], ["--sweep", "x"], ["--scenario-hash", "x"]),
], ids=["run-reps", "run-max", "study", "sweep", "plan-reps", "plan-maps", "plot-sweep"])
def test_aliases_parse_to_the_same_arguments(command, a, b) -> None:
    assert _parse(*command, *a) == _parse(*command, *b)


def test_replications_and_episodes_run_identically(capsys) -> None:
    base = ["run", STANDARD, "--controller", "mpc", "--set", "mpc.max_ticks=30", "--json",
            "-q"]
    assert main([*base, "--replications", "2"]) == 0
    one = capsys.readouterr().out
    assert main([*base, "--episodes", "2"]) == 0
    assert capsys.readouterr().out == one
    assert len(json.loads(one)["episodes"]) == 2


@pytest.mark.parametrize("typed", ["--episodes", "--replications"])
def test_a_refusal_names_the_option_as_typed(typed: str, capsys) -> None:
    assert main(["run", STANDARD, typed, "0"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"emcsim: error: {typed}: 0")


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("grammar")
    toml = tmp / "tiny.toml"
    toml.write_text('name = "tiny"\n[mpc]\nmax_ticks = 20\n[network]\nn_servers = 1\n'
                    'latency = 0\n[sweep]\nreplications = 1\n[sweep.axes]\n'
                    '"network.capacities" = [[10], [20]]\n')
    assert main(["sweep", str(toml), "--store", str(tmp / "s.db"), "--workers", "0",
                 "-q"]) == 0
    return tmp / "s.db"


def test_store_as_positional_or_option_is_the_same(store: Path, tmp_path: Path,
                                                   capsys) -> None:
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert main(["export", str(store), "-o", str(a)]) == 0
    assert main(["export", "--store", str(store), "-o", str(b)]) == 0
    assert main(["export", str(store), "--store", str(store), "-o", str(b)]) == 0
    capsys.readouterr()
    assert a.read_bytes() == b.read_bytes() and len(a.read_text().splitlines()) == 1 + 4
    assert main(["export", str(store), "--store", str(tmp_path / "other.db"), "-o",
                 str(b)]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "--store" in line and "differs from STORE" in line
    assert main(["export", "-o", str(b)]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "STORE: missing" in line


def test_map_id_as_positional_or_option_is_the_same(tmp_path: Path, capsys) -> None:
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    assert main(["map", "878", "-o", str(a), "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert main(["map", "--map", "878", "-o", str(b), "--json"]) == 0
    second = json.loads(capsys.readouterr().out)
    assert first["map_id"] == second["map_id"] == 878
    assert main(["map", "878", "--map", "160", "-o", str(a)]) == 2
    assert "differs from MAP_ID" in capsys.readouterr().err


def test_seed_means_the_first_replication_seed_everywhere(tmp_path: Path, capsys) -> None:
    """--seed defaults to the scenario's seed in run, map and animate alike."""
    toml = tmp_path / "seeded.toml"
    toml.write_text('name = "seeded"\nseed = 7\n[mpc]\nmax_ticks = 10\n')
    assert main(["run", str(toml), "--episodes", "2", "--controller", "mpc", "--json",
                 "-q"]) == 0
    assert [e["seed"] for e in json.loads(capsys.readouterr().out)["episodes"]] == [7, 8]
    assert main(["map", "--scenario", str(toml), "-o", str(tmp_path / "m.png"), "--json",
                 "-q"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["seed"] == 7 and {e["seed"] for e in doc["episodes"]} == {7}
    assert main(["animate", str(toml), "--every", "10", "-o", str(tmp_path / "a.gif"),
                 "--json", "-q"]) == 0
    assert json.loads(capsys.readouterr().out)["episode"]["seed"] == 7
    assert main(["animate", str(toml), "--seed", "3", "--every", "10", "-o",
                 str(tmp_path / "a.gif"), "--json", "-q"]) == 0
    assert json.loads(capsys.readouterr().out)["episode"]["seed"] == 3


def test_reproduce_paper_has_help_on_every_option_and_one_line_errors(capsys) -> None:
    from analysis import reproduce_paper

    p = reproduce_paper.build_parser()
    for a in _options(p):
        assert a.help and len(a.help) > 10, a.option_strings
        p._get_formatter()._expand_help(a)
    assert {"--replications", "--episodes", "--store", "--set", "-q", "--quiet"} <= {
        s for a in _options(p) for s in a.option_strings}
    with pytest.raises(SystemExit) as info:
        reproduce_paper.main(["--replications", "abc"])
    assert info.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("reproduce_paper.py: error: argument --replications") and "'abc'" \
        in line


def test_reproduce_paper_runs_fig4_after_the_sweeps() -> None:
    # Fig. 4's traced episodes load the kernels the sweeps' workers compiled (on a cold
    # cache they would compile them in the driver first); every other figure in paper order
    from analysis import reproduce_paper

    assert reproduce_paper._figures("4,5a") == ["5a", "4"]
    assert reproduce_paper._figures(",".join(reproduce_paper.ALL)) == [
        *[n for n in reproduce_paper.ALL if n != "4"], "4"]
