"""The flat per-episode record and the optional per-tick trace."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["EpisodeResult", "EpisodeTrace", "REASONS"]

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
    """

    poses: np.ndarray
    chosen: np.ndarray
    step_cost: np.ndarray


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
    trace: EpisodeTrace | None = dataclasses.field(default=None, compare=False, repr=False)

    def record(self) -> dict[str, Any]:
        """The flat record as a dict (trace excluded)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "trace"}
        return d
