"""The six-feature primitive evaluation written as plain NumPy over the batch.

An independent second implementation of
:func:`emcsim.control.cost.evaluate_primitives` (same formulas, vectorised over
the sampled primitives instead of looping in numba). The tests compare the two;
``emcsim bench`` reports the speed ratio.
"""

from __future__ import annotations

import numpy as np

from emcsim.control.mpc import EngineArrays

__all__ = ["evaluate_numpy"]


def evaluate_numpy(a: EngineArrays, x: float, y: float, theta: float, idx: np.ndarray,
                   seg: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Predicted costs and collision flags of the sampled primitives.

    Parameters
    ----------
    a : EngineArrays
    x, y, theta : float
    idx : ndarray, shape (B,)
    seg : ndarray, shape (H, 2)
        Reference segment of the tick.
    w : ndarray, shape (6,)

    Returns
    -------
    costs : ndarray, shape (B,)
    collides : ndarray, shape (B,), bool
    """
    c, s = np.cos(theta), np.sin(theta)
    bx, by = a.bx[idx], a.by[idx]  # (B, H)
    px = x + c * bx - s * by
    py = y + s * bx + c * by
    # a prediction that reaches the destination stops there
    near = (px - a.gx) ** 2 + (py - a.gy) ** 2 <= a.goal_tol**2
    first = np.where(near.any(axis=1), near.argmax(axis=1), px.shape[1])
    h = np.arange(px.shape[1])[None, :]
    stop = np.minimum(h, first[:, None])
    px = np.take_along_axis(px, stop, axis=1)
    py = np.take_along_axis(py, stop, axis=1)
    inside = (px >= 0) & (py >= 0) & (px < 1) & (py < 1)
    ix = np.clip((px * a.res).astype(np.int64), 0, a.res - 1)
    iy = np.clip((py * a.res).astype(np.int64), 0, a.res - 1)
    d = np.where(inside, a.sdf[iy, ix], -1.0)
    clear = np.where(d < a.d_safe, 1.0 - d / a.d_safe, 0.0).mean(axis=1)
    coll = (d < a.r_check).mean(axis=1)
    # discrete Frechet distance, dynamic program vectorised over the batch
    d2 = ((px[:, :, None] - seg[None, None, :, 0]) ** 2
          + (py[:, :, None] - seg[None, None, :, 1]) ** 2)
    n, m = d2.shape[1], d2.shape[2]
    ca = np.empty_like(d2)
    ca[:, 0, 0] = d2[:, 0, 0]
    for j in range(1, m):
        ca[:, 0, j] = np.maximum(ca[:, 0, j - 1], d2[:, 0, j])
    for i in range(1, n):
        ca[:, i, 0] = np.maximum(ca[:, i - 1, 0], d2[:, i, 0])
        for j in range(1, m):
            best = np.minimum(np.minimum(ca[:, i - 1, j], ca[:, i - 1, j - 1]), ca[:, i, j - 1])
            ca[:, i, j] = np.maximum(best, d2[:, i, j])
    fr = np.sqrt(ca[:, -1, -1])
    dg = np.hypot(px[:, -1] - a.gx, py[:, -1] - a.gy)
    costs = (w[0] * fr + w[1] * a.steer[idx] + w[2] * dg + w[3] * clear + w[4] * coll
             + w[5] * a.extra)
    return costs, coll > 0
