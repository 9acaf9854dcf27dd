"""The figures of the paper's evaluation (section V), from result stores.

:data:`FIGURES` maps each figure name (``"5a"`` ... ``"5f"``, ``"6"``, ``"7"``, ``"8"``) to
the scenario file in ``scenarios/`` whose sweep feeds it (``None`` for Fig. 8, whose sweep
:func:`random_maps_scenario` builds), its builder and the varied axis.
:func:`build_figure` draws a figure from a :func:`emcsim.load_results` frame;
:func:`figure_from_store` picks the figure's sweep in a store (by scenario name, or an
explicit hash) and draws it; ``emcsim plot`` is its command line. The builders live in
:mod:`emcsim.plots.paper_bars` (Fig. 5, Fig. 8) and :mod:`emcsim.plots.paper_heatmaps`
(Fig. 6, Fig. 7) and are re-exported here. :func:`fig4_map_views` is the exception that
runs episodes itself: it draws the traces of MPC and E-MPC on one map and seed; and
:func:`fig8_map_ids`, which chooses Fig. 8's maps, runs standard MPC to screen them
(:func:`screen_map_id` an id, :func:`select_map_ids` the first that qualify, in id order,
from screenings done anywhere).
"""

from __future__ import annotations

import dataclasses
import itertools
import os
from collections import Counter
from collections.abc import Callable, Iterable
from functools import lru_cache
from pathlib import Path
from typing import Any

import pandas as pd
from matplotlib.figure import Figure

from emcsim.config import Scenario, WorldConfig
from emcsim.plots.paper_bars import (
    SKIP_UNSOLVABLE,
    MapSelection,
    bar_table,
    fig5_bars,
    fig8_random_maps,
    mpc_never_valid,
    paired_reduction,
)
from emcsim.plots.paper_heatmaps import fig6_heatmap, fig7_heatmaps, sojourn_time, sort_loads
from emcsim.plots.style import PAGE_IN, new_figure, styled
from emcsim.suggest import did_you_mean

__all__ = ["FIGURES", "NEEDS", "RANDOM_MAPS_NAME", "RANDOM_MAP_OPTIONS", "SKIP_UNSOLVABLE",
           "TITLES",
           "MapSelection", "bar_table", "build_figure", "fig4_map_views", "fig5_bars",
           "fig6_heatmap", "fig7_heatmaps", "fig8_map_ids", "fig8_random_maps",
           "figure_from_store", "figure_scenario_name", "figure_source", "mpc_never_valid",
           "paired_reduction", "random_maps_scenario", "screen_map_id", "select_map_ids",
           "select_sweep", "sojourn_time", "solvable_map_ids", "sort_loads"]

#: Figure name -> (scenario file in ``scenarios/`` or None, builder, varied axis or None).
FIGURES: dict[str, tuple[str | None, Callable[..., Figure], str | None]] = {
    "5a": ("compute_capacity.toml", fig5_bars, "network.capacities"),
    "5b": ("latency.toml", fig5_bars, "network.latency"),
    "5c": ("density.toml", fig5_bars, "network.n_servers"),
    "5d": ("availability.toml", fig5_bars, "network.availability"),
    "5e": ("sensing_icy.toml", fig5_bars, "world.map_id"),
    "5f": ("sensing_mud.toml", fig5_bars, "world.map_id"),
    "6": ("histories.toml", fig6_heatmap, None),
    "7": ("multi_agent.toml", fig7_heatmaps, None),
    "8": (None, fig8_random_maps, None),
}

#: Figure titles, after the paper's captions.
TITLES = {
    "5a": "Fig. 5a: increased computational capacity (scenario 1)",
    "5b": "Fig. 5b: E2E latency (scenario 2a)",
    "5c": "Fig. 5c: density of edge servers (scenario 2b)",
    "5d": "Fig. 5d: availability of edge servers (scenario 2c)",
    "5e": "Fig. 5e: localized sensing, icy roads (scenario 3)",
    "5f": "Fig. 5f: localized sensing, mud areas (scenario 3)",
    "6": "Fig. 6: localized observation histories (scenario 4, map 160)",
    "7": "Fig. 7: multi-agent server load (scenario 5, map 160)",
    "8": "Fig. 8: random maps, scenarios 1 and 2a",
}

#: Name of the Fig. 8 sweep (:func:`random_maps_scenario`).
RANDOM_MAPS_NAME = "random_maps"

#: The scenario options of Fig. 8 as ``(n_servers, latency, capacities)``: scenario 1's
#: one ideal server with c = 0 ... 100, and scenario 2a's 20 servers with c drawn from
#: {5, 10, 20, 40} under latency settings 1 ... 4 (10 options; the paper speaks of 18).
RANDOM_MAP_OPTIONS: tuple[tuple[int, int, tuple[int, ...]], ...] = (
    *((1, 0, (c,)) for c in (0, 10, 20, 40, 80, 100)),
    *((20, d, (5, 10, 20, 40)) for d in (1, 2, 3, 4)),
)


#: What each figure's sweep varies (besides the map), for the message that says which
#: scenario makes it.
NEEDS = {"5a": "network.capacities", "5b": "network.latency", "5c": "network.n_servers",
         "5d": "network.availability", "5e": "the map, with sensing.kind = 'icy'",
         "5f": "the map, with sensing.kind = 'mud'", "6": "prior.beta and prior.omega",
         "7": "network.n_servers and the load (network.load_lambda, network.load_mu)",
         "8": "random maps and the options of scenarios 1 and 2a"}


def figure_source(name: str) -> str:
    """What makes figure ``name``'s sweep, as a message says it: ``figure 5c needs a sweep
    over network.n_servers: emcsim sweep scenarios/density.toml --store STORE``."""
    file = FIGURES[name][0]
    how = (f"emcsim sweep scenarios/{file} --store STORE" if file is not None else
           "python analysis/reproduce_paper.py --figures 8 --store STORE (it builds the "
           "random-maps sweep, emcsim.plots.paper.random_maps_scenario)")
    return f"figure {name} needs a sweep over {NEEDS[name]}: {how}"


def figure_scenario_name(name: str) -> str:
    """The scenario name (in the store's ``runs`` table) of a figure's sweep."""
    if name not in FIGURES:
        raise ValueError(f"figure: {name!r} is unknown{did_you_mean(str(name), FIGURES) or ';'} "
                         "allowed: " + ", ".join(FIGURES))
    file = FIGURES[name][0]
    return RANDOM_MAPS_NAME if file is None else Path(file).stem


def build_figure(name: str, df: pd.DataFrame, selection: MapSelection | None = None, *,
                 width_in: float | None = None, n_values: list[int] | None = None
                 ) -> Figure:
    """Draw figure ``name`` of :data:`FIGURES` from the episodes of its sweep.

    ``selection``: Fig. 8 only, the :func:`fig8_map_ids` choice of its maps (stated on
    the figure). ``width_in``: the figure's width (default: each figure's own, a column or
    a page). ``n_values``: Fig. 7 only, the sweep's N axis (a row never run is drawn as
    such).
    """
    if name not in FIGURES:
        raise ValueError(f"figure: {name!r} is unknown{did_you_mean(str(name), FIGURES) or ';'} "
                         "allowed: " + ", ".join(FIGURES))
    _, builder, axis = FIGURES[name]
    if selection is not None and builder is not fig8_random_maps:
        raise ValueError(f"figure {name}: a map selection applies to Fig. 8 only")
    kw: dict[str, Any] = {} if width_in is None else {"width_in": width_in}
    if n_values is not None and builder is fig7_heatmaps:
        kw["n_values"] = n_values
    try:
        if axis is not None:
            return builder(df, axis, TITLES[name], **kw)
        if selection is not None:
            return builder(df, title=TITLES[name], selection=selection, **kw)
        return builder(df, title=TITLES[name], **kw)
    except ValueError as exc:
        if "lacks column" not in str(exc):
            raise
        varies = [c for c in df.columns if "." in c and c != "world.map_id"
                  and not c.startswith("fleet.")]
        raise ValueError(f"{figure_source(name)} ({exc}; the sweep drawn varies "
                         f"{', '.join(varies) or 'only the map'})") from None


def select_sweep(store_path: str | os.PathLike[str], name: str) -> str:
    """The hash of figure ``name``'s sweep in a store.

    The sweep whose scenario name is the figure's (:func:`figure_scenario_name`), the most
    recently created one when there are several (e.g. a smoke run with ``--set`` and a
    real run); the only sweep of a store that holds one.

    Raises
    ------
    ValueError
        The store is missing or not a store, or holds no matching sweep.
    """
    from emcsim.experiments.store import ResultStore

    want = figure_scenario_name(name)
    try:
        with ResultStore(store_path, create=False) as store:
            runs = store.runs()
    except FileNotFoundError as exc:
        raise ValueError(str(exc)) from None
    matching = [r for r in runs if r["name"] == want]
    if not matching and len({r["scenario_hash"] for r in runs}) == 1:
        matching = runs
    if not matching:
        have = ", ".join(f"{r['name']} ({r['scenario_hash']})" for r in runs) or "none"
        raise ValueError(f"{store_path}: no sweep of scenario {want!r}; {figure_source(name)}"
                         f" (stored sweeps: {have}; or pick one with --sweep)")
    return max(matching, key=lambda r: r["created"])["scenario_hash"]


def figure_from_store(store_path: str | os.PathLike[str], name: str,
                      scenario_hash: str | None = None,
                      replications: int | None = None,
                      width_in: float | None = None) -> tuple[Figure, str]:
    """Draw figure ``name`` from a store; return the figure and the sweep hash used.

    Parameters
    ----------
    store_path : path
        An emcsim result store.
    name : str
        A key of :data:`FIGURES`.
    scenario_hash : str, optional
        The sweep to draw (default: :func:`select_sweep`).
    replications : int, optional
        Use only replications ``0 .. replications - 1`` (default: all stored).

    Raises
    ------
    ValueError
        Unknown figure, not a store, no such sweep, or no episodes.
    """
    from emcsim.experiments.results import load_results

    if name not in FIGURES:
        raise ValueError(f"figure: {name!r} is unknown{did_you_mean(str(name), FIGURES) or ';'} "
                         "allowed: " + ", ".join(FIGURES))
    h = scenario_hash or select_sweep(store_path, name)
    try:
        df = load_results(store_path, h)
    except FileNotFoundError as exc:
        raise ValueError(str(exc)) from None
    if replications is not None and not df.empty:
        df = df[df["replication"] < replications]
    if df.empty:
        raise ValueError(f"{store_path}: sweep {h} has no stored episodes")
    return build_figure(name, df, width_in=width_in, n_values=_axis_values(
        store_path, h, "network.n_servers") if name == "7" else None), h


def _axis_values(store_path: str | os.PathLike[str], h: str, key: str) -> list[int] | None:
    """The values of a sweep's axis ``key``, from its stored scenario (None without)."""
    import tomllib

    from emcsim.experiments.store import ResultStore

    with ResultStore(store_path, create=False) as store:
        texts = [r["scenario_toml"] for r in store.runs() if r["scenario_hash"] == h]
    if not texts:
        return None
    sweep = tomllib.loads(texts[-1]).get("sweep", {})
    for k, values in sweep.get("axes", {}).items():
        fields = [f.strip() for f in k.split(",")]
        if key in fields:
            i = fields.index(key)
            return [int(v[i] if len(fields) > 1 else v) for v in values]
    return None


def _clearance(scenario: Scenario) -> float:
    """The clearance the world judges connectivity at (car radius or planner inflation)."""
    return max(scenario.vehicle.radius, scenario.reference.inflation)


@lru_cache(maxsize=4096)
def _solvable_world(world: WorldConfig, clearance: float) -> bool:
    from emcsim.world.maps import generate_map

    return generate_map(world, clearance=clearance).solvable


def _solvable(scenario: Scenario, map_id: int) -> bool:
    """Whether map ``map_id`` needs no obstacle removal (answers cached per world config)."""
    return _solvable_world(dataclasses.replace(scenario.world, map_id=map_id),
                           _clearance(scenario))


def solvable_map_ids(n: int, scenario: Scenario | None = None, start: int = 0) -> list[int]:
    """The first ``n`` map ids from ``start`` up whose map is solvable.

    Solvable as :attr:`emcsim.world.maps.Map.solvable` with the world's clearance (the
    larger of the car radius and the planner's inflation), under ``scenario``'s world
    parameters (the defaults otherwise). The paper draws 40 maps from 100 seeds; with
    the default world, 71 of the ids 0 ... 99 are solvable. Fig. 8 uses
    :func:`fig8_map_ids`, which also asks standard MPC to complete an episode.
    """
    sc = scenario or Scenario()
    out: list[int] = []
    i = start
    while len(out) < n:
        if _solvable(sc, i):
            out.append(i)
        i += 1
        if i - start > 100 * max(n, 1):
            raise ValueError(f"fewer than {n} solvable maps among ids {start}..{i - 1}")
    return out


def _mpc_valid(scenario: Scenario, seed: int) -> bool:
    from emcsim.sim.episode import run_episode

    return run_episode(scenario, seed, controller="mpc").valid


def fig8_map_ids(n: int, scenario: Scenario | None = None, replications: int = 10,
                 start: int = 0, *,
                 mpc_valid: Callable[[Scenario, int], bool] = _mpc_valid,
                 max_ids: int | None = None) -> MapSelection:
    """The maps of Fig. 8: the first ``n`` ids from ``start`` up that are solvable and on
    which standard MPC completes at least one of the ``replications`` Fig. 8 runs.

    Id ``i`` qualifies when its map is solvable (:func:`solvable_map_ids`' test) and
    ``mpc_valid(cell, scenario.seed + r)`` holds for some ``r < replications``, with
    ``cell`` the base scenario at ``world.map_id = i`` (its sweep table dropped). These are
    the seeds the sweep gives replication ``r`` (:func:`emcsim.experiments.sweep.plan_tasks`),
    and standard MPC reads neither the network nor the prior section, so a screened episode
    is the very MPC record the Fig. 8 sweep stores for that map and seed (every option of
    :func:`random_maps_scenario` shares it). Replications of a map stop at its first valid
    episode.

    Each id is screened by :func:`screen_map_id` and the ids are taken in order by
    :func:`select_map_ids`; ``analysis/reproduce_paper.py`` screens ids on worker
    processes with the same two functions, and chooses the same maps.

    Parameters
    ----------
    n : int
        Maps to choose.
    scenario : Scenario, optional
        The base scenario (world, vehicle, reference, library, MPC settings and seed;
        the defaults otherwise).
    replications : int
        ``R``, the replications Fig. 8 runs.
    start : int
        The first id considered.
    mpc_valid : callable, optional
        ``(scenario, seed) -> bool``: whether the standard-MPC episode is valid (reached
        the destination without collision); default :func:`emcsim.sim.episode.run_episode`.
    max_ids : int, optional
        Ids to try before giving up (default ``100 n``).

    Returns
    -------
    MapSelection
        The chosen ids and every skipped id below the last one, with its reason
        (:data:`SKIP_UNSOLVABLE` or :func:`mpc_never_valid`).

    Raises
    ------
    ValueError
        Fewer than ``n`` ids qualify among the ``max_ids`` tried, or bad arguments.
    """
    sc = _screened_base(scenario)
    reasons = (screen_map_id(sc, i, replications, mpc_valid) for i in itertools.count(start))
    return select_map_ids(n, reasons, sc, replications, start, max_ids=max_ids)


def _screened_base(scenario: Scenario | None) -> Scenario:
    sc = scenario or Scenario()
    return dataclasses.replace(sc, sweep=None) if sc.sweep is not None else sc


def screen_map_id(scenario: Scenario, map_id: int, replications: int,
                  mpc_valid: Callable[[Scenario, int], bool] = _mpc_valid) -> str | None:
    """Why Fig. 8 skips map ``map_id`` (:data:`SKIP_UNSOLVABLE` or :func:`mpc_never_valid`),
    or None when it qualifies (the rule of :func:`fig8_map_ids`).

    ``scenario`` is the base scenario (its sweep table is ignored). Its replications stop
    at the first valid standard-MPC episode (seeds ``scenario.seed + r``, ``r <
    replications``). A module-level function: worker processes can run it.
    """
    sc = _screened_base(scenario)
    if not _solvable(sc, map_id):
        return SKIP_UNSOLVABLE
    cell = sc.with_overrides({"world.map_id": map_id})
    if any(mpc_valid(cell, sc.seed + r) for r in range(replications)):
        return None
    return mpc_never_valid(replications)


def select_map_ids(n: int, reasons: Iterable[str | None], scenario: Scenario | None = None,
                   replications: int = 10, start: int = 0, *,
                   max_ids: int | None = None) -> MapSelection:
    """The first ``n`` qualifying ids, from the screening of ids ``start, start + 1, ...``.

    ``reasons`` gives :func:`screen_map_id` of each id in that order (computed anywhere:
    in this process, or on workers); it is read only up to the ``n``-th qualifying id, or
    the ``max_ids``-th id (default ``100 n``), so it may be endless. ``scenario``
    (its seed) and ``replications`` are those the ids were screened with.

    Raises
    ------
    ValueError
        Fewer than ``n`` ids qualify among the ``max_ids`` screened, or ``reasons`` ends
        first; ``n < 0`` or ``replications < 1``.
    """
    if n < 0 or replications < 1:
        raise ValueError(f"n = {n}, replications = {replications}: need n >= 0 and "
                         "replications >= 1")
    sc = _screened_base(scenario)
    limit = max_ids if max_ids is not None else 100 * max(n, 1)
    ids: list[int] = []
    skipped: list[tuple[int, str]] = []
    given = iter(reasons)
    i = start
    while len(ids) < n:
        reason = next(given, _END) if i - start < limit else _END
        if reason is _END:
            raise ValueError(f"fewer than {n} maps qualify among ids {start}..{i - 1} "
                             f"({len(ids)} did; skipped: {dict(Counter(r for _, r in skipped))})")
        if reason is None:
            ids.append(i)
        else:
            skipped.append((i, reason))
        i += 1
    return MapSelection(tuple(ids), tuple(skipped), replications, sc.seed, start)


_END = object()  # no more screened ids


def random_maps_scenario(map_ids: list[int], base: Scenario | None = None,
                         replications: int = 200) -> Scenario:
    """The Fig. 8 sweep: ``map_ids`` x :data:`RANDOM_MAP_OPTIONS`, one product grid.

    The options travel as one three-field axis
    ``"network.n_servers,network.latency,network.capacities"``; ``base`` supplies every
    other value (the defaults: uniform placement, availability 1, no load).
    """
    b = (base or Scenario()).to_dict()
    b.pop("sweep", None)
    b["name"] = RANDOM_MAPS_NAME
    b["sweep"] = {"replications": replications, "axes": {
        "world.map_id": [int(m) for m in map_ids],
        "network.n_servers,network.latency,network.capacities":
            [[n, d, list(c)] for n, d, c in RANDOM_MAP_OPTIONS]}}
    return Scenario.from_dict(b)


@styled
def fig4_map_views(scenario: Scenario, seed: int, title: str | None = None,
                   width_in: float = PAGE_IN) -> Figure:
    """Fig. 4: standard MPC and E-MPC on the same map and seed, side by side.

    Runs both episodes with traces (the one figure that does not read records) and draws
    each trajectory with :func:`emcsim.plots.mapview.plot_map`: the reference path, the
    scenario's true high-cost regions on both panels, and on the E-MPC panel the edge
    servers (sized by their in-time replies) with their coverage.

    Parameters
    ----------
    scenario : Scenario
        A cell scenario (a sweep table is ignored).
    seed : int
        The replication seed of both episodes.
    title : str, optional
        Figure title (default: the map id and seed).
    width_in : float
        Figure width, inches (a page by default; under 5 in the panels stand one above
        the other).
    """
    from emcsim.plots.animate import fleet_layout
    from emcsim.plots.mapview import plot_map
    from emcsim.sim.episode import run_episode
    from emcsim.world.regions import scenario_regions
    from emcsim.world.world import world_for

    sc = dataclasses.replace(scenario, sweep=None) if scenario.sweep is not None else scenario
    world = world_for(sc)
    high_cost = scenario_regions(sc.sensing, world.reference) or None
    stacked = width_in < 5.0
    panel = width_in if stacked else width_in / 2
    fig = new_figure(width_in, (2 * panel + 1.6) if stacked else panel + 1.4)
    axes = fig.subplots(2, 1) if stacked else fig.subplots(1, 2)
    for ax, ctrl in zip(axes, ("mpc", "empc"), strict=True):
        r = run_episode(sc, seed, controller=ctrl, trace=True)
        kw: dict[str, Any] = {}
        if ctrl == "empc" and sc.network.n_servers > 0:
            lay = fleet_layout(sc, world, seed)
            kw.update(servers=lay["positions"], capacities=lay["capacities"],
                      coverage_range=lay["coverage_range"], replies=r.trace.server_replies)
        name = "standard MPC" if ctrl == "mpc" else "E-MPC"
        label = f"{name} ({r.reason}, cost {r.cost_to_go:.0f})"
        plot_map(world.map, world.reference, trajectories={label: r.trace.poses[:, :2]},
                 regions_high_cost=high_cost, ax=ax,
                 title=f"{name}: {r.blind_spot_ticks} blind-spot ticks", **kw)
    handles: dict[str, Any] = {}
    for ax in axes:  # one legend for both panels, below them
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
        if ax.get_legend() is not None:
            ax.get_legend().remove()
    fig.legend(handles.values(), handles.keys(), loc="outside lower center",
               ncols=1 if stacked else 2, frameon=False)
    fig.suptitle(title or f"Fig. 4: map {sc.world.map_id}, seed {seed}")
    return fig
