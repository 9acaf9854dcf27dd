"""Intervals for comparisons on common seeds: a linear contrast of controllers' means, and
a failure rate over cars that share episodes.

:func:`contrast` estimates ``theta = sum_k w_k mu_k + constant`` from samples on one seed
axis (unit ``i`` of every sample is seed ``seed + i``), where each sample may be longer
than another (a reference run on more seeds than a cell) and have missing values (NaN: an
invalid episode, which has no cost). Each mean is over its own valid values, so the
estimand is the one an SLA states (E-MPC's mean cost over its valid episodes against
standard MPC's over its own), and the variance counts every pair of samples on the seeds
where both are valid:

``Var = sum_k sum_l w_k w_l n_kl c_kl / (n_k n_l)``

with ``n_k`` the valid values of sample ``k``, ``n_kl`` the seeds valid in both and
``c_kl`` their sample covariance (``c_kk`` the variance; the delta method for means of
overlapping samples, which for complete samples of one length is the variance of the
per-seed difference, i.e. the paired t-test of :func:`scipy.stats.ttest_rel`). The
interval is Student t (its quantile from :func:`scipy.special.stdtrit`, the function
behind :meth:`scipy.stats.t.ppf` without its per-call argument handling, which a plan's
thousands of looks would feel) with ``min_k n_k - 1`` degrees of freedom (conservative).
It also reports the correlation of the first two samples on their common seeds and the
variance saved against independent samples of the same sizes.

:func:`clustered_wilson` is the Wilson interval (:func:`emcsim.experiments.stats.wilson`)
of a failure rate over car-trips when the cars of one episode are correlated (they share
the servers and the seed): it is taken at Kish's effective number of car-trips
``n / deff``, with the design effect ``deff = 1 + (m - 1) ICC`` (``m`` the mean cars per
episode weighted by cars, ICC the one-way ANOVA estimator, clipped to ``[0, 1]``). One car
per episode gives ``deff = 1``, the plain Wilson interval.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import special, stats

from emcsim.experiments.stats import Interval, wilson

__all__ = ["Contrast", "ClusteredRate", "clustered_wilson", "contrast"]


@dataclass(frozen=True)
class Contrast:
    """A contrast's estimate and interval, with what pairing did.

    Attributes
    ----------
    estimate, low, high : float
        ``theta`` and its two-sided interval (NaN bounds when undefined).
    se : float
        The standard error used.
    df : int
        Degrees of freedom of the t quantile.
    n : int
        Valid values of the first sample.
    correlation : float
        Pearson correlation of the first two samples on the seeds valid in both (NaN with
        one sample or fewer than three common seeds).
    variance_saved : float
        ``1 - Var / Var_independent`` (NaN when undefined); negative when pairing cost.
    confidence : float
    """

    estimate: float
    low: float
    high: float
    se: float
    df: int
    n: int
    correlation: float
    variance_saved: float
    confidence: float

    @property
    def half_width(self) -> float:
        """Half the interval's width."""
        return 0.5 * (self.high - self.low)

    def interval(self) -> Interval:
        """As an :class:`~emcsim.experiments.stats.Interval`."""
        return Interval(self.estimate, self.low, self.high, self.n, self.confidence)


def _moments(terms: Sequence[tuple[float, np.ndarray]]) -> tuple[float, float, float,
                                                                    list[int], float]:
    """``theta - constant``, its variance, the independent-samples variance, the valid
    counts and the correlation of the first two samples."""
    xs = [np.asarray(x, dtype=float).ravel() for _, x in terms]
    ws = [float(w) for w, _ in terms]
    ok = [~np.isnan(x) for x in xs]
    ns = [int(o.sum()) for o in ok]
    est = sum(w * float(x[o].mean()) if n else math.nan for w, x, o, n in
              zip(ws, xs, ok, ns, strict=True))
    var = indep = 0.0
    for k in range(len(xs)):
        for m in range(k, len(xs)):
            length = min(xs[k].size, xs[m].size)
            both = ok[k][:length] & ok[m][:length]
            nb = int(both.sum())
            if nb < 2:
                if k == m:
                    return est, math.nan, math.nan, ns, math.nan
                continue  # no common seeds: independent
            a, b = xs[k][:length][both], xs[m][:length][both]
            c = float(np.cov(a, b, ddof=1)[0, 1]) if k != m else float(a.var(ddof=1))
            term = ws[k] * ws[m] * nb * c / (ns[k] * ns[m])
            var += term if k == m else 2.0 * term
            if k == m:
                indep += term
    corr = math.nan
    if len(xs) > 1:
        length = min(xs[0].size, xs[1].size)
        both = ok[0][:length] & ok[1][:length]
        a, b = xs[0][:length][both], xs[1][:length][both]
        if a.size >= 3 and a.std() > 0 and b.std() > 0:
            corr = float(stats.pearsonr(a, b).statistic)
    return est, var, indep, ns, corr


def contrast(terms: Sequence[tuple[float, np.ndarray | Sequence[float]]], constant: float = 0.0,
             confidence: float = 0.95, *, se: float | None = None, df: int | None = None
             ) -> Contrast:
    """``sum_k w_k mean(x_k) + constant`` with a t-interval (module docstring).

    Parameters
    ----------
    terms : sequence of (weight, values)
        ``values[i]`` is the sample's value on seed ``i`` (NaN: no value); samples may
        differ in length.
    constant : float
    confidence : float
    se, df : optional
        A standard error and degrees of freedom fixed in advance (Stein's two-stage
        interval: the first stage's spread over the final size), used instead of the
        samples' own.

    Examples
    --------
    >>> c = contrast([(1.0, [1.0, 2.0, 3.0, 4.0]), (-1.0, [0.5, 1.5, 2.5, 4.5])])
    >>> round(c.estimate, 3), c.df
    (0.25, 3)
    """
    if not terms:
        raise ValueError("terms: empty; allowed: at least one (weight, values) pair")
    pairs = [(w, np.asarray(x, dtype=float)) for w, x in terms]
    est, var, indep, ns, corr = _moments(pairs)
    est += constant
    nu = (min(ns) - 1) if df is None else df
    saved = 1.0 - var / indep if indep > 0 and math.isfinite(var) else math.nan
    s = se if se is not None else (math.sqrt(max(var, 0.0)) if math.isfinite(var) else math.nan)
    if math.isnan(est) or math.isnan(s) or nu < 1:
        return Contrast(est, math.nan, math.nan, s, max(nu, 0), ns[0], corr, saved,
                        confidence)
    if s == 0.0:
        return Contrast(est, est, est, 0.0, nu, ns[0], corr, saved, confidence)
    q = float(special.stdtrit(nu, 0.5 + confidence / 2.0))  # scipy.stats.t.ppf, scalar
    return Contrast(est, est - q * s, est + q * s, s, nu, ns[0], corr, saved, confidence)


@dataclass(frozen=True)
class ClusteredRate:
    """A failure rate over car-trips: its Wilson interval at the effective number of
    car-trips, the design effect and the intra-episode correlation."""

    interval: Interval
    car_trips: int
    design_effect: float
    icc: float


def clustered_wilson(failed: Sequence[int], cars: Sequence[int], confidence: float = 0.95
                     ) -> ClusteredRate:
    """The Wilson interval of ``sum(failed) / sum(cars)`` with episodes as clusters.

    Parameters
    ----------
    failed, cars : sequences of int, one value per episode
        Cars that failed and cars that drove.
    confidence : float

    Examples
    --------
    >>> r = clustered_wilson([0, 1, 0], [1, 1, 1])
    >>> r.design_effect, r.interval == wilson(1, 3)
    (1.0, True)
    """
    f = np.asarray(failed, dtype=float)
    m = np.asarray(cars, dtype=float)
    if f.shape != m.shape or np.any(m < 0) or np.any(f < 0) or np.any(f > m):
        raise ValueError("failed, cars: one non-negative count per episode each, with "
                         "failed <= cars; allowed: equal-length sequences")
    keep = m > 0
    f, m = f[keep], m[keep]
    total, k = int(m.sum()), int(f.sum())
    icc, deff = 0.0, 1.0
    if f.size >= 2 and np.any(m > 1) and 0 < k < total:
        p = k / total
        pi = f / m
        msb = float((m * (pi - p) ** 2).sum()) / (f.size - 1)
        msw = float((m * pi * (1 - pi)).sum()) / (total - f.size) if total > f.size else 0.0
        m0 = (total - float((m ** 2).sum()) / total) / (f.size - 1)
        den = msb + (m0 - 1.0) * msw
        icc = min(max((msb - msw) / den, 0.0), 1.0) if den > 0 else 0.0
        mbar = float((m ** 2).sum()) / total  # the cluster size a car-trip sees
        deff = 1.0 + (mbar - 1.0) * icc
    n_eff = max(int(math.floor(total / deff)), 0) if total else 0
    k_eff = int(round(k / total * n_eff)) if total else 0
    iv = wilson(k_eff, n_eff, confidence)
    if total:  # the estimate is the observed rate, inside its interval
        p = k / total
        iv = Interval(p, min(p, iv.low), max(p, iv.high), n_eff, confidence)
    return ClusteredRate(iv, total, deff, icc)
