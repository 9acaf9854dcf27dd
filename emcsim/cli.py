"""The ``emcsim`` command line.

Bad input (a malformed scenario, an unknown key, an out-of-range value, a bad
argument, store path, output path or scheduler) gets one line naming the field
or argument, the value and what is allowed, and exit code 2, with no traceback;
it is refused before anything is computed or written, so no store is changed or
created. Ctrl-C ends with one line and exit code 130 (a sweep says how many
episodes are stored: run the same command to resume). Figures, reports and
exports are written atomically; their missing folders are created.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import typing
import warnings
from collections.abc import Sequence
from pathlib import Path

from emcsim.config import (
    MAX_SEED,
    MAX_SWEEP_REPLICATIONS,
    ConfigError,
    Scenario,
    UnstableQueueWarning,
    load_scenario,
)
from emcsim.experiments.sweep import MAX_EPISODES, SweepInterrupted, max_workers
from emcsim.validation import parse_overrides, show

__all__ = ["main"]


def _strict(v):
    """NaN and infinities become null: strict JSON for jq and JavaScript."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _strict(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_strict(x) for x in v]
    return v


def _json(obj) -> str:
    return json.dumps(_strict(obj), indent=2, allow_nan=False)


def _int_arg(name: str, value: int, lo: int, hi: int, why: str = "") -> int:
    """An integer argument inside [lo, hi], or a ConfigError naming it."""
    if not lo <= value <= hi:
        raise ConfigError(f"{name}: {show(value)} is out of range; allowed: {lo} to {hi}{why}")
    return value


def _seeds(name: str, seed: int, count: int) -> None:
    """Seeds ``seed .. seed + count - 1`` must fit an SQLite INTEGER."""
    _int_arg(name, seed, 0, MAX_SEED)
    if seed + count - 1 > MAX_SEED:
        raise ConfigError(f"{name}: {seed} with {count} episodes reaches seed "
                          f"{seed + count - 1}; allowed: seed + episodes - 1 <= {MAX_SEED}")


def _scenario(args: argparse.Namespace) -> Scenario:
    sc = load_scenario(args.scenario)
    return sc.with_overrides(parse_overrides(args.set)) if args.set else sc


def _cmd_run(args: argparse.Namespace) -> int:
    from emcsim.experiments.paired import paired_json, paired_table, run_paired
    from emcsim.experiments.report import run_report

    sc = _scenario(args)
    episodes = args.episodes
    if episodes is None:
        episodes = sc.sweep.replications if sc.sweep is not None else 1
    if episodes < 1:
        raise ConfigError(f"--episodes: {episodes} is out of range; allowed: >= 1")
    _int_arg("--episodes", episodes, 1, MAX_EPISODES)
    _int_arg("--max-episodes", args.max_episodes, 2, MAX_EPISODES)
    seed = sc.seed if args.seed is None else args.seed
    if seed < 0:
        raise ConfigError(f"--seed: {seed} is negative; allowed: >= 0")
    _seeds("--seed", seed, max(episodes, args.max_episodes if args.until_ci else 1))
    controller = args.controller or ("both" if sc.network.n_servers > 0 or sc.sweep else "mpc")
    n = len(sc.cells()) * episodes * (2 if controller == "both" else 1)
    if n > MAX_EPISODES:
        raise ConfigError(f"--episodes: {episodes} gives {n} episodes over the scenario's "
                          f"cells and controllers; allowed: at most {MAX_EPISODES}")
    if controller != "both" and sc.sweep is None:
        if args.until_ci is not None:
            report = _sequential_report(sc, seed, controller, args.until_ci, episodes,
                                        args.max_episodes)
        else:
            report = run_report(sc, seed, episodes, controller)
        print(_json(report.as_json()) if args.json else report.table())
        return 0
    ctrls = ("mpc", "empc") if controller == "both" else (controller,)
    cells = run_paired(sc, range(seed, seed + episodes), ctrls)
    print(_json(paired_json(sc, cells)) if args.json else paired_table(cells))
    return 0


def _sequential_report(sc: Scenario, seed: int, controller: str, rel: float, r_min: int,
                       r_max: int):
    from emcsim.experiments.report import Report
    from emcsim.experiments.stats import sequential
    from emcsim.sim.episode import run_episode

    if not 0 < rel < 1:
        raise ConfigError(f"--until-ci: {rel} is out of range; allowed: a value in (0, 1)")
    if r_max < max(r_min, 2):
        raise ConfigError(f"--max-episodes: {r_max} is out of range; allowed: >= "
                          f"{max(r_min, 2)}")
    _int_arg("--max-episodes", r_max, max(r_min, 2), MAX_EPISODES)
    results = []

    def draw(r: int) -> float | None:
        res = run_episode(sc, seed + r, controller=controller)
        results.append(res)
        return res.cost_to_go if res.valid else None

    sequential(draw, rel_half_width=rel, r_min=max(r_min, 2), r_max=r_max)
    return Report(sc, results)


def _cmd_map(args: argparse.Namespace) -> int:
    from emcsim.plots.animate import fleet_layout
    from emcsim.plots.mapview import plot_map, save_figure
    from emcsim.world.regions import scenario_regions
    from emcsim.world.world import world_for

    if args.map_id < 0:
        raise ConfigError(f"MAP_ID: {args.map_id} is negative; allowed: >= 0")
    _int_arg("--seed", args.seed, 0, MAX_SEED)
    base = load_scenario(args.scenario) if args.scenario else Scenario()
    sc = base.with_overrides({"world.map_id": args.map_id, **parse_overrides(args.set)})
    w = world_for(sc)
    kw: dict = {}
    trajectories = {}
    if args.scenario:
        lay = fleet_layout(sc, w, args.seed)
        if len(lay["positions"]):
            kw.update(servers=lay["positions"], capacities=lay["capacities"],
                      coverage_range=lay["coverage_range"], regions=lay["regions"])
        kw["regions_high_cost"] = scenario_regions(sc.sensing, w.reference) or None
        from emcsim.sim.episode import run_episode

        for ctrl in ("mpc", "empc") if sc.network.n_servers else ("mpc",):
            r = run_episode(sc, args.seed, controller=ctrl, trace=True)
            if ctrl == "empc" and "servers" in kw:
                kw["replies"] = r.trace.server_replies
            trajectories[f"{ctrl.upper()} ({r.reason}, cost {r.cost_to_go:.0f})"] = \
                r.trace.poses[:, :2]
    fig = plot_map(w.map, w.reference, trajectories=trajectories or None,
                   title=f"map {args.map_id}", **kw)
    save_figure(fig, args.output)
    print(f"wrote {args.output}")
    return 0


def _cmd_animate(args: argparse.Namespace) -> int:
    from emcsim.plots.animate import animate_episode, fleet_layout, save_animation
    from emcsim.sim.episode import run_episode
    from emcsim.world.world import world_for

    sc = _scenario(args)
    if args.seed < 0:
        raise ConfigError(f"--seed: {args.seed} is negative; allowed: >= 0")
    if args.every < 1:
        raise ConfigError(f"--every: {args.every} is out of range; allowed: >= 1")
    _int_arg("--seed", args.seed, 0, MAX_SEED)
    w = world_for(sc)
    r = run_episode(sc, args.seed, controller=args.controller, trace=True)
    lay = fleet_layout(sc, w, args.seed)
    anim = animate_episode(w, r.trace, servers=lay["positions"] if len(lay["positions"]) else None,
                           coverage_range=lay["coverage_range"], reach_fn=lay["reach_fn"],
                           capacities=lay["capacities"] if len(lay["positions"]) else None,
                           every=args.every, period_s=lay["period_s"])
    args.output.parent.mkdir(parents=True, exist_ok=True)
    save_animation(anim, args.output)
    print(f"wrote {args.output} ({r.controller}: {r.reason}, {r.ticks} ticks, "
          f"cost-to-go {r.cost_to_go:.1f})")
    return 0


def _cmd_library(args: argparse.Namespace) -> int:
    from emcsim.plots.library import plot_library
    from emcsim.plots.mapview import save_figure
    from emcsim.world.world import make_world

    sc = Scenario()
    lib = make_world(sc.world.map_id, sc).library
    save_figure(plot_library(lib), args.output)
    print(f"wrote {args.output} (K={lib.K}, H={lib.H}, hash {lib.content_hash})")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from emcsim.experiments.store import StoreError, check_store_path
    from emcsim.experiments.sweep import ClusterError, SweepError, check_scheduler, run_sweep

    if args.replications is not None:
        _int_arg("--replications", args.replications, 1, MAX_SWEEP_REPLICATIONS)
    try:
        check_store_path(args.store, write=True)
        if args.scheduler is not None:
            check_scheduler(args.scheduler)
    except StoreError as exc:
        raise ConfigError(f"--store: {exc}") from None
    except ClusterError as exc:
        raise ConfigError(f"--scheduler: {show(exc.address)} {exc.detail}") from None
    sc = _scenario(args)
    try:
        summary = run_sweep(sc, args.store, workers=args.workers, scheduler=args.scheduler,
                            replications=args.replications, progress=not args.quiet)
    except SweepError as exc:
        print(f"emcsim: sweep stopped: {_one_line(str(exc))}; run the same command again to "
              "resume", file=sys.stderr)
        return 1
    except StoreError as exc:  # a directory, read-only, not a store, corrupted, in use
        raise ConfigError(f"--store: {exc}") from None
    except ClusterError as exc:  # unreachable, or a worker that cannot run this emcsim
        raise ConfigError(f"--scheduler: {show(exc.address)} {exc.detail}") from None
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    restarts = summary.restarts
    print(f"{summary.cells} cells, {summary.total} episodes: {summary.skipped} already stored, "
          f"{summary.ran} run ({summary.episodes_per_s:.1f} episodes/s) into {args.store}; "
          f"{restarts} worker restart{'' if restarts == 1 else 's'} (batches retried)")
    return 0


def _int_list(name: str, text: str | None) -> list[int] | None:
    if text is None:
        return None
    try:
        out = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"{name}: {text!r} is not allowed; allowed: comma-separated "
                          "integers") from None
    if not out:
        raise ConfigError(f"{name}: {text!r} is empty; allowed: at least one integer")
    return out


def _cmd_plan(args: argparse.Namespace) -> int:
    import shlex

    from emcsim.atomic import atomic_path
    from emcsim.experiments import sla
    from emcsim.experiments.plan_eval import StoreEvaluator
    from emcsim.experiments.plan_report import plan_report
    from emcsim.plots.mapview import save_figure
    from emcsim.plots.plan import plan_heatmap

    sc = _scenario(args)
    if args.workers < 0:
        raise ConfigError(f"--workers: {args.workers} is negative; allowed: >= 0")
    maps, agents = _int_list("--maps", args.maps), _int_list("--agents", args.agents)
    servers = _int_list("--servers", args.servers)
    ev = StoreEvaluator(args.store, args.workers) if args.store else None

    def progress(reqs: list) -> None:
        if not args.quiet:
            cells = {(r.scenario.world.map_id, r.scenario.network.n_servers,
                      r.scenario.network.load_lambda, r.scenario.network.load_mu,
                      r.scenario.network.agents) for r in reqs}
            print(f"plan: {len(cells)} cells, up to {max(r.replications for r in reqs)} "
                  "replications", file=sys.stderr)

    try:
        plan = sla.plan_capacity(
            sc, max_cost=args.max_cost, max_pof=args.max_pof,
            relative_cost=args.relative_cost, confidence=args.confidence,
            replications=args.replications, batch=args.batch,
            max_replications=args.max_replications, maps=maps, agents=agents,
            n_values=servers,
            map_rule=args.map_rule, strategy="grid" if args.full_grid else "gallop",
            evaluate=ev, on_round=progress)
    except ValueError as exc:  # bad thresholds; a file that is not a result store
        raise ConfigError(str(exc)) from None
    finally:
        if ev is not None:
            ev.close()
    doc = plan.as_json()
    if args.json:
        print(_json(doc))
    else:
        print(plan.table())
    out = sys.stderr if args.json else sys.stdout
    if args.output is not None:
        save_figure(plan_heatmap(plan), args.output)
        print(f"wrote {args.output}", file=out)
    if args.report is not None:
        fig = None
        if args.output is not None:  # the figure as the report's Markdown links it
            fig = os.path.relpath(args.output.resolve(), args.report.resolve().parent)
        command = "emcsim " + shlex.join(sys.argv[1:] if args.argv is None else args.argv)
        with atomic_path(args.report) as tmp:
            tmp.write_text(plan_report(plan, figure=fig, command=command))
        print(f"wrote {args.report}", file=out)
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from emcsim.experiments.store import export_results

    fmt = args.format or args.output.suffix.lstrip(".").lower()
    if fmt not in ("csv", "parquet"):
        raise ConfigError(f"--format: {fmt!r} is not allowed; allowed: 'csv', 'parquet'")
    _existing_store(args.store)
    try:
        export_results(args.store, fmt, args.output)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    print(f"wrote {args.output}")
    return 0


def _existing_store(path: Path) -> None:
    """STORE of export and plot: an existing file."""
    if not path.exists():
        raise ConfigError(f"STORE: {str(path)!r} does not exist")
    if path.is_dir():
        raise ConfigError(f"STORE: {str(path)!r} is a directory; allowed: a result store "
                          "file")


def _cmd_plot(args: argparse.Namespace) -> int:
    from emcsim.plots.mapview import save_figure
    from emcsim.plots.paper import FIGURES, figure_from_store

    if args.figure not in FIGURES:
        raise ConfigError(f"--figure: {args.figure!r} is not allowed; allowed: "
                          + ", ".join(FIGURES))
    _existing_store(args.store)
    try:
        fig, h = figure_from_store(args.store, args.figure, args.scenario_hash)
    except ValueError as exc:  # not a store, no such sweep, no episodes, missing columns
        raise ConfigError(str(exc)) from None
    save_figure(fig, args.output)
    print(f"wrote {args.output} (figure {args.figure}, sweep {h})")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from emcsim.bench import run_bench

    if args.sweep:
        from emcsim.bench_sweep import run_sweep_bench

        res = run_sweep_bench(quick=args.quick)
    else:
        res = run_bench(quick=args.quick)
    print(_json(res) if args.json else res["_table"])
    return 0


def _cmd_study(args: argparse.Namespace) -> int:
    from emcsim.experiments.paired import paired_table
    from emcsim.experiments.study import run_study, study_figure
    from emcsim.plots.mapview import save_figure

    if args.episodes < 2:
        raise ConfigError(f"--episodes: {args.episodes} is out of range; allowed: >= 2")
    _int_arg("--episodes", args.episodes, 2, MAX_EPISODES)
    try:
        caps = tuple(int(c) for c in args.capacities.split(","))
    except ValueError:
        raise ConfigError(f"--capacities: {args.capacities!r} is not allowed; allowed: "
                          "comma-separated non-negative integers") from None
    if args.seed < 0:
        raise ConfigError(f"--seed: {args.seed} is negative; allowed: >= 0")
    if any(c < 0 for c in caps):
        raise ConfigError(f"--capacities: {args.capacities!r} has a negative value; "
                          "allowed: non-negative integers")
    if args.map < 0:
        raise ConfigError(f"--map: {args.map} is negative; allowed: >= 0")
    _int_arg("--map", args.map, 0, 2**31 - 1)
    _seeds("--seed", args.seed, args.episodes)
    cells = run_study(args.map, caps, range(args.seed, args.seed + args.episodes))
    print(paired_table(cells))
    save_figure(study_figure(cells), args.output)
    print(f"wrote {args.output}")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors on one line (the usage is one ``--help`` away)."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"{self.prog}: error: {_one_line(message)} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for the docs and tests)."""
    p = _Parser(prog="emcsim", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run episodes of a scenario and print a table")
    r.add_argument("scenario", type=Path)
    r.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    r.add_argument("--seed", type=int, default=None, help="first replication seed")
    r.add_argument("--episodes", type=int, default=None,
                   help="replications per cell (default: the sweep's, else 1)")
    r.add_argument("--controller", choices=("mpc", "empc", "both"), default=None,
                   help="default: both when the scenario has servers or a sweep")
    r.add_argument("--until-ci", type=float, default=None, metavar="REL",
                   help="sequential stopping (one controller): add episodes until the 95%% "
                        "CI half-width of the mean cost is at most REL x the mean")
    r.add_argument("--max-episodes", type=int, default=200,
                   help="upper limit with --until-ci")
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=_cmd_run)

    m = sub.add_parser("map", help="draw a map with its reference path")
    m.add_argument("map_id", type=int)
    m.add_argument("-o", "--output", type=Path, default=Path("map.png"))
    m.add_argument("--scenario", type=Path, default=None,
                   help="draw this scenario's servers, coverage, Voronoi regions, high-cost "
                        "regions and the MPC / E-MPC trajectories of --seed")
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    m.set_defaults(func=_cmd_map)

    an = sub.add_parser("animate", help="render an episode as a GIF")
    an.add_argument("scenario", type=Path)
    an.add_argument("--seed", type=int, default=0)
    an.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    an.add_argument("--controller", choices=("mpc", "empc"), default="empc")
    an.add_argument("--every", type=int, default=5, help="ticks per frame")
    an.add_argument("-o", "--output", type=Path, default=Path("episode.gif"))
    an.set_defaults(func=_cmd_animate)

    lb = sub.add_parser("library", help="draw the motion-primitive library (Fig. 3)")
    lb.add_argument("-o", "--output", type=Path, default=Path("lib.png"))
    lb.set_defaults(func=_cmd_library)

    st = sub.add_parser("study", help="a small paired MPC vs E-MPC study with a figure")
    st.add_argument("--map", type=int, default=160)
    st.add_argument("--episodes", type=int, default=10)
    st.add_argument("--seed", type=int, default=0)
    st.add_argument("--capacities", default="10,40,100", help="edge capacities c, comma list")
    st.add_argument("-o", "--output", type=Path, default=Path("study.png"))
    st.set_defaults(func=_cmd_study)

    sw = sub.add_parser("sweep", help="run a scenario's sweep into a result store (resumable)")
    sw.add_argument("scenario", type=Path)
    sw.add_argument("--store", type=str, required=True,
                    help="SQLite result store (created, with its folder, when missing; one "
                         "sweep writes a store at a time)")
    sw.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="local worker processes, 0 to 4 per CPU (0: in this process)")
    sw.add_argument("--scheduler", default=None, help="Dask scheduler, tcp://HOST:PORT")
    sw.add_argument("--replications", type=int, default=None)
    sw.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    sw.add_argument("--quiet", action="store_true", help="no progress line")
    sw.set_defaults(func=_cmd_sweep)

    pc = sub.add_parser("plan", help="fewest edge servers N meeting an SLA per load "
                                     "(adaptive replications, galloping search over N)")
    pc.add_argument("scenario", type=Path)
    pc.add_argument("--max-cost", type=float, default=None,
                    help="limit on E-MPC's mean cost-to-go")
    pc.add_argument("--relative-cost", type=float, default=None,
                    help="cost limit as a fraction of standard MPC's mean cost")
    pc.add_argument("--max-pof", type=float, default=None,
                    help="limit on E-MPC's probability of failure")
    pc.add_argument("--confidence", type=float, default=0.95,
                    help="chance that a decided cell is right (default 0.95)")
    pc.add_argument("--replications", type=int, default=None,
                    help="replications of a cell's first look (default: the scenario's "
                         "sweep.replications, else 10)")
    pc.add_argument("--batch", type=int, default=None,
                    help="replications added per further look (default 0: double them)")
    pc.add_argument("--max-replications", type=int, default=None,
                    help="cap per cell; still undecided there, a cell is 'undecided' "
                         "(default: 32 x --replications)")
    pc.add_argument("--maps", default=None,
                    help="comma-separated map ids (default: the scenario's world.map_id "
                         "axis, else its map)")
    pc.add_argument("--map-rule", choices=("worst", "pooled"), default="worst",
                    help="the SLA must hold on every map (worst) or on their episodes "
                         "together (pooled)")
    pc.add_argument("--servers", default=None,
                    help="comma-separated candidate server counts N (default: the "
                         "scenario's network.n_servers axis)")
    pc.add_argument("--agents", default=None,
                    help="comma-separated numbers of explicit cars K to plan for "
                         "(default: the scenario's network.agents axis)")
    pc.add_argument("--store", type=Path, default=None,
                    help="SQLite result store (reused and resumable); default: in-process")
    pc.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="worker processes with --store")
    pc.add_argument("--full-grid", action="store_true",
                    help="evaluate every N of every load (and name any contradiction of "
                         "monotonicity)")
    pc.add_argument("-o", "--output", type=Path, default=Path("frontier.png"),
                    help="the figure (default frontier.png)")
    pc.add_argument("--report", type=Path, default=None, help="write a Markdown report")
    pc.add_argument("--json", action="store_true", help="print the plan as JSON")
    pc.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    pc.add_argument("--quiet", action="store_true", help="no progress lines")
    pc.set_defaults(func=_cmd_plan)

    ex = sub.add_parser("export", help="export a result store as CSV or Parquet")
    ex.add_argument("store", type=Path)
    ex.add_argument("-o", "--output", type=Path, required=True,
                    help="the file to write (its missing folders are created)")
    ex.add_argument("--format", choices=("csv", "parquet"), default=None)
    ex.set_defaults(func=_cmd_export)

    pl = sub.add_parser("plot", help="draw a paper figure (Fig. 5a-f, 6, 7, 8) from a store")
    pl.add_argument("store", type=Path)
    pl.add_argument("--figure", required=True, help="5a, 5b, 5c, 5d, 5e, 5f, 6, 7 or 8")
    pl.add_argument("--scenario-hash", default=None,
                    help="the sweep to draw (default: the latest of the figure's scenario)")
    pl.add_argument("-o", "--output", type=Path, required=True)
    pl.set_defaults(func=_cmd_plot)

    b = sub.add_parser("bench", help="benchmark the engine and episodes")
    b.add_argument("--json", action="store_true")
    b.add_argument("--quick", action="store_true", help="fewer repeats")
    b.add_argument("--sweep", action="store_true",
                   help="sweep throughput with 1 and 2 workers, and sweep memory (minutes)")
    b.set_defaults(func=_cmd_bench)
    return p


def _warn(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"emcsim: warning: {_one_line(str(message))}", file=sys.stderr)


def _one_line(text: str) -> str:
    """A message as one printable line: control and format characters escaped."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                   for c in text)


#: Output arguments, checked before a command does any work.
_OUTPUTS = (("output", "-o/--output"), ("report", "--report"))


def _check_arguments(args: argparse.Namespace) -> None:
    """Generic checks before a command runs: output paths (writable, not a directory, not
    a store or the command's own input) and the worker count."""
    from emcsim.atomic import check_output_path

    inputs = [getattr(args, k, None) for k in ("scenario", "store")]
    for attr, flag in _OUTPUTS:
        out = getattr(args, attr, None)
        if out is None:
            continue
        try:
            check_output_path(out)
        except ValueError as exc:
            raise ConfigError(f"{flag}: {exc}") from None
        for inp in inputs:
            if inp is not None and str(inp) and Path(out).exists() and Path(inp).exists() \
                    and os.path.samefile(out, inp):
                raise ConfigError(f"{flag}: {str(out)!r} is the command's input file; "
                                  "allowed: another file")
    if args.command in ("sweep", "plan"):
        _int_arg("--workers", args.workers, 0, max_workers(), " (4 per CPU)")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``emcsim`` console script."""
    args = build_parser().parse_args(argv)
    args.argv = None if argv is None else list(argv)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("once", UnstableQueueWarning)
            warnings.showwarning = _warn
            _check_arguments(args)
            return int(args.func(args))
    except ConfigError as exc:
        print(f"emcsim: error: {_one_line(str(exc))}", file=sys.stderr)
        return 2
    except SweepInterrupted as exc:  # the workers are stopped, the episodes stored
        print(f"emcsim: {_one_line(str(exc))}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("emcsim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
