"""Tests of the map view's fleet overlay and of the episode animation."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
import shapely
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import PathPatch
from PIL import Image

from emcsim.config import Scenario
from emcsim.plots.animate import (
    animate_episode,
    fleet_layout,
    frame_ticks,
    primitives_in_world,
    save_animation,
)
from emcsim.plots.mapview import GIDS, plot_map, save_figure, shapely_path
from emcsim.sim.episode import run_episode
from emcsim.world.world import world_for

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
GIF_MAGIC = b"GIF8"
N = 5


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return Scenario().with_overrides({"world.map_id": 160, "mpc.max_ticks": 40,
                                      "network.n_servers": N, "network.latency": 1})


@pytest.fixture(scope="module")
def world(scenario):
    return world_for(scenario)


@pytest.fixture(scope="module")
def episode(scenario):
    return run_episode(scenario, 3, controller="empc", trace=True)


@pytest.fixture(scope="module")
def layout(scenario, world):
    return fleet_layout(scenario, world, 3)


def _with_gid(ax, gid: str) -> list:
    return [a for a in ax.get_children() if a.get_gid() == gid]


def _high_cost() -> list[tuple[str, shapely.Polygon]]:
    ring = shapely.Point(0.7, 0.6).buffer(0.06).difference(shapely.Point(0.7, 0.6).buffer(0.02))
    return [("icy", shapely.box(0.3, 0.3, 0.45, 0.4)), ("mud", ring)]


def test_plot_map_without_options_adds_no_fleet_artists(world):
    fig = plot_map(world.map, world.reference)
    ax = fig.axes[0]
    assert isinstance(fig, Figure) and len(fig.axes) == 1
    for gid in GIDS.values():
        assert not _with_gid(ax, gid)
    assert not [a for a in ax.get_children() if str(a.get_gid()).startswith("high_cost")]


def test_plot_map_all_options_counts_and_png(world, layout, tmp_path):
    pos = layout["positions"]
    caps = np.array([5, 10, 20, 40, 10])  # several capacities: each triangle says its own
    replies = np.array([0, 3, 10, 40, 2])
    fig = plot_map(world.map, world.reference, servers=pos, capacities=caps,
                   coverage_range=layout["coverage_range"], regions=layout["regions"],
                   replies=replies, regions_high_cost=_high_cost())
    ax = fig.axes[0]
    (markers,) = _with_gid(ax, GIDS["servers"])
    np.testing.assert_allclose(markers.get_offsets(), pos)
    np.testing.assert_allclose(markers.get_array(), replies)
    sizes = markers.get_sizes()
    assert np.argmax(sizes) == 3 and np.argmin(sizes) == 0  # scaled by replies
    # five servers of several capacities: each triangle says its c (on white, at 8 pt),
    # and the legend says the set
    assert [t.get_text() for t in _with_gid(ax, GIDS["capacity"])] == [f"c = {c:g}" for c in caps]
    labels = fig.legends[0].get_texts() if fig.legends else ax.get_legend().get_texts()
    assert any("c = {" in t.get_text() for t in labels)
    many = plot_map(world.map, servers=np.tile(pos, (2, 1)), capacities=np.tile(caps, 2))
    assert _with_gid(many.axes[0], GIDS["capacity"]) == []  # ten: the legend alone
    circles = _with_gid(ax, GIDS["coverage"])
    assert len(circles) == N
    assert all(math.isclose(c.get_radius(), 0.4) for c in circles)
    assert len(_with_gid(ax, GIDS["region"])) == N
    assert len(_with_gid(ax, "high_cost:icy")) == 1
    assert len(_with_gid(ax, "high_cost:mud")) == 1
    # the colorbar: an inset of the map's axes, as tall as the map
    assert len(fig.axes) == 1 and [c.get_gid() for c in ax.child_axes] == [GIDS["replies"]]
    labels = ax.get_legend_handles_labels()[1]
    for label in ("icy road", "mud area", "Voronoi regions", "coverage r = 0.4 map units",
                  f"edge servers ({N}), c = {{5, 10, 20, 40}}"):
        assert labels.count(label) == 1

    out = save_figure(fig, tmp_path / "fleet.png")
    assert out.read_bytes()[:8] == PNG_MAGIC
    assert os.listdir(tmp_path) == ["fleet.png"]


def test_plot_map_accepts_region_objects(world):
    from emcsim.world.regions import Region

    fig = plot_map(world.map, regions_high_cost=[Region("mud", (0.2, 0.2, 0.3, 0.3))])
    (patch,) = _with_gid(fig.axes[0], "high_cost:mud")
    np.testing.assert_allclose(patch.get_path().get_extents().bounds, (0.2, 0.2, 0.1, 0.1))


def test_plot_map_servers_without_replies_or_range(world, layout):
    fig = plot_map(world.map, servers=layout["positions"])
    ax = fig.axes[0]
    assert len(_with_gid(ax, GIDS["servers"])) == 1
    assert not _with_gid(ax, GIDS["coverage"])  # whole-map coverage: no circles
    assert len(fig.axes) == 1


@pytest.mark.parametrize("kwargs", [
    {"capacities": np.ones(N)},
    {"replies": np.ones(N)},
    {"coverage_range": 0.4},
    {"servers": np.zeros((N, 3))},
    {"servers": "pos", "capacities": np.ones(N + 1)},
    {"servers": "pos", "replies": -np.ones(N)},
    {"servers": "pos", "coverage_range": 0.0},
    {"servers": "pos", "regions": [shapely.box(0, 0, 1, 1)]},
    {"regions_high_cost": [("lava", shapely.box(0, 0, 0.1, 0.1))]},
])
def test_plot_map_rejects_bad_options(world, layout, kwargs):
    kw = {k: layout["positions"] if isinstance(v, str) else v for k, v in kwargs.items()}
    with pytest.raises(ValueError):
        plot_map(world.map, **kw)


def _filled(geom, points: list[tuple[float, float]]) -> list[bool]:
    """Whether each point is painted when ``shapely_path(geom)`` is filled (100 px/unit)."""
    fig = Figure(figsize=(1, 1), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_axis_off()
    ax.add_patch(PathPatch(shapely_path(geom), facecolor="black", edgecolor="none"))
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    return [bool(rgba[99 - int(y * 100), int(x * 100), 0] < 128) for x, y in points]


def test_shapely_path_keeps_holes():
    ring = shapely.box(0, 0, 1, 1).difference(shapely.box(0.4, 0.4, 0.6, 0.6))
    assert _filled(ring, [(0.2, 0.2), (0.5, 0.5)]) == [True, False]
    multi = shapely.MultiPolygon([shapely.box(0, 0, 0.1, 0.1), shapely.box(0.5, 0.5, 0.6, 0.6)])
    assert _filled(multi, [(0.05, 0.05), (0.55, 0.55), (0.3, 0.3)]) == [True, True, False]
    with pytest.raises(TypeError):
        shapely_path(shapely.Point(0, 0))


def test_primitives_in_world_rotates_and_translates(world):
    lib = world.library
    j = np.array([0, 7, lib.K - 1])
    np.testing.assert_allclose(primitives_in_world(lib, np.zeros(3), j), lib.poses[j, :, :2])
    p = primitives_in_world(lib, np.array([0.2, 0.3, math.pi / 2]), 7)
    assert p.shape == (lib.H, 2)
    np.testing.assert_allclose(p[:, 0], 0.2 - lib.poses[7, :, 1], atol=1e-12)
    np.testing.assert_allclose(p[:, 1], 0.3 + lib.poses[7, :, 0], atol=1e-12)


def test_frame_ticks():
    assert frame_ticks(40, 5) == [0, 5, 10, 15, 20, 25, 30, 35, 40]
    assert frame_ticks(7, 3) == [0, 3, 6, 7]
    assert frame_ticks(0, 5) == [0]
    for n, every in [(40, 5), (7, 3), (1, 1), (12, 100)]:
        assert len(frame_ticks(n, every)) == math.ceil(n / every) + 1
    with pytest.raises(ValueError):
        frame_ticks(10, 0)


def test_fleet_layout_is_the_episode_fleet(scenario, world, layout):
    again = fleet_layout(scenario, world, 3)
    np.testing.assert_array_equal(again["positions"], layout["positions"])
    assert layout["positions"].shape == (N, 2)
    assert layout["capacities"].shape == (N,)
    assert layout["coverage_range"] == 0.4
    assert len(layout["regions"]) == N
    assert all(r.contains(shapely.Point(p)) for r, p in zip(layout["regions"],
                                                           layout["positions"], strict=True))
    x, y = world.start_pose[:2]
    idx = layout["reach_fn"](x, y)
    assert set(idx) <= set(range(N))
    d = np.hypot(*(layout["positions"][idx] - [x, y]).T)
    assert (d <= 0.4 + 1.0 / scenario.network.coverage_resolution).all()
    empty = fleet_layout(scenario.with_overrides({"network.n_servers": 0}), world, 3)
    assert empty["positions"].shape == (0, 2) and empty["regions"] == []


def test_animate_episode_writes_gif(world, episode, layout, tmp_path):
    tr = episode.trace
    n = len(tr.chosen)
    assert n == episode.ticks and len(tr.poses) == n + 1
    rng = np.random.default_rng(0)
    calls: list[int] = []

    def candidates(t: int, pose: np.ndarray) -> np.ndarray:
        calls.append(t)
        return primitives_in_world(world.library, pose, rng.integers(0, world.library.K, 8))

    every = 5
    anim = animate_episode(world, tr, servers=layout["positions"],
                           coverage_range=layout["coverage_range"], reach_fn=layout["reach_fn"],
                           capacities=layout["capacities"], regions=layout["regions"],
                           candidates_fn=candidates, every=every, fps=10)
    expected = math.ceil(n / every) + 1
    assert anim.frame_ticks == frame_ticks(n, every) and len(anim.frame_ticks) == expected
    out = save_animation(anim, tmp_path / "episode.gif")
    assert out.read_bytes()[:4] == GIF_MAGIC
    assert os.listdir(tmp_path) == ["episode.gif"]
    with Image.open(out) as im:
        assert im.n_frames == expected
        assert im.info["duration"] == 100  # 10 fps
    assert set(calls) == set(anim.frame_ticks)

    # the artists hold the last frame: whole trail, no plan, the servers in reach
    ax = anim._fig.axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    assert len(lines["executed"].get_xdata()) == n + 1
    assert len(lines["predicted (chosen)"].get_xdata()) == 0
    (ring,) = [c for c in ax.collections if c.get_label() == "servers in reach"]
    x, y = tr.poses[-1, :2]
    np.testing.assert_allclose(ring.get_offsets(),
                               layout["positions"][layout["reach_fn"](x, y)].reshape(-1, 2))
    assert ax.get_title().startswith(f"map 160\ntick {n}/{n}, t = {n * 0.01:.2f} s")


def test_animate_episode_without_servers(world, episode, tmp_path):
    anim = animate_episode(world, episode.trace, every=20)
    out = save_animation(anim, tmp_path / "bare.gif", dpi=40)
    with Image.open(out) as im:
        assert im.n_frames == math.ceil(episode.ticks / 20) + 1


@pytest.mark.filterwarnings("ignore:Animation was deleted")
def test_save_animation_errors_leave_nothing(world, episode, tmp_path):
    tr = episode.trace
    with pytest.raises(ValueError):
        animate_episode(world, tr, every=0)

    anim = animate_episode(world, tr, every=20)
    missing = tmp_path / "nope" / "episode.gif"
    with pytest.raises(FileNotFoundError):
        save_animation(anim, missing)
    assert not missing.parent.exists()
    with pytest.raises(ValueError):
        save_animation(anim, tmp_path / "episode.png")

    (tmp_path / "taken.gif").mkdir()  # the destination is a folder: the rename fails
    with pytest.raises(OSError):
        save_animation(anim, tmp_path / "taken.gif", dpi=40)
    assert sorted(os.listdir(tmp_path)) == ["taken.gif"]
    assert os.listdir(tmp_path / "taken.gif") == []

    def broken(t: int, pose: np.ndarray) -> np.ndarray:
        if t > 0:
            raise RuntimeError("boom")
        return primitives_in_world(world.library, pose, np.arange(3))

    bad = animate_episode(world, tr, every=20, candidates_fn=broken)
    with pytest.raises(RuntimeError, match="boom"):
        save_animation(bad, tmp_path / "broken.gif", dpi=40)
    assert sorted(os.listdir(tmp_path)) == ["taken.gif"]
