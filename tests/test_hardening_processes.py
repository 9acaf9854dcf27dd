"""Hardening (issue 10): processes, concurrency, interrupts and clusters.

Real processes throughout: a SIGKILLed driver must not leave workers behind, Ctrl-C ends a
sweep with one line, two processes may create one store at once, and a Dask cluster whose
workers cannot run emcsim (or run another version), or that loses every worker, ends the
sweep with a clear message instead of a hang.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from helpers import NO_EMCSIM_PRELOAD, alive

from emcsim.config import ConfigError

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable


def _scenario(path: Path, replications: int = 8, latencies: tuple[int, ...] = (0, 1)) -> Path:
    path.write_text(textwrap.dedent(f"""\
        name = "hardening"
        [mpc]
        max_ticks = 30
        [network]
        n_servers = 1
        [sweep]
        replications = {replications}
        [sweep.axes]
        "network.latency" = {list(latencies)}
        """))
    return path


def _rows(path: Path) -> int:
    try:
        with contextlib.closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True)) as conn:
            return conn.execute("SELECT count(*) FROM episodes").fetchone()[0]
    except sqlite3.Error:
        return 0


def _reap_kill(pids: list[int]) -> None:
    """Clean-up after a failed test: end the processes this test started, by PID."""
    for pid in alive(pids):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_sweep(tmp_path: Path, workers: int, delay: float, start: str = "",
                 **popen) -> tuple[subprocess.Popen, Path]:
    sc = _scenario(tmp_path / "s.toml")
    store = tmp_path / "s.db"
    env = {**os.environ, "EMCSIM_TEST_TASK_DELAY_S": str(delay), "EMCSIM_WORKER_START": start}
    # SIGINT as a terminal leaves it: a shell ignores it in the jobs it puts in the
    # background, and the children of a test run started that way would inherit the ignore
    proc = subprocess.Popen([PY, "-m", "emcsim", "sweep", str(sc), "--store", str(store),
                             "--workers", str(workers), "--quiet"], cwd=tmp_path, env=env,
                            start_new_session=True, preexec_fn=_default_sigint, **popen)
    return proc, store


def _wait_rows(proc: subprocess.Popen, store: Path, n: int, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while _rows(store) < n and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the sweep ended before the signal"
    assert _rows(store) >= n


def _workers(pid: int) -> list[int]:
    psutil = pytest.importorskip("psutil")
    return [p.pid for p in psutil.Process(pid).children(recursive=True)]


def _forked(pid: int, kids: list[int]) -> bool:
    """Whether the workers among ``kids`` of the driver ``pid`` were forked by a fork server
    (their parent is a child of the driver) rather than spawned (the driver's children)."""
    psutil = pytest.importorskip("psutil")
    return any(psutil.Process(k).ppid() != pid for k in kids)


#: The ways local workers start (EMCSIM_WORKER_START; "": the default, the fork server).
STARTS = ["spawn"] + (["forkserver"] if sys.platform.startswith("linux") else [])


# -- orphans -------------------------------------------------------------------------------
@pytest.mark.parametrize("start", STARTS)
def test_sigkill_of_the_driver_leaves_no_worker(tmp_path: Path, start: str) -> None:
    pytest.importorskip("psutil")
    proc, store = _start_sweep(tmp_path, workers=2, delay=0.25, start=start)
    kids: list[int] = []
    try:
        _wait_rows(proc, store, 2)
        kids = _workers(proc.pid)
        assert len(kids) >= 2, kids  # two workers (and the resource tracker, fork server)
        assert _forked(proc.pid, kids) == (start == "forkserver")
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 10
        while alive(kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert alive(kids) == [], "workers outlived their driver by 10 s"
    finally:
        _reap_kill([proc.pid, *kids])
    assert 2 <= _rows(store) < 32


# -- Ctrl-C --------------------------------------------------------------------------------
@pytest.mark.parametrize("start", STARTS)
def test_ctrl_c_ends_a_sweep_with_one_line_and_stops_workers(tmp_path: Path,
                                                             start: str) -> None:
    pytest.importorskip("psutil")
    proc, store = _start_sweep(tmp_path, workers=2, delay=0.25, start=start,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    kids: list[int] = []
    try:
        _wait_rows(proc, store, 2)
        kids = _workers(proc.pid)
        assert _forked(proc.pid, kids) == (start == "forkserver")
        os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches the whole group
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, err
        assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
        lines = err.strip().splitlines()
        assert len(lines) == 1, err
        m = re.search(r"interrupted: (\d+) of 32 episodes stored in .*s\.db; run the same "
                      r"command to resume", lines[0])
        assert m, lines[0]
        assert int(m.group(1)) == _rows(store)
        deadline = time.monotonic() + 10
        while alive(kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert alive(kids) == []
    finally:
        _reap_kill([proc.pid, *kids])
    again = subprocess.run([PY, "-m", "emcsim", "sweep", str(tmp_path / "s.toml"), "--store",
                            str(store), "--workers", "0", "--quiet"], cwd=tmp_path,
                           capture_output=True, text=True, timeout=300, check=False)
    assert again.returncode == 0, again.stderr
    assert _rows(store) == 32


# -- worker restarts -----------------------------------------------------------------------
def test_the_summary_counts_worker_restarts(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch,
                                            capfd: pytest.CaptureFixture[str]) -> None:
    from emcsim.cli import main

    sc = _scenario(tmp_path / "s.toml", replications=2)
    monkeypatch.setenv("EMCSIM_TEST_CRASH_ONCE", str(tmp_path / "crashed"))
    assert main(["sweep", str(sc), "--store", str(tmp_path / "s.db"), "--workers", "2",
                 "--quiet"]) == 0
    out = capfd.readouterr().out
    m = re.search(r"(\d+) worker restarts? \(batches retried\)", out)
    assert m and int(m.group(1)) >= 1, out
    monkeypatch.delenv("EMCSIM_TEST_CRASH_ONCE")
    assert main(["sweep", str(sc), "--store", str(tmp_path / "s.db"), "--workers", "0",
                 "--quiet"]) == 0
    assert "0 worker restarts" in capfd.readouterr().out


# -- two processes, one new store ----------------------------------------------------------
_CREATOR = textwrap.dedent("""\
    import json, sys, time
    from emcsim.experiments.store import EpisodeRow, ResultStore
    me = int(sys.argv[1])
    print("ready", flush=True)
    plan = json.loads(sys.stdin.readline())
    out = []
    for path, start in plan:
        while time.time() < start:
            pass
        try:
            with ResultStore(path) as st:
                st.add_run("h", "n", "toml", "0")
                st.add([EpisodeRow("h", 0, me, "mpc", "c", {}, me, {"valid": True}, "0")])
            out.append("ok")
        except Exception as exc:
            out.append(f"{type(exc).__name__}: {exc}")
    print(json.dumps(out), flush=True)
    """)


def test_two_processes_create_one_new_store_at_once_20_times(tmp_path: Path) -> None:
    procs = [subprocess.Popen([PY, "-c", _CREATOR, str(k)], cwd=REPO, text=True,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE) for k in (0, 1)]
    try:
        for p in procs:
            assert p.stdout.readline().strip() == "ready"
        t0 = time.time() + 0.5
        plan = [(str(tmp_path / f"t{k}.db"), t0 + 0.25 * k) for k in range(20)]
        for p in procs:
            p.stdin.write(json.dumps(plan) + "\n")
            p.stdin.flush()
        results = [json.loads(p.communicate(timeout=120)[0].strip().splitlines()[-1])
                   for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    failures = [r for rs in results for r in rs if r != "ok"]
    assert failures == [], failures
    for path, _ in plan:
        with contextlib.closing(sqlite3.connect(path)) as conn:
            assert conn.execute("SELECT count(*) FROM meta").fetchone()[0] == 2
            assert conn.execute("SELECT count(*) FROM episodes").fetchone()[0] == 2
            assert conn.execute("SELECT count(*) FROM runs").fetchone()[0] == 1


def test_two_sweeps_into_one_store_one_runs_the_other_is_told(tmp_path: Path) -> None:
    """The documented contract: one sweep writes a store at a time; a second one started
    meanwhile exits 2 with one line naming the store (nothing is computed twice)."""
    sc = _scenario(tmp_path / "s.toml", replications=8)  # 24 tasks: the first sweep's
    store = tmp_path / "s.db"                               # later ones wait for the gate
    gate = tmp_path / "gate"
    env = {**os.environ, "EMCSIM_TEST_TASK_GATE": str(gate)}
    cmd = [PY, "-m", "emcsim", "sweep", str(sc), "--store", str(store), "--workers", "0",
           "--quiet"]
    first = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        _wait_rows(first, store, 1)
        second = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True,
                                timeout=120, check=False)
        assert first.poll() is None  # the second met the first still running
        gate.touch()
        out, err = first.communicate(timeout=120)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == 0, err
    assert second.returncode == 2, second.stderr
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in second.stderr
    assert "--store" in lines[0] and "another emcsim sweep" in lines[0], lines[0]
    assert _rows(store) == 32


# -- Dask ----------------------------------------------------------------------------------
def _tiny():
    import dataclasses

    from emcsim.config import Scenario, SweepConfig

    base = Scenario().with_overrides({"mpc.max_ticks": 30})
    return dataclasses.replace(base, name="tiny", sweep=SweepConfig(
        axes=(("network.latency", (0, 1)),), replications=2))


def test_unreachable_and_malformed_schedulers(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    import dask

    from emcsim.experiments.sweep import run_sweep

    store = tmp_path / "s.db"
    for bad in ("tcp://host:39061x", "http://127.0.0.1:1", "tcp://127.0.0.1:0", "tcp://:1",
                "", "tcp://127.0.0.1"):
        with pytest.raises(ConfigError, match="scheduler"):
            run_sweep(_tiny(), store, scheduler=bad, progress=False)
    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):
        t0 = time.monotonic()
        with pytest.raises(ConfigError, match=r"scheduler: 'tcp://127\.0\.0\.1:1' cannot be "
                                              "reached"):
            run_sweep(_tiny(), store, scheduler="tcp://127.0.0.1:1", progress=False)
        assert time.monotonic() - t0 < 30
    assert list(tmp_path.iterdir()) == []


_NO_EMCSIM = NO_EMCSIM_PRELOAD

_OTHER_VERSION = textwrap.dedent("""\
    import emcsim

    emcsim.__version__ = "0.0.0+other"
    """)


@contextlib.contextmanager
def _cluster_with_worker(tmp_path: Path, preload: str | None):
    import logging

    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=0, processes=True, dashboard_address=":0",
                                  silence_logs=logging.CRITICAL) as cluster:
        cmd = [PY, "-m", "distributed.cli.dask_worker", cluster.scheduler_address,
               "--nworkers", "1", "--nthreads", "1", "--no-dashboard"]
        if preload is not None:
            (tmp_path / "preload_mod.py").write_text(preload)
            cmd += ["--preload", str(tmp_path / "preload_mod.py")]
        worker = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            with distributed.Client(cluster) as client:
                client.wait_for_workers(1, timeout=120)
            yield cluster, worker
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(worker.pid, signal.SIGKILL)
            worker.wait(timeout=30)


@pytest.mark.parametrize("preload, shown", [(_NO_EMCSIM, "No module named 'emcsim'"),
                                            (_OTHER_VERSION, "0.0.0+other")],
                         ids=["without emcsim", "another version"])
def test_dask_workers_that_cannot_run_this_emcsim_are_named(tmp_path: Path, preload: str,
                                                            shown: str) -> None:
    from emcsim.experiments.sweep import run_sweep

    store = tmp_path / "s.db"
    with _cluster_with_worker(tmp_path, preload) as (cluster, _):
        t0 = time.monotonic()
        with pytest.raises(ConfigError, match=re.escape(shown)) as info:
            run_sweep(_tiny(), store, scheduler=cluster.scheduler_address, progress=False)
        assert time.monotonic() - t0 < 60
    assert "scheduler" in str(info.value) and "worker" in str(info.value)
    assert not store.exists()


def test_a_cluster_that_loses_every_worker_stops_the_sweep(tmp_path: Path,
                                                           monkeypatch) -> None:
    from emcsim.experiments.sweep import SweepError, run_sweep

    monkeypatch.setenv("EMCSIM_TEST_TASK_DELAY_S", "0.5")
    store = tmp_path / "s.db"
    with _cluster_with_worker(tmp_path, None) as (cluster, worker):
        def kill_soon() -> None:
            deadline = time.monotonic() + 120
            while _rows(store) < 1 and time.monotonic() < deadline:
                time.sleep(0.05)
            os.killpg(worker.pid, signal.SIGKILL)

        import threading

        killer = threading.Thread(target=kill_soon, daemon=True)
        killer.start()
        t0 = time.monotonic()
        with pytest.raises(SweepError, match="no workers for 3 s"):
            run_sweep(_tiny(), store, scheduler=cluster.scheduler_address, progress=False,
                      batch_size=1, no_worker_timeout_s=3.0)
        assert time.monotonic() - t0 < 90
        killer.join(timeout=5)
    assert 1 <= _rows(store) < 8
