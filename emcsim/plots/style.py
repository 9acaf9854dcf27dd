"""One look for every figure: sizes that print at a paper's column or page width, and text
that stays readable there.

A figure is drawn at its printed size (:data:`COLUMN_IN` or :data:`PAGE_IN` wide, or what a
caller asks), so its text is the size it will be read at; no text is smaller than
:data:`MIN_PT` (``tests/test_figure_layout.py`` renders every figure at both widths and
checks the smallest text and that no two text boxes overlap). :func:`new_figure` makes a
figure on the Agg canvas (no pyplot) with the rc values below applied to it.
"""

from __future__ import annotations

import functools
import textwrap
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import ParamSpec, TypeVar

import matplotlib as mpl
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["COLUMN_IN", "MIN_PT", "PAGE_IN", "RC", "TEXT_PT", "TITLE_PT", "fill", "fits",
           "new_figure", "rc", "styled", "wrap_labels"]

_P = ParamSpec("_P")
_R = TypeVar("_R")

#: A paper's column and its full text width, inches (IEEE two-column: 3.5 and 7.16).
COLUMN_IN, PAGE_IN = 3.5, 7.0
#: The smallest text of any figure, points.
MIN_PT = 8.0
#: Tick labels, legends and annotations; axis labels; titles, points.
TEXT_PT, LABEL_PT, TITLE_PT = 8.0, 8.5, 9.0

#: rc values of every emcsim figure.
RC = {
    "font.size": TEXT_PT, "axes.labelsize": LABEL_PT, "axes.titlesize": TITLE_PT,
    "figure.titlesize": TITLE_PT, "xtick.labelsize": TEXT_PT, "ytick.labelsize": TEXT_PT,
    "legend.fontsize": TEXT_PT, "legend.title_fontsize": TEXT_PT, "figure.dpi": 100,
    "savefig.dpi": 300, "axes.linewidth": 0.6, "lines.linewidth": 1.2,
    "lines.markersize": 4.0, "xtick.major.width": 0.6, "ytick.major.width": 0.6,
    "legend.frameon": False, "hatch.linewidth": 0.8,
}


@contextmanager
def rc() -> Iterator[None]:
    """Draw inside this block with :data:`RC` (text sizes are read when artists are made)."""
    with mpl.rc_context(RC):
        yield


def styled(builder: Callable[_P, _R]) -> Callable[_P, _R]:
    """A figure builder that draws everything with :data:`RC` (matplotlib reads text sizes
    when each artist is made, so the whole build runs inside :func:`rc`), its labels then
    wrapped to their axes (:func:`wrap_labels`)."""

    @functools.wraps(builder)
    def build(*args: _P.args, **kwargs: _P.kwargs) -> _R:
        with rc():
            out = builder(*args, **kwargs)
            if isinstance(out, Figure):
                wrap_labels(out)
            return out

    return build


def new_figure(width_in: float = COLUMN_IN, height_in: float | None = None,
               **kwargs) -> Figure:
    """A constrained-layout figure on the Agg canvas, ``width_in`` wide (default: one
    column) and ``height_in`` high (default: 0.75 of the width)."""
    with rc():
        fig = Figure(figsize=(width_in, height_in or 0.75 * width_in), layout="constrained",
                     **kwargs)
        fig.get_layout_engine().set(h_pad=0.03, w_pad=0.03)
    FigureCanvasAgg(fig)
    return fig


#: The width of an average character of DejaVu Sans, in ems (a generous estimate).
CHAR_EM = 0.6


def fits(texts: Iterable[str], width_pt: float | None, size_pt: float = TEXT_PT) -> bool:
    """Whether the longest line of ``texts`` fits ``width_pt`` points (with a margin) at
    ``size_pt``: a heat map's cell labels against its cells' width (None: unknown, fits)."""
    if width_pt is None:
        return True
    longest = max((len(line) for t in texts for line in t.split("\n")), default=1)
    return longest * CHAR_EM * size_pt <= 0.92 * width_pt


def fill(text: str, width_pt: float, size_pt: float = TEXT_PT) -> str:
    """``text`` wrapped to lines of at most ``width_pt`` points at ``size_pt``; its own line
    breaks kept."""
    chars = max(12, int(width_pt / (size_pt * CHAR_EM)))
    return "\n".join(textwrap.fill(line, chars) if line else line for line in text.split("\n"))


def wrap_labels(fig: Figure) -> Figure:
    """Wrap every axes' title and x label to the axes' width, its y label to its height,
    and the figure's title to the figure's width, so that no label runs off the canvas at
    a column's width. Returns ``fig``."""
    w, h = fig.get_figwidth() * 72, fig.get_figheight() * 72
    for ax in fig.axes:
        if ax.get_label() == "<colorbar>":
            lab = ax.get_ylabel()
            if lab:
                ax.set_ylabel(fill(lab, 0.8 * h * ax.get_position().height,
                                   ax.yaxis.label.get_fontsize()))
            continue
        pos = ax.get_position()
        for text in (ax.title, ax._left_title, ax.xaxis.label):
            if text.get_text():
                text.set_text(fill(text.get_text(), 0.95 * w * pos.width, text.get_fontsize()))
        if ax.get_ylabel():
            ax.set_ylabel(fill(ax.get_ylabel(), 0.9 * h * pos.height,
                               ax.yaxis.label.get_fontsize()))
    if fig._suptitle is not None:
        fig._suptitle.set_text(fill(fig._suptitle.get_text(), 0.95 * w,
                                    fig._suptitle.get_fontsize()))
    return fig
