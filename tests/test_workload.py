"""The event-free FIFO server equals the event-driven FIFO processor on the same streams."""

from __future__ import annotations

import numpy as np
import pytest
import simpy

from emcsim.network.server import FIFO, EdgeServer
from emcsim.network.workload import FifoWorkloadServer


def _processor_times(make, lam: float, mu: float, seed: int, agents: int) -> np.ndarray:
    env = simpy.Environment()
    server = make(env, lam, mu, np.random.default_rng(seed))
    out: list[tuple[int, int, float]] = []

    def agent(k: int):
        yield env.timeout(0.0007 * k)
        for t in range(300):
            t0 = env.now

            def request(t0: float = t0, t: int = t):
                yield env.timeout(0.002)  # uplink
                tau = yield server.submit(t0 + 0.008)
                out.append((k, t, tau))

            env.process(request())
            yield env.timeout(0.01)

    env.run(until=simpy.AllOf(env, [env.process(agent(k)) for k in range(agents)]))
    return np.array([tau for _, _, tau in sorted(out)])


def _general(env, lam, mu, rng):
    return EdgeServer(env, discipline=FIFO(), lam=lam, mu=mu, rng=rng)


def _workload(env, lam, mu, rng):
    return FifoWorkloadServer(env, lam=lam, mu=mu, rng=rng)


@pytest.mark.parametrize("lam, mu", [(50, 300), (80, 400), (100, 500), (80, 100), (0, 1)])
@pytest.mark.parametrize("agents", [1, 3])
def test_same_processor_times_as_the_event_driven_processor(lam, mu, agents) -> None:
    a = _processor_times(_general, lam, mu, 11, agents)
    b = _processor_times(_workload, lam, mu, 11, agents)
    assert a.shape == b.shape == (300 * agents,)
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
    if lam:
        assert (a == 0).any() and (a > 0).any()  # both queue waits and service happened


def test_request_behind_a_busy_queue_gets_what_is_left() -> None:
    """Closed form: no load, two requests 1 ms apart; the second waits for the first."""
    env = simpy.Environment()
    s = FifoWorkloadServer(env)
    got = []

    def req(at: float, send: float):
        yield env.timeout(at)
        got.append((yield s.submit(send)))

    env.process(req(0.0, 0.006))   # holds [0, 6 ms]
    env.process(req(0.001, 0.008))  # starts at 6 ms, sends at 8 ms: 2 ms
    env.run()
    assert got == pytest.approx([0.006, 0.002])
