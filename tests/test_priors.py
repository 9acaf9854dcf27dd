"""Priors from localized observation histories (paper II-B3, IV-D, Appendix).

Statistical checks are seeded and use the level p > 1e-3: chi-square
goodness of fit (bins of expectation < 5 pooled into one) and exact two-sided
binomial tests for the Appendix's probabilities.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from emcsim.control.priors import (
    NO_ANCHOR,
    LaplacePrior,
    PriorHistory,
    PriorSampler,
    anchor_key,
    anchor_keys,
    anchor_xy,
    cached_history,
    collect_history,
    prior_indices,
)
from emcsim.control.sampling import uniform_indices
from emcsim.sim.result import EpisodeResult, EpisodeTrace

P_LEVEL = 1e-3
K = 64


def _run(xy: np.ndarray, chosen, cost: float, *, valid: bool = True, seed: int = 0,
         map_id: int = 1, h: str = "s0") -> EpisodeResult:
    """A fake episode whose trace visits ``xy`` (n+1, 2) and executes ``chosen`` (n,)."""
    xy = np.asarray(xy, dtype=np.float64)
    poses = np.column_stack([xy, np.zeros(len(xy))])
    ch = np.asarray(chosen, dtype=np.int64)
    tr = EpisodeTrace(poses, ch, np.ones(len(ch)))
    return EpisodeResult(scenario_hash=h, map_id=map_id, seed=seed, controller="mpc",
                         valid=valid, reason="reached" if valid else "collision",
                         ticks=len(ch), cost_to_go=cost, path_length=1.0, blind_spot_ticks=0,
                         min_clearance=0.1, samples_evaluated=10, generator_version=1,
                         trace=tr)


def _history_at(x: float, y: float, hist: np.ndarray, k: int = K) -> PriorHistory:
    """A history with the indices ``hist`` observed at one anchor."""
    xy = np.tile([x, y], (len(hist) + 1, 1))
    return collect_history([_run(xy, hist, 1.0)], k, 2, trim=0.0)


def _chisquare_p(draws: np.ndarray, p: np.ndarray) -> float:
    obs = np.bincount(draws, minlength=len(p)).astype(float)
    exp = p * len(draws)
    small = exp < 5
    if small.any():
        obs = np.append(obs[~small], obs[small].sum())
        exp = np.append(exp[~small], exp[small].sum())
    keep = exp > 0
    return float(stats.chisquare(obs[keep], exp[keep]).pvalue)


# -- anchors -----------------------------------------------------------------------
def test_anchor_rounding_is_half_up_on_the_scaled_value() -> None:
    assert np.round(0.125, 2) == 0.12  # banker's rounding, not the rule used here
    ax, ay = anchor_xy(anchor_keys(0.125, 0.375, 2), 2)
    assert (ax, ay) == (0.13, 0.38)
    for v in (0.125, 0.135, 0.145, 0.0049999, 0.005, -0.005, 1.0, 0.9951):
        want = int(np.floor(v * 100 + 0.5))
        got = anchor_xy(anchor_keys(v, 0.0, 2), 2)[0] * 100
        assert round(float(got)) == want
    assert anchor_keys(0.1234, 0.5, 3) == anchor_keys(0.1236, 0.5, 3) - 2 ** 32
    assert anchor_keys(0.12349, 0.5, 3) == anchor_keys(0.1230, 0.5, 3)
    assert anchor_keys(0.3, 0.7, 2) == anchor_key(0.3, 0.7, 2)  # heading plays no role


def test_anchor_keys_numba_equals_numpy_and_is_collision_free() -> None:
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.uniform(-0.1, 1.1, 20000), (np.arange(-20, 221) + 0.5) / 200])
    y = np.concatenate([rng.uniform(-0.1, 1.1, 20000), (np.arange(-20, 221) + 0.5) / 200])
    for d in (0, 2, 3, 6):
        k = anchor_keys(x, y, d)
        assert np.array_equal(k, [anchor_key(a, b, d) for a, b in zip(x, y, strict=True)])
    g = np.arange(-10, 111) / 100
    gx, gy = np.meshgrid(g, g)
    k = anchor_keys(gx, gy, 2)
    assert np.unique(k).size == k.size
    dx, dy = anchor_xy(k, 2)
    assert np.array_equal(dx, np.round(gx, 2)) and np.array_equal(dy, np.round(gy, 2))
    assert anchor_key(np.nan, 0.5, 2) == NO_ANCHOR and anchor_key(1e12, 0.5, 2) == NO_ANCHOR
    with pytest.raises(ValueError):
        anchor_keys([np.inf], [0.0], 2)


# -- collection --------------------------------------------------------------------
def test_collection_trims_and_counts_by_hand() -> None:
    rng = np.random.default_rng(2)
    runs, costs = [], rng.permutation(20).astype(float) + 10
    for s in range(20):
        xy = rng.choice([0.1, 0.2, 0.3], size=(6, 2))
        runs.append(_run(xy, rng.integers(0, 5, 5), costs[s], seed=s))
    runs.insert(7, _run(np.zeros((3, 2)), [4, 4], 0.0, valid=False, seed=99))
    runs.insert(3, EpisodeResult(**{**runs[0].record(), "valid": False, "seed": 98}))
    h = collect_history(runs, 5, 2, trim=0.10)
    valid = [r for r in runs if r.valid]
    order = sorted(valid, key=lambda r: r.cost_to_go)
    kept = order[2:-2]  # floor(0.10 * 20) = 2 dropped at each end
    assert h.info["used"] == 16 and h.info["dropped_low"] == 2 and h.info["valid"] == 20
    hand: dict[tuple[int, int, int], int] = {}
    for r in kept:
        for t, j in enumerate(r.trace.chosen):
            a = (round(r.trace.poses[t, 0] * 100), round(r.trace.poses[t, 1] * 100), int(j))
            hand[a] = hand.get(a, 0) + 1
    ax, ay = anchor_xy(h.keys, 2)
    got = {}
    for a in range(h.n_anchors):
        for p in range(h.offsets[a], h.offsets[a + 1]):
            got[(round(ax[a] * 100), round(ay[a] * 100), int(h.idx[p]))] = int(h.counts[p])
    assert got == hand and h.total == sum(hand.values()) == 16 * 5
    assert np.all(np.diff(h.keys) > 0)
    # omega counts runs before trimming: 12 runs hold 10 valid, one dropped at each end
    h12 = collect_history(runs, 5, 2, omega=12)
    assert (h12.info["runs"], h12.info["valid"], h12.info["used"]) == (12, 10, 8)
    assert h12.omega == 12
    with pytest.raises(ValueError):
        collect_history(runs, 5, 2, omega=23)
    with pytest.raises(ValueError):
        collect_history(runs, 4, 2)  # index 4 is outside [0, 4)
    with pytest.raises(ValueError):
        collect_history([_run(np.zeros((2, 2)), [0], 1.0, map_id=2), runs[0]], 5, 2, trim=0)
    no_trace = EpisodeResult(**runs[0].record())
    with pytest.raises(ValueError, match="no trace"):
        collect_history([no_trace], 5, 2)


def test_save_load_round_trip_and_mismatch(tmp_path) -> None:
    h = _history_at(0.4, 0.6, np.array([1, 1, 5, 9]))
    p = tmp_path / "prior.npz"
    h.save(p)
    g = PriorHistory.load(p, K=K, scenario_hash=h.scenario_hash, decimals=2)
    for name in ("keys", "offsets", "idx", "counts"):
        assert np.array_equal(getattr(g, name), getattr(h, name))
    assert (g.K, g.decimals, g.scenario_hash, g.omega, g.info) == \
        (h.K, h.decimals, h.scenario_hash, h.omega, h.info)
    assert [f.name for f in tmp_path.iterdir()] == ["prior.npz"]  # no temporary left
    with pytest.raises(ValueError, match="K="):
        PriorHistory.load(p, K=K + 1)
    with pytest.raises(ValueError, match="scenario_hash"):
        PriorHistory.load(p, scenario_hash="other")
    assert cached_history(p, lambda: pytest.fail("rebuilt"), K, h.scenario_hash).total == 4
    with pytest.raises(ValueError):
        cached_history(p, lambda: h, K, "other")


# -- sampling ----------------------------------------------------------------------
HIST = np.array([3] * 40 + [7] * 25 + [8] * 10 + [60] * 5 + [0] * 1)


def test_beta_zero_is_exactly_uniform() -> None:
    s = PriorSampler(_history_at(0.5, 0.5, HIST), 0.0)
    u = np.random.default_rng(3).random(100_000)
    u[:4] = [0.0, np.nextafter(1.0, 0.0), 0.5, 1 / K]
    want = uniform_indices(u, K)
    assert s.has_data(0.5, 0.5) and not s.has_data(0.2, 0.5)
    assert np.array_equal(s.indices(u, 0.5, 0.5), want)
    assert np.array_equal(s.indices(u, 0.2, 0.5), want)
    for beta in (0.5, 1.0):  # no data: uniform whatever beta
        assert np.array_equal(PriorSampler(s.history, beta).indices(u, 0.2, 0.5), want)
    np.testing.assert_array_equal(s.probabilities(0.5, 0.5), np.full(K, 1 / K))


@pytest.mark.parametrize("beta", [0.25, 0.5, 1.0])
def test_prior_draws_match_probabilities(beta: float) -> None:
    s = PriorSampler(_history_at(0.5, 0.5, HIST), beta)
    counts = np.bincount(HIST, minlength=K)
    want = (1 - beta) / K + beta * counts / len(HIST)
    np.testing.assert_allclose(s.probabilities(0.5, 0.5), want, rtol=1e-15, atol=0)
    u = np.random.default_rng(4).random(200_000)
    draws = s.indices(u, 0.504, 0.496)  # same anchor at 2 decimals
    assert _chisquare_p(draws, want) > P_LEVEL
    if beta == 1.0:
        assert set(np.unique(draws)) == set(np.unique(HIST))
    out = np.empty(10, np.int64)  # the numba kernel, as an engine would call it
    prior_indices(u[:10], 0.5, 0.5, s.keys, s.offsets, s.idx, s.cum, beta, 2, K, out)
    assert np.array_equal(out, draws[:10])


def test_laplace_prior() -> None:
    lp = LaplacePrior(K, 2)
    u = np.random.default_rng(5).random(200_000)
    assert np.array_equal(lp.indices(u, 0.5, 0.5), uniform_indices(u, K))
    for j in HIST:
        lp.observe(0.5, 0.5, int(j))
    lp.observe(0.9, 0.9, 2)
    counts = np.bincount(HIST, minlength=K)
    want = (1 + counts) / (K + len(HIST))
    assert lp.history_size(0.5, 0.5) == len(HIST)
    np.testing.assert_array_equal(lp.counts(0.5, 0.5), counts)
    np.testing.assert_allclose(lp.probabilities(0.5, 0.5), want, rtol=1e-15)
    assert _chisquare_p(lp.indices(u, 0.5, 0.5), want) > P_LEVEL
    assert np.array_equal(lp.indices(u, 0.1, 0.1), uniform_indices(u, K))


# -- appendix ----------------------------------------------------------------------
def _best_beats_mean(idx: np.ndarray, table: np.ndarray) -> np.ndarray:
    return table[idx].min(axis=1) <= table.mean()


def test_appendix_delta() -> None:
    k, n, reps = 1000, 4, 20_000
    rng = np.random.default_rng(6)
    table = 10 - rng.exponential(1.0, k) ** 3  # skewed: few entries below the mean
    good = table <= table.mean()
    p_mu = good.mean()
    u = rng.random((reps, n))
    hit = _best_beats_mean(uniform_indices(u, k), table)
    delta1 = 1 - (1 - p_mu) ** n
    assert stats.binomtest(int(hit.sum()), reps, delta1).pvalue > P_LEVEL
    deltas = {}
    for m_minus in (10, 60, 120):  # prior of m = 200 draws, m_- of them good
        hist = np.concatenate([rng.choice(np.flatnonzero(good), m_minus),
                               rng.choice(np.flatnonzero(~good), 200 - m_minus)])
        s = PriorSampler(_history_at(0.5, 0.5, hist, k), 1.0)
        p2 = m_minus / 200
        hit2 = _best_beats_mean(s.indices(u, 0.5, 0.5), table)
        delta2 = 1 - (1 - p2) ** n
        assert stats.binomtest(int(hit2.sum()), reps, delta2).pvalue > P_LEVEL
        assert (delta2 >= delta1) == (p2 >= p_mu)
        assert (hit2.mean() >= hit.mean()) == (p2 >= p_mu)  # the gaps are many SEs wide
        deltas[m_minus] = hit2.mean()
        mix = PriorSampler(s.history, 0.5)  # P_mu- of the mixture is the mixture's
        p_mix = 0.5 * p_mu + 0.5 * p2
        hit3 = _best_beats_mean(mix.indices(u, 0.5, 0.5), table)
        assert stats.binomtest(int(hit3.sum()), reps, 1 - (1 - p_mix) ** n).pvalue > P_LEVEL
    assert 0.1 < p_mu < 0.25 and deltas[10] < deltas[60] < deltas[120]
    grid = np.linspace(0, 1, 41)
    d = 1 - (1 - grid[:, None]) ** n >= 1 - (1 - grid[None, :]) ** n
    assert np.array_equal(d, grid[:, None] >= grid[None, :])
