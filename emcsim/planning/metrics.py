"""What an SLA reads from an episode record: a cost and failures, of the tagged car or of
the fleet (issue 19: ``--fleet-metric mean|p95|worst|car0``).

An episode record (:class:`~emcsim.sim.result.EpisodeResult`, a stored record, or any
object with the attributes) describes the tagged car 0 in ``valid`` and ``cost_to_go``
and, from the fleet work on, every car that drove in ``fleet_cars``, ``fleet_failed``,
``fleet_cost_mean``, ``fleet_cost_p95`` and ``fleet_cost_worst`` (the cost statistics
over the cars that reached; NaN when none did). A record without the fleet fields (stored
before them, or a synthetic one) is one car's episode: car 0 is the fleet
(``/work/notes/contracts.md``; :func:`emcsim.sim.result.fleet_defaults` where it exists).

- :func:`episode_cost`: the metric's cost of the episode, NaN when it has none (car 0
  failed; no car reached);
- :func:`episode_failures`: ``(failed, cars)``, the car-trips that failed and drove
  (car 0 only: ``(not valid, 1)``);
- :func:`default_metric`: ``"mean"`` when more than one car drives somewhere in the plan,
  else ``"car0"`` (the same thing for one car).
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["FLEET_METRICS", "default_metric", "episode_cost", "episode_failures",
           "metric_label"]

#: the SLA's views of an episode: the fleet's mean, 95th percentile and worst car cost
#: (with the share of cars failed), or the tagged car 0 alone
FLEET_METRICS = ("mean", "p95", "worst", "car0")

_FIELD = {"mean": "fleet_cost_mean", "p95": "fleet_cost_p95", "worst": "fleet_cost_worst"}


def _get(rec: Any, name: str, default: Any = None) -> Any:
    if isinstance(rec, dict):
        return rec.get(name, default)
    return getattr(rec, name, default)


def _car0_cost(rec: Any) -> float:
    return float(_get(rec, "cost_to_go")) if _get(rec, "valid") else math.nan


def episode_cost(rec: Any, metric: str) -> float:
    """The episode's cost under ``metric`` (NaN: none; see the module docstring)."""
    if metric == "car0" or _get(rec, "fleet_cars") is None:
        return _car0_cost(rec)
    v = _get(rec, _FIELD[metric])
    return math.nan if v is None else float(v)


def episode_failures(rec: Any, metric: str) -> tuple[int, int]:
    """``(failed, cars)`` of the episode under ``metric``."""
    cars = _get(rec, "fleet_cars")
    if metric == "car0" or cars is None:
        return int(not _get(rec, "valid")), 1
    return int(_get(rec, "fleet_failed")), int(cars)


def default_metric(cars: int) -> str:
    """``"mean"`` when ``cars`` (the most cars any load of the plan drives) exceeds one,
    else ``"car0"``."""
    return "mean" if cars > 1 else "car0"


def metric_label(metric: str) -> str:
    """``the fleet's mean cost-to-go`` ... ``car 0's cost-to-go``."""
    return {"mean": "mean cost-to-go over the fleet's cars",
            "p95": "95th-percentile cost-to-go over the fleet's cars",
            "worst": "worst car's cost-to-go",
            "car0": "car 0's cost-to-go"}[metric]
