"""Local workers forked from the warm fork server (emcsim.experiments.fork_server).

A pool forks its workers from the fork server when the driver's environment is the one the
server started with (pytest's PYTEST_CURRENT_TEST and emcsim's fault-injection variables
aside), and spawns them otherwise (a worker sees its driver's environment either way);
forked, spawned and in-process runs store the same records; a forked worker that crashes
is replaced as a spawned one is. Each runs its driver in a fresh process: the fork server is
started once a process, under the environment of its first pool. The driver-death and
Ctrl-C guarantees are tested for both ways in tests/test_hardening_processes.py.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import alive, no_worker_left, stored_records, tiny_sweep

from emcsim.config import ConfigError
from emcsim.experiments import executors, fork_server
from emcsim.experiments.sweep import run_sweep

pytestmark = pytest.mark.skipif(not fork_server.forkserver_available(),
                                reason="no fork server on this platform")

REPO = Path(__file__).resolve().parents[1]


_FRESH = """
import json, os, sys
from pathlib import Path
from helpers import stored_records, tiny_sweep
from emcsim.config import ConfigError
from emcsim.experiments import executors, fork_server
from emcsim.experiments.sweep import run_sweep


def parent_and(name):
    return os.getppid(), os.environ.get(name)


def start(ex):
    return ex._mp_context.get_start_method()


if __name__ == "__main__":
    out, d = {}, Path(sys.argv[1])
    run_sweep(tiny_sweep(), d / "inline.db", workers=0, progress=False)
    ex = executors.worker_pool(2)
    try:
        out["first"] = start(ex)
        out["parent_is_driver"] = ex.submit(parent_and, "X").result()[0] == os.getpid()
        run_sweep(tiny_sweep(), d / "forked.db", executor=ex, workers=2, batch_size=2,
                  progress=False)
    finally:
        executors.shutdown_pool(ex)
    # a variable that configures nothing (pytest's id of the running test): still forked,
    # and the worker sees the driver's value, or none where the driver has none
    os.environ["PYTEST_CURRENT_TEST"] = "another test (call)"
    ex = executors.worker_pool(2)
    try:
        out["inert"] = start(ex)
        out["inert_sees"] = ex.submit(parent_and, "PYTEST_CURRENT_TEST").result()[1]
    finally:
        executors.shutdown_pool(ex)
    del os.environ["PYTEST_CURRENT_TEST"]
    ex = executors.worker_pool(2)
    try:
        out["inert_unset"] = [start(ex), ex.submit(parent_and, "PYTEST_CURRENT_TEST").result()[1]]
    finally:
        executors.shutdown_pool(ex)
    # a fault-injection variable is read when a task starts: forked, and it acts there
    os.environ["EMCSIM_TEST_CRASH_ONCE"] = str(d / "crashed")
    s = run_sweep(tiny_sweep(), d / "hooked.db", workers=2, batch_size=2, progress=False)
    ex = executors.worker_pool(2)
    try:
        out["hook"] = [start(ex), s.restarts >= 1, (d / "crashed").exists()]
    finally:
        executors.shutdown_pool(ex)
    del os.environ["EMCSIM_TEST_CRASH_ONCE"]
    os.environ["EMCSIM_TEST_FORK_VAR"] = "seen"
    ex = executors.worker_pool(2)
    try:
        out["changed"] = start(ex)
        out["changed_sees"] = ex.submit(parent_and, "EMCSIM_TEST_FORK_VAR").result() == (
            os.getpid(), "seen")
        run_sweep(tiny_sweep(), d / "spawned.db", executor=ex, workers=2, batch_size=2,
                  progress=False)
    finally:
        executors.shutdown_pool(ex)
    try:
        fork_server.pool_context("forkserver")
        out["refused"] = False
    except ConfigError as exc:
        out["refused"] = "the fork server cannot be used" in str(exc)
    out["same"] = [stored_records(d / f"{k}.db") == stored_records(d / "inline.db")
                   for k in ("forked", "hooked", "spawned")]
    print(json.dumps(out))
"""


def _python(script: str, tmp_path: Path, *args: str, **env: str) -> subprocess.CompletedProcess:
    """Run ``script`` (a file: workers import its functions) in a fresh process, so that the
    fork server starts under the environment given here."""
    path = tmp_path / "script.py"
    path.write_text(script)
    full = {k: v for k, v in os.environ.items() if k != fork_server.START_VARIABLE}
    full.update(env, PYTHONPATH=os.pathsep.join([str(REPO / "tests"),
                                                 os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, str(path), *args], env=full, capture_output=True,
                          text=True, timeout=280, check=False)


@pytest.mark.timeout(300)
def test_pools_fork_from_the_fork_server_unless_the_environment_changed(
        tmp_path: Path) -> None:
    out = _python(_FRESH, tmp_path, str(tmp_path), PYTEST_CURRENT_TEST="the first (call)")
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got == {"first": "forkserver", "parent_is_driver": False,  # the server's child
                   "inert": "forkserver", "inert_sees": "another test (call)",
                   "inert_unset": ["forkserver", None], "hook": ["forkserver", True, True],
                   "changed": "spawn", "changed_sees": True, "refused": True,
                   "same": [True, True, True]}, got


def test_the_fault_hooks_are_every_test_variable_emcsim_reads() -> None:
    """Each ``EMCSIM_TEST_*`` variable emcsim's source names is a fault hook, read when a
    task starts: one that configured a worker at its start could not be inert."""
    named = {m for p in (REPO / "emcsim").rglob("*.py")
             for m in re.findall(r"\b(EMCSIM_TEST_[A-Z_]+)\b", p.read_text())}
    assert named == set(fork_server.FAULT_HOOKS)
    assert set(fork_server.FAULT_HOOKS) < fork_server.INERT


def test_the_start_variable_is_checked(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(fork_server.START_VARIABLE, "fork")
    with pytest.raises(ConfigError, match="EMCSIM_WORKER_START: 'fork' is not allowed; "
                                          "allowed: 'forkserver', 'spawn', or unset"):
        executors.worker_pool(1)
    monkeypatch.setenv(fork_server.START_VARIABLE, "spawn")
    assert fork_server.pool_context().get_start_method() == "spawn"
    with pytest.raises(ConfigError, match="method: 'fork' is not allowed"):
        fork_server.pool_context("fork")
    no_worker_left()


_CRASH = """
import json, sys
from helpers import tiny_sweep
from emcsim.experiments import executors
from emcsim.experiments.sweep import run_sweep
if __name__ == "__main__":
    ex = executors.worker_pool(2)
    method = ex._mp_context.get_start_method()
    executors.shutdown_pool(ex)
    s = run_sweep(tiny_sweep(), sys.argv[1], workers=2, batch_size=2, progress=False)
    print(json.dumps({"method": method, "restarts": s.restarts, "ran": s.ran}))
"""


@pytest.mark.timeout(300)
def test_a_forked_worker_that_crashes_is_replaced(tmp_path: Path) -> None:
    # the crash marker is in the environment from the driver's start, so the pools fork
    run_sweep(tiny_sweep(), tmp_path / "ref.db", workers=0, progress=False)
    out = _python(_CRASH, tmp_path, str(tmp_path / "c.db"),
                  EMCSIM_TEST_CRASH_ONCE=str(tmp_path / "crashed"))
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["method"] == "forkserver" and got["restarts"] >= 1 and got["ran"] == 12
    assert (tmp_path / "crashed").exists()
    assert stored_records(tmp_path / "c.db") == stored_records(tmp_path / "ref.db")


_HOLD = """
import ctypes, os, sys, time
from emcsim.experiments import executors
def hold(s):
    ctypes.PyDLL(None).sleep(s)  # libc's sleep with the GIL held: no watch thread runs
def pid():
    return os.getpid()
if __name__ == "__main__":
    ex = executors.worker_pool(2, sys.argv[1])
    print(ex._mp_context.get_start_method(), *{ex.submit(pid).result() for _ in range(8)},
          flush=True)
    futures = [ex.submit(hold, 120) for _ in range(2)]
    time.sleep(120)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="parent-death signal: Linux")
@pytest.mark.parametrize("method", ["forkserver", "spawn"])
def test_workers_busy_in_compiled_code_die_with_their_driver(tmp_path: Path,
                                                            method: str) -> None:
    # A worker inside a long numba call holds the GIL, so its watch thread cannot run: the
    # kernel's parent-death signal must end it. A forked worker's parent is the fork
    # server, which exits with the driver only because the worker closed its copy of the
    # server's liveness pipe (fork_server.forget_server_pipe).
    psutil = pytest.importorskip("psutil")
    env = {k: v for k, v in os.environ.items() if k != fork_server.START_VARIABLE}
    script = tmp_path / "hold.py"  # a file: the workers import its functions
    script.write_text(_HOLD)
    proc = subprocess.Popen([sys.executable, str(script), method], env=env,
                            stdout=subprocess.PIPE, text=True)
    kids: list[int] = []
    try:
        words = proc.stdout.readline().split()
        assert words and words[0] == method, words
        workers = [int(w) for w in words[1:]]
        time.sleep(1.0)  # both workers are in hold() now
        kids = [p.pid for p in psutil.Process(proc.pid).children(recursive=True)]
        assert set(workers) <= set(kids)
        proc.kill()
        proc.wait(timeout=30)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and alive(kids):
            time.sleep(0.1)
        assert alive(kids) == [], "workers outlived their driver by 10 s"
    finally:
        for k in [proc.pid, *kids]:
            with contextlib.suppress(Exception):
                os.kill(k, 9)




_BESIDE = """
import os, sys
import emcsim._numba_cache
import emcsim.experiments.fork_preload as fp  # (its own warm-up, on the suite's cache)
out = sys.argv[1]

class Kernels:
    @property
    def decide_serve(self):
        with open(out, "w") as f:
            f.write(str(os.getpid()))

fp._episode_kernels = Kernels
for cached in (True, False):
    emcsim._numba_cache.kernels_cached = lambda: cached
    pid = fp._compile_beside()
    if pid is None:
        print("none", os.path.exists(out))
    else:
        _, status = os.waitpid(pid, 0)
        print(os.waitstatus_to_exitcode(status), int(open(out).read()) == pid)
"""


def test_a_cold_fork_server_compiles_the_decision_kernel_in_a_helper(tmp_path: Path) -> None:
    """On a cold kernel cache the fork server's warm-up forks a helper process that reads
    (so compiles into numba's cache) the E-MPC decision kernel while the server compiles
    the rest, and waits for it; on a warm one it forks none."""
    out = tmp_path / "helper.pid"
    got = subprocess.run([sys.executable, "-c", _BESIDE, str(out)], capture_output=True,
                         text=True, timeout=120, check=True, cwd=REPO).stdout.split()
    assert got == ["none", "False", "0", "True"]
