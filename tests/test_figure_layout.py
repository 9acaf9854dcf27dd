"""Figures explain themselves: nothing clipped, legends over no data, labelled colorbars and
axes with units, human tick labels.

Every figure builder is drawn on small data; then every title, axis label, tick label and
legend must lie inside the canvas, every colorbar must have a label, and every data axis
must have labels (with a unit in parentheses, or none where the quantity has none)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from emcsim.config import Scenario


def _episodes(cells: list[dict], reps: int, cost, valid) -> pd.DataFrame:
    rng = np.random.default_rng(0)
    rows = []
    for i, axes in enumerate(cells):
        for r in range(reps):
            for ctrl in ("mpc", "empc"):
                rows.append({"sweep_hash": "h", "cell": i, "replication": r,
                             "controller": ctrl, "seed": r, **axes,
                             "valid": bool(valid(axes, ctrl, r)),
                             "cost_to_go": float(cost(axes, ctrl, r) + rng.normal(0, 5))})
    return pd.DataFrame(rows)


def _all_axes(fig: Figure) -> list:
    """The figure's axes and their inset axes (a colorbar as tall as an equal-aspect map)."""
    return [*fig.axes, *(c for a in fig.axes for c in a.child_axes)]


def _boxes(fig: Figure):
    """(what, bbox) of every text-like artist that must be visible."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    out = []
    texts = list(fig.texts)
    if fig._suptitle is not None:
        texts.append(fig._suptitle)
    for ax in _all_axes(fig):
        texts += [ax.title, ax._left_title, ax._right_title, ax.xaxis.label, ax.yaxis.label]
        for axis in (ax.xaxis, ax.yaxis):  # the ticks drawn: inside the view interval
            lo, hi = sorted(axis.get_view_interval())
            texts += [t.label1 for t in axis.get_major_ticks()
                      if lo - 1e-9 <= t.get_loc() <= hi + 1e-9 and t.label1.get_visible()]
        if ax.get_legend() is not None:
            out.append(("legend", ax.get_legend().get_window_extent(r)))
    if fig.legends:
        out += [("figure legend", lg.get_window_extent(r)) for lg in fig.legends]
    out += [(repr(t.get_text())[:60], t.get_window_extent(r)) for t in texts
            if t.get_visible() and t.get_text()]
    return out, fig.bbox


#: The smallest text of any figure, points (emcsim.plots.style.MIN_PT, stated again here).
MIN_PT = 8.0


def _texts(fig: Figure) -> list:
    """Every visible, non-empty text artist drawn on the figure (ticks: those shown)."""
    from matplotlib.text import Text

    out = []
    shown_ticks = set()
    for ax in _all_axes(fig):
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            shown_ticks |= {id(t.label1) for t in axis.get_major_ticks()
                            if lo - 1e-9 <= t.get_loc() <= hi + 1e-9}
            shown_ticks |= {id(t.label2) for t in axis.get_major_ticks()
                            if lo - 1e-9 <= t.get_loc() <= hi + 1e-9 and t.label2.get_visible()}
    tick_ids = {id(t.label1) for ax in _all_axes(fig) for axis in (ax.xaxis, ax.yaxis)
                for t in axis.get_major_ticks() + axis.get_minor_ticks()} | \
        {id(t.label2) for ax in _all_axes(fig) for axis in (ax.xaxis, ax.yaxis)
         for t in axis.get_major_ticks() + axis.get_minor_ticks()}
    for t in fig.findobj(Text):
        if not t.get_visible() or not t.get_text().strip():
            continue
        if id(t) in tick_ids and id(t) not in shown_ticks:
            continue
        out.append(t)
    return out


def small_text(fig: Figure) -> list[str]:
    """Texts smaller than :data:`MIN_PT`."""
    FigureCanvasAgg(fig).draw()
    return [f"{t.get_text()[:30]!r} at {t.get_fontsize():.1f} pt" for t in _texts(fig)
            if t.get_fontsize() < MIN_PT - 1e-6]


def overlaps(fig: Figure) -> list[str]:
    """Pairs of text boxes (titles, labels, tick labels, annotations, legends as a whole)
    that overlap by more than a pixel."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    legends = [*fig.legends, *(a.get_legend() for a in _all_axes(fig) if a.get_legend())]
    in_legend = {id(t) for lg in legends for t in [*lg.get_texts(), lg.get_title()]}
    boxes = [(f"legend {i}", lg.get_window_extent(r)) for i, lg in enumerate(legends)]
    for t in _texts(fig):
        if id(t) in in_legend:
            continue
        boxes.append((repr(t.get_text())[:40], t.get_window_extent(r)))
    bad = []
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            (a, p), (b, q) = boxes[i], boxes[j]
            w = min(p.x1, q.x1) - max(p.x0, q.x0)
            h = min(p.y1, q.y1) - max(p.y0, q.y0)
            if w > 1.0 and h > 1.0:
                bad.append(f"{a} overlaps {b}")
    return bad


def check(fig: Figure) -> list[str]:
    """The problems of a figure (empty when it explains itself)."""
    bad = []
    boxes, canvas = _boxes(fig)
    for what, b in boxes:
        if b.x0 < canvas.x0 - 1 or b.y0 < canvas.y0 - 1 or b.x1 > canvas.x1 + 1 \
                or b.y1 > canvas.y1 + 1:
            bad.append(f"clipped: {what}")
    for ax in _all_axes(fig):
        if ax.get_label() == "<colorbar>":
            if not (ax.get_ylabel() or ax.get_xlabel()):
                bad.append("colorbar without a label")
            continue
        if not ax.axison or not ax.get_visible():
            continue
        if ax.images or ax.lines or ax.patches or ax.collections:
            for name, get, shared in (("x", "get_xlabel", ax.get_shared_x_axes()),
                                      ("y", "get_ylabel", ax.get_shared_y_axes())):
                # a label on one of the axes it shares with (a row of panels) is enough
                if not any(getattr(a, get)() for a in shared.get_siblings(ax)):
                    bad.append(f"{ax.get_title()!r}: no {name} label")
        for t in [*ax.get_xticklabels(), *ax.get_yticklabels()]:
            s = t.get_text()
            if "=[" in s or s.startswith("capacities") or "D_alpha" in s:
                bad.append(f"raw tick label {s!r}")
    if fig._suptitle is not None and "D_alpha" in fig._suptitle.get_text():
        bad.append("raw D_alpha")
    return bad


# -- the builders ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def world():
    from emcsim.world.world import world_for

    return world_for(Scenario())


def _capacity_frame() -> pd.DataFrame:
    cells = [{"world.map_id": m, "map_id": m, "network.capacities": c}
             for m in (160, 878) for c in ("[0]", "[10]", "[100]")]

    def cost(ax, ctrl, r):
        c = json.loads(ax["network.capacities"])[0]
        return 1000.0 * (1.0 if ctrl == "mpc" else 1.0 - c / 250) + 3 * r

    return _episodes(cells, 6, cost, lambda ax, ctrl, r: (r + len(ctrl)) % 5 != 0)


def _latency_frame() -> pd.DataFrame:
    cells = [{"world.map_id": m, "map_id": m, "network.latency": d}
             for m in (160, 878) for d in (1, 2, 3, 4)]
    return _episodes(cells, 6, lambda ax, ctrl, r: 900 + 20 * ax["network.latency"],
                     lambda *a: True)


def _fig7_frame() -> pd.DataFrame:
    loads = [(10, 100), (50, 300), (100, 500), (80, 100)]
    cells = [{"network.n_servers": n, "network.load_lambda": a, "network.load_mu": b}
             for n in (5, 20, 45) for a, b in loads]
    return _episodes(cells, 5, lambda ax, ctrl, r: 1500 - 10 * ax["network.n_servers"],
                     lambda ax, ctrl, r: r % 4 != 0)


def _fig6_frame() -> pd.DataFrame:
    cells = [{"prior.beta": b, "prior.omega": o} for b in (0.0, 0.5, 1.0) for o in (180, 900)]
    return _episodes(cells, 5, lambda ax, ctrl, r: 1000 - 100 * ax["prior.beta"],
                     lambda *a: True)


def _fig8_frame() -> pd.DataFrame:
    cells = [{"world.map_id": m, "map_id": m,
              "network.n_servers,network.latency,network.capacities": o}
             for m in (3, 7, 11) for o in ('[1, 0, [10]]', '[20, 1, [5, 10, 20, 40]]')]
    return _episodes(cells, 5, lambda ax, ctrl, r: 800 + 50 * (ctrl == "mpc"),
                     lambda *a: True)


def builders(world, width: float | None = None):
    """Every figure builder, drawn at ``width`` inches (None: the builder's own)."""
    from emcsim.plots.library import plot_library
    from emcsim.plots.mapview import plot_map
    from emcsim.plots.paper import (
        fig4_map_views,
        fig5_bars,
        fig6_heatmap,
        fig7_heatmaps,
    )

    kw = {} if width is None else {"width_in": width}
    yield "map", lambda: plot_map(world.map, reference=world.reference,
                                  servers=np.array([[0.3, 0.3], [0.7, 0.6]]),
                                  coverage_range=0.4, capacities=np.array([10, 40]),
                                  replies=np.array([3, 0]), **kw).figure
    yield "library", lambda: plot_library(world.library, **kw)
    yield "fig4", lambda: fig4_map_views(Scenario().with_overrides(
        {"mpc.max_ticks": 60, "network.n_servers": 4, "network.latency": 1}), 0, **kw)
    yield "fig5a", lambda: fig5_bars(_capacity_frame(), "network.capacities", "Fig. 5a", **kw)
    yield "fig5b", lambda: fig5_bars(_latency_frame(), "network.latency",
                                     "Fig. 5b: latency settings, 20 servers", **kw)
    yield "fig6", lambda: fig6_heatmap(_fig6_frame(), **kw)
    yield "fig7", lambda: fig7_heatmaps(_fig7_frame(), n_values=[5, 10, 20, 45], **kw)
    yield "fig8", lambda: _fig8(**kw)
    yield "study", lambda: _study(**kw)
    yield "plan", lambda: _plan_figure(**kw)
    # one load column: the narrowest plan, under the longest title (three maps)
    yield "plan_one_load", lambda: _plan_figure(loads=[(10, 100)], maps=[160, 7, 42],
                                                max_replications=64, **kw)
    yield "animation", lambda: _animation_frame(world, **kw)
    yield "metric", lambda: _metric(**kw)
    yield "metric_heatmap", lambda: _metric(heatmap=True, **kw)


def _metric(heatmap: bool = False, **kw):
    from emcsim.plots.metric import metric_heatmap, metric_plot

    df = _fig7_frame()
    if heatmap:
        return metric_heatmap(df, "network.load_lambda,network.load_mu", "network.n_servers",
                              "cost_to_go", paired=True, **kw)
    return metric_plot(df, "network.n_servers", "cost_to_go",
                       hue="network.load_lambda,network.load_mu", **kw)


def _animation_frame(world, **kw):
    from emcsim.plots.animate import animate_episode, fleet_layout
    from emcsim.sim.episode import run_episode

    sc = Scenario().with_overrides({"mpc.max_ticks": 40, "network.n_servers": 6,
                                    "network.latency": 1})
    r = run_episode(sc, 0, controller="empc", trace=True)
    lay = fleet_layout(sc, world, 0)
    anim = animate_episode(world, r.trace, servers=lay["positions"],
                           coverage_range=lay["coverage_range"], reach_fn=lay["reach_fn"],
                           capacities=lay["capacities"],
                           title="map 160, delta1, N = 6: a long prefix for the title", **kw)
    anim._func(anim.frame_ticks[-1])  # draw the last frame (the longest title)
    anim._fig._emcsim_anim = anim  # keep the animation alive with its figure
    return anim._fig


def _fig8(**kw):
    from emcsim.plots.paper import fig8_random_maps

    return fig8_random_maps(_fig8_frame(), **kw)


def _study(**kw):
    from emcsim.experiments.study import run_study
    from emcsim.plots.study import study_figure

    sc = Scenario().with_overrides({"mpc.max_ticks": 700})
    cells = run_study(sc.world.map_id, (10, 100), range(3))
    return study_figure(cells, **kw)


def _plan_figure(loads=((10, 100), (50, 300)), width_in=None, **kw):
    from collections import namedtuple

    from emcsim.planning.search import plan_capacity
    from emcsim.plots.plan import plan_heatmap

    ep = namedtuple("Ep", "valid cost_to_go")

    def ev(requests):
        return [[ep(True, 400 + 8000 / rq.scenario.network.n_servers + (r % 3))
                 for r in range(rq.replications)] for rq in requests]

    res = plan_capacity(Scenario(), max_cost=900, max_pof=None, n_values=[5, 10, 20, 40],
                        loads=list(loads), replications=4, evaluate=ev, **kw)
    return plan_heatmap(res, width_in=width_in)


NAMES = ["map", "library", "fig4", "fig5a", "fig5b", "fig6", "fig7", "fig8", "study", "plan",
         "plan_one_load", "animation", "metric", "metric_heatmap"]


@pytest.mark.parametrize("width", [3.5, 7.0], ids=["column", "page"])
@pytest.mark.parametrize("name", NAMES)
def test_figure_explains_itself_at_column_and_page_width(name, width, world) -> None:
    """Every figure at a paper's column (3.5 in) and page (7 in): nothing clipped, every
    axis labelled, no text under 8 pt, no two text boxes over each other."""
    fig = dict(builders(world, width))[name]()
    assert fig.get_figwidth() == pytest.approx(width, abs=0.05) or name.startswith("plan")
    assert check(fig) == []
    assert small_text(fig) == []
    assert overlaps(fig) == []


def test_the_layout_checks_can_fail() -> None:
    """Small text and two labels on one spot are found."""
    fig = Figure(figsize=(3.5, 2.5))
    ax = fig.add_subplot()
    ax.plot([0, 1], [0, 1])
    ax.set(xlabel="x (s)", ylabel="y (s)")
    ax.text(0.5, 0.5, "here", fontsize=6)
    assert small_text(fig) == ["'here' at 6.0 pt"]
    ax.text(0.5, 0.5, "again", fontsize=9)
    assert any("'here'" in o and "'again'" in o for o in overlaps(fig))


def test_a_district_map_with_long_labels_fits_its_canvas(tmp_path, monkeypatch) -> None:
    """``emcsim map --scenario`` on a wide district: a title of two lines, trajectory labels
    with costs of five digits, a colorbar; everything inside the canvas (the title and the
    legend were clipped, the legend over the x label, before)."""
    from emcsim import cli
    from emcsim.plots import mapview

    got = {}
    real = mapview.save_figure

    def keep(fig, path, *a, **k):
        got["fig"] = fig
        return real(fig, path, *a, **k)

    monkeypatch.setattr(mapview, "save_figure", keep)
    root = Path(__file__).resolve().parents[1]
    assert cli.main(["map", "--scenario", str(root / "scenarios" / "district.toml"), "--set",
                     "mpc.max_ticks=60", "-o", str(tmp_path / "d.png"), "--quiet"]) == 0
    fig = got["fig"]
    assert check(fig) == []
    assert " ".join(fig.axes[0].get_title().split()).startswith(
        "district_example.geojson, route 'east'")
    assert fig.axes[0].get_xlabel() == "x (m)"  # the district's declared unit
    assert "coverage r = 80 m" in [t.get_text() for t in fig.legends[0].get_texts()]
    cbar = fig.axes[0].child_axes[0]
    r = fig.canvas.get_renderer()
    a, c = fig.axes[0].get_window_extent(r), cbar.get_window_extent(r)
    assert abs(c.y0 - a.y0) < 2 and abs(c.y1 - a.y1) < 2  # as tall as the map
    legend = fig.legends[0].get_window_extent(r)
    assert legend.y1 < fig.axes[0].xaxis.label.get_window_extent(r).y0  # below the x label


def test_fig7_values_fit_their_cells_or_are_left_to_the_colour() -> None:
    """The paper's nine loads: at page width every value fits its cell (measured by the
    renderer); at column width the values would overrun their cells (4-digit costs in
    17 pt), so the colour alone carries them and the panel says so."""
    from emcsim.plots.paper import fig7_heatmaps

    loads = [(10, 100), (20, 200), (10, 200), (50, 300), (20, 300), (80, 400), (50, 400),
             (100, 500), (80, 100)]
    cells = [{"network.n_servers": n, "network.load_lambda": a, "network.load_mu": b}
             for n in (5, 20, 45) for a, b in loads]
    df = _episodes(cells, 3, lambda ax, ctrl, r: 1239.0 - ax["network.n_servers"],
                   lambda *a: True)
    page = fig7_heatmaps(df, n_values=[5, 20, 45], width_in=7.0)
    page.canvas.draw()
    r = page.canvas.get_renderer()
    for ax in page.axes[:2]:
        values = [t for t in ax.texts if t.get_gid() == "value"]
        assert len(values) == 3 * len(loads)
        cell = ax.get_window_extent(r).width / len(loads)
        assert max(t.get_window_extent(r).width for t in values) < cell
    column = fig7_heatmaps(df, n_values=[5, 20, 45], width_in=3.5)
    for ax in column.axes[:2]:
        assert not [t for t in ax.texts if t.get_gid() == "value"]
        assert "values by colour only" in " ".join(ax.get_title(loc="left").split())
