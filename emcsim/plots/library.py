"""The motion-primitive library in the body frame (the paper's Fig. 3)."""

from __future__ import annotations

import textwrap

from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from emcsim.control.primitives import PrimitiveLibrary
from emcsim.plots.style import COLUMN_IN, TEXT_PT, new_figure, styled

__all__ = ["plot_library"]


@styled
def plot_library(lib: PrimitiveLibrary, title: str | None = None,
                 width_in: float = COLUMN_IN) -> Figure:
    """Draw every primitive's predicted positions from the origin, heading +x.

    Parameters
    ----------
    lib : PrimitiveLibrary
    title : str, optional
    width_in : float
        Figure width, inches (a paper's column by default).
    """
    fig = new_figure(width_in, width_in * 0.9 + 0.6)
    ax = fig.add_subplot()
    segs = [[(0.0, 0.0), *map(tuple, lib.poses[k, :, :2])] for k in range(lib.K)]
    ax.add_collection(LineCollection(segs, linewidths=0.4, alpha=0.35, colors="tab:blue"))
    ax.plot(lib.poses[:, -1, 0], lib.poses[:, -1, 1], ".", ms=1.5, color="k")
    ax.set_aspect("equal")
    ax.autoscale()
    ax.set_xlabel("x (map units, body frame)")
    ax.set_ylabel("y (map units, body frame)")
    text = title or (rf"library $D_\alpha$: K = {lib.K} primitives, H = {lib.H} actions, "
                     f"v = {lib.speed:g} map units/s, horizon {lib.dt * lib.H:g} s")
    chars = int(width_in * 72 / (TEXT_PT * 1.1 * 0.56))
    ax.set_title(textwrap.fill(text, chars))
    return fig
