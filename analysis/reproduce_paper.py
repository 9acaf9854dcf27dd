"""Reproduce the figures of the paper's evaluation (Fig. 4 - 8) into PNG files.

    python analysis/reproduce_paper.py                       # all figures, 10 replications
    python analysis/reproduce_paper.py --figures 5a,6 --replications 50 --workers 16
    python analysis/reproduce_paper.py --full                # the paper's 200 replications
    python analysis/reproduce_paper.py --plan-only           # episodes per figure, no run

For every requested figure the scenario's sweep is run (or resumed: the store keeps every
episode, so a rerun only adds what is missing) into ``--store`` with
:func:`emcsim.experiments.sweep.run_sweep`, then its episodes (replications
``0 .. R-1``) are loaded and drawn with :mod:`emcsim.plots.paper` into ``--out``.
Fig. 4 runs its four episodes itself (map 160 under scenario 1 with c = 100, map 878 with
icy roads), after the sweeps: its traced episodes then load the kernels the sweeps' workers
compiled into numba's cache (about 2 s) instead of compiling them in this process first
(33-40 s on a cold cache, with one core idle). Fig. 8's ``--maps-random`` maps are chosen
by the rule of :func:`emcsim.plots.paper.fig8_map_ids` (the first solvable ids on which standard MPC
completes at least one of the R replications, so every map has an MPC value; it runs those
MPC episodes first, also under ``--plan-only``), the ids screened on the ``--workers``
processes and taken in id order (:func:`fig8_selection`: the same choice); the choice and
every skipped id with its reason go to ``<out>/fig8_maps.json``. ``--set
section.key=value`` changes every scenario (and so its sweep hash), e.g. ``--set
mpc.max_ticks=40`` for a smoke test; on a field a figure's sweep varies it replaces that
axis (:func:`emcsim.overrides.apply_overrides`).

The figures' sweeps and Fig. 8's screening share one pool of ``--workers`` local worker
processes (:func:`emcsim.experiments.sweep.kept_pools`), spawned once instead of once a
figure.

Progress goes to stderr (:mod:`emcsim.progress`): the figures done, and each sweep's
episodes with rate and ETA (a tqdm bar on a terminal, a plain line every few seconds
otherwise); ``--quiet`` turns it off. The commands and "wrote" lines go to stdout.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import os
import shlex
import sys
import time
import typing
from collections.abc import Sequence
from pathlib import Path

from emcsim.commands import one_line
from emcsim.config import ConfigError, Scenario, load_scenario
from emcsim.overrides import apply_overrides
from emcsim.paths import working_dir_overrides
from emcsim.plots.paper import (
    FIGURES,
    MapSelection,
    build_figure,
    fig4_map_views,
    fig8_map_ids,
    random_maps_scenario,
    screen_map_id,
    select_map_ids,
)

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
ALL = ("4", *FIGURES)
#: The order figures run in: the sweeps first, Fig. 4 last (see the module docstring).
RUN_ORDER = (*FIGURES, "4")
#: Fig. 4: (output name, scenario file, cell overrides, title).
FIG4 = (
    ("4ab", "compute_capacity.toml", {"world.map_id": 160, "network.capacities": [100]},
     "Fig. 4a-b: map 160, scenario 1 with c = 100"),
    ("4cd", "sensing_icy.toml", {"world.map_id": 878},
     "Fig. 4c-d: map 878, icy roads (scenario 3)"),
)


def _figures(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in ALL]
    if bad or not names:
        raise ConfigError(f"--figures: {text!r} is not allowed; allowed: a comma list of "
                          + ", ".join(ALL))
    return [n for n in RUN_ORDER if n in names]  # no duplicates


def fig8_selection(n: int, base: Scenario, replications: int, workers: int = 0
                   ) -> MapSelection:
    """:func:`~emcsim.plots.paper.fig8_map_ids` ``(n, base, replications)``, its ids
    screened on ``workers`` worker processes (``0``: in this process, one after another).

    Ids ``0, 1, ...`` go to the workers in order (a window of twice the workers ahead,
    :func:`emcsim.experiments.jobs.map_jobs`; under
    :func:`~emcsim.experiments.sweep.kept_pools` the figures' pool) and their
    :func:`~emcsim.plots.paper.screen_map_id` verdicts are taken in id order by
    :func:`~emcsim.plots.paper.select_map_ids`, so the chosen ids and the skipped ones with
    their reasons are those of the sequential function; the screenings still in flight
    when the last map is found are cancelled.
    """
    if workers == 0:
        return fig8_map_ids(n, base, replications)
    from emcsim.experiments.jobs import map_jobs

    args = ((base, i, replications) for i in itertools.count())
    with contextlib.closing(map_jobs(screen_map_id, args, workers=workers,
                                     describe=lambda a: f"screening map id {a[1]}")) \
            as reasons:
        return select_map_ids(n, reasons, base, replications)


def figure_scenario(name: str, sets: dict[str, str], maps_random: int,
                    replications: int = 10, workers: int = 0
                    ) -> tuple[Scenario, MapSelection | None]:
    """The base scenario (with its sweep) of a figure, ``--set`` applied, and for Fig. 8
    the choice of its ``maps_random`` maps at ``replications`` (None for the others),
    screened on ``workers`` processes (:func:`fig8_selection`)."""
    file = FIGURES[name][0]
    if file is None:
        base = Scenario().with_overrides(sets) if sets else Scenario()
        try:
            sel = fig8_selection(maps_random, base, replications, workers)
        except ValueError as exc:
            raise ConfigError(f"--maps-random: {exc}") from None
        return random_maps_scenario(list(sel.ids), base), sel
    sc = load_scenario(SCENARIOS / file)
    return (apply_overrides(sc, sets)[0] if sets else sc), None


def _plan_line(name: str, sc: Scenario, reps: int) -> tuple[str, int]:
    from emcsim.experiments.sweep import plan_tasks, share_mpc_tasks

    tasks = plan_tasks(sc, reps)
    n = len(share_mpc_tasks(sc, tasks)[0])  # standard MPC runs once per equivalent cells
    cells = len(sc.cells())
    extra = ""
    omegas = {c.prior.omega for _, c in sc.cells() if c.prior.mode == "history"}
    if omegas:
        from emcsim.sim.history import history_path

        missing = [o for o in omegas if not history_path(sc.cell({}), o).exists()]
        extra = (f" + {max(omegas)} history collection runs on the workers"
                 if missing else " (histories cached)")
    return f"fig {name}: {sc.name}: {cells} cells x {reps} replications x " \
           f"{len(sc.sweep.controllers) if sc.sweep else 2} controllers = {len(tasks)} rows, " \
           f"{n} episodes run{extra}", n


def _command(name: str, sets: Sequence[str], args: argparse.Namespace, reps: int) -> str:
    file = FIGURES[name][0]
    src = f"scenarios/{file}" if file else \
        f"<{name}: random_maps_scenario(fig8_map_ids({args.maps_random}, R={reps}))>"
    parts = ["emcsim", "sweep", src, "--store", str(args.store), "--replications", str(reps),
             "--workers", str(args.workers)]
    for s in sets:
        parts += ["--set", s]
    return " ".join(shlex.quote(p) if not p.startswith("<") else p for p in parts)


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors on one line (exit 2; the usage is one ``--help`` away)."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The script's argument parser."""
    p = _Parser(prog="reproduce_paper.py", description=__doc__.splitlines()[0])
    p.add_argument("--store", type=Path, default=Path("results/paper.db"), metavar="STORE",
                   help="SQLite result store the sweeps run into (resumable; default: "
                        "%(default)s)")
    p.add_argument("--replications", "--episodes", dest="replications", type=int, default=10,
                   metavar="R", help="replications per cell and controller (default: "
                                     "%(default)s)")
    p.add_argument("--full", action="store_true", help="the paper's 200 replications")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="N",
                   help="local worker processes (0: in this process; default: one per CPU)")
    p.add_argument("--figures", default=",".join(ALL), metavar="NAME,NAME,...",
                   help="comma list of " + ", ".join(ALL) + " (default: all)")
    p.add_argument("--out", type=Path, default=Path("docs/figures"), metavar="DIR",
                   help="folder of the PNG files (default: %(default)s)")
    p.add_argument("--maps-random", type=int, default=40, metavar="M",
                   help="maps of Fig. 8 (default: %(default)s)")
    p.add_argument("--fig4-seed", type=int, default=0, metavar="S",
                   help="seed of Fig. 4's episodes (default: %(default)s)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="change every figure's scenario (repeatable); on a field a sweep "
                        "varies, the value replaces that axis")
    p.add_argument("--plan-only", action="store_true", help="print the episodes, run nothing")
    p.add_argument("-q", "--quiet", action="store_true",
                   help="no progress on stderr (figures done, and each sweep's episodes)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the sweeps and write the figures; return the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return _main(args)
    except ConfigError as exc:
        print(f"reproduce_paper: error: {one_line(str(exc))}", file=sys.stderr)
        return 2


def _main(args: argparse.Namespace) -> int:
    from emcsim.experiments.sweep import kept_pools
    from emcsim.progress import progress

    reps = 200 if args.full else args.replications
    for key, value, lo in (("--replications", reps, 1), ("--workers", args.workers, 0),
                           ("--maps-random", args.maps_random, 1),
                           ("--fig4-seed", args.fig4_seed, 0)):
        if value < lo:
            raise ConfigError(f"{key}: {value} is out of range; allowed: >= {lo}")
    names = _figures(args.figures)
    # --set paths confined to the working directory, as emcsim's own commands confine them
    sets = working_dir_overrides(args.set)
    t_all = time.perf_counter()
    total = 0
    # one local worker pool for every figure's sweep (each would spawn its own: about a
    # second of start-up a figure), recovered by each sweep as its own
    with kept_pools(), progress("reproduce_paper: figures", total=len(names), unit="fig",
                                enabled=not (args.quiet or args.plan_only)) as figures:
        for name in names:
            total += _figure(name, args, sets, reps, figures)
    if args.plan_only:
        print(f"total: {total} episodes at {reps} replications")
    else:
        print(f"done: {len(names)} figure(s) in {time.perf_counter() - t_all:.1f} s")
    return 0


def _figure(name: str, args: argparse.Namespace, sets: dict[str, str], reps: int,
            figures) -> int:
    """Run (or plan) one figure; return its episodes."""
    from emcsim.experiments.sweep import load_results, run_sweep
    from emcsim.plots.mapview import save_figure

    total = 0
    t0 = time.perf_counter()
    if name == "4":
        for out_name, file, cell, title in FIG4:
            sc = load_scenario(SCENARIOS / file).cell(cell)
            sc = sc.with_overrides(sets) if sets else sc
            if args.plan_only:
                print(f"fig {out_name}: map {sc.world.map_id}, 2 traced episodes "
                      f"(MPC, E-MPC; seed {args.fig4_seed})")
                total += 2
                continue
            print(f"$ emcsim map {sc.world.map_id} --scenario scenarios/{file} --seed "
                  f"{args.fig4_seed}  # {out_name}")
            path = save_figure(fig4_map_views(sc, args.fig4_seed, title),
                               args.out / f"fig{out_name}.png")
            print(f"wrote {path} ({time.perf_counter() - t0:.1f} s)")
        figures.update(1)
        return total
    sc, sel = figure_scenario(name, sets, args.maps_random, reps, args.workers)
    if sel is not None:
        print(f"fig {name} maps: {', '.join(map(str, sel.ids))}: {sel.summary()}",
              flush=True)
    line, n = _plan_line(name, sc, reps)
    total += n
    if args.plan_only:
        print(line)
        figures.update(1)
        return total
    print(f"$ {_command(name, args.set, args, reps)}  # {line}", flush=True)
    summary = run_sweep(sc, args.store, workers=args.workers, replications=reps,
                        progress=not args.quiet)
    t_run = time.perf_counter() - t0
    df = load_results(args.store, summary.scenario_hash)
    df = df[df["replication"] < reps]
    path = save_figure(build_figure(name, df, sel), args.out / f"fig{name}.png")
    if sel is not None:
        manifest = args.out / f"fig{name}_maps.json"
        manifest.write_text(json.dumps({"figure": name, "sweep": summary.scenario_hash,
                                        **sel.to_dict()}, indent=1) + "\n")
        print(f"wrote {manifest}: {len(sel.ids)} maps, {len(sel.skipped)} ids skipped")
    copied = f" ({summary.copied} copied from MPC-equivalent cells)" if summary.copied else ""
    print(f"wrote {path}: {summary.simulated} episodes simulated and {summary.ran} "
          f"stored{copied}, {summary.skipped} stored before, "
          f"sweep {summary.scenario_hash}, {t_run:.1f} s sweep, "
          f"{time.perf_counter() - t0:.1f} s in all", flush=True)
    figures.update(1)
    return total


if __name__ == "__main__":  # workers are spawned processes: keep the top level guarded
    from emcsim.commands import script_main

    raise SystemExit(script_main("reproduce_paper", main))
