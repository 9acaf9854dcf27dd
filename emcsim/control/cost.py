"""The cost C(s, a) = w^T f(s, a) and its six features (paper III-A3).

Pure numba kernels over arrays; :class:`emcsim.control.engine.MpcEngine` prepares
the arrays once per world. Feature order everywhere:

==  ==========================  =============================================
i   feature                     predicted primitive (mean over its H poses)
==  ==========================  =============================================
0   Frechet distance            discrete Frechet distance between the H
                                predicted positions and the H reference points
                                ahead of the car's nearest reference point,
                                spaced by the primitive's step length
1   steering magnitude          mean |delta| over the H actions, rad
2   distance from destination   distance of the last predicted position
3   obstacle clearance          mean of max(0, 1 - sdf / d_safe)
4   collision probability       fraction of poses with sdf < r_check (car
                                radius + half the pose spacing + one cell)
5   extra penalty               mean region penalty of the poses (the agent
                                assumes its kind everywhere; a server uses
                                the regions it knows); the per-step cost adds
                                1 on a blind-spot tick (every candidate
                                collides)
==  ==========================  =============================================

The true per-step cost of an executed action (the cost-to-go is its sum) uses
the one-pose analogues of the same features at the new pose: distance to the
reference path, |delta|, distance to the destination, clearance, an exact
collision indicator, and the blind-spot indicator. docs/model.md gives the
formulas. The weights ``w`` are ``weights_near`` when the destination is in
clear sight (within ``sight_range`` and not occluded), else ``weights_far``.
"""

from __future__ import annotations

import math

import numpy as np

from emcsim._jit import nb
from emcsim.control.frechet import (
    LANE_POINTS,
    LANES,
    LANES_OUT,
    frechet_sq_lanes,
    frechet_sq_of,
)
from emcsim.control.vehicle import step

N_FEATURES = 6


@nb.njit(cache=True)
def sdf_at(sdf: np.ndarray, res: int, x: float, y: float) -> float:
    """Raster signed distance at a position (nearest cell); -1 outside the map."""
    if x < 0.0 or y < 0.0 or x >= 1.0 or y >= 1.0:
        return -1.0
    return sdf[int(y * res), int(x * res)]


@nb.njit(cache=True)
def nearest_on_path(ref: np.ndarray, gap: float, x: float,
                    y: float) -> tuple[int, float]:
    """:func:`nearest_reference_index`, exactly (the same index, the
    first of equals, and the same squared distance), without visiting the points that
    cannot be nearer. A first pass over every 16th point gives a distance that the answer
    cannot exceed; consecutive points of the path are at most ``gap`` apart, so in the full
    pass the point ``m`` places after one at distance ``d`` is at least ``d - m gap`` away,
    and every point with ``d - m gap`` above the best distance so far (with a margin of
    1e-9 of it, far above rounding) is skipped. A long district route (thousands of
    points) then costs a tick about what map 160's few hundred do."""
    n = ref.shape[0]
    best = np.inf
    bi = 0
    if gap > 0.0:
        for i in range(0, n, 16):
            dx = ref[i, 0] - x
            dy = ref[i, 1] - y
            d = dx * dx + dy * dy
            if d < best:
                best = d
                bi = i
    i = 0
    while i < n:
        dx = ref[i, 0] - x
        dy = ref[i, 1] - y
        d = dx * dx + dy * dy
        if d < best or (d == best and i < bi):
            best = d
            bi = i
        step = 1
        if gap > 0.0:
            k = (math.sqrt(d) - math.sqrt(best)) / gap * (1.0 - 1e-9)
            if k > 2.0:
                step = int(k)
        i += step
    return bi, best


@nb.njit(cache=True)
def nearest_reference_index(ref: np.ndarray, x: float, y: float) -> tuple[int, float]:
    """Index of the nearest reference point (the first of equals) and its squared distance:
    :func:`nearest_on_path` visiting every point (``gap = 0``)."""
    return nearest_on_path(ref, 0.0, x, y)


@nb.njit(cache=True)
def reference_segment(ref: np.ndarray, spacing: float, n0: int, step_len: float,
                      out: np.ndarray) -> None:
    """Fill ``out`` (H, 2) with the reference points ahead of point ``n0``.

    Point ``h`` lies at arc length ``(n0 + (h + 1) step_len / spacing)`` points
    along the path (linear interpolation); past the end it is the destination.
    """
    m = ref.shape[0]
    for h in range(out.shape[0]):
        u = n0 + (h + 1) * step_len / spacing
        i = int(u)
        if i >= m - 1:
            out[h, 0] = ref[m - 1, 0]
            out[h, 1] = ref[m - 1, 1]
        else:
            f = u - i
            out[h, 0] = ref[i, 0] + f * (ref[i + 1, 0] - ref[i, 0])
            out[h, 1] = ref[i, 1] + f * (ref[i + 1, 1] - ref[i, 1])


@nb.njit(cache=True)
def clear_sight(sdf: np.ndarray, res: int, x: float, y: float, gx: float, gy: float,
                sight_range: float) -> bool:
    """Whether the destination is within ``sight_range`` and not occluded.

    Sphere tracing on the raster: advance by the signed distance (at least
    half a cell) until the destination is reached or an obstacle is hit.
    """
    dx = gx - x
    dy = gy - y
    dist = math.sqrt(dx * dx + dy * dy)
    if dist > sight_range:
        return False
    if dist == 0.0:
        return True
    ux = dx / dist
    uy = dy / dist
    t = 0.0
    h = 0.5 / res
    while t < dist:
        d = sdf_at(sdf, res, x + t * ux, y + t * uy)
        if d <= 0.0:
            return False
        t += max(d, h)
    return True


@nb.njit(cache=True)
def primitive_poses(x: float, y: float, c: float, s: float, j: int, bx: np.ndarray,
                    by: np.ndarray, gx: float, gy: float, sdf: np.ndarray, res: int,
                    d_safe: float, r_check: float, goal_tol: float, traj: np.ndarray
                    ) -> tuple[float, int]:
    """The per-pose pass of :func:`evaluate_primitives` for primitive ``j`` from ``(x, y)``
    with heading cosine ``c`` and sine ``s``: its predicted positions into ``traj`` (H, 2),
    and the clearance sum and collision count of its poses."""
    clear = 0.0
    coll = 0
    arrived = False
    px = x
    py = y
    for h in range(bx.shape[1]):
        if not arrived:
            px = x + c * bx[j, h] - s * by[j, h]
            py = y + s * bx[j, h] + c * by[j, h]
            arrived = (px - gx) ** 2 + (py - gy) ** 2 <= goal_tol * goal_tol
        traj[h, 0] = px
        traj[h, 1] = py
        d = sdf_at(sdf, res, px, py)
        if d < d_safe:
            clear += 1.0 - d / d_safe
        if d < r_check:
            coll += 1
    return clear, coll


@nb.njit(cache=True)
def evaluate_primitives(x: float, y: float, theta: float, idx: np.ndarray, bx: np.ndarray,
                        by: np.ndarray, steer: np.ndarray, seg: np.ndarray, gx: float,
                        gy: float, w: np.ndarray, sdf: np.ndarray, res: int, d_safe: float,
                        r_check: float, goal_tol: float, extra: float, costs: np.ndarray,
                        collides: np.ndarray, traj: np.ndarray, row: np.ndarray) -> None:
    """Predicted cost of each sampled primitive from pose ``(x, y, theta)``.

    Parameters
    ----------
    x, y, theta : float
        The car's pose.
    idx : ndarray, shape (B,), int64
        Sampled primitive indices.
    bx, by : ndarray, shape (K, H)
        Body-frame predicted positions of the library.
    steer : ndarray, shape (K,)
        Mean |delta| of each primitive.
    seg : ndarray, shape (H, 2)
        The reference segment (see :func:`reference_segment`).
    gx, gy : float
        Destination.
    w : ndarray, shape (6,)
        Weights of the tick.
    sdf : ndarray, shape (R, R)
        Signed distance raster, ``res`` = R cells per unit.
    d_safe : float
        Clearance margin.
    r_check : float
        Collision radius of a predicted pose: the car radius plus half the
        pose spacing plus one raster cell, so that the chord between two
        checked poses is covered.
    goal_tol : float
        Arrival distance: a prediction that reaches the destination stops
        there (later poses repeat the arrival pose).
    extra : float
        The extra-penalty feature of every predicted pose (the pessimistic
        agent's assumed region penalty; 0 without sensing).
    costs : ndarray, shape (B,)
        Output: w^T f of each sample, without the blind-spot term.
    collides : ndarray, shape (B,), bool
        Output: whether any predicted pose collides.
    traj, row : ndarray
        Scratch, shapes (H, 2) and (H,); ``row`` None where ``seg`` has 10 points
        (:func:`~emcsim.control.frechet.frechet_sq_of`).
    """
    c = math.cos(theta)
    s = math.sin(theta)
    hh = bx.shape[1]
    inv_h = 1.0 / hh
    nb_ = idx.shape[0]
    # whole sets of LANES samples at H = 10: the Frechet programs side by side (vectorized)
    full = nb_ - nb_ % LANES if hh == LANE_POINTS and seg.shape[0] == LANE_POINTS else 0
    if full:
        buf = np.empty(LANES_OUT + 2 * LANES)
        lane_clear = np.empty(LANES)
        lane_coll = np.empty(LANES, dtype=np.int64)
        for k0 in range(0, full, LANES):
            for lane in range(LANES):
                clear, coll = primitive_poses(x, y, c, s, idx[k0 + lane], bx, by, gx, gy, sdf,
                                              res, d_safe, r_check, goal_tol, traj)
                for h in range(LANE_POINTS):
                    buf[h * LANES + lane] = traj[h, 0]
                    buf[(LANE_POINTS + h) * LANES + lane] = traj[h, 1]
                lane_clear[lane] = clear
                lane_coll[lane] = coll
            frechet_sq_lanes(buf, seg)
            for lane in range(LANES):
                k = k0 + lane
                fr = math.sqrt(buf[LANES_OUT + lane])
                ex = buf[(hh - 1) * LANES + lane] - gx
                ey = buf[(2 * LANE_POINTS - 1) * LANES + lane] - gy
                dg = math.sqrt(ex * ex + ey * ey)
                coll = lane_coll[lane]
                costs[k] = (w[0] * fr + w[1] * steer[idx[k]] + w[2] * dg
                            + w[3] * lane_clear[lane] * inv_h + w[4] * coll * inv_h
                            + w[5] * extra)
                collides[k] = coll > 0
    for k in range(full, nb_):
        j = idx[k]
        clear, coll = primitive_poses(x, y, c, s, j, bx, by, gx, gy, sdf, res, d_safe,
                                      r_check, goal_tol, traj)
        fr = math.sqrt(frechet_sq_of(traj, seg, row))  # 10 points: the row in registers
        ex = traj[hh - 1, 0] - gx
        ey = traj[hh - 1, 1] - gy
        dg = math.sqrt(ex * ex + ey * ey)
        costs[k] = (w[0] * fr + w[1] * steer[j] + w[2] * dg + w[3] * clear * inv_h
                    + w[4] * coll * inv_h + w[5] * extra)
        collides[k] = coll > 0


@nb.njit(cache=True)
def evaluate_rollouts(x: float, y: float, theta: float, idx: np.ndarray, actions: np.ndarray,
                      steer: np.ndarray, known: np.ndarray, region_speed: np.ndarray,
                      region_penalty: np.ndarray, wheelbase: float, dt: float,
                      seg: np.ndarray, gx: float, gy: float, w: np.ndarray, sdf: np.ndarray,
                      res: int, d_safe: float, r_check: float, goal_tol: float,
                      costs: np.ndarray, collides: np.ndarray, traj: np.ndarray,
                      row: np.ndarray) -> None:
    """Predicted costs with region-dependent dynamics (an edge server's estimate).

    Like :func:`evaluate_primitives`, but each primitive is rolled out action by action.
    The per-pose clearance and collision sums are written out again in both kernels on
    purpose: a shared scoring helper needs a second pass over the poses and cost 40 % of
    the engine's speed (211 ns against 152 ns per evaluation, ``emcsim bench``).
    Here:
    an action starting in a cell of region id ``r`` (``known[iy, ix]``, the server's map of
    the regions) moves at ``region_speed[r]``, and each predicted pose adds
    ``region_penalty`` of its region to the extra-penalty feature (mean over poses).
    """
    hh = actions.shape[1]
    inv_h = 1.0 / hh
    for k in range(idx.shape[0]):
        j = idx[k]
        clear = 0.0
        coll = 0
        pen = 0.0
        arrived = False
        px, py, pth = x, y, theta
        for h in range(hh):
            if not arrived:
                rid = region_at(known, res, px, py)
                px, py, pth = step(px, py, pth, actions[j, h], region_speed[rid], wheelbase, dt)
                arrived = (px - gx) ** 2 + (py - gy) ** 2 <= goal_tol * goal_tol
            traj[h, 0] = px
            traj[h, 1] = py
            pen += region_penalty[region_at(known, res, px, py)]
            d = sdf_at(sdf, res, px, py)
            if d < d_safe:
                clear += 1.0 - d / d_safe
            if d < r_check:
                coll += 1
        fr = math.sqrt(frechet_sq_of(traj, seg, row))  # 10 points: the row in registers
        ex = traj[hh - 1, 0] - gx
        ey = traj[hh - 1, 1] - gy
        dg = math.sqrt(ex * ex + ey * ey)
        costs[k] = (w[0] * fr + w[1] * steer[j] + w[2] * dg + w[3] * clear * inv_h
                    + w[4] * coll * inv_h + w[5] * pen * inv_h)
        collides[k] = coll > 0


@nb.njit(cache=True)
def region_at(regions: np.ndarray, res: int, x: float, y: float) -> int:
    """Region id at a position (nearest cell, clipped to the map)."""
    ix = min(max(int(x * res), 0), res - 1)
    iy = min(max(int(y * res), 0), res - 1)
    return regions[iy, ix]


@nb.njit(cache=True)
def step_features(x: float, y: float, delta: float, ref: np.ndarray, gx: float, gy: float,
                  sdf: np.ndarray, res: int, d_safe: float, collided: bool, blind: bool,
                  region_pen: float, out: np.ndarray) -> None:
    """The six features of one executed step at the new position ``(x, y)``.

    Fills ``out`` (6,): distance to the reference path, |delta|, distance to
    the destination, clearance penalty, collision indicator, and the extra
    penalty: the blind-spot indicator plus the penalty of the region the new
    position lies in.
    """
    _, d2 = nearest_reference_index(ref, x, y)
    step_features_at(d2, x, y, delta, gx, gy, sdf, res, d_safe, collided, blind, region_pen,
                     out)


@nb.njit(cache=True)
def step_features_at(d2: float, x: float, y: float, delta: float, gx: float, gy: float,
                     sdf: np.ndarray, res: int, d_safe: float, collided: bool, blind: bool,
                     region_pen: float, out: np.ndarray) -> None:
    """:func:`step_features` given ``d2``, the squared distance of ``(x, y)`` to its nearest
    reference point (:func:`nearest_reference_index`), which the caller has at hand."""
    out[0] = math.sqrt(d2)
    out[1] = abs(delta)
    out[2] = math.sqrt((x - gx) ** 2 + (y - gy) ** 2)
    d = sdf_at(sdf, res, x, y)
    out[3] = max(0.0, 1.0 - d / d_safe)
    out[4] = 1.0 if collided else 0.0
    out[5] = (1.0 if blind else 0.0) + region_pen
