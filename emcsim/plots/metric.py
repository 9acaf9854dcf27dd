"""Any metric against any axis (``emcsim plot --x ... --y ...``), from a results frame.

:func:`metric_table` reduces a :func:`emcsim.load_results` frame to one estimate with its
interval per (hue, controller, x): the mean of a numeric column over the *valid* episodes
(a failed episode's cost stops where it failed; ``all_episodes=True`` keeps them) with a
Student-t interval, or, for ``valid`` and the derived ``pof`` (1 - valid), the proportion
with a Wilson interval. ``paired=True`` gives E-MPC - MPC per seed instead (the two
controllers run on common seeds: pairs are matched by sweep, cell and replication, both
valid for a numeric metric), with the paired t-interval. :func:`metric_plot` draws it (one
line per hue value and controller, intervals as error bars; a numeric x on a numeric axis,
anything else as categories), :func:`metric_heatmap` a metric over two axes. An axis may be
a multi-field key (``network.load_lambda,network.load_mu``): its values are the tuples.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.colors import TwoSlopeNorm
from matplotlib.figure import Figure

from emcsim.experiments.stats import Interval, mean_ci, paired_difference, wilson
from emcsim.plots.style import COLUMN_IN, fits, new_figure, styled

__all__ = ["DERIVED", "column_label", "metric_heatmap", "metric_plot", "metric_table",
           "plottable_columns"]

#: Metrics computed from a column: name -> (column, meaning).
DERIVED = {"pof": ("valid", "probability of failure")}
_CONTROLLERS = {"mpc": "MPC", "empc": "E-MPC"}
_STYLE = {"mpc": "--", "empc": "-", "paired": "-"}
_MARK = {"mpc": "s", "empc": "o", "paired": "D"}
#: Short axis labels of the usual columns (others: the data dictionary's meaning).
SHORT = {
    "cost_to_go": "cost-to-go", "pof": "probability of failure", "valid": "success rate",
    "network.n_servers": "servers N", "network.capacities": "capacity c (samples/period)",
    "network.latency": "latency setting δ", "network.availability": "availability p",
    "network.load_lambda": "λ (1/s)", "network.load_mu": "μ (1/s)",
    "network.load_lambda,network.load_mu": "background load (λ, μ) (1/s)",
    "network.agents": "cars K", "world.map_id": "map", "prior.beta": "β", "prior.omega": "Ω",
    "mpc.c": "agent samples c", "ticks": "ticks (10 ms)", "edge_samples": "edge samples",
    "replies_in_time": "replies in time", "path_length_m": "path length (m)",
    "rtt_mean_s": "mean RTT (s)", "fleet.cost_mean": "fleet mean cost-to-go",
    "fleet.pof": "fleet PoF", "fleet.cost_p95": "fleet p95 cost-to-go",
}


def plottable_columns(df: pd.DataFrame) -> list[str]:
    """The columns an axis or a metric may name (the derived metrics included)."""
    return [*df.columns, *DERIVED]


def column_label(name: str) -> str:
    """A column as an axis label: short for the usual ones, else its data dictionary
    meaning and unit."""
    if name in SHORT:
        return SHORT[name]
    from emcsim.experiments.columns import results_columns

    for group in ("scenario", "record", "fleet"):
        for c in results_columns()[group]:
            if c.name == name:
                unit = "" if c.unit.startswith("-") or c.unit == "bool" else f" ({c.unit})"
                return f"{name}{unit}"
    return name


def _fields(spec: str) -> list[str]:
    return [f.strip() for f in spec.split(",")]


def _key(df: pd.DataFrame, spec: str) -> pd.Series:
    """The values of an axis: one column, or the tuple of several."""
    fields = _fields(spec)
    if len(fields) == 1:
        return df[fields[0]]
    return pd.Series(list(zip(*(df[f] for f in fields), strict=True)), index=df.index)


def _show(v: Any) -> str:
    if isinstance(v, tuple):
        return "(" + ", ".join(_show(x) for x in v) + ")" if len(v) != 1 else _show(v[0])
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


_LOAD = "network.load_lambda,network.load_mu"


def _value_label(spec: str | None, v: Any) -> str:
    """An axis value as a tick or legend label (no background load: ``none``)."""
    if spec == _LOAD and isinstance(v, tuple) and v and v[0] == 0:
        return "none"
    return _show(v)


def _order(values: list[Any]) -> list[Any]:
    try:
        return sorted(values)
    except TypeError:
        return sorted(values, key=str)


def _estimate(rows: pd.DataFrame, y: str, confidence: float, all_episodes: bool) -> Interval:
    column, _ = DERIVED.get(y, (y, ""))
    v = rows[column]
    if y in DERIVED or v.dtype == bool:
        ok = v.astype(bool)
        k = int((~ok).sum()) if y in DERIVED else int(ok.sum())
        return wilson(k, len(ok), confidence)
    if not all_episodes and "valid" in rows:
        v = v[rows["valid"].astype(bool)]
    return mean_ci(pd.to_numeric(v, errors="coerce").dropna().to_numpy(), confidence)


def _paired(rows: pd.DataFrame, y: str, confidence: float) -> Interval:
    column, _ = DERIVED.get(y, (y, ""))
    keys = [k for k in ("sweep_hash", "cell", "replication") if k in rows]
    a = rows[rows["controller"] == "empc"].set_index(keys)
    b = rows[rows["controller"] == "mpc"].set_index(keys)
    both = pd.merge(a, b, how="inner", left_index=True, right_index=True,
                    suffixes=("_a", "_b"))
    if y in DERIVED:
        xa = 1.0 - both[f"{column}_a"].astype(float)
        xb = 1.0 - both[f"{column}_b"].astype(float)
    else:
        if "valid_a" in both:
            both = both[both["valid_a"].astype(bool) & both["valid_b"].astype(bool)]
        xa, xb = both[f"{column}_a"].astype(float), both[f"{column}_b"].astype(float)
    return paired_difference(xa.to_numpy(), xb.to_numpy(), confidence)


def metric_table(df: pd.DataFrame, x: str, y: str, *, hue: str | None = None,
                 controller: str | None = None, confidence: float = 0.95,
                 paired: bool = False, all_episodes: bool = False) -> pd.DataFrame:
    """One row per (hue, controller, x): ``estimate``, ``low``, ``high`` and ``n`` (see
    the module docstring). ``controller`` keeps one (``"mpc"`` or ``"empc"``; default
    both); with ``paired`` the controller is ``"paired"`` (E-MPC - MPC).

    Raises
    ------
    ValueError
        A column that the frame does not have (the message names the closest), or a
        paired metric on a frame without both controllers.
    """
    _check_columns(df, {"x": x, "y": y, **({"hue": hue} if hue else {})})
    d = df.assign(_x=_key(df, x), _h=_key(df, hue) if hue else "")
    if paired:
        if not {"mpc", "empc"} <= set(d["controller"]):
            raise ValueError("--paired: the episodes are of one controller; allowed: a sweep "
                             "of both MPC and E-MPC")
        groups = [("paired", d)]
    else:
        ctrls = [controller] if controller else [c for c in _CONTROLLERS
                                                 if c in set(d["controller"])]
        groups = [(c, d[d["controller"] == c]) for c in ctrls]
    rows = []
    for ctrl, sub in groups:
        for h in _order(list(dict.fromkeys(sub["_h"]))):
            for xv in _order(list(dict.fromkeys(sub["_x"]))):
                cell = sub[(sub["_h"] == h) & (sub["_x"] == xv)]
                if cell.empty:
                    continue
                iv = _paired(cell, y, confidence) if paired else \
                    _estimate(cell, y, confidence, all_episodes)
                rows.append({"hue": h, "controller": ctrl, "x": xv, "estimate": iv.estimate,
                             "low": iv.low, "high": iv.high, "n": iv.n})
    return pd.DataFrame(rows, columns=["hue", "controller", "x", "estimate", "low", "high",
                                       "n"])


def _check_columns(df: pd.DataFrame, specs: dict[str, str]) -> None:
    from emcsim.suggest import did_you_mean

    have = plottable_columns(df)
    for opt, spec in specs.items():
        for f in _fields(spec):
            if f not in have:
                axes = [c for c in df.columns if "." in c and not c.startswith("fleet.")]
                raise ValueError(f"--{opt}: {f!r} is not a column of the sweep"
                                 f"{did_you_mean(f, have) or ';'} allowed: its axes "
                                 f"({', '.join(axes) or 'none'}) or a result column "
                                 "(docs/results-columns.md)")


def _stat_label(y: str, paired: bool, confidence: float, all_episodes: bool,
                numeric: bool) -> str:
    name = column_label(y)
    ci = f"{confidence:.0%} CI" if confidence > 0 else ""
    if paired:
        return f"E-MPC − MPC {name}" + (f"\n(paired, {ci})" if ci else "")
    if not numeric:
        return name + (f" ({ci})" if ci else "")
    return f"mean {name}\n(" + ", ".join(p for p in ("all episodes" if all_episodes else
                                                      "valid episodes", ci) if p) + ")"


@styled
def metric_plot(df: pd.DataFrame, x: str, y: str, *, hue: str | None = None,
                controller: str | None = None, confidence: float = 0.95,
                paired: bool = False, all_episodes: bool = False,
                width_in: float = COLUMN_IN, title: str | None = None) -> Figure:
    """Draw :func:`metric_table`: a line per hue value and controller (MPC dashed, E-MPC
    solid) with the interval as error bars (none when ``confidence`` is 0)."""
    t = metric_table(df, x, y, hue=hue, controller=controller,
                     confidence=confidence or 0.95, paired=paired,
                     all_episodes=all_episodes)
    if t.empty:
        raise ValueError(f"--y: no episodes to draw {y!r} from")
    xs = _order(list(dict.fromkeys(t["x"])))
    numeric = all(isinstance(v, int | float | np.integer | np.floating)
                  and not isinstance(v, bool) for v in xs)
    pos = {v: (float(v) if numeric else i) for i, v in enumerate(xs)}
    hues = list(dict.fromkeys(t["hue"]))
    n_series = len(dict.fromkeys(zip(t["hue"], t["controller"], strict=True)))
    legend_rows = 0 if n_series < 2 else (n_series + 1) // 2 + 1
    fig = new_figure(width_in, 0.62 * width_in + 0.9 + 0.17 * legend_rows)
    ax = fig.add_subplot()
    colours = [f"C{i % 10}" for i in range(len(hues))]
    series = list(dict.fromkeys(zip(t["hue"], t["controller"], strict=True)))
    span = (max(pos.values()) - min(pos.values())) if numeric and len(xs) > 1 else \
        max(len(xs) - 1, 1)
    step = 0.012 * span if len(series) > 1 else 0.0
    for k, (h, ctrl) in enumerate(series):
        s = t[(t["hue"] == h) & (t["controller"] == ctrl)]
        px = np.array([pos[v] for v in s["x"]]) + (k - (len(series) - 1) / 2) * step
        est = s["estimate"].to_numpy(float)
        err = np.vstack([est - s["low"].to_numpy(float), s["high"].to_numpy(float) - est])
        label = " ".join(p for p in (_value_label(hue, h) if hue else "",
                                     "" if paired or (controller and not hue)
                                     else _CONTROLLERS.get(ctrl, ctrl)) if p)
        ax.errorbar(px, est, yerr=None if not confidence else np.nan_to_num(err),
                    color=colours[hues.index(h)], ls=_STYLE[ctrl], marker=_MARK[ctrl],
                    capsize=2.5, label=label or None, gid=f"series:{_value_label(hue, h)}:{ctrl}")
    if paired:
        ax.axhline(0.0, color="0.5", lw=0.6, zorder=0)
    if not numeric:
        ax.set_xticks(range(len(xs)), [_value_label(x, v) for v in xs])
        if sum(len(_value_label(x, v)) + 2 for v in xs) * 0.6 * 8 > width_in * 72 * 0.8:
            ax.tick_params(axis="x", labelrotation=90)
    ylab_numeric = not (y in DERIVED or df[DERIVED.get(y, (y,))[0]].dtype == bool)
    ax.set_xlabel(column_label(x))
    ax.set_ylabel(_stat_label(y, paired, confidence, all_episodes, ylab_numeric))
    if any(ax.get_legend_handles_labels()[1]):  # below the axes: it hides no data
        fig.legend(title=column_label(hue) if hue else None, loc="outside lower center",
                   ncols=2 if len(series) > 1 else 1)
    if title:
        ax.set_title(title)
    return fig


@styled
def metric_heatmap(df: pd.DataFrame, x: str, y: str, z: str, *, controller: str = "empc",
                   confidence: float = 0.95, paired: bool = False,
                   all_episodes: bool = False, width_in: float = COLUMN_IN,
                   title: str | None = None) -> Figure:
    """The metric ``z`` over ``x`` (columns) and ``y`` (rows) as a heat map, every cell
    labelled with its value (``gid="value"``); ``paired``: E-MPC - MPC on a diverging
    scale centred on 0."""
    _check_columns(df, {"x": x, "y": y, "z": z})
    d = df.assign(_h=_key(df, y))
    rows, cols = _order(list(dict.fromkeys(d["_h"]))), _order(list(dict.fromkeys(_key(d, x))))
    m = np.full((len(rows), len(cols)), np.nan)
    xs = _key(d, x)
    for i, r in enumerate(rows):
        for j, c in enumerate(cols):
            cell = d[(d["_h"] == r) & (xs == c)]
            if paired:
                if not cell.empty and {"mpc", "empc"} <= set(cell["controller"]):
                    m[i, j] = _paired(cell, z, confidence or 0.95).estimate
            else:
                cell = cell[cell["controller"] == controller]
                if not cell.empty:
                    m[i, j] = _estimate(cell, z, confidence or 0.95, all_episodes).estimate
    w = max(width_in, 1.0)
    fig = new_figure(w, max(0.6 * w, 0.32 * len(rows) + 1.3))
    ax = fig.add_subplot()
    finite = m[np.isfinite(m)]
    norm = None
    if paired and finite.size:
        bound = float(np.max(np.abs(finite))) or 1.0
        norm = TwoSlopeNorm(vcenter=0.0, vmin=-bound, vmax=bound)
    im = ax.imshow(np.ma.masked_invalid(m), origin="lower", aspect="auto",
                   cmap="RdBu_r" if paired else "viridis", norm=norm)
    # a value shown only where every value fits its cell (else the colour carries it)
    shown = fits([f"{v:.3g}" for v in m.ravel() if math.isfinite(v)],
                 (w - 1.6) * 72 / max(len(cols), 1))
    if shown:
        for (i, j), v in np.ndenumerate(m):
            if math.isfinite(v):
                f = float(im.norm(v))
                dark = abs(f - 0.5) > 0.3 if paired else f < 0.5  # viridis is dark below
                ax.text(j, i, f"{v:.3g}", ha="center", va="center", fontsize=8,
                        color="w" if dark else "k", gid="value")
            else:
                ax.text(j, i, "–", ha="center", va="center", fontsize=8, color="0.4", gid="value")
    ax.set_xticks(range(len(cols)), [_value_label(x, c) for c in cols])
    ax.set_yticks(range(len(rows)), [_value_label(y, r) for r in rows])
    if sum(len(_value_label(x, c)) + 2 for c in cols) * 0.6 * 8 > w * 72 * 0.6:
        ax.tick_params(axis="x", labelrotation=90)
    ax.set_xlabel(column_label(x))
    ax.set_ylabel(column_label(y))
    numeric = not (z in DERIVED or df[DERIVED.get(z, (z,))[0]].dtype == bool)
    who = "" if paired else f"{_CONTROLLERS.get(controller, controller)} "
    cbar = fig.colorbar(im, ax=ax)
    cbar.set_label(who + _stat_label(z, paired, 0.0, all_episodes, numeric))
    narrow = "" if shown else "values by colour only at this width"
    if title or narrow:
        ax.set_title("; ".join(t for t in (title, narrow) if t))
    return fig
