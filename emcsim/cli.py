"""The ``emcsim`` command line: one grammar for every sub-command.

``docs/cli.md`` is generated from this parser (:mod:`emcsim.cli_reference`):
``--replications`` (alias ``--episodes``) counts replications per cell and controller,
``--seed`` is the first replication seed (replication r runs on seed + r; default: the
scenario's ``seed``), ``--map`` is the map (``world.map_id``), ``--set SECTION.KEY=VALUE``
changes a scenario field (on a field the sweep varies it replaces that axis by the value,
and one note says so), ``--store`` is a result store, ``-o/--output`` what is written,
``--json`` prints the result as one JSON document on stdout, and ``-q/--quiet`` turns off
the progress on stderr (a tqdm bar on a terminal, a plain line every few seconds
elsewhere).

Bad input (a malformed scenario, an unknown key, an out-of-range value, a bad argument,
store path, output path or scheduler) gets one line naming the field or argument (as it
was typed), the value and what is allowed, and exit code 2, with no traceback; it is
refused before anything is computed or written, so no store is changed or created. Ctrl-C
ends with one line and exit code 130, SIGTERM the same way with exit code 143 (a sweep or a
plan with a store says how many episodes are stored: run the same command to resume).
Figures, reports and exports are written atomically; their missing folders are created.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

from emcsim import __version__
from emcsim.cli_options import (
    COMMON,
    FIGURE_NAMES,
    _figure_name,
    _json_flag,
    _map,
    _output,
    _Parser,
    _quiet,
    _refuse,
    _replications,
    _scenario_arg,
    _seed,
    _set,
    _store_in,
    _stored_only,
    _sweep_pick,
    _Typed,
    _width,
    _workers,
    refused,
)
from emcsim.commands import (
    PENDING_NOTES,
    _note,
    cmd_bench,
    cmd_config,
    cmd_library,
    cmd_run,
    cmd_schema,
    cmd_study,
    cmd_warmup,
    one_line,
)
from emcsim.commands_results import cmd_export, cmd_plot
from emcsim.commands_sweep import cmd_plan, cmd_sweep
from emcsim.commands_views import cmd_animate, cmd_map
from emcsim.config import ConfigError, UnstableQueueWarning
from emcsim.endings import exit_code, signal_name, sigterm_raises
from emcsim.experiments.sweep import SweepInterrupted, max_workers
from emcsim.validation import ScenarioNote

__all__ = ["COMMON", "build_parser", "commands", "main", "refused"]

#: What ``emcsim --help`` says emcsim is.
DESCRIPTION = ("Simulate edge-assisted model predictive control (E-MPC) against standard MPC "
               "on seeded maps, run sweeps in parallel into result stores, draw the paper's "
               "figures and plan edge capacity against an SLA.")

def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for the docs and tests)."""
    p = _Parser(prog="emcsim", description=DESCRIPTION,
                epilog="Run 'emcsim COMMAND --help' for a command's options; docs/cli.md "
                       "lists them all.")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}",
                   help="print emcsim's version and exit")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND",
                           title="commands")

    r = sub.add_parser("run", help="run episodes of a scenario and print a table",
                       description="Run episodes of a scenario: one controller on a scenario "
                                   "without a sweep, else MPC and E-MPC paired on the same "
                                   "seeds in every cell.")
    _scenario_arg(r)
    _set(r)
    _map(r)
    _seed(r)
    _replications(r, None, "replications per cell and controller (default: the sweep's "
                           "replications, else 1)")
    r.add_argument("--controller", choices=("mpc", "empc", "both"), default=None,
                   help="which controller (default: both when the scenario has servers or "
                        "a sweep, else mpc)")
    r.add_argument("--until-ci", type=float, default=None, metavar="REL",
                   help="sequential stopping (one controller, no sweep): add replications "
                        "until the 95%% CI half-width of the mean cost-to-go is at most REL x "
                        "the mean")
    r.add_argument("--max-replications", "--max-episodes", dest="max_replications", type=int,
                   default=200, metavar="R", action=_Typed,
                   help="upper limit of replications with --until-ci (default: %(default)s)")
    _workers(r, "worker processes for the episodes", 0,
             "; a few episodes run faster here than on processes that each load the kernels; "
             "0 with --until-ci, which adds one episode at a time")
    _json_flag(r, "the episodes and their aggregates")
    _quiet(r)
    r.set_defaults(func=cmd_run)

    m = sub.add_parser("map", help="draw a map with its reference path (and a scenario's "
                                   "servers and episodes)",
                       description="Draw a map, its obstacles and reference path; with "
                                   "--scenario also a sweep cell's servers, coverage, Voronoi "
                                   "regions, high-cost regions and the MPC / E-MPC "
                                   "trajectories of one seed. The title states the map, the "
                                   "latency setting, N and the cell.")
    m.add_argument("map_id", type=int, nargs="?", default=None, metavar="MAP_ID",
                   help="the map to draw (the same as --map; default: the scenario's map)")
    _map(m, "the map to draw (world.map_id; replaces a world.map_id axis)")
    m.add_argument("--scenario", type=Path, default=None, metavar="SCENARIO",
                   help="draw this scenario's servers and episodes (a scenario TOML file)")
    m.add_argument("--cell", default=None, metavar="K|LABEL",
                   help="with --scenario: which cell of its sweep grid to draw, by index or "
                        "label ('c = 10', 'network.latency=2'; default: 0, the first; --set "
                        "narrows the grid first)")
    _set(m)
    _seed(m, "; the episodes drawn use seed S")
    _width(m, "3.5")
    _output(m, Path("map.png"), "the figure")
    _json_flag(m, "the figure's path, cell and episode records")
    _quiet(m)
    _refuse(m, "--workers", "the map's one or two episodes run in this process")
    m.set_defaults(func=cmd_map)

    an = sub.add_parser("animate", help="render an episode as a GIF",
                        description="Run one episode of a sweep cell with its trace and render "
                                    "it as a GIF: the car, its trail and chosen plan, the "
                                    "servers in reach and the replies in time. The title states "
                                    "the map, the latency setting, N and the cell.")
    _scenario_arg(an)
    _map(an)
    an.add_argument("--cell", default=None, metavar="K|LABEL",
                    help="which cell of the scenario's sweep grid to animate, by index or "
                         "label ('c = 10', 'network.latency=2'; default: 0, the first; --set "
                         "narrows the grid first)")
    _set(an)
    _seed(an, "; the episode uses seed S")
    an.add_argument("--controller", choices=("mpc", "empc"), default="empc",
                    help="which controller drives (default: %(default)s)")
    an.add_argument("--every", type=int, default=5, metavar="TICKS",
                    help="ticks per frame (default: %(default)s)")
    _width(an, "5")
    _output(an, Path("episode.gif"), "the GIF")
    _json_flag(an, "the GIF's path and the episode record")
    _quiet(an)
    _refuse(an, "--workers", "one episode runs in this process")
    an.set_defaults(func=cmd_animate)

    lb = sub.add_parser("library", help="draw the motion-primitive library D_alpha (Fig. 3)",
                        description="Draw the motion-primitive library of the default "
                                    "scenario, or of a scenario file, with --set changes "
                                    "(library.K, library.H, ...).")
    lb.add_argument("--scenario", type=Path, default=None, metavar="SCENARIO",
                    help="draw this scenario's library (a scenario TOML file; default: the "
                         "default scenario)")
    _set(lb)
    _width(lb, "3.5")
    _output(lb, Path("lib.png"), "the figure")
    _json_flag(lb, "the figure's path and the library's K, H and hash")
    _quiet(lb)
    _refuse(lb, "--seed", "the library is built deterministically (no random draw)")
    _refuse(lb, "--map", "the library is the same on every map")
    _refuse(lb, "--workers", "the library is built in this process")
    lb.set_defaults(func=cmd_library)

    st = sub.add_parser("study", help="a small paired MPC vs E-MPC study with a figure",
                        description="Scenario 1 on one map: standard MPC against E-MPC with "
                                    "one ideal-link edge server per capacity c, paired on the "
                                    "same seeds; prints the table and draws the figure.")
    _map(st, "the map (world.map_id; default: %(default)s)")
    st.set_defaults(map=160)
    _replications(st, 10, "replications per capacity and controller, at least 2 (default: "
                          "%(default)s)")
    _seed(st)
    st.add_argument("--capacities", default="10,40,100", metavar="C,C,...",
                    help="edge capacities c, samples per replan period, comma-separated "
                         "(default: %(default)s)")
    _set(st)
    _workers(st, "worker processes for the episodes", 0,
             "; a small study runs faster here than on processes that each load the kernels")
    _width(st, "3.5")
    _output(st, Path("study.png"), "the figure")
    _json_flag(st, "the cells with their aggregates and episodes")
    _quiet(st)
    st.set_defaults(func=cmd_study)

    sw = sub.add_parser("sweep", help="run a scenario's sweep into a result store (resumable)",
                        description="Run (or resume) every cell x replication x controller of "
                                    "a scenario's sweep on worker processes or a Dask cluster, "
                                    "into a result store.")
    _scenario_arg(sw)
    sw.add_argument("--store", type=str, required=True, metavar="STORE",
                    help="SQLite result store (created, with its folder, when missing; one "
                         "sweep writes a store at a time)")
    _workers(sw, "local worker processes")
    sw.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run on this Dask scheduler instead, tcp://HOST:PORT")
    sw.add_argument("--worker-wait", type=float, default=None, metavar="S",
                    help="with --scheduler: how long to wait for the cluster's first worker "
                         "before the sweep is refused (default: 30 s)")
    sw.add_argument("--task-seconds", type=float, default=None, metavar="S",
                    help="pack episodes into tasks of about S seconds, from the measured "
                         "episode time, and at most 10,000 tasks (default: 2 s with "
                         "--scheduler; local workers take guided batches of at most 16)")
    _replications(sw, None, "replications per cell and controller (default: the sweep's "
                            "replications)")
    _set(sw)
    _map(sw)
    _seed(sw, "; changes the sweep, like --set seed=S")
    sw.add_argument("--dry-run", action="store_true",
                    help="print the cells, the episodes to run and a time estimate (one "
                         "measured episode per distinct world), store nothing, exit 0")
    _json_flag(sw, "the summary")
    _quiet(sw)
    sw.set_defaults(func=cmd_sweep)

    pc = sub.add_parser("plan", help="fewest edge servers N meeting an SLA per load "
                                     "(adaptive replications, galloping search over N)",
                        description="For every load, the fewest edge servers N at which "
                                    "E-MPC meets the SLA, with an interval that holds it "
                                    "with the stated confidence (docs/howto-plan.md).")
    _scenario_arg(pc)
    pc.add_argument("--max-cost", type=float, default=None, metavar="COST",
                    help="limit on E-MPC's mean cost-to-go")
    pc.add_argument("--relative-cost", type=float, default=None, metavar="FRACTION",
                    help="cost limit as a fraction of standard MPC's mean cost on the same "
                         "seeds (tested paired)")
    pc.add_argument("--relative-gain", type=float, default=None, metavar="G",
                    help="E-MPC closes at least the fraction G of the gap between standard "
                         "MPC and MPC with c = --reference-c, on the same seeds (tested "
                         "paired; independent of the route's length)")
    pc.add_argument("--reference-c", type=int, default=1000, metavar="C",
                    help="the rich reference's local samples per replan period for "
                         "--relative-gain (default: %(default)s)")
    pc.add_argument("--max-pof", type=float, default=None, metavar="P",
                    help="limit on E-MPC's probability of failure (a cost limit is "
                         "optional)")
    pc.add_argument("--fleet-metric", choices=("mean", "p95", "worst", "car0"),
                    default=None,
                    help="what the SLA judges of an episode: the fleet's mean, 95th "
                         "percentile or worst car cost and its share of cars failed, or "
                         "car 0 (default: mean when a load drives more than one car, else "
                         "car0)")
    pc.add_argument("--confidence", type=float, default=0.95, metavar="P",
                    help="chance that each load's answer interval holds the fewest N "
                         "meeting the SLA (default: %(default)s)")
    pc.add_argument("--tolerance", default="1%", metavar="EPS",
                    help="indifference zone of the cost limit: an absolute cost, or a "
                         "percentage of the limit (default: %(default)s)")
    pc.add_argument("--pof-tolerance", default="10%", metavar="EPS",
                    help="indifference zone of the PoF limit: an absolute probability, or "
                         "a percentage of the limit (default: %(default)s)")
    pc.add_argument("--within-tolerance", choices=("fails", "meets"), default="fails",
                    help="whether a cell within tolerance of the limit whose estimate meets "
                         "it counts as meeting the SLA (default: %(default)s)")
    _replications(pc, None, "replications of a cell's first stage (default: the scenario's "
                            "sweep.replications, else 20)")
    pc.add_argument("--batch", type=int, default=None, metavar="R",
                    help="replications added per further look (default 0: double them)")
    pc.add_argument("--max-replications", dest="max_replications", type=int,
                    default=None, metavar="R", action=_Typed,
                    help="hard cap per cell and map; a cell it stops is 'undecided' "
                         "(default: none, each cell stops by its own bound)")
    pc.add_argument("--max-episodes", type=int, default=None, metavar="E",
                    help="budget: refuse a plan whose worst case exceeds E episodes (without "
                         "--max-replications, the cap is derived from E)")
    pc.add_argument("--dry-run", action="store_true",
                    help="print the cells, the worst-case episodes and a time estimate "
                         "(one measured episode per map, and per flow with --flows), store "
                         "nothing, exit 0")
    pc.add_argument("--maps", "--map", dest="maps", default=None, metavar="ID,ID,...",
                    action=_Typed,
                    help="comma-separated map ids (default: the scenario's world.map_id "
                         "axis, else its map)")
    pc.add_argument("--map-rule", choices=("worst", "pooled"), default="worst",
                    help="the SLA must hold on every map (worst) or on their episodes "
                         "together (pooled) (default: %(default)s)")
    pc.add_argument("--servers", default=None, metavar="N,N,...",
                    help="comma-separated candidate server counts N (default: the "
                         "scenario's network.n_servers axis)")
    pc.add_argument("--agents", default=None, metavar="K,K,...",
                    help="comma-separated numbers of explicit cars K to plan for "
                         "(default: the scenario's network.agents axis)")
    pc.add_argument("--flows", default=None, metavar="F,F,...",
                    help="comma-separated [traffic] flows to plan for, cars per minute "
                         "(> 0; the scenario's traffic section gives their window, "
                         "traffic.duration_s or traffic.cars; default: the scenario's "
                         "traffic.flow_per_min axis); not with --agents above 1")
    pc.add_argument("--store", type=Path, default=None, metavar="STORE",
                    help="SQLite result store (reused and resumable; default: in-process, "
                         "nothing stored)")
    _workers(pc, "worker processes with --store")
    pc.add_argument("--full-grid", action="store_true",
                    help="evaluate every N of every load (and name any contradiction of "
                         "monotonicity)")
    _width(pc, "7")
    pc.add_argument("-o", "--output", type=Path, default=None, metavar="PATH",
                    help="draw the frontier figure here (its missing folders are created; "
                         "default: no figure)")
    pc.add_argument("--report", type=Path, default=None, metavar="PATH",
                    help="write a Markdown report")
    _json_flag(pc, "the plan")
    _set(pc)
    _seed(pc, "; like --set seed=S")
    _quiet(pc)
    pc.set_defaults(func=cmd_plan)

    ex = sub.add_parser("export", help="export a result store as CSV, Parquet or NetCDF",
                        description="Write a store's episodes as a tidy table, one row per "
                                    "episode and one column per quantity (docs/"
                                    "results-columns.md; list values are JSON arrays in CSV), "
                                    "or one sweep as NetCDF (.nc, through xarray): the swept "
                                    "axes, the replication and the controller as dimensions, "
                                    "units as attributes.")
    _store_in(ex)
    _output(ex, None, "the file to write, .csv, .parquet or .nc")
    ex.add_argument("--format", choices=("csv", "parquet", "netcdf"), default=None,
                    help="the format (default: from the suffix of --output)")
    ex.add_argument("--level", choices=("episode", "car"), default="episode",
                    help="one row per episode (default; car 0's fields and the fleet's "
                         "columns) or one row per car of every episode")
    _sweep_pick(ex, "export")
    _json_flag(ex, "the file's path, rows and columns")
    _quiet(ex)
    _stored_only(ex, "export writes")
    ex.set_defaults(func=cmd_export)

    pl = sub.add_parser("plot", help="draw a paper figure, or any metric against any axis, "
                                     "from a store",
                        description="Draw one of the paper's figures from the episodes of its "
                                    "sweep in a result store (--figure; "
                                    "emcsim.plots.paper.FIGURES), or any result column "
                                    "against any axis of a sweep (--x and --y: means with "
                                    "intervals per controller, or the paired E-MPC - MPC "
                                    "difference; --heatmap with --z: a metric over two axes). "
                                    "Columns: docs/results-columns.md; 'pof' is the "
                                    "probability of failure.")
    _store_in(pl)
    pl.add_argument("--figure", default=None, choices=FIGURE_NAMES, type=_figure_name,
                    help="which paper figure: 5a-5f (bars), 6 (histories), 7 (server load), "
                         "8 (random maps); or give --x and --y")
    pl.add_argument("--x", default=None, metavar="COLUMN",
                    help="the horizontal axis: a swept field (network.n_servers; several "
                         "joined by commas, network.load_lambda,network.load_mu) or any "
                         "column")
    pl.add_argument("--y", default=None, metavar="METRIC",
                    help="the metric: a result column (cost_to_go, edge_samples, "
                         "fleet.cost_mean, ...; its mean over valid episodes) or pof; with "
                         "--heatmap the vertical axis")
    pl.add_argument("--z", default=None, metavar="METRIC",
                    help="with --heatmap: the metric coloured over --x and --y")
    pl.add_argument("--hue", default=None, metavar="COLUMN",
                    help="one line per value of this column (a field, or fields joined by "
                         "commas)")
    pl.add_argument("--controller", choices=("mpc", "empc", "both"), default=None,
                    help="which controller to draw (default: both; a heat map: empc)")
    pl.add_argument("--ci", type=float, default=0.95, metavar="LEVEL",
                    help="confidence level of the intervals, 0 for none (default: "
                         "%(default)s)")
    pl.add_argument("--paired", action="store_true",
                    help="draw E-MPC - MPC per seed (common random numbers) with its paired "
                         "interval")
    pl.add_argument("--heatmap", action="store_true",
                    help="a heat map of --z over --x (columns) and --y (rows)")
    pl.add_argument("--all-episodes", action="store_true",
                    help="average over every episode, failed ones too (default: the valid "
                         "ones, as the paper)")
    pl.add_argument("--width", type=float, default=None, metavar="IN",
                    help="figure width, inches: 3.5 for a paper column, 7 for the page "
                         "(default: 3.5 for --x/--y, the figure's own for --figure)")
    _sweep_pick(pl, "draw", "--scenario-hash")
    _output(pl, None, "the figure")
    _json_flag(pl, "the figure's path and the sweep drawn (with --x/--y: the numbers drawn)")
    _quiet(pl)
    _stored_only(pl, "plot draws")
    pl.set_defaults(func=cmd_plot)

    b = sub.add_parser("bench", help="benchmark the engine and episodes",
                       description="Benchmark the engine kernels, episodes and E-MPC; with "
                                   "--sweep the sweep throughput.")
    _json_flag(b, "the figures")
    b.add_argument("--quick", action="store_true",
                   help="fewer repeats, smaller sizes, no cold-cache compile")
    b.add_argument("--sweep", action="store_true",
                   help="sweep throughput with 1 and 2 workers, and sweep memory (minutes)")
    _quiet(b)
    for opt in ("--set", "--seed", "--map"):
        _refuse(b, opt, "the benchmarks run fixed workloads, so that runs compare")
    _refuse(b, "--workers", "bench --sweep measures 1 and 2 workers, the rest in this process")
    b.set_defaults(func=cmd_bench)
    sc = sub.add_parser("schema", help="print the JSON Schema of a scenario file",
                        description="Print the JSON Schema (draft 4) of a scenario file, "
                                    "generated from the scenario's sections: every key with "
                                    "its type, bounds, choices, unit, default and meaning. "
                                    "Editors complete and check scenario TOML files with it "
                                    "(taplo, Even Better TOML: docs/howto-scenarios.md).")
    sc.add_argument("-o", "--output", type=Path, default=None, metavar="PATH",
                    help="write the schema to this file instead of stdout (its missing "
                         "folders are created)")
    _quiet(sc)
    _refuse(sc, "--json", "the schema is a JSON document already")
    for opt in ("--set", "--seed", "--map", "--workers"):
        _refuse(sc, opt, "the schema describes every scenario, not one")
    sc.set_defaults(func=cmd_schema)

    cf = sub.add_parser("config", help="show a scenario resolved, with its defaults",
                        description="'config show SCENARIO' prints the scenario as emcsim "
                                    "reads it: every section and key with its default filled "
                                    "in, after --set, --map and --seed, as TOML (or JSON with "
                                    "--json); world.source relative to the scenario's "
                                    "folder, so the printed file, saved beside the scenario, "
                                    "is the same scenario.")
    cf.add_argument("action", choices=("show",), metavar="show",
                    help="what to do: show (print the resolved scenario)")
    _scenario_arg(cf)
    _set(cf)
    _map(cf)
    _seed(cf, "; shown as the scenario's seed")
    cf.add_argument("-o", "--output", type=Path, default=None, metavar="PATH",
                    help="write the resolved scenario to this file instead of stdout (its "
                         "missing folders are created)")
    _json_flag(cf, "the resolved scenario")
    _quiet(cf)
    _refuse(cf, "--workers", "nothing runs: the scenario is only read")
    cf.set_defaults(func=cmd_config)
    wu = sub.add_parser("warmup", help="compile the numba kernels ahead of the first run",
                        description="Compile emcsim's numba kernels now (one short episode "
                                    "of each code path: standard MPC, E-MPC with ideal and "
                                    "HARQ links, M/M/1 load, processor sharing, two cars, "
                                    "icy roads, a Laplace prior, a city grid), so that the "
                                    "first real run does not wait for them; numba keeps them "
                                    "in the cache for every later process.")
    _json_flag(wu, "the steps with their wall times and the cache folder")
    _quiet(wu)
    for opt in ("--set", "--seed", "--map"):
        _refuse(wu, opt, "the kernels are the same for every scenario, seed and map")
    _refuse(wu, "--workers", "workers load the kernels this command compiles into the cache")
    wu.set_defaults(func=cmd_warmup)
    _import_parsers(sub)
    _finish_help(p)
    return p


def _import_parsers(sub) -> None:
    """``emcsim import osm`` and ``emcsim import sumo-demand``."""
    from emcsim.import_commands import cmd_import_osm, cmd_import_sumo_demand

    im = sub.add_parser("import", help="make emcsim files from real data (OpenStreetMap, "
                                       "SUMO)",
                        description="Make emcsim's own files from real data: 'import osm' "
                                    "cuts a district from an OpenStreetMap extract; 'import "
                                    "sumo-demand' writes a SUMO route file of a flow on a "
                                    "district's roads.")
    kinds = im.add_subparsers(dest="kind", required=True, metavar="KIND", title="kinds")
    o = kinds.add_parser("osm", help="a district from an OpenStreetMap .osm.pbf extract",
                         description="Cut a district (docs/howto-own-world.md) from an "
                                     "OpenStreetMap .osm.pbf extract: its buildings merged as "
                                     "obstacles (courtyards kept), routes along its drivable "
                                     "roads, candidate sites on rooftops or road-side; in "
                                     "metres, UTM, with the ODbL attribution "
                                     "(docs/howto-real-place.md). Needs the osm extra: pip "
                                     "install 'emcsim[osm]'.")
    o.add_argument("extract", type=Path, metavar="EXTRACT",
                   help="an OpenStreetMap extract (.osm.pbf), read offline with pyrosm")
    o.add_argument("--bbox", required=True, metavar="W,S,E,N",
                   help="the box to cut: west, south, east, north in degrees (WGS 84), "
                        "50 m to 5120 m a side")
    _output(o, None, "the district file (GeoJSON)")
    o.add_argument("--routes", type=int, default=4, metavar="N",
                   help="routes to find between seeded origins and destinations (default: "
                        "%(default)s)")
    o.add_argument("--od", action="append", default=[], metavar="LON0,LAT0,LON1,LAT1",
                   help="a chosen route instead, from the road node nearest to the first "
                        "point to the one nearest to the second (repeatable)")
    o.add_argument("--seed", type=int, default=None, metavar="S",
                   help="seed of the origin-destination draws (default: 0)")
    o.add_argument("--min-route", type=float, default=None, metavar="M",
                   help="least straight-line distance of a seeded origin from its "
                        "destination, m (default: half the box's shorter side)")
    o.add_argument("--lane-offset", type=float, default=1.5, metavar="M",
                   help="routes run this far right of the road's centre line, m (default: "
                        "%(default)s)")
    o.add_argument("--clearance", type=float, default=1.5, metavar="M",
                   help="least distance of a route from a building and from the box's "
                        "border, m: the car's radius and a margin (default: %(default)s)")
    o.add_argument("--sites", choices=("rooftops", "roadside"), default="rooftops",
                   help="candidate server sites: the rooftops of the tallest buildings, or "
                        "road-side points at a spacing (default: %(default)s)")
    o.add_argument("--site-count", type=int, default=20, metavar="K",
                   help="rooftop sites: this many of the tallest buildings (default: "
                        "%(default)s)")
    o.add_argument("--site-spacing", type=float, default=50.0, metavar="M",
                   help="road-side sites: one every this many metres of road (default: "
                        "%(default)s)")
    o.add_argument("--capacity", type=int, default=None, metavar="C",
                   help="every site's capacity, samples per replan period (default: none; "
                        "servers then draw network.capacities)")
    _json_flag(o, "the summary (buildings, routes, sites, extent)")
    _quiet(o)
    _refuse(o, "--set", "an import reads an extract, not a scenario")
    _refuse(o, "--map", "the extract and its box are the place")
    _refuse(o, "--workers", "the import runs in this process")
    o.set_defaults(func=cmd_import_osm)
    d = kinds.add_parser("sumo-demand", help="a SUMO route file of a flow on a district",
                         description="Write a SUMO route file (.rou.xml) of a flow of cars on "
                                     "a district's roads (a district from 'import osm'): "
                                     "netconvert builds the network from its roads, "
                                     "randomTrips draws the trips and duarouter routes them; "
                                     "the routes use the district's road ids. Needs the sumo "
                                     "extra: pip install 'emcsim[sumo]'.")
    d.add_argument("district", type=Path, metavar="DISTRICT",
                   help="a district file with its road network (GeoJSON)")
    _output(d, None, "the route file (.rou.xml)")
    d.add_argument("--flow-per-min", type=float, required=True, metavar="F",
                   help="cars entering per minute (one every 60 / F s)")
    d.add_argument("--duration", type=float, required=True, metavar="S",
                   help="seconds over which cars enter")
    d.add_argument("--min-distance", type=float, default=100.0, metavar="M",
                   help="least straight-line distance between a trip's first and last road, "
                        "m (default: %(default)s)")
    d.add_argument("--seed", type=int, default=None, metavar="S",
                   help="seed of randomTrips and duarouter (default: 0)")
    _json_flag(d, "the summary (trips, vehicles, dropped)")
    _quiet(d)
    _refuse(d, "--set", "the demand is made from a district, not a scenario")
    _refuse(d, "--map", "the district file is the place")
    _refuse(d, "--workers", "SUMO's tools run in this process's children, one at a time")
    d.set_defaults(func=cmd_import_sumo_demand)


def commands(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """Every command's parser by its name, nested ones too (``"import osm"``)."""
    subs = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    out: dict[str, argparse.ArgumentParser] = {}
    for name, sp in subs.choices.items():
        if any(isinstance(a, argparse._SubParsersAction) for a in sp._actions):
            out.update({f"{name} {k}": v for k, v in commands(sp).items()})
        else:
            out[name] = sp
    return out


def _finish_help(p: argparse.ArgumentParser) -> None:
    """Fill the ``%s`` default of the sweep pickers (differs between export and plot), and
    end each command's help with the common options it refuses."""
    for name, sp in commands(p).items():
        by_reason: dict[str, list[str]] = {}
        for o, why in refused(sp).items():
            by_reason.setdefault(why, []).append(o)
        if by_reason:
            sp.epilog = "Common options not taken here: " + "; ".join(
                f"{', '.join(opts)}: {why}" for why, opts in by_reason.items()) + "."
        for a in sp._actions:
            if a.dest == "sweep" and a.help and "%s" in a.help:
                a.help = a.help % ("every sweep in the store" if name == "export" else
                                   "the latest sweep of the figure's scenario")


def _warn(message, category, filename, lineno, file=None, line=None) -> None:
    if issubclass(category, ScenarioNote):  # said once the arguments are all checked
        PENDING_NOTES.append(str(message))
        return
    print(f"emcsim: warning: {one_line(str(message))}", file=sys.stderr)


#: Output arguments, checked before a command does any work.
_OUTPUTS = (("output", "-o/--output"), ("report", "--report"))
#: The figure formats the commands write (matplotlib's, chosen by the suffix; a test checks
#: that matplotlib writes each).
FIGURE_SUFFIXES = ("png", "pdf", "svg", "svgz", "jpg", "jpeg", "tif", "tiff", "webp", "eps",
                   "ps")
#: The suffixes each command's outputs may have (export: its --format decides).
_SUFFIXES: dict[tuple[str, str], tuple[str, ...]] = {
    **{(c, "output"): FIGURE_SUFFIXES for c in ("map", "library", "study", "plot", "plan")},
    ("animate", "output"): ("gif",),
    ("plan", "report"): ("md", "markdown", "txt"),
    ("import osm", "output"): ("geojson", "json"),
    ("import sumo-demand", "output"): ("xml",),
}
#: Input files named on the command line (not in a scenario), checked as regular files.
_INPUTS = (("extract", "EXTRACT"), ("district", "DISTRICT"))


def _merge_store(args: argparse.Namespace) -> None:
    """``STORE`` and ``--store`` of export and plot: the same, given once."""
    if not hasattr(args, "store_pos"):
        return
    pos, opt = args.store_pos, args.store
    if pos is not None and opt is not None and pos != opt:
        raise ConfigError(f"--store: {str(opt)!r} differs from STORE {str(pos)!r}; allowed: "
                          "one store")
    if pos is None and opt is None:
        raise ConfigError("STORE: missing; allowed: a result store file, as STORE or --store")
    if opt is None:
        args.store = pos


def _check_arguments(args: argparse.Namespace) -> None:
    """Generic checks before a command runs: output paths (writable, not a directory, not
    a store or the command's own input) and the worker count."""
    from emcsim.atomic import check_output_path
    from emcsim.paths import check_input

    _merge_store(args)
    command = " ".join(x for x in (args.command, getattr(args, "kind", None)) if x)
    for attr, name in _INPUTS:  # a FIFO or a device is never read (it would block)
        if isinstance(getattr(args, attr, None), str | os.PathLike):
            check_input(name, getattr(args, attr))
    inputs = [getattr(args, k, None) for k in ("scenario", "store", "extract", "district")]
    for attr, name in _OUTPUTS:
        out = getattr(args, attr, None)
        if out is None:
            continue
        try:
            check_output_path(out, _SUFFIXES.get((command, attr)))
        except ValueError as exc:
            raise ConfigError(f"{name}: {exc}") from None
        for inp in inputs:
            if inp is not None and str(inp) and Path(out).exists() and Path(inp).exists() \
                    and os.path.samefile(out, inp):
                raise ConfigError(f"{name}: {str(out)!r} is the command's input file; "
                                  "allowed: another file")
    width = getattr(args, "width", None)
    if width is not None and not 1.0 <= width <= 20.0:
        raise ConfigError(f"--width: {width:g} is out of range; allowed: 1 to 20 (inches; "
                          "3.5 a column, 7 a page)")
    if isinstance(getattr(args, "workers", None), int):
        from emcsim.commands import _int_arg

        _int_arg("--workers", args.workers, 0, max_workers(), " (4 per CPU)")
    store = getattr(args, "store", None)
    if store is not None and args.command in ("sweep", "plan", "export", "plot"):
        from emcsim.experiments.store import StoreError, check_store_path

        try:  # sweep and plan write it; export and plot read it
            check_store_path(store, write=args.command in ("sweep", "plan"))
        except StoreError as exc:
            name = "--store" if args.command in ("sweep", "plan") else \
                (getattr(args, "typed_flags", None) or {}).get("store", "STORE")
            raise ConfigError(f"{name}: {exc}") from None


def _help_pointer(args: argparse.Namespace, message: str) -> str:
    """`` (see emcsim CMD --help)`` after a refused argument (an option such as
    ``--workers`` or a positional such as ``STORE``); a scenario field's message names the
    field and what it allows, and ends there."""
    head = message.split(":", 1)[0]
    if head.startswith("--set "):  # a field set with --set: its message is the field's
        return ""
    if head.startswith("-") or (head.isupper() and head.replace("_", "").isalpha()):
        return f" (see emcsim {args.command} --help)"
    return ""


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``emcsim`` console script; returns the exit status (2 for bad
    arguments, as argparse's own exit)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a one-line argument error
        return exc.code if isinstance(exc.code, int) else 2
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    args.parser = subs.choices[args.command]  # its options, for messages (plan)
    args.argv = None if argv is None else list(argv)
    PENDING_NOTES.clear()
    try:
        with warnings.catch_warnings(), sigterm_raises():
            warnings.simplefilter("once", UnstableQueueWarning)
            warnings.showwarning = _warn
            _check_arguments(args)
            code = int(args.func(args))
            _note(None)  # a note no command said yet
            return code
    except ConfigError as exc:
        PENDING_NOTES.clear()
        print(f"emcsim: error: {one_line(str(exc))}{_help_pointer(args, str(exc))}",
              file=sys.stderr)
        return 2
    except SweepInterrupted as exc:  # the workers are stopped, the episodes stored
        print(f"emcsim: {one_line(str(exc))}", file=sys.stderr)
        return exit_code(exc)
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM in a command that keeps no store
        print(f"emcsim: {signal_name(exc)}; nothing was written", file=sys.stderr)
        return exit_code(exc)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
