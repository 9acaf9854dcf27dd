"""Any metric against any axis (issue 22): ``emcsim plot --x --y [--hue] [--controller]
[--ci] [--paired]`` and ``--heatmap --z``, checked against independent computations; the
paper figures name the scenario that makes them."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from emcsim.cli import main
from emcsim.plots.metric import metric_heatmap, metric_plot, metric_table


def _frame() -> pd.DataFrame:
    """Two loads x three N, 6 seeds, both controllers; E-MPC falls with N."""
    rng = np.random.default_rng(7)
    rows = []
    cell = 0
    for lam, mu in ((0, 1), (50, 300)):
        for n in (5, 10, 20):
            for r in range(6):
                base = rng.normal(1000, 40)
                for ctrl in ("mpc", "empc"):
                    cost = base if ctrl == "mpc" else base - 8 * n - 0.2 * lam + rng.normal(0, 10)
                    rows.append({"sweep_hash": "h", "cell": cell, "replication": r,
                                 "controller": ctrl, "seed": r, "cell_hash": f"c{cell}",
                                 "network.n_servers": n, "network.load_lambda": lam,
                                 "network.load_mu": mu, "valid": (r + n) % 5 != 0,
                                 "cost_to_go": cost, "edge_samples": n * 10 + r})
            cell += 1
    return pd.DataFrame(rows)


def test_means_and_intervals_are_the_textbook_ones() -> None:
    df = _frame()
    t = metric_table(df, "network.n_servers", "cost_to_go",
                     hue="network.load_lambda,network.load_mu", confidence=0.9)
    assert len(t) == 2 * 3 * 2
    for row in t.itertuples():
        sub = df[(df["controller"] == row.controller) & (df["network.n_servers"] == row.x)
                 & (df["network.load_lambda"] == row.hue[0]) & df["valid"]]
        x = sub["cost_to_go"].to_numpy()
        lo, hi = stats.t.interval(0.9, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
        assert row.n == len(x) and row.estimate == pytest.approx(x.mean(), rel=1e-12)
        assert (row.low, row.high) == pytest.approx((lo, hi), rel=1e-9)


def test_the_paired_difference_is_scipys_and_pof_is_wilson() -> None:
    df = _frame()
    t = metric_table(df, "network.n_servers", "cost_to_go", paired=True)
    for row in t.itertuples():
        sub = df[(df["network.n_servers"] == row.x)]
        a = sub[sub["controller"] == "empc"].set_index(["cell", "replication"])
        b = sub[sub["controller"] == "mpc"].set_index(["cell", "replication"])
        ok = a["valid"] & b["valid"]
        res = stats.ttest_rel(a["cost_to_go"][ok], b["cost_to_go"][ok])
        ci = res.confidence_interval(0.95)
        assert row.controller == "paired" and row.n == int(ok.sum())
        assert row.estimate == pytest.approx((a["cost_to_go"][ok] - b["cost_to_go"][ok]).mean())
        assert (row.low, row.high) == pytest.approx((ci.low, ci.high), rel=1e-9)
    p = metric_table(df, "network.n_servers", "pof", controller="empc")
    for row in p.itertuples():
        sub = df[(df["controller"] == "empc") & (df["network.n_servers"] == row.x)]
        k = int((~sub["valid"]).sum())
        ci = stats.binomtest(k, len(sub)).proportion_ci(0.95, method="wilson")
        assert row.estimate == pytest.approx(k / len(sub))
        assert (row.low, row.high) == pytest.approx((ci.low, ci.high), abs=1e-9)
    assert set(p["controller"]) == {"empc"}


def test_the_figures_draw_one_series_per_hue_and_controller() -> None:
    df = _frame()
    fig = metric_plot(df, "network.n_servers", "cost_to_go",
                      hue="network.load_lambda,network.load_mu")
    gids = sorted({ln.get_gid() for ln in fig.axes[0].lines if ln.get_gid()})
    assert gids == ["series:(50, 300):empc", "series:(50, 300):mpc", "series:none:empc",
                    "series:none:mpc"]  # no background load reads "none", not "(0, 1)"
    heat = metric_heatmap(df, "network.load_lambda,network.load_mu", "network.n_servers",
                          "cost_to_go", paired=True)
    values = [t for t in heat.axes[0].texts if t.get_gid() == "value"]
    assert len(values) == 6
    im = heat.axes[0].images[0]
    assert im.norm.vcenter == 0.0  # a diverging scale centred on no difference


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("plotm")
    (tmp / "g.toml").write_text('name = "grid"\n[mpc]\nmax_ticks = 12\n[network]\n'
                                'n_servers = 1\n[sweep]\nreplications = 2\n[sweep.axes]\n'
                                '"network.n_servers" = [1, 3]\n"network.latency" = [0, 1]\n')
    assert main(["sweep", str(tmp / "g.toml"), "--store", str(tmp / "s.db"), "--workers", "0",
                 "-q"]) == 0
    return tmp / "s.db"


def test_plot_x_y_from_the_command_line(store, tmp_path, capsys) -> None:
    out = tmp_path / "f.png"
    assert main(["plot", str(store), "--x", "network.n_servers", "--y", "edge_samples",
                 "--hue", "network.latency", "--controller", "empc", "--all-episodes",
                 "--json", "-o", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert out.stat().st_size > 0 and doc["sweep"] and len(doc["rows"]) == 4
    from emcsim import load_results

    df = load_results(store)
    for row in doc["rows"]:
        sub = df[(df["controller"] == "empc") & (df["network.n_servers"] == row["x"])
                 & (df["network.latency"] == row["hue"])]
        assert row["estimate"] == pytest.approx(sub["edge_samples"].mean())
    assert main(["plot", str(store), "--heatmap", "--x", "network.latency", "--y",
                 "network.n_servers", "--z", "ticks", "--all-episodes", "-o",
                 str(tmp_path / "h.png"), "--width", "7"]) == 0


@pytest.mark.parametrize("extra, want", [
    (["--x", "network.n_server", "--y", "ticks"], "did you mean 'network.n_servers'?"),
    (["--x", "network.n_servers"], "--y: missing"),
    (["--figure", "5c", "--x", "network.n_servers"], "--x: given with --figure"),
    (["--heatmap", "--x", "network.n_servers", "--y", "network.latency"], "--z: missing"),
    (["--x", "network.n_servers", "--y", "ticks", "--ci", "1.5"], "--ci: 1.5 is out of range"),
    (["--figure", "6"], "figure 6 needs a sweep over prior.beta and prior.omega: emcsim "
                        "sweep scenarios/histories.toml"),
])
def test_plot_refusals_are_one_line(store, tmp_path, capsys, extra, want) -> None:
    assert main(["plot", str(store), *extra, "-o", str(tmp_path / "x.png")]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert want in line, line
    assert not (tmp_path / "x.png").exists()


def test_a_store_without_the_figures_sweep_names_its_scenario(store, tmp_path, capsys) -> None:
    other = tmp_path / "o.toml"
    other.write_text('name = "other"\n[mpc]\nmax_ticks = 5\n')
    two = tmp_path / "two.db"
    import shutil

    shutil.copy(store, two)
    assert main(["sweep", str(other), "--store", str(two), "--workers", "0", "-q"]) == 0
    assert main(["plot", str(two), "--figure", "7", "-o", str(tmp_path / "x.png")]) == 2
    line = capsys.readouterr().err.strip()
    assert "figure 7 needs a sweep over network.n_servers and the load" in line
    assert "emcsim sweep scenarios/multi_agent.toml" in line
    assert main(["plot", str(two), "--x", "network.n_servers", "--y", "ticks", "-o",
                 str(tmp_path / "x.png")]) == 2
    assert "--sweep: the store holds 2 sweeps" in capsys.readouterr().err
    assert math.isfinite(1.0)


def test_heatmap_values_fit_their_cells_or_are_left_to_the_colour() -> None:
    """Twelve columns of 3-digit costs: at page width every value fits its cell (measured
    by the renderer); at column width they would overrun it, so the colour carries them
    and the title says so (the same rule as the paper's heat maps)."""
    rows = [{"controller": "empc", "seed": r, "valid": True, "network.n_servers": n,
             "network.latency": d, "cost_to_go": 100.0 + d - n + r}
            for n in (5, 20) for d in range(12) for r in range(3)]
    df = pd.DataFrame(rows)
    page = metric_heatmap(df, "network.latency", "network.n_servers", "cost_to_go",
                          width_in=7.0)
    page.canvas.draw()
    r = page.canvas.get_renderer()
    ax = page.axes[0]
    values = [t for t in ax.texts if t.get_gid() == "value"]
    assert len(values) == 24
    assert max(t.get_window_extent(r).width for t in values) < \
        ax.get_window_extent(r).width / 12
    column = metric_heatmap(df, "network.latency", "network.n_servers", "cost_to_go",
                            width_in=3.5)
    assert not [t for t in column.axes[0].texts if t.get_gid() == "value"]
    assert "values by colour only" in " ".join(column.axes[0].get_title().split())
