"""``emcsim sweep`` and ``emcsim plan``: a grid of episodes into a store, and the fewest
servers meeting an SLA (the argument handling they share with the other commands is in
:mod:`emcsim.commands`)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from emcsim.commands import (
    _float_list,
    _int_arg,
    _int_list,
    _json,
    _meter,
    _note,
    _out,
    _scenario,
    flag,
    one_line,
)
from emcsim.config import MAX_SWEEP_REPLICATIONS, ConfigError, Scenario
from emcsim.endings import interrupt_of, signals_ignored, signum_of
from emcsim.validation import show

__all__ = ["cmd_plan", "cmd_sweep"]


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

    sc = _scenario(args, seed=True)  # bad --set input told before the planner's imports
    from emcsim.atomic import atomic_path
    from emcsim.experiments.sweep import SweepInterrupted
    from emcsim.planning import search
    from emcsim.planning.evaluators import MeteredEvaluator, StoreEvaluator
    from emcsim.planning.report import plan_report
    from emcsim.plots.mapview import save_figure
    from emcsim.plots.plan import plan_heatmap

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
    except BaseException as caught:  # Ctrl-C or SIGTERM (emcsim.endings): say what is kept
        bar.abort()
        exc = interrupt_of(caught)
        if exc is None or not isinstance(inner, StoreEvaluator):
            raise
        with signals_ignored():
            inner.close(terminate=True)
            stored = inner.stored()
        where = inner.store if inner.store.exists() else None
        raise SweepInterrupted(stored, None, where, signum_of(exc), what="plan") from None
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
