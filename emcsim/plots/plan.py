"""The capacity plan as a figure: the table drawn, decision by decision.

:func:`plan_heatmap` draws a :class:`~emcsim.planning.result.PlanResult` as two heat maps
N x load (loads in the plan's order): (a) the E-MPC cost-to-go, coloured by the upper bound
of its interval (the bound that decides feasibility) and labelled mean / upper bound; (b) the
probability of failure, coloured by its upper Wilson bound and labelled the same way. Every
evaluated cell carries its decision (``ok`` feasible, ``x`` infeasible, ``?`` undecided);
cells the search did not evaluate are grey and marked ``not run``; cells without two valid
episodes say ``no valid``. The frontier is the plan's answer: a red step line
(``gid="frontier"``) along the lower edge of each load's answer, a box on the answer cell,
and "none" or "undecided" above a load without one. The title gives the SLA, the absolute
cost limit per map, the confidence and the replications.
"""

from __future__ import annotations

import math
import textwrap

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from emcsim.planning.result import PlanResult
from emcsim.planning.verdict import FEASIBLE, INFEASIBLE, TOLERANCE

__all__ = ["answer_spans", "frontier_levels", "plan_heatmap"]

MARK = {FEASIBLE: "ok", INFEASIBLE: "x", TOLERANCE: "~", "undecided": "?"}

#: The narrowest figure, inches: two panel titles and their colour bars side by side.
MIN_WIDTH_IN = 7.0

#: The title's font size, points; its lines wrap to the figure's width.
TITLE_PT = 8


def frontier_levels(result: PlanResult) -> list[float]:
    """The frontier's height per load (the answer's row index; ``len(N)`` without one)."""
    ns = list(result.n_values)
    return [float(len(ns) if ld.answer is None else ns.index(ld.answer))
            for ld in result.loads]


def answer_spans(result: PlanResult) -> list[tuple[float, float] | None]:
    """Each load's interval for the fewest N meeting the SLA as row indices ``(low,
    high)`` (``high = len(N)``: above the grid; None: status "none")."""
    ns = list(result.n_values)
    out = []
    for ld in result.loads:
        if ld.status == "none" or ld.answer_low is None:
            out.append(None)
            continue
        hi = len(ns) if ld.answer_high is None else ns.index(ld.answer_high)
        out.append((float(ns.index(ld.answer_low)), float(hi)))
    return out


def plan_heatmap(result: PlanResult) -> Figure:
    """Draw ``result`` (see the module docstring)."""
    ns, loads = list(result.n_values), result.loads
    k, nl = len(ns), len(loads)
    vals = np.full((2, k, nl), np.nan)
    text = [[["" for _ in range(nl)] for _ in range(k)] for _ in range(2)]
    ran = np.zeros((k, nl), dtype=bool)
    for j, ld in enumerate(loads):
        for c in ld.cells:
            i = ns.index(c.n_servers)
            ran[i, j] = True
            v = c.verdict
            mark = MARK.get(v.decision, "?")
            if math.isnan(v.cost.high):
                text[0][i][j] = f"{mark}\nno valid"
            else:
                vals[0, i, j] = v.cost.high
                text[0][i][j] = f"{mark} {v.cost.estimate:.0f}\n<= {v.cost.high:.0f}"
            vals[1, i, j] = v.pof.high
            text[1][i][j] = f"{mark} {v.pof.estimate:.2f}\n<= {v.pof.high:.2f}"
    width = max(MIN_WIDTH_IN, 4.0 + 1.5 * nl)  # one load column still holds both titles
    fig = Figure(figsize=(width, 0.55 * k + 3.4), layout="constrained")
    xs = np.arange(nl)
    level = np.array(frontier_levels(result)) - 0.5
    pct = f"{result.level:.2%}"
    labels = (f"E-MPC mean cost-to-go, upper t-bound (at most {pct})",
              f"E-MPC PoF, upper Wilson bound (at most {pct})")
    titles = ("(a) cost-to-go: mean <= upper bound", "(b) probability of failure")
    for p, ax in enumerate(fig.subplots(1, 2)):
        im = ax.imshow(np.ma.masked_invalid(vals[p]), origin="lower", aspect="auto",
                       cmap=("viridis", "magma")[p], vmin=0 if p else None,
                       vmax=1 if p else None)
        cbar = fig.colorbar(im, ax=ax)
        cbar.set_label(labels[p], fontsize=8)
        for (i, j), done in np.ndenumerate(ran):
            if not done:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, facecolor="0.85",
                                       edgecolor="0.7", hatch="///", lw=0.5))
                ax.text(j, i, "not run", ha="center", va="center", fontsize=6,
                        color="0.4")
                continue
            v = vals[p, i, j]
            dark = not np.isnan(v) and im.norm(v) < 0.55
            ax.text(j, i, text[p][i][j], ha="center", va="center", fontsize=6.5,
                    color="w" if dark else "k", gid="cell")
        ax.step(np.r_[xs - 0.5, xs[-1] + 0.5], np.r_[level, level[-1]], where="post",
                color="red", lw=2, gid="frontier")
        for j, span in enumerate(answer_spans(result)):  # the answer's interval
            if span is not None:
                ax.plot([j + 0.42, j + 0.42], [span[0] - 0.4, min(span[1], k - 0.6) + 0.4],
                        color="red", lw=3, alpha=0.6, solid_capstyle="butt",
                        gid="answer_interval")
        for j, ld in enumerate(loads):
            if ld.answer is None:
                ax.text(j, k - 0.45, "none" if ld.status == "none" else "undecided",
                        ha="center", va="bottom", color="red", fontsize=8)
            else:
                ax.add_patch(Rectangle((j - 0.5, ns.index(ld.answer) - 0.5), 1, 1,
                                       fill=False, edgecolor="red", lw=2))
                if ld.status != "met":
                    ax.text(j, ns.index(ld.answer) + 0.45, ld.status, ha="center",
                            va="top", color="red", fontsize=6)
        ax.set_xticks(xs, [f"{result.label(ld.load)}\n{ld.load.sojourn_ms:.2g} ms"
                           if result.mm1_axis else result.label(ld.load) for ld in loads],
                      fontsize=7, rotation=30)
        ax.set(yticks=range(k), yticklabels=[str(n) for n in ns], title=titles[p],
               ylim=(-0.5, k + 0.3), ylabel="servers N",
               xlabel="load" + (" (lambda, mu),\nM/M/1 mean sojourn" if result.mm1_axis
                                else ""))
        ax.title.set_fontsize(9)
    s = result.schedule
    lim = ", ".join(f"{result.place(m)}: {v:.0f}" for m, v in result.limits().items())
    head = [result.sla.describe(),
            f"cost limit {lim}; {result.where()}; replications "
            f"{s.describe()}, {result.episodes} E-MPC episodes",
            f"red: N* (box, step line) and the interval holding the fewest N meeting the "
            f"SLA with {result.confidence:.0%} (bar); ok feasible, x infeasible, "
            "~ within tolerance, ? undecided"]
    chars = int(width * 72 / (TITLE_PT * 0.62))  # a character of DejaVu Sans at most
    fig.suptitle("\n".join(textwrap.fill(line, chars) for line in head), fontsize=TITLE_PT)
    return fig
