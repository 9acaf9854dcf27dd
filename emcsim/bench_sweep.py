"""``emcsim bench --sweep``: sweep throughput and memory (issue: experiments at scale).

Measures episodes per second of scenario 2b cells (``scenarios/density.toml``: N servers
under delta1, Voronoi placement) with 1 and 2 local workers, and the peak memory of a
10,000-episode sweep with 2 workers (driver plus workers, each process's peak resident
set). Nothing here is asserted by the tests.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["run_sweep_bench"]

_MEMORY = """
import json, resource, sys, time
from emcsim.bench_sweep import _peak_rss_mb
from emcsim.config import Scenario, SweepConfig
from emcsim.experiments.executors import shutdown_pool, worker_pool
from emcsim.experiments.sweep import run_sweep
if __name__ == "__main__":
    base = Scenario().with_overrides({"mpc.max_ticks": int(sys.argv[2]), "network.latency": 1,
                                      "network.capacities": [5, 10, 20, 40]})
    axes = (("network.n_servers", tuple(range(0, 50))),)
    import dataclasses
    sc = dataclasses.replace(base, sweep=SweepConfig(axes=axes, replications=200,
                                                     controllers=("empc",)))
    t = time.perf_counter()
    pool = worker_pool(2)
    try:
        s = run_sweep(sc, sys.argv[1], executor=pool, workers=2, progress=False)
        elapsed = time.perf_counter() - t
        kids = max(f.result() for f in [pool.submit(_peak_rss_mb, 0.5) for _ in range(2)])
    finally:
        shutdown_pool(pool)
    me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"episodes": s.ran, "elapsed_s": elapsed,
                      "driver_peak_mb": me, "largest_worker_peak_mb": kids}))
"""


def _peak_rss_mb(hold_s: float = 0.0) -> float:
    """This process's peak resident set, MB (a worker's, asked as a task; ``hold_s``: busy
    the worker for that long, so that the pool's other workers take the other tasks)."""
    import resource

    time.sleep(hold_s)
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _warm_worker(scenario_toml: str, barrier) -> int:
    """A pool's first task: the world of the sweep's first cell and the kernels (a one-tick
    episode), then a wait at ``barrier`` until every worker of the pool has done the same,
    so that each takes one (the start-up ends when the last worker is warm)."""
    from emcsim.experiments.batch import _base
    from emcsim.sim.episode import run_episode

    sc = _base(scenario_toml).cells()[0][1].with_overrides({"mpc.max_ticks": 1})
    run_episode(sc, 0, controller="empc")
    barrier.wait(120.0)
    return os.getpid()


def _throughput(workers: int, replications: int, store: Path,
                method: str | None = None) -> dict[str, Any]:
    """One sweep on a pool of ``workers``: its start-up (starting the workers, forked from
    the fork server or spawned as ``method`` says, the imports a spawned worker does, the
    world and the kernels not yet loaded: one warm-up task each) timed apart from the sweep
    on the warm pool; ``episodes_per_s`` counts both, ``warm_episodes_per_s`` the sweep
    alone (``replications=0``: the start-up alone)."""
    from emcsim.config import SweepConfig, load_scenario
    from emcsim.experiments.executors import shutdown_pool, worker_pool
    from emcsim.experiments.sweep import run_sweep

    path = Path(__file__).resolve().parents[1] / "scenarios" / "density.toml"
    sc = load_scenario(path)
    sweep = dataclasses.replace(sc.sweep, axes=(("world.map_id", (160,)),
                                                ("network.n_servers", (5, 10, 15, 20))),
                                replications=max(1, replications), controllers=("empc",))
    sc = dataclasses.replace(sc, sweep=SweepConfig(**dataclasses.asdict(sweep)))
    with multiprocessing.Manager() as manager:  # its server started before the clock
        barrier = manager.Barrier(workers)
        t = time.perf_counter()
        pool = worker_pool(workers, method)
        try:
            pids = {f.result() for f in [pool.submit(_warm_worker, sc.to_toml(), barrier)
                                         for _ in range(workers)]}
            startup = time.perf_counter() - t
            if replications == 0:
                return {"workers": workers, "startup_s": startup, "warmed_workers": len(pids)}
            t1 = time.perf_counter()
            s = run_sweep(sc, store, executor=pool, workers=workers, progress=False)
            warm = time.perf_counter() - t1
        finally:
            shutdown_pool(pool)
    wall = startup + warm
    return {"workers": workers, "episodes": s.ran, "wall_s": wall, "startup_s": startup,
            "warm_s": warm, "warmed_workers": len(pids), "episodes_per_s": s.ran / wall,
            "warm_episodes_per_s": s.ran / warm}


def _ready(pool: Any) -> Any:
    """``pool`` once one of its workers has run a task."""
    pool.submit(int).result()
    return pool


def _paired(runs: dict[int, list[dict[str, Any]]], key: str) -> float:
    """The median over the 2-worker runs of each one's rate over the mean of the 1-worker
    runs before and after it (``runs[1]`` holds one run more, interleaved)."""
    return statistics.median(
        two[key] / ((runs[1][k][key] + runs[1][k + 1][key]) / 2)
        for k, two in enumerate(runs[2]))


def run_sweep_bench(quick: bool = False) -> dict[str, Any]:
    """Throughput with 1 and 2 workers, and the 10,000-episode memory figure."""
    from emcsim.experiments.executors import shutdown_pool, worker_pool
    from emcsim.experiments.fork_server import start_fork_server, start_method

    reps = 10 if quick else 60
    out: dict[str, Any] = {}
    repeats = 1 if quick else 3
    # the fork server (once a process: its imports and kernels) before the clocks, as the
    # driver's own imports are; the pools then fork from it (a spawned pool's start-up is
    # measured beside, for the record)
    t = time.perf_counter()
    forked = start_method() != "spawn" and start_fork_server()
    if forked:
        shutdown_pool(_ready(worker_pool(1)))
    out["fork_server_s"] = time.perf_counter() - t if forked else None
    out["spawned_startup_s"] = {str(w): _throughput(w, 0, Path(), "spawn")["startup_s"]
                                for w in (1, 2)}
    with tempfile.TemporaryDirectory() as d:
        # interleaved, 1 2 1 2 ... 1: each 2-worker run between two 1-worker runs, so that a
        # change of the host's speed between runs (this host's per-core speed switches
        # by up to 2x from one second to the next) moves a pair less than two blocks
        runs: dict[int, list[dict[str, Any]]] = {1: [], 2: []}
        for k in range(repeats):
            for w in (1, 2):
                runs[w].append(_throughput(w, reps, Path(d) / f"w{w}-{k}.db"))
        runs[1].append(_throughput(1, reps, Path(d) / f"w1-{repeats}.db"))
        med = {w: statistics.median(r["episodes_per_s"] for r in runs[w]) for w in runs}
        hot = {w: statistics.median(r["warm_episodes_per_s"] for r in runs[w]) for w in runs}
        up = {w: statistics.median(r["startup_s"] for r in runs[w]) for w in runs}
        out["throughput"] = {"1": {**runs[1][0], "episodes_per_s": med[1],
                                   "warm_episodes_per_s": hot[1], "startup_s": up[1]},
                             "2": {**runs[2][0], "episodes_per_s": med[2],
                                   "warm_episodes_per_s": hot[2], "startup_s": up[2]},
                             "repeats": repeats, "speedup": med[2] / med[1],
                             "warm_speedup": hot[2] / hot[1],
                             "speedup_paired": _paired(runs, "episodes_per_s"),
                             "warm_speedup_paired": _paired(runs, "warm_episodes_per_s"),
                             "all": {str(w): [r["episodes_per_s"] for r in runs[w]]
                                     for w in runs}}
        ticks = 100 if quick else 300
        env = dict(os.environ)
        res = subprocess.run([sys.executable, "-c", _MEMORY, str(Path(d) / "mem.db"),
                              str(ticks)], capture_output=True, text=True, check=True, env=env)
        mem = json.loads(res.stdout.strip().splitlines()[-1])
        mem["max_ticks"] = ticks
        mem["total_peak_mb_upper_bound"] = (mem["driver_peak_mb"]
                                            + 2 * mem["largest_worker_peak_mb"])
        out["memory"] = mem
    t1, t2, m = out["throughput"]["1"], out["throughput"]["2"], out["memory"]
    fs, sp = out["fork_server_s"], out["spawned_startup_s"]
    out["_table"] = "\n".join([
        f"sweep, scenario 2b cells (map 160, N in 5..20, E-MPC): 1 worker "
        f"{t1['episodes_per_s']:.1f} episodes/s, 2 workers {t2['episodes_per_s']:.1f} "
        f"episodes/s ({out['throughput']['speedup_paired']:.2f}x paired, "
        f"{out['throughput']['speedup']:.2f}x of the medians; "
        f"{out['throughput']['repeats']} runs of {t1['episodes']} episodes, worker start-up "
        f"included); start-up ({'forked from the fork server' if fs is not None else 'spawned'}"
        f", world, kernels) {t1['startup_s']:.2f} s and {t2['startup_s']:.2f} s; on the warm "
        f"pool {t1['warm_episodes_per_s']:.1f} and {t2['warm_episodes_per_s']:.1f} "
        f"episodes/s ({out['throughput']['warm_speedup_paired']:.2f}x paired, "
        f"{out['throughput']['warm_speedup']:.2f}x)",
        "worker start-up: the fork server once a process "
        + (f"{fs:.2f} s (imports, kernels)" if fs is not None else "(none here)")
        + f"; spawned pools instead {sp['1']:.2f} s (1 worker) and {sp['2']:.2f} s "
        f"(2 workers) each",
        f"{m['episodes']}-episode sweep, 2 workers, max_ticks {m['max_ticks']}: "
        f"{m['elapsed_s']:.0f} s; peak RSS driver {m['driver_peak_mb']:.0f} MB, largest "
        f"worker {m['largest_worker_peak_mb']:.0f} MB; total <= "
        f"{m['total_peak_mb_upper_bound']:.0f} MB",
    ])
    return out
