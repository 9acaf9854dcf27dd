"""``emcsim map`` and ``emcsim animate``: a scenario's world, servers and episodes drawn (the
argument handling they share with the other commands is in :mod:`emcsim.commands`)."""

from __future__ import annotations

import argparse

from emcsim.commands import _int_arg, _json, _meter, _note, _out, _pick_cell, _scenario
from emcsim.config import MAX_SEED, ConfigError, Scenario

__all__ = ["cmd_animate", "cmd_map"]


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
    if args.every < 1:
        raise ConfigError(f"--every: {args.every} is out of range; allowed: >= 1")
    k, ov, sc, n_cells = _pick_cell(args, _scenario(args))
    seed = sc.seed if args.seed is None else args.seed
    if seed < 0:
        raise ConfigError(f"--seed: {seed} is negative; allowed: >= 0")
    _int_arg("--seed", seed, 0, MAX_SEED)
    from emcsim.plots.animate import (
        animate_episode,
        fleet_layout,
        save_animation,
        scenario_title,
    )
    from emcsim.sim.episode import run_episode
    from emcsim.world.world import world_for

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
