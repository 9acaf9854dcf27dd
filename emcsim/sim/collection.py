"""A collection run as a history reads it (paper IV-D2): the few fields of an episode result
and its trace that :func:`emcsim.control.priors.collect_history` uses.

A sweep's workers return their collection runs in this form
(:mod:`emcsim.experiments.prepare`): a few kilobytes a run instead of the whole result and
trace, and a module that loads neither numba nor the kernels, so the driver that receives
them stays small.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

__all__ = ["CollectionRun", "CollectionTrace", "collection_run"]


class CollectionTrace(NamedTuple):
    """What a history reads of a collection run's trace."""

    #: ``(ticks + 1, 3)`` float64: the pose (x, y, heading) at every tick and the last one.
    poses: np.ndarray
    #: ``(ticks,)``: the executed primitive of every tick.
    chosen: np.ndarray


class CollectionRun(NamedTuple):
    """A collection run as :func:`~emcsim.control.priors.collect_history` reads it: the
    fields of its :class:`~emcsim.sim.result.EpisodeResult`, the trace's poses and chosen
    primitives (``trace``; None for an invalid run, which a history never uses)."""

    valid: bool
    cost_to_go: float
    map_id: int
    generator_version: int
    scenario_hash: str
    seed: int
    trace: CollectionTrace | None


def collection_run(result: Any) -> CollectionRun:
    """The :class:`CollectionRun` of a traced episode result."""
    tr = result.trace if result.valid else None
    return CollectionRun(result.valid, result.cost_to_go, result.map_id,
                         result.generator_version, result.scenario_hash, result.seed,
                         None if tr is None else CollectionTrace(tr.poses, tr.chosen))
