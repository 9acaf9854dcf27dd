"""The best of a batch of sampled primitives, without the costs that cannot win.

The replan loop needs three things of a batch (paper II-A): the least-cost sample (the
first on ties), its cost and whether every sample collides (a blind spot). What
:func:`emcsim.control.cost.evaluate_primitives` and an argmin over its costs give;
:func:`best_primitive` gives the same three values, bit for bit, and skips every
evaluation that cannot change them. Two exact lower bounds of a sample's cost do it:

``low1``
    the cost with the Frechet distance replaced by ``sqrt(max(d_00, d_HH))``, the larger
    squared distance of the first and of the last coupled pair. Every coupling contains
    both pairs, and the dynamic program's result is the distance of one of its pairs,
    at least both of them (max and min select, they never round). Known after the
    per-pose pass; it saves the dynamic program, about 60 % of an evaluation.
``low2``
    ``low1`` without the clearance and collision terms (>= 0). It needs only the first
    and the last predicted pose, so it saves the per-pose pass too. Valid where no
    predicted pose can reach the destination (farther than ``reach + goal_tol``: a pose
    that reaches it stops the prediction there).

Rounding is monotone and a bound sums its terms in the cost's order with the same
operations, so a bound never exceeds the cost that ``evaluate_primitives`` computes. A
sample whose bound exceeds the best cost found so far, or equals it and comes later
(ties keep the earlier sample), cannot be the answer. Away from the destination the
samples are visited in order of ``low2`` (the smallest first), so the best is usually
found first and the rest are dismissed by their bound; once one sample does not collide
(the blind spot is decided) the visit stops at the first bound above the best cost. Near
the destination, or with a weight or an input that is not finite (where ties and NaN
would need the plain order), the samples are visited in order with ``low1`` only. The
tests compare every result with ``evaluate_primitives`` and an argmin.
"""

from __future__ import annotations

import math

import numpy as np

from emcsim._jit import NO_REFCOUNTS, nb
from emcsim.control.cost import primitive_poses, sdf_at
from emcsim.control.frechet import frechet_sq_of

__all__ = ["SCAN", "best_primitive", "best_primitives"]

#: Up to this many samples the next one to visit is found by a scan, beyond by one sort.
SCAN = 32

#: The merge sort of a large batch's visiting order starts from insertion-sorted runs of this
#: many samples.
_RUN = 8


@nb.njit(cache=True, inline="always")
def best_primitive(x: float, y: float, theta: float, idx: np.ndarray, lo: int, hi: int,
                   bx: np.ndarray, by: np.ndarray, steer: np.ndarray, seg: np.ndarray,
                   gx: float, gy: float, w: np.ndarray, sdf: np.ndarray, res: int,
                   d_safe: float, r_check: float, goal_tol: float, extra: float,
                   reach: float, traj: np.ndarray, row: np.ndarray, low: np.ndarray,
                   rank: np.ndarray) -> tuple[int, float, bool]:
    """The least-cost sample of ``idx[lo:hi]`` (first on ties), its cost, and whether all
    of them collide: the argmin of :func:`~emcsim.control.cost.evaluate_primitives` over
    ``lo:hi``, bit for bit.

    Parameters are those of ``evaluate_primitives`` (``lo:hi`` non-empty), and
    ``reach``, the largest distance of a library pose from its start pose; ``traj``
    (H, 2), ``row`` (H,), ``low`` (>= ``3 (hi - lo)``) and ``rank`` (int64, >= ``2 (hi -
    lo)``) are scratch.
    """
    if _visit_by_bound(x, y, theta, gx, gy, w, d_safe, goal_tol, extra, reach):
        return _by_bound(x, y, theta, idx, lo, hi, bx, by, steer, seg, gx, gy, w, sdf, res,
                         d_safe, r_check, goal_tol, extra, traj, row, low, rank)
    return _in_order(x, y, theta, idx, lo, hi, bx, by, steer, seg, gx, gy, w, sdf, res,
                     d_safe, r_check, goal_tol, extra, traj, row)


@nb.njit(cache=True, inline="always")
def _visit_by_bound(x: float, y: float, theta: float, gx: float, gy: float, w: np.ndarray,
                    d_safe: float, goal_tol: float, extra: float, reach: float) -> bool:
    """Whether a pose's samples are visited in order of ``low2`` (:func:`_by_bound_body`):
    finite inputs and weights >= 0, and no pose can reach the destination; else in order
    (:func:`_in_order`)."""
    finite = (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)
              and math.isfinite(extra) and d_safe > 0.0 and math.isfinite(d_safe))
    for i in range(w.shape[0]):
        finite = finite and math.isfinite(w[i]) and w[i] >= 0.0
    far = math.sqrt((x - gx) ** 2 + (y - gy) ** 2) > reach + goal_tol + 1e-9
    return finite and far


@nb.njit(cache=True, **NO_REFCOUNTS)
def _stable_order(key: np.ndarray, n: int, rank: np.ndarray, keys: np.ndarray) -> int:
    """The indices ``0 .. n - 1`` in order of ``key[:n]`` (finite), ties in index order:
    ``np.argsort(key[:n], kind="stable")``, into ``rank[o:o + n]``; returns ``o`` (0 or
    ``n``; ``rank`` and ``keys`` hold ``2 n`` values). A merge sort (insertion-sorted runs
    of :data:`_RUN`, then merged with their keys beside them) written out because numba's
    own ``argsort`` compiles its generic implementation into every kernel that reaches it
    (about 0.6 CPU s of a cold first episode), and into the caller's scratch because the
    kernels that call it count no references (:func:`best_primitives`); tested against
    NumPy's."""
    order = rank[:n]
    tmp = rank[n:2 * n]
    ktmp = keys[n:2 * n]
    keys = keys[:n]
    for lo in range(0, n, _RUN):  # insertion sort of each run: stable (strictly greater moves)
        hi = min(lo + _RUN, n)
        for i in range(lo, hi):
            v = key[i]
            q = i
            while q > lo and keys[q - 1] > v:
                keys[q] = keys[q - 1]
                order[q] = order[q - 1]
                q -= 1
            keys[q] = v
            order[q] = i
    width = _RUN
    at = 0  # order is rank[at:at + n]
    while width < n:
        for lo in range(0, n, 2 * width):
            mid = min(lo + width, n)
            hi = min(lo + 2 * width, n)
            a, b, o = lo, mid, lo
            while a < mid and b < hi:
                if keys[b] < keys[a]:  # strictly less: the left run first on ties
                    ktmp[o] = keys[b]
                    tmp[o] = order[b]
                    b += 1
                else:
                    ktmp[o] = keys[a]
                    tmp[o] = order[a]
                    a += 1
                o += 1
            while a < mid:
                ktmp[o] = keys[a]
                tmp[o] = order[a]
                a += 1
                o += 1
            while b < hi:
                ktmp[o] = keys[b]
                tmp[o] = order[b]
                b += 1
                o += 1
        order, tmp = tmp, order
        keys, ktmp = ktmp, keys
        at = n - at
        width *= 2
    return at


@nb.njit(cache=True)
def _ends(p0x: float, p0y: float, pnx: float, pny: float, seg: np.ndarray) -> float:
    """``max(d_00, d_HH)``: the first and last coupled pairs' squared distances, by the
    dynamic program's own arithmetic (:func:`~emcsim.control.frechet.frechet_sq`)."""
    m = seg.shape[0]
    dx = p0x - seg[0, 0]
    dy = p0y - seg[0, 1]
    d00 = dx * dx + dy * dy
    dx = pnx - seg[m - 1, 0]
    dy = pny - seg[m - 1, 1]
    return max(d00, dx * dx + dy * dy)


@nb.njit(cache=True, **NO_REFCOUNTS)
def _in_order(x: float, y: float, theta: float, idx: np.ndarray, lo: int, hi: int,
              bx: np.ndarray, by: np.ndarray, steer: np.ndarray, seg: np.ndarray, gx: float,
              gy: float, w: np.ndarray, sdf: np.ndarray, res: int, d_safe: float,
              r_check: float, goal_tol: float, extra: float, traj: np.ndarray,
              row: np.ndarray) -> tuple[int, float, bool]:
    """The samples in order; the dynamic program is skipped where ``low1`` rules a sample
    out (with a negative weight on the Frechet term nothing is skipped)."""
    c = math.cos(theta)
    s = math.sin(theta)
    hh = bx.shape[1]
    inv_h = 1.0 / hh
    bound = w[0] >= 0.0
    best_k = lo
    best_c = 0.0
    all_c = True
    for k in range(lo, hi):
        j = idx[k]
        clear, coll = primitive_poses(x, y, c, s, j, bx, by, gx, gy, sdf, res, d_safe, r_check,
                                      goal_tol, traj)
        all_c = all_c and coll > 0
        ex = traj[hh - 1, 0] - gx
        ey = traj[hh - 1, 1] - gy
        dg = math.sqrt(ex * ex + ey * ey)
        if bound and k > lo:
            lb = _ends(traj[0, 0], traj[0, 1], traj[hh - 1, 0], traj[hh - 1, 1], seg)
            low1 = (w[0] * math.sqrt(lb) + w[1] * steer[j] + w[2] * dg
                    + w[3] * clear * inv_h + w[4] * coll * inv_h + w[5] * extra)
            if low1 >= best_c:  # cannot be less than the best so far
                continue
        fr = math.sqrt(frechet_sq_of(traj, seg, row))
        cost = (w[0] * fr + w[1] * steer[j] + w[2] * dg + w[3] * clear * inv_h
                + w[4] * coll * inv_h + w[5] * extra)
        if k == lo or cost < best_c:
            best_k = k
            best_c = cost
    return idx[best_k], best_c, all_c


@nb.njit(cache=True, **NO_REFCOUNTS)
def _by_bound(x: float, y: float, theta: float, idx: np.ndarray, lo: int, hi: int,
              bx: np.ndarray, by: np.ndarray, steer: np.ndarray, seg: np.ndarray, gx: float,
              gy: float, w: np.ndarray, sdf: np.ndarray, res: int, d_safe: float,
              r_check: float, goal_tol: float, extra: float, traj: np.ndarray,
              row: np.ndarray, low: np.ndarray, rank: np.ndarray
              ) -> tuple[int, float, bool]:
    """The samples in order of ``low2`` (finite inputs, no pose can reach the destination):
    :func:`_by_bound_body` compiled once, for :func:`best_primitive`'s callers."""
    return _by_bound_body(x, y, theta, idx, lo, hi, bx, by, steer, seg, gx, gy, w, sdf, res,
                          d_safe, r_check, goal_tol, extra, traj, row, low, rank)


@nb.njit(cache=True, **NO_REFCOUNTS)
def best_primitives(x: float, y: float, theta: float, idx: np.ndarray, offsets: np.ndarray,
                    bx: np.ndarray, by: np.ndarray, steer: np.ndarray, seg: np.ndarray,
                    gx: float, gy: float, w: np.ndarray, sdf: np.ndarray, res: int,
                    d_safe: float, r_check: float, goal_tol: float, extra: float,
                    reach: float, traj: np.ndarray, row: np.ndarray, low: np.ndarray,
                    rank: np.ndarray, out_j: np.ndarray, out_cost: np.ndarray,
                    out_allc: np.ndarray) -> None:
    """:func:`best_primitive` of each slice ``idx[offsets[s]:offsets[s + 1]]`` (non-empty)
    at one pose, into ``out_j[s]``, ``out_cost[s]``, ``out_allc[s]``, in one call.

    The same values as one :func:`best_primitive` call a slice, bit for bit: the inputs'
    checks and the visiting rule are the pose's, so they are decided once. One call instead
    of one a slice saves the reference counts of the ten arrays each call passes (an
    atomic instruction each way, several percent of an E-MPC tick)."""
    by_bound = _visit_by_bound(x, y, theta, gx, gy, w, d_safe, goal_tol, extra, reach)
    for s in range(offsets.shape[0] - 1):
        if by_bound:
            j, c, all_c = _by_bound_body(x, y, theta, idx, offsets[s], offsets[s + 1], bx, by,
                                         steer, seg, gx, gy, w, sdf, res, d_safe, r_check,
                                         goal_tol, extra, traj, row, low, rank)
        else:
            j, c, all_c = _in_order(x, y, theta, idx, offsets[s], offsets[s + 1], bx, by,
                                    steer, seg, gx, gy, w, sdf, res, d_safe, r_check,
                                    goal_tol, extra, traj, row)
        out_j[s] = j
        out_cost[s] = c
        out_allc[s] = all_c


@nb.njit(cache=True, inline="always")
def _by_bound_body(x: float, y: float, theta: float, idx: np.ndarray, lo: int, hi: int,
                   bx: np.ndarray, by: np.ndarray, steer: np.ndarray, seg: np.ndarray,
                   gx: float, gy: float, w: np.ndarray, sdf: np.ndarray, res: int,
                   d_safe: float, r_check: float, goal_tol: float, extra: float,
                   traj: np.ndarray, row: np.ndarray, low: np.ndarray, rank: np.ndarray
                   ) -> tuple[int, float, bool]:
    """The samples in order of ``low2`` (finite inputs, no pose can reach the destination).

    The answer is the least ``(cost, k)``: the least cost, the first sample on ties."""
    c = math.cos(theta)
    s = math.sin(theta)
    hh = bx.shape[1]
    inv_h = 1.0 / hh
    n = hi - lo
    for kk in range(n):  # low2 of every sample, from its first and last pose
        j = idx[lo + kk]
        p0x = x + c * bx[j, 0] - s * by[j, 0]
        p0y = y + s * bx[j, 0] + c * by[j, 0]
        pnx = x + c * bx[j, hh - 1] - s * by[j, hh - 1]
        pny = y + s * bx[j, hh - 1] + c * by[j, hh - 1]
        ex = pnx - gx
        ey = pny - gy
        dg = math.sqrt(ex * ex + ey * ey)
        low[kk] = (w[0] * math.sqrt(_ends(p0x, p0y, pnx, pny, seg)) + w[1] * steer[j]
                   + w[2] * dg + 0.0 + 0.0 + w[5] * extra)
    best_k = -1
    best_c = np.inf
    all_c = True
    # the visiting order: least (low2, k) first; a stable sort for a large batch, a scan
    # of the unvisited (visited ones hold inf) for a small one, where few are visited
    # without ``rank`` (a scratch of at most SCAN samples: make_scratch) numba prunes the
    # sort from the kernel by the argument's type, and n <= SCAN scans as before
    if rank is not None:
        at = _stable_order(low, n, rank, low[n:]) if n > SCAN else 0
        order = rank[at:at + n]
    for v in range(n):
        if rank is not None and n > SCAN:
            r = order[v]
        else:
            r = -1
            for kk in range(n):
                if low[kk] < np.inf and (r < 0 or low[kk] < low[r]):
                    r = kk
            if r < 0:
                break
        bound = low[r]
        low[r] = np.inf
        k = lo + r
        j = idx[k]
        out = best_k >= 0 and (bound > best_c or (bound == best_c and k > best_k))
        if out and not all_c:
            break  # every later sample has a larger bound, or this one and a larger k
        if out:  # it cannot win, but the blind spot is open: does it collide?
            for h in range(hh):
                px = x + c * bx[j, h] - s * by[j, h]
                py = y + s * bx[j, h] + c * by[j, h]
                if sdf_at(sdf, res, px, py) < r_check:
                    break
            else:
                all_c = False
            continue
        clear, coll = primitive_poses(x, y, c, s, j, bx, by, gx, gy, sdf, res, d_safe, r_check,
                                      goal_tol, traj)
        all_c = all_c and coll > 0
        ex = traj[hh - 1, 0] - gx
        ey = traj[hh - 1, 1] - gy
        dg = math.sqrt(ex * ex + ey * ey)
        if best_k >= 0:
            lb = _ends(traj[0, 0], traj[0, 1], traj[hh - 1, 0], traj[hh - 1, 1], seg)
            low1 = (w[0] * math.sqrt(lb) + w[1] * steer[j] + w[2] * dg
                    + w[3] * clear * inv_h + w[4] * coll * inv_h + w[5] * extra)
            if low1 > best_c or (low1 == best_c and k > best_k):
                continue
        fr = math.sqrt(frechet_sq_of(traj, seg, row))
        cost = (w[0] * fr + w[1] * steer[j] + w[2] * dg + w[3] * clear * inv_h
                + w[4] * coll * inv_h + w[5] * extra)
        if best_k < 0 or cost < best_c or (cost == best_c and k < best_k):
            best_k = k
            best_c = cost
    return idx[best_k], best_c, all_c
