"""``emcsim bench``: speed (and quality) of the engine and of episodes.

Reports first-call cost (compile or cache load, measured in a fresh process)
apart from steady state. Every episode figure is also given as a ratio to the SimPy floor
measured in the same process (:func:`simpy_floor`: bare timeouts per second), so that
figures from machines of different speed, or from one machine under different load, can be
compared: ``event_equivalents_per_tick = floor rate / ticks per second`` is the cost of a
tick in bare SimPy events. The host's load drifts between the process's floor runs and
the episodes, so each episode is also paired with the mean of a short floor run on each
side of it (:mod:`emcsim.bench_floor`): ``event_equivalents_per_tick_paired`` (E-MPC W1
and W2) and ``event_equivalents_per_agent_tick_paired`` (explicit agents, traffic flows)
are the medians of the pairs' ratios; ``event_equivalents_per_tick_paired_before`` is
W1's and W2's against the run before each episode only (the pairing until the seventh
speed session). Nothing here is asserted by the tests; the figures are printed (and
returned as JSON).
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
import simpy

from emcsim.bench_floor import between_floors, floor_runs, simpy_floor

__all__ = ["run_bench", "simpy_floor"]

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


def _fresh_process(cold: bool = False) -> dict[str, Any]:
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as d:
        if cold:  # an empty numba cache: every kernel compiles
            env["NUMBA_CACHE_DIR"] = d
        out = subprocess.run([sys.executable, "-c", _FIRST_CALL], capture_output=True,
                             text=True, check=True, env=env)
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
    from emcsim.control.engine_ref import engine_ref, scratch_ref
    from emcsim.control.mpc import make_scratch, plan_at, plan_tick, tick_weights
    from emcsim.control.numpy_cost import evaluate_numpy
    from emcsim.sim.episode import engine_arrays, run_episode
    from emcsim.world.world import world_for

    res: dict[str, Any] = {}
    # the cold-cache first episode compiles every kernel of it in a fresh process (tens of
    # CPU seconds): measured by the full benchmark only
    res["fresh_process_cold_cache"] = ({"skipped": "--quick"} if quick
                                       else _fresh_process(cold=True))
    from emcsim._numba_cache import kernels_cached

    warmed = not kernels_cached()
    if warmed:  # a first run on a fresh clone: fill the cache, so the figure is a cache load
        _fresh_process()
    res["fresh_process"] = {**_fresh_process(), "cache_filled_first": warmed}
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
    n0, _ = nearest_reference_index(a.ref, x, y)
    seg = np.empty((lib.H, 2))
    reference_segment(a.ref, a.spacing, n0, a.step_len, seg)
    w = tick_weights(a, x, y)
    segs = np.empty((lib.H, 2))
    plan_at(a, x, y, th, idx, segs, scratch)
    reps = 200 if quick else 2000
    np_reps = 5 if quick else 20
    # plan_tick as MpcEngine calls it: the arrays and the scratch behind one reference each
    # (the tuple of 34 arrays costs about 3 us a call to unbox: measured beside)
    ra, rs = engine_ref(a), scratch_ref(scratch)
    plan_tick(ra, x, y, th, idx, rs)
    times, np_times, best_times, ratios, tuple_times = [], [], [], [], []
    for _ in range(5):  # the three side by side in each round: the ratio sees one load
        t = time.perf_counter()
        for _ in range(reps):
            plan_tick(ra, x, y, th, idx, rs)
        times.append((time.perf_counter() - t) / (reps * batch))
        t = time.perf_counter()
        for _ in range(reps // 4):
            plan_tick(a, x, y, th, idx, scratch)
        tuple_times.append((time.perf_counter() - t) / (reps // 4 * batch))
        t = time.perf_counter()
        for _ in range(np_reps):
            evaluate_numpy(a, x, y, th, idx, seg, w)
        np_times.append((time.perf_counter() - t) / (np_reps * batch))
        t = time.perf_counter()
        for _ in range(reps):
            plan_at(a, x, y, th, idx, segs, scratch)
        best_times.append((time.perf_counter() - t) / (reps * batch))
        ratios.append(np_times[-1] / times[-1])
    ns = statistics.median(times) * 1e9
    np_ns = statistics.median(np_times) * 1e9
    best_ns = statistics.median(best_times) * 1e9
    res["engine"] = {"H": lib.H, "segment_points": lib.H, "K": lib.K, "batch": batch,
                     "ns_per_eval": ns, "evals_per_s": 1e9 / ns, "numpy_ns_per_eval": np_ns,
                     "ns_per_eval_tuple_call": statistics.median(tuple_times) * 1e9,
                     "numpy_over_numba": statistics.median(ratios),
                     "argmin_ns_per_sample": best_ns, "argmin_samples_per_s": 1e9 / best_ns,
                     "numpy_over_argmin": np_ns / best_ns}

    runs = floor_runs(100_000, 3 if quick else 5)  # before and after the episodes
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
    res["empc"] = _bench_empc(quick)
    res["agents"] = _bench_agents(quick)
    res["prior"] = _bench_prior(quick, res["empc"]["W1"]["ticks_per_s_median"])
    from emcsim.bench_district import bench_district, bench_osm

    res["district"], district_line = (bench_district(columns=10, rows=8, episodes=1)
                                      if quick else bench_district())
    res["osm_district"], osm_line = bench_osm(episodes=1 if quick else 3,
                                              max_ticks=1000 if quick else 3000)
    runs += floor_runs(100_000, 3 if quick else 5)
    floor = statistics.median(runs)
    from emcsim.bench_traffic import bench_traffic

    res["traffic"] = bench_traffic(quick, floor)
    res["simpy_floor"] = {"timeouts_per_s": floor, "runs": len(runs),
                          "min": min(runs), "max": max(runs),
                          "method": "one process yielding 100,000 env.timeout(1) in a fresh "
                                    "Environment; median of the runs before and after the "
                                    "episode benchmarks"}
    for v in res["empc"].values():
        v["event_equivalents_per_tick"] = floor / v["ticks_per_s_median"]
    res["mpc_episode"]["event_equivalents_per_tick"] = floor / res["mpc_episode"][
        "ticks_per_s_median"]
    for v in res["agents"].values():
        v["event_equivalents_per_agent_tick"] = {
            k: floor / r for k, r in v["agent_ticks_per_s_median"].items()}
    res["prior"]["event_equivalents_per_tick"] = floor / res["prior"]["ticks_per_s_median"]
    e, m, f = res["engine"], res["mpc_episode"], res["fresh_process"]
    res["_table"] = "\n".join([
        f"SimPy floor: {floor:,.0f} bare timeouts/s ({1e6 / floor:.2f} us an event; median "
        f"of {len(runs)} runs, {min(runs):,.0f}-{max(runs):,.0f}); "
        f"'n ev' below: a tick costs as much time as n bare events",
        f"engine: {e['evals_per_s'] / 1e6:.2f} M evals/s ({e['ns_per_eval']:.0f} ns each; "
        f"H={e['H']}, segment {e['segment_points']} points, batch {batch}, every cost, "
        f"called as MpcEngine calls it; {e['ns_per_eval_tuple_call']:.0f} ns with the arrays "
        f"passed as their tuple); plain "
        f"NumPy {e['numpy_ns_per_eval']:.0f} ns each = {e['numpy_over_numba']:.1f}x slower; "
        f"the best of the batch as the simulator takes it (plan_at, bounds skip the costs "
        f"that cannot win): {e['argmin_ns_per_sample']:.0f} ns a sample = "
        f"{e['numpy_over_argmin']:.1f}x NumPy",
        f"standard-MPC episode (map {m['map_id']}, c={m['c']}): "
        f"{m['ticks_per_s_median']:,.0f} ticks/s ({m['event_equivalents_per_tick']:.1f} ev/tick) "
        f"median of {n_ep} ({m['valid']} valid)",
        f"fresh process: import+world {f['import_and_world_s']:.2f} s, first episode "
        f"(compile or cache load) {f['first_episode_s']:.2f} s, peak RSS "
        f"{f['peak_rss_mb']:.0f} MB",
        _cold_line(res["fresh_process_cold_cache"]),
        f"`emcsim run` one episode, fresh process, warm cache: "
        f"{res['cli_one_episode_s_warm_cache']:.2f} s",
        *[f"E-MPC {k} (map 160, N=20 uniform, c_i in {{5,10,20,40}}, delta1, p=1{v['load']}): "
          f"{v['ticks_per_s_median']:,.0f} ticks/s "
          f"({v['event_equivalents_per_tick']:.1f} ev/tick; "
          f"{v['event_equivalents_per_tick_paired']:.1f} ev/tick against the floor runs on "
          f"each side of each episode, {v['event_equivalents_per_tick_paired_before']:.1f} "
          f"against the one before), median of {v['repeats']} "
          f"(setup included; "
          f"{v['setup_s']:.3f} s setup), {v['events_per_tick']:.1f} SimPy events/tick, "
          f"numba engine {v['numba_share']:.0%} of profiled time"
          for k, v in res["empc"].items()],
        *[f"explicit agents ({v['model']}{v['label']}, 20 servers, delta1, {v['phase']} "
          f"phases, stagger {v['stagger_s']} s): "
          + ", ".join(f"K={k}: {r:,.0f} ({floor / r:.1f} ev; "
                      f"{v['event_equivalents_per_agent_tick_paired'][k]:.1f} paired)"
                      for k, r in v["agent_ticks_per_s_median"].items())
          + " agent-ticks/s (median of " + str(v["repeats"]) + "; 'paired': against the "
          "mean of a floor run on each side of each episode)"
          for v in res["agents"].values()],
        f"E-MPC W1 with an observation-history prior on every server (beta 0.5, Omega "
        f"{res['prior']['omega']}): {res['prior']['ticks_per_s_median']:,.0f} ticks/s "
        f"({res['prior']['event_equivalents_per_tick']:.1f} ev/tick) = "
        f"{res['prior']['tick_cost_increase']:+.1%} tick cost vs uniform; collecting the "
        f"history from {res['prior']['runs']} traced runs took "
        f"{res['prior']['collect_s'] * 1e3:.0f} ms "
        f"(~{res['prior']['collect_s_per_run'] * 3600:.2f} s for 3600 runs)",
        district_line,
        osm_line,
        res["traffic"].pop("_line"),
    ])
    return res


def _cold_line(cold: dict[str, Any]) -> str:
    if "skipped" in cold:
        return "cold numba cache (first-call compile): not measured with --quick"
    return (f"cold numba cache (first-call compile): import+world "
            f"{cold['import_and_world_s']:.2f} s, first episode "
            f"{cold['first_episode_s']:.2f} s")


class _CountingEnv(simpy.Environment):
    """A SimPy environment that counts scheduled events (benchmark only)."""

    def __init__(self) -> None:
        super().__init__()
        self.scheduled = 0

    def schedule(self, event, priority=1, delay=0):  # type: ignore[override]
        self.scheduled += 1
        super().schedule(event, priority, delay)


def _bench_empc(quick: bool) -> dict[str, Any]:
    import cProfile
    import pstats

    from numba.core.dispatcher import Dispatcher

    from emcsim.config import Scenario
    from emcsim.sim import agent_kernels
    from emcsim.sim.empc import run_empc
    from emcsim.sim.episode import engine_arrays, local_samples, run_episode
    from emcsim.world.world import world_for

    base = Scenario().with_overrides({"network.n_servers": 20,
                                      "network.capacities": [5, 10, 20, 40],
                                      "network.latency": 1, "network.placement": "uniform"})
    loads = {"W1": ({}, ""), "W2": ({"network.load_lambda": 50, "network.load_mu": 300},
                                    ", M/M/1 (50, 300), request model mm1")}
    out = {}
    reps = 3 if quick else 9
    for name, (ov, label) in loads.items():
        sc = base.with_overrides(ov)
        run_episode(sc, 0, controller="empc")  # warm-up
        runs = [between_floors(lambda sc=sc, s=s: run_episode(sc, s, controller="empc"))
                for s in range(reps)]  # each episode between two short floor runs
        rates = [p.value.ticks / p.seconds for p in runs]
        before, after = [p.before for p in runs], [p.after for p in runs]
        floors = [p.floor for p in runs]
        world = world_for(sc)
        a = engine_arrays(world, sc)
        local = [local_samples(sc, 0, world.library.K)]
        env = _CountingEnv()
        t = time.perf_counter()
        outs, _ = run_empc(sc, a, world, 0, local, env=env)
        total = time.perf_counter() - t
        events = env.scheduled
        # setup: fleet (placement, coverage raster) on an empty episode
        t = time.perf_counter()
        run_empc(sc.with_overrides({"mpc.max_ticks": 1}), a, world, 0, [local[0][:1]])
        setup = time.perf_counter() - t
        prof = cProfile.Profile()
        prof.enable()
        run_empc(sc, a, world, 1, local)
        prof.disable()
        st = pstats.Stats(prof)
        tot = sum(v[2] for v in st.stats.values())  # type: ignore[attr-defined]
        # the jitted calls, or their entry points (built-ins): every agent kernel and the
        # network's the loop calls directly
        kernels = {n for n, v in vars(agent_kernels).items()
                   if isinstance(v, Dispatcher)} | {"fifo_tick", "enter_exclusive",
                                                   "plan_servers", "plan_tick_regions"}
        numba_t = sum(v[2] for k, v in st.stats.items()  # type: ignore[attr-defined]
                      if k[2] in kernels or any(k[2].endswith(f".{n}>") for n in kernels))
        out[name] = {"ticks_per_s_median": statistics.median(rates), "repeats": reps,
                     "ticks_per_s": rates, "paired_floor_timeouts_per_s": floors,
                     "floor_before_timeouts_per_s": before,
                     "floor_after_timeouts_per_s": after,
                     "event_equivalents_per_tick_paired": statistics.median(
                         f / r for f, r in zip(floors, rates, strict=True)),
                     "event_equivalents_per_tick_paired_before": statistics.median(
                         f / r for f, r in zip(before, rates, strict=True)),
                     "events_per_tick": events / max(outs[0].ticks, 1), "setup_s": setup,
                     "episode_s": total, "numba_share": numba_t / tot if tot else 0.0,
                     "load": label}
    return out


def _bench_agents(quick: bool) -> dict[str, Any]:
    """Multi-agent throughput: agent-ticks per second with K explicit agents sharing 20
    servers (map 160, c_i in {5, 10, 20, 40}, delta1, stagger 0.5 s, random phases), under
    the anytime model and under mm1 (mu = 500/s); every agent's ticks count. Also anytime
    with locked phases at K = 64: the model of the code before request models (d241285),
    for like-for-like comparisons with it."""
    from emcsim.config import Scenario
    from emcsim.sim.empc import run_empc
    from emcsim.sim.episode import engine_arrays, local_samples
    from emcsim.world.world import world_for

    base = Scenario().with_overrides({"network.n_servers": 20,
                                      "network.capacities": [5, 10, 20, 40],
                                      "network.latency": 1, "network.agent_stagger_s": 0.5})
    models = {"anytime": ({"network.request_model": "anytime"}, "", (1, 16, 64)),
              "mm1": ({"network.request_model": "mm1", "network.load_mu": 500.0},
                      ", mu 500/s", (1, 16, 64)),
              "anytime_locked": ({"network.request_model": "anytime",
                                  "network.agent_phase": "locked"}, "", (64,))}
    reps = 1 if quick else 3
    out = {}
    for name, (ov, label, ks) in models.items():
        rates, paired = {}, {}
        for k in ks:
            sc = base.with_overrides({**ov, "network.agents": k})
            world = world_for(sc)
            a = engine_arrays(world, sc)
            got, pairs = [], []
            for s in range(reps):
                local = [local_samples(sc, s, world.library.K, agent=i) for i in range(k)]
                p = between_floors(lambda sc=sc, a=a, world=world, s=s, local=local:
                                   run_empc(sc, a, world, s, local))
                got.append(sum(o.ticks for o in p.value[0]) / p.seconds)
                pairs.append(p.floor / got[-1])
            rates[k] = statistics.median(got)
            paired[k] = statistics.median(pairs)
        out[name] = {"model": name.split("_")[0], "label": label, "stagger_s": 0.5,
                     "phase": "locked" if name.endswith("_locked") else "random",
                     "repeats": reps, "agent_ticks_per_s_median": rates,
                     "event_equivalents_per_agent_tick_paired": paired}
    return out


def _bench_prior(quick: bool, uniform_rate: float) -> dict[str, Any]:
    import tempfile as _tf

    from emcsim.config import Scenario
    from emcsim.control.priors import collect_history
    from emcsim.sim.episode import build_histories, run_episode
    from emcsim.sim.history import source_scenario

    omega = 30 if quick else 60
    with _tf.TemporaryDirectory() as d:
        sc = Scenario().with_overrides({
            "network.n_servers": 20, "network.capacities": [5, 10, 20, 40],
            "network.latency": 1, "prior.mode": "history", "prior.beta": 0.5,
            "prior.omega": omega, "prior.cache_dir": d})
        build_histories(sc, [omega])
        run_episode(sc, 0, controller="empc")
        rates = []
        for s in range(3 if quick else 9):
            t = time.perf_counter()
            r = run_episode(sc, s, controller="empc")
            rates.append(r.ticks / (time.perf_counter() - t))
        src = source_scenario(sc)
        runs = [run_episode(src, 10**6 + k, controller="empc", trace=True)
                for k in range(10)]
        t = time.perf_counter()
        collect_history(runs, sc.library.K, sc.prior.decimals, sc.prior.trim)
        collect = time.perf_counter() - t
    rate = statistics.median(rates)
    return {"omega": omega, "ticks_per_s_median": rate,
            "tick_cost_increase": uniform_rate / rate - 1.0, "runs": len(runs),
            "collect_s": collect, "collect_s_per_run": collect / len(runs)}
