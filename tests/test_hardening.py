"""Hardening (issue 10): bad scenario input, the Python API's argument checks, bounds,
store paths, confined caches. Each test reproduces a defect found by trying emcsim as a new
user would; the processes, interrupts and clusters are in ``test_hardening_processes.py``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import shutil
import sqlite3
import stat
import subprocess
import time
from pathlib import Path

import pytest

from emcsim import run_episode
from emcsim.config import MAX_SEED, ConfigError, Scenario, SweepConfig, load_scenario
from emcsim.experiments.results import export_results
from emcsim.experiments.store import ResultStore
from emcsim.experiments.sweep import MAX_EPISODES, plan_tasks, run_sweep

ROOT = Path(__file__).resolve().parents[1]


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _sweep(axes: dict, **top) -> str:
    """A scenario file's text with these sweep axes (TOML keys quoted as given; a string
    value is TOML text)."""
    import json

    head = "".join(f"{k} = {json.dumps(v)}\n" for k, v in top.items())
    body = "".join(f"{json.dumps(k)} = {v if isinstance(v, str) else json.dumps(v)}\n"
                   for k, v in axes.items())
    return (head + "[mpc]\nmax_ticks = 20\n[sweep]\nreplications = 1\n[sweep.axes]\n" + body)


@pytest.fixture(scope="module")
def good_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small store holding one finished sweep."""
    d = tmp_path_factory.mktemp("good")
    sc = d / "good.toml"
    sc.write_text('[mpc]\nmax_ticks = 20\n[network]\nn_servers = 0\n[sweep]\nreplications = 1\n'
                  'controllers = ["mpc"]\n[sweep.axes]\n"network.latency" = [0]\n')
    run_sweep(sc, d / "good.db", workers=0, progress=False)
    return d / "good.db"


def _immutable(path: Path) -> bool:
    """Make ``path`` unwritable even for root (``chattr +i``); False where impossible."""
    if os.geteuid() != 0:
        path.chmod(0o555 if path.is_dir() else 0o444)
        return True
    if shutil.which("chattr") is None:
        return False
    return subprocess.run(["chattr", "+i", str(path)], capture_output=True,
                          check=False).returncode == 0


def _mutable(path: Path) -> None:
    if os.geteuid() == 0 and shutil.which("chattr"):
        subprocess.run(["chattr", "-i", str(path)], capture_output=True, check=False)
    path.chmod(0o755 if path.is_dir() else 0o644)


# -- scenario files ------------------------------------------------------------------------
def test_non_utf8_scenario_file_is_refused_naming_the_file(tmp_path: Path) -> None:
    p = tmp_path / "binary.toml"
    p.write_bytes(bytes(range(128, 256)) * 4)
    with pytest.raises(ConfigError, match=f"{p}.*not UTF-8"):
        load_scenario(p)


@pytest.mark.parametrize("text, shown", [
    ("seed = " + "9" * 5000 + "\n", "malformed TOML"),
    ("seed = " + "[" * 5000 + "]" * 5000 + "\n", "malformed TOML"),
    ("[world]\nobstacle_min_size = 1" + "0" * 400 + "\n", "world.obstacle_min_size"),
], ids=["5000-digit integer", "nesting 5000 deep", "float overflow"])
def test_pathological_toml_is_a_config_error(tmp_path: Path, text: str, shown: str) -> None:
    p = tmp_path / "odd.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=shown):
        load_scenario(p)


def test_oversized_scenario_file_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "big.toml"
    p.write_text("# " + "x" * (2 << 20) + "\n")
    with pytest.raises(ConfigError, match=f"{p}.*larger than"):
        load_scenario(p)


def test_rrt_star_without_a_path_is_a_config_error_naming_the_field() -> None:
    sc = Scenario().with_overrides({"reference.iterations": 10, "mpc.max_ticks": 40})
    with pytest.raises(ConfigError, match=r"reference\.iterations: 10 .*map 160") as info:
        run_episode(sc, 0)
    assert isinstance(info.value, RuntimeError)  # callers that caught RuntimeError still do


def test_sweep_without_a_reference_path_writes_nothing(tmp_path: Path,
                                                       good_store: Path) -> None:
    p = tmp_path / "norrt.toml"
    p.write_text('[reference]\niterations = 10\n[mpc]\nmax_ticks = 40\n[sweep]\n'
                 'replications = 1\n[sweep.axes]\n"network.latency" = [0]\n')
    new = tmp_path / "new.db"
    with pytest.raises(ConfigError, match="reference.iterations"):
        run_sweep(p, new, workers=1, progress=False)
    assert sorted(os.listdir(tmp_path)) == ["norrt.toml"]  # no store, no -wal, no -shm
    store = tmp_path / "s.db"
    shutil.copy(good_store, store)
    before = _sha(store)
    with pytest.raises(ConfigError, match="reference.iterations"):
        run_sweep(p, store, workers=0, progress=False)
    assert _sha(store) == before  # no runs row either


@pytest.mark.parametrize("axes", [
    {"network.latency": [0, 1], " network.latency": [2]},
    {"network.latency": [0, 1], "network.latency,network.availability": [[2, 0.5]]},
    {"network.latency,network.latency": [[1, 2]]},
    {"network.latency": [1, 1]},
    {"network.availability": [1, 1.0]},
    {"network.capacities": [[10], [10]]},
    {"network.load_lambda,network.load_mu": [[1, 2], [1.0, 2]]},
    {"name": ["a", "b"]},
    {"seed": [1, 2]},
    {"prior.cache_dir": ["a", "b"]},
    {"sweep.replications": [1, 2]},
    {"mpc": "[{c = 3}]"},
], ids=["leading space", "inside a multi-field axis", "one field twice", "repeated value",
        "int and float", "repeated list", "repeated pair", "name", "seed", "cache_dir",
        "sweep", "whole section"])
def test_duplicate_or_identity_free_axes_are_refused(tmp_path: Path, axes: dict) -> None:
    p = tmp_path / "dup.toml"
    p.write_text(_sweep(axes))
    with pytest.raises(ConfigError, match=r"sweep\.axes"):
        load_scenario(p)


def test_distinct_axes_still_pass_and_keep_their_hash() -> None:
    sc = load_scenario(ROOT / "scenarios" / "multi_agent.toml")
    hashes = [c.content_hash for _, c in sc.cells()]
    assert len(hashes) == len(set(hashes)) == 81
    spaced = SweepConfig(axes=(("network.load_lambda, network.load_mu", ((1, 2), (2, 4))),))
    assert len(dataclasses.replace(Scenario(), sweep=spaced).cells()) == 2


def test_too_many_cells_are_refused_before_they_are_built() -> None:
    t0 = time.monotonic()
    with pytest.raises(ConfigError, match=r"sweep\.axes: 1000000 cells"):
        SweepConfig(axes=(("world.map_id", tuple(range(1000))),
                          ("mpc.c", tuple(range(1, 1001)))))
    assert time.monotonic() - t0 < 10


# -- seeds and counts ----------------------------------------------------------------------
def test_seeds_are_bounded_by_sqlite_integers(tmp_path: Path) -> None:
    assert MAX_SEED == 2**63 - 1
    Scenario(seed=MAX_SEED)
    with pytest.raises(ConfigError, match=r"seed: 9223372036854775808 is out of range"):
        Scenario(seed=MAX_SEED + 1)
    one = dataclasses.replace(Scenario(seed=MAX_SEED), sweep=SweepConfig(replications=2))
    with pytest.raises(ConfigError, match=r"replications: 2 .*seed 9223372036854775807"):
        plan_tasks(one)
    assert len(plan_tasks(one, replications=1)) == 2
    store = tmp_path / "s.db"
    with pytest.raises(ConfigError, match="seed"):
        run_sweep(one, store, workers=0, progress=False)
    assert not store.exists()


@pytest.mark.parametrize("reps", [10_000_001, 10**12])
def test_huge_replications_are_refused_at_once(reps: int) -> None:
    t0 = time.monotonic()
    with pytest.raises(ConfigError, match=f"replications: {reps} .*at most {MAX_EPISODES}"):
        plan_tasks(Scenario(), reps)
    assert time.monotonic() - t0 < 1.0
    with pytest.raises(ConfigError, match="sweep.replications"):
        SweepConfig(replications=reps)


# -- the Python API ------------------------------------------------------------------------
@pytest.mark.parametrize("overrides", [None, {123: 5}, [("mpc.c", 5)], "mpc.c=5"])
def test_with_overrides_checks_its_argument(overrides: object) -> None:
    with pytest.raises(TypeError, match="overrides"):
        Scenario().with_overrides(overrides)  # type: ignore[arg-type]


def test_run_episode_checks_its_arguments() -> None:
    with pytest.raises(TypeError, match="scenario: .*dict.*Scenario"):
        run_episode({"mpc": {"c": 5}}, seed=0)  # type: ignore[arg-type]
    sc = Scenario().with_overrides({"mpc.max_ticks": 5})
    for seed in (True, 1.5, "a", None):
        with pytest.raises(TypeError, match="seed"):
            run_episode(sc, seed=seed)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="seed: -1"):
        run_episode(sc, seed=-1)
    import numpy as np

    assert run_episode(sc, seed=np.int64(3)).seed == 3


# -- names ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["x\u001b]0;TITLE\u0007\u001b[2J", "a\nb", "tab\there",
                                  "\u202eevil", "a\x7fb", "x" * 201])
def test_names_are_printable_and_short(tmp_path: Path, name: str) -> None:
    with pytest.raises(ConfigError, match="^name: "):
        Scenario(name=name)
    p = tmp_path / "n.toml"
    p.write_text(Scenario().to_toml().replace('name = "default"',
                                               "name = " + _toml_string(name)))
    with pytest.raises(ConfigError, match="^name: "):
        load_scenario(p)


def _toml_string(s: str) -> str:
    return '"' + "".join(c if c.isprintable() and c not in '"\\' else f"\\u{ord(c):04x}"
                         for c in s) + '"'


def test_printable_unicode_names_are_kept() -> None:
    assert Scenario(name="map \U0001f600 é").name == "map \U0001f600 é"


# -- the history cache ---------------------------------------------------------------------
@pytest.mark.parametrize("value", ["../escaped-cache", "/tmp/anywhere", "a/../../b", "~/x",
                                   "", ".", "a\\b", "a\x00b", "C:x"])
def test_a_scenario_file_cannot_choose_where_caches_go(tmp_path: Path, value: str) -> None:
    p = tmp_path / "c.toml"
    p.write_text("[prior]\ncache_dir = " + _toml_string(value) + "\n")
    with pytest.raises(ConfigError, match=r"prior\.cache_dir"):
        load_scenario(p)


def test_relative_cache_dirs_live_under_the_user_cache(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    from emcsim.sim.history import history_dir, history_path

    monkeypatch.delenv("EMCSIM_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    p = work / "h.toml"
    p.write_text('[mpc]\nmax_ticks = 20\n[prior]\nmode = "history"\nomega = 2\n'
                 'cache_dir = "mine/sub"\n')
    sc = load_scenario(p)
    root = tmp_path / "xdg" / "emcsim"
    assert history_dir(sc) == root / "mine" / "sub"
    assert history_path(sc, 2).parent == root / "mine" / "sub"
    assert history_dir(Scenario()) == root / "histories"
    run_episode(sc, 0, controller="empc")  # builds the history
    assert list(work.iterdir()) == [p]  # nothing written beside the scenario
    assert [f.name.startswith("history-") for f in (root / "mine" / "sub").iterdir()] == [True]
    for d in (root, root / "mine", root / "mine" / "sub"):
        assert stat.S_IMODE(d.stat().st_mode) == 0o700, d
    monkeypatch.setenv("EMCSIM_CACHE_DIR", str(tmp_path / "own"))
    assert history_dir(sc) == tmp_path / "own" / "mine" / "sub"
    # code (and --set) may still name an absolute folder
    code = Scenario().with_overrides({"prior.cache_dir": str(tmp_path / "abs")})
    assert history_dir(code) == tmp_path / "abs"
    with pytest.raises(ConfigError, match=r"prior\.cache_dir"):
        Scenario().with_overrides({"prior.cache_dir": "../up"})


def test_numba_cache_folder_is_owner_only(tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    import numba

    from emcsim import _numba_cache

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.delenv("EMCSIM_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    (tmp_path / "emcsim").mkdir(mode=0o755)  # an existing, too open folder is tightened
    old = numba.config.CACHE_DIR
    try:
        folder = Path(_numba_cache.configure_cache())
    finally:
        numba.config.CACHE_DIR = old
    assert folder.is_dir()
    for d in (folder, folder.parent, folder.parent.parent):
        assert stat.S_IMODE(d.stat().st_mode) == 0o700, d


# -- store paths ---------------------------------------------------------------------------
def test_bad_store_paths_are_refused_naming_the_path(tmp_path: Path) -> None:
    (tmp_path / "dir.db").mkdir()
    (tmp_path / "file").write_text("x")
    cases = {str(tmp_path / "dir.db"): "is a directory",
             "": "empty",
             str(tmp_path / "file" / "s.db"): "not a directory"}
    for path, shown in cases.items():
        with pytest.raises(ValueError, match=shown) as info:
            ResultStore(path)
        assert repr(path)[1:-1] in str(info.value) or path in str(info.value)
    assert sorted(os.listdir(tmp_path)) == ["dir.db", "file"]


def test_read_only_store_is_refused_and_leaves_no_wal(tmp_path: Path,
                                                      good_store: Path) -> None:
    store = tmp_path / "ro.db"
    shutil.copy(good_store, store)
    if not _immutable(store):
        pytest.skip("cannot make a file read-only here")
    try:
        with pytest.raises(ValueError, match=f"{store}: .*read-only"):
            ResultStore(store)
        with pytest.raises(ValueError, match="read-only"):
            run_sweep(good_store.parent / "good.toml", store, workers=0, progress=False)
        assert sorted(os.listdir(tmp_path)) == ["ro.db"]
        # reading an archived read-only store still works, and leaves nothing behind
        with ResultStore(store, create=False) as st:
            assert st.count() == 1
        assert sorted(os.listdir(tmp_path)) == ["ro.db"]
    finally:
        _mutable(store)


def test_store_in_a_read_only_folder_is_refused(tmp_path: Path) -> None:
    folder = tmp_path / "locked"
    folder.mkdir()
    if not _immutable(folder):
        pytest.skip("cannot make a folder read-only here")
    try:
        with pytest.raises(ValueError, match="read-only"):
            ResultStore(folder / "s.db")
        assert list(folder.iterdir()) == []
    finally:
        _mutable(folder)


def test_store_writers_create_a_schema_once_under_contention(tmp_path: Path) -> None:
    """Many connections in one process racing to create a store (the cross-process race is
    in test_hardening_processes.py)."""
    import threading

    path = tmp_path / "race.db"
    errors: list[BaseException] = []
    barrier = threading.Barrier(8)

    def open_it() -> None:
        try:
            barrier.wait()
            ResultStore(path).close()
        except BaseException as exc:  # noqa: BLE001 - collected and asserted
            errors.append(exc)

    threads = [threading.Thread(target=open_it) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    with sqlite3.connect(path) as conn:
        assert conn.execute("SELECT count(*) FROM meta").fetchone()[0] == 2


# -- export --------------------------------------------------------------------------------
def test_export_refuses_bad_destinations(tmp_path: Path, good_store: Path) -> None:
    (tmp_path / "out").mkdir()
    (tmp_path / "file").write_text("x")
    before = _sha(good_store)
    for dest, shown in ((tmp_path / "out", "is a directory"),
                        (tmp_path / "file" / "x.csv", "not a directory"),
                        (good_store, "result store")):
        with pytest.raises(ValueError, match=shown):
            export_results(good_store, "csv", dest)
    assert _sha(good_store) == before
    assert sorted(os.listdir(tmp_path)) == ["file", "out"]
    # a missing folder is created (documented), like the figures' folders
    made = export_results(good_store, "csv", tmp_path / "new" / "deep" / "x.csv")
    assert made.read_text().startswith("sweep_hash")


def test_export_into_a_read_only_folder_is_refused(tmp_path: Path, good_store: Path) -> None:
    folder = tmp_path / "locked"
    folder.mkdir()
    if not _immutable(folder):
        pytest.skip("cannot make a folder read-only here")
    try:
        with pytest.raises(ValueError, match="read-only"):
            export_results(good_store, "csv", folder / "x.csv")
    finally:
        _mutable(folder)


def test_plan_tasks_with_only_equals_filtering_the_grid_and_bounds_only_those() -> None:
    sc = dataclasses.replace(Scenario(), sweep=SweepConfig(
        axes=(("network.latency", (0, 1, 2)),), replications=4, controllers=("empc", "mpc")))
    want = {(2, 1, "mpc"), (0, 3, "empc"), (0, 3, "mpc"), (1, 0, "empc"), (9, 0, "mpc"),
            (0, 7, "mpc")}  # the last two lie outside the grid and are dropped
    full = [t for t in plan_tasks(sc) if t.key in want]
    assert plan_tasks(sc, only=want) == full
    # a planner asking for a few tasks of a huge grid is not refused for the grid's size
    assert len(plan_tasks(sc, 10**7, only={(0, 5_000_000, "mpc")})) == 1
    with pytest.raises(ConfigError, match="replications"):
        plan_tasks(sc, 10**7)


def test_duplicate_controllers_are_refused() -> None:
    with pytest.raises(ConfigError, match="sweep.controllers"):
        SweepConfig(controllers=("mpc", "mpc"))
    with pytest.raises(ConfigError, match="sweep.controllers"):
        SweepConfig.from_dict({"controllers": False})


def test_a_second_writer_lock_is_refused(tmp_path: Path) -> None:
    from emcsim.experiments.store import StoreBusyError

    with ResultStore(tmp_path / "s.db") as first:
        first.lock()
        with ResultStore(tmp_path / "s.db") as second:  # readers and writers may open it
            with pytest.raises(StoreBusyError, match="in use by another emcsim sweep"):
                second.lock()
    with ResultStore(tmp_path / "s.db") as again:  # released on close
        again.lock()


def test_run_sweep_checks_its_argument_types(tmp_path: Path) -> None:
    with pytest.raises(TypeError, match="scenario"):
        run_sweep({"mpc": {"c": 5}}, tmp_path / "s.db")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="store_path"):
        run_sweep(Scenario(), None)  # type: ignore[arg-type]
    assert list(tmp_path.iterdir()) == []
