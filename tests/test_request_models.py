"""Request models (anytime, mm1, mm1_virtual), per-request budgets and agent phases."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import simpy
from scipy import stats

from emcsim import run_episode
from emcsim.cli import main
from emcsim.config import ConfigError, Scenario
from emcsim.network.requests import (
    NO_WINDOW,
    QUEUE_WAIT,
    resolve,
    sample_count,
    served_window,
)
from emcsim.network.server import FIFO, EdgeServer
from emcsim.network.workload import FifoWorkloadServer
from emcsim.sim.empc import agent_phases, run_empc
from emcsim.sim.episode import engine_arrays, local_samples
from emcsim.world.world import world_for

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"
KS_LEVEL = 0.01  # every Kolmogorov-Smirnov test below rejects at p < 0.01


def _sojourns(sc: Scenario, seeds: range, every: int) -> np.ndarray:
    """Agent-request sojourns at every server of E-MPC episodes, one in ``every`` per
    server (far enough apart to be nearly independent)."""
    world = world_for(sc)
    a = engine_arrays(world, sc)
    out = []
    for seed in seeds:
        got = []
        run_empc(sc, a, world, seed, [local_samples(sc, seed, world.library.K)],
                 on_fleet=got.append)
        for srv in got[0].servers:
            out.extend(srv.agent_sojourns[::every])
    return np.asarray(out)


def _ideal(**over) -> Scenario:
    """delta0 (every server reaches the agent at every tick, zero latency), FIFO."""
    base = {"network.latency": 0, "network.n_servers": 20, "network.capacities": [10],
            "network.discipline": "fifo"}
    return Scenario().with_overrides({**base, **over})


@pytest.mark.parametrize("lam, mu", [(30, 100), (150, 400)])
def test_mm1_virtual_sojourn_is_the_mm1_law(lam: float, mu: float) -> None:
    """One agent, background (lambda, mu): the requests' sojourns are Exp(mu - lambda).

    Requests are taken 50 ticks (0.5 s, at least 10 relaxation times of these queues)
    apart at each of 20 independent servers; seeds 0-2, KS at level 0.01.
    """
    sc = _ideal(**{"network.request_model": "mm1_virtual", "network.load_lambda": lam,
                   "network.load_mu": mu})
    s = _sojourns(sc, range(3), every=50)
    assert len(s) >= 600
    p = stats.kstest(s, stats.expon(scale=1.0 / (mu - lam)).cdf).pvalue
    assert p > KS_LEVEL, (len(s), s.mean(), 1.0 / (mu - lam), p)


@pytest.mark.parametrize("lam, mu", [(30, 100), (150, 400)])
def test_mm1_customer_sojourn_is_the_mm1_law_at_a_small_share(lam: float, mu: float) -> None:
    """mm1 requests are customers: with availability 0.02 (2 requests/s per server, about
    1-6 % of the arrivals) their sojourns follow Exp(mu - lambda) (KS, level 0.01)."""
    sc = _ideal(**{"network.request_model": "mm1", "network.load_lambda": lam,
                   "network.load_mu": mu, "network.availability": 0.02})
    s = _sojourns(sc, range(8), every=1)
    assert len(s) >= 1500
    p = stats.kstest(s, stats.expon(scale=1.0 / (mu - lam)).cdf).pvalue
    assert p > KS_LEVEL, (len(s), s.mean(), 1.0 / (mu - lam), p)


def test_mm1_customer_requests_load_the_queue() -> None:
    """At 100 requests/s per server the agent's own requests are 40 % of the arrivals at
    (150, 400): their mean sojourn is well above 1/(mu - lambda) = 4 ms (about 5.1 ms:
    periodic arrivals queue less than Poisson ones, for which it would be
    1/(400 - 250) = 6.7 ms), while virtual requests on the same background stay at 4 ms
    (99 % t-intervals, requests 100 ms apart, seeds 0-2)."""
    def mean_ci(model: str) -> tuple[float, float]:
        sc = _ideal(**{"network.request_model": model, "network.load_lambda": 150,
                       "network.load_mu": 400})
        s = _sojourns(sc, range(3), every=10)
        half = stats.t.ppf(0.995, len(s) - 1) * s.std(ddof=1) / math.sqrt(len(s))
        return s.mean() - half, s.mean() + half

    lo, _ = mean_ci("mm1")
    vlo, vhi = mean_ci("mm1_virtual")
    assert lo > 1.15 * 0.004 and lo > vhi
    assert vlo < 0.004 < vhi


def _customer_departures(make, lam: float, mu: float, seed: int) -> np.ndarray:
    env = simpy.Environment()
    server = make(env, lam, mu, np.random.default_rng(seed))
    work = np.random.default_rng(seed + 100).exponential(1.0 / mu, 600)
    out: list[float] = []

    def agent(k: int):
        yield env.timeout(0.0013 * k)
        for t in range(300):
            w = float(work[2 * t + k])
            if isinstance(server, FifoWorkloadServer):
                out.append(server.customer(w))
            else:
                ev = server.submit(math.inf, w)
                ev.callbacks.append(lambda e: out.append(env.now))
            yield env.timeout(0.01)

    env.run(until=simpy.AllOf(env, [env.process(agent(k)) for k in range(2)]))
    env.run(until=env.now + 10.0)
    return np.sort(np.array(out))


@pytest.mark.parametrize("lam, mu", [(50, 300), (80, 100), (0, 150)])
def test_customers_by_recursion_equal_the_event_driven_fifo_processor(lam, mu) -> None:
    a = _customer_departures(lambda e, la, m, r: EdgeServer(e, discipline=FIFO(), lam=la,
                                                            mu=m, rng=r), lam, mu, 3)
    b = _customer_departures(lambda e, la, m, r: FifoWorkloadServer(e, lam=la, mu=m, rng=r),
                             lam, mu, 3)
    assert a.shape == b.shape == (600,)
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-9)


def test_sample_codes() -> None:
    assert sample_count(40, 0.0, 0.01, 0) == QUEUE_WAIT
    assert sample_count(40, 0.0002, 0.01, 0) == NO_WINDOW  # 0.8 of a sample
    assert sample_count(40, 0.008, 0.01, 0) == 32
    assert sample_count(40, 0.008, 0.01, 10) == 10
    # served 3 ms before the send time at 40 per 10 ms: 12 samples, at the send time
    assert served_window(0.005, 0.008, 40, 0.01, 0) == (0.008, 12)
    # a budget of 10 takes 2.5 ms: done at 7.5 ms, before the send time
    t_end, n = served_window(0.005, 0.010, 40, 0.01, 10)
    assert n == 10 and t_end == pytest.approx(0.0075)
    assert served_window(0.009, 0.008, 40, 0.01, 0) == (0.008, QUEUE_WAIT)
    assert resolve("auto", 0.0) == "anytime" and resolve("auto", 5.0) == "mm1"
    assert resolve("mm1_virtual", 0.0) == "mm1_virtual"


#: Car 1 enters 30 periods after car 0 (one car length behind it at 2 m/s is 0.25 s): car 0
#: drives alone for its first 30 ticks, then both share the server.
STAGGER = 0.3


def _one_server_two_agents(budget: int, phase: str = "random") -> list:
    sc = Scenario().with_overrides({
        "network.latency": 0, "network.n_servers": 1, "network.capacities": [40],
        "network.agents": 2, "network.agent_stagger_s": STAGGER, "network.agent_phase": phase,
        "network.request_model": "anytime", "network.request_samples": budget,
        "mpc.max_ticks": 200})
    world = world_for(sc)
    a = engine_arrays(world, sc)
    local = [local_samples(sc, 4, world.library.K, agent=k) for k in range(2)]
    outs, _ = run_empc(sc, a, world, 4, local)
    return outs


@pytest.mark.parametrize("phase", ["random", "locked"])
def test_budgets_that_fit_give_both_agents_full_replies(phase: str) -> None:
    """c = 40 per period, budgets of 10 and 20 (2.5 ms and 5 ms): both agents get one full
    reply every tick, sent when computed."""
    for budget in (10, 20):
        for o in _one_server_two_agents(budget, phase):
            assert o.net.replies == o.ticks == o.net.requests
            assert o.net.edge_samples == budget * o.ticks
            assert o.net.queue_wait == o.net.no_window == 0
            assert max(o.net.rtts) <= 2 * budget * 0.01 / 40 + 1e-12  # early replies


def test_unbounded_budget_lets_the_first_request_hold_the_processor() -> None:
    """Phase-locked anytime requests without a budget: the first request of an instant takes
    the whole period and the other agent gets nothing (the artefact that budgets and phases
    remove). Car 1's requests come first at every instant they share (its tick events were
    scheduled first), so car 0 gets replies only while it drives alone."""
    car0, car1 = _one_server_two_agents(0, "locked")
    alone = round(STAGGER / 0.01)
    assert car1.net.edge_samples == 40 * car1.ticks == 40 * car1.net.replies
    assert car0.net.replies == alone and car0.net.edge_samples == 40 * alone
    assert car0.net.queue_wait + car0.net.no_window == car0.ticks - alone


def test_phases_are_distinct_and_in_one_period() -> None:
    sc = Scenario().with_overrides({"network.agents": 4, "mpc.replan_period_s": 0.01})
    ph = agent_phases(sc, 7, 4)
    assert ph[0] == 0.0 and len(set(ph.tolist())) == 4
    assert ((ph >= 0.0) & (ph < 0.01)).all()
    assert not np.array_equal(ph, agent_phases(sc, 8, 4))  # each seed its own phases
    locked = sc.with_overrides({"network.agent_phase": "locked"})
    assert (agent_phases(locked, 7, 4) == 0.0).all()


@pytest.mark.parametrize("model", ["anytime", "mm1"])
def test_tagged_agent_keeps_standard_mpc_samples_with_random_phases(model: str) -> None:
    """Four agents with random phases but no edge help: agent 0's record is MPC's."""
    sc = Scenario().with_overrides({"network.n_servers": 0, "network.agents": 4,
                                    "network.agent_stagger_s": 0.263,
                                    "network.request_model": model, "mpc.max_ticks": 300})
    mpc = run_episode(sc, 3, controller="mpc", trace=True)
    emp = run_episode(sc, 3, controller="empc", trace=True)
    np.testing.assert_array_equal(emp.trace.chosen, mpc.trace.chosen)
    assert emp.cost_to_go == mpc.cost_to_go and emp.ticks == mpc.ticks


def _same(a: dict, b: dict) -> bool:
    sys.path.insert(0, str(DATA))
    from make_golden_speed import same_record

    return same_record(a, b)


def _golden_cases() -> list[dict]:
    return json.loads((DATA / "golden_anytime.json").read_text())


@pytest.mark.parametrize("case", _golden_cases(),
                         ids=lambda c: f"{c['file']}-{c['cell']}-{c['seed']}")
def test_anytime_reproduces_the_records_before_request_models(case: dict) -> None:
    """``anytime`` with an unbounded budget (phase-locked) gives the records of commit
    d241285 bit for bit, traces included (tests/data/make_golden.py)."""
    sys.path.insert(0, str(DATA))
    from make_golden import _digest

    cell = Scenario.from_dict(case["scenario"]).with_overrides({
        "network.request_model": "anytime", "network.agent_phase": "locked",
        "network.request_samples": 0})
    r = run_episode(cell, seed=case["seed"], controller="empc", trace=True)
    rec = r.record()
    rec.pop("scenario_hash")
    assert _same(json.loads(json.dumps(rec)), case["record"])
    assert _digest(r.trace) == case["trace"]
    if cell.network.agents == 1:  # one agent: the phase mode changes nothing
        again = run_episode(cell.with_overrides({"network.agent_phase": "random"}),
                            seed=case["seed"], controller="empc").record()
        again.pop("scenario_hash")
        assert _same(json.loads(json.dumps(again)), case["record"])


def test_every_scenario_file_states_its_request_model() -> None:
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        text = path.read_text()
        assert "request_model" in text, path.name


@pytest.mark.parametrize("setting, names", [
    ("network.request_model='mm2'", ["network.request_model", "'mm2'", "anytime"]),
    ("network.request_samples=-1", ["network.request_samples", "-1", "[0, 1000000]"]),
    ("network.agent_phase='sync'", ["network.agent_phase", "'sync'", "locked"]),
])
def test_bad_request_settings_exit_2(capsys: pytest.CaptureFixture[str], setting: str,
                                     names: list[str]) -> None:
    rc = main(["run", str(ROOT / "scenarios" / "multi_agent.toml"), "--episodes", "1",
               "--set", setting])
    _, err = capsys.readouterr()
    assert rc == 2 and "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1
    for n in names:
        assert n in lines[0], (n, lines[0])


def test_virtual_requests_need_fifo() -> None:
    with pytest.raises(ConfigError, match="network.request_model: 'mm1_virtual'.*'ps'"):
        Scenario().with_overrides({"network.request_model": "mm1_virtual",
                                   "network.discipline": "ps"})


@pytest.mark.parametrize("discipline", ["ps", "priority"])
def test_mm1_through_the_event_driven_processor(discipline: str) -> None:
    """mm1 through the event-driven processor: under processor sharing the replies shrink
    when the background grows; under preemptive priority the agent requests never see the
    background (identical records), only each other."""
    def run(lam: float):
        sc = Scenario().with_overrides({
            "network.latency": 1, "network.n_servers": 10, "network.capacities": [20],
            "network.discipline": discipline, "network.request_model": "mm1",
            "network.load_lambda": lam, "network.load_mu": 500, "mpc.max_ticks": 300})
        return run_episode(sc, 1, controller="empc")

    low, high = run(10), run(300)
    if discipline == "ps":
        assert 0 < high.edge_samples < low.edge_samples
        assert high.queue_wait_misses > low.queue_wait_misses
    else:
        lo, hi = low.record(), high.record()
        assert lo.pop("scenario_hash") != hi.pop("scenario_hash")
        assert _same(lo, hi) and low.edge_samples > 0
