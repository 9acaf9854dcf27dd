"""Tests of the edge-server processor (emcsim.network.server).

The M/M/1 validations run each queue for a fixed horizon of 200,000 expected
arrivals from the exact stationary state (no warm-up discarded). The mean
sojourn is compared with ``1 / (mu - lam)`` through a 99% batch-means
confidence interval (50 batches, Student t with 49 degrees of freedom); the
FIFO sojourn distribution is compared with exp(``mu - lam``) by a
Kolmogorov-Smirnov test on every 50th sojourn, rejected only at p <= 0.001.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from typing import Any

import numpy as np
import pytest
import simpy
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from emcsim.network.server import FIFO, EdgeServer, Priority, ProcessorSharing
from emcsim.rng import stream

SEED = 20240
N_JOBS = 200_000
N_BATCHES = 50
LEVEL = 0.99
KS_THIN = 50
KS_ALPHA = 1e-3
PAIRS = [(50.0, 300.0), (80.0, 400.0), (100.0, 500.0), (80.0, 100.0)]


def simulate(discipline: str, lam: float, mu: float, seed: int, n_jobs: int) -> EdgeServer:
    """Run one stationary M/M/1 server for ``n_jobs / lam`` seconds."""
    env = simpy.Environment()
    rng = stream(seed, "test_server", int(lam), int(mu))
    server = EdgeServer(env, discipline=discipline, lam=lam, mu=mu, rng=rng)
    server.start_background()
    env.run(until=n_jobs / lam)
    return server


def batch_means_ci(x: np.ndarray) -> tuple[float, float]:
    """Return the batch-means estimate of the mean and its CI half-width at LEVEL."""
    b = x[: len(x) // N_BATCHES * N_BATCHES].reshape(N_BATCHES, -1).mean(axis=1)
    half = stats.t.ppf(0.5 + LEVEL / 2, N_BATCHES - 1) * b.std(ddof=1) / math.sqrt(N_BATCHES)
    return float(b.mean()), float(half)


@pytest.mark.parametrize(("lam", "mu"), PAIRS)
def test_mm1_fifo_sojourn_mean_and_distribution(lam: float, mu: float) -> None:
    server = simulate("fifo", lam, mu, SEED, N_JOBS)
    x = server.sojourn_times
    assert len(x) > 0.95 * N_JOBS
    mean, half = batch_means_ci(x)
    assert abs(mean - 1.0 / (mu - lam)) < half, (mean, half)
    p = stats.kstest(x[::KS_THIN], "expon", args=(0.0, 1.0 / (mu - lam))).pvalue
    assert p > KS_ALPHA, p


@pytest.mark.parametrize(("lam", "mu"), PAIRS)
def test_mm1_processor_sharing_mean_sojourn(lam: float, mu: float) -> None:
    x = simulate("ps", lam, mu, SEED + 1, N_JOBS).sojourn_times
    mean, half = batch_means_ci(x)
    assert abs(mean - 1.0 / (mu - lam)) < half, (mean, half)


def test_priority_without_agents_equals_fifo() -> None:
    fifo = simulate("fifo", 80.0, 100.0, SEED + 2, 50_000)
    prio = simulate("priority", 80.0, 100.0, SEED + 2, 50_000)
    np.testing.assert_array_equal(fifo.sojourn_times, prio.sojourn_times)
    assert fifo.background_completed == prio.background_completed


def test_same_seed_same_sojourns() -> None:
    a = simulate("ps", 50.0, 300.0, 7, 5_000).sojourn_times
    b = simulate("ps", 50.0, 300.0, 7, 5_000).sojourn_times
    c = simulate("ps", 50.0, 300.0, 8, 5_000).sojourn_times
    np.testing.assert_array_equal(a, b)
    assert len(a) != len(c) or not np.array_equal(a, c)


def test_stationary_start_state() -> None:
    lam, mu, n = 80.0, 100.0, 4000
    counts = []
    for i in range(n):
        env = simpy.Environment()
        server = EdgeServer(env, discipline=FIFO, lam=lam, mu=mu, rng=stream(SEED, "start", i))
        server.start_background()
        counts.append(server.n_in_system)
    rho = lam / mu
    c = np.asarray(counts)
    # mean rho / (1 - rho) = 4, sd sqrt(rho) / (1 - rho); 5 standard errors
    assert abs(c.mean() - rho / (1 - rho)) < 5 * math.sqrt(rho) / (1 - rho) / math.sqrt(n)
    assert abs(np.mean(c == 0) - (1 - rho)) < 5 * math.sqrt(rho * (1 - rho) / n)
    empty = EdgeServer(
        simpy.Environment(), discipline=FIFO, lam=lam, mu=mu, rng=stream(SEED, "e"), start="empty"
    )
    empty.start_background()
    unstable = EdgeServer(
        simpy.Environment(), discipline=FIFO, lam=mu, mu=lam, rng=stream(SEED, "u")
    )
    unstable.start_background()
    assert empty.n_in_system == 0 and unstable.n_in_system == 0


def one_request(
    discipline: Any, bg_work: float | None, t: float = 1.0, window: float = 0.006
) -> tuple[EdgeServer, dict[str, float]]:
    """At time ``t`` add a background job (optional), then one request until ``t + window``."""
    env = simpy.Environment()
    server = EdgeServer(env, discipline=discipline)
    out: dict[str, float] = {}

    def scenario() -> Generator[simpy.Event, Any, None]:
        yield env.timeout(t)
        bg = None if bg_work is None else server.add_job(bg_work)
        out["time"] = yield server.submit(t + window)
        out["at"] = env.now
        if bg is not None:
            out["sojourn"] = yield bg

    env.process(scenario())
    env.run()
    return server, out


@pytest.mark.parametrize("discipline", [FIFO, ProcessorSharing, Priority])
def test_request_on_idle_server_gets_whole_window(discipline: Any) -> None:
    server, out = one_request(discipline, None)
    assert out["time"] == pytest.approx(0.006, abs=1e-12)
    assert out["at"] == pytest.approx(1.006, abs=1e-12)
    assert server.agent_served == 1 and server.agent_zero == 0


def test_fifo_request_waits_behind_job_in_service() -> None:
    _, out = one_request(FIFO, 0.004)
    assert out["time"] == pytest.approx(0.002, abs=1e-12)
    assert out["sojourn"] == pytest.approx(0.004, abs=1e-12)


def test_priority_request_preempts_background_job() -> None:
    _, out = one_request(Priority, 0.004)
    assert out["time"] == pytest.approx(0.006, abs=1e-12)
    assert out["sojourn"] == pytest.approx(0.004 + 0.006, abs=1e-12)


def test_processor_sharing_request_gets_half() -> None:
    _, out = one_request(ProcessorSharing, 1.0)
    assert out["time"] == pytest.approx(0.003, abs=1e-12)
    assert out["sojourn"] == pytest.approx(1.003, abs=1e-12)


def test_fifo_request_with_no_processor_time() -> None:
    server, out = one_request(FIFO, 0.01)
    assert out["time"] == 0.0
    assert out["at"] == pytest.approx(1.006, abs=1e-12)
    assert server.agent_served == 1 and server.agent_zero == 1


@pytest.mark.parametrize(
    ("discipline", "expected"),
    [(FIFO, [0.006, 0.0]), (ProcessorSharing, [0.003, 0.003]), (Priority, [0.006, 0.0])],
)
def test_two_simultaneous_requests(discipline: Any, expected: list[float]) -> None:
    env = simpy.Environment()
    server = EdgeServer(env, discipline=discipline)
    events = [server.submit(0.006), server.submit(0.006)]
    env.run()
    assert [e.value for e in events] == pytest.approx(expected, abs=1e-12)


def test_zero_work_job_waits_its_turn() -> None:
    env = simpy.Environment()
    server = EdgeServer(env, discipline="fifo")
    first, second = server.add_job(0.003), server.add_job(0.0)
    env.run()
    assert (first.value, second.value) == pytest.approx((0.003, 0.003), abs=1e-12)


def test_delayed_start_and_validation() -> None:
    env = simpy.Environment()
    server = EdgeServer(env, discipline="ps", lam=80.0, mu=100.0, rng=stream(SEED, "late"))
    server.start_background(at=2.0)
    env.run(until=1.999)
    assert server.n_in_system == 0
    env.run(until=3.0)
    assert server.background_completed > 0
    with pytest.raises(ValueError):
        EdgeServer(env, discipline="fifo", lam=1.0)  # lam > 0 needs an rng
    with pytest.raises(ValueError):
        server.submit(env.now - 1.0)


requests = st.lists(st.tuples(st.floats(0.0, 0.05), st.floats(0.0, 0.02)), min_size=1, max_size=5)
extra_jobs = st.lists(st.tuples(st.floats(0.0, 0.05), st.floats(0.0, 0.02)), max_size=4)


@settings(max_examples=60, deadline=None)
@given(
    discipline=st.sampled_from(["fifo", "ps", "priority"]),
    lam=st.sampled_from([0.0, 50.0, 100.0, 300.0]),
    mu=st.sampled_from([100.0, 300.0, 500.0]),
    seed=st.integers(0, 2**16),
    reqs=requests,
    jobs=extra_jobs,
)
def test_processor_time_within_window(
    discipline: str,
    lam: float,
    mu: float,
    seed: int,
    reqs: list[tuple[float, float]],
    jobs: list[tuple[float, float]],
) -> None:
    env = simpy.Environment()
    server = EdgeServer(env, discipline=discipline, lam=lam, mu=mu, rng=stream(seed, "prop"))
    got: list[tuple[float, float, float, float]] = []

    def request(at: float, window: float) -> Generator[simpy.Event, Any, None]:
        yield env.timeout(at)
        arrival = env.now
        time = yield server.submit(arrival + window)
        got.append((arrival, arrival + window, time, env.now))

    def job(at: float, work: float) -> Generator[simpy.Event, Any, None]:
        yield env.timeout(at)
        yield server.add_job(work)

    for at, window in reqs:
        env.process(request(at, window))
    for at, work in jobs:
        env.process(job(at, work))
    env.run(until=0.1)
    assert len(got) == len(reqs) == server.agent_served
    for arrival, deadline, time, done_at in got:
        assert 0.0 <= time <= deadline - arrival
        assert done_at == pytest.approx(deadline, abs=1e-9)
    span = max(g[1] for g in got) - min(g[0] for g in got)
    assert sum(g[2] for g in got) <= span + 1e-9
