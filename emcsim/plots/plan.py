"""The capacity plan as a figure: the table drawn, decision by decision.

:func:`plan_heatmap` draws a :class:`~emcsim.planning.result.PlanResult` as two heat maps
N x load (loads in the plan's order), readable at a paper's column (3.5 in, the panels one
above the other) and at its page (7 in, side by side), no text under 8 pt:

- (a) the cost: each evaluated cell coloured by the upper bound of E-MPC's cost interval
  (the bound that decides feasibility) relative to the cell's limit, in percent, on a
  diverging scale centred on the limit (blue below, red above); the colour bar marks the
  limit. The cell reads its cost mark, mean and upper bound.
- (b) the probability of failure, coloured by its upper Wilson bound on a scale centred on
  ``max_pof`` (marked on the colour bar), or on a plain scale when the SLA has none.

A cell's mark is its decision *on that panel's criterion* (``ok`` met, ``x`` missed, ``~``
within the tolerance of the limit, ``?`` undecided: the interval straddles the limit), by
the planner's own rule (:func:`emcsim.planning.verdict.look` on the cost's margin over the
limit, paired where the limit is relative, and on the PoF), so the PoF panel never marks a
cell that failed on cost, and no panel shows another decision than the table. Undecided
cells are hatched; cells the search never evaluated are light grey,
outlined with dots and marked ``–``; cells without two valid episodes say ``no valid``. A
legend names them. The frontier is the plan's answer: a step line (``gid="frontier"``)
along the lower edge of each load's answer and a box on the answer cell
(``gid="answer"``); a bar in the answer's column spans the interval that holds the fewest N
meeting the SLA at the plan's confidence (``gid="answer_interval"``, :func:`answer_spans`);
each load's tick label says its answer and interval (``N* = 20 [10, 20]``, ``none`` or
``undecided``). The x axis names what the load is (cars K, the background load (λ, μ), or
both). The title gives the SLA, the limits per map, where and the replications.

The drawing of one cell (:func:`draw_cell`) and of one load's answer (:func:`draw_answer`)
are small functions of their own, so that what a cell or an answer shows can grow (an
answer's interval) without touching the rest.
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass

import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import Normalize, TwoSlopeNorm
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from matplotlib.ticker import FuncFormatter, MaxNLocator

from emcsim.experiments.stats import Interval
from emcsim.planning.result import LoadAnswer, PlanResult
from emcsim.planning.verdict import FEASIBLE, INFEASIBLE, TOLERANCE, look
from emcsim.plots.style import PAGE_IN, TEXT_PT, new_figure, styled

__all__ = ["ANSWER_COLOUR", "CellView", "answer_spans", "cell_mark", "draw_answer",
           "draw_cell", "frontier_levels", "load_axis_label", "load_label", "plan_heatmap"]

#: The marks of a cell on one criterion.
MARK = {FEASIBLE: "ok", INFEASIBLE: "x", TOLERANCE: "~", "undecided": "?"}
#: The answer's colour (frontier, box).
ANSWER_COLOUR = "black"
_HATCH = "////"
_NOT_RUN = "0.93"


@dataclass(frozen=True)
class CellView:
    """What one panel shows of one evaluated cell: the criterion's interval, its limit
    (NaN when the SLA has none), and the mark of that criterion alone."""

    interval: Interval
    limit: float
    mark: str
    relative: bool  # coloured as percent of the limit (cost), or absolute (PoF)
    #: the upper bound of (value - limit), as decided (the paired margin of a relative
    #: limit); NaN: the interval's upper bound minus the limit
    margin_high: float = math.nan

    @property
    def colour_value(self) -> float:
        """The value the colour shows: the upper bound over the limit (percent of the limit
        for the cost), or the upper bound itself without a limit."""
        hi = self.interval.high
        if math.isnan(hi):
            return math.nan
        if math.isnan(self.limit):
            return hi
        over = self.margin_high if not math.isnan(self.margin_high) else hi - self.limit
        return 100.0 * over / self.limit if self.relative else over


def cell_mark(iv: Interval, limit: float | None, eps: float = 0.0,
              margin: Interval | None = None) -> str:
    """The decision of one criterion by the planner's rule
    (:func:`emcsim.planning.verdict.look`): on ``margin`` (value - limit, as the planner
    tested it) when given, else on ``iv - limit``; ``eps`` its tolerance. Without a limit:
    met (nothing to meet); an open interval: undecided."""
    if limit is None or math.isnan(limit):
        return FEASIBLE if limit is None else "undecided"
    if margin is not None and not math.isnan(margin.high):
        lo, hi, est = margin.low, margin.high, margin.estimate
    else:
        lo, hi, est = iv.low - limit, iv.high - limit, iv.estimate - limit
    d = look(lo, hi, est, 0.0 if math.isnan(eps) else eps, False)
    return d if d in MARK else "undecided"


def frontier_levels(result: PlanResult) -> list[float]:
    """The frontier's height per load (the answer's row index; ``len(N)`` without one)."""
    ns = list(result.n_values)
    return [float(len(ns) if ld.answer is None else ns.index(ld.answer))
            for ld in result.loads]


def load_label(result: PlanResult, ld: LoadAnswer) -> str:
    """A load as a tick label: ``K = 4``, ``30 cars/min``, ``(50, 300)``, several, or
    ``none`` (no background load on the M/M/1 axis); never a sojourn of 0 ms."""
    load = ld.load
    parts = []
    if result.cars_axis:
        parts.append(f"K = {load.agents}")
    if result.flows_axis:
        parts.append(f"{load.flow:g} cars/min")
    if result.mm1_axis or not parts:
        if load.lam > 0:
            w = load.sojourn_ms
            parts.append(f"({load.lam:g}, {load.mu:g})"
                         + ("\nunstable" if math.isinf(w) else f"\n{w:.2g} ms"))
        else:
            parts.append("no load" if result.mm1_axis else "scenario load")
    return "\n".join(parts)


def load_axis_label(result: PlanResult) -> str:
    """What the x axis's loads are."""
    cars, mm1 = result.cars_axis, result.mm1_axis
    if result.flows_axis:
        return "load: traffic flow (cars/min)" + (", background (λ, μ) (1/s)" if mm1 else "")
    if cars and mm1:
        return "load: cars K, background (λ, μ) (1/s)"
    if cars:
        return "load: explicit cars K"
    if mm1:
        return "background load (λ, μ) (1/s), M/M/1 sojourn"
    return "load"


def answer_spans(result: PlanResult) -> list[tuple[float, float] | None]:
    """Each load's interval for the fewest N meeting the SLA as row indices ``(low,
    high)`` (``high = len(N)``: above the grid; None: status "none" or no interval)."""
    ns = list(result.n_values)
    out: list[tuple[float, float] | None] = []
    for ld in result.loads:
        low = getattr(ld, "answer_low", None)
        if ld.status == "none" or low is None:
            out.append(None)
            continue
        high = getattr(ld, "answer_high", None)
        out.append((float(ns.index(low)), float(len(ns) if high is None else ns.index(high))))
    return out


def _answer_text(result: PlanResult, ld: LoadAnswer) -> str:
    if ld.answer is None:
        return "none" if ld.status == "none" else "undecided"
    text = f"N* = {ld.answer}"
    if getattr(ld, "answer_low", None) is not None:
        text += "\n" + ld.interval(result.n_values)
    return text + ("" if ld.status == "met" else f"\n({ld.status})")


def draw_cell(ax: Axes, i: int, j: int, view: CellView | None, norm: Normalize, cmap,
              text: str) -> None:
    """One cell at row ``i``, column ``j``: the colour, the hatch of an undecided cell, the
    text; ``view`` None: a cell the search never evaluated."""
    if view is None:
        ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, facecolor=_NOT_RUN,
                               edgecolor="0.55", ls=":", lw=0.8, gid="not-run"))
        ax.text(j, i, "–", ha="center", va="center", fontsize=TEXT_PT, color="0.45",
                gid="cell")
        return
    v = view.colour_value
    face = "0.8" if math.isnan(v) else cmap(norm(v))
    ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, facecolor=face, edgecolor="white",
                           lw=0.8, gid="cell-face"))
    if view.mark == "undecided":
        ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, facecolor="none", edgecolor="0.15",
                               hatch=_HATCH, lw=0.0, gid="undecided"))
    dark = not math.isnan(v) and abs(norm(v) - 0.5) > 0.32
    ax.text(j, i, text, ha="center", va="center", fontsize=TEXT_PT, linespacing=1.05,
            color="white" if dark else "black", gid="cell",
            bbox={"boxstyle": "round,pad=0.12", "fc": face, "ec": "none", "alpha": 0.85}
            if view.mark == "undecided" else None)


def draw_answer(ax: Axes, j: int, ld: LoadAnswer, ns: list[int],
                span: tuple[float, float] | None = None) -> None:
    """One load's answer: a box on its cell (none without one), and the bar of the
    interval that holds the fewest N meeting the SLA (``span``, rows; above the grid: up to
    its top edge)."""
    if ld.answer is not None:
        ax.add_patch(Rectangle((j - 0.5, ns.index(ld.answer) - 0.5), 1, 1, fill=False,
                               edgecolor=ANSWER_COLOUR, lw=2.0, gid="answer", zorder=4))
    if span is not None:
        top = min(span[1], len(ns) - 1) + 0.45
        ax.plot([j + 0.43, j + 0.43], [span[0] - 0.45, top], color=ANSWER_COLOUR, lw=3.0,
                alpha=0.55, solid_capstyle="butt", gid="answer_interval", zorder=4.5)


def _views(result: PlanResult) -> tuple[dict, dict]:
    """Per panel, (row, column) -> CellView of every evaluated cell."""
    ns = list(result.n_values)
    max_pof = result.sla.max_pof
    cost, pof = {}, {}
    for j, ld in enumerate(result.loads):
        for c in ld.cells:
            i, v = ns.index(c.n_servers), c.verdict
            margin = getattr(v, "margin", None)
            mark = cell_mark(v.cost, v.limit, getattr(v, "tolerance", 0.0), margin)
            cost[i, j] = CellView(v.cost, v.limit, mark, True,
                                  math.nan if margin is None else margin.high)
            p = "" if max_pof is None else cell_mark(v.pof, max_pof)  # no limit: no mark
            pof[i, j] = CellView(v.pof, math.nan if max_pof is None else max_pof,
                                 "undecided" if p == TOLERANCE else p, False)
    return cost, pof


def _norm(views: dict, centred: bool) -> Normalize:
    vals = np.array([v.colour_value for v in views.values()], dtype=float)
    vals = vals[np.isfinite(vals)]
    if not centred:
        return Normalize(0.0, max(1e-9, float(vals.max()) if vals.size else 1.0))
    bound = float(np.max(np.abs(vals))) if vals.size else 1.0
    bound = max(bound, 1e-9)
    return TwoSlopeNorm(vcenter=0.0, vmin=-bound, vmax=bound)


def _confidence(result: PlanResult) -> float:
    c = getattr(result, "confidence", None)
    return float(c) if isinstance(c, int | float) else result.sla.confidence


def _cost_text(view: CellView) -> str:
    iv = view.interval
    if math.isnan(iv.high):
        return f"{MARK[view.mark]}\nno valid"
    return f"{MARK[view.mark]} {iv.estimate:.0f}\n≤{iv.high:.0f}"


def _pof_text(view: CellView) -> str:
    iv = view.interval
    mark = f"{MARK[view.mark]} " if view.mark else ""
    return f"{mark}{iv.estimate:.2f}\n≤{iv.high:.2f}"


@styled
def plan_heatmap(result: PlanResult, width_in: float | None = None) -> Figure:
    """Draw ``result`` (see the module docstring), ``width_in`` wide (default: a page,
    7 in, the panels side by side; under 5 in they stand one above the other)."""
    ns, loads = list(result.n_values), result.loads
    k, nl = len(ns), len(loads)
    width = PAGE_IN if width_in is None else width_in
    stacked = width < 5.0
    col_in = 0.78  # a cell's side: two lines of 8 pt text and a mark
    panel_w = width if stacked else width / 2
    panel_w = max(panel_w, nl * col_in + 1.6)
    width = panel_w if stacked else max(width, 2 * panel_w)
    row_in = 0.36
    head_lines = 4 if stacked else 3
    panel_h = k * row_in + 1.35
    height = (2 * panel_h if stacked else panel_h) + 0.75 + 0.14 * head_lines * 2.2
    fig = new_figure(width, height)
    axes = fig.subplots(2, 1) if stacked else fig.subplots(1, 2)
    cost, pof = _views(result)
    pct = f"{result.level:.2%}"
    has_pof = result.sla.max_pof is not None
    panels = (
        (cost, True, "RdBu_r", _cost_text, "(a) E-MPC cost-to-go: mean, ≤ upper bound",
         f"upper {pct} bound − limit\n(% of the limit)"),
        (pof, has_pof, "RdBu_r" if has_pof else "magma_r", _pof_text,
         "(b) probability of failure: PoF, ≤ upper bound",
         f"upper {pct} Wilson bound" + (" − max PoF" if has_pof else "")),
    )
    xs = np.arange(nl)
    level = np.array(frontier_levels(result)) - 0.5
    ticks = [f"{load_label(result, ld)}\n{_answer_text(result, ld)}" for ld in loads]
    spans = answer_spans(result)
    for ax, (views, centred, cname, text, title, clabel) in zip(axes, panels, strict=True):
        import matplotlib

        cmap = matplotlib.colormaps[cname]
        norm = _norm(views, centred)
        for i in range(k):
            for j in range(nl):
                view = views.get((i, j))
                draw_cell(ax, i, j, view, norm, cmap, text(view) if view else "")
        for j, ld in enumerate(loads):
            draw_answer(ax, j, ld, ns, spans[j])
        ax.step(np.r_[xs - 0.5, xs[-1] + 0.5], np.r_[level, level[-1]], where="post",
                color=ANSWER_COLOUR, lw=1.4, gid="frontier", zorder=5)
        ax.set_xlim(-0.5, nl - 0.5)
        ax.set_ylim(-0.5, k - 0.5)  # no band above the top row
        ax.set_xticks(xs, ticks)
        ax.set_yticks(range(k), [str(n) for n in ns])
        ax.set_ylabel("servers N")
        ax.set_xlabel(load_axis_label(result))
        ax.set_title(title, loc="left")
        ax.tick_params(length=0)
        for s in ax.spines.values():
            s.set_visible(False)
        sm = matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap)
        cbar = fig.colorbar(sm, ax=ax, fraction=0.08, pad=0.02)
        cbar.set_label(clabel)
        if centred:  # the limit on the colour bar: a line, and its tick reads "limit"
            cbar.set_ticks(MaxNLocator(4, symmetric=True).tick_values(norm.vmin, norm.vmax))
            cbar.ax.set_ylim(norm.vmin, norm.vmax)
            cbar.ax.yaxis.set_major_formatter(FuncFormatter(
                lambda v, _: "limit" if abs(v) < 1e-12 else f"{v:+.3g}"))
            cbar.ax.axhline(0.0, color="black", lw=1.6, gid="limit")
    handles = [Patch(facecolor="white", edgecolor="0.15", hatch=_HATCH,
                     label="? undecided (ok met, x missed, ~ within tolerance)"),
               Patch(facecolor=_NOT_RUN, edgecolor="0.55", ls=":", label="– not evaluated"),
               Patch(facecolor="none", edgecolor=ANSWER_COLOUR, lw=2.0,
                     label="answer N*, frontier"),
               Line2D([], [], color=ANSWER_COLOUR, lw=3.0, alpha=0.55,
                      label=f"fewest N meeting the SLA, {_confidence(result):.0%}")]
    fig.legend(handles=handles, loc="outside lower center", ncols=1 if stacked else 2,
               fontsize=TEXT_PT, handlelength=1.6)
    s = result.schedule
    lim = ", ".join(f"{result.reference_name(m)}: {v:.0f}"
                    for m, v in result.limits().items())
    head = [result.sla.describe(),
            f"cost limit {lim}; {result.where()}; replications {s.describe()}, "
            f"{result.episodes} E-MPC episodes"]
    chars = int(width * 72 / (TEXT_PT * 0.56))  # DejaVu Sans: about 0.56 em a character
    fig.suptitle("\n".join(textwrap.fill(line, chars) for line in head), fontsize=TEXT_PT)
    return fig
