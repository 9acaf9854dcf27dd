"""The planner's statistics against independent references: the contrast of controllers'
means on common seeds (scipy's paired t-test; Monte Carlo coverage with missing values),
the Wilson interval over clustered car-trips, Stein's bound and the PoF bound, the
spending of the confidence, and the paired test against an unpaired one."""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
import pytest
from scipy import stats

from emcsim import Scenario
from emcsim.experiments.contrast import clustered_wilson, contrast
from emcsim.experiments.stats import mean_ci, wilson
from emcsim.planning.search import FEASIBLE, plan_capacity
from emcsim.planning.spending import FINAL_SHARE, Spending, Tolerance, pof_bound, stein_bound

Ep = namedtuple("Ep", "valid cost_to_go")


# -- the contrast ------------------------------------------------------------------------
def test_a_complete_paired_contrast_is_scipys_paired_t_test() -> None:
    rng = np.random.default_rng(3)
    m = 1400 + 180 * rng.standard_normal(40)
    e = 0.7 * m + 90 * rng.standard_normal(40)
    c = contrast([(1.0, e), (-0.75, m)], 0.0, 0.99)
    ref = stats.ttest_1samp(e - 0.75 * m, 0.0).confidence_interval(0.99)
    assert c.estimate == pytest.approx(float(np.mean(e - 0.75 * m)), rel=1e-12)
    assert (c.low, c.high) == pytest.approx((ref.low, ref.high), rel=1e-10)
    assert c.correlation == pytest.approx(stats.pearsonr(e, m).statistic)
    # the variance saved: against two independent means of the same sizes
    indep = e.var(ddof=1) / 40 + 0.75**2 * m.var(ddof=1) / 40
    assert c.variance_saved == pytest.approx(1 - c.se**2 / indep)
    # one sample and a constant: the plain t-interval of the mean, shifted
    one = contrast([(1.0, e)], -1000.0, 0.9)
    iv = mean_ci(e, 0.9)
    assert (one.low, one.high) == pytest.approx((iv.low - 1000, iv.high - 1000))


def test_a_contrast_with_a_longer_reference_and_failures_covers_its_target() -> None:
    """E-MPC on n seeds with 10 % failures, MPC on 4n with 12 % (correlated with E-MPC on
    the common seeds): over 3000 seeded samples the 90 % interval holds the true contrast
    in 90 % +- 1.8 % (three binomial standard errors) of them."""
    rng = np.random.default_rng(11)
    n, r, trials, hits = 30, 0.75, 3000, 0
    true = 1000.0 - r * 1400.0
    for _ in range(trials):
        z = rng.standard_normal(4 * n)
        m = 1400 + 180 * z
        e = 1000 + 140 * (0.6 * z[:n] + 0.8 * rng.standard_normal(n))
        m[rng.random(4 * n) < 0.12] = np.nan  # invalid episodes drop at random
        e[rng.random(n) < 0.10] = np.nan
        c = contrast([(1.0, e), (-r, m)], 0.0, 0.9)
        hits += c.low <= true <= c.high
    assert abs(hits / trials - 0.9) <= 3 * math.sqrt(0.09 / trials)


# -- the Wilson interval over car-trips -----------------------------------------------------
def test_one_car_an_episode_is_the_plain_wilson_interval() -> None:
    failed = [0, 1, 0, 0, 1, 0, 0, 0]
    r = clustered_wilson(failed, [1] * 8, 0.95)
    assert r.design_effect == 1.0 and r.interval == wilson(2, 8, 0.95)


def test_clustered_car_trips_are_covered_where_the_plain_interval_is_not() -> None:
    """Episodes of 8 cars whose failures share an episode effect (beta-binomial, ICC 0.3):
    over 2000 seeded plans of 40 episodes the plain Wilson interval over the 320 car-trips
    covers the true rate in well under 95 %, the interval at the effective number of
    car-trips in at least 93 % (three binomial standard errors below 95 %); the design
    effect it estimates is about 1 + 7 x 0.3 = 3.1."""
    rng = np.random.default_rng(5)
    p, icc, cars, eps, trials = 0.2, 0.3, 8, 40, 2000
    a = p * (1 / icc - 1)
    b = (1 - p) * (1 / icc - 1)
    plain = clustered = 0
    deffs = []
    for _ in range(trials):
        f = rng.binomial(cars, rng.beta(a, b, eps))
        r = clustered_wilson(f, [cars] * eps, 0.95)
        w = wilson(int(f.sum()), cars * eps, 0.95)
        plain += w.low <= p <= w.high
        clustered += r.interval.low <= p <= r.interval.high
        deffs.append(r.design_effect)
    assert plain / trials < 0.85
    assert clustered / trials >= 0.95 - 3 * math.sqrt(0.95 * 0.05 / trials)
    assert np.median(deffs) == pytest.approx(1 + 7 * 0.3, abs=0.4)


# -- bounds and spending ---------------------------------------------------------------------
def test_stein_bound_is_the_two_stage_size_and_forces_a_decision() -> None:
    s0, df0, eps, level = 140.0, 19, 10.0, 0.995
    b = stein_bound(s0, df0, eps, level, 20)
    t = stats.t.ppf(0.5 + level / 2, df0)
    assert b == math.ceil((t * s0 / eps) ** 2)
    assert t * s0 / math.sqrt(b) <= eps < t * s0 / math.sqrt(b - 1)
    assert stein_bound(0.0, df0, eps, level, 20) == 20
    assert stein_bound(1.0, df0, eps, level, 20) == 20  # never below the first stage


def test_pof_bound_is_the_smallest_size_whose_straddling_counts_are_narrow() -> None:
    p, eps, level = 0.4, 0.04, 0.997
    n = pof_bound(p, eps, level, 10)

    def widest(m: int) -> float:
        ivs = [wilson(k, m, level) for k in range(m + 1)]
        return max((iv.half_width for iv in ivs if iv.low <= p < iv.high), default=0.0)

    assert widest(n) <= eps < widest(n - 1)


def test_spending_sums_to_the_confidence_over_every_test_and_look() -> None:
    sp = Spending(0.95, candidates=9, maps=2, constraints=2)
    assert sp.alpha_test == pytest.approx(0.05 / 36)
    spent = (1 - sp.final) + sum(1 - sp.early(j) for j in range(60))
    assert spent <= sp.alpha_test * (1 + 1e-12)
    assert 1 - sp.final == pytest.approx(sp.alpha_test * FINAL_SHARE)


def test_tolerance_parses_fractions_and_absolute_values() -> None:
    assert Tolerance.parse("1%") == Tolerance(0.01, True)
    assert Tolerance.parse("12.5") == Tolerance(12.5, False)
    assert Tolerance.parse("1%").absolute(1034.0) == pytest.approx(10.34)
    for bad in ("0", "-1", "x", "100%", "nan"):
        with pytest.raises(ValueError, match="tolerance"):
            Tolerance.parse(bad)


# -- paired beats unpaired -------------------------------------------------------------------
class Correlated:
    """Standard MPC ``1400 + 180 z`` and E-MPC ``0.75 x 1400 - 60 + 140 (rho z + ...)`` on
    seed ``r`` (a known shift 60 below the limit); ``rho = 0`` draws E-MPC's noise
    independently of MPC's (what a test on separate seeds sees)."""

    def __init__(self, trial: int, rho: float) -> None:
        g = np.random.default_rng([trial, 1])
        self.z = g.standard_normal(8192)
        self.w = g.standard_normal(8192)
        self.u = g.standard_normal(8192)
        self.rho = rho

    def __call__(self, requests):
        out = []
        for rq in requests:
            n = rq.replications
            if rq.controller == "mpc":
                out.append([Ep(True, 1400 + 180 * v) for v in self.z[:n]])
            else:
                own = self.w[:n] if self.rho else self.u[:n]
                z = self.z[:n] if self.rho else self.w[:n]
                e = 0.75 * 1400 - 60 + 140 * (self.rho * z + math.sqrt(1 - self.rho**2) * own)
                out.append([Ep(True, float(v)) for v in e])
        return out


def test_the_paired_test_decides_a_known_shift_with_fewer_replications() -> None:
    """Correlation 0.8 between E-MPC and MPC on the same seed: the paired contrast decides
    the cell feasible with fewer E-MPC episodes than the same test on independent noise,
    on average over 40 seeded trials, and reports the correlation and the variance it
    saved."""
    spent = {0.8: [], 0.0: []}
    corr, saved = [], []
    for trial in range(40):
        for rho in spent:
            res = plan_capacity(Scenario(), max_cost=None, max_pof=None, relative_cost=0.75,
                                n_values=[10], loads=[(10, 100)], replications=10,
                                mpc_ratio=1, evaluate=Correlated(trial, rho))
            (cell,) = res.loads[0].cells
            assert cell.decision == FEASIBLE
            spent[rho].append(cell.replications)
            if rho:
                corr.append(cell.verdict.correlation)
                saved.append(cell.verdict.variance_saved)
    assert np.mean(spent[0.8]) < 0.5 * np.mean(spent[0.0]), spent
    # the measured correlation and saving around their true values (0.8; 1 - 7585/37825)
    assert np.mean(corr) == pytest.approx(0.8, abs=0.1)
    assert np.mean(saved) == pytest.approx(1 - 7585 / 37825, abs=0.1)
