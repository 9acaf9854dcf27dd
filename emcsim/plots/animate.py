"""Animated top view of one episode: the car, its trail, its chosen plan, the servers in reach.

:func:`animate_episode` draws the static map once with :func:`emcsim.plots.mapview.plot_map`
and updates a few artists per frame, on an Agg-backed :class:`matplotlib.figure.Figure`
(no pyplot). :func:`save_animation` writes a GIF with Pillow, atomically.
:func:`fleet_layout` rebuilds an episode's edge fleet (positions, capacities, coverage)
from its scenario and seed, for the server overlay.

Frames are taken every ``every`` ticks, plus the last tick (:func:`frame_ticks`): an
episode of ``n`` executed ticks gives ``ceil(n / every) + 1`` frames.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import simpy
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.artist import Artist
from matplotlib.collections import LineCollection

from emcsim.atomic import atomic_path
from emcsim.config import METRES_PER_MAP_UNIT, MpcConfig, Scenario
from emcsim.control.primitives import PrimitiveLibrary
from emcsim.experiments.paired import cell_label
from emcsim.network.layout import fleet_for, server_layout, setting_for
from emcsim.network.placement import voronoi_regions
from emcsim.network.radio import LATENCY_SETTINGS
from emcsim.plots.mapview import plot_map
from emcsim.plots.style import TEXT_PT, fill, styled
from emcsim.sim.result import EpisodeTrace
from emcsim.world.world import World

__all__ = [
    "animate_episode",
    "fleet_layout",
    "frame_ticks",
    "primitives_in_world",
    "save_animation",
    "scenario_title",
]

#: Length of the heading arrow, map units.
ARROW_LENGTH = 0.04

ReachFn = Callable[[float, float], np.ndarray]
CandidatesFn = Callable[[int, np.ndarray], np.ndarray | None]


def frame_ticks(n_ticks: int, every: int) -> list[int]:
    """The ticks shown by an animation of ``n_ticks`` executed ticks.

    Parameters
    ----------
    n_ticks : int
        Executed ticks, ``>= 0`` (the trace has ``n_ticks + 1`` poses).
    every : int
        Frame spacing in ticks, ``>= 1``.

    Returns
    -------
    list of int
        ``0, every, 2 every, ...`` below ``n_ticks``, then ``n_ticks``:
        ``ceil(n_ticks / every) + 1`` ticks.
    """
    if n_ticks < 0:
        raise ValueError(f"n_ticks: {n_ticks!r} is negative; allowed: an int >= 0")
    if int(every) != every or every < 1:
        raise ValueError(f"every: {every!r} is not an int >= 1")
    return [*range(0, n_ticks, int(every)), n_ticks]


def primitives_in_world(library: PrimitiveLibrary, pose: np.ndarray,
                        indices: int | np.ndarray) -> np.ndarray:
    """Predicted positions of primitives started at a pose, in the world frame.

    Parameters
    ----------
    library : PrimitiveLibrary
        Body-frame poses ``library.poses``, shape (K, H, 3).
    pose : ndarray, shape (3,)
        ``(x, y, theta)`` of the car.
    indices : int or ndarray of int, shape (B,)
        Primitive indices.

    Returns
    -------
    ndarray, shape (H, 2) for an int, (B, H, 2) for an array
        ``(x, y) + R(theta) p`` for each body-frame position ``p``, as in the
        cost kernel.
    """
    x, y, th = (float(v) for v in np.asarray(pose, dtype=np.float64)[:3])
    body = library.poses[np.asarray(indices, dtype=np.int64), :, :2]
    c, s = math.cos(th), math.sin(th)
    out = np.empty(body.shape, dtype=np.float64)
    out[..., 0] = x + c * body[..., 0] - s * body[..., 1]
    out[..., 1] = y + s * body[..., 0] + c * body[..., 1]
    return out


def fleet_layout(scenario: Scenario, world: World, seed: int) -> dict[str, Any]:
    """The edge fleet of an episode, rebuilt from its scenario and seed, in map units.

    The layout is the simulation's own (:func:`emcsim.network.layout.server_layout`:
    placement over the map's extent or the district's chosen sites, capacities from
    their named streams of ``seed``), and the reach is the episode's fleet's
    (:func:`emcsim.network.layout.fleet_for`, range and line of sight), so this is the
    fleet the episode used.

    Parameters
    ----------
    scenario : Scenario
        In its declared units (converted here, once).
    world : World
        ``world_for(scenario)``.
    seed : int
        The episode's replication seed.

    Returns
    -------
    dict
        ``positions`` (N, 2), map units; ``capacities`` (N,); ``names``, the site names
        (placement ``"sites"``; else empty); ``coverage_range`` (map units, or ``None``
        for whole-map coverage) of :func:`emcsim.network.layout.setting_for`;
        ``regions``, the Voronoi cells of the positions over the map's extent (empty
        when N = 0); ``reach_fn``, ``reachable(x, y) -> indices`` at a map-unit point;
        ``period_s``, the replan period.
    """
    sc = scenario.in_map_units()
    lay = server_layout(sc, world, seed)
    fleet = fleet_for(simpy.Environment(), sc, world, seed)
    s = world.frame.scale  # the fleet works in the engine frame
    pos = np.asarray(lay.positions, dtype=np.float64).reshape(-1, 2)
    m = world.map
    return {
        "positions": pos,
        "capacities": np.asarray(lay.capacities),
        "names": lay.names,
        "coverage_range": setting_for(sc).coverage_range,
        "regions": voronoi_regions(pos, (m.width, m.height)) if len(pos) else [],
        "reach_fn": fleet.reachable if s == 1.0
        else (lambda x, y: fleet.reachable(x * s, y * s)),
        "period_s": sc.mpc.replan_period_s,
    }


def scenario_title(scenario: Scenario, cell: int | None = None, cells: int | None = None,
                   overrides: dict[str, Any] | None = None) -> str:
    """What a map or an animation shows, for its title: the map, the latency setting, N
    and, for a cell of a sweep, which one.

    Examples
    --------
    >>> from emcsim.config import Scenario
    >>> sc = Scenario().with_overrides({"network.n_servers": 20, "network.latency": 1})
    >>> print(scenario_title(sc, 1, 8, {"world.map_id": 160, "network.latency": 1}))
    map 160, δ1 (HARQ A, coverage 0.4), N = 20 servers
    sweep cell 1 of 8
    >>> print(scenario_title(sc, 2, 8, {"network.latency": 1, "network.capacities": [10]}))
    map 160, δ1 (HARQ A, coverage 0.4), N = 20 servers
    sweep cell 2 of 8: c = 10
    >>> print(scenario_title(sc.with_overrides({"traffic.cars": 4})))
    map 160, δ1 (HARQ A, coverage 0.4), N = 20 servers, 4 cars
    """
    net = scenario.network
    setting = setting_for(scenario.in_map_units()) if net.latency_profile \
        else LATENCY_SETTINGS[net.latency]
    metres = scenario.world.length_unit == "m"
    reach = getattr(net, "coverage_range", 0) or (
        setting.coverage_range if setting.coverage_range is None or not metres
        else setting.coverage_range * METRES_PER_MAP_UNIT)  # as the scenario states it
    link = setting.describe()
    if setting.ideal and reach is None:
        link += ", whole map covered"
    unit = "\u00a0m" if metres else ""  # no line break between a number and its unit
    cover = "" if reach is None else f", coverage {reach:g}{unit}"
    label = f"profile {setting.name}" if net.latency_profile else f"δ{net.latency}"
    parts = [scenario.world.place(), f"{label} ({link}{cover})",
             f"N = {net.n_servers} server{'' if net.n_servers == 1 else 's'}"]
    tr = scenario.traffic
    if tr.flow_per_min > 0.0:  # the fleet however it is given: a flow, cars or agents
        parts.append(f"{tr.flow_per_min:g} cars/min for {tr.duration_s:g} s")
    elif scenario.max_cars > 1:
        parts.append(f"{scenario.max_cars} cars")
    head = ", ".join(parts)
    if cell is None or not cells or cells < 2:
        return head
    shown = {"world.map_id", "network.latency", "network.n_servers", "network.agents",
             "network.latency_profile", "traffic.cars", "traffic.flow_per_min",
             "traffic.duration_s"}  # already in the first line
    rest = {k: v for k, v in (overrides or {}).items() if k not in shown}
    what = cell_label(rest) if rest else ""
    return f"{head}\nsweep cell {cell} of {cells}" + (f": {what}" if what else "")


def _distance_reach(servers: np.ndarray, coverage_range: float | None) -> ReachFn:
    everyone = np.arange(len(servers), dtype=np.int64)

    def reach(x: float, y: float) -> np.ndarray:
        if coverage_range is None:
            return everyone
        d = np.hypot(servers[:, 0] - x, servers[:, 1] - y)
        return np.flatnonzero(d <= coverage_range)

    return reach


@styled
def animate_episode(
    world: World,
    trace: EpisodeTrace,
    *,
    servers: np.ndarray | None = None,
    coverage_range: float | None = None,
    candidates_fn: CandidatesFn | None = None,
    reach_fn: ReachFn | None = None,
    every: int = 5,
    fps: float = 20,
    capacities: np.ndarray | None = None,
    regions: Sequence[Any] | None = None,
    regions_high_cost: list[tuple[str, Any]] | None = None,
    period_s: float = MpcConfig().replan_period_s,
    title: str | None = None,
    width_in: float = 5.0,
    length_unit: str = "map",
) -> FuncAnimation:
    """Animate an episode trace over its map.

    Each frame (:func:`frame_ticks`) shows, at tick ``t``: the car at
    ``trace.poses[t]`` (black dot and heading arrow), its executed trail
    ``trace.poses[:t + 1]``, the predicted trajectory of the primitive it executes
    at ``t`` (``trace.chosen[t]`` in the world frame, :func:`primitives_in_world`;
    none at the last pose), the number of edge replies that arrived in time at ``t``
    (E-MPC traces), the servers in reach (ringed in green and linked to
    the car) and, if ``candidates_fn`` is given, its candidates.

    Parameters
    ----------
    world : World
        Map, reference and library of the episode.
    trace : EpisodeTrace
        ``run_episode(..., trace=True).trace``.
    servers : ndarray, shape (N, 2), optional
        Server positions (e.g. ``fleet_layout(...)["positions"]``).
    coverage_range : float, optional
        Dashed coverage circles, and the reach of the fallback ``reach_fn``.
    candidates_fn : callable, optional
        ``candidates_fn(t, pose) -> ndarray (B, H, 2)`` world-frame candidate
        positions at tick ``t`` (or ``None``), drawn as thin translucent lines.
    reach_fn : callable, optional
        ``reach_fn(x, y) -> indices`` of the servers in reach, e.g.
        ``Coverage.covering`` or ``fleet_layout(...)["reach_fn"]``. Without it,
        servers within ``coverage_range`` (all when ``None``) are in reach,
        ignoring line of sight.
    every : int
        Frame spacing in ticks, ``>= 1``.
    fps : float
        Frames per second of the animation (and of :func:`save_animation`).
    capacities, regions, regions_high_cost
        Passed to :func:`emcsim.plots.mapview.plot_map`.
    period_s : float
        Replan period, s; the title shows ``t * period_s``.
    title : str, optional
        Prefix of every frame's title; ``"map <id>"`` by default.
    width_in : float
        Frame width, inches (text of 8 pt or more at that size).
    length_unit : {"map", "m"}
        The unit the axes read (:func:`emcsim.plots.mapview.plot_map`).

    Returns
    -------
    matplotlib.animation.FuncAnimation
        On an Agg-backed figure; ``anim.frame_ticks`` lists the ticks shown and
        ``anim.fps`` the frame rate.

    Raises
    ------
    ValueError
        If the trace is inconsistent, ``every < 1`` or ``fps <= 0``.
    """
    poses = np.asarray(trace.poses, dtype=np.float64)
    chosen = np.asarray(trace.chosen, dtype=np.int64)
    if poses.ndim != 2 or poses.shape[1] != 3 or len(poses) != len(chosen) + 1:
        raise ValueError(f"trace: poses {poses.shape} and chosen {chosen.shape} are not "
                         "(n + 1, 3) and (n,)")
    if not fps > 0 or not math.isfinite(fps):
        raise ValueError(f"fps: {fps!r} is not a positive number")
    n = len(chosen)
    ticks = frame_ticks(n, every)

    pos = None if servers is None else np.asarray(servers, dtype=np.float64).reshape(-1, 2)
    if pos is not None and reach_fn is None:
        reach_fn = _distance_reach(pos, coverage_range)
    head = title if title is not None else f"map {world.map.map_id}"

    fig = plot_map(world.map, world.reference, servers=pos, capacities=capacities,
                   coverage_range=coverage_range if pos is not None else None,
                   regions=None if regions is None else list(regions),
                   regions_high_cost=regions_high_cost, title=head, width_in=width_in,
                   length_unit=length_unit)
    ax = fig.axes[0]
    cand = LineCollection([], colors="tab:blue", linewidths=0.5, alpha=0.3, zorder=2)
    ax.add_collection(cand)
    links = LineCollection([], colors="limegreen", linewidths=0.8, alpha=0.8, zorder=6.5)
    ax.add_collection(links)
    (trail,) = ax.plot([], [], color="tab:orange", linewidth=1.6, label="executed", zorder=8)
    (plan,) = ax.plot([], [], color="tab:red", linestyle="--", linewidth=1.2,
                      label="predicted (chosen)", zorder=8)
    (car,) = ax.plot([], [], marker="o", color="black", markersize=6, linestyle="none",
                     label="car", zorder=9)
    arrow = ax.quiver([poses[0, 0]], [poses[0, 1]], [1.0], [0.0], angles="xy",
                      scale_units="xy", scale=1.0 / ARROW_LENGTH, width=0.006, color="black",
                      zorder=9)
    in_reach = ax.scatter(np.empty(0), np.empty(0), marker="^", s=140, facecolors="none",
                          edgecolors="limegreen", linewidths=1.8, zorder=7.5,
                          label="servers in reach")
    if pos is None:
        in_reach.set_visible(False)
        in_reach.set_label("_nolegend_")
    for legend in list(fig.legends):  # the map's, without the animated artists
        legend.remove()
    ncols = 3 if width_in >= 6.0 else 2 if width_in >= 4.5 else 1
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncols=ncols,
               fontsize=TEXT_PT, frameon=False)  # below the map: it covers nothing
    rows = -(-len(ax.get_legend_handles_labels()[1]) // ncols)
    aspect = world.map.height / world.map.width if world.map.width else 1.0
    fig.set_figheight(width_in * min(aspect, 1.6) + 0.17 * rows + 1.3)  # title: 4 lines
    artists: list[Artist] = [cand, links, trail, plan, car, arrow, in_reach, ax.title]

    def update(t: int) -> list[Artist]:
        x, y, th = poses[t]
        trail.set_data(poses[: t + 1, 0], poses[: t + 1, 1])
        car.set_data([x], [y])
        arrow.set_offsets([[x, y]])
        arrow.set_UVC([math.cos(th)], [math.sin(th)])
        if t < n:
            p = primitives_in_world(world.library, poses[t], int(chosen[t]))
            plan.set_data(np.r_[x, p[:, 0]], np.r_[y, p[:, 1]])
        else:
            plan.set_data([], [])
        if candidates_fn is not None:
            c = candidates_fn(t, poses[t].copy())
            if c is None:
                cand.set_segments([])
            else:
                c = np.asarray(c, dtype=np.float64)
                c = c[None] if c.ndim == 2 else c
                if c.ndim != 3 or c.shape[-1] != 2:
                    raise ValueError(f"candidates_fn: returned shape {c.shape}; "
                                     "allowed: (B, H, 2)")
                start = np.broadcast_to([x, y], (len(c), 1, 2))
                cand.set_segments(list(np.concatenate([start, c], axis=1)))
        if pos is not None and reach_fn is not None:
            idx = np.asarray(reach_fn(float(x), float(y)), dtype=np.int64)
            in_reach.set_offsets(pos[idx] if len(idx) else np.empty((0, 2)))
            links.set_segments([[(x, y), tuple(pos[i])] for i in idx])
            nr = f", {len(idx)}/{len(pos)} servers in reach"
        else:
            nr = ""
        rp = getattr(trace, "replies_per_tick", None)
        if rp is not None and t < len(rp):
            nr += f", {int(rp[t])} replies in time"
        ax.set_title(fill(f"{head}\ntick {t}/{n}, t = {t * period_s:.2f} s{nr}",
                          0.95 * width_in * 72), fontsize=TEXT_PT)
        return artists

    anim = FuncAnimation(fig, update, frames=ticks, interval=1000.0 / fps, blit=False,
                         repeat=False, cache_frame_data=False)
    anim.frame_ticks = ticks  # type: ignore[attr-defined]
    anim.fps = float(fps)  # type: ignore[attr-defined]
    return anim


def save_animation(anim: FuncAnimation, path: str | os.PathLike[str], *,
                   fps: float | None = None, dpi: float = 100,
                   progress: Callable[[int, int], None] | None = None) -> Path:
    """Write an animation as a GIF, atomically (temporary file in the same folder, rename).

    Parameters
    ----------
    anim : matplotlib.animation.FuncAnimation
        E.g. from :func:`animate_episode`.
    path : str or path-like
        Destination, ending in ``.gif``; its folder must exist.
    fps : float, optional
        Frame rate; ``anim.fps`` (set by :func:`animate_episode`) or 20 by default.
    dpi : float
        Resolution of the frames.
    progress : callable, optional
        ``progress(frame, frames)`` after each frame is drawn (matplotlib's
        ``progress_callback``).

    Returns
    -------
    pathlib.Path
        The written path.

    Raises
    ------
    ValueError
        If the suffix is not ``.gif``.
    FileNotFoundError
        If the destination folder does not exist. On any error nothing is left
        behind (the temporary file is removed, the destination untouched).
    """
    out = Path(path)
    if out.suffix.lower() != ".gif":
        raise ValueError(f"path: {str(out)!r} does not end in .gif; allowed: a .gif file")
    if not out.parent.is_dir():
        raise FileNotFoundError(f"path: folder {str(out.parent)!r} does not exist")
    rate = float(fps if fps is not None else getattr(anim, "fps", 20.0))
    with atomic_path(out, suffix=".tmp.gif") as tmp:
        anim.save(tmp, writer=PillowWriter(fps=rate), dpi=dpi,
                  progress_callback=None if progress is None
                  else lambda i, n: progress(i + 1, n))
    return out
