"""Tests of the ``emcsim`` command line: output, bad input, figures."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from emcsim.cli import main

ROOT = Path(__file__).resolve().parents[1]
STANDARD = str(ROOT / "scenarios" / "standard_mpc.toml")
PNG = b"\x89PNG\r\n\x1a\n"


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def _check_interval(iv: dict, n: int) -> None:
    assert set(iv) >= {"estimate", "low", "high", "n", "confidence"}
    assert iv["n"] == n and iv["confidence"] == 0.95


def test_run_json_two_timeouts(capsys: pytest.CaptureFixture[str]) -> None:
    # progress goes to stderr (issue 11: a final plain line when stderr is not a terminal),
    # so the JSON on stdout stays clean; --quiet leaves stderr empty
    rc, out, err = _run(capsys, "run", STANDARD, "--episodes", "2", "--controller", "mpc",
                        "--set", "mpc.max_ticks=50", "--json")
    assert rc == 0
    assert err.splitlines()[-1].startswith("run standard_mpc: 2/2 ep (100%)"), err
    rc, quiet, err = _run(capsys, "run", STANDARD, "--episodes", "2", "--controller", "mpc",
                          "--set", "mpc.max_ticks=50", "--json", "--quiet")
    assert rc == 0 and err == "" and quiet == out
    doc = json.loads(out)
    assert len(doc["episodes"]) == 2
    assert [e["seed"] for e in doc["episodes"]] == [0, 1]
    assert all(e["ticks"] == 50 and e["reason"] == "timeout" for e in doc["episodes"])
    agg = doc["aggregate"]
    _check_interval(agg["cost_to_go"], 0)  # no valid episode
    _check_interval(agg["failure_rate"], 2)
    assert agg["failure_rate"]["estimate"] == 1.0
    assert 0.0 < agg["failure_rate"]["low"] < 1.0


def test_run_json_full_episodes(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = _run(capsys, "run", STANDARD, "--episodes", "2", "--controller", "mpc",
                      "--seed", "3", "--json")
    assert rc == 0
    doc = json.loads(out)
    assert [e["seed"] for e in doc["episodes"]] == [3, 4]
    valid = [e for e in doc["episodes"] if e["valid"]]
    agg = doc["aggregate"]
    _check_interval(agg["cost_to_go"], len(valid))
    if len(valid) == 2:
        c = agg["cost_to_go"]
        assert c["low"] < c["estimate"] < c["high"]
        mean = sum(e["cost_to_go"] for e in valid) / 2
        assert c["estimate"] == pytest.approx(mean, rel=1e-12)


def test_run_table(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = _run(capsys, "run", STANDARD, "--controller", "mpc", "--set",
                      "mpc.max_ticks=20")
    assert rc == 0
    assert "failure rate" in out and "timeout" in out


def test_run_default_controller_json_parses(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = _run(capsys, "run", STANDARD, "--episodes", "2", "--set", "mpc.max_ticks=30",
                      "--json")
    assert rc == 0
    json.loads(out)


def _bad(capsys: pytest.CaptureFixture[str], argv: list[str], *names: str) -> str:
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2, (argv, out, err)
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for name in names:
        assert name in lines[0], (name, lines[0])
    return lines[0]


def test_bad_inputs(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    _bad(capsys, ["run", STANDARD, "--set", "nosuch.key=1"], "nosuch.key", "unknown key")
    _bad(capsys, ["run", STANDARD, "--set", "mpc.nosuch=1"], "mpc.nosuch", "unknown key")
    _bad(capsys, ["run", STANDARD, "--set", "mpc.c=0"], "mpc.c", "0", "[1, 100000]")
    _bad(capsys, ["run", STANDARD, "--set", "mpc.c=abc"], "mpc.c", "'abc'", "integer")
    _bad(capsys, ["run", STANDARD, "--set", "mpc.replan_period_s=nan"], "mpc.replan_period_s",
         "nan")
    _bad(capsys, ["run", STANDARD, "--set", "mpc.c"], "--set", "'mpc.c'")
    _bad(capsys, ["run", STANDARD, "--set", "network.capacities=[]"], "network.capacities",
         "[]")
    _bad(capsys, ["run", STANDARD, "--episodes", "0"], "--episodes", "0")
    _bad(capsys, ["run", STANDARD, "--seed", "-1"], "--seed", "-1")
    _bad(capsys, ["map", "-1"], "MAP_ID", "-1")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n[[[world\n")
    _bad(capsys, ["run", str(bad)], str(bad), "malformed TOML")
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[world]\nmap_idd = 3\n")
    _bad(capsys, ["run", str(unknown)], "world.map_idd", "unknown key")
    missing = tmp_path / "missing.toml"
    _bad(capsys, ["run", str(missing)], str(missing), "cannot read")
    _bad(capsys, ["study", "--episodes", "1"], "--episodes", "1")
    _bad(capsys, ["study", "--capacities", "10,-5"], "--capacities", "-5")


@pytest.mark.parametrize("argv", [["study", "--capacities", "10,abc", "--episodes", "2"],
                                  ["study", "--seed", "-1", "--episodes", "2",
                                   "--capacities", "10"]], ids=["capacity", "seed"])
def test_study_bad_inputs(capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    _bad(capsys, argv)


def test_map_and_library_write_png(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out_dir = tmp_path / "figs"
    rc, out, _ = _run(capsys, "map", "160", "-o", str(out_dir / "x.png"))
    assert rc == 0 and "x.png" in out
    rc, out, _ = _run(capsys, "library", "-o", str(out_dir / "l.png"))
    assert rc == 0 and "K=1000" in out
    assert sorted(p.name for p in out_dir.iterdir()) == ["l.png", "x.png"]  # no temp files
    for name in ("x.png", "l.png"):
        assert (out_dir / name).read_bytes()[:8] == PNG


def test_study_writes_png(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    target = tmp_path / "s.png"
    rc, out, _ = _run(capsys, "study", "--episodes", "2", "--capacities", "10,40", "-o",
                      str(target))
    assert rc == 0
    assert "c = 10 " in out and "c = 40 " in out
    assert target.read_bytes()[:8] == PNG
    assert [p.name for p in tmp_path.iterdir()] == ["s.png"]


def test_module_entry_point(tmp_path: Path) -> None:
    env = dict(os.environ)
    proc = subprocess.run([sys.executable, "-m", "emcsim", "run", STANDARD, "--set", "mpc.c=0"],
                          capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120,
                          check=False)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "emcsim: error: --set mpc.c: 0 is out of range; allowed: a value in [1, 100000]"]
    proc = subprocess.run([sys.executable, "-m", "emcsim", "run", STANDARD, "--controller",
                           "mpc", "--set", "mpc.max_ticks=10", "--json"], capture_output=True,
                          text=True, cwd=tmp_path, env=env, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["episodes"][0]["ticks"] == 10


def test_sweep_refuses_bad_beta_and_warns_on_unstable_queue(tmp_path, capsys) -> None:
    """Bad scenario input exits 2 without touching an existing store; lambda >= mu is
    allowed but warned about."""
    from emcsim.cli import main as cli

    good = tmp_path / "good.toml"
    good.write_text('[mpc]\nmax_ticks = 20\n[network]\nn_servers = 1\n'
                    '[sweep]\nreplications = 1\n[sweep.axes]\n"network.latency" = [0]\n')
    store = tmp_path / "s.db"
    assert cli(["sweep", str(good), "--store", str(store), "--workers", "0", "--quiet"]) == 0
    before = store.read_bytes()
    bad = tmp_path / "bad.toml"
    bad.write_text('[prior]\nbeta = 1.5\n[sweep.axes]\n"network.latency" = [0]\n')
    capsys.readouterr()
    assert cli(["sweep", str(bad), "--store", str(store), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert "prior.beta" in err and "1.5" in err and "Traceback" not in err
    assert store.read_bytes() == before
    unstable = tmp_path / "unstable.toml"
    unstable.write_text('[mpc]\nmax_ticks = 10\n[network]\nn_servers = 0\n'
                        'load_lambda = 200.0\nload_mu = 100.0\n')
    assert cli(["run", str(unstable), "--controller", "mpc"]) == 0
    assert "unstable" in capsys.readouterr().err
