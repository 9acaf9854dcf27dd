"""``emcsim export`` and ``emcsim plot``: what a store holds, as files and figures (the
argument handling they share with the other commands is in :mod:`emcsim.commands`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from emcsim.commands import _json, _out, flag, one_line
from emcsim.config import ConfigError

__all__ = ["cmd_export", "cmd_plot"]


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
    store = _existing_store(args)  # before the plotting imports: a missing store is told at once
    h = _sweep_hash(args, store)
    from emcsim.plots.mapview import save_figure
    from emcsim.plots.paper import figure_from_store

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
    from emcsim.experiments.results import load_results
    from emcsim.experiments.store import ResultStore
    from emcsim.plots.mapview import save_figure
    from emcsim.plots.metric import metric_heatmap, metric_plot, metric_table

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
