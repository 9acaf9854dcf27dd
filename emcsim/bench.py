"""``emcsim bench``: speed (and quality) of the engine and of episodes.

Reports first-call cost (compile or cache load, measured in a fresh process)
apart from steady state. Nothing here is asserted by the tests; the figures
are printed (and returned as JSON).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np

__all__ = ["run_bench"]

_FIRST_CALL = """
import json, time, resource
t0 = time.perf_counter()
from emcsim import Scenario, run_episode
from emcsim.world.world import world_for
sc = Scenario()
world_for(sc)
t1 = time.perf_counter()
r = run_episode(sc, 0)
t2 = time.perf_counter()
print(json.dumps({"import_and_world_s": t1 - t0, "first_episode_s": t2 - t1,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def _fresh_process() -> dict[str, Any]:
    out = subprocess.run([sys.executable, "-c", _FIRST_CALL], capture_output=True, text=True,
                         check=True, env=dict(os.environ))
    return json.loads(out.stdout.strip().splitlines()[-1])


def _cli_one_episode() -> float:
    from emcsim.config import Scenario

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "bench.toml")
        with open(path, "w") as f:
            f.write(Scenario(name="bench").to_toml())
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "emcsim", "run", path, "--episodes", "1"],
                       capture_output=True, check=True)
        return time.perf_counter() - t


def run_bench(quick: bool = False) -> dict[str, Any]:
    """Run the benchmarks and return their figures (``_table`` is the text form)."""
    from emcsim.config import Scenario
    from emcsim.control.cost import nearest_reference_index, reference_segment
    from emcsim.control.mpc import make_scratch, plan_tick, tick_weights
    from emcsim.control.numpy_cost import evaluate_numpy
    from emcsim.sim.episode import engine_arrays, run_episode
    from emcsim.world.world import world_for

    res: dict[str, Any] = {}
    res["fresh_process"] = _fresh_process()
    res["cli_one_episode_s_warm_cache"] = _cli_one_episode()

    sc = Scenario()
    world = world_for(sc)
    a = engine_arrays(world, sc)
    lib = world.library
    batch = 1000
    rng = np.random.default_rng(12345)
    idx = rng.integers(0, lib.K, batch)
    scratch = make_scratch(lib.H, batch)
    # a pose in open space along the reference path
    x, y = world.reference.points[len(world.reference.points) // 3]
    th = 0.7
    plan_tick(a, x, y, th, idx, scratch)
    reps = 200 if quick else 2000
    times = []
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(reps):
            plan_tick(a, x, y, th, idx, scratch)
        times.append((time.perf_counter() - t) / (reps * batch))
    ns = statistics.median(times) * 1e9
    n0, _ = nearest_reference_index(a.ref, x, y)
    seg = np.empty((lib.H, 2))
    reference_segment(a.ref, a.spacing, n0, a.step_len, seg)
    w = tick_weights(a, x, y)
    np_reps = 5 if quick else 20
    t = time.perf_counter()
    for _ in range(np_reps):
        evaluate_numpy(a, x, y, th, idx, seg, w)
    np_ns = (time.perf_counter() - t) / (np_reps * batch) * 1e9
    res["engine"] = {"H": lib.H, "segment_points": lib.H, "K": lib.K, "batch": batch,
                     "ns_per_eval": ns, "evals_per_s": 1e9 / ns, "numpy_ns_per_eval": np_ns,
                     "numpy_over_numba": np_ns / ns}

    run_episode(sc, 0)
    n_ep = 5 if quick else 20
    rates, valid = [], 0
    for s in range(n_ep):
        t = time.perf_counter()
        r = run_episode(sc, s)
        rates.append(r.ticks / (time.perf_counter() - t))
        valid += r.valid
    res["mpc_episode"] = {"map_id": sc.world.map_id, "c": sc.mpc.c, "episodes": n_ep,
                          "ticks_per_s_median": statistics.median(rates), "valid": valid}
    e, m, f = res["engine"], res["mpc_episode"], res["fresh_process"]
    res["_table"] = "\n".join([
        f"engine: {e['evals_per_s'] / 1e6:.2f} M evals/s ({e['ns_per_eval']:.0f} ns each; "
        f"H={e['H']}, segment {e['segment_points']} points, batch {batch}); plain NumPy "
        f"{e['numpy_ns_per_eval']:.0f} ns each = {e['numpy_over_numba']:.1f}x slower",
        f"standard-MPC episode (map {m['map_id']}, c={m['c']}): "
        f"{m['ticks_per_s_median']:,.0f} ticks/s median of {n_ep} ({m['valid']} valid)",
        f"fresh process: import+world {f['import_and_world_s']:.2f} s, first episode "
        f"(compile or cache load) {f['first_episode_s']:.2f} s, peak RSS "
        f"{f['peak_rss_mb']:.0f} MB",
        f"`emcsim run` one episode, fresh process, warm cache: "
        f"{res['cli_one_episode_s_warm_cache']:.2f} s",
    ])
    return res
