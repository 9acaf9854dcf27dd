"""The sub-commands of ``emcsim`` (the parser and the grammar are in :mod:`emcsim.cli`).

Each ``cmd_*`` takes the parsed arguments, checks them (a :class:`ConfigError` naming the
option as it was typed, before any work), prints the one note about ``--set`` replacing a
sweep axis, does the work with progress on stderr (:mod:`emcsim.progress`; ``--quiet``
turns it off), and prints its result on stdout: a table, or one JSON document with
``--json`` (the "wrote" lines then go to stderr, so stdout stays parseable). ``sweep`` and
``plan`` are in :mod:`emcsim.commands_sweep`, ``export`` and ``plot`` in
:mod:`emcsim.commands_results`, ``map`` and ``animate`` in :mod:`emcsim.commands_views`; the
argument handling they share is here.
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

from emcsim.config import MAX_SEED, ConfigError, Scenario, load_scenario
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
    from emcsim.endings import exit_code, interrupt_of, signal_name
    from emcsim.experiments.store import StoreError

    try:
        return int(main(argv) or 0)
    except (ConfigError, StoreError) as exc:
        print(f"{name}: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except BaseException as caught:  # Ctrl-C or SIGTERM (emcsim.endings), or an error
        exc = interrupt_of(caught)
        if exc is None:
            raise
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
    # the runners (scipy.stats, the engine) imported once the arguments are checked: bad
    # input is told in a fraction of a second
    from emcsim.experiments.paired import paired_episodes, paired_json, paired_table, run_paired
    from emcsim.experiments.report import run_report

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
def cmd_library(args: argparse.Namespace) -> int:
    # --set named as typed, its paths confined as every command's (to the scenario file's
    # folder, else the working directory), before the plotting imports
    sc = _scenario(args, base=None if args.scenario is not None else Scenario())
    sc = dataclasses.replace(sc, sweep=None)
    from emcsim.plots.library import plot_library
    from emcsim.plots.mapview import save_figure
    from emcsim.world.world import make_world

    lib = make_world(sc.world.map_id, sc).library
    save_figure(plot_library(lib, width_in=args.width or 3.5), args.output)
    if args.json:
        print(_json({"output": str(args.output), "K": lib.K, "H": lib.H,
                     "hash": lib.content_hash}))
    print(f"wrote {args.output} (K={lib.K}, H={lib.H}, hash {lib.content_hash})",
          file=_out(args))
    return 0


# -- comma lists of the plan's and the study's options -----------------------------------------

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
    from emcsim.experiments.study import study_scenario

    sc = study_scenario(args.map, caps)
    if args.set:
        sc = _scenario(args, base=sc)
        _note(args)
    seed = sc.seed if args.seed is None else args.seed
    if seed < 0:
        raise ConfigError(f"--seed: {seed} is negative; allowed: >= 0")
    _seeds("--seed", seed, args.replications)
    seeds = range(seed, seed + args.replications)
    from emcsim.experiments.paired import paired_episodes, paired_json, paired_table, run_paired
    from emcsim.plots.mapview import save_figure
    from emcsim.plots.study import study_figure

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
