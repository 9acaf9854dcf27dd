"""Paper IV-A: the expected best cost of M uniform samples (order statistics).

The indices come from the engine's sampler
(:func:`emcsim.control.sampling.uniform_indices`) fed with uniforms from the
agent's named stream, exactly as an episode draws them. The expected values
are the paper's closed forms:

* uniform costs ``C ~ (c_max - c_min) U(0, 1) + c_min``:
  ``E[min of M] = (c_max - c_min) / (M + 1) + c_min``;
* corridor: a fraction ``gamma`` costs ``c_min``, the rest ``c_max``:
  ``E[min of M] = (1 - gamma)^M c_max + (1 - (1 - gamma)^M) c_min``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from emcsim.config import Scenario
from emcsim.control.mpc import make_scratch, plan_tick
from emcsim.control.sampling import uniform_indices
from emcsim.rng import stream
from emcsim.sim.episode import engine_arrays
from emcsim.world.world import make_world

K = 1000
C_MIN, C_MAX = 2.0, 7.0
SPAN = C_MAX - C_MIN
R = 20_000  # replications per M


def _sample_mins(table: np.ndarray, M: int, seed: int, reps: int = R) -> np.ndarray:  # noqa: N803
    """min over M sampled entries of ``table``, for each of ``reps`` replications."""
    u = stream(seed, "agent", 0).random((reps, M))
    idx = uniform_indices(u, len(table))
    return table[idx].min(axis=1)


def _mean_and_se(x: np.ndarray) -> tuple[float, float]:
    return float(x.mean()), float(x.std(ddof=1) / math.sqrt(len(x)))


# -- the sampler itself -------------------------------------------------------------------


def test_uniform_indices_range_and_edges() -> None:
    for k in (1, 2, 7, 1000, 100_000):
        u = np.array([0.0, np.nextafter(1.0, 0.0), 0.5])
        idx = uniform_indices(u, k)
        assert idx.dtype == np.int64
        assert idx[0] == 0 and idx[1] == k - 1 and idx[2] == k // 2
    u = stream(0, "agent", 0).random((3, 4))
    assert uniform_indices(u, 9).shape == (3, 4)
    assert uniform_indices(np.ones(2), 9).tolist() == [8, 8], "u = 1 is clipped to K - 1"


def test_uniform_indices_are_uniform() -> None:
    k, n = 50, 200_000
    idx = uniform_indices(stream(1, "agent", 0).random(n), k)
    counts = np.bincount(idx, minlength=k)
    assert counts.sum() == n and len(counts) == k
    assert stats.chisquare(counts).pvalue > 1e-4


# -- (a) uniformly spread costs -------------------------------------------------------------


def _uniform_table() -> np.ndarray:
    return C_MIN + SPAN * np.arange(K) / (K - 1)


def _exact_discrete(M: int) -> float:  # noqa: N803
    """E[min of M] for the K-point table: c_min + span/(K-1) sum_{j>=1} P(min index >= j)."""
    j = np.arange(1, K)
    return C_MIN + SPAN / (K - 1) * float((((K - j) / K) ** M).sum())


@pytest.mark.parametrize("M", [1, 2, 5, 10, 50, 200])
def test_uniform_costs_mean_min_matches_theory(M: int) -> None:  # noqa: N803
    theory = SPAN / (M + 1) + C_MIN
    # The table is a K-point grid, not a continuum: the right-endpoint Riemann sum
    # of int_0^1 (1 - t)^M dt differs from 1/(M+1) by at most span/(K-1).
    bias = SPAN / (K - 1)
    assert abs(_exact_discrete(M) - theory) <= bias
    mins = _sample_mins(_uniform_table(), M, seed=100 + M)
    mean, se = _mean_and_se(mins)
    assert se > 0
    assert abs(mean - theory) <= 4 * se + bias, (mean, theory, se, bias)
    # Without the discretisation bias, against the exact discrete expectation.
    assert abs(mean - _exact_discrete(M)) <= 4 * se


def test_uniform_costs_halving_rule() -> None:
    """Paper: each doubling of M roughly halves the distance to c_min."""
    gaps = []
    for M in (5, 10, 20, 40):  # noqa: N806
        mean, _ = _mean_and_se(_sample_mins(_uniform_table(), M, seed=200 + M))
        gaps.append(mean - C_MIN)
    ratios = np.array(gaps[1:]) / np.array(gaps[:-1])
    theory = np.array([(5 + 1) / (10 + 1), (10 + 1) / (20 + 1), (20 + 1) / (40 + 1)])
    np.testing.assert_allclose(ratios, theory, rtol=0.05)


# -- (b) corridor ---------------------------------------------------------------------------


@pytest.mark.parametrize(("gamma", "M"), [
    (0.05, 1), (0.05, 2), (0.05, 5), (0.05, 10), (0.05, 20), (0.05, 50),
    (0.2, 1), (0.2, 2), (0.2, 5), (0.2, 10), (0.2, 20),
])
def test_corridor_mean_min_matches_theory(gamma: float, M: int) -> None:  # noqa: N803
    n_cheap = round(gamma * K)
    assert n_cheap == gamma * K, "gamma K is an integer"
    table = np.full(K, C_MAX)
    table[:n_cheap] = C_MIN  # a step function of the index
    p = (1 - gamma) ** M  # probability that no sample hits the corridor
    theory = p * C_MAX + (1 - p) * C_MIN
    # Enough replications that the miss count is far from 0 (normal approximation).
    assert R * p * (1 - p) >= 100
    mins = _sample_mins(table, M, seed=300 + M + int(1000 * gamma))
    mean, se = _mean_and_se(mins)
    assert abs(mean - theory) <= 4 * se, (mean, theory, se)
    # The sample SE agrees with the Bernoulli one.
    assert se == pytest.approx(SPAN * math.sqrt(p * (1 - p) / R), rel=0.1)
    if M == 1:  # paper eq. (2): the single-sample expectation
        assert theory == pytest.approx((1 - gamma) * C_MAX + gamma * C_MIN, rel=1e-15)


# -- (c) end to end with the real engine ------------------------------------------------------


@pytest.fixture(scope="module")
def engine() -> tuple:
    sc = Scenario().with_overrides({"world.map_id": 160})
    world = make_world(160, sc)
    arrays = engine_arrays(world, sc)
    full = make_scratch(world.library.H, world.library.K)
    ref = world.reference.points
    mid = len(ref) // 2
    d = ref[mid + 5] - ref[mid]
    poses = [tuple(world.start_pose), (ref[mid, 0], ref[mid, 1], math.atan2(d[1], d[0]))]
    tables = []
    for x, y, th in poses:
        plan_tick(arrays, x, y, th, np.arange(world.library.K, dtype=np.int64), full)
        tables.append((full.costs.copy(), full.collides.copy()))
    return world, arrays, poses, tables


@pytest.mark.parametrize("which", [0, 1])
@pytest.mark.parametrize("M", [1, 10, 100])
def test_plan_tick_returns_the_argmin_of_the_full_table(engine: tuple, which: int,
                                                        M: int) -> None:  # noqa: N803
    world, arrays, poses, tables = engine
    x, y, th = poses[which]
    table, collides = tables[which]
    assert np.all(np.isfinite(table))
    k = world.library.K
    sc = make_scratch(world.library.H, M)
    idx_all = uniform_indices(stream(7 + which, "agent", 0).random((300, M)), k)
    got = np.empty(len(idx_all))
    for r, idx in enumerate(idx_all):
        best, cost, all_c = plan_tick(arrays, x, y, th, idx, sc)
        first = int(idx[int(np.argmin(table[idx]))])  # numpy argmin: first on ties
        assert best == first
        assert cost == table[first]
        assert all_c == bool(collides[idx].all())
        got[r] = cost
    # The mean best cost against the exact order statistic of this table.
    s = np.sort(table)
    i = np.arange(1, k + 1)
    exact = float((s * (((k - i + 1) / k) ** M - ((k - i) / k) ** M)).sum())
    mean, se = _mean_and_se(got)
    assert abs(mean - exact) <= 4 * se + 1e-12
