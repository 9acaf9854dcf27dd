"""The sub-commands of ``emcsim`` (the parser and the grammar are in :mod:`emcsim.cli`).

Each ``cmd_*`` takes the parsed arguments, checks them (a :class:`ConfigError` naming the
option as it was typed, before any work), prints the one note about ``--set`` replacing a
sweep axis, does the work with progress on stderr (:mod:`emcsim.progress`; ``--quiet``
turns it off), and prints its result on stdout: a table, or one JSON document with
``--json`` (the "wrote" lines then go to stderr, so stdout stays parseable).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

from emcsim.config import MAX_SEED, MAX_SWEEP_REPLICATIONS, ConfigError, Scenario, load_scenario
from emcsim.endings import signals_ignored, signum_of
from emcsim.experiments.sweep import MAX_EPISODES
from emcsim.overrides import apply_overrides, pinned_note
from emcsim.paths import confine_overrides
from emcsim.progress import Progress, first_run_note, progress
from emcsim.validation import parse_overrides, show

__all__ = ["one_line", "script_main"]


# -- shared helpers ----------------------------------------------------------------------
def one_line(text: str) -> str:
    """A message as one printable line: control and format characters escaped."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                   for c in text)


def script_main(name: str, main: Any, argv: Any = None) -> int:
    """Run an ``analysis/`` script's ``main(argv)`` and end like the command line does: a
    scenario or store that cannot be used (a store another sweep holds included) is one
    line and exit 2, Ctrl-C one line and exit 130, never a traceback.

    Parameters
    ----------
    name : str
        The script's name, the first word of the line.
    main : callable
        ``main(argv) -> int``.
    argv : list of str, optional
        Its arguments (default: ``sys.argv[1:]``).
    """
    import sys

    from emcsim.config import ConfigError
    from emcsim.endings import exit_code, signal_name
    from emcsim.experiments.store import StoreError

    try:
        return int(main(argv) or 0)
    except (ConfigError, StoreError) as exc:
        print(f"{name}: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print(f"{name}: {signal_name(exc)}; what its stores hold is kept: run the same "
              "command to resume", file=sys.stderr)
        return exit_code(exc)


def _strict(v: Any) -> Any:
    """NaN and infinities become null: strict JSON for jq and JavaScript."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _strict(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_strict(x) for x in v]
    return v


def _json(obj: Any) -> str:
    return json.dumps(_strict(obj), indent=2, allow_nan=False)


def flag(args: argparse.Namespace, dest: str, default: str) -> str:
    """The option as the user typed it (``--episodes`` for ``--replications``)."""
    return (getattr(args, "typed_flags", None) or {}).get(dest, default)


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


def _overrides(args: argparse.Namespace, *, seed: bool = False) -> dict[str, Any]:
    """``--set`` pairs, then ``--map`` (``world.map_id``) and, for commands whose scenario
    carries the seed (sweep, plan), ``--seed``."""
    sets: dict[str, Any] = dict(parse_overrides(args.set))
    args.sources = {}
    if getattr(args, "map", None) is not None:
        _int_arg("--map", args.map, 0, 2**31 - 1, " (world.map_id)")
        sets["world.map_id"] = args.map
        args.sources["world.map_id"] = "--map"
    if seed and getattr(args, "seed", None) is not None:
        _int_arg("--seed", args.seed, 0, MAX_SEED)
        sets["seed"] = args.seed
        args.sources["seed"] = "--seed"
    return sets


def _scenario(args: argparse.Namespace, *, seed: bool = False,
              base: Scenario | None = None) -> Scenario:
    """The command's scenario with its overrides; an axis they set is replaced by their
    value (:func:`emcsim.overrides.apply_overrides`), noted for :func:`_note`."""
    sc = load_scenario(args.scenario) if base is None else base
    if base is None:  # --set paths: confined to the scenario file's folder, like its own
        root = Path(args.scenario).resolve().parent
        origin = f"the folder of the scenario file {args.scenario}"
    else:
        root, origin = Path.cwd(), "the working directory"
    sets = confine_overrides(_overrides(args, seed=seed), root, origin)
    try:
        sc, pinned = apply_overrides(sc, sets)
    except ConfigError as exc:  # name the option that set the field, as it was typed
        msg = str(exc)
        for key in sets:
            k = key.strip()
            if msg.startswith((f"{k}:", f"{k}[")):
                src = args.sources.get(k, "--set")
                raise ConfigError(f"{src} {msg}" if src == "--set" else f"{src}: {msg}") \
                    from None
        raise
    args.note = pinned_note(pinned, args.sources)
    return sc


#: Notes about the scenario (:class:`~emcsim.validation.ScenarioNote`) waiting for the
#: arguments to be checked: bad input is one line, without them.
PENDING_NOTES: list[str] = []


def _note(args: argparse.Namespace | None) -> None:
    """The notes about the scenario and the one about replaced sweep axes, once the
    arguments are all checked."""
    for text in PENDING_NOTES:
        print(f"emcsim: note: {one_line(text)}", file=sys.stderr)
    PENDING_NOTES.clear()
    if getattr(args, "note", None):
        print(f"emcsim: note: {one_line(args.note)}", file=sys.stderr)
        args.note = None


def _meter(args: argparse.Namespace, desc: str, total: int | None = None,
           unit: str = "ep") -> Progress:
    """Progress on stderr; a meter of episodes says at once when their kernels compile
    first (:func:`emcsim.progress.first_run_note`)."""
    quiet = getattr(args, "quiet", False)
    note = first_run_note() if unit == "ep" and not quiet else None
    return progress(desc, total, unit=unit, enabled=not quiet, first_note=note)


def _out(args: argparse.Namespace):
    """Where "wrote" lines go: stderr under ``--json`` (stdout is the document)."""
    return sys.stderr if getattr(args, "json", False) else sys.stdout


def _first_world(sc: Scenario) -> None:
    """Build the first cell's world now: no reference path is bad input (exit 2) before
    any progress or note is written; so is a fleet that a cell's roads cannot carry."""
    from emcsim.sim.traffic import check_traffic
    from emcsim.world.world import world_for

    cells = sc.cells()
    world_for(cells[0][1])
    for _, cell in cells:
        check_traffic(cell)


def _pick_cell(args: argparse.Namespace, sc: Scenario
               ) -> tuple[int, dict[str, Any], Scenario, int]:
    """``--cell`` of the scenario's sweep grid, by index or label (default 0): (index,
    overrides, scenario, number of cells)."""
    cells = sc.cells()
    k = _cell_index(args.cell, sc, cells)
    return k, cells[k][0], cells[k][1], len(cells)


def _cell_index(given: str | int | None, sc: Scenario,
                cells: list[tuple[dict[str, Any], Scenario]]) -> int:
    """The index of ``--cell``: a number, a cell label as tables print it (``c = 10``,
    ``δ2``; spaces do not matter) or its overrides as ``key=value`` pairs
    (``network.latency=2``); a label that names no cell gets a "did you mean"."""
    from emcsim.suggest import closest

    if given is None:
        return 0
    text = str(given).strip()
    labels = [_cell_names(o) for o, _ in cells]
    k = int(text) if text.lstrip("-").isdigit() else None
    if k is None:
        squeeze = "".join(text.split())
        want = set(squeeze.split(","))
        hits = [i for i, names in enumerate(labels)
                if any(want <= set(n.split(",")) for n in names[1:])]
        if len(hits) == 1:
            return hits[0]
        shown = [names[0] for names in labels]
        if len(hits) > 1:
            raise ConfigError(f"--cell: {show(text)} names {len(hits)} cells; allowed: an "
                              "index or a label of one cell (" + _cells_shown(shown) + ")")
        printed = {n: names[0] for names in labels for n in names[1:]}
        for names in labels:  # one part of a label ('δ2', 'network.latency=2') alone
            for n, part in zip(names[1].split(","), names[0].split(", "), strict=False):
                printed.setdefault(n, part)
            printed.update((p, p) for p in names[2].split(",") if p not in printed)
        best = closest(squeeze, printed)
        hint = f"; did you mean {printed[best[0]]!r}?" if best else ""
        raise ConfigError(f"--cell: {show(text)} is not a cell of the sweep{hint or ';'} "
                          "allowed: "
                          + (f"0 to {len(cells) - 1} or a label ({_cells_shown(shown)})"
                             if sc.sweep else "0 (no sweep)"))
    if not 0 <= k < len(cells):
        shown = "; ".join(f"{i}: {names[0]}" for i, names in enumerate(labels[:4]))
        more = "; ..." if len(cells) > 4 else ""
        allowed = f"0 to {len(cells) - 1} ({shown}{more})" if sc.sweep else "0 (no sweep)"
        raise ConfigError(f"--cell: {k} is out of range; allowed: {allowed}")
    return k


def _cell_names(overrides: dict[str, Any]) -> list[str]:
    """The names a cell answers to: its label (as printed, then without spaces) and its
    overrides as ``key=value`` pairs (``network.latency=2,world.map_id=160``)."""
    from emcsim.experiments.paired import cell_label

    label = cell_label(overrides)
    pairs = ",".join(f"{k}={json.dumps(list(v) if isinstance(v, tuple) else v)}"
                     for k, v in overrides.items()).replace(" ", "")
    return [label, "".join(label.split()), pairs]


def _cells_shown(labels: list[str]) -> str:
    return "; ".join(f"{i}: {x}" for i, x in enumerate(labels[:4])) + \
        ("; ..." if len(labels) > 4 else "")


# -- run -----------------------------------------------------------------------------------
def cmd_run(args: argparse.Namespace) -> int:
    from emcsim.experiments.paired import paired_episodes, paired_json, paired_table, run_paired
    from emcsim.experiments.report import run_report

    sc = _scenario(args)
    reps_flag = flag(args, "replications", "--replications")
    reps = args.replications
    if reps is None:
        reps = sc.sweep.replications if sc.sweep is not None else 1
    if reps < 1:
        raise ConfigError(f"{reps_flag}: {reps} is out of range; allowed: >= 1")
    _int_arg(reps_flag, reps, 1, MAX_EPISODES)
    max_flag = flag(args, "max_replications", "--max-replications")
    _int_arg(max_flag, args.max_replications, 2, MAX_EPISODES)
    seed = sc.seed if args.seed is None else args.seed
    if seed < 0:
        raise ConfigError(f"--seed: {seed} is negative; allowed: >= 0")
    _seeds("--seed", seed, max(reps, args.max_replications if args.until_ci else 1))
    controller = args.controller or ("both" if sc.network.n_servers > 0 or sc.sweep else "mpc")
    if args.until_ci is not None and (controller == "both" or sc.sweep is not None):
        why = "the scenario has a sweep" if sc.sweep is not None else \
            "it runs both controllers (the scenario has servers)"
        raise ConfigError(f"--until-ci: {args.until_ci:g} needs one controller and no sweep, "
                          f"but {why}; allowed: --controller mpc or empc on a scenario "
                          "without a [sweep] (or --replications instead)")
    n = len(sc.cells()) * reps * (2 if controller == "both" else 1)
    if n > MAX_EPISODES:
        raise ConfigError(f"{reps_flag}: {reps} gives {n} episodes over the scenario's "
                          f"cells and controllers; allowed: at most {MAX_EPISODES}")
    if args.until_ci is not None and args.workers:
        raise ConfigError(f"--workers: {args.workers} with --until-ci; allowed: 0 (sequential "
                          "stopping adds one episode at a time)")
    if controller != "both" and sc.sweep is None:
        if args.until_ci is not None:
            _check_until_ci(args, reps)
            _first_world(sc)
            _note(args)
            report = _sequential_report(args, sc, seed, controller, reps)
        else:
            _first_world(sc)
            _note(args)
            with _meter(args, f"run {sc.name}", reps) as bar:
                report = run_report(sc, seed, reps, controller, progress=bar.update_to,
                                    workers=args.workers)
        print(_json(report.as_json()) if args.json else report.table())
        return 0
    ctrls = ("mpc", "empc") if controller == "both" else (controller,)
    seeds = range(seed, seed + reps)
    _first_world(sc)
    _note(args)
    with _meter(args, f"run {sc.name}", paired_episodes(sc, seeds, ctrls)) as bar:
        cells = run_paired(sc, seeds, ctrls, progress=bar.update_to, workers=args.workers)
    print(_json(paired_json(sc, cells)) if args.json else paired_table(cells))
    return 0


def _check_until_ci(args: argparse.Namespace, r_min: int) -> None:
    rel, r_max = args.until_ci, args.max_replications
    if not 0 < rel < 1:
        raise ConfigError(f"--until-ci: {rel} is out of range; allowed: a value in (0, 1)")
    max_flag = flag(args, "max_replications", "--max-replications")
    if r_max < max(r_min, 2):
        raise ConfigError(f"{max_flag}: {r_max} is out of range; allowed: >= {max(r_min, 2)}")


def _sequential_report(args: argparse.Namespace, sc: Scenario, seed: int, controller: str,
                       r_min: int):
    from emcsim.experiments.report import Report
    from emcsim.experiments.stats import sequential
    from emcsim.sim.episode import run_episode

    results = []
    with _meter(args, f"run {sc.name} until the CI is within {args.until_ci:g} of the mean") \
            as bar:

        def draw(r: int) -> float | None:
            res = run_episode(sc, seed + r, controller=controller)
            results.append(res)
            bar.update()
            return res.cost_to_go if res.valid else None

        sequential(draw, rel_half_width=args.until_ci, r_min=max(r_min, 2),
                   r_max=args.max_replications)
    return Report(sc, results)


# -- map and animate --------------------------------------------------------------------------
def _map_id(args: argparse.Namespace) -> int | None:
    """MAP_ID (positional) or ``--map``: the same map, given once."""
    pos, opt = args.map_id, args.map
    if pos is not None and opt is not None and pos != opt:
        raise ConfigError(f"--map: {opt} differs from MAP_ID {pos}; allowed: one map")
    if pos is not None and pos < 0:
        raise ConfigError(f"MAP_ID: {pos} is negative; allowed: >= 0")
    if opt is not None and opt < 0:
        raise ConfigError(f"--map: {opt} is negative; allowed: >= 0")
    args.map = opt if opt is not None else pos
    return args.map


def cmd_map(args: argparse.Namespace) -> int:
    from emcsim.plots.animate import fleet_layout, scenario_title
    from emcsim.plots.mapview import plot_map, save_figure
    from emcsim.world.regions import scenario_regions
    from emcsim.world.world import world_for

    _map_id(args)
    if args.scenario is None:
        if args.cell is not None:
            raise ConfigError("--cell: given without --scenario; allowed: a cell of a "
                              "scenario's sweep")
        sc = _scenario(args, base=Scenario())
        k, ov, n_cells = None, {}, 1
    else:
        k, ov, sc, n_cells = _pick_cell(args, _scenario(args))
    seed = sc.seed if args.seed is None else args.seed
    _int_arg("--seed", seed, 0, MAX_SEED)
    w = world_for(sc)
    _note(args)
    kw: dict = {}
    trajectories, records = {}, []
    title = sc.world.place()
    if args.scenario is not None:
        title = scenario_title(sc, k, n_cells, ov)
        lay = fleet_layout(sc, w, seed)
        if len(lay["positions"]):
            kw.update(servers=lay["positions"], capacities=lay["capacities"],
                      coverage_range=lay["coverage_range"], regions=lay["regions"])
        kw["regions_high_cost"] = scenario_regions(sc.sensing, w.reference) or None
        from emcsim.sim.episode import run_episode

        ctrls = ("mpc", "empc") if sc.network.n_servers else ("mpc",)
        with _meter(args, f"{sc.world.place()}: episodes of seed {seed}", len(ctrls)) as bar:
            for ctrl in ctrls:
                r = run_episode(sc, seed, controller=ctrl, trace=True)
                records.append(r.record())
                if ctrl == "empc" and "servers" in kw:
                    kw["replies"] = r.trace.server_replies
                name = "E-MPC" if ctrl == "empc" else "MPC"
                trajectories[f"{name} ({r.reason}, cost {r.cost_to_go:.0f})"] = \
                    r.trace.poses[:, :2]
                bar.update()
    fig = plot_map(w.map, w.reference, trajectories=trajectories or None, title=title,
                   width_in=args.width or 3.5, length_unit=sc.world.length_unit, **kw)
    save_figure(fig, args.output)
    if args.json:
        print(_json({"output": str(args.output), "map_id": sc.world.map_id, "cell": k,
                     "overrides": ov, "seed": seed, "episodes": records}))
    print(f"wrote {args.output}", file=_out(args))
    return 0


def cmd_animate(args: argparse.Namespace) -> int:
    from emcsim.plots.animate import (
        animate_episode,
        fleet_layout,
        save_animation,
        scenario_title,
    )
    from emcsim.sim.episode import run_episode
    from emcsim.world.world import world_for

    if args.every < 1:
        raise ConfigError(f"--every: {args.every} is out of range; allowed: >= 1")
    k, ov, sc, n_cells = _pick_cell(args, _scenario(args))
    seed = sc.seed if args.seed is None else args.seed
    if seed < 0:
        raise ConfigError(f"--seed: {seed} is negative; allowed: >= 0")
    _int_arg("--seed", seed, 0, MAX_SEED)
    w = world_for(sc)
    _note(args)
    with _meter(args, f"animate: {args.controller} episode of seed {seed}", 1) as bar:
        r = run_episode(sc, seed, controller=args.controller, trace=True)
        bar.update()
    lay = fleet_layout(sc, w, seed)
    servers = lay["positions"] if len(lay["positions"]) else None
    anim = animate_episode(w, r.trace, servers=servers,
                           coverage_range=lay["coverage_range"], reach_fn=lay["reach_fn"],
                           capacities=lay["capacities"] if servers is not None else None,
                           every=args.every, period_s=lay["period_s"],
                           title=scenario_title(sc, k, n_cells, ov)
                           + f", {'E-MPC' if args.controller == 'empc' else 'MPC'}, "
                             f"seed {seed}",
                           width_in=args.width or 5.0, length_unit=sc.world.length_unit)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    frames = len(anim.frame_ticks)
    with _meter(args, f"animate: frames of {args.output.name}", frames, unit="frame") as bar:
        save_animation(anim, args.output, progress=bar.update_to)
    if args.json:
        print(_json({"output": str(args.output), "frames": frames, "cell": k,
                     "overrides": ov, "episode": r.record()}))
    print(f"wrote {args.output} ({r.controller}: {r.reason}, {r.ticks} ticks, "
          f"cost-to-go {r.cost_to_go:.1f})", file=_out(args))
    return 0


def cmd_library(args: argparse.Namespace) -> int:
    from emcsim.plots.library import plot_library
    from emcsim.plots.mapview import save_figure
    from emcsim.world.world import make_world

    base = Scenario() if args.scenario is None else load_scenario(args.scenario)
    sc, _ = apply_overrides(dataclasses.replace(base, sweep=None), parse_overrides(args.set))
    lib = make_world(sc.world.map_id, sc).library
    save_figure(plot_library(lib, width_in=args.width or 3.5), args.output)
    if args.json:
        print(_json({"output": str(args.output), "K": lib.K, "H": lib.H,
                     "hash": lib.content_hash}))
    print(f"wrote {args.output} (K={lib.K}, H={lib.H}, hash {lib.content_hash})",
          file=_out(args))
    return 0


# -- sweep and plan ----------------------------------------------------------------------------
def cmd_sweep(args: argparse.Namespace) -> int:
    from emcsim.experiments.store import StoreError, check_store_path
    from emcsim.experiments.sweep import (
        FIRST_WORKER_S,
        ClusterError,
        SweepError,
        SweepInterrupted,
        check_scheduler,
        run_sweep,
    )

    if args.replications is not None:
        _int_arg(flag(args, "replications", "--replications"), args.replications, 1,
                 MAX_SWEEP_REPLICATIONS)
    wait = FIRST_WORKER_S if args.worker_wait is None else args.worker_wait
    if args.worker_wait is not None:
        if args.scheduler is None:
            raise ConfigError(f"--worker-wait: {args.worker_wait:g} is given without "
                              "--scheduler; allowed: with --scheduler only (local workers "
                              "start at once)")
        if not 0 < args.worker_wait <= 86400:
            raise ConfigError(f"--worker-wait: {args.worker_wait:g} is out of range; allowed: "
                              "seconds in (0, 86400]")
    if args.task_seconds is not None and not 0 < args.task_seconds <= 3600:
        raise ConfigError(f"--task-seconds: {args.task_seconds:g} is out of range; allowed: "
                          "seconds in (0, 3600]")
    try:
        check_store_path(args.store, write=True)
        if args.scheduler is not None:
            check_scheduler(args.scheduler)
    except StoreError as exc:
        raise ConfigError(f"--store: {exc}") from None
    except ClusterError as exc:
        raise ConfigError(f"--scheduler: {show(exc.address)} {exc.detail}") from None
    sc = _scenario(args, seed=True)
    _note(args)
    if args.dry_run:
        from emcsim.experiments.budget import sweep_budget
        from emcsim.experiments.sweep import plan_tasks

        plan_tasks(sc, args.replications)  # the bounds a run would check, first
        try:
            budget = sweep_budget(sc, args.store, args.replications, args.workers)
        except StoreError as exc:
            raise ConfigError(f"--store: {exc}") from None
        if args.json:
            print(_json({"cells": budget.cells, "total": budget.total,
                         "already_stored": budget.stored, "simulate": budget.simulate,
                         "estimate_s": budget.estimate_s,
                         "worlds": [{"world": w.label, "world_s": w.world_s,
                                     "episode_s": w.episode_s} for w in budget.worlds]}))
        else:
            print("\n".join(budget.lines(args.workers)))
        return 0
    try:
        summary = run_sweep(sc, args.store, workers=args.workers, scheduler=args.scheduler,
                            replications=args.replications, progress=not args.quiet,
                            first_worker_s=wait, task_seconds=args.task_seconds)
    except SweepInterrupted:
        raise
    except KeyboardInterrupt as exc:  # before run_sweep took over: the store as it was
        raise SweepInterrupted(*_stored(args.store, sc), signum_of(exc)) from None
    except SweepError as exc:
        print(f"emcsim: sweep stopped: {one_line(str(exc))}; run the same command again to "
              "resume", file=sys.stderr)
        return 1
    except StoreError as exc:  # a directory, read-only, not a store, corrupted, in use
        raise ConfigError(f"--store: {exc}") from None
    except ClusterError as exc:  # unreachable, or a worker that cannot run this emcsim
        raise ConfigError(f"--scheduler: {show(exc.address)} {exc.detail}") from None
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if args.json:
        print(_json({"scenario": sc.name, "scenario_hash": summary.scenario_hash,
                     "store": str(args.store), "cells": summary.cells, "total": summary.total,
                     "already_stored": summary.skipped, "stored": summary.ran,
                     "simulated": summary.simulated, "copied": summary.copied,
                     "episodes_per_s": summary.episodes_per_s, "elapsed_s": summary.elapsed_s,
                     "restarts": summary.restarts}))
        return 0
    restarts = summary.restarts
    copied = f", {summary.copied} copied from MPC-equivalent cells" if summary.copied else ""
    print(f"{summary.cells} cells, {summary.total} episodes: {summary.skipped} already stored, "
          f"{summary.ran} stored now ({summary.simulated} simulated{copied}; "
          f"{summary.episodes_per_s:.1f} simulated/s) into {args.store}; "
          f"{restarts} worker restart{'' if restarts == 1 else 's'} (batches retried)")
    return 0


def _stored(store: str, sc: Scenario) -> tuple[int, None, Path | None]:
    """(episodes of ``sc``'s sweep in the store, None, its path), or (0, None, None) when
    there is no store."""
    from emcsim.experiments.store import ResultStore

    path = Path(store)
    if not path.is_file() or path.stat().st_size == 0:
        return 0, None, None
    try:
        with ResultStore(path, create=False, check=False) as st:
            return st.count(sc.content_hash), None, path
    except (OSError, ValueError):
        return 0, None, path


def _number_list(name: str, text: str | None, parse: Any, allowed: str, one: str,
                 distinct: str, show: Any = str) -> list[Any] | None:
    """``text`` split at commas, each part through ``parse`` (``None``: refused), distinct;
    ``None`` when the option is not given. Every refusal is one line naming ``name``."""
    if text is None:
        return None
    if not text.strip():
        raise ConfigError(f"{name}: {text!r} is empty; allowed: at least one {one}")
    out = []
    for v in (p.strip() for p in text.split(",")):
        x = parse(v)
        if x is None:
            what = "an empty entry" if v == "" else f"{v!r}"
            raise ConfigError(f"{name}: {text!r} has {what}; allowed: {allowed}")
        out.append(x)
    if len(set(out)) != len(out):
        dup = next(v for v in out if out.count(v) > 1)
        raise ConfigError(f"{name}: {text!r} names {show(dup)} twice; allowed: distinct "
                          f"{distinct}")
    return out


def _int_or_none(v: str) -> int | None:
    try:
        return int(v)
    except ValueError:
        return None


def _flow_or_none(v: str) -> float | None:
    try:
        x = float(v)
    except ValueError:
        return None
    return x if math.isfinite(x) and x > 0 else None


def _int_list(name: str, text: str | None) -> list[int] | None:
    """``--servers 5,10``: distinct integers."""
    return _number_list(name, text, _int_or_none, "comma-separated integers, such as 1,2,4",
                        "integer", "integers")


def _float_list(name: str, text: str | None) -> list[float] | None:
    """``--flows 6,30.5``: distinct finite numbers > 0 (the planner checks the range)."""
    return _number_list(name, text, _flow_or_none, "comma-separated numbers > 0, such as 6,30",
                        "number", "numbers", show=lambda x: f"{x:g}")


def _plan_args(args: argparse.Namespace, sc: Scenario) -> dict[str, Any]:
    """``plan``'s options as :func:`emcsim.planning.search.prepare_plan` arguments."""
    from emcsim.planning.spending import Tolerance

    if args.workers < 0:
        raise ConfigError(f"--workers: {args.workers} is negative; allowed: >= 0")
    maps = _int_list(flag(args, "maps", "--maps"), args.maps)
    agents, servers = _int_list("--agents", args.agents), _int_list("--servers", args.servers)
    return dict(max_cost=args.max_cost, max_pof=args.max_pof,
                relative_cost=args.relative_cost, relative_gain=args.relative_gain,
                reference_c=args.reference_c, confidence=args.confidence,
                tolerance=Tolerance.parse(args.tolerance, "--tolerance"),
                pof_tolerance=Tolerance.parse(args.pof_tolerance, "--pof-tolerance"),
                within_tolerance=args.within_tolerance, fleet_metric=args.fleet_metric,
                replications=args.replications, batch=args.batch,
                max_replications=args.max_replications, max_episodes=args.max_episodes,
                maps=maps, agents=agents, n_values=servers, map_rule=args.map_rule,
                flows=_float_list("--flows", args.flows),
                strategy="grid" if args.full_grid else "gallop")
#: The planner's parameters whose ``emcsim plan`` option has another name (every other
#: parameter is the option of the same dest: ``max_pof`` is ``--max-pof``).
_PLAN_RENAMED = {"n_values": "servers", "strategy": "full_grid"}
#: The plan options that are not the planner's parameters (their names are plain words).
_NOT_PLANNER = {"help", "json", "quiet", "store", "workers", "set", "seed", "output",
                "report", "full_grid", "dry_run"}


def _plan_words(args: argparse.Namespace, message: str) -> str:
    """A planner message with its parameter names as the options the user typed
    (``max_pof`` -> ``--max-pof``, ``max_replications`` -> ``--max-episodes`` when that was
    typed), from the parser itself, so options added later are covered. A name is replaced
    where it names the parameter: a whole word that is not part of a dotted field
    (``network.n_servers``), and for one-word names only before ``:``, `` =``, `` >``, ``,``
    or the end."""
    import re

    sub = getattr(args, "parser", None)  # the plan sub-command's parser (emcsim.cli)
    if sub is None:
        return message
    longs = {a.dest: next((o for o in a.option_strings if o.startswith("--")), None)
             for a in sub._actions if a.option_strings}
    names = {n: longs.get(_PLAN_RENAMED.get(n, n)) for n in
             [*longs, *_PLAN_RENAMED]}
    names = {n: o for n, o in names.items() if o and n not in _NOT_PLANNER}

    def option(m: re.Match[str]) -> str:
        dest = _PLAN_RENAMED.get(m[1], m[1])
        return flag(args, dest, names[m[1]])

    multi = sorted((n for n in names if "_" in n), key=len, reverse=True)
    single = sorted(n for n in names if "_" not in n)
    text = re.sub(r"(?<![\w.-])(" + "|".join(multi) + r")(?![\w.])", option, message)
    return re.sub(r"(?<![\w.-])(" + "|".join(single) + r")(?=:| =| >|,|$)", option, text)


def cmd_plan(args: argparse.Namespace) -> int:
    import shlex

    from emcsim.atomic import atomic_path
    from emcsim.experiments.sweep import SweepInterrupted
    from emcsim.planning import search
    from emcsim.planning.evaluators import MeteredEvaluator, StoreEvaluator
    from emcsim.planning.report import plan_report
    from emcsim.plots.mapview import save_figure
    from emcsim.plots.plan import plan_heatmap

    sc = _scenario(args, seed=True)
    try:
        spec = search.prepare_plan(sc, **_plan_args(args, sc))
    except ValueError as exc:  # bad thresholds, named as the options were typed
        raise ConfigError(_plan_words(args, str(exc))) from None
    if args.dry_run:
        from emcsim.planning.budget import plan_budget

        _note(args)
        budget = plan_budget(spec, args.workers)
        if args.json:
            print(_json(budget.as_json()))
        else:
            print("\n".join(budget.lines(args.workers)))
        return 0
    rounds = [0]
    bar = _meter(args, f"plan {sc.name}")
    inner = StoreEvaluator(args.store, args.workers) if args.store else search.LocalEvaluator()
    ev = MeteredEvaluator(inner, bar, per_request=args.store is None)

    def on_round(reqs: list) -> None:
        if rounds[0] == 0:
            _note(args)
        rounds[0] += 1
        cells = {(r.scenario.world.map_id, r.scenario.network.n_servers,
                  r.scenario.network.load_lambda, r.scenario.network.load_mu,
                  r.scenario.network.agents, r.scenario.traffic.flow_per_min)
                 for r in reqs if r.controller == "empc"}
        bar.describe(f"plan {sc.name}: round {rounds[0]}",
                     postfix=f"{len(cells)} cells, up to "
                             f"{max(r.replications for r in reqs)} replications")

    try:
        plan = search.run_plan(spec, evaluate=ev, on_round=on_round)
    except ValueError as exc:  # a file that is not a result store; an unachievable SLA
        bar.abort()
        raise ConfigError(_plan_words(args, str(exc))) from None
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: say what the store keeps
        bar.abort()
        if not isinstance(inner, StoreEvaluator):
            raise
        with signals_ignored():
            inner.close(terminate=True)
            stored = inner.stored()
        where = inner.store if inner.store.exists() else None
        raise SweepInterrupted(stored, None, where, signum_of(exc), what="plan") from None
    except BaseException:
        bar.abort()
        raise
    finally:
        if isinstance(inner, StoreEvaluator):
            inner.close()
    bar.finish()
    _note(args)  # when no round ran (every answer came from the reference alone)
    if args.json:
        print(_json(plan.as_json()))
    else:
        print(plan.table())
    out = _out(args)
    if args.output is not None:
        save_figure(plan_heatmap(plan, width_in=args.width), args.output)
        print(f"wrote {args.output}", file=out)
    if args.report is not None:
        fig = None
        if args.output is not None:  # the figure as the report's Markdown links it
            fig = os.path.relpath(args.output.resolve(), args.report.resolve().parent)
        command = "emcsim " + shlex.join(sys.argv[1:] if args.argv is None else args.argv)
        args.report.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(args.report) as tmp:
            tmp.write_text(plan_report(plan, figure=fig, command=command))
        print(f"wrote {args.report}", file=out)
    return 0


# -- stores: export and plot -----------------------------------------------------------------------
def _existing_store(args: argparse.Namespace) -> Path:
    """The store of export and plot (``STORE`` or ``--store``): an existing file."""
    path, name = args.store, flag(args, "store", "STORE")
    if not path.exists():
        raise ConfigError(f"{name}: {str(path)!r} does not exist")
    if path.is_dir():
        raise ConfigError(f"{name}: {str(path)!r} is a directory; allowed: a result store "
                          "file")
    return path


def _sweep_hash(args: argparse.Namespace, store: Path) -> str | None:
    """``--sweep NAME|HASH`` resolved in the store (None when not given)."""
    from emcsim.experiments.results import resolve_sweep

    if args.sweep is None:
        return None
    name = flag(args, "sweep", "--sweep")
    try:
        h, note = resolve_sweep(store, args.sweep)
    except FileNotFoundError as exc:
        raise ConfigError(f"{flag(args, 'store', 'STORE')}: {exc}") from None
    except ValueError as exc:  # not a store; no such sweep
        raise ConfigError(f"{name}: {exc}") from None
    if note:
        print(f"emcsim: note: {name}: {one_line(note)}", file=sys.stderr)
    return h


def cmd_export(args: argparse.Namespace) -> int:
    from emcsim.experiments.results import EXPORT_FORMATS, export_results, load_results

    suffix = args.output.suffix.lstrip(".").lower()
    fmt = args.format or EXPORT_FORMATS.get(suffix)
    if fmt is None:
        raise ConfigError(f"-o/--output: {str(args.output)!r} has the suffix {suffix!r}, which "
                          "names no format; allowed: .csv, .parquet, .nc (or --format)")
    if fmt == "netcdf" and args.level != "episode":
        raise ConfigError(f"--level: {args.level!r} with NetCDF; allowed: 'episode' (a grid of "
                          "episodes: cars vary in number from one to the next), or a .csv or "
                          ".parquet file for the cars")
    store = _existing_store(args)
    h = _sweep_hash(args, store)
    try:
        export_results(store, fmt, args.output, h, level=args.level)
    except ValueError as exc:
        raise ConfigError(f"--sweep: {exc}" if fmt == "netcdf" and "sweeps" in str(exc)
                          else str(exc)) from None
    if args.json and fmt == "netcdf":
        ds = load_results(store, h, as_="xarray")
        print(_json({"output": str(args.output), "format": fmt, "sweep": ds.attrs["sweep_hash"],
                     "dims": {k: int(v) for k, v in ds.sizes.items()},
                     "variables": list(ds.data_vars)}))
    elif args.json:
        df = load_results(store, h, level=args.level)
        print(_json({"output": str(args.output), "format": fmt, "sweep": h,
                     "rows": len(df), "columns": list(df.columns)}))
    print(f"wrote {args.output}", file=_out(args))
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from emcsim.plots.mapview import save_figure

    custom = {"--x": args.x, "--y": args.y, "--z": args.z, "--hue": args.hue,
              "--controller": args.controller, "--paired": args.paired or None,
              "--heatmap": args.heatmap or None, "--all-episodes": args.all_episodes or None}
    given = [k for k, v in custom.items() if v is not None]
    if args.figure is not None and given:
        raise ConfigError(f"{given[0]}: given with --figure; allowed: --figure alone (a paper "
                          "figure), or --x and --y (any metric against any axis)")
    if args.width is not None and not 1.0 <= args.width <= 20.0:
        raise ConfigError(f"--width: {args.width:g} is out of range; allowed: 1 to 20 (inches)")
    if args.figure is None:
        return _plot_metric(args)
    from emcsim.plots.paper import figure_from_store

    store = _existing_store(args)
    h = _sweep_hash(args, store)
    try:
        fig, h = figure_from_store(store, args.figure, h, width_in=args.width)
    except ValueError as exc:  # not a store, no such sweep, no episodes, missing columns
        raise ConfigError(str(exc)) from None
    save_figure(fig, args.output)
    if args.json:
        print(_json({"output": str(args.output), "figure": args.figure, "sweep": h}))
    print(f"wrote {args.output} (figure {args.figure}, sweep {h})", file=_out(args))
    return 0


def _plot_metric(args: argparse.Namespace) -> int:
    """``plot --x --y [--hue] [--controller] [--ci] [--paired]`` or ``--heatmap --z``."""
    from emcsim.experiments.results import load_results
    from emcsim.experiments.store import ResultStore
    from emcsim.plots.mapview import save_figure
    from emcsim.plots.metric import metric_heatmap, metric_plot, metric_table

    if args.x is None or args.y is None:
        missing = "--x" if args.x is None else "--y"
        raise ConfigError(f"{missing}: missing; allowed: --figure NAME (a paper figure), or "
                          "--x COLUMN and --y METRIC (and --z METRIC with --heatmap)")
    if args.heatmap and args.z is None:
        raise ConfigError("--z: missing with --heatmap; allowed: the metric to colour, e.g. "
                          "--z cost_to_go")
    if args.z is not None and not args.heatmap:
        raise ConfigError("--z: given without --heatmap; allowed: --heatmap --z METRIC")
    if args.heatmap and args.hue is not None:
        raise ConfigError("--hue: given with --heatmap; allowed: --x, --y and --z")
    if not 0.0 <= args.ci < 1.0:
        raise ConfigError(f"--ci: {args.ci:g} is out of range; allowed: 0 (no intervals) or a "
                          "level in (0, 1)")
    if args.paired and args.controller not in (None, "both"):
        raise ConfigError(f"--controller: {args.controller!r} with --paired; allowed: both "
                          "(the pairs are E-MPC - MPC)")
    store = _existing_store(args)
    h = _sweep_hash(args, store)
    if h is None:
        with ResultStore(store, create=False) as st:
            runs = {r["scenario_hash"]: r["name"] for r in st.runs()}
        if len(runs) != 1:
            have = ", ".join(f"{n} ({k})" for k, n in runs.items()) or "none"
            raise ConfigError(f"--sweep: the store holds {len(runs)} sweeps and a plot draws "
                              f"one; allowed: one of {have}")
        h = next(iter(runs))
    df = load_results(store, h)
    if df.empty:
        raise ConfigError(f"--sweep: {h} has no stored episodes")
    ctrl = None if args.controller in (None, "both") else args.controller
    width = args.width or 3.5
    try:
        if args.heatmap:
            fig = metric_heatmap(df, args.x, args.y, args.z, controller=ctrl or "empc",
                                 confidence=args.ci, paired=args.paired,
                                 all_episodes=args.all_episodes, width_in=width)
            table = None
        else:
            fig = metric_plot(df, args.x, args.y, hue=args.hue, controller=ctrl,
                              confidence=args.ci, paired=args.paired,
                              all_episodes=args.all_episodes, width_in=width)
            table = metric_table(df, args.x, args.y, hue=args.hue, controller=ctrl,
                                 confidence=args.ci or 0.95, paired=args.paired,
                                 all_episodes=args.all_episodes)
    except ValueError as exc:  # a column the sweep does not have; one controller only
        raise ConfigError(str(exc)) from None
    save_figure(fig, args.output)
    if args.json:
        rows = None if table is None else [
            {k: (list(v) if isinstance(v, tuple) else v) for k, v in r.items()}
            for r in table.to_dict("records")]
        print(_json({"output": str(args.output), "sweep": h, "x": args.x, "y": args.y,
                     "z": args.z, "hue": args.hue, "paired": args.paired, "rows": rows}))
    what = f"{args.z} over {args.x} x {args.y}" if args.heatmap else f"{args.y} against {args.x}"
    print(f"wrote {args.output} ({what}, sweep {h})", file=_out(args))
    return 0


# -- bench and study ------------------------------------------------------------------------------
def cmd_bench(args: argparse.Namespace) -> int:
    from emcsim.bench import run_bench

    if args.sweep:
        from emcsim.bench_sweep import run_sweep_bench

        res = run_sweep_bench(quick=args.quick)
    else:
        res = run_bench(quick=args.quick)
    print(_json(res) if args.json else res["_table"])
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    from emcsim.experiments.paired import (
        paired_episodes,
        paired_json,
        paired_table,
        run_paired,
    )
    from emcsim.experiments.study import study_figure, study_scenario
    from emcsim.plots.mapview import save_figure

    reps_flag = flag(args, "replications", "--replications")
    if args.replications < 2:
        raise ConfigError(f"{reps_flag}: {args.replications} is out of range; allowed: >= 2")
    _int_arg(reps_flag, args.replications, 2, MAX_EPISODES)
    caps = tuple(_int_list("--capacities", args.capacities) or ())
    if any(not 0 <= c <= 100000 for c in caps):
        raise ConfigError(f"--capacities: {args.capacities!r} has a value outside [0, 100000]; "
                          "allowed: non-negative integers up to 100000 (as "
                          "network.capacities)")
    if args.map < 0:
        raise ConfigError(f"--map: {args.map} is negative; allowed: >= 0")
    _int_arg("--map", args.map, 0, 2**31 - 1)
    sc = study_scenario(args.map, caps)
    if args.set:
        sc = _scenario(args, base=sc)
        _note(args)
    seed = sc.seed if args.seed is None else args.seed
    if seed < 0:
        raise ConfigError(f"--seed: {seed} is negative; allowed: >= 0")
    _seeds("--seed", seed, args.replications)
    seeds = range(seed, seed + args.replications)
    _first_world(sc)
    with _meter(args, f"study map {args.map}", paired_episodes(sc, seeds)) as bar:
        cells = run_paired(sc, seeds, progress=bar.update_to, workers=args.workers)
    save_figure(study_figure(cells, width_in=args.width or 3.5), args.output)
    if args.json:
        print(_json({**paired_json(sc, cells), "output": str(args.output)}))
    else:
        print(paired_table(cells))
    print(f"wrote {args.output}", file=_out(args))
    return 0


# -- schema and config --------------------------------------------------------------------------
def _write_or_print(args: argparse.Namespace, text: str) -> None:
    """``text`` to ``-o`` (atomically; a "wrote" line on stderr) or to stdout."""
    if args.output is None:
        print(text, end="")
        return
    from emcsim.atomic import atomic_path

    args.output.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.output) as tmp:
        tmp.write_text(text)
    print(f"wrote {args.output}", file=sys.stderr)


def cmd_schema(args: argparse.Namespace) -> int:
    from emcsim.schema import schema_text

    _write_or_print(args, schema_text())
    return 0


def cmd_config(args: argparse.Namespace) -> int:
    sc = _scenario(args, seed=True)
    _note(args)
    d = sc.to_dict()
    here = args.scenario.resolve().parent  # paths as a scenario file beside this one has them
    if sc.world.source:
        d["world"]["source"] = os.path.relpath(sc.world.source, here)
    if sc.network.latency_profile:
        d["network"]["latency_profile"] = os.path.relpath(sc.network.latency_profile, here)
    if args.json:
        _write_or_print(args, _json(d) + "\n")
    else:
        from emcsim.validation import dict_to_toml

        _write_or_print(args, dict_to_toml(d))
    return 0


# -- warmup ------------------------------------------------------------------------------------
def cmd_warmup(args: argparse.Namespace) -> int:
    from emcsim._numba_cache import cache_folder, kernels_cached
    from emcsim.warmup import warm_kernels

    was = kernels_cached()
    with _meter(args, "warmup: one short episode per code path", None) as bar:
        steps = warm_kernels(progress=bar.update_to)
    total = sum(st.seconds for st in steps)
    folder = str(cache_folder())
    if args.json:
        print(_json({"cache": folder, "was_cached": was, "seconds": total,
                     "steps": [{"what": st.what, "seconds": st.seconds} for st in steps]}))
        return 0
    for st in steps:
        print(f"{st.seconds:7.2f} s  {st.what}")
    print(f"kernels {'loaded' if was else 'compiled'} in {total:.1f} s; cached in {folder}")
    return 0
