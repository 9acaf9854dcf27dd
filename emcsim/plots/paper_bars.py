"""Bar charts of the paper's evaluation (Fig. 5a-f, Fig. 8), built from sweep records.

Every function reads a :func:`emcsim.load_results` frame (one row per episode: ``cell``,
``replication``, ``controller``, one column per sweep axis, the record fields ``valid``,
``cost_to_go``, ``map_id``, ...), never the simulator. The cost-to-go is averaged over
the *valid* episodes (destination reached without collision, paper V-C) with a 95%
Student-t interval (:func:`emcsim.experiments.stats.mean_ci`); the E-MPC reduction is
the paired difference over the replications where both controllers were valid (they run
on common seeds). Figures are :class:`matplotlib.figure.Figure` objects on the Agg canvas
(no pyplot).

Artists carry ``gid`` values to find them again: the bars of each controller
(``"mpc"``, ``"empc"``, one rectangle per group, groups left to right) and the reduction
labels (``"reduction"``, one per group, in group order). :class:`MapSelection` records how
Fig. 8's maps were chosen, for the figure to state it.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from emcsim.experiments.stats import Interval, mean_ci, paired_difference
from emcsim.plots.style import PAGE_IN, TEXT_PT, new_figure, styled

__all__ = ["AXIS_LABELS", "COLOURS", "SKIP_UNSOLVABLE", "MapSelection", "axis_values",
           "bar_table", "fig5_bars", "fig8_random_maps", "format_value", "map_column",
           "mpc_never_valid", "paired_reduction", "parse_value"]

#: Bar colour of each controller.
COLOURS = {"mpc": "tab:gray", "empc": "tab:blue"}
_NAMES = {"mpc": "MPC", "empc": "E-MPC"}

#: Axis title of each sweep key the paper varies.
AXIS_LABELS = {
    "network.capacities": "edge capacity c (samples per 10 ms period)",
    "network.latency": "E2E latency setting δ (HARQ profile, coverage range)",
    "network.n_servers": "number of edge servers N",
    "network.availability": "server availability p (probability per move)",
    "world.map_id": "map",
    "map_id": "map",
}


def parse_value(value: Any) -> Any:
    """An axis value as Python: a tuple (a list value of :func:`emcsim.load_results`) or
    JSON text (a list value read back from CSV) as a list."""
    if isinstance(value, tuple):
        return [parse_value(v) for v in value]
    if isinstance(value, str):
        try:
            return json.loads(value)
        except ValueError:
            return value
    if isinstance(value, np.generic):
        return value.item()
    return value


def _sort_key(value: Any) -> tuple[int, Any]:
    v = parse_value(value)
    if isinstance(v, list):
        return 1, tuple(float(x) for x in v)
    if isinstance(v, int | float):
        return 0, (float(v),)
    return 2, (str(v),)


def format_value(value: Any) -> str:
    """Tick label of an axis value: ``[0]`` -> ``0``, ``[5, 10]`` -> ``{5,10}``."""
    v = parse_value(value)
    if isinstance(v, list):
        return f"{v[0]:g}" if len(v) == 1 else "{" + ",".join(f"{x:g}" for x in v) + "}"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def axis_values(df: pd.DataFrame, axis: str) -> list[Any]:
    """The distinct values of an axis column in plotting order (numeric, lists by content)."""
    return sorted(df[axis].dropna().unique().tolist(), key=_sort_key)


def map_column(df: pd.DataFrame) -> str:
    """``"world.map_id"`` when it is a sweep axis, else the record's ``"map_id"``."""
    for col in ("world.map_id", "map_id"):
        if col in df.columns:
            return col
    raise ValueError("the frame has neither a 'world.map_id' nor a 'map_id' column")


def _require(df: pd.DataFrame, columns: tuple[str, ...]) -> None:
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise ValueError(f"the frame lacks column(s) {missing}")


def _valid(df: pd.DataFrame) -> pd.DataFrame:
    return df[df["valid"].astype(bool)]


def _cost(df: pd.DataFrame, controller: str, per_seed: bool = False) -> Interval:
    sub = _valid(df[df["controller"] == controller])
    if per_seed:  # the seeds are the independent units: average each seed's cells first
        keys = [k for k in ("sweep_hash", "replication") if k in sub.columns] or ["seed"]
        return mean_ci(sub.groupby(keys)["cost_to_go"].mean().to_numpy(dtype=float))
    return mean_ci(sub["cost_to_go"].to_numpy(dtype=float))


def paired_reduction(df: pd.DataFrame) -> tuple[Interval, float]:
    """Paired E-MPC - MPC cost-to-go over replications where both were valid.

    Parameters
    ----------
    df : pandas.DataFrame
        Episodes of one group (a cell, or several cells, or several sweeps: pairs are
        keyed by ``sweep_hash``, ``cell`` and ``replication`` where those columns exist,
        by ``seed`` without ``replication``).

    Returns
    -------
    (Interval, float)
        The mean difference E-MPC - MPC with its 95% t-interval (``n`` = pairs), and
        the same difference as a percentage of the paired MPC mean (negative: E-MPC is
        cheaper; NaN without pairs).
    """
    keys = [k for k in ("sweep_hash", "cell", "replication") if k in df.columns]
    if "replication" not in keys:
        keys.append("seed")
    ok = _valid(df)
    mpc = ok[ok["controller"] == "mpc"].set_index(keys)["cost_to_go"]
    empc = ok[ok["controller"] == "empc"].set_index(keys)["cost_to_go"]
    both = mpc.index.intersection(empc.index)
    a = empc.loc[both].to_numpy(dtype=float)
    b = mpc.loc[both].to_numpy(dtype=float)
    diff = paired_difference(a, b)
    base = float(b.mean()) if len(b) else math.nan
    pct = 100.0 * diff.estimate / base if len(b) and base != 0 else math.nan
    return diff, pct


def bar_table(df: pd.DataFrame, axis: str, per_seed: bool = False) -> pd.DataFrame:
    """The numbers behind :func:`fig5_bars`: one row per (map, axis value).

    Columns: ``map``, ``value`` (as stored), ``label``; for ``mpc`` and ``empc``:
    ``<c>_mean``, ``<c>_low``, ``<c>_high``, ``<c>_n`` (valid episodes, or seeds with one
    under ``per_seed``), ``<c>_episodes``; ``diff_mean``, ``diff_low``, ``diff_high``,
    ``pairs`` and ``reduction_pct`` (paired E-MPC - MPC, percent of MPC). With ``axis``
    the map column, one row per map. ``per_seed``: a group spans several cells that share
    seeds (Fig. 8), so the cost of each replication is first averaged over its valid
    episodes and the interval is taken over replications, the independent units.
    """
    mcol = map_column(df)
    _require(df, (axis, "controller", "valid", "cost_to_go"))
    rows = []
    for m in axis_values(df, mcol):
        at_map = df[df[mcol] == m]
        values = [m] if axis == mcol else axis_values(at_map, axis)
        for v in values:
            g = at_map if axis == mcol else at_map[at_map[axis].map(lambda x, v=v: x == v)]
            row: dict[str, Any] = {"map": parse_value(m), "value": v, "label": format_value(v)}
            for c in ("mpc", "empc"):
                iv = _cost(g, c, per_seed)
                row.update({f"{c}_mean": iv.estimate, f"{c}_low": iv.low,
                            f"{c}_high": iv.high, f"{c}_n": iv.n,
                            f"{c}_episodes": int((g["controller"] == c).sum())})
            diff, pct = paired_reduction(g)
            row.update(diff_mean=diff.estimate, diff_low=diff.low, diff_high=diff.high,
                       pairs=diff.n, reduction_pct=pct)
            rows.append(row)
    return pd.DataFrame(rows)


def _errors(mean: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Asymmetric error bars (2, n), zero where the interval is undefined."""
    return np.nan_to_num(np.vstack([mean - low, high - mean]), nan=0.0)


def _draw_groups(ax: Axes, table: pd.DataFrame, labels: list[str], annotate: bool) -> None:
    """Two bars a group with their intervals; the valid episodes behind them (MPC, E-MPC)
    on the tick label's second line; the paired change above the group, turned upright
    when the groups are too narrow for it."""
    x = np.arange(len(table), dtype=float)
    width = 0.38
    for k, c in enumerate(("mpc", "empc")):
        mean = table[f"{c}_mean"].to_numpy(dtype=float)
        err = _errors(mean, table[f"{c}_low"].to_numpy(dtype=float),
                      table[f"{c}_high"].to_numpy(dtype=float))
        ax.bar(x + (k - 0.5) * width, mean, width, yerr=err, capsize=2, color=COLOURS[c],
               label=_NAMES[c], gid=c, error_kw={"linewidth": 0.8})
    fig_w = ax.figure.get_figwidth() * ax.get_position().width * 72
    pitch = fig_w / max(len(x), 1)  # points per group
    if annotate:
        tops = np.fmax(table["mpc_high"].fillna(table["mpc_mean"]).to_numpy(dtype=float),
                       table["empc_high"].fillna(table["empc_mean"]).to_numpy(dtype=float))
        upright = pitch < 4.2 * TEXT_PT
        for xi, top, pct in zip(x, tops, table["reduction_pct"], strict=True):
            text = "n/a" if not math.isfinite(pct) else f"{pct:+.0f}%"
            ax.annotate(text, xy=(xi, top if math.isfinite(top) else 0.0), xytext=(0, 2),
                        textcoords="offset points", ha="center", va="bottom",
                        fontsize=TEXT_PT, rotation=90 if upright else 0, gid="reduction")
    ns = [f"{int(a)}|{int(b)}" for a, b in zip(table["mpc_n"], table["empc_n"], strict=True)]
    ticks = [f"{lab}\n{n}" for lab, n in zip(labels, ns, strict=True)]
    longest = max((len(t) for t in labels + ns), default=1)
    rotate = longest * 0.6 * TEXT_PT > pitch
    ax.set_xticks(x, ticks, rotation=90 if rotate else 0)
    # every group's slot, also when its bars are empty (NaN means add no data limits)
    ax.set_xlim(-0.5 - width, len(x) - 0.5 + width)
    ax.margins(y=0.16)
    ax.set_ylim(bottom=0.0)


@styled
def fig5_bars(df: pd.DataFrame, axis: str, title: str, width_in: float = PAGE_IN) -> Figure:
    """Fig. 5: mean cost-to-go of MPC and E-MPC per value of a sweep axis, per map.

    Parameters
    ----------
    df : pandas.DataFrame
        Episodes of one sweep (:func:`emcsim.load_results`).
    axis : str
        The varied axis column (``"network.capacities"``, ``"network.latency"``,
        ``"network.n_servers"``, ``"network.availability"``); the map column
        (``"world.map_id"``) for the sensing scenarios: then one panel, one group per map.
    title : str
        Figure title.
    width_in : float
        Figure width, inches (a page, 7 in, by default; under 5 in the maps' panels stand
        one above the other).

    Returns
    -------
    matplotlib.figure.Figure
        One panel per map (groups = axis values, left to right in :func:`axis_values`
        order), two bars per group (``gid`` ``"mpc"``, ``"empc"``) with 95% t-interval
        error bars, and above each group the paired E-MPC - MPC change in percent
        (``gid="reduction"``). See :func:`bar_table` for the numbers.

    Raises
    ------
    ValueError
        If a needed column is missing or the frame is empty.
    """
    if df.empty:
        raise ValueError("fig5_bars: the frame has no episodes")
    table = bar_table(df, axis)
    mcol = map_column(df)
    single = axis == mcol
    maps = [None] if single else list(dict.fromkeys(table["map"]))
    stacked = width_in < 5.0 and len(maps) > 1
    rows, cols = (len(maps), 1) if stacked else (1, len(maps))
    fig = new_figure(width_in, 2.3 * rows + 0.9)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax, m in zip(axes, maps, strict=True):
        t = table if single else table[table["map"] == m].reset_index(drop=True)
        labels = [f"map {v}" for v in t["map"]] if single else list(t["label"])
        _draw_groups(ax, t, labels, annotate=True)
        ax.set_xlabel("" if single else AXIS_LABELS.get(axis, axis))
        if not single:
            ax.set_title(f"map {m}", loc="left")
    for ax in axes:  # every panel has its own scale
        ax.set_ylabel("mean cost-to-go\n(valid, 95% CI)")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=2)
    fig.suptitle(_wrap(f"{title}\nabove the bars: paired E-MPC − MPC change; under the "
                       "values: valid episodes, MPC|E-MPC", width_in))
    return fig


def _wrap(text: str, width_in: float) -> str:
    import textwrap

    chars = int(width_in * 72 / (TEXT_PT * 1.1 * 0.56))
    return "\n".join(textwrap.fill(line, chars) for line in text.split("\n"))


#: Skip reason of :func:`emcsim.plots.paper.fig8_map_ids`: the generator removed obstacles
#: to connect the map.
SKIP_UNSOLVABLE = "unsolvable"


def mpc_never_valid(replications: int) -> str:
    """Skip reason of :func:`emcsim.plots.paper.fig8_map_ids`: no valid standard-MPC
    episode in the replications."""
    return f"MPC never valid in {replications} replications"


@dataclass(frozen=True)
class MapSelection:
    """The maps of Fig. 8 and every id passed over on the way (a record: it is chosen by
    :func:`emcsim.plots.paper.fig8_map_ids`, which runs standard MPC; the figure states it).

    Attributes
    ----------
    ids : tuple of int
        The chosen map ids, increasing.
    skipped : tuple of (int, str)
        ``(map_id, reason)`` of every id below the last chosen one (from ``start``) that
        was not chosen, increasing; the reason is :data:`SKIP_UNSOLVABLE` or
        :func:`mpc_never_valid`.
    replications : int
        ``R``: a chosen map has a valid standard-MPC episode on one of the seeds
        ``seed ... seed + R - 1``.
    seed : int
        The base scenario's seed (replication r runs on ``seed + r``).
    start : int
        The first id considered.
    """

    ids: tuple[int, ...]
    skipped: tuple[tuple[int, str], ...]
    replications: int
    seed: int
    start: int = 0

    def counts(self) -> dict[str, int]:
        """Skipped ids per reason (reasons that occurred only)."""
        return dict(Counter(reason for _, reason in self.skipped))

    @property
    def rule(self) -> str:
        """The rule in words, for a figure note."""
        return (f"the first {len(self.ids)} solvable map ids from {self.start} on which "
                f"standard MPC completes >= 1 of {self.replications} episodes (seeds "
                f"{self.seed}..{self.seed + self.replications - 1})")

    def summary(self) -> str:
        """One line: the rule and the skipped ids per reason."""
        c = self.counts()
        n_mpc = c.get(mpc_never_valid(self.replications), 0)
        return (f"{self.rule}; {len(self.skipped)} ids skipped "
                f"({c.get(SKIP_UNSOLVABLE, 0)} unsolvable, {n_mpc} MPC never valid)")

    def to_dict(self) -> dict[str, Any]:
        """The selection as JSON-ready values (for a run's manifest)."""
        return {"rule": self.rule, "ids": list(self.ids), "replications": self.replications,
                "seed": self.seed, "start": self.start, "skipped_counts": self.counts(),
                "skipped": [{"map_id": m, "reason": r} for m, r in self.skipped]}


@styled
def fig8_random_maps(df: pd.DataFrame, title: str = "Random maps",
                     selection: MapSelection | None = None,
                     width_in: float = PAGE_IN) -> Figure:
    """Fig. 8: per map, the cost-to-go of MPC and E-MPC over all scenario options.

    Parameters
    ----------
    df : pandas.DataFrame
        Episodes of a sweep over maps (``world.map_id`` or the record's ``map_id``) and
        scenario options (the other axes; every cell of a map is one option).
    title : str
        Figure title; the mean over maps of the paired change is appended.
    selection : MapSelection, optional
        How the maps were chosen (:func:`emcsim.plots.paper.fig8_map_ids`): its rule and
        skipped ids are a second line of the title. The frame's maps
        must be the selection's ids.

    Returns
    -------
    matplotlib.figure.Figure
        One group per map id (ascending), bars of the mean over replications of each
        replication's average cost-to-go over its valid episodes in the map's cells (the
        options), with 95% t-intervals over replications (the options of one replication
        share its seed, so they are not independent samples; standard MPC does not
        depend on the options at all), and the paired change per map over all pairs of
        the map (``gid="reduction"``, drawn for up to 20 maps).

    Raises
    ------
    ValueError
        The frame is empty, or its maps are not the selection's ids.
    """
    if df.empty:
        raise ValueError("fig8_random_maps: the frame has no episodes")
    mcol = map_column(df)
    if selection is not None:
        have = {int(parse_value(m)) for m in df[mcol].unique()}
        if have != set(selection.ids):
            raise ValueError(f"fig8_random_maps: the frame's maps {sorted(have)} are not the "
                             f"selection's ids {list(selection.ids)}")
    table = bar_table(df, mcol, per_seed=True)
    fig = new_figure(width_in, 3.3)
    ax = fig.add_subplot()
    _draw_groups(ax, table, [str(v) for v in table["map"]], annotate=len(table) <= 20)
    ax.set_xlabel("map id; valid replications, MPC|E-MPC")
    ax.set_ylabel("mean cost-to-go,\nall options (95% CI)")
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncols=2)
    pct = table["reduction_pct"].to_numpy(dtype=float)
    pct = pct[np.isfinite(pct)]
    note = f" (mean paired change {pct.mean():+.1f}% over {len(pct)} maps)" if len(pct) else ""
    rule = "" if selection is None else "\nmaps: " + selection.summary()
    ax.set_title(_wrap(title + note + rule, width_in))
    return fig
