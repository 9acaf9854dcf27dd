"""The fleet's FIFO kernel (:class:`FifoBank`) equals the interpreted one-server reference
(:class:`FifoWorkloadServer`) on the same streams, request by request."""

from __future__ import annotations

import math

import numpy as np
import pytest
import simpy

from emcsim.network.fifo_bank import SERVICE_BLOCK, FifoBank
from emcsim.network.requests import budget_time, sample_count, served_window
from emcsim.network.workload import FifoWorkloadServer


def _compare(model: str, lam: float, mu: float, budget: int, n: int, requests: int,
             seed: int, gap: float, drop: bool = False) -> None:
    rng = np.random.default_rng(seed)
    period = 0.01
    caps = [float(c) for c in rng.choice([5, 10, 20, 40], n)]
    needs = [budget_time(budget, c, period) for c in caps]
    load = [np.random.default_rng([seed, i]) if lam > 0 else None for i in range(n)]
    load_ref = [np.random.default_rng([seed, i]) if lam > 0 else None for i in range(n)]
    works = [np.random.default_rng([seed, 100 + i]).exponential(1.0 / mu, 10 * SERVICE_BLOCK)
             for i in range(n)]
    drawn = [0] * n

    def service(i: int) -> np.ndarray:
        drawn[i] += 1
        return works[i][(drawn[i] - 1) * SERVICE_BLOCK:drawn[i] * SERVICE_BLOCK]

    bank = FifoBank(n, lam=lam, mu=mu, load_rng=(lambda i: load[i]) if lam > 0 else None,
                    service=service if model != "anytime" else None, model=model, caps=caps,
                    needs=needs, period=period, budget=budget, drop=drop)
    env = simpy.Environment()
    ref = [FifoWorkloadServer(env, lam=lam, mu=mu, rng=load_ref[i]) for i in range(n)]
    used = [0] * n
    now = 0.0
    for _ in range(requests):
        now += float(rng.exponential(gap))
        env.run(until=now)
        servers = [int(i) for i in rng.choice(n, int(rng.integers(1, n + 1)), replace=False)]
        t_send = now + float(rng.uniform(-0.001, 0.012))
        limit = t_send - 1e-12
        early = bank.enter(servers, now, t_send, limit)
        want_early = 0
        for s, i in enumerate(servers):
            if model == "anytime":
                tau, t_end = ref[i].anytime(t_send, needs[i])
                code = sample_count(caps[i], tau, period, budget)
            else:
                w = float(works[i][used[i]])
                used[i] += 1
                patience = max(t_send - now, 0.0) if drop else math.inf
                t_served = ref[i].customer(w, patience) if model == "mm1" else \
                    ref[i].virtual(w)
                t_end, code = served_window(t_served, t_send, caps[i], period, budget)
            assert (int(bank.code[s]), float(bank.tend[s])) == (code, t_end)
            want_early += t_end < limit
        assert early == want_early
    for i in range(n):
        view_v, view_served = float(bank.v[i]), int(bank.served[i])
        assert view_v == ref[i].v and view_served == ref[i].agent_served
        assert int(bank.zero[i]) == ref[i].agent_zero
        assert bank.sojourns(i) == ref[i].agent_sojourns


@pytest.mark.parametrize("model", ["anytime", "mm1", "mm1_virtual"])
@pytest.mark.parametrize("lam, mu, gap", [
    (50.0, 300.0, 0.01),    # the benchmark's load, a request a tick
    (900.0, 1000.0, 0.3),   # hundreds of arrivals between requests: load blocks run out
    (0.0, 300.0, 0.01),     # no background
    (400.0, 300.0, 0.01),   # unstable: starts empty and grows
])
@pytest.mark.parametrize("budget", [0, 3])
@pytest.mark.parametrize("drop", [False, True])
def test_bank_equals_the_reference_request_by_request(model, lam, mu, gap, budget,
                                                       drop) -> None:
    # 600 ticks at up to 5 servers: service blocks (256) and the sojourn log (1024) refill
    _compare(model, lam, mu, budget, n=5, requests=600, seed=7, gap=gap, drop=drop)


def test_a_request_at_a_server_never_reached_before_starts_its_background_then() -> None:
    """The background of a server starts at its first request (stationary), so a server
    first reached late draws the same values as one reached at once."""
    for seed in range(3):
        _compare("mm1", 80.0, 100.0, 0, n=3, requests=50, seed=seed, gap=0.5)


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="load_rng"):
        FifoBank(2, lam=5.0, mu=10.0, load_rng=None, service=None, model="anytime",
                 caps=[1.0, 1.0], needs=[math.inf, math.inf], period=0.01, budget=0)
