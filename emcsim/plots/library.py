"""The motion-primitive library in the body frame (the paper's Fig. 3)."""

from __future__ import annotations

from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from emcsim.control.primitives import PrimitiveLibrary

__all__ = ["plot_library"]


def plot_library(lib: PrimitiveLibrary, title: str | None = None) -> Figure:
    """Draw every primitive's predicted positions from the origin, heading +x.

    Parameters
    ----------
    lib : PrimitiveLibrary
    title : str, optional
    """
    fig = Figure(figsize=(6, 6))
    ax = fig.add_subplot()
    segs = [[(0.0, 0.0), *map(tuple, lib.poses[k, :, :2])] for k in range(lib.K)]
    ax.add_collection(LineCollection(segs, linewidths=0.4, alpha=0.35, colors="tab:blue"))
    ax.plot(lib.poses[:, -1, 0], lib.poses[:, -1, 1], ".", ms=1.5, color="k")
    ax.set_aspect("equal")
    ax.autoscale()
    ax.set_xlabel("x (map units, body frame)")
    ax.set_ylabel("y (map units, body frame)")
    ax.set_title(title or rf"library $D_\alpha$: K = {lib.K} primitives, H = {lib.H} actions, "
                 f"v = {lib.speed:g} map units/s, horizon {lib.dt * lib.H:g} s", fontsize=9)
    return fig
