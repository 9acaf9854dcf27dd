"""The flat per-episode record and the optional per-tick trace."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["EpisodeResult", "EpisodeTrace", "NetworkCounters", "REASONS", "RECORD_FIELDS"]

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
        r = np.asarray(self.rtts)
        return {
            "replies_in_time": self.replies, "uplink_lost": self.uplink_lost,
            "uplink_late": self.uplink_late, "queue_wait_misses": self.queue_wait,
            "no_window_misses": self.no_window, "downlink_lost": self.downlink_lost,
            "downlink_late": self.downlink_late, "unavailable_server_ticks": self.unavailable,
            "ticks_with_reply": self.ticks_with_reply, "edge_samples": self.edge_samples,
            "rtt_mean_s": float(r.mean()) if r.size else float("nan"),
            "rtt_p99_s": float(np.quantile(r, 0.99)) if r.size else float("nan"),
        }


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
    trace: EpisodeTrace | None = dataclasses.field(default=None, compare=False, repr=False)

    def record(self) -> dict[str, Any]:
        """The flat record as a dict (trace excluded)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "trace"}
        return d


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
}
