"""Table-driven bad input at the command line (issue 10).

Every case must exit 2 with exactly one line on stderr naming the argument or field, no
traceback, the existing store's bytes unchanged (sha256), no new store file, and nothing
else left in the folder (no ``-wal``/``-shm``, no temporary file).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import pytest
from helpers import check_one_line_exit_2

from emcsim.cli import main

ROOT = Path(__file__).resolve().parents[1]
MAX = 2**63 - 1


class Case(NamedTuple):
    argv: tuple[str, ...]
    names: tuple[str, ...]  # each must appear in the error line
    needs: str = ""  # "readonly": needs a file the process cannot write


def _c(argv: str, *names: str, needs: str = "") -> Case:
    return Case(tuple(argv.split("|")), names, needs)


SC = "run|{scenario}"
SW = "sweep|{scenario}|--store|{good}"
CASES: dict[str, Case] = {
    # scenario files
    "non-UTF-8 file": _c("run|{F}/binary.toml", "binary.toml", "UTF-8"),
    "missing file": _c("run|{F}/missing.toml", "missing.toml", "cannot read"),
    "directory as scenario": _c("run|{F}", "cannot read"),
    "malformed TOML": _c("run|{F}/malformed.toml", "malformed TOML"),
    "unknown key": _c("run|{F}/unknown.toml", "world.map_idd", "unknown key"),
    "5000-digit integer": _c("run|{F}/bigint.toml", "malformed TOML"),
    "nesting 5000 deep": _c("run|{F}/deep.toml", "malformed TOML"),
    "2 MiB file": _c("run|{F}/huge.toml", "larger than"),
    "escape codes in the name": _c("run|{F}/name.toml", "name:", "printable"),
    "cache_dir escapes": _c("run|{F}/cache_up.toml", "prior.cache_dir", "../escaped-cache"),
    "cache_dir absolute in a file": _c("run|{F}/cache_abs.toml", "prior.cache_dir"),
    "cache_dir as an axis": _c("sweep|{F}/cache_axis.toml|--store|{good}", "sweep.axes",
                               "prior.cache_dir"),
    "RRT* finds no path (run)": _c("run|{F}/norrt.toml", "reference.iterations", "10"),
    "RRT* finds no path (new store)": _c("sweep|{F}/norrt.toml|--store|{new}",
                                         "reference.iterations"),
    "RRT* finds no path (stored sweep)": _c("sweep|{F}/norrt.toml|--store|{good}|--workers|1",
                                            "reference.iterations"),
    "axis key with a space": _c("sweep|{F}/dup_space.toml|--store|{good}", "sweep.axes",
                                "network.latency"),
    "axis inside a multi-field axis": _c("sweep|{F}/dup_multi.toml|--store|{good}",
                                         "sweep.axes", "network.latency"),
    "repeated axis value": _c("sweep|{F}/dup_value.toml|--store|{good}", "sweep.axes"),
    "axis on the name": _c("sweep|{F}/axis_name.toml|--store|{good}", "sweep.axes", "name"),
    "seed at the SQLite limit, 2 replications": _c("sweep|{F}/seed_max.toml|--store|{good}",
                                                   "replications", str(MAX)),
    "seed above the SQLite limit": _c("run|{F}/seed_over.toml", "seed", str(MAX + 1)),
    "non-UTF-8 file into a new store": _c("sweep|{F}/binary.toml|--store|{new}", "UTF-8"),
    # arguments
    "--episodes 10^12": _c(SC + "|--episodes|1000000000000", "--episodes", "1000000000000"),
    "--episodes 0": _c(SC + "|--episodes|0", "--episodes"),
    "--seed above the limit": _c(SC + f"|--seed|{MAX + 1}", "--seed", str(MAX + 1)),
    "--seed at the limit, 2 episodes": _c(SC + f"|--seed|{MAX}|--episodes|2", "--seed"),
    "--max-episodes 10^10": _c(SC + "|--controller|mpc|--until-ci|0.1|--max-episodes|"
                               "10000000000", "--max-episodes"),
    "--replications 10000001": _c(SW + "|--replications|10000001", "--replications"),
    "--replications 10^12": _c(SW + "|--replications|1000000000000", "--replications"),
    "--replications 0": _c(SW + "|--replications|0", "--replications"),
    "--workers -1": _c(SW + "|--workers|-1", "--workers"),
    "--workers 100000": _c(SW + "|--workers|100000", "--workers", "100000"),
    "--workers abc": _c(SW + "|--workers|abc", "--workers", "'abc'"),
    "sweep without --store": _c("sweep|{scenario}", "--store"),
    "--set an escape-code name": _c(SC + '|--set|name="\\u001b[2J"', "name:"),
    "--set cache_dir=../x": _c(SC + "|--set|prior.cache_dir=../x", "prior.cache_dir"),
    "--set seed above the limit": _c(SC + f"|--set|seed={MAX + 1}", "seed"),
    "unknown command": _c("frobnicate", "frobnicate"),
    "map id above the limit": _c("map|4294967296", "world.map_id"),
    "study --episodes 10^12": _c("study|--episodes|1000000000000", "--episodes"),
    # stores
    "store is a directory": _c("sweep|{scenario}|--store|{F}/dir.db", "--store", "directory"),
    "store is ''": _c("sweep|{scenario}|--store|", "--store", "empty"),
    "store's parent is a file": _c("sweep|{scenario}|--store|{F}/file/s.db", "--store",
                                   "not a directory"),
    "store is a text file": _c("sweep|{scenario}|--store|{F}/notes.txt",
                               "not an emcsim result store"),
    "store is another database": _c("sweep|{scenario}|--store|{F}/foreign.db",
                                    "not an emcsim result store"),
    "store is corrupted": _c("sweep|{scenario}|--store|{F}/corrupt.db", "corrupted"),
    "store is the scenario file": _c("sweep|{scenario}|--store|{scenario}",
                                     "not an emcsim result store"),
    "store is read-only": _c("sweep|{scenario}|--store|{F}/ro.db", "--store", "read-only",
                             needs="readonly"),
    "store's folder is read-only": _c("sweep|{scenario}|--store|{F}/rodir/s.db", "--store",
                                      "read-only", needs="readonly"),
    # exports and figures
    "export a directory": _c("export|{F}/dir.db|-o|{tmp}/x.csv", "STORE", "directory"),
    "export a missing store": _c("export|{tmp}/missing.db|-o|{tmp}/x.csv", "does not exist"),
    "export a text file": _c("export|{F}/notes.txt|-o|{tmp}/x.csv",
                             "not an emcsim result store"),
    "export -o a directory": _c("export|{good}|-o|{tmp}", "-o", "directory"),
    "export -o under a file": _c("export|{good}|-o|{F}/file/x.csv", "-o", "not a directory"),
    "export -o onto the store": _c("export|{good}|-o|{good}|--format|csv", "-o",
                                   "result store"),
    "export -o into a read-only folder": _c("export|{good}|-o|{F}/rodir/x.csv", "-o",
                                            "read-only", needs="readonly"),
    "export unknown suffix": _c("export|{good}|-o|{tmp}/x.txt", "--format", "'txt'"),
    "export --format xlsx": _c("export|{good}|-o|{tmp}/x.csv|--format|xlsx", "--format"),
    "plot unknown figure": _c("plot|{good}|--figure|99|-o|{tmp}/f.png", "--figure"),
    "plot -o onto the store": _c("plot|{good}|--figure|7|-o|{good}", "-o", "result store"),
    "map -o a directory": _c("map|160|-o|{tmp}", "-o", "directory"),
    "library -o under a file": _c("library|-o|{F}/file/l.png", "-o", "not a directory"),
    "plan -o a directory": _c("plan|{scenario}|--max-cost|10|-o|{tmp}", "-o", "directory"),
    "plan --workers 100000": _c("plan|{scenario}|--max-cost|10|--workers|100000",
                                "--workers"),
    # schedulers
    "--scheduler with a bad port": _c(SW + "|--scheduler|tcp://host:39061x", "--scheduler",
                                      "39061x"),
    "--scheduler http": _c(SW + "|--scheduler|http://127.0.0.1:8786", "--scheduler"),
    "--scheduler port 0": _c(SW + "|--scheduler|tcp://127.0.0.1:0", "--scheduler"),
    "--scheduler ''": _c(SW + "|--scheduler|", "--scheduler"),
    "--scheduler into a new store": _c("sweep|{scenario}|--store|{new}|--scheduler|"
                                       "tcp://:8786", "--scheduler"),
}


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _chattr(flag: str, path: Path) -> bool:
    if os.geteuid() != 0:
        if flag == "+i":
            path.chmod(0o555 if path.is_dir() else 0o444)
        else:
            path.chmod(0o755 if path.is_dir() else 0o644)
        return True
    if shutil.which("chattr") is None:
        return False
    return subprocess.run(["chattr", flag, str(path)], capture_output=True,
                          check=False).returncode == 0


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory):
    import sqlite3

    from emcsim.experiments.sweep import run_sweep

    d = tmp_path_factory.mktemp("bad")
    (d / "binary.toml").write_bytes(bytes(range(128, 256)) * 4)
    (d / "malformed.toml").write_text("name = \n[[[world\n")
    (d / "unknown.toml").write_text("[world]\nmap_idd = 3\n")
    (d / "bigint.toml").write_text("seed = " + "9" * 5000 + "\n")
    (d / "deep.toml").write_text("seed = " + "[" * 5000 + "]" * 5000 + "\n")
    (d / "huge.toml").write_text("# " + "x" * (2 << 20) + "\n")
    (d / "name.toml").write_text('name = "x\\u001b]0;TITLE\\u0007\\u001b[2J"\n')
    (d / "cache_up.toml").write_text('[prior]\ncache_dir = "../escaped-cache"\n')
    (d / "cache_abs.toml").write_text(f'[prior]\ncache_dir = "{d}/abs"\n')
    axes = "[mpc]\nmax_ticks = 20\n[sweep]\nreplications = 1\n[sweep.axes]\n"
    (d / "cache_axis.toml").write_text(axes + '"prior.cache_dir" = ["a", "b"]\n')
    (d / "norrt.toml").write_text("[reference]\niterations = 10\n" + axes.replace(
        "max_ticks = 20", "max_ticks = 40") + '"network.latency" = [0]\n')
    (d / "dup_space.toml").write_text(axes + '"network.latency" = [0, 1]\n'
                                      '" network.latency" = [2]\n')
    (d / "dup_multi.toml").write_text(axes + '"network.latency" = [0, 1]\n'
                                      '"network.latency,network.availability" = [[2, 0.5]]\n')
    (d / "dup_value.toml").write_text(axes + '"network.latency" = [1, 1]\n')
    (d / "axis_name.toml").write_text(axes + '"name" = ["a", "b"]\n')
    (d / "seed_max.toml").write_text(f"seed = {MAX}\n" + axes.replace(
        "replications = 1", "replications = 2") + '"network.latency" = [0]\n')
    (d / "seed_over.toml").write_text(f"seed = {MAX + 1}\n")
    (d / "dir.db").mkdir()
    (d / "file").write_text("x")
    (d / "notes.txt").write_text("not a database\n" * 100)
    with sqlite3.connect(d / "foreign.db") as conn:
        conn.execute("CREATE TABLE foo (x)")
    conn.close()
    scenario = d / "good.toml"
    scenario.write_text('[mpc]\nmax_ticks = 20\n[network]\nn_servers = 0\n[sweep]\n'
                        'replications = 1\ncontrollers = ["mpc"]\n[sweep.axes]\n'
                        '"network.latency" = [0]\n')
    run_sweep(scenario, d / "good.db", workers=0, progress=False)
    data = bytearray((d / "good.db").read_bytes())
    data[4096:] = b"\xa5" * (len(data) - 4096)
    (d / "corrupt.db").write_bytes(bytes(data))
    shutil.copy(d / "good.db", d / "ro.db")
    (d / "rodir").mkdir()
    readonly = _chattr("+i", d / "ro.db") and _chattr("+i", d / "rodir")
    yield d, readonly
    _chattr("-i", d / "ro.db")
    _chattr("-i", d / "rodir")


def _fill(argv: tuple[str, ...], env: dict[str, str]) -> list[str]:
    return [a.format(**env) for a in argv]


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_exits_2_with_one_line(case: str, files, tmp_path: Path,
                                         capfd: pytest.CaptureFixture[str],
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    folder, readonly = files
    c = CASES[case]
    if c.needs == "readonly" and not readonly:
        pytest.skip("cannot make a file read-only here")
    good = tmp_path / "s.db"
    shutil.copy(folder / "good.db", good)
    monkeypatch.chdir(tmp_path)
    before, listing = _sha(good), sorted(os.listdir(tmp_path))
    env = {"F": str(folder), "scenario": str(folder / "good.toml"), "good": str(good),
           "new": str(tmp_path / "new.db"), "tmp": str(tmp_path)}
    argv = _fill(c.argv, env)
    capfd.readouterr()
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code if isinstance(exc.code, int) else 1
    out, err = capfd.readouterr()
    check_one_line_exit_2(rc, err, c.names, argv)
    assert _sha(good) == before
    assert sorted(os.listdir(tmp_path)) == listing  # no new store, -wal, -shm or temp file
    assert _sha(folder / "good.db") == _sha(folder / "ro.db") or c.needs != "readonly"


def test_the_table_has_at_least_40_cases() -> None:
    assert len(CASES) >= 40


def test_unreachable_scheduler_is_one_line_and_creates_no_store(tmp_path: Path,
                                                                files) -> None:
    """``--scheduler tcp://127.0.0.1:1`` (nothing listening), as a real process."""
    folder, _ = files
    env = {**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "3s"}
    store = tmp_path / "new.db"
    proc = subprocess.run([sys.executable, "-m", "emcsim", "sweep", str(folder / "good.toml"),
                           "--store", str(store), "--scheduler", "tcp://127.0.0.1:1"],
                          capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120,
                          check=False)
    check_one_line_exit_2(proc.returncode, proc.stderr,
                          ("--scheduler", "tcp://127.0.0.1:1", "reach"),
                          ["sweep"])
    assert list(tmp_path.iterdir()) == []


def test_non_utf8_file_as_a_real_process(tmp_path: Path, files) -> None:
    folder, _ = files
    proc = subprocess.run([sys.executable, "-m", "emcsim", "run", str(folder / "binary.toml")],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120,
                          check=False)
    check_one_line_exit_2(proc.returncode, proc.stderr, ("binary.toml", "UTF-8"), ["run"])


def test_cases_are_json_safe() -> None:
    """The table doubles as the issue's record: every case is plain strings."""
    json.dumps({k: list(v.argv) for k, v in CASES.items()})


_REFUSALS = """
import contextlib, io, sys
from emcsim.cli import main
S = sys.argv[1]
argvs = [["run", S, "--set", "mpc.c=0"], ["study", "--set", "mpc.c=0"],
         ["study", "--replications", "1"], ["animate", S, "--set", "mpc.c=0"],
         ["plan", S, "--set", "mpc.c=0"], ["library", "--set", "mpc.c=0"],
         ["plot", "--figure", "5a", "--store", sys.argv[2]],
         ["plot", "--x", "seed", "--y", "cost_to_go", "--store", sys.argv[2]]]
codes = []
for argv in argvs:
    with contextlib.redirect_stderr(io.StringIO()):
        codes.append(main(argv))
heavy = [m for m in ("scipy.stats", "matplotlib", "emcsim.sim.episode", "emcsim.control.mpc")
         if m in sys.modules]
print(codes, heavy)
"""


def test_a_refusal_is_told_before_the_runners_are_imported(tmp_path: Path) -> None:
    """Bad arguments are checked before a command imports its runners (scipy.stats, the
    engine, matplotlib: about 2 s of a process), so a refusal comes at once: none of them is
    imported by the refusals of run, study, animate, plan, library and plot."""
    proc = subprocess.run([sys.executable, "-c", _REFUSALS, str(ROOT / "scenarios" /
                           "standard_mpc.toml"), str(tmp_path / "missing.db")],
                          capture_output=True, text=True, timeout=120, check=True)
    assert proc.stdout.strip() == f"{[2] * 8} []", proc.stdout + proc.stderr
