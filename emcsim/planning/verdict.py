"""A cell's verdict against a service level (paper IV-E / V-B5): the SLA, the schedule of
replications, and what one look at a cell's episodes decides.

**The SLA** (:class:`SLA`) bounds E-MPC's cost (optional) and its probability of failure
(optional; at least one of the two). The cost forms, each a constraint ``theta <= 0`` on
a linear contrast of controllers' means over common seeds:

- ``max_cost X``: ``theta = E - X``;
- ``relative_cost r``: ``theta = E - r M`` (M: standard MPC on the same map and seeds);
- ``relative_gain G``: E-MPC closes at least the fraction G of the gap between standard
  MPC and a rich local reference (MPC with ``c = reference_c``), ``(M - E) / (M - Ref) >=
  G``, i.e. ``theta = E - (1 - G) M - G Ref``.

E, M and Ref are the means over each controller's valid episodes of the SLA's metric
(:mod:`emcsim.planning.metrics`: car 0, or the fleet's mean, p95 or worst car).

**One look** (:func:`look`) turns a constraint's interval ``[low, high]`` for ``theta``
(or for the PoF minus its limit) into a decision:

- ``feasible`` when ``high <= 0``; ``infeasible`` when ``low > 0``;
- ``within tolerance`` when it holds 0 but no more than ``eps`` on either side of its
  estimate (certain at a test's bound, :mod:`emcsim.planning.spending`): the value is then
  within ``2 eps`` of the limit, and within ``eps`` on the side of its estimate;
- else the cell goes on (``undecided`` when a hard cap stops it).

A cell is infeasible when one constraint is, feasible when all are, within tolerance when
all are decided and one is within tolerance. The planner that searches N with these
verdicts is :mod:`emcsim.planning.search`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from emcsim.config import ConfigError
from emcsim.experiments.stats import Interval, mean_ci, wilson
from emcsim.planning.metrics import FLEET_METRICS
from emcsim.planning.spending import Tolerance

__all__ = ["FEASIBLE", "INFEASIBLE", "OPEN", "TOLERANCE", "UNDECIDED", "SLA", "Decision",
           "Schedule", "judge", "look", "required_replications"]

FEASIBLE, INFEASIBLE, UNDECIDED = "feasible", "infeasible", "undecided"
#: a cell whose interval holds the limit within the tolerance
TOLERANCE = "within tolerance"
#: a constraint still gaining replications
OPEN = "open"

WITHIN = ("fails", "meets")


def _number(name: str, v: object, lo: float, hi: float, allowed: str, *, open_lo: bool = False,
            open_hi: bool = False) -> None:
    ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and \
        (lo < v if open_lo else lo <= v) and (v < hi if open_hi else v <= hi)
    if not ok:
        raise ConfigError(f"{name}: {v!r} is out of range; allowed: {allowed}")


@dataclass(frozen=True)
class SLA:
    """Service-level thresholds and how they are decided (bad values raise
    :class:`~emcsim.config.ConfigError`).

    Parameters
    ----------
    max_cost, max_pof, relative_cost, relative_gain : float, optional
        The limits (module docstring); at least one.
    confidence : float
        The chance that each load's answer is right (its interval holds the fewest N
        meeting the SLA).
    reference_c : int
        The rich reference's local samples per replan period (``relative_gain``).
    tolerance, pof_tolerance : Tolerance
        The indifference zones of the cost forms and of the PoF (default 1 % of the cost
        limit, 10 % of the PoF limit).
    within_tolerance : {"fails", "meets"}
        Whether a cell within tolerance whose estimate meets the limit counts as meeting
        the SLA (default: it does not).
    fleet_metric : {"mean", "p95", "worst", "car0"}
        What the SLA reads of an episode.
    """

    max_cost: float | None
    max_pof: float | None
    relative_cost: float | None = None
    confidence: float = 0.95
    relative_gain: float | None = None
    reference_c: int = 1000
    tolerance: Tolerance = field(default_factory=lambda: Tolerance(0.01))
    pof_tolerance: Tolerance = field(default_factory=lambda: Tolerance(0.1))
    within_tolerance: str = "fails"
    fleet_metric: str = "car0"

    def __post_init__(self) -> None:
        if all(v is None for v in (self.max_cost, self.relative_cost, self.relative_gain,
                                   self.max_pof)):
            raise ConfigError("max_cost, relative_cost, relative_gain, max_pof: none is "
                              "given; allowed: at least one limit")
        for name, hi in (("max_cost", math.inf), ("relative_cost", math.inf)):
            if getattr(self, name) is not None:
                _number(name, getattr(self, name), 0, hi, "a finite number >= 0")
        if self.relative_gain is not None:
            _number("relative_gain", self.relative_gain, 0, 1, "a number in (0, 1]",
                    open_lo=True)
        if self.max_pof is not None:
            _number("max_pof", self.max_pof, 0, 1, "a number in [0, 1]")
        _number("confidence", self.confidence, 0, 1, "a number in (0, 1)", open_lo=True,
                open_hi=True)
        if type(self.reference_c) is not int or not 1 <= self.reference_c <= 100000:
            raise ConfigError(f"reference_c: {self.reference_c!r} is not allowed; allowed: "
                              "an integer in [1, 100000]")
        if self.within_tolerance not in WITHIN:
            raise ConfigError(f"within_tolerance: {self.within_tolerance!r} is not allowed; "
                              "allowed: 'fails', 'meets'")
        if self.fleet_metric not in FLEET_METRICS:
            raise ConfigError(f"fleet_metric: {self.fleet_metric!r} is not allowed; "
                              "allowed: " + ", ".join(repr(m) for m in FLEET_METRICS))

    @property
    def cost_forms(self) -> list[tuple[str, float]]:
        """The cost constraints: ``("cost", X)``, ``("relative", r)``, ``("gain", G)``."""
        return [(k, v) for k, v in (("cost", self.max_cost), ("relative", self.relative_cost),
                                    ("gain", self.relative_gain)) if v is not None]

    @property
    def constraints(self) -> int:
        """How many constraints a cell is tested on."""
        return len(self.cost_forms) + (self.max_pof is not None)

    @property
    def needs_mpc(self) -> bool:
        """A relative form: standard MPC runs on the same seeds."""
        return self.relative_cost is not None or self.relative_gain is not None

    def describe(self) -> str:
        """One line: ``E-MPC's car 0's cost-to-go <= 0.75 x MPC, PoF <= 0.4; ...``."""
        forms = {"cost": lambda v: f"<= {v:g}", "relative": lambda v: f"<= {v:g} x MPC",
                 "gain": lambda v: f"closes >= {v:g} of the gap MPC -> MPC(c = "
                                   f"{self.reference_c})"}
        parts = [f"cost {forms[k](v)}" for k, v in self.cost_forms]
        if self.max_pof is not None:
            parts.append(f"PoF <= {self.max_pof:g}")
        metric = "car 0" if self.fleet_metric == "car0" else f"fleet {self.fleet_metric}"
        tol = [f"cost within {self.tolerance.describe()}"] if self.cost_forms else []
        tol += [f"PoF within {self.pof_tolerance.describe()}"] if self.max_pof is not None \
            else []
        return (f"E-MPC ({metric}) {', '.join(parts)}; tolerance {', '.join(tol)} "
                f"(counted as {'meeting' if self.within_tolerance == 'meets' else 'failing'}"
                f"); {self.confidence:.0%} confidence on each answer")


@dataclass(frozen=True)
class Schedule:
    """Replications per cell: ``start`` (the first stage), then ``batch`` more at a time
    (``batch = 0``: doubling), up to each test's bound, and never past ``cap`` when one
    is given (a hard budget; a test it stops is undecided)."""

    start: int
    batch: int
    cap: int | None = None

    def __post_init__(self) -> None:
        for name, v, lo in (("replications", self.start, 2), ("batch", self.batch, 0)):
            if type(v) is not int or v < lo:
                raise ConfigError(f"{name}: {v!r} is not allowed; allowed: an integer "
                                  f">= {lo}")
        if self.cap is not None:
            if type(self.cap) is not int or self.cap < self.start:
                raise ConfigError(f"max_replications: {self.cap!r} is not allowed; allowed: "
                                  f"an integer >= replications = {self.start}")
            if self.cap > 10**6:
                raise ConfigError(f"max_replications: {self.cap} is not allowed; allowed: "
                                  "at most 1000000")

    def points(self, bound: int) -> list[int]:
        """The replication counts at which a test with this bound is looked at."""
        end = bound if self.cap is None else min(bound, self.cap)
        out, r = [], self.start
        while r < end:
            out.append(r)
            r = r + self.batch if self.batch else 2 * r
        return out + [end]

    def index(self, r: int) -> int:
        """Look ``r``'s index in the schedule before any bound (0: the first stage)."""
        if self.batch:
            return max(0, (r - self.start) // self.batch)
        return max(0, int(round(math.log2(r / self.start))))

    def describe(self) -> str:
        """``20, doubling to each cell's bound`` or ``20, +20 to 640``."""
        step = "doubling" if not self.batch else f"+{self.batch}"
        end = "each test's bound" if self.cap is None else \
            f"each test's bound, at most {self.cap}"
        return f"{self.start}, {step} to {end}"


@dataclass(frozen=True)
class Decision:
    """One verdict.

    Attributes
    ----------
    decision : str
        ``feasible``, ``infeasible``, ``within tolerance`` or ``undecided``.
    cost, pof : Interval
        E-MPC's cost (the metric's mean over valid episodes) and PoF over all the cell's
        episodes, at the level of its last look (the deciding interval of each constraint
        is in ``margin`` and ``why``).
    limit : float
        The cost limit on the cell's seeds (NaN without a cost form).
    why : str
    margin : Interval, optional
        The binding cost constraint's ``theta`` (cost minus limit) and its interval.
    bound : int, optional
        The replications the cell could need at most (its largest test bound).
    tolerance : float
        The cost tolerance in cost units (NaN without a cost form).
    correlation, variance_saved : float
        Of E-MPC and MPC on common seeds, in the binding relative form (NaN otherwise).
    meets_estimate : bool
        Every constraint's estimate is within its limit.
    design_effect : float
        Of the PoF over car-trips (1: one car an episode).
    """

    decision: str
    cost: Interval
    pof: Interval
    limit: float
    why: str
    margin: Interval | None = None
    bound: int | None = None
    tolerance: float = math.nan
    correlation: float = math.nan
    variance_saved: float = math.nan
    meets_estimate: bool = False
    design_effect: float = 1.0


def look(low: float, high: float, estimate: float, eps: float, final: bool) -> str:
    """One constraint's decision from the interval ``[low, high]`` of its value minus its
    limit (module docstring); ``final``: the look at the bound, which decides."""
    if math.isnan(low) or math.isnan(high):
        return OPEN
    if high <= 0:
        return FEASIBLE
    if low > 0:
        return INFEASIBLE
    if final or max(high - estimate, estimate - low) <= eps:
        return TOLERANCE
    return OPEN


def judge(costs: Sequence[float], episodes: int, failures: int, limit: float | None,
          max_pof: float | None, level: float, *, tolerance: float = 0.0) -> Decision:
    """One look at a cell with a fixed cost ``limit``: its valid episodes' ``costs`` and
    ``failures`` of ``episodes`` at the two-sided ``level`` (``None``: no cost form; NaN:
    a limit that could not be computed, which never decides).

    Feasible when both upper bounds are within their limits, infeasible when a lower
    bound is beyond one, within tolerance when an interval holds its limit within
    ``tolerance`` (cost units) and the other does not fail, else undecided.
    """
    cost = mean_ci(list(costs), level)
    pof = wilson(failures, episodes, level)
    out, why = [], []
    if limit is not None and math.isnan(limit):
        out.append(OPEN)
        why.append("no cost limit (no valid reference episode)")
    elif limit is not None:
        d = look(cost.low - limit, cost.high - limit, cost.estimate - limit, tolerance, False)
        out.append(d)
        why.append({FEASIBLE: "", INFEASIBLE: f"cost {cost.low:.1f} > {limit:.1f}",
                    TOLERANCE: f"cost [{cost.low:.1f}, {cost.high:.1f}] within "
                               f"{tolerance:.1f} of {limit:.1f}",
                    OPEN: f"cost [{cost.low:.1f}, {cost.high:.1f}] straddles {limit:.1f}"
                    if not math.isnan(cost.high) else
                    f"cost interval undefined ({cost.n} valid episodes)"}[d])
    if max_pof is not None:
        d = look(pof.low - max_pof, pof.high - max_pof, pof.estimate - max_pof, 0.0, False)
        d = OPEN if d == TOLERANCE else d
        out.append(d)
        why.append({FEASIBLE: "", INFEASIBLE: f"PoF {pof.low:.2f} > {max_pof:g}",
                    OPEN: f"PoF [{pof.low:.2f}, {pof.high:.2f}] straddles {max_pof:g}"}[d])
    decision = combine(out)
    text = "meets" if decision == FEASIBLE else "; ".join(
        w for w, d in zip(why, out, strict=True) if d == INFEASIBLE) \
        if decision == INFEASIBLE else "; ".join(w for w in why if w)
    return Decision(UNDECIDED if decision == OPEN else decision, cost, pof,
                    math.nan if limit is None else limit, text)


def combine(decisions: Sequence[str]) -> str:
    """A cell's decision from its constraints' (or a worst-case cell's from its maps')."""
    if INFEASIBLE in decisions:
        return INFEASIBLE
    if OPEN in decisions:
        return OPEN
    if UNDECIDED in decisions:
        return UNDECIDED
    return TOLERANCE if TOLERANCE in decisions else FEASIBLE


def required_replications(max_pof: float, schedule: Schedule, confidence: float,
                          maps: int = 1) -> int | None:
    """The smallest first stage at which zero failures can decide ``PoF <= max_pof`` at
    the two-sided level ``confidence`` (``maps`` pooled maps multiply the episodes), or
    None when ``schedule.start`` already suffices."""
    def upper(r: int) -> float:
        return wilson(0, r * maps, confidence).high

    if upper(schedule.start) <= max_pof:
        return None
    r = schedule.start
    while upper(r) > max_pof:
        r *= 2
        if r > 10**7:
            return 10**7
    lo, hi = r // 2, r
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if upper(mid) <= max_pof else (mid, hi)
    return hi
