"""A fleet's FIFO servers in arrays: the requests of an agent tick in one kernel call.

The same model as :class:`emcsim.network.workload.FifoWorkloadServer` (Lindley's
workload recursion, one server, interpreted: the reference that the tests hold against the
event-driven processor and against M/M/1 theory), for all the servers of a fleet at once:
their unfinished work, clocks and next background arrivals are arrays, and one call of
:func:`fifo_tick` enters a tick's requests at every server it reaches, in order, with the
same operations in the same order (the tests compare both on the same streams, and the
episode records are those of the interpreted loop, bit for bit).

The random streams stay numpy's and are drawn in Python, in the same blocks and at the
same moments as before: a call stops at the first server that needs a draw (its first
request starts its background stream; a block of load or service values is used up; the
sojourn log is full), returns which, and is called again from that server once the values
are in. Stopping there and resuming is exact: what a server did before its draw is saved
and not repeated.
"""

from __future__ import annotations

import math

import numpy as np
from numba.core import types
from numba.experimental import structref

from emcsim._jit import nb
from emcsim.control.fastcall import entry_point
from emcsim.network.requests import QUEUE_WAIT
from emcsim.network.workload import BLOCK, stationary_work

__all__ = ["MODELS", "SERVICE_BLOCK", "FifoArrays", "FifoBank", "FifoServerView",
           "fifo_tick"]

#: Request models as the kernel's codes.
MODELS = {"anytime": 0, "mm1": 1, "mm1_virtual": 2}

#: Service works drawn at a time from a server's ``request`` stream (numpy's
#: ``exponential(mean, n)``: the same values as ``n`` draws of one).
SERVICE_BLOCK = 256

# what a server needs before the kernel can go on (the status of a stopped call)
_NEED_SERVICE, _NEED_START, _NEED_BLOCK, _NEED_LOG = 0, 1, 2, 3


@structref.register
class FifoArraysType(types.StructRef):
    """numba type of :class:`FifoArrays`."""

    def preprocess_fields(self, fields):  # noqa: D102 - numba's hook
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class FifoArrays(structref.StructRefProxy):
    """The state of a fleet's FIFO servers, behind one reference (built by
    :class:`FifoBank`; unboxing one reference costs a tenth of unboxing its arrays).

    Per server ``i``: unfinished work ``v[i]`` (s) at time ``t[i]``, next background
    arrival ``na[i]``, ``started[i]`` (its stream is running), its block of standard
    exponentials ``load[i]`` (works and gaps alternating) read at ``lpos[i]``, its service
    works ``svc[i]`` read at ``spos[i]``, its capacity ``caps[i]`` (samples per period) and
    budget time ``needs[i]`` (s), and the counters ``served[i]``, ``zero[i]``. The sojourn
    log ``soj`` with the server of each entry ``soj_srv`` has ``nsoj[0]`` entries. A call's
    servers ``srv``, its outputs ``code`` and ``tend``; the background's mean work and gap
    ``mean_work``, ``mean_gap`` (s), the period ``period`` (s), the sample ``budget`` and
    the request ``model`` (:data:`MODELS`), and ``drop`` (1: a late M/M/1 request leaves the
    queue at its send time, ``network.late_requests = "drop"``; 0: it stays, "keep").
    """


_FIELDS = ["v", "t", "na", "started", "load", "lpos", "svc", "spos", "caps", "needs",
           "served", "zero", "soj", "soj_srv", "nsoj", "srv", "code", "tend", "mean_work",
           "mean_gap", "period", "budget", "model", "drop"]

structref.define_proxy(FifoArrays, FifoArraysType, _FIELDS)


@nb.njit(cache=True)
def _fifo_arrays(v, t, na, started, load, lpos, svc, spos, caps, needs, served, zero, soj,
                 soj_srv, nsoj, srv, code, tend, mean_work, mean_gap, period, budget, model,
                 drop):
    return FifoArrays(v, t, na, started, load, lpos, svc, spos, caps, needs, served, zero,
                      soj, soj_srv, nsoj, srv, code, tend, mean_work, mean_gap, period,
                      budget, model, drop)


@nb.njit(cache=True)
def fifo_tick(ctx, first: int, k: int, now: float, t_send: float, limit: float) -> int:
    """Enter requests at the servers ``ctx.srv[first:k]`` now, in this order.

    For position ``s``, ``ctx.code[s]`` is the sample code of the reply and ``ctx.tend[s]``
    the end of its computation (``t_send``, or earlier when its budget is done first).

    Returns the number of positions of ``0..k`` whose computation ends before ``limit``,
    or ``-1 - (4 s + need)`` when position ``s`` needs a draw first (``need``: 0 service
    works, 1 its background's start, 2 a block of load values, 3 room in the sojourn log);
    the positions before ``s`` are done, call again from ``s``.

    The operations of :meth:`FifoWorkloadServer.anytime`, ``.customer`` (with the patience
    ``t_send - now`` when ``ctx.drop``) and ``.virtual``
    and :func:`~emcsim.network.requests.sample_count` (``x if x > 0.0 else 0.0`` is
    ``max(0.0, x)``; ``int`` is ``floor`` of a positive value).
    """
    model = ctx.model
    mw, mg, period, budget = ctx.mean_work, ctx.mean_gap, ctx.period, ctx.budget
    load = ctx.load
    nblock = load.shape[1]
    for s in range(first, k):
        i = ctx.srv[s]
        if model != 0:
            if ctx.spos[i] == ctx.svc.shape[1]:
                return -1 - (4 * s + _NEED_SERVICE)
            if ctx.nsoj[0] == ctx.soj.shape[0]:
                return -1 - (4 * s + _NEED_LOG)
        if ctx.started[i] == 0:
            return -1 - (4 * s + _NEED_START)
        v, t, na = ctx.v[i], ctx.t[i], ctx.na[i]
        if na <= now:  # the background arrivals up to now (FifoWorkloadServer._advance)
            pos = ctx.lpos[i]
            while na <= now:
                if pos == nblock:
                    ctx.v[i], ctx.t[i], ctx.na[i], ctx.lpos[i] = v, t, na, pos
                    return -1 - (4 * s + _NEED_BLOCK)
                a = na
                d = v - (a - t)
                v = (d if d > 0.0 else 0.0) + mw * load[i, pos]
                t = a
                na = a + mg * load[i, pos + 1]
                pos += 2
            ctx.na[i], ctx.lpos[i] = na, pos
        d = v - (now - t)
        v = d if d > 0.0 else 0.0
        ctx.served[i] += 1
        need = ctx.needs[i]
        if model == 0:  # anytime: it holds the processor until its budget or its send time
            start = now + v
            tau = t_send - start
            if need < tau:
                tau = need
            if not tau > 0.0:
                tau = 0.0
            v += tau
            if tau == 0.0:
                ctx.zero[i] += 1
                code = QUEUE_WAIT
            else:
                code = int(ctx.caps[i] * tau / period + 1e-9)
                if budget > 0 and code > budget:
                    code = budget
            t_end = start + tau if (tau == need and start + tau < t_send) else t_send
        else:
            work = ctx.svc[i, ctx.spos[i]]
            ctx.spos[i] += 1
            if model == 1 and ctx.drop == 0:  # mm1: it joins the queue
                v += work
                sojourn = v
            elif model == 1:  # mm1, dropped when late: it leaves at its send time at the
                patience = t_send - now  # latest, with the work it received
                if patience < 0.0:
                    patience = 0.0
                left = patience - v
                if left < 0.0:
                    left = 0.0
                sojourn = v + work
                v += work if work < left else left
                if patience < sojourn:
                    sojourn = patience
            else:  # mm1_virtual: the sojourn it would have
                sojourn = v + work
            ctx.soj[ctx.nsoj[0]] = sojourn
            ctx.soj_srv[ctx.nsoj[0]] = i
            ctx.nsoj[0] += 1
            t_served = now + sojourn
            left = t_send - t_served  # served_window()
            t_end = t_send
            if left <= 0.0:
                code = QUEUE_WAIT
            elif need < left:
                t_end = t_served + need
                code = budget
            else:
                code = int(ctx.caps[i] * left / period + 1e-9)
                if 0 < budget < code:
                    code = budget
        ctx.v[i], ctx.t[i] = v, now
        ctx.code[s] = code
        ctx.tend[s] = t_end
    early = 0
    for s in range(k):
        if ctx.tend[s] < limit:
            early += 1
    return early


#: Resolved :func:`fifo_tick` entry points by the type of the bank's arrays.
_ENTRIES: dict = {}


class FifoBank:
    """The FIFO servers of one fleet, with M/M/1 background load, by the workload recursion.

    Parameters
    ----------
    n : int
        Servers.
    lam, mu : float
        Background arrival and service rates, 1/s (``lam = 0``: no background).
    load_rng : callable or None
        ``load_rng(i)``: server ``i``'s load stream, a numpy Generator, created at the
        server's first request (required when ``lam > 0``).
    service : callable or None
        ``service(i)``: server ``i``'s next :data:`SERVICE_BLOCK` service works (the
        M/M/1 request models); None for anytime requests.
    model : {"anytime", "mm1", "mm1_virtual"}
    caps, needs : sequence of float
        Capacity ``c_i`` (samples per period) and budget time (s) of each server.
    period : float
        The replan period, s.
    budget : int
        Samples per reply at most (0: no cap).
    start : {"stationary", "empty"}
        The queue when a server's background starts (at its first request).
    drop : bool
        A late M/M/1 request leaves the queue at its send time (``network.late_requests =
        "drop"``) instead of staying until served (``"keep"``).
    """

    def __init__(self, n: int, *, lam: float, mu: float, load_rng, service, model: str,
                 caps, needs, period: float, budget: int, start: str = "stationary",
                 drop: bool = False) -> None:
        if lam > 0.0 and load_rng is None:
            raise ValueError("load_rng: a function giving each server's numpy Generator is "
                             "required when lam > 0")
        self.lam, self.mu, self.start = float(lam), float(mu), start
        self.load_rng, self.service = load_rng, service
        self.rngs: list = [None] * n  # each server's load stream, from its first request
        m = max(n, 1)
        self.v, self.t = np.zeros(m), np.zeros(m)
        self.na = np.full(m, math.inf)
        self.started = np.zeros(m, dtype=np.int64)
        self.load = np.empty((m, BLOCK if lam > 0.0 else 0))
        self.lpos = np.zeros(m, dtype=np.int64)
        self.svc = np.empty((m, SERVICE_BLOCK if service is not None else 0))
        self.spos = np.full(m, self.svc.shape[1], dtype=np.int64)  # used up: draw first
        self.served = np.zeros(m, dtype=np.int64)
        self.zero = np.zeros(m, dtype=np.int64)
        self.soj, self.soj_srv = np.empty(1024), np.empty(1024, dtype=np.int64)
        self.nsoj = np.zeros(1, dtype=np.int64)
        self.srv = np.zeros(m, dtype=np.int64)
        self.code = np.zeros(m, dtype=np.int64)
        self.tend = np.zeros(m)
        self.caps = np.array([float(c) for c in caps] or [0.0])
        self.needs = np.array([float(x) for x in needs] or [0.0])
        self.period, self.budget, self.model = float(period), int(budget), MODELS[model]
        self.drop = int(bool(drop))
        self.ctx = None  # built at the first request: an exclusive fleet never enters one,
        # and the kernel's compilation (cold cache) is then not paid (issue 24)

    def _build(self) -> None:
        self.ctx = _fifo_arrays(
            self.v, self.t, self.na, self.started, self.load, self.lpos, self.svc, self.spos,
            self.caps, self.needs, self.served, self.zero, self.soj, self.soj_srv, self.nsoj,
            self.srv, self.code, self.tend, 1.0 / self.mu,
            1.0 / self.lam if self.lam > 0.0 else math.inf, self.period, self.budget,
            self.model, self.drop)
        key = nb.typeof(self.ctx)
        kern = _ENTRIES.get(key)
        if kern is None:
            kern = _ENTRIES[key] = entry_point(fifo_tick, self.ctx, 0, 0, 0.0, 0.0, 0.0)
        self._kernel = kern

    # -- the draws a call stops for ------------------------------------------------
    def _start(self, i: int, now: float) -> None:
        """Server ``i``'s background starts now: in the stationary M/M/1 state when stable
        (:func:`~emcsim.network.workload.stationary_work`, as the reference does)."""
        self.started[i] = 1
        self.t[i] = now
        if self.lam == 0.0:
            return
        rng = self.rngs[i] = self.load_rng(i)
        self.v[i] = stationary_work(rng, self.lam, self.mu, self.start)
        self.na[i] = self.t[i] + float(rng.exponential(1.0 / self.lam))
        self._new_block(i)

    def _new_block(self, i: int) -> None:
        self.load[i] = self.rngs[i].standard_exponential(BLOCK)
        self.lpos[i] = 0

    def _supply(self, s: int, need: int, now: float) -> None:
        i = int(self.srv[s])
        if need == _NEED_SERVICE:
            self.svc[i] = self.service(i)
            self.spos[i] = 0
        elif need == _NEED_START:
            self._start(i, now)
        elif need == _NEED_BLOCK:
            self._new_block(i)
        else:  # the sojourn log: twice the room
            m = self.soj.shape[0]
            self.soj = np.concatenate([self.soj, np.empty(m)])
            self.soj_srv = np.concatenate([self.soj_srv, np.empty(m, dtype=np.int64)])
            self._build()

    # -- requests ---------------------------------------------------------------------
    def enter(self, servers: list[int] | np.ndarray, now: float, t_send: float,
              limit: float) -> int:
        """Requests reach ``servers`` now (in this order); the codes and ends are in
        ``code[:k]``, ``tend[:k]``. Returns how many end before ``limit``."""
        k = len(servers)
        self.srv[:k] = servers
        if self.ctx is None:
            self._build()
        r = self._kernel(self.ctx, 0, k, now, t_send, limit)
        return r if r >= 0 else self.resume(r, k, now, t_send, limit)

    def arrays(self):
        """The bank's arrays for its kernel :func:`fifo_tick` (built at the first call)."""
        if self.ctx is None:
            self._build()
        return self.ctx

    def resume(self, r: int, k: int, now: float, t_send: float, limit: float) -> int:
        """:meth:`enter` of ``srv[:k]`` after a :func:`fifo_tick` call returned ``r``:
        the draws it stops for, until it is done; returns how many end before
        ``limit``."""
        while r < 0:
            s, need = divmod(-1 - r, 4)
            self._supply(s, need, now)
            r = self._kernel(self.ctx, s, k, now, t_send, limit)
        return r

    def sojourns(self, i: int) -> list[float]:
        """Sojourns (s) of server ``i``'s M/M/1 requests, in arrival order."""
        n = int(self.nsoj[0])
        return self.soj[:n][self.soj_srv[:n] == i].tolist()


class FifoServerView:
    """Server ``i`` of a :class:`FifoBank`, with the attributes of
    :class:`~emcsim.network.workload.FifoWorkloadServer` that are read after an episode."""

    def __init__(self, bank: FifoBank, i: int) -> None:
        self.bank, self.i = bank, i

    @property
    def v(self) -> float:
        """Unfinished work (s) at the server's last request."""
        return float(self.bank.v[self.i])

    @property
    def agent_served(self) -> int:
        """Agent requests entered (any kind)."""
        return int(self.bank.served[self.i])

    @property
    def agent_zero(self) -> int:
        """Anytime requests that received no processor time."""
        return int(self.bank.zero[self.i])

    @property
    def agent_sojourns(self) -> list[float]:
        """Sojourn (wait plus service, s) of every customer and virtual request."""
        return self.bank.sojourns(self.i)
