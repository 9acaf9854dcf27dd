"""Estimate the wall time of ``reproduce_paper.py --full`` without running it.

The full run (200 replications of every figure's sweep) is about 135 k episodes. This
script plans exactly the tasks that run (:func:`~emcsim.experiments.sweep.plan_tasks`, then
:func:`~emcsim.experiments.sweep.share_mpc_tasks`: standard MPC once per equivalent cells),
draws a random sample of them stratified by figure (each figure's share of the sample is its
share of the tasks, at least ``--min-per-figure``), times each sampled episode in this
process after building its world, and extrapolates:

    wall = sum over figures of (tasks / sampled) * (sampled seconds) / workers
           + history collection (timed here, into a fresh cache) + fixed costs

The fixed costs are measured too: a worker's start-up (a fresh interpreter importing
emcsim and loading the numba cache) once per worker and figure, and each distinct world
built once per worker, and each figure's first episode (numba's cache loading its kernels
for that figure's shapes) once per worker, untimed in the sample. Fig. 8's choice of maps
runs in the driver, at the estimated replications (standard MPC until a map's first valid
episode: all of them on a map where it never completes): it is run and timed as it is, and
its maps are the ones the full run would take. Fig. 4 (two traced episodes) is left out.

Calibrate the estimator against a real run: ``--replications 10`` estimates the run that
``python analysis/reproduce_paper.py --replications 10`` measures end to end.

Usage::

    python analysis/estimate_full.py --sample 600 --workers 2 [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.reproduce_paper import ALL, figure_scenario  # noqa: E402
from emcsim.config import ConfigError  # noqa: E402


def _startup_s(runs: int = 3) -> float:
    """A worker's start-up: a fresh interpreter importing emcsim and running one tick (the
    numba cache loaded), median of ``runs``."""
    code = ("import emcsim; from emcsim import Scenario, run_episode; "
            "run_episode(Scenario().with_overrides({'mpc.max_ticks': 1}), 0)")
    got = []
    for _ in range(runs):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True)
        got.append(time.perf_counter() - t)
    return statistics.median(got)


def estimate(replications: int, sample: int, workers: int, seed: int = 0,
             min_per_figure: int = 10, figures: Sequence[str] | None = None,
             log=print) -> dict:
    """The estimate as a dict (seconds; per figure and in total); see the module docstring.
    """
    from emcsim.experiments.sweep import plan_tasks, share_mpc_tasks
    from emcsim.sim.episode import prepare_histories, run_episode
    from emcsim.world.world import world_for

    names = [n for n in (figures or ALL) if n != "4"]
    plans = {}
    choice_s = 0.0
    for name in names:
        t = time.perf_counter()
        sc, _ = figure_scenario(name, {}, 40, replications)
        if name == "8":
            choice_s = time.perf_counter() - t
            log(f"fig 8: its 40 maps chosen at {replications} replications in {choice_s:.0f} s")
        tasks, _ = share_mpc_tasks(sc, plan_tasks(sc, replications))
        plans[name] = (sc, tasks)
    total = sum(len(t) for _, t in plans.values())
    rng = np.random.default_rng(seed)
    out: dict = {"replications": replications, "workers": workers, "tasks": total,
                 "figures": {}}
    worlds_s: dict[tuple, float] = {}
    warm_s = 0.0
    episodes_s = 0.0
    history_s = 0.0
    for name, (sc, tasks) in plans.items():
        n = min(len(tasks), max(min_per_figure, round(sample * len(tasks) / total)))
        pick = sorted(rng.choice(len(tasks), n, replace=False).tolist())
        cells = sc.cells()
        if any(c.prior.mode == "history" for _, c in cells):
            with tempfile.TemporaryDirectory() as d:  # the collection, into a fresh cache
                fresh = sc.with_overrides({"prior.cache_dir": d})
                t = time.perf_counter()
                prepare_histories(fresh)
                history_s += time.perf_counter() - t
                warm_s += _time_tasks(fresh.cells(), [tasks[0]], worlds_s, world_for,
                                      run_episode)[0]
                times = _time_tasks(fresh.cells(), [tasks[i] for i in pick], worlds_s,
                                    world_for, run_episode)
        else:
            warm_s += _time_tasks(cells, [tasks[0]], worlds_s, world_for, run_episode)[0]
            times = _time_tasks(cells, [tasks[i] for i in pick], worlds_s, world_for,
                                run_episode)
        fig_s = sum(times) * len(tasks) / n
        # the standard error of the extrapolated sum (sampling without replacement)
        se = (len(tasks) * statistics.stdev(times) / math.sqrt(n)
              * math.sqrt(max(0.0, 1 - n / len(tasks)))) if n > 1 else math.nan
        episodes_s += fig_s
        out["figures"][name] = {"tasks": len(tasks), "sampled": n, "episodes_s": fig_s,
                                "episodes_s_se": se, "mean_episode_s": fig_s / len(tasks)}
        log(f"fig {name}: {len(tasks)} episodes, {n} sampled, mean "
            f"{1e3 * fig_s / len(tasks):.1f} ms -> {fig_s:.0f} s of episodes (+- {se:.0f})")
    startup = _startup_s()
    # per worker, in parallel: start-ups, worlds, each figure's first episode
    fixed = startup * len(names) + sum(worlds_s.values()) + warm_s
    se_all = math.sqrt(sum(f["episodes_s_se"] ** 2 for f in out["figures"].values()
                           if math.isfinite(f["episodes_s_se"])))
    wall = episodes_s / workers + history_s + choice_s + fixed
    out.update({"episodes_s": episodes_s, "episodes_s_se": se_all,
                "history_collection_s": history_s, "fig8_choice_s": choice_s,
                "first_episodes_s": warm_s, "worker_startup_s": startup,
                "worlds": len(worlds_s), "worlds_s": sum(worlds_s.values()),
                "fixed_s": fixed, "wall_s": wall, "wall_s_se": se_all / workers})
    return out


def _time_tasks(cells, tasks, worlds_s, world_for, run_episode) -> list[float]:
    times = []
    for t in tasks:
        cell = cells[t.cell][1]
        key = (cell.world, cell.reference, cell.vehicle, cell.library)
        if key not in worlds_s:
            t0 = time.perf_counter()
            world_for(cell)
            worlds_s[key] = time.perf_counter() - t0
        t0 = time.perf_counter()
        run_episode(cell, t.seed, controller=t.controller)
        times.append(time.perf_counter() - t0)
    return times


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--replications", type=int, default=200,
                   help="replications of the run to estimate (default: 200, --full)")
    p.add_argument("--sample", type=int, default=600, help="episodes to time (default 600)")
    p.add_argument("--workers", type=int, default=2, help="workers of the run (default 2)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sample (default 0)")
    p.add_argument("--figures", default=",".join(n for n in ALL if n != "4"),
                   help="comma list of figures (default: all but 4)")
    p.add_argument("--json", action="store_true", help="print the estimate as JSON")
    args = p.parse_args(argv)
    for key, value in (("--replications", args.replications), ("--sample", args.sample),
                       ("--workers", args.workers)):
        if value < 1:
            print(f"estimate_full: {key}: {value} is out of range; allowed: >= 1",
                  file=sys.stderr)
            return 2
    names = [n.strip() for n in args.figures.split(",") if n.strip()]
    bad = [n for n in names if n not in ALL]
    if bad or not names:
        print(f"estimate_full: --figures: {args.figures!r} is not allowed; allowed: a comma "
              "list of " + ", ".join(ALL), file=sys.stderr)
        return 2
    try:
        res = estimate(args.replications, args.sample, args.workers, args.seed,
                       figures=names, log=lambda s: print(s, file=sys.stderr, flush=True))
    except ConfigError as exc:
        print(f"estimate_full: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        print(f"{res['tasks']} episodes at {res['replications']} replications, "
              f"{res['workers']} workers: {res['episodes_s']:.0f} s of episodes "
              f"(+- {res['episodes_s_se']:.0f}) / {res['workers']} + histories "
              f"{res['history_collection_s']:.0f} s + Fig. 8's maps "
              f"{res['fig8_choice_s']:.0f} s + fixed {res['fixed_s']:.0f} s "
              f"({res['worlds']} worlds, start-up {res['worker_startup_s']:.1f} s a figure) "
              f"= {res['wall_s'] / 60:.1f} min (+- {res['wall_s_se'] / 60:.1f})")
    return 0


if __name__ == "__main__":
    from emcsim.commands import script_main

    raise SystemExit(script_main("estimate_full", main))
