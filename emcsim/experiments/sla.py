"""SLA capacity planning: the fewest edge servers N that meet a service level per load.

For each background load (lambda, mu) :func:`plan_capacity` finds the smallest candidate
N whose E-MPC episodes meet the SLA *with confidence*: the upper end of the two-sided
``confidence`` t-interval of the mean cost-to-go (valid episodes) is at most the cost
limit, and the upper end of the two-sided Wilson interval of the probability of failure is
at most ``max_pof``. The search assumes feasibility is monotone in N (more servers never
hurt) and gallops (N index 0, 1, 3, 7, ...) then bisects; :func:`verify_monotonicity`
evaluates the whole grid to check that assumption. Replication r runs on seed
``scenario.seed + r`` in every cell (common random numbers across N and loads).
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
from collections.abc import Callable, Generator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from emcsim.config import ConfigError, NetworkConfig, Scenario, SweepConfig
from emcsim.experiments.stats import Interval, mean_ci, wilson
from emcsim.sim.result import EpisodeResult

__all__ = ["SLA", "Evidence", "LoadPlan", "PlanResult", "MonotonicityReport", "EpisodeEvaluator",
           "plan_capacity", "verify_monotonicity", "plan_heatmap", "sojourn_ms"]

N_KEY = "network.n_servers"
LOAD_KEY = "network.load_lambda,network.load_mu"
Evaluate = Callable[[Scenario, int], list[EpisodeResult]]
_FIELDS = [f.name for f in dataclasses.fields(EpisodeResult) if f.name != "trace"]


def sojourn_ms(load: tuple[float, float]) -> float:
    """M/M/1 mean sojourn time 1 / (mu - lambda) in ms; ``inf`` when lambda >= mu.

    >>> sojourn_ms((50, 300))
    4.0
    """
    lam, mu = load
    return 1000.0 / (mu - lam) if mu > lam else math.inf


@dataclass(frozen=True)
class SLA:
    """Service-level thresholds (validated: :class:`~emcsim.config.ConfigError`).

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
                                  ("max_pof", 1.0, "a number in [0, 1]"),
                                  ("confidence", 1.0, "a number in (0, 1)")):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, int | float) and 0 <= v <= hi
                                      and math.isfinite(v)) or \
                    name == "confidence" and v in (0, 1):
                raise ConfigError(f"{name}: {v!r} is out of range; allowed: {allowed}")

    def describe(self) -> str:
        """One line, e.g. ``E-MPC cost upper 95% bound <= 550, PoF ... <= 0.4``."""
        p = f"{self.confidence:.0%}"
        cost = [f"{self.max_cost:g}"] if self.max_cost is not None else []
        if self.relative_cost is not None:
            cost.append(f"{self.relative_cost:g} x MPC mean")
        return f"E-MPC cost upper {p} bound <= {' and <= '.join(cost)}" + (
            f", PoF Wilson upper {p} bound <= {self.max_pof:g}" if self.max_pof is not None
            else "")


@dataclass(frozen=True)
class Evidence:
    """One evaluated (N, load) cell: E-MPC cost (valid episodes) and PoF intervals, the
    cost limit it was held to, the MPC reference (relative SLAs), the verdict and why,
    and ``order``, the position of the cell in its load's evaluation sequence."""

    n_servers: int
    load: tuple[float, float]
    cost: Interval
    pof: Interval
    threshold: float
    mpc_cost: Interval | None
    feasible: bool
    why: str
    order: int


@dataclass(frozen=True)
class LoadPlan:
    """The plan of one load: the chosen N (None: not satisfiable) and the evidence."""

    load: tuple[float, float]
    sojourn_ms: float
    chosen: int | None
    evaluations: int
    grid_size: int
    evidence: tuple[Evidence, ...]


@dataclass(frozen=True)
class PlanResult:
    """Per-load plans (sorted by M/M/1 sojourn, unstable last) and the SLA behind them;
    ``evaluations`` of ``grid_size`` cells were run."""

    rows: tuple[LoadPlan, ...]
    n_values: tuple[int, ...]
    sla: SLA
    replications: int
    strategy: str

    @property
    def evaluations(self) -> int:
        return sum(r.evaluations for r in self.rows)

    @property
    def grid_size(self) -> int:
        return sum(r.grid_size for r in self.rows)

    def table(self) -> str:
        """The plan and its evidence as fixed-width text."""
        out = [f"SLA: {self.sla.describe()}; {self.replications} replications; "
               f"N in {list(self.n_values)}; search {self.strategy}, "
               f"{self.evaluations}/{self.grid_size} cells evaluated", "",
               f"{'load (lambda, mu)':<18} {'sojourn ms':>10} {'evaluated':>9}  chosen N"]
        for r in self.rows:
            ch = r.chosen if r.chosen is not None else \
                f"none: not satisfiable with N <= {max(self.n_values)}"
            out.append(f"{_fmt_load(r.load):<18} {r.sojourn_ms:>10.2f} "
                       f"{f'{r.evaluations}/{r.grid_size}':>9}  {ch}")
        out += ["", f"{'load':<12} {'N':>4} {'#':>2} {'valid':>6} {'E-MPC cost [CI]':>26} "
                f"{'limit':>8} {'PoF [Wilson]':>18}  verdict"]
        for r in self.rows:
            for e in sorted(r.evidence, key=lambda e: e.n_servers):
                c, p = e.cost, e.pof
                out.append(f"{_fmt_load(r.load):<12} {e.n_servers:>4} {e.order:>2} "
                           f"{f'{c.n}/{p.n}':>6} {c.estimate:>8.1f} [{c.low:>7.1f},"
                           f"{c.high:>7.1f}] {e.threshold:>8.1f} {p.estimate:>5.2f} "
                           f"[{p.low:.2f}, {p.high:.2f}]  "
                           + ("meets" if e.feasible else "fails: " + e.why))
        return "\n".join(out)

    def as_json(self) -> dict[str, Any]:
        """Plain values for JSON (intervals as dicts)."""
        return {**dataclasses.asdict(self), "evaluations": self.evaluations,
                "grid_size": self.grid_size}


@dataclass(frozen=True)
class MonotonicityReport:
    """The full grid (``result``, strategy ``"grid"``) and every (load, N_ok, N_bad) with
    N_ok feasible and a larger N_bad infeasible; ``monotone`` when there is none."""

    result: PlanResult
    violations: tuple[tuple[tuple[float, float], int, int], ...]

    @property
    def monotone(self) -> bool:
        return not self.violations

    def table(self) -> str:
        """A verdict line (naming the violations) above the grid's table."""
        head = ("feasibility is monotone in N for every load" if self.monotone else
                "feasibility is NOT monotone in N: " + "; ".join(
                    f"{_fmt_load(ld)} meets at N={a} but fails at N={b}"
                    for ld, a, b in self.violations))
        return head + "\n\n" + self.result.table()

    def as_json(self) -> dict[str, Any]:
        """Plain values for JSON."""
        return {"monotone": self.monotone, "grid": self.result.as_json(),
                "violations": [{"load": list(ld), "feasible_n": a, "infeasible_n": b}
                               for ld, a, b in self.violations]}


def _fmt_load(load: tuple[float, float]) -> str:
    return f"({load[0]:g}, {load[1]:g})"


# -- evaluation ------------------------------------------------------------------------
class EpisodeEvaluator:
    """The default ``evaluate``: E-MPC episodes of a cell (and MPC ones for relative SLAs)
    on seeds ``cell.seed + r``, ``r < replications``.

    Parameters
    ----------
    store : path, optional
        A result store: every cell runs through :func:`~emcsim.experiments.sweep.run_sweep`
        as a one-cell sweep whose key does not depend on ``replications``, so a repeated
        or interrupted plan reuses what is stored. ``None``: in this process, memoized.
    workers : int
        Worker processes with a store (``0``: this process); the cells of one search
        round run concurrently on one shared pool.
    mpc : bool
        Also return MPC episodes (run once per seed: MPC does not depend on the network).
    """

    def __init__(self, *, store: str | Path | None = None, workers: int = 0,
                 mpc: bool = False) -> None:
        self.store, self.workers, self.mpc = store, workers, mpc
        self._memo: dict[tuple[str, str, int], EpisodeResult] = {}
        self._pool: Executor | None = None
        if store is not None and workers > 0:  # one pool for every cell (starts lazily)
            self._pool = ProcessPoolExecutor(workers,
                                             mp_context=multiprocessing.get_context("spawn"))
        if store is not None:
            from emcsim.experiments.store import ResultStore

            ResultStore(store).close()  # create it once, before concurrent sweeps open it

    def _jobs(self, cell: Scenario) -> list[tuple[Scenario, str]]:
        ref = dataclasses.replace(cell, network=NetworkConfig(), name=f"{cell.name}-mpc")
        return [(cell, "empc"), *([(ref, "mpc")] if self.mpc else [])]

    def _run(self, cell: Scenario, ctrl: str, reps: int) -> list[EpisodeResult]:
        seeds = range(cell.seed, cell.seed + reps)
        if self.store is None:
            from emcsim.sim.episode import run_episode

            for s in seeds:
                key = (cell.content_hash, ctrl, s)
                if key not in self._memo:
                    self._memo[key] = run_episode(cell, s, controller=ctrl)
            return [self._memo[(cell.content_hash, ctrl, s)] for s in seeds]
        from emcsim.experiments.store import ResultStore
        from emcsim.experiments.sweep import run_sweep

        sw = dataclasses.replace(cell, sweep=SweepConfig(replications=1, controllers=(ctrl,)))
        run_sweep(sw, self.store, workers=self.workers, executor=self._pool,
                  replications=reps, progress=False)
        with ResultStore(self.store, create=False, check=False) as st:
            recs = [r["record"] for r in st.records(sw.content_hash) if r["replication"] < reps]
        return [EpisodeResult(**{k: rec[k] for k in _FIELDS if k in rec}) for rec in recs]

    def __call__(self, cell: Scenario, replications: int) -> list[EpisodeResult]:
        """The episodes of one cell."""
        return [r for sc, ctrl in self._jobs(cell) for r in self._run(sc, ctrl, replications)]

    def many(self, cells: Sequence[Scenario], replications: int) -> list[list[EpisodeResult]]:
        """The episodes of several cells (concurrently with a store and workers)."""
        jobs = {(sc.content_hash, ctrl): (sc, ctrl) for c in cells for sc, ctrl in self._jobs(c)}
        if self.store is not None and self.workers > 0 and len(jobs) > 1:
            from emcsim.sim.history import prepare_histories

            for sc, _ in jobs.values():
                prepare_histories(sc)  # serially: building a history is not thread-safe
            with ThreadPoolExecutor(len(jobs)) as ex:
                done = dict(zip(jobs, ex.map(lambda j: self._run(*j, replications),
                                             jobs.values()), strict=True))
        else:
            done = {k: self._run(*j, replications) for k, j in jobs.items()}
        return [[r for sc, ctrl in self._jobs(c) for r in done[(sc.content_hash, ctrl)]]
                for c in cells]

    def close(self) -> None:
        """Shut the worker pool down (idempotent)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None


# -- search ----------------------------------------------------------------------------
Search = Generator[list[int], list[bool], int | None]


def _gallop(k: int) -> Search:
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


def _grid(k: int) -> Search:
    """Every index at once; the smallest feasible one."""
    ok = yield list(range(k))
    return next((i for i, f in enumerate(ok) if f), None)


def _judge(sla: SLA, n: int, load: tuple[float, float], runs: list[EpisodeResult],
           order: int) -> Evidence:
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
    why = []
    if math.isnan(limit):
        why.append("no valid MPC episode")
    elif math.isnan(cost.high):
        why.append(f"cost bound undefined ({cost.n} valid episodes; need >= 2)")
    elif cost.high > limit:
        why.append(f"cost {cost.high:.1f} > {limit:.1f}")
    if sla.max_pof is not None and pof.high > sla.max_pof:
        why.append(f"PoF {pof.high:.2f} > {sla.max_pof:g}")
    return Evidence(n, load, cost, pof, limit, ref, not why, "; ".join(why), order)


def _axis(sc: Scenario, key: str) -> list[Any] | None:
    return next((list(v) for k, v in (sc.sweep.axes if sc.sweep else ()) if k == key), None)


def plan_capacity(scenario: Scenario, *, max_cost: float | None, max_pof: float | None,
                  relative_cost: float | None = None, confidence: float = 0.95,
                  n_values: list[int] | None = None,
                  loads: list[tuple[float, float]] | None = None,
                  replications: int | None = None, evaluate: Evaluate | None = None,
                  strategy: str = "gallop", store: str | Path | None = None,
                  workers: int = 0) -> PlanResult:
    """The smallest N meeting the SLA for each load.

    Parameters
    ----------
    scenario : Scenario
        The base scenario. Its sweep may have only the axes ``network.n_servers`` (the
        default ``n_values``) and ``network.load_lambda,network.load_mu`` (the default
        ``loads``; without it, the scenario's own load).
    max_cost : float or None
        Limit on the upper ``confidence`` t-bound of E-MPC's mean cost-to-go.
    max_pof : float or None
        Limit on the upper ``confidence`` Wilson bound of the failure rate (None: none).
    relative_cost : float, optional
        Cost limit as a fraction of standard MPC's mean cost on the same seeds (with
        ``max_cost`` too, both apply).
    confidence : float
        Level of the two-sided intervals whose upper ends are used; each upper end is a
        one-sided bound at level ``(1 + confidence) / 2``.
    n_values : list of int, optional
        Candidate server counts (sorted, deduplicated).
    loads : list of (lambda, mu), optional
        Background loads; the result lists them by sojourn time, unstable last.
    replications : int, optional
        Episodes per cell (default: ``sweep.replications``, else 20).
    evaluate : callable, optional
        ``evaluate(cell, replications) -> list[EpisodeResult]``: the E-MPC episodes of
        the cell (and MPC ones on the same seeds for ``relative_cost``). An object with
        ``many(cells, replications)`` gets each search round's cells together. Default:
        :class:`EpisodeEvaluator` with ``store`` and ``workers``.
    strategy : {"gallop", "grid"}
        Galloping search then bisection over the sorted candidates (assumes feasibility
        monotone in N), or every candidate (the smallest feasible one).

    Raises
    ------
    ConfigError
        Bad thresholds, candidates, loads, replications or strategy.
    """
    sla = SLA(max_cost, max_pof, relative_cost, confidence)
    if strategy not in ("gallop", "grid"):
        raise ConfigError(f"strategy: {strategy!r} is not allowed; allowed: 'gallop', 'grid'")
    extra = [k for k, _ in (scenario.sweep.axes if scenario.sweep else ())
             if k not in (N_KEY, LOAD_KEY)]
    if extra:
        raise ConfigError(f"sweep.axes: {extra} cannot be planned over; allowed: {N_KEY!r}, "
                          f"{LOAD_KEY!r} (fix the others with --set)")
    ns = sorted(set(n_values if n_values is not None else _axis(scenario, N_KEY) or []))
    if not ns or any(type(n) is not int or n < 0 for n in ns):
        raise ConfigError(f"n_values: {ns!r} is not allowed; allowed: non-negative integers "
                          f"(or a {N_KEY!r} sweep axis)")
    net = scenario.network
    loads = [tuple(map(float, ld)) for ld in (loads or _axis(scenario, LOAD_KEY)
                                               or [(net.load_lambda, net.load_mu)])]
    reps = replications if replications is not None else \
        scenario.sweep.replications if scenario.sweep else 20
    if type(reps) is not int or reps < 1:
        raise ConfigError(f"replications: {reps!r} is not allowed; allowed: an integer >= 1")
    base = dataclasses.replace(scenario, sweep=None)
    cells = {(j, i): base.with_overrides({N_KEY: n, "network.load_lambda": ld[0],
                                          "network.load_mu": ld[1]})
             for j, ld in enumerate(loads) for i, n in enumerate(ns)}
    owned = evaluate is None
    ev: Any = evaluate or EpisodeEvaluator(store=store, workers=workers,
                                           mpc=relative_cost is not None)
    searches = {j: (_gallop if strategy == "gallop" else _grid)(len(ns))
                for j in range(len(loads))}
    asked = {j: next(s) for j, s in searches.items()}
    evidence: dict[int, dict[int, Evidence]] = {j: {} for j in searches}
    chosen: dict[int, int | None] = {}
    try:
        while asked:
            todo = [(j, i) for j, idx in asked.items() for i in idx if i not in evidence[j]]
            batch = [cells[t] for t in todo]
            runs = ev.many(batch, reps) if hasattr(ev, "many") else [ev(c, reps) for c in batch]
            for (j, i), rs in zip(todo, runs, strict=True):
                evidence[j][i] = _judge(sla, ns[i], loads[j], list(rs), len(evidence[j]))
            for j, idx in list(asked.items()):
                try:
                    asked[j] = searches[j].send([evidence[j][i].feasible for i in idx])
                except StopIteration as stop:
                    chosen[j] = None if stop.value is None else ns[stop.value]
                    del asked[j]
    finally:
        if owned:
            ev.close()
    rows = [LoadPlan(ld, sojourn_ms(ld), chosen[j], len(evidence[j]), len(ns),
                     tuple(sorted(evidence[j].values(), key=lambda e: e.order)))
            for j, ld in enumerate(loads)]
    rows.sort(key=lambda r: r.sojourn_ms)
    return PlanResult(tuple(rows), tuple(ns), sla, reps, strategy)


def verify_monotonicity(scenario: Scenario, **kwargs: Any) -> MonotonicityReport:
    """Evaluate the whole N x load grid once (``plan_capacity(..., strategy="grid")``, same
    keyword arguments) and report where feasibility drops as N grows."""
    res = plan_capacity(scenario, **{**kwargs, "strategy": "grid"})
    bad = []
    for r in res.rows:
        ok = sorted((e.n_servers, e.feasible) for e in r.evidence)
        first = next((n for n, f in ok if f), None)
        bad += [(r.load, first, n) for n, f in ok if first is not None and n > first and not f]
    return MonotonicityReport(res, tuple(bad))


# -- figure ----------------------------------------------------------------------------
def plan_heatmap(result: PlanResult | MonotonicityReport) -> Figure:
    """Heatmaps N x load of E-MPC mean cost and PoF (loads by sojourn, unstable last;
    blank: not evaluated) with the SLA frontier: the lower edge of each load's chosen N
    as a step line (``gid="frontier"``), a star on the chosen cell, "none" where no N
    meets the SLA."""
    res = result.result if isinstance(result, MonotonicityReport) else result
    ns, rows = res.n_values, res.rows
    grids = np.full((2, len(ns), len(rows)), np.nan)
    for j, r in enumerate(rows):
        for e in r.evidence:
            grids[:, ns.index(e.n_servers), j] = e.cost.estimate, e.pof.estimate
    fig = Figure(figsize=(6 + 1.1 * len(rows), 0.4 * len(ns) + 3), layout="constrained")
    xs = np.arange(len(rows))
    level = np.array([len(ns) if r.chosen is None else ns.index(r.chosen) for r in rows]) - 0.5
    for k, (ax, title, cmap) in enumerate(zip(fig.subplots(1, 2), ("E-MPC mean cost-to-go",
                                              "probability of failure"), ("viridis", "magma"),
                                              strict=True)):
        g = grids[k]
        im = ax.imshow(np.ma.masked_invalid(g), origin="lower", aspect="auto", cmap=cmap)
        fig.colorbar(im, ax=ax)
        for (i, j), v in np.ndenumerate(g):
            if not np.isnan(v):
                ax.text(j, i, f"{v:.2f}" if k else f"{v:.0f}", ha="center",
                        va="center", fontsize=7, color="w")
        ax.step(np.r_[xs - 0.5, xs[-1] + 0.5], np.r_[level, level[-1]], where="post",
                color="red", lw=2, gid="frontier", label="SLA frontier")
        for j, r in enumerate(rows):
            if r.chosen is None:
                ax.text(j, len(ns) - 0.5, "none", ha="center", va="bottom", color="red")
            else:
                ax.plot(j, ns.index(r.chosen), "*", color="red", ms=10)
        ax.set_xticks(xs, [f"{_fmt_load(r.load)}\n{r.sojourn_ms:.2g} ms" for r in rows],
                      fontsize=7, rotation=45)
        ax.set_yticks(range(len(ns)), [str(n) for n in ns])
        ax.set_ylim(-0.5, len(ns) + 0.3)
        ax.set(xlabel="load (lambda, mu), M/M/1 sojourn", ylabel="servers N", title=title)
    fig.suptitle(res.sla.describe(), fontsize=9)
    return fig
