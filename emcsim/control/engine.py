"""The thin Python side of the numba engine: arrays prepared once, one call per tick.

:func:`engine_arrays` packs a world and a scenario's vehicle, library and cost model into
:class:`~emcsim.control.mpc.EngineArrays`; :class:`MpcEngine` wraps them with scratch space
for scripting and notebooks. The SimPy agent and servers call the kernels directly.
"""

from __future__ import annotations

import numpy as np

from emcsim.config import ConfigError, Scenario
from emcsim.control.engine_ref import engine_ref, scratch_ref
from emcsim.control.mpc import EngineArrays, make_scratch, plan_tick
from emcsim.control.sampling import uniform_indices
from emcsim.validation import check_bool, check_int
from emcsim.world.regions import KIND_IDS, region_raster, scenario_regions
from emcsim.world.world import World

__all__ = ["LENGTH_FEATURES", "MpcEngine", "engine_arrays"]

#: The cost features that are lengths (Frechet distance, distance from the destination,
#: paper III-A3): their weights carry the engine frame's scale.
LENGTH_FEATURES = [0, 2]


def engine_arrays(world: World, scenario: Scenario) -> EngineArrays:
    """Pack a world and a scenario's cost model into engine arrays.

    With localized sensing (``sensing.kind`` icy or mud) the agent's belief is pessimistic:
    it predicts with that kind's library (the same actions at the kind's speed) and adds the
    kind's penalty to every predicted pose; the true regions drive only the execution.

    ``world`` and ``scenario`` are in map units (a metre scenario is converted here); a
    district's arrays are in the engine frame of :mod:`emcsim.world.frame` (every length
    times ``s``, the two length-feature weights divided by it; ``scale = s``). On the unit
    square ``s = 1`` and every value is the map-unit one, bit for bit.
    """
    scenario = scenario.in_map_units()
    fw = world.framed
    m = fw.map
    s = world.frame.scale
    ref = fw.reference
    cost = scenario.cost
    sens = scenario.sensing
    if sens.kind != "none" and s != 1.0:
        raise ConfigError(f"sensing.kind: {sens.kind!r} is not supported on a district "
                          f"(world.kind = {scenario.world.kind!r}) yet; allowed: 'none'")
    v = scenario.vehicle.speed
    speeds = np.array([v, v * sens.icy_speed_factor, v * sens.mud_speed_factor]) * s
    penalties = np.array([0.0, sens.icy_penalty, sens.mud_penalty])
    lib = world.library
    extra = 0.0
    if sens.kind != "none":
        kid = KIND_IDS[sens.kind]
        lib = lib.at_speed(float(speeds[kid]))
        extra = float(penalties[kid])
    regions = region_raster(scenario_regions(sens, ref), m.resolution)
    weights = np.array([cost.weights_far, cost.weights_near], dtype=np.float64)
    weights[:, LENGTH_FEATURES] /= s  # w^T f stays the map-unit cost
    edges, offsets = m.polygon_edges
    return EngineArrays(
        bx=np.ascontiguousarray(lib.poses[:, :, 0] * s),
        by=np.ascontiguousarray(lib.poses[:, :, 1] * s),
        actions=lib.actions,
        steer=np.ascontiguousarray(lib.steering_magnitude),
        ref=np.ascontiguousarray(ref.points),
        spacing=float(scenario.reference.spacing) * s,
        step_len=float(lib.speed * lib.dt) * s,
        gx=float(m.goal[0]),
        gy=float(m.goal[1]),
        weights=weights,
        sight_range=cost.sight_range * s,
        d_safe=cost.clearance_margin * s,
        r_car=scenario.vehicle.radius * s,
        r_check=(scenario.vehicle.radius + 0.5 * lib.speed * lib.dt) * s,
        sdf=m.sdf,
        res=int(m.resolution),
        boxes=m.obstacles,
        speed=v * s,
        wheelbase=scenario.vehicle.wheelbase * s,
        period=scenario.mpc.replan_period_s,
        goal_tol=scenario.mpc.goal_tolerance * s,
        extra=extra,
        regions=regions,
        region_speed=speeds,
        region_penalty=penalties,
        dt=float(lib.dt),
        reach=float(np.sqrt(lib.poses[:, :, 0] ** 2 + lib.poses[:, :, 1] ** 2).max()) * s,
        width=float(m.width),
        height=float(m.height),
        edges=edges,
        offsets=offsets,
        pbox=m.polygon_bounds,
        scale=float(s),
        ref_gap=_gap(ref.points),
    )


def _gap(points: np.ndarray) -> float:
    """An upper bound of the distance between consecutive points (0 for one point)."""
    if len(points) < 2:
        return 0.0
    return float(np.sqrt((np.diff(points, axis=0) ** 2).sum(axis=1)).max()) * (1.0 + 1e-9)



class MpcEngine:
    """Sampling-based MPC on one world: sample -> evaluate -> argmin.

    Parameters
    ----------
    world : World
    scenario : Scenario
        Supplies the vehicle, the cost model and the agent's capacity ``mpc.c``.

    Examples
    --------
    >>> from emcsim import Scenario, make_world
    >>> sc = Scenario()
    >>> eng = MpcEngine(make_world(160, sc), sc)
    >>> best, cost, blind, costs = eng.plan(eng.world.start_pose, np.arange(10),
    ...                                     return_costs=True)
    >>> bool(cost == costs.min())
    True
    """

    def __init__(self, world: World, scenario: Scenario) -> None:
        if not isinstance(world, World):
            raise TypeError(f"world: a {type(world).__name__} is not a World; allowed: a World "
                            "(make_world(map_id, scenario))")
        if not isinstance(scenario, Scenario):
            raise TypeError(f"scenario: a {type(scenario).__name__} is not a Scenario; "
                            "allowed: a Scenario")
        self.world = world
        self.scenario = scenario
        self.arrays = engine_arrays(world, scenario)
        self.K = world.library.K
        self._scratch = make_scratch(world.library.H, self.K)
        # the same arrays behind one reference each: a call unboxes two objects instead of
        # the 34 fields of the arrays and the 7 of the scratch (about 3 us a call)
        self._refs = engine_ref(self.arrays), scratch_ref(self._scratch)

    def plan(self, pose: np.ndarray, indices: np.ndarray | None = None, *,
             count: int | None = None, rng: np.random.Generator | None = None,
             return_costs: bool = False) -> tuple:
        """Evaluate sampled primitives at ``pose`` and return the best.

        Parameters
        ----------
        pose : array_like, shape (3,)
            ``(x, y, theta)``, map units.
        indices : ndarray of int, shape (B,), optional
            The sampled primitive indices.
        count : int, optional
            Instead of ``indices``: draw ``count`` uniform samples from ``rng``.
        rng : numpy.random.Generator, optional
            Required with ``count``.
        return_costs : bool
            Also return the predicted cost of every sample, shape (B,).

        Returns
        -------
        best : int
            Primitive index of the least-cost sample.
        cost : float
            Its predicted cost.
        blind : bool
            Whether every sample collides.
        costs : ndarray, shape (B,)
            Only with ``return_costs``.
        """
        try:
            pose = np.asarray(pose, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(f"pose: {pose!r} is not allowed; allowed: (x, y, theta), three "
                            "finite numbers") from None
        if pose.shape != (3,) or not np.isfinite(pose).all():
            raise ValueError(f"pose: {pose!r} is not allowed; allowed: (x, y, theta), three "
                             "finite numbers")
        check_bool("return_costs", return_costs)
        if indices is None:
            if count is None or rng is None:
                raise ValueError("indices: missing; allowed: an index array, or count= and rng=")
            check_int("count", count, 1, 10**7)
            if not isinstance(rng, np.random.Generator):
                raise TypeError(f"rng: a {type(rng).__name__} is not a numpy Generator; "
                                "allowed: e.g. emcsim.rng.stream(seed, 'agent', 0)")
            indices = uniform_indices(rng.random(count), self.K)
        try:
            idx = np.ascontiguousarray(indices, dtype=np.int64)
        except (TypeError, ValueError, OverflowError):
            raise TypeError(f"indices: {type(indices).__name__} is not an array of integers; "
                            f"allowed: a non-empty 1-D array of values in [0, {self.K})") \
                from None
        if idx.ndim != 1 or idx.size == 0 or idx.min() < 0 or idx.max() >= self.K:
            raise ValueError(f"indices: {idx!r} is not allowed; allowed: a non-empty 1-D array "
                             f"of values in [0, {self.K})")
        ref, sc_ref = self._refs
        sc = self._scratch
        if idx.size > self.K:
            sc = make_scratch(self.world.library.H, idx.size)
            sc_ref = scratch_ref(sc)
        x, y, th = (float(v) for v in pose)
        s = self.arrays.scale  # the pose in map units, the engine in its frame
        best, cost, blind = plan_tick(ref, x * s, y * s, th, idx, sc_ref)
        if return_costs:
            return int(best), float(cost), bool(blind), sc.costs[: idx.size].copy()
        return int(best), float(cost), bool(blind)
