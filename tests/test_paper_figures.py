"""Tests of the paper figures (emcsim.plots.paper), the reproduce script and ``emcsim plot``.

The builders are checked on synthetic frames with known numbers: bar heights, error bars,
labels and heat-map arrays are read back from the artists and compared with means
computed here independently.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure
from matplotlib.image import AxesImage
from scipy import stats

from analysis import reproduce_paper
from emcsim.cli import main as cli_main
from emcsim.config import Scenario
from emcsim.plots.paper import (
    FIGURES,
    RANDOM_MAP_OPTIONS,
    build_figure,
    fig4_map_views,
    fig5_bars,
    fig6_heatmap,
    fig7_heatmaps,
    fig8_random_maps,
    random_maps_scenario,
    sojourn_time,
    sort_loads,
)

PNG = b"\x89PNG\r\n\x1a\n"
PAPER_LOADS = [(10, 100), (20, 200), (10, 200), (50, 300), (20, 300), (80, 400), (50, 400),
               (100, 500), (80, 100)]


# -- synthetic frames ------------------------------------------------------------------
def _episodes(cells: list[dict], reps: int, cost, valid, seed: int = 0) -> pd.DataFrame:
    """One row per (cell, replication, controller); cost(cell, ctrl, r) and valid(...)."""
    rng = np.random.default_rng(seed)
    rows = []
    for i, axes in enumerate(cells):
        for r in range(reps):
            for ctrl in ("mpc", "empc"):
                rows.append({"sweep_hash": "h", "cell": i, "replication": r,
                             "controller": ctrl, "seed": r, **axes,
                             "valid": bool(valid(axes, ctrl, r)),
                             "cost_to_go": float(cost(axes, ctrl, r) + rng.normal(0, 5))})
    return pd.DataFrame(rows)


def _gid(ax, gid: str) -> list:
    return [a for a in ax.get_children() if a.get_gid() == gid]


def _heights(ax, gid: str) -> np.ndarray:
    bars = sorted(_gid(ax, gid), key=lambda p: p.get_x())
    return np.array([b.get_height() for b in bars])


def _t_half(x: np.ndarray) -> float:
    return float(stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))


@pytest.fixture(scope="module")
def capacity_frame() -> pd.DataFrame:
    caps = ["[100]", "[0]", "[10]"]  # stored order is not plotting order
    cells = [{"world.map_id": m, "map_id": m, "network.capacities": c}
             for m in (160, 878) for c in caps]
    base = {160: 1000.0, 878: 600.0}

    def cost(ax, ctrl, r):
        c = json.loads(ax["network.capacities"])[0]
        return base[ax["world.map_id"]] * (1.0 if ctrl == "mpc" else 1.0 - c / 250) + 3 * r

    def valid(ax, ctrl, r):  # some failures; no valid E-MPC at map 878, c = 0
        if ax["world.map_id"] == 878 and ax["network.capacities"] == "[0]" and ctrl == "empc":
            return False
        return (r + len(ctrl)) % 4 != 0

    return _episodes(cells, 8, cost, valid)


def _expected(df: pd.DataFrame, m: int, cap: str, ctrl: str) -> np.ndarray:
    g = df[(df["world.map_id"] == m) & (df["network.capacities"] == cap)
           & (df["controller"] == ctrl) & df["valid"]]
    return g["cost_to_go"].to_numpy()


def test_fig5_bar_heights_errors_labels(capacity_frame: pd.DataFrame) -> None:
    df = capacity_frame
    fig = fig5_bars(df, "network.capacities", "Fig. 5a")
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 2
    order = ["[0]", "[10]", "[100]"]
    for ax, m in zip(fig.axes, (160, 878), strict=True):
        assert ax.get_title("left") == f"map {m}"
        # the value, then the valid episodes behind the bars (MPC|E-MPC)
        assert [t.get_text().split("\n")[0] for t in ax.get_xticklabels()] == ["0", "10",
                                                                              "100"]
        for ctrl in ("mpc", "empc"):
            want = [(_expected(df, m, c, ctrl).mean() if len(_expected(df, m, c, ctrl))
                     else np.nan) for c in order]
            np.testing.assert_allclose(_heights(ax, ctrl), want, equal_nan=True)
        # error bars of the MPC bars: the t-interval around the mean
        bar_container = next(c for c in ax.containers
                             if getattr(c, "patches", None) and c.patches[0].get_gid() == "mpc")
        segs = bar_container.errorbar.lines[2][0].get_segments()
        for seg, c in zip(segs, order, strict=True):
            x = _expected(df, m, c, "mpc")
            assert seg[0][1] == pytest.approx(x.mean() - _t_half(x))
            assert seg[1][1] == pytest.approx(x.mean() + _t_half(x))
        # the paired change, over replications where both controllers are valid
        labels = [t.get_text() for t in _gid(ax, "reduction")]
        want_labels = []
        for c in order:
            g = df[(df["world.map_id"] == m) & (df["network.capacities"] == c) & df["valid"]]
            p = g.pivot(index="replication", columns="controller", values="cost_to_go")
            p = p.dropna() if {"mpc", "empc"} <= set(p.columns) else p.iloc[0:0]
            want_labels.append("n/a" if p.empty else
                               f"{100 * (p['empc'] - p['mpc']).mean() / p['mpc'].mean():+.0f}%")
        assert labels == want_labels
    assert "n/a" in [t.get_text() for t in _gid(fig.axes[1], "reduction")]
    assert "-39%" in [t.get_text() for t in _gid(fig.axes[0], "reduction")]


def test_fig5_sensing_one_panel_per_map_groups() -> None:
    cells = [{"world.map_id": m, "map_id": m} for m in (878, 160)]
    df = _episodes(cells, 6, lambda ax, c, r: (3000 if c == "mpc" else 1500) + ax["map_id"],
                   lambda ax, c, r: True)
    fig = fig5_bars(df, "world.map_id", "Fig. 5e")
    [ax] = fig.axes
    assert [t.get_text() for t in ax.get_xticklabels()] == ["map 160\n6|6", "map 878\n6|6"]
    for ctrl in ("mpc", "empc"):
        want = [df[(df.map_id == m) & (df.controller == ctrl)].cost_to_go.mean()
                for m in (160, 878)]
        np.testing.assert_allclose(_heights(ax, ctrl), want)


def test_fig5_rejects_missing_axis(capacity_frame: pd.DataFrame) -> None:
    with pytest.raises(ValueError, match="network.latency"):
        fig5_bars(capacity_frame, "network.latency", "x")


def test_fig6_heatmap_values_orientation_and_minimum() -> None:
    betas, omegas = [0.0, 0.5, 1.0], [900, 180, 3600]
    cells = [{"map_id": 160, "prior.beta": b, "prior.omega": o} for b in betas for o in omegas]

    def cost(ax, ctrl, r):
        if ctrl == "mpc":
            return 5000.0  # must not enter the heat map
        b, o = ax["prior.beta"], ax["prior.omega"]
        return 1000 - 0.05 * o - 400 * b + 500 * b * b  # minimum at beta 0.5, Omega 3600

    df = _episodes(cells, 6, cost, lambda ax, c, r: r != 2)
    fig = fig6_heatmap(df)
    ax = fig.axes[0]
    [im] = [a for a in ax.get_children() if isinstance(a, AxesImage)]
    mat = np.asarray(im.get_array())
    rows, cols = [1.0, 0.5, 0.0], [180, 900, 3600]  # beta 1.0 on top, Omega ascending
    assert [t.get_text() for t in ax.get_yticklabels()] == ["1", "0.5", "0"]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["180", "900", "3600"]
    ok = df[(df.controller == "empc") & df.valid]
    want = np.array([[ok[(ok["prior.beta"] == b) & (ok["prior.omega"] == o)].cost_to_go.mean()
                      for o in cols] for b in rows])
    np.testing.assert_allclose(mat, want)
    assert im.origin == "upper"
    [box] = _gid(ax, "minimum")
    i, j = np.unravel_index(np.argmin(want), want.shape)
    assert (rows[i], cols[j]) == (0.5, 3600)
    assert box.get_xy() == pytest.approx((j - 0.5, i - 0.5))
    values = _gid(ax, "value")
    assert len(values) == 9 and values[i * 3 + j].get_fontweight() == "bold"
    assert values[0].get_text() == f"{want[0, 0]:.0f}"


def test_sort_loads_by_sojourn_unstable_last() -> None:
    assert sojourn_time(10, 100) == pytest.approx(1 / 90)
    assert math.isinf(sojourn_time(100, 80))
    got = sort_loads(PAPER_LOADS + [(120, 100)])
    w = [sojourn_time(*p) for p in got]
    assert w == sorted(w)
    assert got[0] == (100, 500) and got[-2:] == [(80, 100), (120, 100)]
    assert got == [(100, 500), (50, 400), (80, 400), (20, 300), (50, 300), (10, 200),
                   (20, 200), (10, 100), (80, 100), (120, 100)]


def test_fig7_heatmaps_columns_sorted_cost_and_pof() -> None:
    loads = [(10, 100), (80, 100), (120, 100), (100, 500), (20, 200)]
    ns = [10, 5]
    cells = [{"map_id": 160, "network.n_servers": n, "network.load_lambda": lam,
              "network.load_mu": mu} for n in ns for lam, mu in loads]

    def cost(ax, ctrl, r):
        return 800 - 10 * ax["network.n_servers"] + ax["network.load_lambda"]

    def valid(ax, ctrl, r):  # failures rise with lambda, fall with N
        return r >= (ax["network.load_lambda"] // 40) - ax["network.n_servers"] // 10

    df = _episodes(cells, 10, cost, valid)
    fig = fig7_heatmaps(df)
    images = [a for ax in fig.axes for a in ax.get_children() if isinstance(a, AxesImage)]
    assert len(images) == 2
    cost_im, pof_im = images
    order = [(100, 500), (20, 200), (10, 100), (80, 100), (120, 100)]
    ax0 = cost_im.axes
    ticks = [t.get_text().split("\n")[0] for t in ax0.get_xticklabels()]
    assert ticks == [f"({a}, {b})" for a, b in order]
    assert ax0.get_xticklabels()[-1].get_text().endswith("unstable")
    assert [t.get_text() for t in ax0.get_yticklabels()] == ["5", "10"]
    e = df[df.controller == "empc"]
    want_cost, want_pof = np.zeros((2, 5)), np.zeros((2, 5))
    for i, n in enumerate([5, 10]):
        for j, (lam, mu) in enumerate(order):
            g = e[(e["network.n_servers"] == n) & (e["network.load_lambda"] == lam)
                  & (e["network.load_mu"] == mu)]
            want_cost[i, j] = g[g.valid].cost_to_go.mean()
            want_pof[i, j] = (~g.valid).sum() / len(g)
    np.testing.assert_allclose(np.asarray(cost_im.get_array()), want_cost)
    np.testing.assert_allclose(np.asarray(pof_im.get_array()), want_pof)
    assert want_pof.max() > 0 and cost_im.origin == "lower"
    texts = [t.get_text() for t in _gid(pof_im.axes, "value")]
    assert texts == [f"{v:.2f}" for v in want_pof.ravel()]


def test_fig8_random_maps_pooled_over_options() -> None:
    cells = [{"world.map_id": m, "map_id": m, "network.n_servers": n, "network.latency": d}
             for m in (7, 3, 12) for n, d in ((1, 0), (20, 2))]

    def cost(ax, ctrl, r):
        gain = 0 if ctrl == "mpc" else -100 * (1 + ax["network.latency"])
        return 500 + ax["map_id"] * 10 + gain

    df = _episodes(cells, 5, cost,
                   lambda ax, c, r: (r + ax["map_id"] + ax["network.latency"]) % 5 != 0)
    fig = fig8_random_maps(df)
    ax = fig.axes[0]
    assert [t.get_text().split("\n")[0] for t in ax.get_xticklabels()] == ["3", "7", "12"]
    for ctrl in ("mpc", "empc"):
        want, half = [], []
        for m in (3, 7, 12):
            g = df[(df.map_id == m) & (df.controller == ctrl) & df.valid]
            per_seed = np.array([g[g.replication == r].cost_to_go.mean()
                                 for r in sorted(set(g.replication))])
            want.append(per_seed.mean())
            half.append(_t_half(per_seed))  # over replications, not over episodes
        np.testing.assert_allclose(_heights(ax, ctrl), want)
        bars = next(c for c in ax.containers
                    if getattr(c, "patches", None) and c.patches[0].get_gid() == ctrl)
        segs = bars.errorbar.lines[2][0].get_segments()
        np.testing.assert_allclose([s[1][1] - s[0][1] for s in segs], 2 * np.array(half))
    assert len(_gid(ax, "reduction")) == 3


def test_registry_and_build_figure(capacity_frame: pd.DataFrame) -> None:
    assert list(FIGURES) == ["5a", "5b", "5c", "5d", "5e", "5f", "6", "7", "8"]
    root = Path(__file__).resolve().parents[1] / "scenarios"
    for file, builder, _axis in FIGURES.values():
        assert file is None or (root / file).exists()
        assert callable(builder)
    fig = build_figure("5a", capacity_frame)
    assert "5a" in fig._suptitle.get_text()
    with pytest.raises(ValueError, match="unknown"):
        build_figure("9", capacity_frame)


def test_random_maps_scenario_is_one_product_grid() -> None:
    sc = random_maps_scenario([0, 1, 2])
    cells = sc.cells()
    assert len(cells) == 3 * len(RANDOM_MAP_OPTIONS) == 30
    ov, cell = cells[len(RANDOM_MAP_OPTIONS) - 1]
    assert ov["world.map_id"] == 0 and cell.network.n_servers == 20
    assert cell.network.latency == 4 and cell.network.capacities == (5, 10, 20, 40)
    assert cells[0][1].network.capacities == (0,) and cells[0][1].network.latency == 0


def test_fig4_two_panels_with_trajectories() -> None:
    sc = Scenario().with_overrides({"world.map_id": 160, "mpc.max_ticks": 40,
                                    "network.n_servers": 1, "network.latency": 0,
                                    "sensing.kind": "icy"})
    fig = fig4_map_views(sc, 0)
    assert fig.get_suptitle().startswith("Fig. 4: map 160")
    assert len([a for a in fig.axes if "blind-spot ticks" in " ".join(a.get_title().split())
                ]) == 2
    mpc_ax, empc_ax = fig.axes[:2]
    assert "standard MPC" in mpc_ax.get_title() and "E-MPC" in empc_ax.get_title()
    legend = [t.get_text() for t in fig.legends[0].get_texts()]  # one for both panels
    assert any(t.startswith("standard MPC (") for t in legend)
    assert any(t.startswith("E-MPC (") for t in legend)
    for ax in (mpc_ax, empc_ax):
        assert ax.get_legend() is None
        assert _gid(ax, "high_cost:icy")
    assert _gid(empc_ax, "servers") and not _gid(mpc_ax, "servers")


# -- the reproduce script and the CLI on a real (tiny) store ------------------------------
@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, int]:
    tmp = tmp_path_factory.mktemp("paper")
    rc = reproduce_paper.main(["--figures", "5a", "--replications", "2", "--set",
                               "mpc.max_ticks=40", "--workers", "0", "--quiet",
                               "--store", str(tmp / "p.db"), "--out", str(tmp / "figs")])
    return tmp / "p.db", tmp / "figs", rc


def test_reproduce_paper_smoke(smoke: tuple[Path, Path, int]) -> None:
    store, figs, rc = smoke
    assert rc == 0
    assert sorted(p.name for p in figs.iterdir()) == ["fig5a.png"]
    assert (figs / "fig5a.png").read_bytes()[:8] == PNG
    from emcsim import load_results

    df = load_results(store)
    assert len(df) == 2 * 6 * 2 * 2 and (df.ticks <= 40).all()


def test_reproduce_paper_plan_only(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert reproduce_paper.main(["--plan-only", "--figures", "7,5a", "--store",
                                 str(tmp_path / "none.db")]) == 0
    out = capsys.readouterr().out
    assert "fig 5a: compute_capacity: 12 cells x 10 replications x 2 controllers = 240" in out
    assert "fig 7: multi_agent: 81 cells x 10 replications x 2 controllers = 1620" in out
    # standard MPC runs once per MPC-equivalent cells: fig 5a has 12 E-MPC cells and 2 maps,
    # fig 7 81 E-MPC cells on one map -> (120 + 20) + (810 + 10) episodes run
    assert "240 rows, 140 episodes run" in out and "1620 rows, 820 episodes run" in out
    assert "total: 960 episodes" in out and not (tmp_path / "none.db").exists()
    assert reproduce_paper.main(["--figures", "5z", "--plan-only"]) == 2


@pytest.mark.parametrize("value", ["/etc/passwd", "../outside.geojson"])
def test_reproduce_paper_confines_set_paths(value: str, capsys: pytest.CaptureFixture[str],
                                            tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """A path given by ``--set`` stays in the working directory, as the CLI's own do."""
    monkeypatch.chdir(tmp_path)
    assert reproduce_paper.main(["--plan-only", "--figures", "5a", "--set",
                                 f"world.source={value}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--set world.source" in err[0] and "leaves" in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_cli_plot(smoke: tuple[Path, Path, int], tmp_path: Path,
                  capsys: pytest.CaptureFixture[str]) -> None:
    store = smoke[0]
    out = tmp_path / "f.png"
    assert cli_main(["plot", str(store), "--figure", "5a", "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == PNG and "figure 5a" in capsys.readouterr().out
    assert cli_main(["plot", str(store), "--figure", "9", "-o", str(out)]) == 2
    assert "--figure" in capsys.readouterr().err
    assert cli_main(["plot", str(tmp_path / "missing.db"), "--figure", "5a", "-o",
                     str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err
    # --sweep (alias --scenario-hash) is resolved against the store first (issue 11): an
    # unknown hash is refused naming the option and listing the stored sweeps
    assert cli_main(["plot", str(store), "--figure", "5a", "--scenario-hash", "0" * 16,
                     "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--scenario-hash" in err and len(err.strip().splitlines()) == 1
    assert "neither the name nor the hash of a stored sweep" in err and "compute_capacity" in err
    assert cli_main(["plot", "--store", str(store), "--figure", "5a", "--sweep",
                     "compute_capacity", "-o", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["figure"] == "5a"
