"""The flat per-episode record and the optional per-tick trace."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["CAR_FIELDS", "FLEET_FIELDS", "CarResult", "EpisodeResult", "EpisodeTrace",
           "NetworkCounters", "REASONS", "RECORD_FIELDS", "fleet_defaults", "fleet_summary"]

REASONS = ("reached", "collision", "timeout")


@dataclass(frozen=True)
class EpisodeTrace:
    """Per-tick trace of an episode (for figures), ``n`` executed ticks.

    Attributes
    ----------
    poses : ndarray, shape (n + 1, 3)
        Executed poses, start included.
    chosen : ndarray, shape (n,)
        Executed primitive index per tick.
    step_cost : ndarray, shape (n,)
        True per-step cost C(s_t, a_t).
    server_requests, server_replies : ndarray, shape (N,), optional
        E-MPC only: requests sent to and in-time replies received from each server.
    replies_per_tick : ndarray, shape (n,), optional
        E-MPC only: in-time replies at each tick.
    """

    poses: np.ndarray
    chosen: np.ndarray
    step_cost: np.ndarray
    server_requests: np.ndarray | None = None
    server_replies: np.ndarray | None = None
    replies_per_tick: np.ndarray | None = None


@dataclass
class NetworkCounters:
    """Request outcomes of an E-MPC episode, by cause."""

    requests: int = 0
    replies: int = 0
    uplink_lost: int = 0
    uplink_late: int = 0
    queue_wait: int = 0
    no_window: int = 0
    downlink_lost: int = 0
    downlink_late: int = 0
    unavailable: int = 0
    ticks_with_reply: int = 0
    edge_samples: int = 0
    rtts: list[float] = dataclasses.field(default_factory=list)

    def fields(self) -> dict[str, float]:
        """The flat result fields these counters fill."""
        r = np.array(self.rtts, dtype=np.float64)  # (the dtype known: half the time)
        return {
            "replies_in_time": self.replies, "uplink_lost": self.uplink_lost,
            "uplink_late": self.uplink_late, "queue_wait_misses": self.queue_wait,
            "no_window_misses": self.no_window, "downlink_lost": self.downlink_lost,
            "downlink_late": self.downlink_late, "unavailable_server_ticks": self.unavailable,
            "ticks_with_reply": self.ticks_with_reply, "edge_samples": self.edge_samples,
            "rtt_mean_s": float(r.mean()) if r.size else float("nan"),
            "rtt_p99_s": quantile_linear(r, 0.99) if r.size else float("nan"),
        }


def quantile_linear(r: np.ndarray, q: float) -> float:
    """``np.quantile(r, q)`` (its default method, ``"linear"``) of a non-empty 1-D float64
    array, the same float: numpy's own steps (the virtual index, its bounds, the partition
    at the same positions, the interpolation from whichever end is nearer, NaN when ``r``
    holds one), without the generic function's argument handling (about 60 of its 75 us
    on 3,000 values). Tested against ``np.quantile``."""
    n = r.shape[0]
    v = (n - 1) * q
    if math.isnan(v) or v >= n - 1:  # numpy: index -1, the largest value
        lo = hi = -1
    elif v < 0:
        lo = hi = 0
    else:
        lo = math.floor(v)
        hi = lo + 1
    part = np.partition(r, np.unique(np.array([0, -1, lo, hi]) % n))
    if math.isnan(part[-1]):  # NaN sorts last: numpy's answer is NaN
        return math.nan
    a, b = float(part[lo]), float(part[hi])
    t = v - lo
    d = b - a
    return b - d * (1 - t) if t >= 0.5 else a + d * t


@dataclass(frozen=True)
class CarResult:
    """One car of an episode (a row of the store's ``cars`` table).

    Attributes
    ----------
    car : int
        The car's index in the episode, in order of entry (car 0 is the tagged car, whose
        record is the episode's own fields).
    route : str
        The district route it drove, ``"od"`` for its own origin-destination pair on a
        seeded map, or ``""`` for the map's one route.
    origin_x, origin_y, destination_x, destination_y : float
        Its origin and destination, map units.
    entry_s : float
        When it entered (its first replan tick), s after the episode's start.
    valid, reason, ticks, cost_to_go, path_length, blind_spot_ticks, min_clearance
        As in :class:`EpisodeResult`, for this car.
    replies_in_time, edge_samples : int
        In-time edge replies and the samples they carried (0 for standard MPC).
    """

    car: int
    route: str
    origin_x: float
    origin_y: float
    destination_x: float
    destination_y: float
    entry_s: float
    valid: bool
    reason: str
    ticks: int
    cost_to_go: float
    path_length: float
    blind_spot_ticks: int
    min_clearance: float
    replies_in_time: int = 0
    edge_samples: int = 0

    @property
    def edge_samples_per_tick(self) -> float:
        """Edge samples per executed tick (0 for a car that executed none)."""
        return self.edge_samples / self.ticks if self.ticks else 0.0

    def record(self) -> dict[str, Any]:
        """The car's row as a dict (``edge_samples_per_tick`` included)."""
        d = dataclasses.asdict(self)
        d["edge_samples_per_tick"] = self.edge_samples_per_tick
        return d


def fleet_summary(cars: Sequence[CarResult]) -> dict[str, Any]:
    """The fleet fields of an episode from its cars (:data:`FLEET_FIELDS`).

    Costs are over the cars that reached their destination (a failed car's cost-to-go
    stops where it failed, so it is not comparable); NaN when none did. ``fleet_cost_p95``
    is numpy's linear-interpolation quantile. ``fleet_pof`` is the share of cars that
    failed; ``fleet_edge_samples_per_tick`` the mean over cars of each car's edge samples
    per tick.
    """
    n = len(cars)
    costs = np.array([c.cost_to_go for c in cars if c.valid], dtype=np.float64)
    failed = sum(not c.valid for c in cars)
    nan = float("nan")
    return {
        "fleet_cars": n,
        "fleet_failed": failed,
        "fleet_pof": failed / n if n else nan,
        "fleet_cost_mean": float(costs.mean()) if costs.size else nan,
        "fleet_cost_p95": quantile_linear(costs, 0.95) if costs.size else nan,
        "fleet_cost_worst": float(costs.max()) if costs.size else nan,
        "fleet_edge_samples_per_tick": (float(np.mean([c.edge_samples_per_tick for c in cars]))
                                        if n else nan),
    }


def fleet_defaults(record: dict[str, Any]) -> dict[str, Any]:
    """A stored record with its fleet fields: a record from before fleets (no
    ``fleet_cars`` key) is the one car it describes."""
    if "fleet_cars" in record:
        return record
    valid = bool(record.get("valid"))
    cost = float(record.get("cost_to_go", float("nan"))) if valid else float("nan")
    ticks = int(record.get("ticks", 0) or 0)
    edge = int(record.get("edge_samples", 0) or 0)
    return {**record, "fleet_cars": 1, "fleet_failed": int(not valid),
            "fleet_pof": float(not valid), "fleet_cost_mean": cost, "fleet_cost_p95": cost,
            "fleet_cost_worst": cost,
            "fleet_edge_samples_per_tick": edge / ticks if ticks else 0.0}


@dataclass(frozen=True)
class EpisodeResult:
    """One episode as a flat record (one row of the store).

    Attributes
    ----------
    scenario_hash : str
        :attr:`emcsim.config.Scenario.content_hash`.
    map_id, seed : int
        Map and replication seed.
    controller : str
        ``"mpc"`` or ``"empc"``.
    valid : bool
        Destination reached without collision.
    reason : str
        ``"reached"``, ``"collision"`` or ``"timeout"``.
    ticks : int
        Replan periods executed.
    cost_to_go : float
        Sum of the true per-step costs of the executed actions.
    path_length : float
        Driven distance, map units.
    blind_spot_ticks : int
        Ticks at which every considered candidate collided.
    min_clearance : float
        Smallest exact distance to an obstacle or wall, map units.
    samples_evaluated : int
        Primitive evaluations by the agent (and, for E-MPC, the edge).
    generator_version : int
        Map generator version.
    ticks_icy, ticks_mud : int
        Executed ticks that ended inside an icy / mud region.
    replies_in_time ... rtt_p99_s
        E-MPC network outcomes (zero / NaN for standard MPC): replies received in time;
        requests lost or late by cause (uplink lost, uplink too late for the compute
        window, queue wait left no processor time, processor time too short for one
        sample, downlink lost, downlink after the deadline); reachable servers that were
        unavailable, summed over ticks; ticks with at least one in-time reply; samples
        contributed by the edge; round-trip time of in-time replies, mean and 99th
        percentile, s.
    fleet_cars ... fleet_edge_samples_per_tick
        The fleet (every car that drove, :attr:`cars`; the fields above are car 0's):
        :func:`fleet_summary`.
    cars : tuple of CarResult
        Every car's own record, car 0 first (not part of :meth:`record`; a store keeps them
        in its ``cars`` table).
    """

    scenario_hash: str
    map_id: int
    seed: int
    controller: str
    valid: bool
    reason: str
    ticks: int
    cost_to_go: float
    path_length: float
    blind_spot_ticks: int
    min_clearance: float
    samples_evaluated: int
    generator_version: int
    ticks_icy: int = 0
    ticks_mud: int = 0
    replies_in_time: int = 0
    uplink_lost: int = 0
    uplink_late: int = 0
    queue_wait_misses: int = 0
    no_window_misses: int = 0
    downlink_lost: int = 0
    downlink_late: int = 0
    unavailable_server_ticks: int = 0
    ticks_with_reply: int = 0
    edge_samples: int = 0
    rtt_mean_s: float = float("nan")
    rtt_p99_s: float = float("nan")
    fleet_cars: int = 1
    fleet_failed: int = 0
    fleet_pof: float = 0.0
    fleet_cost_mean: float = float("nan")
    fleet_cost_p95: float = float("nan")
    fleet_cost_worst: float = float("nan")
    fleet_edge_samples_per_tick: float = 0.0
    trace: EpisodeTrace | None = dataclasses.field(default=None, compare=False, repr=False)
    cars: tuple[CarResult, ...] = dataclasses.field(default=(), compare=False, repr=False)

    def record(self) -> dict[str, Any]:
        """The flat record as a dict (trace and cars excluded)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if f.name not in ("trace", "cars")}


#: The record's schema: field -> (unit, meaning), in record order. The data dictionary of
#: exported results (``docs/results-columns.md``, :mod:`emcsim.experiments.columns`) is
#: generated from it; ``tests/test_results_columns.py`` checks that it names every field.
#: Lengths are map units (1 map unit = 10 m; a scenario in metres is converted once on the
#: way in), times seconds, a tick one replan period ``mpc.replan_period_s`` (10 ms by
#: default).
RECORD_FIELDS: dict[str, tuple[str, str]] = {
    "scenario_hash": ("-", "content hash of the cell scenario the episode ran"),
    "map_id": ("-", "map seed (world.map_id)"),
    "seed": ("-", "replication seed"),
    "controller": ("-", "'mpc' (standard MPC) or 'empc' (edge-assisted MPC)"),
    "valid": ("bool", "destination reached without collision"),
    "reason": ("-", "how the episode ended: 'reached', 'collision' or 'timeout'"),
    "ticks": ("ticks", "replan periods executed (one tick = mpc.replan_period_s, 10 ms by "
                       "default)"),
    "cost_to_go": ("- (cost units)", "sum of the true per-step costs C(s, a) = w^T f of the "
                                     "executed actions (dimensionless)"),
    "path_length": ("map units", "distance driven (1 map unit = 10 m)"),
    "blind_spot_ticks": ("ticks", "ticks at which every considered candidate collided"),
    "min_clearance": ("map units", "smallest exact distance to an obstacle or wall"),
    "samples_evaluated": ("samples", "primitive evaluations by the agent (and, for E-MPC, "
                                     "the edge)"),
    "generator_version": ("-", "version of the map generator"),
    "ticks_icy": ("ticks", "executed ticks that ended inside an icy region"),
    "ticks_mud": ("ticks", "executed ticks that ended inside a mud region"),
    "replies_in_time": ("replies", "edge replies received before the deadline (E-MPC; 0 "
                                   "for MPC)"),
    "uplink_lost": ("requests", "requests lost on the uplink"),
    "uplink_late": ("requests", "requests whose uplink arrived too late for the compute "
                                "window"),
    "queue_wait_misses": ("requests", "requests whose queue wait left no processor time"),
    "no_window_misses": ("requests", "requests whose processor time was too short for one "
                                     "sample"),
    "downlink_lost": ("replies", "replies lost on the downlink"),
    "downlink_late": ("replies", "replies that arrived after the deadline"),
    "unavailable_server_ticks": ("server-ticks", "reachable servers that were unavailable, "
                                                 "summed over ticks"),
    "ticks_with_reply": ("ticks", "ticks with at least one in-time reply"),
    "edge_samples": ("samples", "samples contributed by the edge"),
    "rtt_mean_s": ("s", "mean round-trip time of in-time replies (NaN without replies)"),
    "rtt_p99_s": ("s", "99th percentile of the round-trip time of in-time replies (NaN "
                       "without replies)"),
    "fleet_cars": ("cars", "cars that drove in the episode (1: the paper's single car); the "
                           "fields above are car 0's, the tagged car"),
    "fleet_failed": ("cars", "cars that did not reach their destination (collision or "
                             "timeout)"),
    "fleet_pof": ("-", "share of the episode's cars that failed, fleet_failed / fleet_cars"),
    "fleet_cost_mean": ("- (cost units)", "mean cost-to-go over the cars that reached their "
                                          "destination (NaN if none did)"),
    "fleet_cost_p95": ("- (cost units)", "95th percentile (linear) of the cost-to-go over the "
                                         "cars that reached their destination"),
    "fleet_cost_worst": ("- (cost units)", "largest cost-to-go of a car that reached its "
                                           "destination"),
    "fleet_edge_samples_per_tick": ("samples/tick", "mean over the cars of each car's edge "
                                                    "samples per executed tick"),
}

#: The fleet fields of a record (:func:`fleet_summary`).
FLEET_FIELDS = tuple(k for k in RECORD_FIELDS if k.startswith("fleet_"))

#: A car's row (:meth:`CarResult.record`): field -> (unit, meaning).
CAR_FIELDS: dict[str, tuple[str, str]] = {
    "car": ("-", "the car's index in its episode, in order of entry (0: the tagged car)"),
    "route": ("-", "the district route it drove; 'od' for its own origin-destination pair "
                   "on a seeded map; '' for the map's one route"),
    "origin_x": ("map units", "x of its origin"),
    "origin_y": ("map units", "y of its origin"),
    "destination_x": ("map units", "x of its destination"),
    "destination_y": ("map units", "y of its destination"),
    "entry_s": ("s", "when it entered (its first replan tick), after the episode's start"),
    "valid": ("bool", "destination reached without collision"),
    "reason": ("-", "how it ended: 'reached', 'collision' or 'timeout'"),
    "ticks": ("ticks", "replan periods it executed"),
    "cost_to_go": ("- (cost units)", "sum of the true per-step costs of its executed actions"),
    "path_length": ("map units", "distance it drove"),
    "blind_spot_ticks": ("ticks", "ticks at which every candidate it considered collided"),
    "min_clearance": ("map units", "its smallest exact distance to an obstacle or wall"),
    "replies_in_time": ("replies", "edge replies it received before its deadlines"),
    "edge_samples": ("samples", "samples the edge contributed to it"),
    "edge_samples_per_tick": ("samples/tick", "edge_samples / ticks"),
}
