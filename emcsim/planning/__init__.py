"""The capacity planner (paper IV-E / V-B5): the fewest edge servers N meeting an SLA.

Its modules, each one concept:

- :mod:`emcsim.planning.verdict`: the SLA, the schedule of replications, a cell's decision;
- :mod:`emcsim.planning.search`: the grid and the search over N (:func:`plan_capacity`);
- :mod:`emcsim.planning.result`: what a plan answers (:class:`PlanResult`), as text and JSON;
- :mod:`emcsim.planning.evaluators`: running its episodes into a result store, on workers;
- :mod:`emcsim.planning.report`: the plan as a Markdown report.

The planner reads :mod:`emcsim.experiments` (sweeps, stores, statistics); nothing there
imports it. The public names below are imported on first use (PEP 562), as in
:mod:`emcsim`. Until release 0.2 the old paths (``emcsim.experiments.sla``, ``.verdict``,
``.plan_result``, ``.plan_eval``, ``.plan_report``) still work, with a
:class:`DeprecationWarning`.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: public name -> the module that defines it
_SOURCES = {
    "SLA": "emcsim.planning.verdict",
    "Schedule": "emcsim.planning.verdict",
    "Decision": "emcsim.planning.verdict",
    "judge": "emcsim.planning.verdict",
    "plan_capacity": "emcsim.planning.search",
    "PlanGrid": "emcsim.planning.search",
    "Request": "emcsim.planning.search",
    "LocalEvaluator": "emcsim.planning.search",
    "PlanResult": "emcsim.planning.result",
    "LoadAnswer": "emcsim.planning.result",
    "CellPlan": "emcsim.planning.result",
    "Load": "emcsim.planning.result",
    "StoreEvaluator": "emcsim.planning.evaluators",
    "plan_report": "emcsim.planning.report",
}

__all__ = [
    "CellPlan",
    "Decision",
    "Load",
    "LoadAnswer",
    "LocalEvaluator",
    "PlanGrid",
    "PlanResult",
    "Request",
    "SLA",
    "Schedule",
    "StoreEvaluator",
    "judge",
    "plan_capacity",
    "plan_report",
]

if TYPE_CHECKING:
    from emcsim.planning.evaluators import StoreEvaluator
    from emcsim.planning.report import plan_report
    from emcsim.planning.result import CellPlan, Load, LoadAnswer, PlanResult
    from emcsim.planning.search import LocalEvaluator, PlanGrid, Request, plan_capacity
    from emcsim.planning.verdict import SLA, Decision, Schedule, judge


def __getattr__(name: str) -> Any:
    source = _SOURCES.get(name)
    if source is None:
        raise AttributeError(f"module 'emcsim.planning' has no attribute {name!r}")
    value = getattr(importlib.import_module(source), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_SOURCES})
