"""The E-MPC agent's numba kernels, on its arrays behind one structure reference
(:class:`~emcsim.sim.agent_arrays.AgentArrays`).

An agent tick (:mod:`emcsim.sim.empc`) keeps its per-server bookkeeping in arrays, so that
each of its four events costs one kernel call and a few lines of Python:

- :func:`uplinks`: the tick's requests, their uplink latencies drawn from every server's
  :class:`~emcsim.network.links.LinkRows` and counted per server;
- :func:`arrive_exclusive`: on arrival, the computations of servers with no competing
  work (:func:`~emcsim.network.fleet.enter_exclusive`); FIFO servers use
  :class:`~emcsim.network.fifo_bank.FifoBank`;
- :func:`serve_batch` (one arrival's computations) or :func:`serve`, :func:`take_samples`,
  :func:`serve_samples` and :func:`downlinks`: at the send time, the servers' samples
  (uniform, or from the observation history), their evaluation at the broadcast pose, and
  the downlink latencies of the replies;
- :func:`decide`: at the deadline, the replies that arrived in time in arrival order
  (ties keep the earlier), the decision's step and the next tick's local plan.

The tick's replies are a table of rows ``0 .. nr - 1`` (reset each tick): the server
``srv``, its samples ``cnt``, its best primitive ``out_j``, cost ``out_cost`` and whether
all its samples collide ``out_allc``; the rows that arrived in time are ``order[:na]``, in
arrival order. A tick requests each server once, so ``N`` rows suffice.

:func:`~emcsim.sim.agent_entries.kernels_for` resolves them once per argument types to
their compiled entry points (:class:`~emcsim.sim.agent_entries.AgentKernels`);
:func:`~emcsim.sim.agent_arrays.agent_arrays` with
:func:`~emcsim.sim.agent_arrays.prior_fields` builds an agent's arrays.

A kernel that needs a block of random values first returns which row to refill, having
changed nothing but what calling it again repeats the same way; the caller refills and
calls again (the values are those of drawing one block after the other).
"""

from __future__ import annotations

import numpy as np

from emcsim._jit import nb
from emcsim.control.mpc import (
    REASON_RUNNING,
    EngineArrays,
    Scratch,
    plan_at,
    plan_servers,
    step_and_plan,
)
from emcsim.control.priors import prior_indices
from emcsim.control.sampling import uniform_index
from emcsim.network.fifo_bank import fifo_tick
from emcsim.network.fleet import enter_exclusive
from emcsim.network.radio import covering_into
from emcsim.sim.list_path import EARLY

__all__ = ["arrive_exclusive", "arrive_groups", "arrive_serve", "decide", "decide_serve",
           "decide_up", "enter_bank", "enter_serve", "downlinks", "first_plan", "serve",
           "serve_batch", "serve_samples", "take_samples", "uplinks"]


#: ``stats``' and ``acc``'s entries: what the decisions count and sum over the episode, and
#: the agent's own plan for the coming decision (:func:`first_plan`, :func:`decide`)
EDGE_SAMPLES, PLAN_J, PLAN_BLIND, BLIND_TICKS, WITH_REPLY, REPLIES, REGIONS = 0, 1, 2, 3, 4, 5, 6
PLAN_COST, COST_TO_GO, MIN_CLEAR = 0, 1, 2
N_STATS, N_ACC = REGIONS + 3, 3


@nb.njit(cache=True)
def first_plan(ctx, x: float, y: float, theta: float) -> bool:
    """:func:`~emcsim.control.mpc.plan_at` of tick 0 (its segment into ``segs[0]``), the
    agent's plan kept in ``stats``, ``acc``; returns its weight choice ``near``."""
    j, cost, blind, near = plan_at(ctx.a, x, y, theta, ctx.local[0], ctx.segs[0], ctx.sc)
    ctx.stats[PLAN_J] = j
    ctx.stats[PLAN_BLIND] = blind
    ctx.acc[PLAN_COST] = cost
    return near


@nb.njit(cache=True)
def decide(ctx, x: float, y: float, theta: float, near: bool, t_next: int, na: int):
    """The decision of the tick before ``t_next`` at ``(x, y, theta)``.

    The agent's own plan (``stats[PLAN_J]``, cost ``acc[PLAN_COST]``, all its samples
    colliding ``stats[PLAN_BLIND]``) against the replies ``order[:na]`` in arrival order: a
    reply replaces the best only when cheaper; the decision is blind only when every
    candidate collides. Counts the replies per server and their samples. Then
    :func:`~emcsim.control.mpc.step_and_plan`: the step, and tick ``t_next``'s local plan
    (none past the last tick), its segment into ``segs[t_next % 2]``, kept as the next
    decision's own plan. The episode's sums and counts (cost to go, least clearance, blind
    ticks, ticks with a reply, replies, ticks by region) are kept in ``stats``, ``acc``.

    Returns
    -------
    j : int
        The decision.
    x, y, theta, step_cost : float
        As :func:`~emcsim.control.mpc.step_and_plan`.
    reason : int
        As :func:`~emcsim.control.mpc.step_and_plan`.
    near : bool
        The next tick's weight choice.
    """
    order, srv, cnt, rep = ctx.order, ctx.srv, ctx.cnt, ctx.rep
    out_j, out_cost, out_allc = ctx.out_j, ctx.out_cost, ctx.out_allc
    stats, acc = ctx.stats, ctx.acc
    j = stats[PLAN_J]
    blind = stats[PLAN_BLIND] != 0
    cost = acc[PLAN_COST]
    edge = 0
    for q in range(na):
        s = order[q]
        rep[srv[s]] += 1
        edge += cnt[s]
        blind = blind and out_allc[s]
        if out_cost[s] < cost:
            j, cost = out_j[s], out_cost[s]
    stats[EDGE_SAMPLES] += edge
    if na:
        stats[WITH_REPLY] += 1
        stats[REPLIES] += na
    local = ctx.local
    idx = local[t_next] if t_next < local.shape[0] else local[0, :0]
    nx, ny, nth, c, clear, reason, region, j2, c2, b2, near2 = step_and_plan(
        ctx.a, x, y, theta, j, blind, near, idx, ctx.segs[t_next & 1], ctx.sc)
    stats[REGIONS + region] += 1
    stats[BLIND_TICKS] += blind
    acc[COST_TO_GO] += c
    if clear < acc[MIN_CLEAR]:
        acc[MIN_CLEAR] = clear
    stats[PLAN_J] = j2
    stats[PLAN_BLIND] = b2
    acc[PLAN_COST] = c2
    return j, nx, ny, nth, c, reason, near2


@nb.njit(cache=True)
def _cell_key(ctx, x: float, y: float) -> int:
    """The key of the coverage cell of ``(x, y)`` (:meth:`~emcsim.network.fleet.Fleet.reach`'s
    arithmetic), or -1 without a table."""
    r = ctx.cell_r
    if r <= 0:
        return 0 if r < 0 else -1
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
    return iy * r + ix


@nb.njit(cache=True)
def _find_cell(ctx, key: int) -> int:
    """The servers of cell ``key`` (:func:`~emcsim.network.radio.coverage_cell`, what
    :meth:`~emcsim.network.fleet.Fleet.reach` asks the coverage) appended to the table;
    their first row, or -1 (nothing appended) when the table has no room."""
    r = ctx.cell_r
    hit = ctx.cell_hit
    n = covering_into(ctx.cov_srv, ctx.cov_boxes, ctx.cov_near, ctx.cov_near_start,
                      ctx.cov_range, r, key % r, key // r, ctx.cov_edges, ctx.cov_offsets,
                      ctx.cov_pbox, ctx.cov_pnear, ctx.cov_pnear_start, hit)
    lo = ctx.cell_fill[0]
    table = ctx.cell_srv
    if lo + n > table.shape[0]:
        return -1
    for s in range(n):
        table[lo + s] = hit[s]
    ctx.cell_n[key] = n
    ctx.cell_at[key] = lo
    ctx.cell_fill[0] = lo + n
    return lo


@nb.njit(cache=True)
def decide_up(ctx, x: float, y: float, theta: float, near: bool, t_next: int, na: int,
              t0: float, t_send: float):
    """:func:`decide`, then, when the car goes on to tick ``t_next`` (leaving at ``t0``,
    sending at ``t_send``) and the servers of its new cell are in the fleet's table,
    :func:`uplinks` to them: the next tick's requests leave in the same call.

    Returns
    -------
    decide's seven values, then
    key : int
        The new cell's key (:attr:`~emcsim.network.fleet.Fleet.cells`), or -1: nothing was
        drawn (the car stops, or the cell is not in the table); then ``code, up`` of
        :func:`uplinks` (``code`` -1 also with ``key`` -1).
    """
    j, nx, ny, nth, c, reason, near2 = decide(ctx, x, y, theta, near, t_next, na)
    key = -1
    code = -1
    up = 0.0
    if reason == REASON_RUNNING and t_next < ctx.local.shape[0]:
        key = _cell_key(ctx, nx, ny)
        if key >= 0:
            lo = ctx.cell_at[key]
            if lo < 0:  # not found yet: its servers found here
                lo = _find_cell(ctx, key)
            if lo < 0:  # the table is full
                key = -1
            elif ctx.cell_n[key] > 0:  # no requests from a cell no server covers
                code, up = uplinks(ctx, ctx.cell_srv[lo:lo + ctx.cell_n[key]], t0, t_send)
    return j, nx, ny, nth, c, reason, near2, key, code, up


@nb.njit(cache=True)
def decide_serve(ctx, x: float, y: float, theta: float, near: bool, t_next: int, na: int,
                 t0: float, t_send: float):
    """:func:`decide_up` for a lone agent's exclusive servers, then, when the next tick's
    requests were drawn, their arrival: all together at ``t0 + up`` (the instant SimPy
    gives their event; ``code`` -1) as :func:`arrive_serve` at the new pose, or at their
    own instants (``code`` -2) as :func:`arrive_groups`. Nothing else reaches those
    servers or draws from their rows before then, and an exclusive server's computation
    depends only on its arrival and send times, so the values are those of the calls on
    arrival (:meth:`~emcsim.sim.agent.AgentProcess._arrive_served`).

    Returns
    -------
    decide_up's ten values, then :func:`arrive_serve`'s or :func:`arrive_groups`' six
    (``early`` -1: not served, the rest ``-3, 0, 0.0, 0, 0``).
    """
    j, nx, ny, nth, c, reason, near2, key, code, up = decide_up(ctx, x, y, theta, near,
                                                                t_next, na, t0, t_send)
    if key >= 0 and code < 0 and ctx.cell_n[key] > 0:
        lo = ctx.cell_at[key]
        srv = ctx.cell_srv[lo:lo + ctx.cell_n[key]]
        if code == -1:
            early, st, m, down, qw, nw = arrive_serve(ctx, srv, t0 + up, t_send,
                                                      t_send - EARLY, nx, ny, nth, near2,
                                                      t_next & 1)
        else:
            early, st, m, down, qw, nw = arrive_groups(ctx, srv, t0, t_send, t_send - EARLY,
                                                       nx, ny, nth, near2, t_next & 1)
        return j, nx, ny, nth, c, reason, near2, key, code, up, early, st, m, down, qw, nw
    return j, nx, ny, nth, c, reason, near2, key, code, up, -1, -3, 0, 0.0, 0, 0


@nb.njit(cache=True)
def decide_enter(ctx, bank, x: float, y: float, theta: float, near: bool, t_next: int,
                 na: int, t0: float, t_send: float):
    """:func:`decide_serve` for a lone agent's FIFO servers (the bank's arrays ``bank``):
    :func:`decide_up`, then, when the next tick's requests were drawn and arrive together
    (``code`` -1), their arrival at ``t0 + up`` as :func:`enter_serve` at the new pose.
    Nothing else enters the bank or draws from the agent's rows before then (one agent),
    and the bank's state advances only when a request enters it (the workload recursion
    of :func:`~emcsim.network.fifo_bank.fifo_tick`, its background arrivals drawn up to the
    entry's instant), so the values are those of the call on arrival; a draw the bank
    stops for (``r`` below 0) is made then, at that instant
    (:meth:`~emcsim.network.fifo_bank.FifoBank.resume`).

    Returns
    -------
    decide_up's ten values, then ``entered`` (the requests entered the bank) and
    :func:`enter_serve`'s six (``0, -3, 0, 0.0, 0, 0`` when not entered).
    """
    j, nx, ny, nth, c, reason, near2, key, code, up = decide_up(ctx, x, y, theta, near,
                                                                t_next, na, t0, t_send)
    if key >= 0 and code == -1 and ctx.cell_n[key] > 0:
        lo = ctx.cell_at[key]
        srv = ctx.cell_srv[lo:lo + ctx.cell_n[key]]
        r, st, m, down, qw, nw = enter_serve(ctx, bank, srv, t0 + up, t_send,
                                             t_send - EARLY, nx, ny, nth, near2, t_next & 1)
        return j, nx, ny, nth, c, reason, near2, key, code, up, True, r, st, m, down, qw, nw
    return j, nx, ny, nth, c, reason, near2, key, code, up, False, 0, -3, 0, 0.0, 0, 0


@nb.njit(cache=True)
def arrive_groups(ctx, srv: np.ndarray, t0: float, t_send: float, limit: float, x: float,
                  y: float, theta: float, near: bool, slot: int
                  ) -> tuple[int, int, int, float, int, int]:
    """A lone agent's requests to exclusive servers ``srv`` that left at ``t0`` with
    uplink latencies ``lat[:k]`` that differ (:func:`uplinks`' -2): each that is neither
    lost nor late enters its server at its own arrival ``t0 + lat[s]``; when none ends
    before ``limit``, their replies are the tick's rows, in the order in which the list
    path's computations end at the send time (latency ascending, the servers' order
    among equal ones: :meth:`~emcsim.sim.list_path.ListPath._computed_all` of each
    arrival, in the order of the arrivals), served as :func:`serve_batch` serves one
    arrival's.

    Returns ``0`` and :func:`serve_batch`'s five values, or, when some computation ends
    before ``limit`` (the list path's case), ``-1, -3, 0, 0.0, 0, 0`` (nothing drawn).
    """
    lat, a_srv, a_code, a_tend = ctx.lat, ctx.a_srv, ctx.a_code, ctx.a_tend
    m = 0
    for s in range(srv.shape[0]):  # the pending requests' positions by latency (stable)
        up = lat[s]
        if up == np.inf or t0 + up >= t_send:
            continue
        q = m
        while q > 0 and lat[a_code[q - 1]] > up:
            a_code[q] = a_code[q - 1]
            q -= 1
        a_code[q] = s
        m += 1
    for q in range(m):
        s = a_code[q]
        a_srv[q] = srv[s]
        if enter_exclusive(ctx.caps, ctx.needs, a_srv[q:q + 1], t0 + lat[s], t_send,
                           ctx.period, ctx.budget, limit, a_code[q:q + 1], a_tend[q:q + 1]):
            return -1, -3, 0, 0.0, 0, 0
    st, m2, down, qw, nw = serve_batch(ctx, x, y, theta, near, slot, m)
    return 0, st, m2, down, qw, nw


@nb.njit(cache=True)
def uplinks(ctx, srv: np.ndarray, t0: float, t_send: float) -> tuple[int, float]:
    """The tick's requests to ``srv`` (non-empty) leave at ``t0``: each server's next uplink
    latency into ``lat[:k]``, and its request counted.

    Returns ``(-1, up)`` when every latency is ``up`` and ``t0 + up < t_send`` (one arrival
    event for all), ``(-2, 0)`` otherwise, or, having drawn nothing, ``(s, 0)`` when the
    row of ``srv[s]`` must be refilled first.
    """
    k = srv.shape[0]
    buf, pos, end = ctx.ubuf, ctx.upos, ctx.uend
    for s in range(k):
        if pos[srv[s]] >= end[srv[s]]:
            return s, 0.0
    lat, req = ctx.lat, ctx.req
    up = buf[srv[0], pos[srv[0]]]
    same = True
    for s in range(k):
        i = srv[s]
        v = buf[i, pos[i]]
        pos[i] += 1
        req[i] += 1
        lat[s] = v
        if v != up:
            same = False
    if same and t0 + up < t_send:
        return -1, up
    return -2, 0.0


@nb.njit(cache=True)
def arrive_exclusive(ctx, srv: np.ndarray, now: float, t_send: float, limit: float) -> int:
    """:func:`~emcsim.network.fleet.enter_exclusive` of ``srv`` into ``a_srv``, ``a_code``,
    ``a_tend``; returns how many end before ``limit``."""
    k = srv.shape[0]
    a_srv = ctx.a_srv
    for s in range(k):  # element by element: a slice assignment compiles numba's shape
        a_srv[s] = srv[s]  # check and its formatted message (about a CPU second, cold)
    return enter_exclusive(ctx.caps, ctx.needs, srv, now, t_send, ctx.period, ctx.budget,
                           limit, ctx.a_code, ctx.a_tend)


@nb.njit(cache=True)
def arrive_serve(ctx, srv: np.ndarray, now: float, t_send: float, limit: float, x: float,
                 y: float, theta: float, near: bool, slot: int
                 ) -> tuple[int, int, int, float, int, int]:
    """:func:`arrive_exclusive`, then, when every computation ends at the send time,
    :func:`serve_batch` at once (a lone agent's exclusive servers: nothing else reaches
    them before the send time, :meth:`~emcsim.sim.agent.AgentProcess._serve_ahead`).

    Returns ``early`` (computations ending before ``limit``; when not 0 nothing was served
    and the rest is ``-3, 0, 0.0, 0, 0``), then :func:`serve_batch`'s five values.
    """
    early = arrive_exclusive(ctx, srv, now, t_send, limit)
    if early:
        return early, -3, 0, 0.0, 0, 0
    st, m, down, qw, nw = serve_batch(ctx, x, y, theta, near, slot, srv.shape[0])
    return 0, st, m, down, qw, nw


@nb.njit(cache=True)
def enter_bank(ctx, bank, srv: np.ndarray, now: float, t_send: float, limit: float) -> int:
    """The requests to ``srv`` enter the FIFO servers' bank
    (:func:`~emcsim.network.fifo_bank.fifo_tick` of its arrays ``bank``, what
    :meth:`~emcsim.network.fifo_bank.FifoBank.enter` calls); when every computation ends at
    the send time their servers and codes are also copied into ``a_srv``, ``a_code``.

    Returns ``fifo_tick``'s result: the computations that end before ``limit``, or (below
    0) the draw needed first (:meth:`~emcsim.network.fifo_bank.FifoBank.resume`).
    """
    k = srv.shape[0]
    bsrv = bank.srv
    for s in range(k):  # element by element (arrive_exclusive)
        bsrv[s] = srv[s]
    r = fifo_tick(bank, 0, k, now, t_send, limit)
    if r == 0:
        a_srv, a_code, code = ctx.a_srv, ctx.a_code, bank.code
        for s in range(k):
            a_srv[s] = srv[s]
            a_code[s] = code[s]
    return r


@nb.njit(cache=True)
def enter_serve(ctx, bank, srv: np.ndarray, now: float, t_send: float, limit: float,
                x: float, y: float, theta: float, near: bool, slot: int
                ) -> tuple[int, int, int, float, int, int]:
    """:func:`arrive_serve` for FIFO servers: :func:`enter_bank` and, when every
    computation ends at the send time, :func:`serve_batch` at once.

    Returns :func:`enter_bank`'s result (when not 0 nothing was served, and the rest is
    ``-3, 0, 0.0, 0, 0``), then :func:`serve_batch`'s five values.
    """
    r = enter_bank(ctx, bank, srv, now, t_send, limit)
    if r != 0:
        return r, -3, 0, 0.0, 0, 0
    st, m, down, qw, nw = serve_batch(ctx, x, y, theta, near, slot, srv.shape[0])
    return 0, st, m, down, qw, nw


@nb.njit(cache=True)
def _downlinks_at(ctx, o: int, k: int) -> tuple[int, float]:
    """:func:`downlinks` after the rows were checked."""
    srv, dlat, order = ctx.srv, ctx.dlat, ctx.order
    buf, pos = ctx.dbuf, ctx.dpos
    down = buf[srv[o], pos[srv[o]]]
    same = True
    for s in range(o, o + k):
        i = srv[s]
        v = buf[i, pos[i]]
        pos[i] += 1
        dlat[s] = v
        order[s] = s  # the arrival order if these rows arrive next, in row order
        if v != down:
            same = False
    if same and 0.0 < down < np.inf:
        return -1, down
    return -2, 0.0


@nb.njit(cache=True)
def _downlink_row(ctx, o: int, k: int) -> int:
    """The first ``s`` whose server ``srv[o + s]`` has no downlink value left, or -1."""
    srv, dpos, dend = ctx.srv, ctx.dpos, ctx.dend  # read once (plan_servers)
    for s in range(k):
        i = srv[o + s]
        if dpos[i] >= dend[i]:
            return s
    return -1


@nb.njit(cache=True)
def downlinks(ctx, o: int, k: int) -> tuple[int, float]:
    """The downlink latencies of reply rows ``o .. o + k - 1`` (``k >= 1``) into ``dlat``.

    Returns ``(-1, down)`` when all are ``down``, finite and positive (one delivery event),
    ``(-2, 0)`` otherwise, or, having drawn nothing, ``(s, 0)`` when the row of server
    ``srv[o + s]`` must be refilled first. Sets ``order[r] = r`` for these rows: rows that
    arrive next, in row order, need no other write (``order[:na]`` holds the rows that
    arrived, and ``na`` is at most ``o``).
    """
    s = _downlink_row(ctx, o, k)
    if s >= 0:
        return s, 0.0
    return _downlinks_at(ctx, o, k)


@nb.njit(cache=True)
def serve_batch(ctx, x: float, y: float, theta: float, near: bool, slot: int,
                k: int) -> tuple[int, int, float, int, int]:
    """At the send time, the ``k`` computations of one arrival (``a_srv``, ``a_code``)
    reply together, as the tick's first rows, with samples from their rows
    (:func:`take_samples`).

    Misses (``a_code <= 0``) are dropped and counted; the ``m`` others are compacted to the
    front of ``a_srv``, ``a_code`` (calling again with ``k = m`` repeats nothing). Then
    their samples from the sample rows, their evaluation at the broadcast pose (segment
    ``segs[slot]``) into rows ``0 .. m - 1``, and their downlink latencies
    (:func:`downlinks`).

    Returns
    -------
    status : int
        -1 or -2 as :func:`downlinks`; or, having sampled nothing, ``s < m`` when the
        sample row of server ``a_srv[s]`` must be refilled, ``m + s`` when its downlink
        row must.
    m : int
        Replies (0: every computation missed; nothing else was done).
    down : float
        Their common downlink latency (status -1).
    queue_wait, no_window : int
        The misses dropped by this call.
    """
    a_srv, a_code = ctx.a_srv, ctx.a_code
    zero = k - k  # not 0: numba compiles a specialisation of a callee for a literal argument
    m = zero      # (and for the first type inference gives a counter that starts at 0)
    qw = 0
    nw = 0
    for s in range(k):
        c = a_code[s]
        if c > 0:
            a_srv[m] = a_srv[s]
            a_code[m] = c
            m += 1
        elif c < 0:
            qw += 1
        else:
            nw += 1
    if m == 0:
        return -1, 0, 0.0, qw, nw
    srv, cnt = ctx.srv, ctx.cnt
    for s in range(m):  # element by element (arrive_exclusive)
        srv[s] = a_srv[s]
        cnt[s] = a_code[s]
    s = _downlink_row(ctx, zero, m)  # before the samples: taking them cannot be undone
    if s >= 0:
        return m + s, m, 0.0, qw, nw
    s = take_samples(ctx, x, y, zero, m)
    if s >= 0:
        return s, m, 0.0, qw, nw
    plan_servers(ctx.a, x, y, theta, near, ctx.segs[slot], ctx.idx, ctx.offs[:m + 1],
                 ctx.out_j, ctx.out_cost, ctx.out_allc, ctx.ssc)
    status, down = _downlinks_at(ctx, zero, m)
    return status, m, down, qw, nw


@nb.njit(cache=True)
def take_samples(ctx, x: float, y: float, o: int, k: int) -> int:
    """The samples of reply rows ``o .. o + k - 1`` into ``idx[offs[s]:offs[s + 1]]``
    (``offs[0] = 0``): server ``srv[o + s]``'s next ``cnt[o + s]`` uniforms from its sample
    row (:class:`~emcsim.network.fleet.SampleRows`), mapped to ``floor(u K)``, or under the
    history prior to :func:`~emcsim.control.priors.prior_indices` at the anchor of the
    broadcast position ``(x, y)`` (what :meth:`~emcsim.network.fleet.Fleet.server_samples`
    maps).

    Returns -1, or (having taken nothing) the first ``s`` whose row holds too few values:
    the caller refills it (:meth:`~emcsim.network.fleet.SampleRows.refill`) and calls
    again.
    """
    buf, pos, end, srv, cnt = ctx.buf, ctx.pos, ctx.end, ctx.srv, ctx.cnt
    idx, offs = ctx.idx, ctx.offs
    for s in range(k):
        if pos[srv[o + s]] + cnt[o + s] > end[srv[o + s]]:
            return s
    q = 0
    offs[0] = 0
    for s in range(k):
        i = srv[o + s]
        n = cnt[o + s]
        p = pos[i]
        if ctx.prior:
            prior_indices(buf[i, p:p + n], x, y, ctx.pkeys, ctx.poffs, ctx.pidx, ctx.pcum,
                          ctx.pbeta, ctx.pdec, ctx.K, idx[q:q + n])
        else:  # uniform_into on the row in place (a view takes and gives back a reference)
            big_k = ctx.K
            for r in range(n):
                idx[q + r] = uniform_index(buf[i, p + r], big_k)
        pos[i] = p + n
        q += n
        offs[s + 1] = q
    return -1


@nb.njit(cache=True)
def _plan_servers_once(a: EngineArrays, x: float, y: float, theta: float, near: bool,
                       seg: np.ndarray, idx: np.ndarray, offsets: np.ndarray,
                       out_j: np.ndarray, out_cost: np.ndarray, out_allc: np.ndarray,
                       sc: Scratch) -> None:
    """:func:`~emcsim.control.mpc.plan_servers` compiled once for the kernels that call it
    off the usual path (:func:`serve`, :func:`serve_samples`): it is inlined where it is
    hot (:func:`serve_batch`), and a copy inlined in each caller costs compile time."""
    plan_servers(a, x, y, theta, near, seg, idx, offsets, out_j, out_cost, out_allc, sc)


@nb.njit(cache=True)
def serve(ctx, x: float, y: float, theta: float, near: bool, slot: int, o: int,
          k: int) -> int:
    """:func:`take_samples` and :func:`~emcsim.control.mpc.plan_servers` for reply rows
    ``o .. o + k - 1`` (their servers and sample counts set) at the pose of the tick whose
    segment is ``segs[slot]``; returns as :func:`take_samples` (-1: done)."""
    s = take_samples(ctx, x, y, o, k)
    if s >= 0:
        return s
    _plan_servers_once(ctx.a, x, y, theta, near, ctx.segs[slot], ctx.idx,
                       ctx.offs[:k + 1], ctx.out_j[o:], ctx.out_cost[o:], ctx.out_allc[o:],
                       ctx.ssc)
    return -1


@nb.njit(cache=True)
def serve_samples(ctx, x: float, y: float, theta: float, near: bool, slot: int, o: int,
                  k: int) -> None:
    """:func:`~emcsim.control.mpc.plan_servers` of reply rows ``o .. o + k - 1`` on the
    samples already in ``idx``, ``offs`` (a prior's), at the pose of the tick whose segment
    is ``segs[slot]``."""
    _plan_servers_once(ctx.a, x, y, theta, near, ctx.segs[slot], ctx.idx,
                       ctx.offs[:k + 1], ctx.out_j[o:], ctx.out_cost[o:], ctx.out_allc[o:],
                       ctx.ssc)
