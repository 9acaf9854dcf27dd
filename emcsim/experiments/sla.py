"""SLA capacity planning: the fewest edge servers N that meet a service level per load.

A cell (N, load) meets the SLA when the upper ends of the two-sided ``confidence``
t-interval of E-MPC's mean cost-to-go (valid episodes) and of the Wilson interval of its
failure rate are within the limits. :func:`plan_capacity` gallops then bisects over the
sorted N (assuming feasibility monotone in N); :func:`verify_monotonicity` checks that on
the whole grid. Replication r runs on seed ``scenario.seed + r`` in every cell.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
from collections.abc import Callable, Generator
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from emcsim.config import ConfigError, NetworkConfig, Scenario, SweepConfig
from emcsim.experiments.stats import Interval, mean_ci, wilson
from emcsim.experiments.store import ResultStore
from emcsim.experiments.sweep import run_sweep
from emcsim.sim.episode import run_episode
from emcsim.sim.result import EpisodeResult

__all__ = ["SLA", "Evidence", "LoadPlan", "PlanResult", "EpisodeEvaluator", "plan_capacity",
           "verify_monotonicity", "plan_heatmap", "sojourn_ms"]

N_KEY = "network.n_servers"
LOAD_KEY = "network.load_lambda,network.load_mu"
Evaluate = Callable[[Scenario, int], list[EpisodeResult]]
Load = tuple[float, float]
_FIELDS = [f.name for f in dataclasses.fields(EpisodeResult) if f.name != "trace"]


def sojourn_ms(load: Load) -> float:
    """M/M/1 mean sojourn time 1 / (mu - lambda) in ms; ``inf`` when lambda >= mu.

    >>> sojourn_ms((50, 300))
    4.0
    """
    lam, mu = load
    return 1000.0 / (mu - lam) if mu > lam else math.inf


def _fmt(load: Load) -> str:
    return f"({load[0]:g}, {load[1]:g})"


@dataclass(frozen=True)
class SLA:
    """Service-level thresholds (bad values raise :class:`~emcsim.config.ConfigError`).

    ``max_cost`` bounds the upper ``confidence`` t-bound of E-MPC's mean cost-to-go,
    ``relative_cost`` the same as a fraction of MPC's mean (both apply when given; at
    least one is needed), ``max_pof`` the upper Wilson bound of the failure rate.
    """

    max_cost: float | None
    max_pof: float | None
    relative_cost: float | None = None
    confidence: float = 0.95

    def __post_init__(self) -> None:
        if self.max_cost is None and self.relative_cost is None:
            raise ConfigError("max_cost, relative_cost: neither is given; allowed: at least "
                              "one cost threshold")
        for name, hi, allowed in (("max_cost", math.inf, "a finite number >= 0"),
                                  ("relative_cost", math.inf, "a finite number >= 0"),
                                  ("max_pof", 1, "a number in [0, 1]"),
                                  ("confidence", 1, "a number in (0, 1)")):
            v, conf = getattr(self, name), name == "confidence"
            ok = isinstance(v, int | float) and math.isfinite(v) and 0 <= v <= hi
            if (v is not None or conf) and (not ok or conf and v in (0, 1)):
                raise ConfigError(f"{name}: {v!r} is out of range; allowed: {allowed}")

    def describe(self) -> str:
        """One line: ``E-MPC cost upper 95% bound <= 550, PoF Wilson ... <= 0.4``."""
        p, pof = f"{self.confidence:.0%}", self.max_pof
        cost = [f"{v:g}{t}" for v, t in ((self.max_cost, ""), (self.relative_cost,
                                         " x MPC mean")) if v is not None]
        return (f"E-MPC cost upper {p} bound <= {' and <= '.join(cost)}"
                + (f", PoF Wilson upper {p} bound <= {pof:g}" if pof is not None else ""))


@dataclass(frozen=True)
class Evidence:
    """One evaluated (N, load) cell: E-MPC cost (valid episodes) and PoF intervals, the
    cost limit it was held to, the MPC reference (relative SLAs), the verdict and why,
    and ``order``, the position of the cell in its load's evaluation sequence."""

    n_servers: int
    load: Load
    cost: Interval
    pof: Interval
    threshold: float
    mpc_cost: Interval | None
    feasible: bool
    why: str
    order: int


@dataclass(frozen=True)
class LoadPlan:
    """One load: the chosen N (None: not satisfiable), cells evaluated of ``grid_size``
    candidates, and their evidence in evaluation order."""

    load: Load
    sojourn_ms: float
    chosen: int | None
    evaluations: int
    grid_size: int
    evidence: tuple[Evidence, ...]


@dataclass(frozen=True)
class PlanResult:
    """Per-load plans by M/M/1 sojourn (unstable last), the SLA, ``evaluations`` run of the
    ``grid_size`` cells, and ``violations`` (:func:`verify_monotonicity`; None: unchecked):
    each ``(load, n_ok, n_bad)``, ``n_ok`` the least feasible N, a larger ``n_bad`` not."""

    rows: tuple[LoadPlan, ...]
    n_values: tuple[int, ...]
    sla: SLA
    replications: int
    strategy: str
    evaluations: int
    grid_size: int
    violations: tuple[tuple[Load, int, int], ...] | None = None

    @property
    def monotone(self) -> bool | None:
        """Whether feasibility is monotone in N for every load (None: not checked)."""
        return None if self.violations is None else not self.violations

    def table(self) -> str:
        """The plan and its evidence as fixed-width text."""
        out = [f"SLA: {self.sla.describe()}; {self.replications} replications; "
               f"N in {list(self.n_values)}; search {self.strategy}, "
               f"{self.evaluations}/{self.grid_size} cells evaluated"]
        if self.violations is not None:
            out.append("feasibility is monotone in N for every load" if self.monotone else
                       "feasibility is NOT monotone in N: " + "; ".join(
                           f"{_fmt(ld)} meets at N={a} but fails at N={b}"
                           for ld, a, b in self.violations))
        out += ["", f"{'load (lambda, mu)':<18} {'sojourn ms':>10} {'evaluated':>9}  chosen N"]
        for r in self.rows:
            ch = r.chosen if r.chosen is not None else \
                f"none: not satisfiable with N <= {max(self.n_values)}"
            out.append(f"{_fmt(r.load):<18} {r.sojourn_ms:>10.2f} "
                       f"{f'{r.evaluations}/{r.grid_size}':>9}  {ch}")
        out += ["", f"{'load':<12} {'N':>4} {'#':>2} {'valid':>6} {'E-MPC cost [CI]':>26} "
                f"{'limit':>8} {'PoF [Wilson]':>18}  verdict"]
        for r in self.rows:
            for e in sorted(r.evidence, key=lambda e: e.n_servers):
                c, p = e.cost, e.pof
                out.append(f"{_fmt(r.load):<12} {e.n_servers:>4} {e.order:>2} "
                           f"{f'{c.n}/{p.n}':>6} {c.estimate:>8.1f} [{c.low:>7.1f},"
                           f"{c.high:>7.1f}] {e.threshold:>8.1f} {p.estimate:>5.2f} "
                           f"[{p.low:.2f}, {p.high:.2f}]  "
                           + ("meets" if e.feasible else "fails: " + e.why))
        return "\n".join(out)

    def as_json(self) -> dict[str, Any]:
        """Plain values for JSON (intervals as dicts)."""
        return {**dataclasses.asdict(self), "monotone": self.monotone}


# -- evaluation ------------------------------------------------------------------------
class EpisodeEvaluator:
    """The default ``evaluate``: a cell's E-MPC episodes on seeds ``cell.seed + r``,
    ``r < replications`` (with ``mpc``, MPC's too, once per seed: it ignores the network).

    With a result ``store``, a cell is a one-cell sweep (``run_sweep``, on one pool of
    ``workers`` processes, ``0``: this one) keyed independently of ``replications``, so
    plans reuse and resume it. Without a store, episodes run here, memoized."""

    def __init__(self, *, store: str | Path | None = None, workers: int = 0, mpc: bool = False
                 ) -> None:
        self.store, self.workers, self.mpc = store, workers, mpc
        self._memo: dict[tuple[str, str, int], EpisodeResult] = {}
        self._pool: Executor | None = None
        if store is not None and workers > 0:  # one pool for every cell, started lazily
            ctx = multiprocessing.get_context("spawn")
            self._pool = ProcessPoolExecutor(workers, mp_context=ctx)

    def _jobs(self, cell: Scenario) -> list[tuple[Scenario, str]]:
        ref = dataclasses.replace(cell, network=NetworkConfig(), name=f"{cell.name}-mpc")
        return [(cell, "empc"), *([(ref, "mpc")] if self.mpc else [])]

    def _run(self, cell: Scenario, ctrl: str, reps: int) -> list[EpisodeResult]:
        if self.store is None:
            keys = [(cell.content_hash, ctrl, s) for s in range(cell.seed, cell.seed + reps)]
            for k in keys:
                if k not in self._memo:
                    self._memo[k] = run_episode(cell, k[2], controller=ctrl)
            return [self._memo[k] for k in keys]
        sw = dataclasses.replace(cell, sweep=SweepConfig(replications=1, controllers=(ctrl,)))
        run_sweep(sw, self.store, workers=self.workers, executor=self._pool,
                  replications=reps, progress=False)
        with ResultStore(self.store, create=False, check=False) as st:
            recs = [r["record"] for r in st.records(sw.content_hash) if r["replication"] < reps]
        return [EpisodeResult(**{k: rec[k] for k in _FIELDS if k in rec}) for rec in recs]

    def __call__(self, cell: Scenario, replications: int) -> list[EpisodeResult]:
        """The episodes of one cell: E-MPC's, then MPC's."""
        return [r for sc, ctrl in self._jobs(cell) for r in self._run(sc, ctrl, replications)]

    def close(self) -> None:
        """Shut the worker pool down (idempotent)."""
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown()


# -- search ----------------------------------------------------------------------------
def _gallop(k: int) -> Generator[list[int], list[bool], int | None]:
    """Smallest feasible index of a monotone list: probe 0, 1, 3, 7, ... (then the last)
    until one is feasible, then bisect between it and the last infeasible probe."""
    lo, i, step = -1, 0, 1
    while not (yield [i])[0]:
        if i == k - 1:
            return None
        lo, i, step = i, min(i + step, k - 1), 2 * step
    hi = i
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if (yield [mid])[0] else (mid, hi)
    return hi


def _grid(k: int) -> Generator[list[int], list[bool], int | None]:
    """Every index at once; the smallest feasible one."""
    ok = yield list(range(k))
    return next((i for i, f in enumerate(ok) if f), None)


def _judge(sla: SLA, n: int, load: Load, runs: list[EpisodeResult], order: int) -> Evidence:
    empc = [r for r in runs if r.controller == "empc"]
    mpc = [r for r in runs if r.controller == "mpc"]
    if not empc:
        raise ValueError(f"evaluate returned no E-MPC episode for N={n}, load {load}")
    cost = mean_ci([r.cost_to_go for r in empc if r.valid], sla.confidence)
    pof = wilson(sum(not r.valid for r in empc), len(empc), sla.confidence)
    ref, limits = None, [sla.max_cost] if sla.max_cost is not None else []
    if sla.relative_cost is not None:
        if not mpc:
            raise ValueError("relative_cost needs MPC episodes; evaluate returned none")
        ref = mean_ci([r.cost_to_go for r in mpc if r.valid], sla.confidence)
        limits.append(sla.relative_cost * ref.estimate)
    limit = math.nan if any(math.isnan(v) for v in limits) else min(limits)
    why = ["no valid MPC episode"] if math.isnan(limit) else \
        [f"cost bound undefined ({cost.n} valid episodes; need >= 2)"] if math.isnan(cost.high) \
        else [f"cost {cost.high:.1f} > {limit:.1f}"] if cost.high > limit else []
    if sla.max_pof is not None and pof.high > sla.max_pof:
        why.append(f"PoF {pof.high:.2f} > {sla.max_pof:g}")
    return Evidence(n, load, cost, pof, limit, ref, not why, "; ".join(why), order)


def _axis(sc: Scenario, key: str) -> list[Any] | None:
    return next((list(v) for k, v in (sc.sweep.axes if sc.sweep else ()) if k == key), None)


def plan_capacity(scenario: Scenario, *, max_cost: float | None, max_pof: float | None,
                  relative_cost: float | None = None, confidence: float = 0.95,
                  n_values: list[int] | None = None, loads: list[Load] | None = None,
                  replications: int | None = None, evaluate: Evaluate | None = None,
                  strategy: str = "gallop", store: str | Path | None = None,
                  workers: int = 0) -> PlanResult:
    """The smallest N meeting the SLA for each load.

    Parameters
    ----------
    scenario : Scenario
        Its sweep may have only the axes ``network.n_servers`` (default ``n_values``) and
        ``network.load_lambda,network.load_mu`` (default ``loads``, else its own load).
    max_cost, max_pof, relative_cost, confidence : float or None
        The thresholds, see :class:`SLA`; the upper end of a two-sided ``confidence``
        interval is a one-sided bound at level ``(1 + confidence) / 2``.
    n_values : list of int, optional
        Candidate server counts (sorted, deduplicated).
    loads : list of (lambda, mu), optional
        Background loads; the result lists them by sojourn time, unstable last.
    replications : int, optional
        Episodes per cell (default: ``sweep.replications``, else 20).
    evaluate : callable, optional
        ``evaluate(cell, replications) -> list[EpisodeResult]``: the cell's E-MPC
        episodes (and MPC's, same seeds, for ``relative_cost``). Default:
        :class:`EpisodeEvaluator` with ``store`` and ``workers``.
    strategy : {"gallop", "grid"}
        Galloping then bisection over the sorted candidates (assumes feasibility monotone
        in N), or every candidate (the smallest feasible one). Bad input: ConfigError.
    """
    sla = SLA(max_cost, max_pof, relative_cost, confidence)
    if strategy not in ("gallop", "grid"):
        raise ConfigError(f"strategy: {strategy!r} is not allowed; allowed: 'gallop', 'grid'")
    if extra := [k for k, _ in (scenario.sweep.axes if scenario.sweep else ())
                 if k not in (N_KEY, LOAD_KEY)]:
        raise ConfigError(f"sweep.axes: {extra} cannot be planned over; allowed: {N_KEY!r}, "
                          f"{LOAD_KEY!r} (fix the others with --set)")
    ns = sorted(set(n_values if n_values is not None else _axis(scenario, N_KEY) or []))
    if not ns or any(type(n) is not int or n < 0 for n in ns):
        raise ConfigError(f"n_values: {ns!r} is not allowed; allowed: non-negative integers "
                          f"(or a {N_KEY!r} sweep axis)")
    loads = [(float(a), float(b)) for a, b in loads or _axis(scenario, LOAD_KEY)
             or [(scenario.network.load_lambda, scenario.network.load_mu)]]
    reps = replications if replications is not None else \
        scenario.sweep.replications if scenario.sweep else 20
    if type(reps) is not int or reps < 1:
        raise ConfigError(f"replications: {reps!r} is not allowed; allowed: an integer >= 1")
    base = dataclasses.replace(scenario, sweep=None)
    cells = {(j, i): base.with_overrides({N_KEY: n, "network.load_lambda": ld[0],
                                          "network.load_mu": ld[1]})
             for j, ld in enumerate(loads) for i, n in enumerate(ns)}
    ev: Any = evaluate or EpisodeEvaluator(store=store, workers=workers,
                                           mpc=relative_cost is not None)
    searches = {j: (_gallop if strategy == "gallop" else _grid)(len(ns))
                for j in range(len(loads))}
    asked = {j: next(s) for j, s in searches.items()}
    evidence: dict[int, dict[int, Evidence]] = {j: {} for j in searches}
    chosen: dict[int, int | None] = {}
    try:
        while asked:  # one round: every load's next probes
            todo = [(j, i) for j, idx in asked.items() for i in idx if i not in evidence[j]]
            for j, i in todo:
                evidence[j][i] = _judge(sla, ns[i], loads[j], list(ev(cells[j, i], reps)),
                                        len(evidence[j]))
            for j, idx in list(asked.items()):
                try:
                    asked[j] = searches[j].send([evidence[j][i].feasible for i in idx])
                except StopIteration as stop:
                    chosen[j] = None if stop.value is None else ns[stop.value]
                    del asked[j]
    finally:
        if evaluate is None:
            ev.close()
    rows = sorted((LoadPlan(ld, sojourn_ms(ld), chosen[j], len(evidence[j]), len(ns),
                            tuple(sorted(evidence[j].values(), key=lambda e: e.order)))
                   for j, ld in enumerate(loads)), key=lambda r: r.sojourn_ms)
    return PlanResult(tuple(rows), tuple(ns), sla, reps, strategy,
                      sum(r.evaluations for r in rows), len(ns) * len(rows))


def verify_monotonicity(scenario: Scenario, **kwargs: Any) -> PlanResult:
    """Evaluate the whole N x load grid once (``plan_capacity(..., strategy="grid")`` with
    the same keyword arguments) and record in ``violations`` (see ``monotone``) every load
    where feasibility drops as N grows. ``chosen`` is the smallest feasible N."""
    res = plan_capacity(scenario, **{**kwargs, "strategy": "grid"})
    bad = []
    for r in res.rows:
        ok = sorted((e.n_servers, e.feasible) for e in r.evidence)
        first = next((n for n, f in ok if f), None)
        bad += [(r.load, first, n) for n, f in ok if first is not None and n > first and not f]
    return dataclasses.replace(res, violations=tuple(bad))


# -- figure ----------------------------------------------------------------------------
def plan_heatmap(result: PlanResult) -> Figure:
    """Heatmaps N x load of E-MPC mean cost and PoF (loads by sojourn, unstable last;
    blank: not evaluated) with the SLA frontier: a step line along the lower edge of each
    load's chosen N (``gid="frontier"``), a box on the chosen cell, "none" above a load
    that no candidate satisfies."""
    ns, rows = result.n_values, result.rows
    grids = np.full((2, len(ns), len(rows)), np.nan)
    for j, r in enumerate(rows):
        for e in r.evidence:
            grids[:, ns.index(e.n_servers), j] = e.cost.estimate, e.pof.estimate
    fig = Figure(figsize=(6 + 1.1 * len(rows), 0.4 * len(ns) + 3), layout="constrained")
    xs = np.arange(len(rows))
    level = np.array([len(ns) if r.chosen is None else ns.index(r.chosen) for r in rows]) - 0.5
    titles = ("E-MPC mean cost-to-go (valid episodes)", "E-MPC probability of failure")
    for k, ax in enumerate(fig.subplots(1, 2)):
        im = ax.imshow(np.ma.masked_invalid(grids[k]), origin="lower", aspect="auto",
                       cmap=("viridis", "magma")[k], vmin=0 if k else None, vmax=k or None)
        fig.colorbar(im, ax=ax)
        for (i, j), v in np.ndenumerate(grids[k]):
            if not np.isnan(v):
                ax.text(j, i, f"{v:.2f}" if k else f"{v:.0f}", ha="center", va="center",
                        fontsize=7, color="w" if im.norm(v) < 0.6 else "k")
        ax.step(np.r_[xs - 0.5, xs[-1] + 0.5], np.r_[level, level[-1]], where="post",
                color="red", lw=2, gid="frontier")
        for j, r in enumerate(rows):
            if r.chosen is None:
                ax.text(j, len(ns) - 0.5, "none", ha="center", va="bottom", color="red")
            else:
                ax.plot(j, ns.index(r.chosen), "s", mfc="none", mec="red", ms=14, mew=1.5)
        ax.set_xticks(xs, [f"{_fmt(r.load)}\n{r.sojourn_ms:.2g} ms" for r in rows],
                      fontsize=7, rotation=45)
        ax.set(yticks=range(len(ns)), yticklabels=[str(n) for n in ns], title=titles[k],
               ylim=(-0.5, len(ns) + 0.3), xlabel="load (lambda, mu), M/M/1 mean sojourn",
               ylabel="servers N")
    fig.suptitle(f"{result.sla.describe()} (red: SLA frontier)", fontsize=9)
    return fig
