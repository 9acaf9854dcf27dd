"""Top view of a map: obstacles, start, destination, reference and trajectories.

Figures are built with :class:`matplotlib.figure.Figure` and the Agg canvas
directly, so that no global pyplot state and no backend switch is involved;
the module can be used from worker processes and tests alike.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PatchCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from emcsim.world.maps import Map
from emcsim.world.reference import ReferencePath

__all__ = ["plot_map", "save_figure"]

GOAL_TOLERANCE = 0.03


def _new_axes(figsize: tuple[float, float] = (6.0, 6.0)) -> Axes:
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig.add_subplot()


def plot_map(
    m: Map,
    reference: ReferencePath | None = None,
    *,
    trajectories: dict[str, np.ndarray] | None = None,
    candidates: np.ndarray | None = None,
    ax: Axes | None = None,
    title: str | None = None,
    goal_tolerance: float = GOAL_TOLERANCE,
) -> Figure:
    """Draw a map with its reference path and trajectories.

    Parameters
    ----------
    m : Map
        The map: obstacles are drawn as grey rectangles, the start as a green
        dot, the destination as a red star inside its goal-tolerance circle.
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

    Returns
    -------
    matplotlib.figure.Figure
        The figure that holds ``ax``.

    Raises
    ------
    ValueError
        If a trajectory or the candidates do not have the shapes above.
    """
    if ax is None:
        ax = _new_axes()
    fig = ax.figure
    while not isinstance(fig, Figure):  # a SubFigure: its root figure
        fig = fig.figure

    if len(m.obstacles):
        boxes = [Rectangle((b[0], b[1]), b[2] - b[0], b[3] - b[1]) for b in m.obstacles]
        ax.add_collection(PatchCollection(boxes, facecolor="0.55", edgecolor="0.35",
                                          linewidth=0.5, zorder=1))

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

    for name, traj in (trajectories or {}).items():
        t = np.asarray(traj, dtype=np.float64)
        if t.ndim != 2 or t.shape[1] < 2:
            raise ValueError(f"trajectories[{name!r}]: shape {t.shape} is not (n, 2)")
        ax.plot(t[:, 0], t[:, 1], linewidth=1.5, label=name, zorder=4)

    ax.add_patch(Circle(tuple(m.goal), goal_tolerance, fill=False, edgecolor="red",
                        linestyle="--", linewidth=1.0, zorder=5))
    ax.plot(*m.start, marker="o", color="green", markersize=8, linestyle="none",
            label="start", zorder=6)
    ax.plot(*m.goal, marker="*", color="red", markersize=13, linestyle="none",
            label="destination", zorder=6)

    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, 1.0)
    ax.set_aspect("equal")
    ax.set_xlabel("x (map units)")
    ax.set_ylabel("y (map units)")
    ax.set_title(f"map {m.map_id}" if title is None else title)
    ax.legend(loc="upper left", fontsize="small", framealpha=0.85)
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
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fig.savefig(fh, format=fmt, dpi=dpi)
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return out
