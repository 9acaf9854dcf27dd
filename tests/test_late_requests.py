"""Late work kept or dropped (issue 19, ``network.late_requests``), against an independent
queue reference.

One car, one server under ideal links (the request reaches the server at the tick's start
``kT`` and its reply is due at ``(k + 1) T``), M/M/1 background load ``(lambda, mu)`` and
the paper's request-as-customer model (``mm1``): each request needs its own exp(mu)
service. The reference below is written from the queueing model alone, not from emcsim's
code: Lindley's workload recursion over the merged stream of Poisson background jobs and
the car's periodic requests, started in the stationary M/M/1 state of the background.

* keep: a request adds its whole work, ``V <- V + S``; its sojourn is the new ``V``;
* drop (reneging at the deadline, patience ``T``): it adds the work it received,
  ``V <- V + min(S, (T - V)^+)``, and its sojourn is ``min(V + S, T)``.

A reply is in time when the service ended before the send time with room for at least one
sample: ``n = floor(c (T - sojourn) / T) >= 1``. Per episode, emcsim's P(reply in time) is
``replies_in_time / ticks`` (one request a tick) and its samples per reply
``edge_samples / replies_in_time``; the reference runs replications of the same lengths.
Each comparison is a two-sample z-score of the per-episode means (Welch), |z| < 3.5
(seeded: 0..EPISODES-1 for emcsim, a separate numpy stream for the reference).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from emcsim import Scenario, run_episode

T = 0.01  # replan period, s
C = 40  # the server's capacity, samples per period
EPISODES = 12
REFERENCE_REPLICATIONS = 240


def _reference_episode(rng: np.random.Generator, lam: float, mu: float, ticks: int,
                       drop: bool) -> tuple[float, float]:
    """P(reply in time) and mean samples per reply of one reference episode."""
    # stationary M/M/1 start of the background: N ~ Geometric on {0, 1, ...}, each job's
    # remaining work exp(mu) (memoryless)
    rho = lam / mu
    n0 = rng.geometric(1.0 - rho) - 1
    v = float(rng.exponential(1.0 / mu, n0).sum())
    horizon = ticks * T
    gaps = rng.exponential(1.0 / lam, int(lam * horizon * 2 + 50))
    arrivals = np.cumsum(gaps)
    while arrivals[-1] < horizon:
        arrivals = np.concatenate([arrivals, arrivals[-1] + np.cumsum(
            rng.exponential(1.0 / lam, 100))])
    works = rng.exponential(1.0 / mu, arrivals.shape[0])
    services = rng.exponential(1.0 / mu, ticks)
    t, b = 0.0, 0
    replies, samples = 0, 0
    for k in range(ticks):
        now = k * T
        while b < arrivals.shape[0] and arrivals[b] <= now:  # background jobs before now
            v = max(v - (arrivals[b] - t), 0.0) + works[b]
            t = arrivals[b]
            b += 1
        v = max(v - (now - t), 0.0)
        t = now
        s = services[k]
        if drop:
            sojourn = min(v + s, T)
            v += min(s, max(T - v, 0.0))
        else:
            v += s
            sojourn = v
        n = math.floor(C * (T - sojourn) / T + 1e-9) if sojourn < T else 0
        if n >= 1:
            replies += 1
            samples += n
    return replies / ticks, (samples / replies if replies else math.nan)


def _z(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a[~np.isnan(a)], b[~np.isnan(b)]
    se = math.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
    return (a.mean() - b.mean()) / se if se > 0 else 0.0


@pytest.mark.parametrize("lam, mu", [(10.0, 100.0), (20.0, 200.0), (50.0, 400.0)])
@pytest.mark.parametrize("rule", ["keep", "drop"])
def test_late_requests_against_the_reference(lam: float, mu: float, rule: str) -> None:
    sc = Scenario().with_overrides({
        "network.n_servers": 1, "network.latency": 0, "network.capacities": [C],
        "network.load_lambda": lam, "network.load_mu": mu, "network.request_model": "mm1",
        "network.late_requests": rule, "mpc.replan_period_s": T})
    p_sim, s_sim, ticks = [], [], []
    for seed in range(EPISODES):
        r = run_episode(sc, seed, controller="empc")
        assert r.uplink_lost == r.uplink_late == r.downlink_lost == r.downlink_late == 0
        ticks.append(r.ticks)
        p_sim.append(r.replies_in_time / r.ticks)
        s_sim.append(r.edge_samples / r.replies_in_time if r.replies_in_time else math.nan)
    rng = np.random.default_rng([19, int(lam), int(mu), rule == "drop"])
    ref = [_reference_episode(rng, lam, mu, ticks[k % EPISODES], rule == "drop")
           for k in range(REFERENCE_REPLICATIONS)]
    p_ref = np.array([x[0] for x in ref])
    s_ref = np.array([x[1] for x in ref])
    z_p = _z(np.array(p_sim), p_ref)
    assert abs(z_p) < 3.5, (np.mean(p_sim), p_ref.mean(), z_p)
    if np.isfinite(s_sim).sum() >= 3:
        z_s = _z(np.array(s_sim), s_ref)
        assert abs(z_s) < 3.5, (np.nanmean(s_sim), np.nanmean(s_ref), z_s)


def test_dropping_late_work_is_what_makes_mu_100_servable() -> None:
    """At (10, 100) the car's own requests alone load the server fully (one exp(100)
    service per 10 ms): kept, late work piles up and almost no reply is in time; dropped,
    more than half are (the reference gives 0.02 and 0.58 on these lengths)."""
    sc = Scenario().with_overrides({
        "network.n_servers": 1, "network.latency": 0, "network.capacities": [C],
        "network.load_lambda": 10.0, "network.load_mu": 100.0,
        "network.request_model": "mm1"})
    keep = run_episode(sc.with_overrides({"network.late_requests": "keep"}), 0,
                       controller="empc")
    drop = run_episode(sc.with_overrides({"network.late_requests": "drop"}), 0,
                       controller="empc")
    assert keep.replies_in_time / keep.ticks < 0.1
    assert drop.replies_in_time / drop.ticks > 0.45
    # the rule only changes what late work does: anytime requests are never late
    any_keep = run_episode(sc.with_overrides({"network.request_model": "anytime"}), 0,
                           controller="empc")
    any_drop = run_episode(sc.with_overrides({"network.request_model": "anytime",
                                              "network.late_requests": "drop"}), 0,
                           controller="empc")
    assert any_keep.record() | {"scenario_hash": ""} == any_drop.record() | \
        {"scenario_hash": ""}


@pytest.mark.parametrize("discipline", ["ps", "priority"])
def test_the_event_driven_processor_drops_late_work_too(discipline: str) -> None:
    """Processor sharing and priority keep or drop through the event-driven processor:
    dropping frees it, so more replies are in time."""
    sc = Scenario().with_overrides({
        "network.n_servers": 1, "network.latency": 0, "network.capacities": [C],
        "network.load_lambda": 10.0, "network.load_mu": 100.0, "network.discipline": discipline,
        "network.request_model": "mm1", "mpc.max_ticks": 300})
    keep = run_episode(sc, 1, controller="empc")
    drop = run_episode(sc.with_overrides({"network.late_requests": "drop"}), 1,
                       controller="empc")
    assert drop.replies_in_time > 3 * keep.replies_in_time
    assert drop.queue_wait_misses < keep.queue_wait_misses
