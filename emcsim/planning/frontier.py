"""The search over one load's candidates and the answer its decided cells give.

**The search** (:func:`next_probes`, one call per round, a function of the decisions so
far, so a resumed plan takes the same path): the largest candidate first (what the best
configuration reaches; if it is decided infeasible the load's answer is "none", because
feasibility is assumed monotone in N), then galloping from the smallest (index 0, 1, 3,
7, ...) until a probe meets the SLA, then bisection between it and the last probe that did
not, which ends with the neighbour below the answer evaluated. ``strategy="grid"``
evaluates every candidate instead.

**The answer** (:func:`answer_of`) of a load, from its evaluated cells:

- ``high``: the fewest evaluated N from which every larger evaluated N is decided
  feasible;
- ``answer`` (N*): the same with "meets" for "feasible", where a cell within tolerance
  whose estimate meets the limit meets when the user counts tolerance as meeting
  (``within="meets"``); else N* is ``high``;
- ``low``: the candidate above the largest N decided infeasible below N* (the smallest
  candidate when there is none).

If every claim of the decided cells is true (probability at least the plan's confidence,
:mod:`emcsim.planning.spending`) and feasibility is monotone in N, the fewest candidate
meeting the SLA lies in ``[low, high]``: it is at most ``high`` (feasible there) and above
every infeasible N. ``high`` is None when no evaluated N is decided feasible (the fewest N
may be above the grid); ``low`` and ``high`` are None when the largest candidate is
decided infeasible (status ``"none"``). The status is ``"met"`` with an N*, ``"none"``,
or ``"undecided"`` (no N* and the largest candidate not decided infeasible).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

from emcsim.planning.verdict import FEASIBLE, INFEASIBLE, TOLERANCE, UNDECIDED

__all__ = ["Frontier", "answer_of", "next_probes"]


class Frontier(NamedTuple):
    """A load's answer: N*, the interval ``[low, high]`` for the fewest N meeting the SLA,
    the status and the contradictions of monotonicity ``(feasible N, larger infeasible
    N)``."""

    answer: int | None
    low: int | None
    high: int | None
    status: str
    contradictions: tuple[tuple[int, int], ...]


def _meets(decisions: Mapping[int, str], estimates: Mapping[int, bool], within: str):
    def meets(i: int) -> bool:
        d = decisions[i]
        return d == FEASIBLE or (within == "meets" and d == TOLERANCE and
                                 bool(estimates.get(i, False)))
    return meets


def _fewest(idx: Sequence[int], ok) -> int | None:
    """The fewest index from which every larger evaluated index is ``ok``."""
    out = None
    for i in reversed(idx):
        if not ok(i):
            break
        out = i
    return out


def answer_of(decisions: Mapping[int, str], ns: Sequence[int],
              estimates: Mapping[int, bool] | None = None, within: str = "fails") -> Frontier:
    """The answer of one load's evaluated cells (index -> decision; ``estimates``: index
    -> the estimate meets the limit); see the module docstring."""
    est = estimates or {}
    idx = sorted(decisions)
    k = len(ns)
    meets = _meets(decisions, est, within)
    hi = _fewest(idx, lambda i: decisions[i] == FEASIBLE)
    ans = _fewest(idx, meets)
    bad = tuple((ns[a], ns[b]) for a in idx for b in idx
                if a < b and decisions[a] == FEASIBLE and decisions[b] == INFEASIBLE)
    if decisions.get(k - 1) == INFEASIBLE and ans is None:
        return Frontier(None, None, None, "none", bad)
    top = ans if ans is not None else k
    fails = [i for i in idx if i < top and decisions[i] == INFEASIBLE]
    low = ns[fails[-1] + 1] if fails else ns[0]
    return Frontier(None if ans is None else ns[ans], low, None if hi is None else ns[hi],
                    "met" if ans is not None else UNDECIDED, bad)


def next_probes(k: int, decisions: Mapping[int, str], estimates: Mapping[int, bool] | None = None,
                within: str = "fails", strategy: str = "gallop") -> list[int]:
    """The candidates to evaluate next (empty: the load is done); see the module
    docstring. ``decisions`` holds the resolved cells."""
    if strategy == "grid":
        return [i for i in range(k) if i not in decisions]
    meets = _meets(decisions, estimates or {}, within)
    if k - 1 not in decisions:
        return [k - 1]
    if decisions[k - 1] == INFEASIBLE:
        return []
    g, step = 0, 1
    while g < k - 1:
        if g not in decisions:
            return [g]
        if meets(g):
            break
        g, step = g + step, 2 * step
    idx = sorted(decisions)
    hi = _fewest(idx, meets)
    if hi is None:
        return []
    below = [i for i in idx if i < hi and not meets(i)]
    lo = below[-1] if below else -1
    return [(lo + hi) // 2] if hi - lo > 1 else []
