"""How commands end (issue 21, groups 6 and 7), as tables of real processes.

Group 7, endings: Ctrl-C (SIGINT) and SIGTERM sent to a sweep or a plan at different
moments (while it prepares, while batches run, with 0 or 2 workers) and to a command that
keeps no store. Every case: the exit code (130 for SIGINT, 143 for SIGTERM), one stderr
line, no traceback and no ``resource_tracker`` warning, the stored count in the line equal
to the store's rows (or no store at all when none was written), no worker process left, and
the store sound and resumable. Group 6, Dask: a scheduler without workers and a worker that
cannot import emcsim (and reports other package versions) are each one line and exit 2,
with no store.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import NamedTuple

import pytest
from helpers import NO_EMCSIM_PRELOAD, alive

PY = sys.executable
SCENARIO = textwrap.dedent("""\
    name = "endings"
    [mpc]
    max_ticks = 30
    [network]
    n_servers = 1
    [sweep]
    replications = 6
    [sweep.axes]
    "network.latency" = [0, 1]
    """)
PLAN = textwrap.dedent("""\
    name = "endings-plan"
    [mpc]
    max_ticks = 30
    [network]
    n_servers = 1
    """)


class Ending(NamedTuple):
    command: str  # "sweep", "plan" or "run"
    workers: int
    signum: int
    when: str  # "prepare": during the preparation; "rows": once 2 episodes are stored
    line: str  # a regular expression the one stderr line must match


CASES = {
    "SIGINT mid-sweep, 2 workers": Ending(
        "sweep", 2, signal.SIGINT, "rows",
        r"emcsim: sweep interrupted: (\d+) of 24 episodes stored in .*s\.db; run the same"),
    "SIGTERM mid-sweep, 2 workers": Ending(
        "sweep", 2, signal.SIGTERM, "rows",
        r"emcsim: sweep terminated \(SIGTERM\): (\d+) of 24 episodes stored in .*s\.db"),
    "SIGTERM mid-sweep, in-process": Ending(
        "sweep", 0, signal.SIGTERM, "rows",
        r"emcsim: sweep terminated \(SIGTERM\): (\d+) of 24 episodes stored in "),
    "SIGINT while preparing": Ending(
        "sweep", 1, signal.SIGINT, "prepare",
        r"emcsim: sweep interrupted before any episode was stored; no store was created"),
    "SIGTERM while preparing": Ending(
        "sweep", 1, signal.SIGTERM, "prepare",
        r"emcsim: sweep terminated \(SIGTERM\) before any episode was stored; no store"),
    "SIGTERM mid-plan, 2 workers": Ending(
        "plan", 2, signal.SIGTERM, "rows",
        r"emcsim: plan terminated \(SIGTERM\): (\d+) episodes stored in .*s\.db; run the"),
    "SIGINT mid-plan, in-process": Ending(
        "plan", 0, signal.SIGINT, "rows",
        r"emcsim: plan interrupted: (\d+) episodes stored in .*s\.db"),
    "SIGTERM of run": Ending("run", 0, signal.SIGTERM, "start",
                             r"emcsim: terminated \(SIGTERM\); nothing was written"),
}


def _rows(path: Path) -> int:
    try:
        with contextlib.closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True)) as conn:
            return conn.execute("SELECT count(*) FROM episodes").fetchone()[0]
    except sqlite3.Error:
        return 0


def _default_signals() -> None:
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_DFL)


def _argv(c: Ending, tmp_path: Path) -> list[str]:
    store = str(tmp_path / "s.db")
    if c.command == "sweep":
        (tmp_path / "s.toml").write_text(SCENARIO)
        return ["sweep", "s.toml", "--store", store, "--workers", str(c.workers), "--quiet"]
    (tmp_path / "p.toml").write_text(PLAN)
    if c.command == "plan":
        return ["plan", "p.toml", "--max-cost", "1e9", "--servers", "0,1,2,4", "--full-grid",
                "--replications", "4", "--max-replications", "4", "--store", store,
                "--workers", str(c.workers), "--quiet"]
    # enough episodes that a warm cache cannot finish them in the 5 s before the signal
    return ["run", "p.toml", "--replications", "5000", "--quiet"]


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_signal_ends_with_one_line_its_code_and_the_stored_count(case: str,
                                                                   tmp_path: Path) -> None:
    psutil = pytest.importorskip("psutil")
    c = CASES[case]
    store, mark = tmp_path / "s.db", tmp_path / "preparing"
    env = {**os.environ, "EMCSIM_TEST_TASK_DELAY_S": "0.3"}
    if c.when == "prepare":
        env["EMCSIM_TEST_PREPARE_S"] = f"{mark}:60"
    proc = subprocess.Popen([PY, "-m", "emcsim", *_argv(c, tmp_path)], cwd=tmp_path, env=env,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=_default_signals)
    kids: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            if c.when == "prepare" and mark.exists():
                break
            if c.when == "rows" and _rows(store) >= 2:
                break
            if c.when == "start" and time.monotonic() > deadline - 115:
                break  # 5 s: imported and running its episodes
            time.sleep(0.05)
        assert proc.poll() is None, "it ended before the signal"
        kids = [p.pid for p in psutil.Process(proc.pid).children(recursive=True)]
        proc.send_signal(c.signum)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + c.signum, (proc.returncode, err)
    assert "Traceback" not in err and "resource_tracker" not in err \
        and "leaked" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    m = re.match(c.line, lines[0])
    assert m, lines[0]
    if m.groups():  # the count said is the store's
        assert int(m.group(1)) == _rows(store) >= 2, (lines[0], _rows(store))
    if c.when == "prepare":  # nothing was stored: no store (nor -wal, -shm) is left
        assert sorted(os.listdir(tmp_path)) == ["preparing", "s.toml"]
    deadline = time.monotonic() + 10
    while alive(kids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert alive(kids) == [], "a worker outlived the signal"
    if store.exists():
        with contextlib.closing(sqlite3.connect(store)) as conn:
            assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def test_an_interrupt_after_the_last_episode_says_nothing_is_left(tmp_path: Path,
                                                                  monkeypatch) -> None:
    """Group 7: Ctrl-C once every episode is stored says so (in-process, made exact by
    raising it just after the last batch)."""
    import emcsim.experiments.sweep as sweep
    from emcsim.experiments.sweep import SweepInterrupted, run_sweep

    (tmp_path / "s.toml").write_text(SCENARIO.replace("replications = 6", "replications = 1"))
    real = sweep._drive

    def drive_then_interrupt(*args, **kwargs):
        real(*args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep, "_drive", drive_then_interrupt)
    with pytest.raises(SweepInterrupted) as info:
        run_sweep(tmp_path / "s.toml", tmp_path / "s.db", workers=0, progress=False)
    assert str(info.value) == (f"sweep interrupted after every episode was stored: 4 of 4 "
                               f"episodes in {tmp_path / 's.db'}; nothing is left to run")
    assert _rows(tmp_path / "s.db") == 4


def test_a_failure_before_any_episode_leaves_no_store(tmp_path: Path, monkeypatch) -> None:
    """An error in the first batch (an episode that raises) removes the store this run
    created, so no empty store is left behind."""
    import emcsim.experiments.batch as batch
    from emcsim.experiments.sweep import run_sweep

    (tmp_path / "s.toml").write_text(SCENARIO)

    def boom(*args, **kwargs):
        raise OverflowError("an episode that fails")

    monkeypatch.setattr(batch, "_test_hooks", boom)
    with pytest.raises(OverflowError):
        run_sweep(tmp_path / "s.toml", tmp_path / "s.db", workers=0, progress=False)
    assert sorted(os.listdir(tmp_path)) == ["s.toml"]


# -- group 6: Dask ----------------------------------------------------------------------------
_NO_EMCSIM_OTHER_VERSIONS = NO_EMCSIM_PRELOAD + textwrap.dedent("""\
    import distributed.versions as versions

    if not hasattr(versions, "_real_get_versions"):  # the nanny and the worker import this
        versions._real_get_versions = versions.get_versions

    def _other(*args, **kwargs):  # a worker of another environment: Dask warns about it
        out = versions._real_get_versions(*args, **kwargs)
        out["packages"] = {**out["packages"], "numpy": "0.0.1", "toolz": "0.0.1"}
        return out

    versions.get_versions = _other
    import distributed.worker as _worker  # the name the worker registers with

    _worker.get_versions = _other
    """)


@contextlib.contextmanager
def _cluster(tmp_path: Path, worker_preload: str | None):
    import logging

    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=0, processes=True, dashboard_address=":0",
                                  silence_logs=logging.CRITICAL) as cluster:
        worker = None
        if worker_preload is not None:
            (tmp_path / "preload_mod.py").write_text(worker_preload)
            worker = subprocess.Popen(
                [PY, "-m", "distributed.cli.dask_worker", cluster.scheduler_address,
                 "--nworkers", "1", "--nthreads", "1", "--no-dashboard", "--preload",
                 str(tmp_path / "preload_mod.py")], cwd=tmp_path, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL, start_new_session=True)
            with distributed.Client(cluster) as client:
                client.wait_for_workers(1, timeout=120)
        try:
            yield cluster
        finally:
            if worker is not None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(worker.pid, signal.SIGKILL)
                worker.wait(timeout=30)


DASK = {
    "no worker, --worker-wait 2": (None, ["--worker-wait", "2"],
                                   ("--scheduler", "has no worker after 2 s", "--worker-wait")),
    "a worker without emcsim, other versions": (_NO_EMCSIM_OTHER_VERSIONS, [],
                                                ("--scheduler", "No module named 'emcsim'")),
}


@pytest.mark.parametrize("case", sorted(DASK))
def test_a_cluster_that_cannot_run_the_sweep_is_one_line(case: str, tmp_path: Path) -> None:
    preload, extra, names = DASK[case]
    (tmp_path / "s.toml").write_text(SCENARIO)
    with _cluster(tmp_path, preload) as cluster:
        t0 = time.monotonic()
        proc = subprocess.run([PY, "-m", "emcsim", "sweep", "s.toml", "--store", "s.db",
                               "--scheduler", cluster.scheduler_address, "--quiet", *extra],
                              cwd=tmp_path, capture_output=True, text=True, timeout=180,
                              check=False)
        elapsed = time.monotonic() - t0
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for n in names:
        assert n in lines[0], (n, lines[0])
    assert not (tmp_path / "s.db").exists()
    if preload is None:  # it waited as long as it said, not Dask's 5 s or forever
        assert 2.0 <= elapsed < 60, elapsed


# -- a signal's exception lost in C code ----------------------------------------------------
def _lost_signal(signum: int):
    """A stand-in for C code that loses the handler's exception (numba boxing a structure
    reference raises ``TypeError: StructRefProxy._numba_box_() missing 2 required positional
    arguments``): the handler runs, its exception is swallowed, another error comes out."""
    from emcsim import endings

    handler = endings._raise_terminated if signum == signal.SIGTERM else \
        endings._raise_interrupted

    def fake(*args, **kwargs):
        with contextlib.suppress(KeyboardInterrupt):
            handler(signum, None)
        raise TypeError("StructRefProxy._numba_box_() missing 2 required positional "
                        "arguments: 'ty' and 'mi'")
    return fake


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_an_error_raised_for_a_lost_signal_ends_as_the_signal(tmp_path: Path, monkeypatch,
                                                              capsys, signum: int) -> None:
    from emcsim import cli
    from emcsim.experiments import episodes

    (tmp_path / "s.toml").write_text(PLAN)
    monkeypatch.setattr(episodes, "run_episode", _lost_signal(signum))
    rc = cli.main(["run", str(tmp_path / "s.toml"), "--episodes", "1"])
    err = capsys.readouterr().err
    assert rc == 128 + signum, err
    name = "terminated \\(SIGTERM\\)" if signum == signal.SIGTERM else "interrupted"
    assert re.fullmatch(f"emcsim: {name}; nothing was written\n", err), err
    # without a signal the same error is the error it is
    monkeypatch.setattr(episodes, "run_episode", lambda *a, **k: int("x"))
    with pytest.raises(ValueError, match="invalid literal"):
        cli.main(["run", str(tmp_path / "s.toml"), "--episodes", "1"])


def test_a_sweep_whose_signal_was_lost_says_what_it_stored(tmp_path: Path, monkeypatch,
                                                          capsys) -> None:
    from emcsim import cli
    from emcsim.experiments import store as store_mod

    (tmp_path / "s.toml").write_text(SCENARIO)
    add, calls = store_mod.ResultStore.add, [0]
    lost = _lost_signal(signal.SIGTERM)

    def add_then_lose(self, rows):
        calls[0] += 1
        if calls[0] == 2:  # the second batch: the first one's rows are stored
            lost()
        return add(self, rows)

    monkeypatch.setattr(store_mod.ResultStore, "add", add_then_lose)
    rc = cli.main(["sweep", str(tmp_path / "s.toml"), "--store", str(tmp_path / "s.db"),
                   "--workers", "0", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 143, err
    m = re.fullmatch(r"emcsim: sweep terminated \(SIGTERM\): (\d+) of 24 episodes stored in "
                     r".*s\.db; run the same command to resume\n", err)
    assert m, err
    assert int(m.group(1)) == _rows(tmp_path / "s.db") > 0
