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

Streams are created when first drawn from (a server that no agent reaches costs nothing)
and drawn in blocks; the values are those of drawing one at a time. The agent's hot path
reads them through :attr:`Fleet.up`, :attr:`Fleet.down` (every server's link latencies as
rows of one array, :class:`~emcsim.network.links.LinkRows`) and :attr:`Fleet.sample_rows`
(every server's sample uniforms likewise, which a numba kernel maps to indices in one call
per tick).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from itertools import chain

import numpy as np
import simpy

from emcsim._jit import NO_REFCOUNTS, nb
from emcsim.config import Scenario
from emcsim.control.priors import LaplacePrior
from emcsim.control.sampling import uniform_into
from emcsim.network.fifo_bank import SERVICE_BLOCK, FifoBank, FifoServerView
from emcsim.network.links import LinkRows
from emcsim.network.placement import PLACEMENTS
from emcsim.network.profiles import LatencySetting, network_setting
from emcsim.network.radio import Coverage, no_kernel_fields
from emcsim.network.requests import (
    QUEUE_WAIT,
    budget_time,
    resolve,
    sample_count,
    served_window,
)
from emcsim.network.server import DISCIPLINES, EdgeServer
from emcsim.seed_words import indexed_stream, named_stream
from emcsim.world.regions import KIND_IDS, region_raster, scenario_regions

__all__ = ["TABLE_CELLS", "TABLE_ROOM", "Fleet", "SampleRows", "build_fleet",
           "enter_exclusive", "split_ends"]

#: A coverage raster of at most this many cells keeps a table of the cells found for the
#: agents' kernels (:meth:`Fleet._cell_table`; 256 x 256: 256 kB an episode).
TABLE_CELLS = 256 * 256

#: Room in that table: this many cells of every server covering (a cell found when it is
#: full is answered by :meth:`Fleet.reach` alone).
TABLE_ROOM = 1024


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
    agents : int
        The cars of the episode, whose requests compete for the servers (one car with no
        background load has its servers to itself: :attr:`exclusive`).
    """

    def __init__(self, env: simpy.Environment, scenario: Scenario, world, seed: int,
                 positions: np.ndarray, capacities: np.ndarray,
                 setting: LatencySetting, prior=None, agents: int | None = None) -> None:
        net = scenario.network
        self.env = env
        self.period = scenario.mpc.replan_period_s
        self.positions = positions
        self.capacities = capacities
        self.setting = setting
        self.guard = setting.guard(net.downlink_guard_s)
        self.p = net.availability
        n = len(positions)
        self.coverage = (Coverage(world.map, positions, setting.coverage_range,
                                  net.coverage_resolution) if n else None)
        self.n = n
        self._everyone = list(range(n)), np.arange(n, dtype=np.int64)
        #: :meth:`reach`'s answers by cell key, found on first use
        self.cells: dict[int, tuple[list[int], np.ndarray]] = {}
        self._res = None if self.coverage is None or setting.coverage_range is None \
            else self.coverage.resolution
        self._avail = named_stream(seed, "availability") if self.p < 1.0 else None
        #: every server's uplink latencies (:meth:`uplink` draws one)
        self.up = LinkRows(seed, "uplink", n, setting.uplink, positions)
        #: every server's downlink latencies (:meth:`downlink` draws one)
        self.down = LinkRows(seed, "downlink", n, setting.downlink, positions)
        self._cell_table(n)
        self._K = self.K = world.library.K
        self.loaded = net.load_lambda > 0.0
        self.model = resolve(net.request_model, net.load_lambda)
        self.budget = net.request_samples
        self._caps = [float(c) for c in capacities]
        self._need = [budget_time(self.budget, c, self.period) for c in self._caps]
        #: ``c_i`` and the processor time of a request's sample budget (s, inf: none), as
        #: arrays for :func:`enter_exclusive`
        self.caps = np.array(self._caps or [0.0])
        self.needs = np.array(self._need or [0.0])
        self._code = np.zeros(max(n, 1), dtype=np.int64)
        self._tend = np.zeros(max(n, 1))
        self._fifo = net.discipline == "fifo"
        #: ``network.late_requests = "drop"``: an M/M/1 request not served by its send time
        #: leaves the queue then (reneging at its deadline) and frees the processor
        self.drop = net.late_requests == "drop"
        self._service = None  # the agents' service draws, by server (M/M/1 models)
        mm1 = self.model != "anytime"
        # an anytime server with no background load and one agent never has competing work;
        # the agents are the episode's cars (a [traffic] flow's too), not network.agents
        self.agents = scenario.max_cars if agents is None else agents
        self.exclusive = self.model == "anytime" and not self.loaded and self.agents == 1
        #: a request's computation is known on arrival, in arrays: an exclusive server's
        #: (:func:`enter_exclusive`) or FIFO's (:class:`FifoBank`)
        self.arrays = self.exclusive or net.discipline == "fifo"
        #: FIFO: every server's workload in arrays, a tick's requests in one kernel call
        self.bank: FifoBank | None = None
        if self._fifo:
            blocks = [_exponential_blocks(seed, i, 1.0 / net.load_mu) for i in range(n)]
            self.bank = FifoBank(n, lam=net.load_lambda, mu=net.load_mu,
                                 load_rng=((lambda i: indexed_stream(seed, "load", i))
                                           if net.load_lambda > 0.0 else None),
                                 service=(lambda i: next(blocks[i])) if mm1 else None,
                                 model=self.model, caps=self._caps, needs=self._need,
                                 period=self.period, budget=self.budget, drop=self.drop)
            self.servers: list = [FifoServerView(self.bank, i) for i in range(n)]
        else:
            if mm1:
                self._service = [_exponentials(seed, i, 1.0 / net.load_mu) for i in range(n)]
            self.servers = [EdgeServer(env, discipline=DISCIPLINES[net.discipline](),
                                       lam=net.load_lambda, mu=net.load_mu,
                                       rng=(indexed_stream(seed, "load", i)
                                            if net.load_lambda > 0.0 else None))
                            for i in range(n)]
        self.known = _known_regions(scenario, world, positions, setting, n)
        self.prior = prior
        self._prior_missing = scenario.prior.mode == "history" and prior is None
        #: servers sample uniformly (no history, no Laplace prior): see :meth:`uniforms`
        self.plain = scenario.prior.mode == "none"
        self.laplace = ([LaplacePrior(scenario.library.K, scenario.prior.decimals)
                         for _ in range(n)] if scenario.prior.mode == "laplace" else None)
        #: every server's sample uniforms (:class:`SampleRows`)
        self.sample_rows = SampleRows(seed, n, self.max_samples)

    @property
    def max_samples(self) -> int:
        """The largest per-reply sample count."""
        return int(self.capacities.max()) if len(self.capacities) else 1

    def reachable(self, x: float, y: float) -> list[int]:
        """Servers whose coverage contains ``(x, y)``, ascending (one list per raster cell,
        computed on first use)."""
        return self.reach(x, y)[0]

    def reach(self, x: float, y: float) -> tuple[list[int], np.ndarray]:
        """:meth:`reachable` as a list and as an int64 array (both kept per cell)."""
        r = self._res
        if r is None:
            return self._everyone
        # the cell of Coverage.cell: int() truncates where floor() rounds down, the same
        # after clipping to [0, r - 1]
        ix = int(x * r)
        if ix < 0:
            ix = 0
        elif ix >= r:
            ix = r - 1
        iy = int(y * r)
        if iy < 0:
            iy = 0
        elif iy >= r:
            iy = r - 1
        key = iy * r + ix
        got = self.cells.get(key)
        if got is None:
            if self.cell_r > 0 and self.cell_at[key] >= 0:  # a kernel found it
                return self.table_cell(key)
            cell = self.coverage.covering_cell(ix, iy).astype(np.int64, copy=False)
            got = self.cells[key] = cell.tolist(), cell
            lo, k = int(self.cell_fill[0]), len(cell)
            if self.cell_r > 0 and lo + k <= self.cell_srv.shape[0]:  # into the kernels' table
                self.cell_srv[lo:lo + k] = cell
                self.cell_n[key] = k
                self.cell_at[key] = lo
                self.cell_fill[0] = lo + k
        return got

    def table_cell(self, key: int) -> tuple[list[int], np.ndarray]:
        """:meth:`reach`'s answer for cell ``key`` of the kernels' table (found by
        :meth:`reach` or by :func:`~emcsim.sim.agent_kernels.decide_up`), kept in
        :attr:`cells`."""
        got = self.cells.get(key)
        if got is None:
            lo = int(self.cell_at[key])
            cell = self.cell_srv[lo:lo + int(self.cell_n[key])]  # the table only grows
            got = self.cells[key] = cell.tolist(), cell
        return got

    def _cell_table(self, n: int) -> None:
        """The cells' servers that :meth:`reach` found, as arrays for the agents' kernels
        (:func:`~emcsim.sim.agent_kernels.decide_up`): cell ``key``'s servers are
        ``cell_srv[cell_at[key]:][:cell_n[key]]`` (``cell_at[key] = -1``: not yet found);
        :attr:`cells` maps the same keys to :meth:`reach`'s answers. ``cell_r`` is the
        cells per map unit, -1 when every server covers everywhere (key 0), 0 when there
        is no table: more than :data:`TABLE_CELLS` cells, or requests that a kernel cannot
        draw (availability below 1, drawn in Python; uplink distance bands, prepared in
        Python); the agent then asks :meth:`reach`. ``cell_fill[0]``: the table's rows in
        use; a kernel that meets a cell not yet found finds its servers itself
        (:func:`~emcsim.network.radio.coverage_cell` of :attr:`cell_cov`, the coverage's
        :meth:`~emcsim.network.radio.Coverage.kernel_fields`) and appends it."""
        r = self._res
        self.cell_fill = np.zeros(1, dtype=np.int64)
        self.cell_cov = self.coverage.kernel_fields() if r is not None else no_kernel_fields()
        if n == 0 or self.p < 1.0 or self.up.banded or (r is not None and r * r > TABLE_CELLS):
            self.cell_r = 0
            self.cell_at = np.full(1, -1, dtype=np.int32)
            self.cell_n = np.zeros(1, dtype=np.int64)
            self.cell_srv = np.empty(1, dtype=np.int64)
        elif r is None:  # one cell: every server
            self.cell_r = -1
            self.cell_at = np.zeros(1, dtype=np.int32)
            self.cell_n = np.full(1, n, dtype=np.int64)
            self.cell_srv = self._everyone[1]
            self.cells[0] = self._everyone
        else:
            self.cell_r = r
            self.cell_at = np.full(r * r, -1, dtype=np.int32)
            self.cell_n = np.empty(r * r, dtype=np.int64)  # read where cell_at is set
            self.cell_srv = np.empty(n * TABLE_ROOM, dtype=np.int64)

    def available(self, reach: list[int]) -> list[int]:
        """Bernoulli(p) availability of each reachable server for this move."""
        if self.p >= 1.0 or len(reach) == 0:
            return reach
        u = self._avail.random(len(reach))
        return [i for i, ui in zip(reach, u.tolist(), strict=True) if ui < self.p]

    def uplink(self, i: int, x: float = math.nan, y: float = math.nan) -> float:
        """One-way uplink latency to server ``i`` (inf when lost), from a car at ``(x, y)``
        (needed with distance bands)."""
        return self.up.next(i, x, y)

    def downlink(self, i: int, x: float = math.nan, y: float = math.nan) -> float:
        """One-way downlink latency from server ``i`` (inf when lost), to a car at
        ``(x, y)`` (needed with distance bands)."""
        return self.down.next(i, x, y)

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
        if self.exclusive:
            enter_exclusive(self.caps, self.needs, np.array([i], dtype=np.int64), now, t_send,
                            period, budget, -math.inf, self._code, self._tend)
            return float(self._tend[0]), int(self._code[0])
        if self.bank is not None:
            self.bank.enter([i], now, t_send, -math.inf)
            return float(self.bank.tend[0]), int(self.bank.code[0])
        if self.model == "anytime":
            return self.servers[i].submit(
                t_send, self._need[i], value=lambda tau: sample_count(cap, tau, period, budget))
        return self._queued(i, t_send, next(self._service[i]))

    def submit(self, i: int, t_send: float) -> simpy.Event:
        """:meth:`request` as an event: it succeeds at the computation's end with the
        sample code."""
        r = self.request(i, t_send)
        if isinstance(r, simpy.Event):
            return r
        t_end, code = r
        return self.env.timeout(max(t_end - self.env.now, 0.0), value=code)

    def requests(self, servers: list[int], t_send: float,
                 previous: tuple[float, float, int] | None, early: float
                 ) -> tuple[list[tuple[int, int]], list[tuple[float, int, int]],
                            list[tuple[int, simpy.Event]]]:
        """One agent tick's requests reach ``servers`` now (in this order): :meth:`observe`
        of the agent's previous cost-optimal primitive ``previous`` (``(x, y, j)`` or
        None), then :meth:`request` at each server, by one loop per request model.

        Returns
        -------
        at_send : list of (server, code)
            Computations that end at ``t_send`` (within ``early`` s).
        ends : list of (t_end, server, code)
            Computations that end earlier (their sample budget is done).
        events : list of (server, event)
            Requests through the event-driven processor; each event succeeds with the code.
        """
        if previous is not None and self.laplace is not None:
            px, py, pj = previous
            for i in servers:
                self.laplace[i].observe(px, py, pj)
        if not self.arrays:
            return [], [], [(i, self.request(i, t_send)) for i in servers]
        k = len(servers)
        limit = t_send - early
        if self.exclusive:
            code, tend = self._code, self._tend
            n_early = enter_exclusive(self.caps, self.needs, np.array(servers, dtype=np.int64),
                                      self.env.now, t_send, self.period, self.budget, limit,
                                      code, tend)
        else:
            n_early = self.bank.enter(servers, self.env.now, t_send, limit)
            code, tend = self.bank.code, self.bank.tend
        if not n_early:
            return list(zip(servers, code[:k].tolist(), strict=True)), [], []
        return (*split_ends(servers, code, tend, limit), [])

    def _queued(self, i: int, t_send: float, work: float) -> simpy.Event:
        """An M/M/1 request through the event-driven processor (processor sharing,
        priority): its service ends at an event; then its window is computed; a request
        still in service at ``t_send`` gets :data:`QUEUE_WAIT` then, and stays in the queue
        until served (``late_requests = "keep"``) or leaves it then with the work it received
        (``"drop"``: the processor's job has ``t_send`` as its deadline)."""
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

        self.servers[i].submit(t_send if self.drop else math.inf, work,
                               customer=True).callbacks.append(served)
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
        u = self.sample_rows.take(i, out.shape[0])
        if self.prior is not None:
            self.prior.indices_into(u, x, y, out)
        elif self.laplace is not None:
            out[:] = self.laplace[i].indices(u, x, y)
        else:
            uniform_into(u, self._K, out)

    def uniforms(self, i: int, n: int) -> np.ndarray:
        """The next ``n`` uniforms of server ``i``'s sample stream: with no prior, its
        samples are ``floor(u K)`` of them (what :meth:`server_samples` maps)."""
        return self.sample_rows.take(i, n)

    def observe(self, i: int, x: float, y: float, j: int) -> None:
        """Server ``i`` learns that ``j`` was cost-optimal at ``(x, y)`` (Laplace rule).

        The agent broadcasts its previous cost-optimal primitive with its state (paper
        II-B3); a server adds it to the history of that state's anchor on delivery.
        """
        if self.laplace is not None:
            self.laplace[i].observe(x, y, j)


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


def _exponentials(seed: int, i: int, mean: float) -> Iterator[float]:
    """Exponential service works of server ``i``'s ``request`` stream with the given mean,
    one per ``next()``."""
    return chain.from_iterable(b.tolist() for b in _exponential_blocks(seed, i, mean))


def _exponential_blocks(seed: int, i: int, mean: float) -> Iterator[np.ndarray]:
    """The same works, :data:`~emcsim.network.fifo_bank.SERVICE_BLOCK` at a time."""
    rng = indexed_stream(seed, "request", i)  # created at the first draw
    while True:
        yield rng.exponential(mean, SERVICE_BLOCK)


class SampleRows:
    """Every server's sample uniforms (stream ``("server", i)``), drawn in blocks.

    Row ``i`` of :attr:`buf` holds server ``i``'s next values ``buf[i, pos[i]:end[i]]``:
    :meth:`take` gives the next ``n`` of them, the same values as ``rng.random(n)`` call
    by call; a numba kernel may read and advance ``pos`` itself
    (:func:`emcsim.sim.agent_kernels.take_samples`) after :meth:`refill` made room. The
    arrays are allocated once (a kernel may hold them); a row has room for ``max_take``
    more values after a refill. A row's first block is :data:`SIZE` values and each next
    one twice its last, up to :data:`MAX_BLOCK`: a busy server's row is refilled a few
    times an episode, an idle one's draws little (the values are the stream's in order,
    whatever the blocks).
    """

    SIZE = 512
    MAX_BLOCK = 4096

    def __init__(self, seed: int, n: int, max_take: int) -> None:
        self.seed = seed
        self.max_take = max(max_take, 1)
        self.buf = np.empty((n, self.MAX_BLOCK + 2 * self.max_take))  # rows touched on use
        self.pos = np.zeros(n, dtype=np.int64)
        self.end = np.zeros(n, dtype=np.int64)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._block = [self.SIZE] * n

    def _rng(self, i: int) -> np.random.Generator:
        rng = self._rngs[i]
        if rng is None:
            rng = self._rngs[i] = indexed_stream(self.seed, "server", i)  # created at first use
        return rng

    def refill(self, i: int, n: int) -> None:
        """Make room for ``n <= max_take`` more values in row ``i`` (keeping the unread
        ones)."""
        p, e = int(self.pos[i]), int(self.end[i])
        rest = e - p
        block = self._block[i]
        if block < self.MAX_BLOCK:
            self._block[i] = 2 * block
        new = self._rng(i).random(max(block, n))
        row = self.buf[i]
        row[:rest] = row[p:e]
        row[rest:rest + new.shape[0]] = new
        self.pos[i] = 0
        self.end[i] = rest + new.shape[0]

    def take(self, i: int, n: int) -> np.ndarray:
        """The next ``n`` uniforms of server ``i`` (a view, valid until the next take)."""
        p, e = int(self.pos[i]), int(self.end[i])
        if p + n > e:
            if n > self.max_take:  # larger than a row holds: the rest, then fresh draws
                self.pos[i] = e
                return np.concatenate([self.buf[i, p:e], self._rng(i).random(n - (e - p))])
            self.refill(i, n)
            p = 0
        self.pos[i] = p + n
        return self.buf[i, p:p + n]


def split_ends(servers: list[int], code: np.ndarray, tend: np.ndarray, limit: float
               ) -> tuple[list[tuple[int, int]], list[tuple[float, int, int]]]:
    """The computations entered at ``servers``, their codes and ends in ``code[:k]``,
    ``tend[:k]``: those that end at the send time (``(server, code)``, ending at or after
    ``limit``) and those that end earlier (``(t_end, server, code)``), in server order."""
    at_send: list[tuple[int, int]] = []
    ends: list[tuple[float, int, int]] = []
    k = len(servers)
    for i, c, t_end in zip(servers, code[:k].tolist(), tend[:k].tolist(), strict=True):
        if t_end < limit:
            ends.append((t_end, i, c))
        else:
            at_send.append((i, c))
    return at_send, ends


@nb.njit(cache=True, **NO_REFCOUNTS)
def enter_exclusive(caps: np.ndarray, needs: np.ndarray, servers: np.ndarray, now: float,
                    t_send: float, period: float, budget: int, limit: float,
                    code: np.ndarray, tend: np.ndarray) -> int:
    """Requests reach exclusive servers ``servers`` now (servers with no competing work,
    :meth:`Fleet.request`): each computes from now for its budget's time ``needs[i]`` or
    until ``t_send``, and its code is :func:`~emcsim.network.requests.sample_count` of
    that time. Writes the codes and ends into ``code[:k]``, ``tend[:k]``; returns how many
    end before ``limit``.
    """
    window = max(t_send - now, 0.0)
    early = 0
    for s in range(servers.shape[0]):
        i = servers[s]
        need = needs[i]
        tau = window if window <= need else need  # min(window, need)
        if tau <= 0.0:
            c = QUEUE_WAIT
        else:
            c = int(caps[i] * tau / period + 1e-9)  # >= 0: int is floor
            if budget > 0 and c > budget:
                c = budget
        t_end = now + tau if tau < window else t_send
        code[s] = c
        tend[s] = t_end
        if t_end < limit:
            early += 1
    return early


def build_fleet(env: simpy.Environment, scenario: Scenario, world, seed: int,
                prior=None, agents: int | None = None) -> Fleet:
    """Place the servers, draw their capacities and build their processes.

    ``prior`` is the edge's shared sampling prior (a
    :class:`emcsim.control.priors.PriorSampler`) when ``prior.mode = "history"``; the
    episode layer builds it (histories come from earlier episodes). ``agents`` is the
    number of cars of the episode (default: the most the scenario can drive,
    :attr:`~emcsim.config.Scenario.max_cars`).
    """
    net = scenario.network
    setting = network_setting(net)
    n = net.n_servers
    if n:
        positions = PLACEMENTS[net.placement](world.map, n, named_stream(seed, "placement"))
        caps = named_stream(seed, "capacity").choice(np.array(net.capacities, dtype=np.int64), n)
    else:
        positions = np.empty((0, 2))
        caps = np.empty(0, dtype=np.int64)
    return Fleet(env, scenario, world, seed, positions, caps, setting, prior, agents)
