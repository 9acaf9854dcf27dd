"""The MuSHR kinematic car (paper III-A, V-A; prl-mushr/mushr_rhc kinematics).

State ``s = (x, y, theta)`` in map units and radians; action ``a = delta``, the
steering angle, at a constant speed ``v``. With the slip angle
``beta = atan(tan(delta) / 2)`` the car moves on an exact circular arc over a
step ``dt``::

    dtheta = (v / L) * sin(2 beta) * dt
    dx = (L / sin 2beta) * (sin(theta + dtheta) - sin(theta))
    dy = (L / sin 2beta) * (cos(theta) - cos(theta + dtheta))

and on a straight line ``(v cos theta dt, v sin theta dt)`` when
``sin 2beta == 0`` exactly (``delta = 0``). The turning radius is
``L / sin(2 beta)``. The code evaluates the arc in the equivalent chord form
``2 R sin(dtheta/2) (cos, sin)(theta + dtheta/2)``, which has no cancellation
for tiny steering angles.
"""

from __future__ import annotations

import math

import numpy as np

from emcsim._jit import nb

__all__ = ["step", "rollout", "turning_radius"]


@nb.njit(cache=True)
def step(x: float, y: float, theta: float, delta: float, v: float, wheelbase: float,
         dt: float) -> tuple[float, float, float]:
    """Advance the car by one action.

    Parameters
    ----------
    x, y, theta : float
        Pose (map units, rad).
    delta : float
        Steering angle, rad.
    v : float
        Speed, map units per second.
    wheelbase : float
        ``L``, map units.
    dt : float
        Duration of the action, s.

    Returns
    -------
    tuple of float
        The new pose ``(x, y, theta)``.
    """
    beta = math.atan(0.5 * math.tan(delta))
    s2b = math.sin(2.0 * beta)
    if s2b == 0.0:
        return x + v * math.cos(theta) * dt, y + v * math.sin(theta) * dt, theta
    dtheta = (v / wheelbase) * s2b * dt
    # sin(t + d) - sin(t) = 2 cos(t + d/2) sin(d/2) and cos(t) - cos(t + d) =
    # 2 sin(t + d/2) sin(d/2): the same arc without the cancellation of the
    # difference form when |delta| is tiny (R large).
    chord = 2.0 * (wheelbase / s2b) * math.sin(0.5 * dtheta)
    mid = theta + 0.5 * dtheta
    return x + chord * math.cos(mid), y + chord * math.sin(mid), theta + dtheta


@nb.njit(cache=True)
def rollout(pose: np.ndarray, actions: np.ndarray, v: float, wheelbase: float,
            dt: float) -> np.ndarray:
    """Roll a sequence of steering actions out from ``pose``.

    Parameters
    ----------
    pose : ndarray, shape (3,)
    actions : ndarray, shape (H,)
    v, wheelbase, dt : float
        As in :func:`step`.

    Returns
    -------
    ndarray, shape (H, 3)
        The pose after each action.
    """
    out = np.empty((actions.shape[0], 3))
    x, y, th = pose[0], pose[1], pose[2]
    for h in range(actions.shape[0]):
        x, y, th = step(x, y, th, actions[h], v, wheelbase, dt)
        out[h, 0] = x
        out[h, 1] = y
        out[h, 2] = th
    return out


def turning_radius(delta: float, wheelbase: float) -> float:
    """Closed-form turning radius ``L / sin(2 atan(tan(delta) / 2))`` (inf at 0)."""
    s2b = math.sin(2.0 * math.atan(0.5 * math.tan(delta)))
    return math.inf if s2b == 0.0 else wheelbase / abs(s2b)
