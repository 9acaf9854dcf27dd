"""Sweeps into the result store: resume, crashes, kill -9, determinism, bad input, export."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

import emcsim
from emcsim.config import ConfigError, Scenario, SweepConfig
from emcsim.experiments.store import EpisodeRow, ResultStore
from emcsim.experiments.sweep import (
    SweepError,
    export_results,
    load_results,
    make_batches,
    plan_tasks,
    run_sweep,
)

REPO = Path(__file__).resolve().parents[1]


def tiny(n_servers: tuple[int, ...] = (0, 2), latency: tuple[int, ...] = (1,),
         replications: int = 3) -> Scenario:
    """A 40-tick scenario with a small sweep (2 cells x 3 replications x 2 controllers)."""
    base = Scenario().with_overrides({"mpc.max_ticks": 40})
    sweep = SweepConfig(axes=(("network.n_servers", n_servers), ("network.latency", latency)),
                        replications=replications)
    return dataclasses.replace(base, name="tiny", sweep=sweep)


def records(path: Path) -> dict[tuple, str]:
    """Key -> record as canonical JSON (NaN-safe comparison)."""
    with ResultStore(path, create=False) as store:
        return {(r["scenario_hash"], r["cell"], r["replication"], r["controller"]):
                json.dumps(r["record"], sort_keys=True) for r in store.records()}


def count_rows(path: Path) -> int:
    with contextlib.closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True)) as conn:
        return conn.execute("SELECT count(*) FROM episodes").fetchone()[0]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[tuple, str]]:
    """The tiny sweep run once with one worker process: (store path, records)."""
    path = tmp_path_factory.mktemp("ref") / "ref.db"
    summary = run_sweep(tiny(), path, workers=1, progress=False)
    assert (summary.total, summary.ran, summary.skipped, summary.cells) == (12, 12, 0, 2)
    return path, records(path)


def test_plan_tasks_and_batches() -> None:
    sc = tiny()
    tasks = plan_tasks(sc)
    assert len(tasks) == 12
    assert len({t.key for t in tasks}) == 12
    assert all(t.seed == sc.seed + t.replication for t in tasks)
    assert [t.key for t in tasks[:3]] == [(0, 0, "mpc"), (0, 0, "empc"), (0, 1, "mpc")]
    assert len(plan_tasks(sc, replications=5)) == 20
    assert len(plan_tasks(dataclasses.replace(sc, sweep=None))) == 2
    batches = make_batches(tasks, 5)
    assert [len(b) for b in batches] == [5, 5, 2]
    assert [t for b in batches for t in b] == tasks
    assert all(1 <= len(b) <= 32 for b in make_batches(tasks * 100, parallelism=2))
    with pytest.raises(ConfigError, match="replications"):
        plan_tasks(sc, replications=0)


def test_store_round_trip(tmp_path: Path) -> None:
    rec = {"valid": False, "reason": "timeout", "ticks": 3, "cost_to_go": 1.5,
           "min_clearance": math.inf, "rtt_mean_s": math.nan, "controller": "empc"}
    row = EpisodeRow("h", 1, 2, "empc", "c", {"network.capacities": [5, 10]}, 7, rec, "0")
    with ResultStore(tmp_path / "s.db") as store:
        assert store.add([row, row]) == 1
        assert store.add([dataclasses.replace(row, replication=3)]) == 1
        (got, _) = store.records("h")
        assert got["overrides"] == {"network.capacities": [5, 10]} and got["seed"] == 7
        assert json.dumps(got["record"]) == json.dumps(rec)  # NaN and inf kept
        assert store.done_keys("h") == {(1, 2, "empc"), (1, 3, "empc")}
        assert store.done_keys("other") == set() and store.records("other") == []
        sql = ("SELECT json_extract(record, '$.cost_to_go'), cost_to_go, "
               "min_clearance IS NULL, valid FROM episodes LIMIT 1")
        assert store.conn.execute(sql).fetchone() == (1.5, 1.5, 1, 0)
        assert store.conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_resume_adds_nothing(tmp_path: Path, reference: tuple[Path, dict]) -> None:
    ref_path, ref = reference
    path = tmp_path / "s.db"
    shutil.copy(ref_path, path)
    again = run_sweep(tiny(), path, workers=1, progress=False)
    assert (again.ran, again.skipped) == (0, 12)
    assert records(path) == ref
    with ResultStore(path) as store:
        assert store.count() == 12 == len(store.done_keys(tiny().content_hash))
        (run,) = store.runs()
        assert run["emcsim_version"] == emcsim.__version__
        assert Scenario.from_dict(tomllib.loads(run["scenario_toml"])) == tiny()
        # adding the same rows again inserts nothing
        rows = [EpisodeRow(r["scenario_hash"], r["cell"], r["replication"], r["controller"],
                           r["cell_hash"], r["overrides"], r["seed"], r["record"],
                           r["emcsim_version"]) for r in store.records()]
        assert store.add(rows) == 0 and store.add([]) == 0 and store.count() == 12
    more = run_sweep(tiny(), path, workers=0, replications=4, progress=False)
    assert (more.ran, more.skipped, more.total) == (4, 12, 16)
    got = records(path)
    assert len(got) == 16 and all(got[k] == v for k, v in ref.items())


def test_sigkill_mid_run_then_resume(tmp_path: Path) -> None:
    sc = tiny(n_servers=(0, 1, 2), latency=(1, 2), replications=5)  # 60 tasks
    toml, path = tmp_path / "kill.toml", tmp_path / "kill.db"
    toml.write_text(sc.to_toml())
    code = ("from emcsim.experiments.sweep import run_sweep; "
            f"run_sweep({str(toml)!r}, {str(path)!r}, workers=1, batch_size=3, "
            "progress=False)")
    env = {**os.environ, "EMCSIM_TEST_TASK_DELAY_S": "0.03"}
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, env=env,
                            start_new_session=True)
    seen, deadline = 0, time.monotonic() + 90
    try:
        while seen < 9 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
            with contextlib.suppress(sqlite3.Error):
                seen = count_rows(path)
        assert proc.poll() is None, "the sweep ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)  # its worker, if still alive
        proc.wait(timeout=30)
    at_kill = count_rows(path)
    assert 9 <= at_kill < 60
    with ResultStore(path) as store:
        assert store.integrity_check() == ["ok"]
    resumed = run_sweep(toml, path, workers=0, progress=False)
    assert (resumed.skipped, resumed.ran) == (at_kill, 60 - at_kill)
    with ResultStore(path) as store:
        assert store.integrity_check() == ["ok"]
        assert store.count() == 60
        keys = store.conn.execute("SELECT count(DISTINCT cell || '/' || replication || '/' || "
                                  "controller) FROM episodes").fetchone()[0]
        assert keys == 60
    fresh = tmp_path / "fresh.db"
    run_sweep(sc, fresh, workers=0, progress=False)
    assert records(path) == records(fresh)


def test_crashed_worker_is_retried(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                   reference: tuple[Path, dict]) -> None:
    marker = tmp_path / "crashed"
    monkeypatch.setenv("EMCSIM_TEST_CRASH_ONCE", str(marker))
    path = tmp_path / "crash.db"
    summary = run_sweep(tiny(), path, workers=2, batch_size=2, progress=False)
    assert marker.exists() and summary.restarts >= 1
    assert summary.ran == 12
    assert records(path) == reference[1]


def test_retry_limit_raises_and_keeps_completed_rows(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch,
                                                     reference: tuple[Path, dict]) -> None:
    monkeypatch.setenv("EMCSIM_TEST_CRASH_ONCE", str(tmp_path / "crashed"))
    path = tmp_path / "limit.db"
    with pytest.raises(SweepError, match="run again to resume"):
        run_sweep(tiny(), path, workers=1, batch_size=2, max_retries=0, progress=False)
    # a store this failed run created and left empty is removed (issue 21)
    assert not path.exists() or 0 < count_rows(path) < 12
    monkeypatch.delenv("EMCSIM_TEST_CRASH_ONCE")
    run_sweep(tiny(), path, workers=0, progress=False)
    assert records(path) == reference[1]


def test_two_workers_match_one(tmp_path: Path, reference: tuple[Path, dict]) -> None:
    path = tmp_path / "w2.db"
    run_sweep(tiny(), path, workers=2, batch_size=1, progress=False)
    assert records(path) == reference[1]


def test_episode_error_is_raised_and_other_batches_kept(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch,
                                                        reference: tuple[Path, dict]) -> None:
    from concurrent.futures import ThreadPoolExecutor

    import emcsim.sim.episode as sweep  # the workers' run_episode (looked up per batch)

    real = sweep.run_episode

    def flaky(scenario: Scenario, seed: int, *, controller: str) -> object:
        if seed == 2 and controller == "empc" and scenario.network.n_servers == 2:
            raise FloatingPointError("injected")
        return real(scenario, seed, controller=controller)

    monkeypatch.setattr(sweep, "run_episode", flaky)
    path = tmp_path / "err.db"
    with ThreadPoolExecutor(2) as ex:
        with pytest.raises(FloatingPointError, match="injected"):
            run_sweep(tiny(), path, executor=ex, workers=2, batch_size=1, progress=False)
        assert ex.submit(int, "7").result() == 7  # a passed executor is not shut down
    assert records(path) == {k: v for k, v in reference[1].items() if k[1:] != (1, 2, "empc")}
    monkeypatch.setattr(sweep, "run_episode", real)
    assert run_sweep(tiny(), path, workers=0, progress=False).ran == 1
    assert records(path) == reference[1]


def test_dask_cluster_matches_one_worker(tmp_path: Path, reference: tuple[Path, dict]) -> None:
    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed "
                                      "(pip install 'dask[distributed]')")
    import logging

    # four worker processes; the tasks packed by their measured time (the default on Dask,
    # emcsim.experiments.packing), then again with a short target and with fixed batches
    with distributed.LocalCluster(n_workers=4, processes=True, threads_per_worker=1,
                                  dashboard_address=":0", silence_logs=logging.ERROR) as cluster:
        got = {}
        for name, kw in (("packed", {}), ("short", {"task_seconds": 0.01}),
                         ("fixed", {"batch_size": 5})):
            path = tmp_path / f"dask-{name}.db"
            got[name] = run_sweep(tiny(), path, scheduler=cluster.scheduler_address,
                                  progress=False, **kw)
            assert got[name].ran == 12
            assert records(path) == reference[1], name  # the local pool's records
    # 9 tasks are simulated (3 standard-MPC episodes of an MPC-equivalent cell are copies)
    assert all(g.simulated == 9 for g in got.values())
    assert 1 <= got["packed"].batches <= 9
    assert got["fixed"].batches == 2


BAD = {
    "unknown axis key": ('"network.bogus" = [1, 2]', "network.bogus"),
    "unknown section": ('"netwrk.latency" = [1]', "netwrk.latency"),
    "empty axis": ('"network.latency" = []', "sweep.axes.network.latency"),
    "negative count in an axis": ('"network.n_servers" = [-1, 2]', "network.n_servers"),
    "negative replications": ("replications = -2", "sweep.replications"),
    "malformed TOML": ('"network.latency" = [1, 2', "malformed TOML"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scenario_leaves_store_untouched(tmp_path: Path, reference: tuple[Path, dict],
                                             case: str) -> None:
    path = tmp_path / "s.db"
    shutil.copy(reference[0], path)
    before = path.read_bytes()
    line, field = BAD[case]
    # the TOML writer (tomli-w) puts each array element on a line of its own, so the
    # [sweep.axes] table is written out here with one line per axis, then edited
    head, _ = tiny().to_toml().split("[sweep.axes]\n")
    lines = [*head.splitlines(), "[sweep.axes]", '"network.n_servers" = [0, 2]',
             '"network.latency" = [1]']
    assert Scenario.from_dict(tomllib.loads("\n".join(lines))) == tiny()
    key = line.split("=")[0].strip()
    same = [i for i, x in enumerate(lines) if x.split("=")[0].strip() == key]
    lines[same[0] if same else lines.index('"network.latency" = [1]')] = line
    text = "\n".join(lines) + "\n"
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        run_sweep(bad, path, workers=0, progress=False)
    assert path.read_bytes() == before
    assert not Path(f"{path}-wal").exists()


def test_bad_arguments_raise_before_the_store(tmp_path: Path) -> None:
    path = tmp_path / "none.db"
    for kwargs in ({"workers": -1}, {"replications": 0}, {"batch_size": 0},
                   {"max_retries": -1}, {"workers": 1.5}):
        with pytest.raises(ConfigError):
            run_sweep(tiny(), path, progress=False, **kwargs)
    with pytest.raises(ConfigError, match="cannot read"):
        run_sweep(tmp_path / "missing.toml", path, progress=False)
    assert not path.exists()


def test_store_refuses_foreign_and_corrupt_files(tmp_path: Path,
                                                 reference: tuple[Path, dict]) -> None:
    text = tmp_path / "notes.db"
    text.write_text("not a database\n" * 100)
    with pytest.raises(ValueError, match=str(text)):
        ResultStore(text)
    other = tmp_path / "other.db"
    with contextlib.closing(sqlite3.connect(other)) as conn:
        conn.execute("CREATE TABLE foo (x)")
        conn.commit()
    before = other.read_bytes()
    with pytest.raises(ValueError, match=f"{other}: not an emcsim result store"):
        ResultStore(other)
    assert other.read_bytes() == before
    broken = tmp_path / "broken.db"
    data = bytearray(reference[0].read_bytes())
    data[4096:] = b"\xa5" * (len(data) - 4096)
    broken.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=str(broken)):
        ResultStore(broken)
    with pytest.raises(ValueError, match=str(broken)):
        run_sweep(tiny(), broken, workers=0, progress=False)
    with pytest.raises(FileNotFoundError):
        ResultStore(tmp_path / "absent.db", create=False)


def test_load_results_and_export(tmp_path: Path, reference: tuple[Path, dict]) -> None:
    pd = pytest.importorskip("pandas", reason="load_results needs pandas")
    df = load_results(reference[0])
    assert len(df) == 12
    for col in ("sweep_hash", "cell", "replication", "controller", "seed", "cell_hash",
                "network.n_servers", "network.latency", "valid", "reason", "ticks",
                "cost_to_go", "blind_spot_ticks", "rtt_mean_s"):
        assert col in df.columns, col
    assert not df.duplicated(["sweep_hash", "cell", "replication", "controller"]).any()
    assert set(df["network.n_servers"]) == {0, 2} and set(df["network.latency"]) == {1}
    assert (df["seed"] == tiny().seed + df["replication"]).all()
    assert set(df["sweep_hash"]) == {tiny().content_hash}
    assert df.groupby("controller").size().to_dict() == {"empc": 6, "mpc": 6}
    out = export_results(reference[0], "csv", tmp_path / "out" / "r.csv")
    back = pd.read_csv(out)
    pd.testing.assert_frame_equal(back, df, check_dtype=False)
    assert sorted(p.name for p in out.parent.iterdir()) == ["r.csv"]
    if _has("pyarrow"):  # parquet is optional
        pq = export_results(reference[0], "parquet", tmp_path / "r.parquet")
        pd.testing.assert_frame_equal(pd.read_parquet(pq), df, check_dtype=False)
    with pytest.raises(ValueError, match="fmt"):
        export_results(reference[0], "xlsx", tmp_path / "r.xlsx")


def _has(module: str) -> bool:
    try:
        __import__(module)
    except ImportError:
        return False
    return True


def test_mpc_episodes_are_shared_by_network_only_cells(tmp_path: Path) -> None:
    """MPC runs once per (MPC-equivalent cells, replication); every stored row still equals
    the record of running that cell directly."""
    from emcsim.config import SweepConfig
    from emcsim.sim.episode import run_episode

    base = Scenario().with_overrides({"mpc.max_ticks": 60, "network.latency": 1})
    sc = dataclasses.replace(base, sweep=SweepConfig(
        axes=(("network.n_servers", (0, 3)), ("world.map_id", (160, 878))), replications=2))
    tasks = plan_tasks(sc)
    from emcsim.experiments.sweep import share_mpc_tasks

    dispatch, followers = share_mpc_tasks(sc, tasks)
    assert sum(t.controller == "mpc" for t in dispatch) == 2 * 2  # 2 maps x 2 replications
    assert sum(len(v) for v in followers.values()) == 4
    summary = run_sweep(sc, tmp_path / "s.db", workers=0, progress=False)
    assert summary.ran == len(tasks)
    with ResultStore(tmp_path / "s.db", create=False) as store:
        rows = store.records(sc.content_hash)
    assert len(rows) == len(tasks)
    cells = sc.cells()
    for row in rows:
        direct = run_episode(cells[row["cell"]][1], row["seed"], controller=row["controller"])
        assert _same_record(row["record"], direct.record())


def _same_record(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        a[k] == b[k] or (isinstance(a[k], float) and a[k] != a[k] and b[k] != b[k]) for k in a)
