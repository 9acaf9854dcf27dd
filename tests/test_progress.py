"""Progress of long work (issue 11): tqdm on stderr, plain lines off a terminal, ``--quiet``.

The meter itself (:mod:`emcsim.progress`) is checked on fake streams: a terminal gets a tqdm
bar redrawn in place, anything else plain lines, ``enabled=False`` nothing, and work that
raises no final line. Then every long command (run, study, sweep, plan, map, animate and
``analysis/reproduce_paper.py``) is run on a tiny input: under pytest stderr is not a
terminal, so each one ends its stderr with its final plain line, stdout holds only the
result (``--json`` parses), ``--quiet`` leaves stderr empty and prints the same result.
"""

from __future__ import annotations

import io
import json
import time
from pathlib import Path

import pytest
from tqdm import tqdm

import emcsim.experiments.episodes as episodes_module
import emcsim.sim.episode as episode_module
from analysis import reproduce_paper
from emcsim.cli import main
from emcsim.config import ConfigError
from emcsim.progress import progress

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"

TINY = """name = "tiny-cap"
[mpc]
max_ticks = 20
[network]
n_servers = 1
latency = 0
[sweep]
replications = 3
[sweep.axes]
"network.capacities" = [[0], [10]]
"""


class _Terminal(io.StringIO):
    """A stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


# -- the meter -----------------------------------------------------------------------------
def test_off_a_terminal_plain_lines_at_the_interval_and_one_final_line() -> None:
    log = io.StringIO()
    with progress("work", total=20, unit="ep", stream=log, interval_s=0.1) as bar:
        for _ in range(20):
            time.sleep(0.01)
            bar.update()
    text = log.getvalue()
    assert "\r" not in text and "\x1b" not in text  # no redraws in a log
    lines = text.splitlines()
    # at least one line during the 0.2 s of work, far fewer than one per update
    assert 2 <= len(lines) < 20, lines
    assert all(ln.startswith("work: ") for ln in lines)
    assert lines[-1].startswith("work: 20/20 ep (100%)") and "ep/s" in lines[-1]
    assert sum("20/20" in ln for ln in lines) == 1, "the end is shown once"


def test_off_a_terminal_instant_work_writes_only_the_final_line() -> None:
    log = io.StringIO()
    with progress("run x", total=3, stream=log) as bar:
        for _ in range(3):
            bar.update()
    assert log.getvalue().splitlines() == [log.getvalue().strip()]
    assert log.getvalue().startswith("run x: 3/3 ep (100%) [")


def test_unknown_total_counts_with_a_rate() -> None:
    log = io.StringIO()
    with progress("plan p", stream=log) as bar:
        bar.update(7)
    (line,) = log.getvalue().splitlines()
    assert line.startswith("plan p: 7 ep [") and "ep/s" in line and "%" not in line


def test_on_a_terminal_a_tqdm_bar_redrawn_in_place_with_rate_and_eta() -> None:
    term = _Terminal()
    with progress("sweep s", total=4, unit="ep", stream=term, interval_s=0.0) as bar:
        assert isinstance(bar._bar, tqdm)
        time.sleep(0.6)  # longer than the bar's delay: it shows
        for _ in range(4):
            bar.update()
            time.sleep(0.01)
    text = term.getvalue()
    assert "\r" in text  # redrawn in place
    final = text.split("\r")[-1]
    assert "sweep s" in final and "4/4" in final and "ep/s" in final and "<" in final


def test_on_a_terminal_instant_work_shows_no_bar() -> None:
    term = _Terminal()
    with progress("x", total=3, stream=term) as bar:
        for _ in range(3):
            bar.update()
    assert term.getvalue() == ""


@pytest.mark.parametrize("stream", [io.StringIO, _Terminal], ids=["log", "terminal"])
def test_disabled_writes_nothing(stream) -> None:
    s = stream()
    with progress("x", total=3, stream=s, enabled=False, interval_s=0.0) as bar:
        time.sleep(0.01)
        bar.update(3)
    assert s.getvalue() == "" and not bar.shown and bar.n == 3


def test_work_that_raises_writes_no_final_line() -> None:
    log = io.StringIO()
    with pytest.raises(RuntimeError), progress("x", total=3, stream=log) as bar:
        bar.update()
        raise RuntimeError("boom")
    assert log.getvalue() == ""


def test_update_to_follows_a_callback_of_done_and_total() -> None:
    log = io.StringIO()
    with progress("x", stream=log) as bar:
        bar.update_to(0, 5)
        bar.update_to(2)
        bar.update_to(5, 5)
    assert bar.n == 5 and bar.total == 5
    assert log.getvalue().startswith("x: 5/5 ep (100%)")


# -- every long command ------------------------------------------------------------------------
def _cli(capsys, argv: list[str]) -> tuple[int, str, str]:
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def _tiny(tmp_path: Path) -> Path:
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY)
    return toml


def _commands(tmp: Path) -> dict[str, tuple[list[str], str]]:
    """Each long command on a tiny input: (argv with --json, start of its final line)."""
    tiny = str(tmp / "tiny.toml")
    return {
        "run": (["run", tiny, "--episodes", "2", "--json"], "run tiny-cap: 6/6 ep (100%)"),
        "study": (["study", "--episodes", "2", "--capacities", "10", "-o",
                   str(tmp / "s.png"), "--json"], "study map 160: 4/4 ep (100%)"),
        "sweep": (["sweep", tiny, "--workers", "0", "--json"], "sweep tiny-cap "),
        "plan": (["plan", str(SCENARIOS / "fleet_plan.toml"), "--relative-cost", "0.8",
                  "--max-replications", "4", "--replications", "2", "--servers", "2,6",
                  "--flows", "12", "--set", "mpc.max_ticks=40", "-o", str(tmp / "f.png"),
                  "--json"], "plan fleet_plan: round "),
        "map": (["map", "--scenario", tiny, "--cell", "1", "-o", str(tmp / "m.png"),
                 "--json"], "map 160: episodes of seed 0: 2/2 ep (100%)"),
        "animate": (["animate", tiny, "--cell", "1", "--every", "10", "-o",
                     str(tmp / "a.gif"), "--json"], "animate: frames of a.gif: 3/3 frame"),
    }


@pytest.mark.parametrize("command", ["run", "study", "sweep", "plan", "map", "animate"])
def test_long_commands_show_progress_on_stderr_and_json_on_stdout(
        command: str, tmp_path: Path, capsys) -> None:
    _tiny(tmp_path)
    argv, final = _commands(tmp_path)[command]
    if command == "sweep":
        argv = [*argv, "--store", str(tmp_path / "a.db")]
    rc, out, err = _cli(capsys, argv)
    assert rc == 0, err
    doc = json.loads(out)  # nothing but the document on stdout
    assert isinstance(doc, dict)
    lines = err.splitlines()
    meter = [ln for ln in lines if ln.startswith(final.split(":")[0])]
    assert meter and any(ln.startswith(final) for ln in meter), err
    assert "\r" not in err  # not a terminal: plain lines
    if command == "sweep":  # the sweep meter counts the simulated episodes: 9 of 12 rows
        assert "9/9 ep (100%)" in meter[-1] and "stored 12/12" in meter[-1], meter
    # --quiet: the same result, nothing on stderr but 'wrote' lines (which --json sends
    # there)
    if command == "sweep":
        argv = [*argv[:-2], "--store", str(tmp_path / "b.db")]
    rc, quiet_out, quiet_err = _cli(capsys, [*argv, "--quiet"])
    assert rc == 0
    assert all(ln.startswith("wrote ") for ln in quiet_err.splitlines()), quiet_err
    again = json.loads(quiet_out)
    if command in ("run", "study"):  # deterministic: the same document
        assert again == doc


@pytest.mark.filterwarnings("error::UserWarning")  # one group of empty bars: no collapse
def test_reproduce_paper_shows_figures_and_sweep_progress(tmp_path: Path, capsys) -> None:
    argv = ["--figures", "5a", "--replications", "1", "--set", "mpc.max_ticks=20",
            "--set", "network.capacities=[10]", "--workers", "0", "--store",
            str(tmp_path / "p.db"), "--out", str(tmp_path / "figs")]
    assert reproduce_paper.main(argv) == 0
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert lines[-1].startswith("reproduce_paper: figures: 1/1 fig (100%)"), err
    # 2 maps x 1 replication: MPC and E-MPC on each, none copied (one capacity)
    assert any(ln.startswith("sweep compute_capacity ") and "4/4 ep (100%)" in ln
               for ln in lines), err
    assert "\r" not in err and all(not ln.startswith("reproduce_paper: figures") or
                                   "fig" in ln for ln in lines)
    assert "4 episodes simulated and 4 stored" in out and "stored before" in out
    assert (tmp_path / "figs" / "fig5a.png").exists()
    assert reproduce_paper.main([*argv, "--quiet"]) == 0  # everything stored: a rerun
    out, err = capsys.readouterr()
    assert err == "" and "0 episodes simulated and 0 stored, 4 stored before" in out


def test_reproduce_paper_counts_copied_rows_apart(tmp_path: Path, capsys,
                                                  monkeypatch) -> None:
    """Two capacities on two maps: MPC runs once per map and seed, its rows are copied."""
    toml = (SCENARIOS / "compute_capacity.toml").read_text()
    assert '[[0], [10], [20], [40], [80], [100]]' in toml
    (tmp_path / "compute_capacity.toml").write_text(
        toml.replace('[[0], [10], [20], [40], [80], [100]]', '[[10], [20]]'))
    monkeypatch.setattr(reproduce_paper, "SCENARIOS", tmp_path)
    assert reproduce_paper.main(["--figures", "5a", "--replications", "1", "--set",
                                 "mpc.max_ticks=20", "--workers", "0", "--quiet", "--store",
                                 str(tmp_path / "p.db"), "--out", str(tmp_path / "figs")]) == 0
    out = capsys.readouterr().out
    # 2 maps x 2 capacities x 1 replication x 2 controllers = 8 rows; MPC simulated once
    # per map: 4 E-MPC + 2 MPC = 6 simulated, 2 copied
    assert "6 episodes simulated and 8 stored (2 copied from MPC-equivalent cells)" in out, out


# -- no final line when the work fails -------------------------------------------------------
def _fail_on_second(monkeypatch, module) -> None:
    real, calls = module.run_episode, {"n": 0}

    def flaky(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise ConfigError("world.map_id: 160 failed in the test; allowed: success")
        return real(*args, **kwargs)

    monkeypatch.setattr(module, "run_episode", flaky)


@pytest.mark.parametrize("command", ["run", "sweep"])
def test_a_failure_mid_work_is_one_line_without_a_final_progress_line(
        command: str, tmp_path: Path, capsys, monkeypatch) -> None:
    _tiny(tmp_path)
    argv, _ = _commands(tmp_path)[command]
    if command == "sweep":
        argv = [*argv, "--store", str(tmp_path / "c.db")]
    _fail_on_second(monkeypatch, episodes_module if command == "run" else episode_module)
    rc, out, err = _cli(capsys, argv)
    assert rc == 2 and out == ""
    assert err.splitlines() == ["emcsim: error: world.map_id: 160 failed in the test; "
                                "allowed: success"], err
