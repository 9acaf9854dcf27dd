"""The edge fleet of one episode: placement, capacities, coverage, links, servers.

Every random choice has its own named stream of the episode seed: ``placement``,
``capacity``, ``availability``, ``uplink``/``downlink`` per server, ``server`` (its
samples), ``load`` (its background jobs) and ``request`` (the service times of agent
requests under the M/M/1 request models) per server. Nothing here is shared with the
agent's stream, so MPC and E-MPC keep common random numbers, and the background load is
the same under every request model.

What a request asks of a server and what its reply carries is the request model
(:mod:`emcsim.network.requests`); :meth:`Fleet.submit` carries it out with the server's
queue.
"""

from __future__ import annotations

import math

import numpy as np
import simpy

from emcsim.config import Scenario
from emcsim.control.priors import LaplacePrior
from emcsim.control.sampling import uniform_into
from emcsim.network.placement import PLACEMENTS
from emcsim.network.radio import LATENCY_SETTINGS, Coverage, LatencySetting
from emcsim.network.requests import (
    QUEUE_WAIT,
    budget_time,
    resolve,
    sample_count,
    served_window,
)
from emcsim.network.server import DISCIPLINES, EdgeServer
from emcsim.network.workload import FifoWorkloadServer
from emcsim.rng import stream
from emcsim.world.regions import KIND_IDS, region_raster, scenario_regions

__all__ = ["Fleet", "build_fleet"]


class Fleet:
    """Servers and radio of one episode (built by :func:`build_fleet`).

    Attributes
    ----------
    positions : ndarray, shape (N, 2)
    capacities : ndarray, shape (N,)
        ``c_i``, samples per replan period.
    servers : list of EdgeServer
    guard : float
        A server sends its reply this long before the agent's deadline, s.
    """

    def __init__(self, env: simpy.Environment, scenario: Scenario, world, seed: int,
                 positions: np.ndarray, capacities: np.ndarray,
                 setting: LatencySetting, prior=None) -> None:
        net = scenario.network
        self.env = env
        self.period = scenario.mpc.replan_period_s
        self.positions = positions
        self.capacities = capacities
        self.setting = setting
        self.guard = 0.0 if setting.profile is None else net.downlink_guard_s
        self.p = net.availability
        n = len(positions)
        self.coverage = (Coverage(world.map, positions, setting.coverage_range,
                                  net.coverage_resolution) if n else None)
        self.n = n
        self._everyone = list(range(n))
        self._reach: dict[int, list[int]] = {}
        self._avail = stream(seed, "availability")
        prof = setting.profile
        self._up = [_Block(stream(seed, "uplink", i), prof) for i in range(n)]
        #: per server, the uplink latency blocks (``uplinks[i].next()``: :meth:`uplink`)
        self.uplinks = self._up
        self._down = [_Block(stream(seed, "downlink", i), prof) for i in range(n)]
        self._samples = [_Uniforms(stream(seed, "server", i)) for i in range(n)]
        self._K = self.K = world.library.K
        self.loaded = net.load_lambda > 0.0
        self.model = resolve(net.request_model, net.load_lambda)
        self.budget = net.request_samples
        self._caps = [float(c) for c in capacities]
        self._need = [budget_time(self.budget, c, self.period) for c in self._caps]
        self._fifo = net.discipline == "fifo"
        if self.model != "anytime":
            mean = 1.0 / net.load_mu
            self._service = [_Exponentials(stream(seed, "request", i), mean) for i in range(n)]
        # an anytime server with no background load and one agent never has competing work
        self.exclusive = self.model == "anytime" and not self.loaded and net.agents == 1
        self.servers = [_make_server(env, net.discipline, net.load_lambda, net.load_mu,
                                     stream(seed, "load", i)) for i in range(n)]
        self.known = _known_regions(scenario, world, positions, setting, n)
        self.prior = prior
        self._prior_missing = scenario.prior.mode == "history" and prior is None
        #: servers sample uniformly (no history, no Laplace prior): see :meth:`uniforms`
        self.plain = scenario.prior.mode == "none"
        self.laplace = ([LaplacePrior(scenario.library.K, scenario.prior.decimals)
                         for _ in range(n)] if scenario.prior.mode == "laplace" else None)

    @property
    def max_samples(self) -> int:
        """The largest per-reply sample count."""
        return int(self.capacities.max()) if len(self.capacities) else 1

    def reachable(self, x: float, y: float) -> list[int]:
        """Servers whose coverage contains ``(x, y)``, ascending (one list per raster cell,
        computed on first use)."""
        if self.coverage is None:
            return self._everyone
        ix, iy = self.coverage.cell(x, y)
        key = iy * self.coverage.resolution + ix
        got = self._reach.get(key)
        if got is None:
            got = self._reach[key] = self.coverage.covering(x, y).tolist()
        return got

    def available(self, reach: list[int]) -> list[int]:
        """Bernoulli(p) availability of each reachable server for this move."""
        if self.p >= 1.0 or len(reach) == 0:
            return reach
        u = self._avail.random(len(reach))
        return [i for i, ui in zip(reach, u.tolist(), strict=True) if ui < self.p]

    def uplink(self, i: int) -> float:
        """One-way uplink latency to server ``i`` (inf when lost)."""
        return self._up[i].next()

    def downlink(self, i: int) -> float:
        """One-way downlink latency from server ``i`` (inf when lost)."""
        return self._down[i].next()

    def request(self, i: int, t_send: float) -> tuple[float, int] | simpy.Event:
        """Enter an agent request into server ``i`` now, under the scenario's request model.

        A request's computation ends at ``t_send``, or earlier when its sample budget is
        done first; its result is a sample code (:mod:`emcsim.network.requests`): the
        samples its reply carries, or a miss. Under FIFO (and for a server that can have no
        competing work) everything is known on arrival and ``(t_end, code)`` is returned:
        the caller schedules the event at ``t_end``. Through the event-driven processor
        (processor sharing, priority) an event is returned that succeeds at ``t_end`` with
        the code.

        A server that can have no competing work (anytime, no background load, one agent)
        gives the whole window, which is what its processor would compute. A server starts
        its background stream at its first request: by stationarity and memorylessness an
        M/M/1 queue that no agent has reached can start in its stationary state at the
        moment it is first reached.
        """
        now = self.env.now
        cap, period, budget = self._caps[i], self.period, self.budget
        if self.model == "anytime":
            need = self._need[i]
            if self.exclusive:
                window = max(t_send - now, 0.0)
                tau = min(window, need)
                t_end = now + tau if tau < window else t_send
            elif self._fifo:
                tau, t_end = self.servers[i].anytime(t_send, need)
            else:
                return self.servers[i].submit(
                    t_send, need, value=lambda tau: sample_count(cap, tau, period, budget))
            return t_end, sample_count(cap, tau, period, budget)
        work = self._service[i].next()
        if not self._fifo:
            return self._queued(i, t_send, work)
        srv = self.servers[i]
        t_served = srv.customer(work) if self.model == "mm1" else srv.virtual(work)
        return served_window(t_served, t_send, cap, period, budget)

    def submit(self, i: int, t_send: float) -> simpy.Event:
        """:meth:`request` as an event: it succeeds at the computation's end with the
        sample code."""
        r = self.request(i, t_send)
        if isinstance(r, simpy.Event):
            return r
        t_end, code = r
        return self.env.timeout(max(t_end - self.env.now, 0.0), value=code)

    def _queued(self, i: int, t_send: float, work: float) -> simpy.Event:
        """An M/M/1 request through the event-driven processor (processor sharing,
        priority): its service ends at an event; then its window is computed; a request
        still in service at ``t_send`` gets :data:`QUEUE_WAIT` then (it stays in the
        queue until served)."""
        env = self.env
        out = env.event()
        decided = [False]

        def served(_: simpy.Event) -> None:
            if decided[0]:
                return
            decided[0] = True
            t_end, code = served_window(env.now, t_send, self._caps[i], self.period,
                                        self.budget)
            if t_end <= env.now:
                out.succeed(code)
            else:
                env.timeout(t_end - env.now).callbacks.append(lambda _: out.succeed(code))

        def late(_: simpy.Event) -> None:
            if not decided[0]:
                decided[0] = True
                out.succeed(QUEUE_WAIT)

        self.servers[i].submit(math.inf, work).callbacks.append(served)
        env.timeout(max(t_send - env.now, 0.0)).callbacks.append(late)
        return out

    def server_samples(self, i: int, x: float, y: float, out: np.ndarray) -> None:
        """Fill ``out`` with primitive indices from server ``i``'s own stream at the
        broadcast position.

        Uniform without a prior; with an observation history, ``P_optimal`` at anchors with
        data (uniform elsewhere); with the Laplace rule, the server's own counts. The same
        uniforms are mapped in every case, so beta = 0 is exactly uniform.
        """
        if self._prior_missing:
            raise ValueError("prior: this fleet was built without the PriorSampler that "
                             "prior.mode = 'history' samples from")
        u = self._samples[i].take(out.shape[0])
        if self.prior is not None:
            out[:] = self.prior.indices(u, x, y)
        elif self.laplace is not None:
            out[:] = self.laplace[i].indices(u, x, y)
        else:
            uniform_into(u, self._K, out)

    def uniforms(self, i: int, n: int) -> np.ndarray:
        """The next ``n`` uniforms of server ``i``'s sample stream: with no prior, its
        samples are ``floor(u K)`` of them (what :meth:`server_samples` maps)."""
        return self._samples[i].take(n)

    def observe(self, i: int, x: float, y: float, j: int) -> None:
        """Server ``i`` learns that ``j`` was cost-optimal at ``(x, y)`` (Laplace rule).

        The agent broadcasts its previous cost-optimal primitive with its state (paper
        II-B3); a server adds it to the history of that state's anchor on delivery.
        """
        if self.laplace is not None:
            self.laplace[i].observe(x, y, j)


def _make_server(env: simpy.Environment, discipline: str, lam: float, mu: float,
                 rng: np.random.Generator):
    """FIFO by the event-free workload recursion (the same processor times as the general
    processor, tested); processor sharing and priority by the event-driven processor."""
    if discipline == "fifo":
        return FifoWorkloadServer(env, lam=lam, mu=mu, rng=rng)
    return EdgeServer(env, discipline=DISCIPLINES[discipline](), lam=lam, mu=mu, rng=rng)


def _known_regions(scenario: Scenario, world, positions: np.ndarray, setting: LatencySetting,
                   n: int) -> list[np.ndarray] | None:
    """Each server's map of the regions: the truth inside its coverage range, the agent's
    pessimistic assumption (the scenario's kind everywhere) outside (s_hat_edge U
    s_hat_agent). ``None`` without localized sensing."""
    sens = scenario.sensing
    if sens.kind == "none":
        return None
    res = world.map.resolution
    truth = region_raster(scenario_regions(sens, world.reference), res)
    if setting.coverage_range is None:
        return [truth] * n
    c = (np.arange(res) + 0.5) / res
    x, y = np.meshgrid(c, c)
    out = []
    for px, py in positions:
        inside = (x - px) ** 2 + (y - py) ** 2 <= setting.coverage_range**2
        out.append(np.where(inside, truth, np.int8(KIND_IDS[sens.kind])).astype(np.int8))
    return out


class _Uniforms:
    """A stream's uniforms drawn in blocks; ``take(n)`` gives the next ``n``, the same
    values as ``rng.random(n)`` call by call."""

    __slots__ = ("rng", "buf", "pos")
    SIZE = 4096

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.buf = np.empty(0)
        self.pos = 0

    def take(self, n: int) -> np.ndarray:
        if self.pos + n > len(self.buf):
            rest = self.buf[self.pos:]
            self.buf = np.concatenate([rest, self.rng.random(max(self.SIZE, n))])
            self.pos = 0
        self.pos += n
        return self.buf[self.pos - n:self.pos]


class _Exponentials:
    """Exponential draws of one stream with the given mean, in blocks."""

    __slots__ = ("rng", "mean", "buf", "pos")
    SIZE = 512

    def __init__(self, rng: np.random.Generator, mean: float) -> None:
        self.rng, self.mean = rng, mean
        self.buf = np.empty(0)
        self.pos = 0

    def next(self) -> float:
        if self.pos == len(self.buf):
            self.buf = self.rng.exponential(self.mean, self.SIZE)
            self.pos = 0
        self.pos += 1
        return float(self.buf[self.pos - 1])


class _Block:
    """Latencies of one link stream, drawn in blocks (the same values as one by one)."""

    __slots__ = ("rng", "profile", "buf", "pos")
    SIZE = 512

    def __init__(self, rng: np.random.Generator, profile) -> None:
        self.rng, self.profile = rng, profile
        self.buf = np.empty(0)
        self.pos = 0

    def next(self) -> float:
        if self.profile is None:
            return 0.0
        if self.pos == len(self.buf):
            self.buf = self.profile.sample(self.rng, self.SIZE)
            self.pos = 0
        self.pos += 1
        return float(self.buf[self.pos - 1])


def build_fleet(env: simpy.Environment, scenario: Scenario, world, seed: int,
                prior=None) -> Fleet:
    """Place the servers, draw their capacities and build their processes.

    ``prior`` is the edge's shared sampling prior (a
    :class:`emcsim.control.priors.PriorSampler`) when ``prior.mode = "history"``; the
    episode layer builds it (histories come from earlier episodes).
    """
    net = scenario.network
    setting = LATENCY_SETTINGS[net.latency]
    n = net.n_servers
    if n:
        positions = PLACEMENTS[net.placement](world.map, n, stream(seed, "placement"))
        caps = stream(seed, "capacity").choice(np.array(net.capacities, dtype=np.int64), n)
    else:
        positions = np.empty((0, 2))
        caps = np.empty(0, dtype=np.int64)
    return Fleet(env, scenario, world, seed, positions, caps, setting, prior)
