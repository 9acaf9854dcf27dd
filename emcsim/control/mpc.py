"""The numba MPC engine: sample -> evaluate -> argmin (paper II-A, III-A3).

:class:`emcsim.control.engine.MpcEngine` is the thin Python side: it packs the
world, the library and the cost model into :class:`EngineArrays` once, and
exposes one call per replan tick. The kernels below are pure ``@njit`` functions over those arrays
and know nothing of SimPy or of the network; the E-MPC agent (issue 3) calls
the same :func:`plan_tick` and :func:`execute_step` that the standard-MPC
episode kernel :func:`run_mpc_episode` calls, so both controllers share every
floating-point operation.

Every quantity of a tick that depends on the pose alone (the nearest reference point, the
reference segment, the clear-sight test that picks the weights) is computed once per pose:
:func:`plan_at` and :func:`step_and_plan` hand the segment and the weight choice to the
edge servers' evaluation of the same broadcast pose (:func:`plan_servers`) and to the step
that executes the tick's decision; they are the same operations that :func:`plan_tick` and
:func:`execute_step` perform, so the results are bit for bit theirs.

Blind spots (paper III-B): a tick at which every considered candidate
collides. It is counted, the per-step cost carries the extra-penalty feature
for it, and the car still executes the least-cost (least-bad) candidate.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from emcsim._jit import nb
from emcsim.control.argmin import SCAN, best_primitive, best_primitives
from emcsim.control.cost import (
    N_FEATURES,
    clear_sight,
    evaluate_primitives,
    evaluate_rollouts,
    nearest_on_path,
    reference_segment,
    region_at,
    step_features_at,
)
from emcsim.control.vehicle import step
from emcsim.world.maps import map_clearance

__all__ = ["EngineArrays", "Scratch", "plan_tick", "plan_tick_regions", "execute_step",
           "plan_at", "step_and_plan", "plan_servers", "run_mpc_episode",
           "REASON_REACHED", "REASON_COLLISION", "REASON_TIMEOUT"]

REASON_RUNNING = -1
REASON_REACHED = 0
#: A car arrives within ``goal_tol`` of its destination *at the end of its route*: where the
#: reference path's nearest point to it has at most ``ARRIVAL_ARC * goal_tol`` (plus two
#: points' spacing) of the path left. A route that passes near its own destination earlier
#: (a loop of a road network, a lane back beside the way out) does not end there.
ARRIVAL_ARC = 3.0
REASON_COLLISION = 1
REASON_TIMEOUT = 2


class EngineArrays(NamedTuple):
    """Everything a tick needs, as arrays and scalars (numba-friendly).

    Shapes: ``bx, by, actions`` (K, H); ``steer`` (K,); ``ref`` (m, 2);
    ``weights`` (2, 6) with row 0 far, row 1 near; ``sdf`` (R, R);
    ``boxes`` (n, 4); ``regions`` (R, R) int8, the true region ids;
    ``region_speed``, ``region_penalty`` (3,) indexed by region id (0 = road).
    ``bx, by`` and ``extra`` are the agent's *belief* (its library and assumed
    region penalty); ``regions`` is the truth, used only to execute steps. ``reach`` is
    the largest distance of a predicted position from its start pose,
    ``max sqrt(bx**2 + by**2)`` (for :func:`~emcsim.control.argmin.best_primitive`).
    ``width, height`` are the walls' extent and ``edges`` (E, 4), ``offsets`` (P + 1,),
    ``pbox`` (P, 4) the polygon obstacles (:mod:`emcsim.world.polygons`), for the exact
    clearance of executed steps; ``scale`` is the engine frame's engine units per map unit
    (:mod:`emcsim.world.frame`; 1 on the unit square), which only the callers read.
    ``ref_gap`` bounds the distance between consecutive reference points from above
    (:func:`nearest_on_path`; 0: scan every point).
    """

    bx: np.ndarray
    by: np.ndarray
    actions: np.ndarray
    steer: np.ndarray
    ref: np.ndarray
    spacing: float
    step_len: float
    gx: float
    gy: float
    weights: np.ndarray
    sight_range: float
    d_safe: float
    r_car: float
    r_check: float
    sdf: np.ndarray
    res: int
    boxes: np.ndarray
    speed: float
    wheelbase: float
    period: float
    goal_tol: float
    extra: float
    regions: np.ndarray
    region_speed: np.ndarray
    region_penalty: np.ndarray
    dt: float
    reach: float
    width: float = 1.0
    height: float = 1.0
    edges: np.ndarray = np.empty((0, 4))
    offsets: np.ndarray = np.zeros(1, dtype=np.int64)
    pbox: np.ndarray = np.empty((0, 4))
    scale: float = 1.0
    ref_gap: float = 0.0


class Scratch(NamedTuple):
    """Work arrays reused across ticks (one set per caller).

    ``row`` (the general Frechet program's row) is None at H = 10, and ``rank`` (the
    argmin's stable sort of a large batch) None for a batch of at most 32 samples
    (:func:`make_scratch`): numba prunes the code that would use them from a kernel by the
    field's type, so a kernel compiles only what such a scratch can need.
    """

    seg: np.ndarray
    traj: np.ndarray
    row: np.ndarray | None
    costs: np.ndarray
    collides: np.ndarray
    feats: np.ndarray
    bound: np.ndarray
    rank: np.ndarray | None


def make_scratch(H: int, batch: int, sort: bool | None = None  # noqa: N803 - the paper's
                 ) -> Scratch:
    """Allocate scratch arrays for horizon ``H`` and up to ``batch`` samples.

    ``sort``: whether to allocate ``rank`` (the argmin's stable sort, needed beyond
    :data:`~emcsim.control.argmin.SCAN` samples); by default when ``batch`` needs it. A
    caller whose batch changes from one configuration to the next passes True, so that
    its kernels see one type (numba compiles a kernel once a type).
    """
    n = max(batch, 1)
    rank = np.empty(2 * n, dtype=np.int64) if (batch > SCAN if sort is None else sort) \
        else None
    return Scratch(np.empty((H, 2)), np.empty((H, 2)), None if H == 10 else np.empty(H),
                   np.empty(n), np.empty(n, dtype=np.bool_), np.empty(N_FEATURES),
                   np.empty(3 * n), rank)


@nb.njit(cache=True)
def tick_weights(a: EngineArrays, x: float, y: float) -> np.ndarray:
    """The weight row of a tick: near when the destination is in clear sight."""
    near = clear_sight(a.sdf, a.res, x, y, a.gx, a.gy, a.sight_range)
    return a.weights[1] if near else a.weights[0]


@nb.njit(cache=True)
def plan_tick(a: EngineArrays, x: float, y: float, theta: float, idx: np.ndarray,
              sc: Scratch) -> tuple[int, float, bool]:
    """Evaluate the sampled primitives at a pose and return the best.

    Parameters
    ----------
    a : EngineArrays
    x, y, theta : float
        Pose (the sender's state estimate).
    idx : ndarray, shape (B,), int64
        Sampled primitive indices, ``B >= 1``.
    sc : Scratch

    Returns
    -------
    best : int
        Primitive index of the least-cost sample (first on ties).
    cost : float
        Its predicted cost.
    all_collide : bool
        Whether every sample collides (a blind spot for this sample set).

    Every sample's cost and collision flag are left in ``sc.costs`` and ``sc.collides``.
    The simulator's kernels (:func:`plan_at`, :func:`step_and_plan`, :func:`plan_servers`)
    return the same three values without the costs that cannot win.
    """
    n0, _ = nearest_on_path(a.ref, a.ref_gap, x, y)
    reference_segment(a.ref, a.spacing, n0, a.step_len, sc.seg)
    w = tick_weights(a, x, y)
    evaluate_primitives(x, y, theta, idx, a.bx, a.by, a.steer, sc.seg, a.gx, a.gy, w, a.sdf,
                        a.res, a.d_safe, a.r_check, a.goal_tol, a.extra, sc.costs,
                        sc.collides, sc.traj, sc.row)
    return _argmin(idx, sc.costs, sc.collides, 0, idx.shape[0])


@nb.njit(cache=True, inline="always")
def plan_at(a: EngineArrays, x: float, y: float, theta: float, idx: np.ndarray,
            seg: np.ndarray, sc: Scratch) -> tuple[int, float, bool, bool]:
    """:func:`plan_tick` that leaves the pose's reference segment in ``seg`` (H, 2) and
    also returns ``near``, whether the destination is in clear sight (the weight row of
    the tick), for the servers' evaluation of the same pose (:func:`plan_servers`) and
    the step that executes the decision (:func:`step_and_plan`)."""
    n0, _ = nearest_on_path(a.ref, a.ref_gap, x, y)
    reference_segment(a.ref, a.spacing, n0, a.step_len, seg)
    near = clear_sight(a.sdf, a.res, x, y, a.gx, a.gy, a.sight_range)
    j, c, all_c = _best_of(a, x, y, theta, idx, seg, a.weights[1] if near else a.weights[0],
                           sc)
    return j, c, all_c, near


@nb.njit(cache=True, inline="always")
def _best_of(a: EngineArrays, x: float, y: float, theta: float, idx: np.ndarray,
             seg: np.ndarray, w: np.ndarray, sc: Scratch) -> tuple[int, float, bool]:
    """The least-cost sample of ``idx`` against ``seg`` with weights ``w`` (first on ties)
    and whether all collide: :func:`~emcsim.control.argmin.best_primitive`, the argmin of
    :func:`~emcsim.control.cost.evaluate_primitives` without the costs that cannot win."""
    n = idx.shape[0]  # lo = n - n, not 0: a literal argument compiles its own specialisation
    return best_primitive(x, y, theta, idx, n - n, n, a.bx, a.by, a.steer, seg, a.gx,
                          a.gy, w, a.sdf, a.res, a.d_safe, a.r_check, a.goal_tol, a.extra,
                          a.reach, sc.traj, sc.row, sc.bound, sc.rank)


@nb.njit(cache=True)
def _argmin(idx: np.ndarray, costs: np.ndarray, collides: np.ndarray, lo: int,
            hi: int) -> tuple[int, float, bool]:
    """The least-cost sample of ``lo:hi`` (first on ties) and whether all of them collide."""
    best_k = lo
    all_c = True
    for k in range(lo, hi):
        if costs[k] < costs[best_k]:
            best_k = k
        all_c = all_c and collides[k]
    return idx[best_k], costs[best_k], all_c


@nb.njit(cache=True, inline="always")
def plan_servers(a: EngineArrays, x: float, y: float, theta: float, near: bool,
                 seg: np.ndarray, idx: np.ndarray, offsets: np.ndarray, out_j: np.ndarray,
                 out_cost: np.ndarray, out_allc: np.ndarray, sc: Scratch) -> None:
    """:func:`plan_tick` for several servers' sample sets at one broadcast pose, in one
    evaluation.

    ``idx[offsets[s]:offsets[s + 1]]`` are server ``s``'s samples (non-empty); ``seg`` and
    ``near`` are the pose's reference segment and weight choice (:func:`plan_at`). Server
    ``s`` gets exactly what :func:`plan_tick` on its own samples gives: ``out_j[s]``,
    ``out_cost[s]``, ``out_allc[s]``.
    """
    w = a.weights[1] if near else a.weights[0]
    best_primitives(x, y, theta, idx, offsets, a.bx, a.by, a.steer, seg, a.gx, a.gy, w, a.sdf,
                    a.res, a.d_safe, a.r_check, a.goal_tol, a.extra, a.reach, sc.traj, sc.row,
                    sc.bound, sc.rank, out_j, out_cost, out_allc)


@nb.njit(cache=True)
def plan_tick_regions(a: EngineArrays, known: np.ndarray, x: float, y: float, theta: float,
                      idx: np.ndarray, sc: Scratch) -> tuple[int, float, bool]:
    """:func:`plan_tick` with a server's knowledge of the regions (``known``, (R, R) int8).

    The server predicts with the true per-region dynamics and penalties where it knows the
    regions (its state estimate s_hat = s_hat_edge U s_hat_agent, paper IV-C).
    """
    n0, _ = nearest_on_path(a.ref, a.ref_gap, x, y)
    reference_segment(a.ref, a.spacing, n0, a.step_len, sc.seg)
    w = tick_weights(a, x, y)
    evaluate_rollouts(x, y, theta, idx, a.actions, a.steer, known, a.region_speed,
                      a.region_penalty, a.wheelbase, a.dt, sc.seg, a.gx, a.gy, w, a.sdf, a.res,
                      a.d_safe, a.r_check, a.goal_tol, sc.costs, sc.collides, sc.traj, sc.row)
    best_k = 0
    all_c = True
    for k in range(idx.shape[0]):
        if sc.costs[k] < sc.costs[best_k]:
            best_k = k
        all_c = all_c and sc.collides[k]
    return idx[best_k], sc.costs[best_k], all_c


@nb.njit(cache=True)
def execute_step(a: EngineArrays, x: float, y: float, theta: float, j: int, blind: bool,
                 sc: Scratch) -> tuple[float, float, float, float, float, int, int]:
    """Apply the first action of primitive ``j`` for one replan period.

    Parameters
    ----------
    a : EngineArrays
    x, y, theta : float
        Pose before the step.
    j : int
        The executed primitive.
    blind : bool
        Whether the tick was a blind spot.
    sc : Scratch

    Returns
    -------
    x, y, theta : float
        New pose.
    step_cost : float
        True per-step cost C(s_t, a_t) with the weights of ``s_t``.
    clearance : float
        Exact signed distance of the new position to obstacles and walls.
    reason : int
        ``REASON_RUNNING``, ``REASON_REACHED`` or ``REASON_COLLISION``.
    region : int
        Region id of the new position (0 = ordinary road).

    The true speed is the speed of the region the car is in at the start of the step.
    """
    nx, ny, nth, cost, clearance, reason, region, _ = _step(a, x, y, theta, j, blind,
                                                            tick_weights(a, x, y), sc)
    return nx, ny, nth, cost, clearance, reason, region


@nb.njit(cache=True, inline="always")
def _step(a: EngineArrays, x: float, y: float, theta: float, j: int, blind: bool,
          w: np.ndarray, sc: Scratch) -> tuple[float, float, float, float, float, int, int,
                                               int]:
    """:func:`execute_step` with the tick's weights ``w``; also returns the nearest
    reference index of the new position."""
    delta = a.actions[j, 0]
    speed = a.region_speed[region_at(a.regions, a.res, x, y)]
    nx, ny, nth = step(x, y, theta, delta, speed, a.wheelbase, a.period)
    clearance = map_clearance(nx, ny, a.boxes, a.width, a.height, a.edges, a.offsets, a.pbox)
    collided = clearance < a.r_car
    region = region_at(a.regions, a.res, nx, ny)
    n0, d2 = nearest_on_path(a.ref, a.ref_gap, nx, ny)
    step_features_at(d2, nx, ny, delta, a.gx, a.gy, a.sdf, a.res, a.d_safe, collided, blind,
                     a.region_penalty[region], sc.feats)
    cost = 0.0
    for i in range(N_FEATURES):
        cost += w[i] * sc.feats[i]
    reason = REASON_RUNNING
    if collided:
        reason = REASON_COLLISION
    elif math.sqrt((nx - a.gx) ** 2 + (ny - a.gy) ** 2) <= a.goal_tol and \
            (a.ref.shape[0] - 1 - n0) * a.spacing <= ARRIVAL_ARC * a.goal_tol + 2.0 * a.spacing:
        reason = REASON_REACHED  # at the destination, at the end of its route
    return nx, ny, nth, cost, clearance, reason, region, n0


@nb.njit(cache=True, inline="always")
def step_and_plan(a: EngineArrays, x: float, y: float, theta: float, j: int, blind: bool,
                  near: bool, idx: np.ndarray, seg: np.ndarray, sc: Scratch
                  ) -> tuple[float, float, float, float, float, int, int, int, float, bool,
                             bool]:
    """:func:`execute_step` of the tick at ``(x, y, theta)`` (whose weight choice is
    ``near``), then, if the car is still running and ``idx`` is not empty, the next tick's
    :func:`plan_at` at the new pose (its segment into ``seg``). One call per tick, and the
    new pose's nearest reference point is searched once for both.

    Returns
    -------
    x, y, theta, step_cost, clearance, reason, region
        As :func:`execute_step`.
    best, cost, all_collide, near
        As :func:`plan_at` at the new pose (``-1, inf, True, False`` when not planned).
    """
    nx, ny, nth, c, clear, reason, region, n0 = _step(
        a, x, y, theta, j, blind, a.weights[1] if near else a.weights[0], sc)
    if reason != REASON_RUNNING or idx.shape[0] == 0:
        return nx, ny, nth, c, clear, reason, region, -1, np.inf, True, False
    reference_segment(a.ref, a.spacing, n0, a.step_len, seg)
    near2 = clear_sight(a.sdf, a.res, nx, ny, a.gx, a.gy, a.sight_range)
    j2, c2, all_c = _best_of(a, nx, ny, nth, idx, seg,
                             a.weights[1] if near2 else a.weights[0], sc)
    return nx, ny, nth, c, clear, reason, region, j2, c2, all_c, near2


@nb.njit(cache=True)
def run_mpc_episode(a: EngineArrays, pose0: np.ndarray, indices: np.ndarray, sc: Scratch,
                    trace_pose: np.ndarray, trace_j: np.ndarray, trace_cost: np.ndarray,
                    region_ticks: np.ndarray) -> tuple[int, int, float, float, int, float]:
    """A whole standard-MPC episode.

    Parameters
    ----------
    a : EngineArrays
    pose0 : ndarray, shape (3,)
    indices : ndarray, shape (T_max, c), int64
        Local samples of every tick (drawn before the run from the agent's
        stream; uniform sampling does not depend on the state).
    sc : Scratch
    trace_pose : ndarray, shape (T_max + 1, 3) or (0, 3)
    trace_j : ndarray, shape (T_max,) or (0,)
    trace_cost : ndarray, shape (T_max,) or (0,)
        Optional per-tick trace (written when non-empty).
    region_ticks : ndarray, shape (3,), int64
        Output: executed ticks ending in each region id.

    Returns
    -------
    ticks, reason, cost_to_go, path_length, blind_ticks, min_clearance
    """
    x, y, th = pose0[0], pose0[1], pose0[2]
    tracing = trace_pose.shape[0] > 0
    if tracing:
        for q in range(3):  # element by element: a row assignment compiles numba's shape
            trace_pose[0, q] = pose0[q]  # check and its message (about a CPU second, cold)
    cost_to_go = 0.0
    path = 0.0
    blind_ticks = 0
    min_clear = np.inf
    reason = REASON_TIMEOUT
    t = 0
    t_max = indices.shape[0]
    if t_max == 0:
        return t, reason, cost_to_go, path, blind_ticks, min_clear
    # one planning site and one stepping site, each inlined once (a cold cache types and
    # compiles the argmin's call once, not for the first plan and again for the later ones):
    # the operations of plan_at, then of step_and_plan, a tick, so the same values
    n0, _ = nearest_on_path(a.ref, a.ref_gap, x, y)
    while t < t_max:
        reference_segment(a.ref, a.spacing, n0, a.step_len, sc.seg)
        near = clear_sight(a.sdf, a.res, x, y, a.gx, a.gy, a.sight_range)
        w = a.weights[1] if near else a.weights[0]
        j, _, blind = _best_of(a, x, y, th, indices[t], sc.seg, w, sc)
        nx, ny, nth, c, clear, r, region, n0 = _step(a, x, y, th, j, blind, w, sc)
        region_ticks[region] += 1
        path += math.sqrt((nx - x) ** 2 + (ny - y) ** 2)
        x, y, th = nx, ny, nth
        cost_to_go += c
        blind_ticks += 1 if blind else 0
        min_clear = min(min_clear, clear)
        if tracing:
            trace_pose[t + 1, 0] = x
            trace_pose[t + 1, 1] = y
            trace_pose[t + 1, 2] = th
            trace_j[t] = j
            trace_cost[t] = c
        t += 1
        if r != REASON_RUNNING:
            reason = r
            break
    return t, reason, cost_to_go, path, blind_ticks, min_clear
