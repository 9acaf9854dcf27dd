"""An E-MPC agent's arrays behind one numba structure reference (:class:`AgentArrays`).

Everything :mod:`emcsim.sim.agent_kernels`' kernels read or write: numba unboxes a call's
arguments one by one, and a structure reference is one pointer. :func:`agent_arrays` builds
one (in compiled, cached code), :func:`prior_fields` gives the history prior's fields.
"""

from __future__ import annotations

import numpy as np
from numba.core import types
from numba.experimental import structref

from emcsim._jit import nb
from emcsim.network.fleet import Fleet

__all__ = ["AgentArrays", "agent_arrays", "prior_fields"]


@structref.register
class AgentArraysType(types.StructRef):
    """numba type of :class:`AgentArrays`."""

    def preprocess_fields(self, fields):  # noqa: D102 - numba's hook
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


_FIELDS = ["a", "local", "segs", "sc", "ssc", "buf", "pos", "end", "srv", "cnt", "idx", "offs",
           "out_j", "out_cost", "out_allc", "K", "ubuf", "upos", "uend", "dbuf", "dpos",
           "dend", "lat", "dlat", "order", "req", "rep", "stats", "a_srv", "a_code",
           "a_tend", "acc", "caps", "needs", "period", "budget", "prior", "pkeys", "poffs", "pidx",
           "pcum", "pbeta", "pdec", "cell_r", "cell_at", "cell_n", "cell_srv", "cell_fill",
           "cell_hit", "cov_srv", "cov_boxes", "cov_near", "cov_near_start", "cov_range",
           "cov_edges", "cov_offsets", "cov_pbox", "cov_pnear", "cov_pnear_start"]


class AgentArrays(structref.StructRefProxy):
    """Everything the agent's kernels read or write, behind one reference.

    numba unboxes a call's arguments one by one: the 26 fields of
    :class:`~emcsim.control.mpc.EngineArrays` and the scratch arrays cost about a
    microsecond a call, a structure reference about a tenth of it. Fields:

    - the engine arrays ``a`` (an :class:`~emcsim.control.engine_ref.EngineRef`: one
      reference, not a tuple of 16 arrays), the agent's local samples ``local`` (T_max, c), the
      reference segments of two consecutive ticks ``segs`` (2, H, 2), the agent's and the
      servers' scratch ``sc`` and ``ssc``;
    - the fleet's sample rows ``buf``, ``pos``, ``end``
      (:class:`~emcsim.network.fleet.SampleRows`), its uplink and downlink rows ``ubuf``,
      ``upos``, ``uend``, ``dbuf``, ``dpos``, ``dend``
      (:class:`~emcsim.network.links.LinkRows`), and the library size ``K``;
    - the tick's reply table ``srv``, ``cnt``, ``out_j``, ``out_cost``, ``out_allc``, the
      replies' downlink latencies ``dlat`` and the arrival order ``order``; the samples of
      a send ``idx`` with ``offs``;
    - the tick's requests' uplink latencies ``lat``, and the computations entered at one
      arrival ``a_srv``, ``a_code``, ``a_tend``;
    - per server, the agent's requests ``req`` and replies in time ``rep``; the episode's
      counts ``stats`` (int64) and sums ``acc`` (float64), and its own plan for the coming
      decision in both (entries named in :mod:`emcsim.sim.agent_kernels`: ``EDGE_SAMPLES``,
      ``PLAN_J``, ...);
    - the exclusive servers' ``caps``, ``needs``, and ``period``, ``budget``;
    - the fleet's table of the coverage cells found so far ``cell_r``, ``cell_at``,
      ``cell_n``, ``cell_srv``, ``cell_fill`` (:meth:`~emcsim.network.fleet.Fleet._cell_table`),
      a cell's servers as a kernel finds them ``cell_hit`` (one per server),
      and what a kernel needs to find a cell itself, ``cov_*``
      (:meth:`~emcsim.network.radio.Coverage.kernel_fields`);
    - ``prior``: the servers sample from an observation history
      (:class:`~emcsim.control.priors.PriorSampler`'s arrays ``pkeys``, ``poffs``,
      ``pidx``, ``pcum``, ``beta`` ``pbeta``, anchor ``decimals`` ``pdec``), else
      uniformly.

    Built by :func:`agent_arrays`.
    """


structref.define_proxy(AgentArrays, AgentArraysType, _FIELDS)


@nb.njit(cache=True)
def agent_arrays(a, local, segs, sc, ssc, buf, pos, end, srv, cnt, idx, offs, out_j,
                 out_cost, out_allc, K, ubuf, upos, uend, dbuf, dpos, dend, lat, dlat,  # noqa: N803
                 order, req, rep, stats, a_srv, a_code, a_tend, acc, caps, needs, period,
                 budget, prior, pkeys, poffs, pidx, pcum, pbeta, pdec, cell_r, cell_at,
                 cell_n, cell_srv, cell_fill, cell_hit, cov_srv, cov_boxes, cov_near,
                 cov_near_start,
                 cov_range, cov_edges, cov_offsets, cov_pbox, cov_pnear, cov_pnear_start):
    """An :class:`AgentArrays` of these arrays (constructed in compiled, cached code)."""
    return AgentArrays(a, local, segs, sc, ssc, buf, pos, end, srv, cnt, idx, offs, out_j,
                       out_cost, out_allc, K, ubuf, upos, uend, dbuf, dpos, dend, lat, dlat,
                       order, req, rep, stats, a_srv, a_code, a_tend, acc, caps, needs,
                       period, budget, prior, pkeys, poffs, pidx, pcum, pbeta, pdec, cell_r,
                       cell_at, cell_n, cell_srv, cell_fill, cell_hit, cov_srv, cov_boxes,
                       cov_near,
                       cov_near_start, cov_range, cov_edges, cov_offsets, cov_pbox, cov_pnear,
                       cov_pnear_start)


def prior_fields(fleet: Fleet) -> tuple:
    """The history prior's fields of :class:`AgentArrays` for ``fleet``: ``prior``,
    ``pkeys``, ``poffs``, ``pidx``, ``pcum``, ``pbeta``, ``pdec`` (arrays of the same
    types, unused, without one)."""
    p = fleet.prior
    if p is None or fleet.plain:
        e = np.zeros(1, dtype=np.int64)
        return False, e, e, e, np.zeros(1), 0.0, 0
    i64 = np.int64
    return (True, np.ascontiguousarray(p.keys, dtype=i64),
            np.ascontiguousarray(p.offsets, dtype=i64), np.ascontiguousarray(p.idx, dtype=i64),
            np.ascontiguousarray(p.cum, dtype=np.float64), float(p.beta), int(p.decimals))
