"""Tests of analysis/sampling_real_costs.py: best of M uniform samples on real cost tables.

* the exact ``E[min of M]`` formula against exhaustive enumeration and a brute-force
  Monte Carlo on small random tables;
* the engine's cost table at the start pose against the independent NumPy evaluation
  (:mod:`emcsim.control.numpy_cost`) and against single-index :func:`plan_tick` calls;
* ``main`` end to end on small options (JSON structure, ratios in (0, 1], the figure).
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from analysis import sampling_real_costs as src
from emcsim.config import Scenario
from emcsim.control.cost import nearest_reference_index, reference_segment
from emcsim.control.engine import engine_arrays
from emcsim.control.mpc import EngineArrays, make_scratch, plan_tick, tick_weights
from emcsim.control.numpy_cost import evaluate_numpy
from emcsim.world.world import World, world_for

# -- (a) the exact order statistic -------------------------------------------------------


def test_expected_min_matches_exhaustive_enumeration() -> None:
    """Every one of the K^M equally likely index tuples, with a tie in the table."""
    table = np.array([3.0, 1.5, 2.0, 1.5, 7.0])
    k = len(table)
    for m in (1, 2, 3, 4):
        mins = [min(table[list(t)]) for t in itertools.product(range(k), repeat=m)]
        assert src.expected_min(table, [m])[0] == pytest.approx(np.mean(mins), abs=1e-12)
        assert src.variance_min(table, [m])[0] == pytest.approx(np.var(mins), abs=1e-12)
    # M = 1 is the table mean; the gap is zero for a constant table
    assert src.expected_min(table, [1])[0] == pytest.approx(table.mean(), rel=1e-14)
    assert src.expected_min_gap(np.full(6, 2.5), [1, 8]).tolist() == [0.0, 0.0]


@pytest.mark.parametrize("M", [1, 2, 5, 10, 40])
def test_expected_min_matches_brute_force_monte_carlo(M: int) -> None:  # noqa: N803
    """A heavy-tailed random table of K = 37; 100 000 draws, 4 exact SEs (seed 2024)."""
    rng = np.random.default_rng(2024)
    table = rng.lognormal(0.0, 1.0, 37)
    reps = 100_000
    mins = table[rng.integers(0, len(table), (reps, M))].min(axis=1)
    exact = src.expected_min(table, [M])[0]
    se = math.sqrt(src.variance_min(table, [M])[0] / reps)
    assert se > 0
    assert abs(mins.mean() - exact) <= 4 * se, (mins.mean(), exact, se)
    assert mins.var() == pytest.approx(src.variance_min(table, [M])[0], rel=0.05)


def test_uniform_grid_gap_and_doubling_ratio() -> None:
    """A K-point uniform table: the gap is the paper's 1/(M+1) within 1/(K-1)."""
    k = 1000
    grid = np.arange(k) / (k - 1)
    ms = [1, 2, 4, 8, 16, 32]
    g = src.expected_min_gap(grid, ms)
    assert np.all(np.abs(g - 1.0 / (np.array(ms) + 1.0)) <= 1.0 / (k - 1))
    r = src.doubling_ratios(g)
    np.testing.assert_allclose(r, [(m + 1) / (2 * m + 1) for m in ms[:-1]], atol=0.01)
    assert src.doubling_ratios(np.array([0.0, 0.0])) == [None]
    # a uniform table has tail exponent 1 (F(c_min + t) proportional to t)
    assert src.tail_exponent(grid, 100) == pytest.approx(1.0, rel=1e-9)


def test_monte_carlo_min_is_seeded_and_consistent() -> None:
    table = np.random.default_rng(5).exponential(1.0, 50)
    a = src.monte_carlo_min([table, 2 * table], [1, 4, 16], reps=3000, seed=3)
    b = src.monte_carlo_min([table], [1, 4, 16], reps=3000, seed=3, chunk=700)
    np.testing.assert_allclose(a[0][0], b[0][0], rtol=1e-12)  # chunking keeps the draws
    np.testing.assert_allclose(a[1][0], 2 * a[0][0], rtol=1e-12)  # common random numbers
    exact = src.expected_min(table, [1, 4, 16])
    se = np.sqrt(src.variance_min(table, [1, 4, 16]) / 3000)
    assert np.all(np.abs(a[0][0] - exact) <= 4 * se)


# -- (b) the engine's cost table -----------------------------------------------------------


@pytest.fixture(scope="module")
def world() -> World:
    return world_for(Scenario())


@pytest.fixture(scope="module")
def arrays(world: World) -> EngineArrays:
    return engine_arrays(world, Scenario())


def test_cost_table_matches_numpy_evaluation(world: World, arrays: EngineArrays) -> None:
    a = arrays
    k, h = a.bx.shape
    for _, _, pose in src.path_poses(world, 2):
        costs, collides = src.cost_table(a, pose)
        assert costs.shape == (k,) and collides.shape == (k,)
        x, y, th = (float(v) for v in pose)
        n0, _ = nearest_reference_index(a.ref, x, y)
        seg = np.empty((h, 2))
        reference_segment(a.ref, a.spacing, n0, a.step_len, seg)
        idx = np.arange(0, k, 7, dtype=np.int64)  # a subset: every 7th primitive
        ref_costs, ref_coll = evaluate_numpy(a, x, y, th, idx, seg, tick_weights(a, x, y))
        np.testing.assert_allclose(costs[idx], ref_costs, rtol=1e-9, atol=0.0)
        np.testing.assert_array_equal(collides[idx], ref_coll)


def test_cost_table_matches_single_index_plan_tick(world: World,
                                                   arrays: EngineArrays) -> None:
    costs, _ = src.cost_table(arrays, world.start_pose)
    sc = make_scratch(arrays.bx.shape[1], 1)
    x, y, th = (float(v) for v in world.start_pose)
    for j in (0, 1, 17, 500, int(np.argmin(costs)), arrays.bx.shape[0] - 1):
        best, cost, _ = plan_tick(arrays, x, y, th, np.array([j], dtype=np.int64), sc)
        assert best == j
        assert cost == costs[j]


def test_path_poses(world: World) -> None:
    poses = src.path_poses(world, 4)
    assert [p[0] for p in poses][0] == "start" and len(poses) == 5
    np.testing.assert_array_equal(poses[0][2], world.start_pose)
    arcs = [p[1] for p in poses]
    assert arcs == sorted(arcs) and 0.0 < arcs[1] and arcs[-1] < world.reference.length
    for _, arc, pose in poses[1:]:
        i = int(np.searchsorted(world.reference.cumlen, arc))
        np.testing.assert_array_equal(pose[:2], world.reference.points[i])
        assert -math.pi <= pose[2] <= math.pi


# -- (c) the script ---------------------------------------------------------------------------


def test_main_json(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["--poses", "2", "--reps", "300", "--max-m", "64", "--budget-max", "80", "--json"]
    assert src.main(argv) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["scenario"]["map_id"] == 160 and res["scenario"]["K"] == 1000
    assert res["scenario"]["c"] == 10
    assert res["M"] == [1, 2, 4, 8, 16, 32, 64]
    assert res["budget_M"] == [10, 20, 40, 80]
    assert [p["label"] for p in res["poses"]][0] == "start" and len(res["poses"]) == 3
    np.testing.assert_allclose(res["uniform"]["pow"]["ratio"],
                               [(m + 1) / (2 * m + 1) for m in res["M"][:-1]])
    for p in res["poses"]:
        assert len(p["gap"]) == len(res["M"]) and len(p["ratio"]) == len(res["M"]) - 1
        assert len(p["budget_ratio"]) == len(res["budget_M"]) - 1
        for r in p["ratio"] + p["budget_ratio"]:
            assert r is not None and 0.0 < r <= 1.0
        assert all(b <= a for a, b in zip(p["gap"], p["gap"][1:], strict=False))
        assert p["budget_mean_ratio"] == pytest.approx(np.mean(p["budget_ratio"]))
        assert p["min_cost"] <= p["median_cost"] <= p["max_cost"]
        assert 0.0 <= p["collide_fraction"] <= 1.0
        mc = p["mc"]
        assert mc["M"] == sorted(set(res["M"]) | set(res["budget_M"]))
        assert all(z is not None and abs(z) < 5 for z in mc["z"])
        i = mc["M"].index(10)
        assert mc["exact"][i] - p["min_cost"] == pytest.approx(p["budget_gap"][0], abs=1e-9)
    s = res["summary"]
    assert s["start_budget_mean_ratio"] == res["poses"][0]["budget_mean_ratio"]
    lo, hi = s["along_budget_ratio_range"]
    assert lo <= s["along_budget_mean_ratio"] <= hi


def test_main_table_and_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s.png"
    assert src.main(["--reps", "0", "--max-m", "16", "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.png"], "no temp file left"
    text = capsys.readouterr().out
    assert "map 160, K = 1000" in text and "8->16" in text and "320->640" in text
    assert "Monte Carlo" not in text  # --reps 0: no check
    assert "wrote" in text


@pytest.mark.parametrize("argv", [["--reps", "-1"], ["--max-m", "1"], ["--budget-max", "15"],
                                  ["--poses", "-2"], ["--set", "mpc.c"],
                                  ["--set", "library.K=0"]])
def test_main_rejects_bad_arguments(argv: list[str]) -> None:
    with pytest.raises(SystemExit) as info:
        src.main(argv)
    assert info.value.code == 2
