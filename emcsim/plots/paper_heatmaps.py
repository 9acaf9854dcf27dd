"""Heat maps of the paper's evaluation (Fig. 6, Fig. 7), built from sweep records.

Both read the E-MPC episodes of a :func:`emcsim.load_results` frame. Each heat map is one
:class:`matplotlib.image.AxesImage` whose array is the plotted matrix (rows and columns
in the order documented per function; ``imshow`` with ``origin="upper"`` for Fig. 6, so
row 0 is the top row, and ``origin="lower"`` for Fig. 7, so row 0 is the bottom row), with
one annotation per cell (``gid="value"``, row-major). The minimum of Fig. 6 is outlined by
a rectangle with ``gid="minimum"``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from emcsim.experiments.stats import wilson
from emcsim.plots.style import PAGE_IN, TEXT_PT, fits, new_figure, styled

__all__ = ["fig6_heatmap", "fig7_heatmaps", "heat_matrix", "sojourn_time", "sort_loads"]

BETA, OMEGA = "prior.beta", "prior.omega"
SERVERS, LAMBDA, MU = "network.n_servers", "network.load_lambda", "network.load_mu"


def sojourn_time(lam: float, mu: float) -> float:
    """Mean M/M/1 sojourn time ``1 / (mu - lambda)`` (paper eq. for IV-E); inf if unstable."""
    return 1.0 / (mu - lam) if mu > lam else math.inf


def sort_loads(pairs: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    """``(lambda, mu)`` pairs by ascending mean sojourn time, unstable queues last.

    Examples
    --------
    >>> sort_loads([(10, 100), (80, 100), (100, 500)])
    [(100.0, 500.0), (10.0, 100.0), (80.0, 100.0)]
    """
    return sorted(((float(a), float(b)) for a, b in pairs),
                  key=lambda p: (sojourn_time(*p), p))


def _require(df: pd.DataFrame, columns: tuple[str, ...]) -> None:
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise ValueError(f"the frame lacks column(s) {missing}")


def heat_matrix(df: pd.DataFrame, rows: str | list[str], cols: str | list[str],
                row_keys: list, col_keys: list,
                stat: Callable[[pd.DataFrame], float]) -> np.ndarray:
    """``stat`` of the episodes of every (row key, column key), NaN where there are none.

    ``rows`` / ``cols`` name one column or several (then the keys are tuples).
    """
    out = np.full((len(row_keys), len(col_keys)), np.nan)
    rcols = [rows] if isinstance(rows, str) else list(rows)
    ccols = [cols] if isinstance(cols, str) else list(cols)
    for key, g in df.groupby(rcols + ccols, sort=False):
        r, c = key[:len(rcols)], key[len(rcols):]
        r = r[0] if isinstance(rows, str) else tuple(float(x) for x in r)
        c = c[0] if isinstance(cols, str) else tuple(float(x) for x in c)
        if r in row_keys and c in col_keys:
            out[row_keys.index(r), col_keys.index(c)] = stat(g)
    return out


def _mean_valid_cost(g: pd.DataFrame) -> float:
    ok = g[g["valid"].astype(bool)]["cost_to_go"].to_numpy(dtype=float)
    return float(ok.mean()) if len(ok) else math.nan


def _pof(g: pd.DataFrame) -> float:
    fails = int((~g["valid"].astype(bool)).sum())
    return wilson(fails, len(g)).estimate


def _draw(ax: Axes, mat: np.ndarray, origin: str, cmap: str, fmt: str, label: str,
          vmin: float | None = None, vmax: float | None = None,
          not_run: Sequence[int] = (), cell_pt: float | None = None) -> bool:
    """``mat`` as a heat map, every cell labelled when its value fits a cell ``cell_pt``
    points wide (else the colour alone carries it, and this returns False); the rows in
    ``not_run`` (never run) hatched grey and marked so (told apart from a cell whose
    episodes were all failures, "–")."""
    im = ax.imshow(np.ma.masked_invalid(mat), origin=origin, cmap=cmap, aspect="auto",
                   vmin=vmin, vmax=vmax)
    lo, hi = im.norm.vmin, im.norm.vmax  # the colour scale, fixed or from the data
    mid = 0.5 * (lo + hi) if lo is not None and hi is not None else 0.0
    values = fits([format(v, fmt) for v in mat.ravel() if np.isfinite(v)], cell_pt)
    for i in range(mat.shape[0]):
        if i in not_run:
            ax.add_patch(Rectangle((-0.5, i - 0.5), mat.shape[1], 1.0, facecolor="0.92",
                                   edgecolor="0.55", hatch="////", lw=0.0, gid="not-run"))
            ax.text((mat.shape[1] - 1) / 2, i, "not run", ha="center", va="center",
                    fontsize=TEXT_PT, color="0.3", gid="not-run-label",
                    bbox={"boxstyle": "round,pad=0.15", "fc": "0.92", "ec": "none"})
            continue
        for j in range(mat.shape[1] if values else 0):
            v = mat[i, j]
            text = "–" if not np.isfinite(v) else format(v, fmt)
            dark = np.isfinite(v) and v > mid
            ax.text(j, i, text, ha="center", va="center", fontsize=TEXT_PT, gid="value",
                    color="white" if dark else "black")
    cbar = ax.figure.colorbar(im, ax=ax, shrink=0.9, pad=0.02)
    cbar.set_label(label)
    return values


def _mpc_note(df: pd.DataFrame) -> str:
    mpc = df[df["controller"] == "mpc"]
    if mpc.empty:
        return ""
    return f"MPC: cost {_mean_valid_cost(mpc):.0f}, PoF {_pof(mpc):.2f}"


@styled
def fig6_heatmap(df: pd.DataFrame, title: str = "Localized observation histories",
                 width_in: float = PAGE_IN) -> Figure:
    """Fig. 6: mean E-MPC cost-to-go over beta (rows) x Omega (columns).

    Parameters
    ----------
    df : pandas.DataFrame
        Episodes with ``prior.beta`` and ``prior.omega`` axis columns.
    title : str

    Returns
    -------
    matplotlib.figure.Figure
        One heat map: rows beta descending (1.0 on top, as in the paper), columns Omega
        ascending; cell value the mean cost-to-go of the valid E-MPC episodes (NaN: none
        valid); the smallest value outlined (``gid="minimum"``) and its label bold.
    """
    _require(df, (BETA, OMEGA, "controller", "valid", "cost_to_go"))
    empc = df[df["controller"] == "empc"]
    if empc.empty:
        raise ValueError("fig6_heatmap: the frame has no E-MPC episodes")
    betas = sorted({float(b) for b in empc[BETA]}, reverse=True)
    omegas = sorted({int(o) for o in empc[OMEGA]})
    e = empc.assign(**{BETA: empc[BETA].astype(float), OMEGA: empc[OMEGA].astype(int)})
    mat = heat_matrix(e, BETA, OMEGA, betas, omegas, _mean_valid_cost)
    fig = new_figure(width_in, 0.3 * len(betas) + 1.9 + 0.2 * (width_in < 5))
    ax = fig.add_subplot()
    shown = _draw(ax, mat, "upper", "YlOrRd", ".0f", "mean cost-to-go,\nvalid E-MPC episodes",
                  cell_pt=(width_in - 1.6) * 72 / max(len(omegas), 1))
    ax.set_xticks(range(len(omegas)), [str(o) for o in omegas])
    ax.set_yticks(range(len(betas)), [f"{b:g}" for b in betas])
    if len(omegas) * 4.5 * TEXT_PT > width_in * 72 * 0.75:
        ax.tick_params(axis="x", labelrotation=90)
    ax.set_xlabel("Ω, prior runs collected")
    ax.set_ylabel("β, empirical weight")
    if np.isfinite(mat).any():
        i, j = np.unravel_index(int(np.nanargmin(mat)), mat.shape)
        ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1.0, 1.0, fill=False, edgecolor="blue",
                               linewidth=2.5, gid="minimum"))
        ax.texts[i * len(omegas) + j].set_fontweight("bold")
        best = f"minimum {mat[i, j]:.0f} at β={betas[i]:g}, Ω={omegas[j]}"
    else:
        best = "no valid episode"
    note = _mpc_note(df)
    narrow = "" if shown else "; values by colour only at this width"
    ax.set_title(_wrap(f"{title}\n{best}" + (f"; {note}" if note else "") + narrow,
                       width_in))
    return fig


def _wrap(text: str, width_in: float) -> str:
    import textwrap

    chars = int(width_in * 72 / (TEXT_PT * 1.05 * 0.56))
    return "\n".join(textwrap.fill(line, chars) for line in text.split("\n"))


@styled
def fig7_heatmaps(df: pd.DataFrame, title: str = "Multi-agent scenario",
                  width_in: float = PAGE_IN,
                  n_values: Sequence[int] | None = None) -> Figure:
    """Fig. 7: E-MPC cost-to-go and probability of failure over N x (lambda, mu).

    Parameters
    ----------
    df : pandas.DataFrame
        Episodes with ``network.n_servers``, ``network.load_lambda`` and
        ``network.load_mu`` columns.
    title : str

    Returns
    -------
    matplotlib.figure.Figure
        Two heat maps, (a) the mean cost-to-go of the valid E-MPC episodes and (b) the
        PoF (failed share of the E-MPC episodes, the Wilson estimate); rows N ascending
        (``origin="lower"``: row 0 at the bottom), columns the ``(lambda, mu)`` pairs by
        ascending mean sojourn time ``1 / (mu - lambda)`` (:func:`sort_loads`), unstable
        queues last. ``n_values``: the sweep's N axis; a row without episodes is drawn
        "not run" (grey, hatched) and the title names it, so no row is dropped unseen.
    """
    _require(df, (SERVERS, LAMBDA, MU, "controller", "valid", "cost_to_go"))
    empc = df[df["controller"] == "empc"]
    if empc.empty:
        raise ValueError("fig7_heatmaps: the frame has no E-MPC episodes")
    e = empc.assign(**{SERVERS: empc[SERVERS].astype(int), LAMBDA: empc[LAMBDA].astype(float),
                       MU: empc[MU].astype(float)})
    ran = set(e[SERVERS].tolist())
    ns = sorted(ran | {int(n) for n in (n_values or ())})
    not_run = [i for i, n in enumerate(ns) if n not in ran]
    loads = sort_loads(set(zip(e[LAMBDA], e[MU], strict=True)))
    labels = []
    for lam, mu in loads:
        w = sojourn_time(lam, mu)
        labels.append(f"({lam:g}, {mu:g})\n" + ("unstable" if math.isinf(w)
                                                 else f"{1000 * w:.1f} ms"))
    stacked = width_in < 5.0 or len(loads) > 5
    panel_h = 0.3 * len(ns) + 1.5
    fig = new_figure(width_in, (2 * panel_h if stacked else panel_h) + 0.5)
    axes = fig.subplots(2, 1) if stacked else fig.subplots(1, 2)
    panels = ((_mean_valid_cost, "YlOrRd", ".0f", "mean cost-to-go,\nvalid E-MPC episodes",
               "(a) cost-to-go", None, None),
              (_pof, "Purples", ".2f", "PoF (E-MPC)", "(b) probability of failure", 0.0, 1.0))
    per_col = (width_in - 1.4) * 72 / max(len(loads), 1) / (1 if stacked else 2)
    for ax, (stat, cmap, fmt, label, name, lo, hi) in zip(axes, panels, strict=True):
        mat = heat_matrix(e, SERVERS, [LAMBDA, MU], ns, loads, stat)
        shown = _draw(ax, mat, "lower", cmap, fmt, label, lo, hi, not_run, cell_pt=per_col)
        ax.set_xticks(range(len(loads)), labels)
        if per_col < 5.5 * TEXT_PT:  # "(100, 500)" does not fit its column: upright
            ax.tick_params(axis="x", labelrotation=90)
        ax.set_yticks(range(len(ns)), [str(n) for n in ns])
        ax.set_xlabel("(λ, μ) background load (1/s),\nby mean sojourn time")
        ax.set_ylabel("N, edge servers")
        ax.set_title(name if shown else f"{name} (values by colour only at this width)",
                     loc="left")
    note = _mpc_note(df)
    gone = "" if not not_run else "; not run: N = " + ", ".join(str(ns[i]) for i in not_run)
    fig.suptitle(_wrap(title + (f" ({note})" if note else "") + gone, width_in))
    return fig
