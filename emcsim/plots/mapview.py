"""Top view of a map: obstacles, start, destination, reference and trajectories.

Optionally also the edge fleet (paper Fig. 2): server positions with their
capacities, coverage circles, Voronoi regions and per-server reply counts, and
the high-cost regions (icy roads, mud) of paper Fig. 4c-d.

Figures are built with :class:`matplotlib.figure.Figure` and the Agg canvas
directly, so that no global pyplot state and no backend switch is involved;
the module can be used from worker processes and tests alike.
"""

from __future__ import annotations

import os
import textwrap
from pathlib import Path

import numpy as np
import shapely
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PatchCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, PathPatch, Rectangle
from matplotlib.path import Path as MplPath
from matplotlib.ticker import FuncFormatter

from emcsim.atomic import atomic_path
from emcsim.config_sections import METRES_PER_MAP_UNIT
from emcsim.plots.style import COLUMN_IN, TEXT_PT, new_figure, styled
from emcsim.world.maps import Map
from emcsim.world.reference import ReferencePath

__all__ = ["plot_map", "save_figure", "shapely_path", "HIGH_COST_STYLES", "GIDS"]

GOAL_TOLERANCE = 0.03

#: Fill colour and label of each high-cost region kind (paper V-B: icy roads, mud areas).
HIGH_COST_STYLES: dict[str, tuple[str, str]] = {
    "icy": ("#8ecae6", "icy road"),
    "mud": ("#8c510a", "mud area"),
}

#: ``gid`` of the artists :func:`plot_map` adds for each option, to find them again:
#: one ``PathCollection`` (``servers``, one offset per server), one ``Annotation``
#: per server (``capacity``), one ``Circle`` per server (``coverage``), one
#: ``PathPatch`` per region (``region``), one ``PathPatch`` per high-cost region
#: (``high_cost:<kind>``) and the colorbar axes of the reply counts (``replies``).
GIDS = {
    "servers": "servers",
    "capacity": "capacity",
    "coverage": "coverage",
    "region": "region",
    "high_cost": "high_cost",
    "replies": "replies",
    "buildings": "buildings",
}


def shapely_path(geom: shapely.Geometry) -> MplPath:
    """A matplotlib path of a polygonal shapely geometry (holes included).

    Parameters
    ----------
    geom : shapely.Polygon or shapely.MultiPolygon or shapely.GeometryCollection
        Only its polygonal parts are used.

    Returns
    -------
    matplotlib.path.Path
        One closed sub-path per ring; filled with the even-odd/non-zero rule a
        hole stays empty because its ring runs opposite to the exterior's.

    Raises
    ------
    TypeError
        If ``geom`` has no polygonal part.
    """
    polys = [g for g in shapely.get_parts(geom) if isinstance(g, shapely.Polygon)
             and not g.is_empty]
    if not polys:
        raise TypeError(f"geom: {geom.geom_type} has no polygon; allowed: a (multi)polygon")
    verts: list[np.ndarray] = []
    codes: list[np.ndarray] = []
    for poly in polys:
        poly = shapely.orient_polygons(poly) if hasattr(shapely, "orient_polygons") \
            else shapely.geometry.polygon.orient(poly)
        for ring in (poly.exterior, *poly.interiors):
            xy = np.asarray(ring.coords, dtype=np.float64)[:, :2]
            c = np.full(len(xy), MplPath.LINETO, dtype=MplPath.code_type)
            c[0] = MplPath.MOVETO
            c[-1] = MplPath.CLOSEPOLY
            verts.append(xy)
            codes.append(c)
    return MplPath(np.concatenate(verts), np.concatenate(codes))


def _per_server(name: str, values: np.ndarray | None, n: int | None) -> np.ndarray | None:
    if values is None:
        return None
    v = np.asarray(values, dtype=np.float64)
    if n is None:
        raise ValueError(f"{name}: given without servers; allowed: only together with servers")
    if v.shape != (n,):
        raise ValueError(f"{name}: shape {v.shape} is not ({n},), one value per server")
    if not np.isfinite(v).all() or (v < 0).any():
        raise ValueError(f"{name}: {v!r} has a negative or non-finite value; allowed: >= 0")
    return v


def _new_axes(width_in: float, aspect: float) -> Axes:
    """A figure of its own for one map, ``width_in`` wide, room below for the legend."""
    return new_figure(width_in, width_in * min(aspect, 1.6) + 1.0).add_subplot()


#: The line styles of the trajectories, in order: the first solid, the next dashed on top
#: of it, so a path that follows another stays visible.
TRAJECTORY_STYLES = ("-", (0, (4.0, 2.0)), (0, (1.0, 1.5)), "-.")


@styled
def plot_map(
    m: Map,
    reference: ReferencePath | None = None,
    *,
    trajectories: dict[str, np.ndarray] | None = None,
    candidates: np.ndarray | None = None,
    ax: Axes | None = None,
    title: str | None = None,
    goal_tolerance: float = GOAL_TOLERANCE,
    servers: np.ndarray | None = None,
    capacities: np.ndarray | None = None,
    coverage_range: float | None = None,
    regions: list[shapely.Polygon] | None = None,
    replies: np.ndarray | None = None,
    regions_high_cost: list[tuple[str, shapely.Polygon]] | None = None,
    width_in: float = COLUMN_IN,
    length_unit: str = "map",
) -> Figure:
    """Draw a map with its reference path and trajectories.

    Parameters
    ----------
    m : Map
        The map: obstacles are drawn as grey rectangles (a district's polygon buildings
        as grey polygons with their holes, ``gid="buildings"``), the start as a green
        dot, the destination as a red star inside its goal-tolerance circle; the axes
        span the map's extent.
    reference : ReferencePath, optional
        Drawn as a dotted black line through ``reference.points``.
    trajectories : dict of str to ndarray, shape (n, 2), optional
        Executed trajectories, one coloured line each, named in the legend.
    candidates : ndarray, shape (B, H, 2) or (H, 2), optional
        Candidate predicted trajectories, drawn as thin translucent lines.
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; a new Agg-backed figure is made if omitted.
    title : str, optional
        Axes title; defaults to ``"map <id>"``.
    goal_tolerance : float
        Radius of the arrival circle around the destination, map units.
    servers : ndarray, shape (N, 2), optional
        Edge-server positions, drawn as triangles (one scatter, ``gid="servers"``).
    capacities : ndarray, shape (N,), optional
        Capacity ``c_i`` of each server: in the legend (``c = 10``, or the set of values),
        and, for up to six servers of different capacities, next to each triangle on a
        white ground (``gid="capacity"``). Needs ``servers``.
    coverage_range : float, optional
        Server reach (map units), one dashed circle per server
        (``gid="coverage"``); ``None`` (whole-map coverage) draws none. Needs
        ``servers``.
    regions : list of shapely.Polygon, optional
        Voronoi cells (e.g. :func:`emcsim.network.placement.voronoi_regions`),
        thin grey outlines (``gid="region"``); one per server when ``servers``
        is given.
    replies : ndarray, shape (N,), optional
        In-time replies of each server; the server triangles are then sized
        and coloured by it (viridis, from 0) with a colorbar. Needs ``servers``.
    width_in : float
        Width of a figure of its own, inches (a paper's column by default).
    length_unit : {"map", "m"}
        The unit the axes, the coverage and the legend read: map units, or metres (the
        data stay in map units; a district declared in metres reads in metres).
    regions_high_cost : list of (str, shapely.Polygon), optional
        High-cost regions as ``(kind, polygon)``, ``kind`` in
        :data:`HIGH_COST_STYLES` (``"icy"`` light blue, ``"mud"`` brown),
        filled translucent (``gid="high_cost:<kind>"``). Items with ``kind`` and
        ``polygon`` attributes (:class:`emcsim.world.regions.Region`) are accepted too.

    Returns
    -------
    matplotlib.figure.Figure
        The figure that holds ``ax``.

    Raises
    ------
    ValueError
        If a trajectory, the candidates or a server option do not have the
        shapes above, a per-server option comes without ``servers``, the
        coverage range is not positive, or a high-cost kind is unknown.
    """
    own = ax is None  # a figure of its own: the legend below it, in its layout
    if ax is None:
        ax = _new_axes(width_in, m.height / m.width if m.width else 1.0)
    scale, unit = (METRES_PER_MAP_UNIT, "m") if length_unit == "m" else (1.0, "map units")
    fig = ax.figure
    while not isinstance(fig, Figure):  # a SubFigure: its root figure
        fig = fig.figure

    pos = None
    if servers is not None:
        pos = np.asarray(servers, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 2 or not np.isfinite(pos).all():
            raise ValueError(f"servers: shape {pos.shape} is not (N, 2) of finite values")
    n = None if pos is None else len(pos)
    caps = _per_server("capacities", capacities, n)
    reps = _per_server("replies", replies, n)
    if coverage_range is not None:
        if not np.isfinite(coverage_range) or coverage_range <= 0:
            raise ValueError(f"coverage_range: {coverage_range!r} is not a positive number; "
                             "allowed: > 0, or None for whole-map coverage")
        if pos is None:
            raise ValueError("coverage_range: given without servers; allowed: only together "
                             "with servers")
    if regions is not None and n is not None and len(regions) != n:
        raise ValueError(f"regions: {len(regions)} regions for {n} servers; allowed: one each")
    high_cost = [(r.kind, r.polygon) if hasattr(r, "polygon") else tuple(r)
                 for r in regions_high_cost or []]
    for kind, _poly in high_cost:
        if kind not in HIGH_COST_STYLES:
            raise ValueError(f"regions_high_cost: kind {kind!r} is unknown; allowed: "
                             + ", ".join(repr(k) for k in HIGH_COST_STYLES))

    labelled: set[str] = set()
    for kind, poly in high_cost:
        colour, label = HIGH_COST_STYLES[kind]
        ax.add_patch(PathPatch(shapely_path(poly), facecolor=colour, edgecolor=colour,
                               alpha=0.4, linewidth=0.8, zorder=0.5,
                               gid=f"{GIDS['high_cost']}:{kind}",
                               label=None if kind in labelled else label))
        labelled.add(kind)

    for k, cell in enumerate(regions or []):
        ax.add_patch(PathPatch(shapely_path(cell), fill=False, edgecolor="0.45",
                               linewidth=0.6, zorder=0.8, gid=GIDS["region"],
                               label="Voronoi regions" if k == 0 else None))

    if len(m.obstacles):
        boxes = [Rectangle((b[0], b[1]), b[2] - b[0], b[3] - b[1]) for b in m.obstacles]
        ax.add_collection(PatchCollection(boxes, facecolor="0.55", edgecolor="0.35",
                                          linewidth=0.5, zorder=1))
    if m.polygons:  # a district's buildings, holes as holes
        ax.add_collection(PatchCollection([PathPatch(shapely_path(p)) for p in m.polygons],
                                          facecolor="0.55", edgecolor="0.35", linewidth=0.5,
                                          zorder=1, gid=GIDS["buildings"]))

    if candidates is not None:
        c = np.asarray(candidates, dtype=np.float64)
        if c.ndim == 2:
            c = c[None]
        if c.ndim != 3 or c.shape[-1] != 2:
            raise ValueError(f"candidates: shape {np.shape(candidates)} is not (B, H, 2)")
        if len(c):
            ax.add_collection(LineCollection(list(c), colors="tab:blue", linewidths=0.5,
                                             alpha=0.25, zorder=2))

    if reference is not None:
        ax.plot(reference.points[:, 0], reference.points[:, 1], linestyle=":", color="black",
                linewidth=1.2, label="reference", zorder=3)

    for k, (name, traj) in enumerate((trajectories or {}).items()):
        t = np.asarray(traj, dtype=np.float64)
        if t.ndim != 2 or t.shape[1] < 2:
            raise ValueError(f"trajectories[{name!r}]: shape {t.shape} is not (n, 2)")
        ax.plot(t[:, 0], t[:, 1], linewidth=1.8 - 0.4 * min(k, 1), label=name,
                linestyle=TRAJECTORY_STYLES[k % len(TRAJECTORY_STYLES)], zorder=4 + 0.1 * k)

    ax.add_patch(Circle(tuple(m.goal), goal_tolerance, fill=False, edgecolor="red",
                        linestyle="--", linewidth=1.0, zorder=5))
    ax.plot(*m.start, marker="o", color="green", markersize=6, linestyle="none",
            label="start", zorder=6)
    ax.plot(*m.goal, marker="*", color="red", markersize=10, linestyle="none",
            label="destination", zorder=6)

    if pos is not None:
        if coverage_range is not None:
            for k, p in enumerate(pos):
                ax.add_patch(Circle(tuple(p), coverage_range, fill=False,
                                    edgecolor="tab:purple", linestyle="--", linewidth=0.6,
                                    alpha=0.6, zorder=2.5, gid=GIDS["coverage"],
                                    label=f"coverage r = {coverage_range * scale:g} "
                                          f"{'m' if unit == 'm' else 'map units'}"
                                    if k == 0 else None))
        label = f"edge servers ({len(pos)})"
        if caps is not None and len(caps):
            values = sorted({float(c) for c in caps})
            label += ", c = " + (f"{values[0]:g}" if len(values) == 1 else
                                 "{" + ", ".join(f"{v:g}" for v in values) + "}")
        if reps is None:
            ax.scatter(pos[:, 0], pos[:, 1], marker="^", s=60, c="tab:purple",
                       edgecolors="black", linewidths=0.5, zorder=7, gid=GIDS["servers"],
                       label=label)
        else:
            top = max(float(reps.max(initial=0.0)), 1.0)
            sc = ax.scatter(pos[:, 0], pos[:, 1], marker="^", s=30.0 + 170.0 * reps / top,
                            c=reps, cmap="viridis", vmin=0.0, vmax=top, edgecolors="black",
                            linewidths=0.5, zorder=7, gid=GIDS["servers"], label=label)
            # as tall as the map itself (an equal-aspect map is shorter or narrower than
            # its layout box, which a colorbar beside the box would follow)
            cax = ax.inset_axes([1.03, 0.0, 0.04, 1.0], label="<colorbar>")
            cbar = ax.figure.colorbar(sc, cax=cax)
            cbar.set_label("in-time replies per server")
            cbar.ax.set_gid(GIDS["replies"])
        if caps is not None and len(set(caps.tolist())) > 1 and len(pos) <= 6:
            for p, c in zip(pos, caps, strict=True):  # above the triangle, on white
                ax.annotate(f"c = {c:g}", xy=(p[0], p[1]), xytext=(0, 7),
                            textcoords="offset points", fontsize=TEXT_PT, color="indigo",
                            ha="center", va="bottom", zorder=8, gid=GIDS["capacity"],
                            bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none",
                                  "alpha": 0.85})

    ax.set_xlim(0.0, m.width)
    ax.set_ylim(0.0, m.height)
    ax.set_aspect("equal")
    if scale != 1.0:  # the data in map units, the axes read in the declared unit
        fmt = FuncFormatter(lambda v, _: f"{v * scale:g}")
        ax.xaxis.set_major_formatter(fmt)
        ax.yaxis.set_major_formatter(fmt)
    ax.set_xlabel(f"x ({unit})")
    ax.set_ylabel(f"y ({unit})")
    width = fig.get_figwidth()
    text = f"map {m.map_id}" if title is None else title
    chars = int(width * 72 / (TEXT_PT * 1.1 * 0.56))
    ax.set_title("\n".join(textwrap.fill(line, chars) for line in text.split("\n")))
    # the legend goes below the map, where it covers no obstacle, server or path; long
    # entries (a district's trajectories and costs) take fewer columns
    _, labels = ax.get_legend_handles_labels()
    longest = max((len(t) for t in labels), default=0)
    ncols = max(1, min(3, int(width * 72 / ((longest + 4) * 0.56 * TEXT_PT))))
    if own:  # below the x label, in the figure's layout
        fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncols=ncols,
                   frameon=False)
    else:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncols=ncols,
                  frameon=False)
    return fig


def save_figure(fig: Figure, path: str | os.PathLike[str], *, dpi: float = 150) -> Path:
    """Write a figure atomically (temporary file in the same folder, then rename).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or path-like
        Destination; its suffix (``.png``, ``.pdf``, ``.svg``) picks the format.
        Missing parent folders are created.
    dpi : float
        Resolution of raster formats.

    Returns
    -------
    pathlib.Path
        The written path.
    """
    out = Path(path)
    fmt = out.suffix.lstrip(".").lower() or "png"
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi)
    return out
