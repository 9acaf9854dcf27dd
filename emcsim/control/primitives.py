"""The shared motion-primitive library D_alpha (paper II-A, III-A1, V-A, Fig. 3).

Candidates are piecewise-constant steering sequences: the ``H`` actions are
split into ``segments`` consecutive pieces (``numpy.array_split`` lengths, the
first pieces one longer), and each piece takes one of ``branches`` steering
values evenly spaced in ``[-steer_range, +steer_range]``. That gives
``branches ** segments`` candidates, of which ``K`` are kept:

* ``dispersion`` (default, as MuSHR's dispersion library): greedy
  farthest-point selection under the Hausdorff distance between predicted
  position sequences, starting from the straightest candidate; ties go to the
  lowest candidate index;
* ``first``: the first ``K`` candidates in lexicographic order.

Trajectories are stored in the car's body frame (start pose ``(0, 0, 0)``),
so a tick only rotates and translates them. Primitive ``j`` is the same action
sequence at every speed: :meth:`PrimitiveLibrary.at_speed` re-rolls the same
actions at another speed (the faster icy and slower mud variants).
"""

from __future__ import annotations

import hashlib
import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from emcsim._jit import nb
from emcsim.atomic import atomic_path
from emcsim.config import LibraryConfig, VehicleConfig
from emcsim.control.vehicle import rollout

__all__ = ["PrimitiveLibrary", "build_library", "candidate_actions"]


@dataclass(frozen=True, eq=False)
class PrimitiveLibrary:
    """The primitive library.

    Attributes
    ----------
    actions : ndarray, shape (K, H)
        Steering angle of each action, rad.
    poses : ndarray, shape (K, H, 3)
        Body-frame pose after each action (map units, rad).
    speed : float
        Speed the poses were rolled out at, map units per second.
    dt : float
        Duration of one action, s (``horizon_s / H``).
    wheelbase : float
        Wheelbase used, map units.
    """

    actions: np.ndarray
    poses: np.ndarray
    speed: float
    dt: float
    wheelbase: float

    @property
    def K(self) -> int:  # noqa: N802 - the paper's symbol
        """Number of primitives."""
        return int(self.actions.shape[0])

    @property
    def H(self) -> int:  # noqa: N802 - the paper's symbol
        """Actions per primitive."""
        return int(self.actions.shape[1])

    @property
    def arc_length(self) -> float:
        """Distance driven along every primitive, map units."""
        return self.speed * self.dt * self.H

    @property
    def steering_magnitude(self) -> np.ndarray:
        """Mean absolute steering of each primitive, shape (K,), rad."""
        return np.abs(self.actions).mean(axis=1)

    @property
    def content_hash(self) -> str:
        """SHA-256 (16 hex digits) of actions, poses and parameters."""
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.actions).tobytes())
        h.update(np.ascontiguousarray(self.poses).tobytes())
        h.update(np.array([self.speed, self.dt, self.wheelbase]).tobytes())
        return h.hexdigest()[:16]

    def at_speed(self, speed: float) -> PrimitiveLibrary:
        """The same action sequences rolled out at another speed."""
        return PrimitiveLibrary(self.actions, _rollout_all(self.actions, speed, self.wheelbase,
                                                           self.dt), speed, self.dt,
                                self.wheelbase)

    def save(self, path: str | Path) -> None:
        """Write the library as ``.npz`` (atomically)."""
        path = Path(path)
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, actions=self.actions, poses=self.poses,
                     params=np.array([self.speed, self.dt, self.wheelbase]))

    @classmethod
    def load(cls, path: str | Path) -> PrimitiveLibrary:
        """Read a library written by :meth:`save`."""
        with np.load(path) as z:
            speed, dt, wheelbase = (float(v) for v in z["params"])
            return cls(z["actions"].copy(), z["poses"].copy(), speed, dt, wheelbase)


def candidate_actions(cfg: LibraryConfig) -> np.ndarray:
    """All ``branches ** segments`` candidate steering sequences, shape (n, H)."""
    values = np.linspace(-cfg.steer_range, cfg.steer_range, cfg.branches)
    lengths = [len(p) for p in np.array_split(np.arange(cfg.H), cfg.segments)]
    rows = []
    for combo in itertools.product(range(cfg.branches), repeat=cfg.segments):
        rows.append(np.repeat(values[list(combo)], lengths))
    return np.array(rows, dtype=np.float64)


@nb.njit(cache=True)
def _rollout_all(actions: np.ndarray, v: float, wheelbase: float, dt: float) -> np.ndarray:
    n, h = actions.shape
    out = np.empty((n, h, 3))
    origin = np.zeros(3)
    for i in range(n):
        r = rollout(origin, actions[i], v, wheelbase, dt)
        for t in range(h):  # element by element: a whole-row assignment compiles numba's
            for c in range(3):  # shape check and its formatted message (seconds, cold)
                out[i, t, c] = r[t, c]
    return out


@nb.njit(cache=True)
def _hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Hausdorff distance of two (H, >=2) point sequences."""
    best = 0.0
    for p, q in ((a, b), (b, a)):
        for i in range(p.shape[0]):
            m = np.inf
            for j in range(q.shape[0]):
                dx = p[i, 0] - q[j, 0]
                dy = p[i, 1] - q[j, 1]
                m = min(m, dx * dx + dy * dy)
            best = max(best, m)
    return np.sqrt(best)


@nb.njit(cache=True)
def _dispersion_select(poses: np.ndarray, first: int, k: int) -> np.ndarray:
    n = poses.shape[0]
    mind = np.full(n, np.inf)
    chosen = np.empty(k, dtype=np.int64)
    taken = np.zeros(n, dtype=np.bool_)
    cur = first
    for s in range(k):
        chosen[s] = cur
        taken[cur] = True
        best, best_i = -1.0, -1
        for i in range(n):
            if not taken[i]:
                d = _hausdorff(poses[i], poses[cur])
                if d < mind[i]:
                    mind[i] = d
                if mind[i] > best:
                    best, best_i = mind[i], i
        cur = best_i
    return chosen


def library_selection(cfg: LibraryConfig, vehicle: VehicleConfig) -> np.ndarray:
    """Which of :func:`candidate_actions` form the library (ascending indices): the first
    ``K``, or the farthest-point selection of their rollouts at the nominal speed."""
    cand = candidate_actions(cfg)
    if cfg.selection == "first":
        return np.arange(cfg.K)
    nominal = _rollout_all(cand, vehicle.speed, vehicle.wheelbase, cfg.horizon_s / cfg.H)
    first = int(np.argmin(np.abs(cand).sum(axis=1)))
    return np.sort(_dispersion_select(nominal, first, cfg.K))


def build_library(cfg: LibraryConfig, vehicle: VehicleConfig,
                  speed: float | None = None, keep: np.ndarray | None = None
                  ) -> PrimitiveLibrary:
    """Build the library D_alpha.

    Parameters
    ----------
    cfg : LibraryConfig
        ``K``, ``H``, ``horizon_s``, ``segments``, ``branches``, ``steer_range``,
        ``selection``.
    vehicle : VehicleConfig
        Wheelbase and nominal speed.
    speed : float, optional
        Roll-out speed; the vehicle's speed by default. The selection is always
        made at the nominal speed, so index ``j`` is the same action sequence
        in every speed variant.
    keep : ndarray, optional
        The selection, :func:`library_selection` (computed when not given).
    """
    dt = cfg.horizon_s / cfg.H
    cand = candidate_actions(cfg)
    if keep is None:
        keep = library_selection(cfg, vehicle)
    actions = np.ascontiguousarray(cand[keep])
    v = vehicle.speed if speed is None else speed
    return PrimitiveLibrary(actions, _rollout_all(actions, v, vehicle.wheelbase, dt), v, dt,
                            vehicle.wheelbase)
