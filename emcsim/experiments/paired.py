"""Paired MPC / E-MPC comparisons over a scenario's cells (serial runner).

Both controllers run on the same replication seeds, so the agent's local samples are common
random numbers and the per-seed difference isolates the edge's contribution. Standard MPC
does not depend on the network section, so its episodes are computed once per
(non-network scenario, seed) and shared by every cell that differs only in the network.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import PurePath
from typing import TYPE_CHECKING, Any

import numpy as np

from emcsim.config import MAX_SEED, ConfigError, Scenario
from emcsim.experiments.stats import Interval, mean_ci, paired_difference, wilson
from emcsim.experiments.sweep import MAX_EPISODES
from emcsim.sim.controllers import CONTROLLERS
from emcsim.sim.episode import mpc_equivalence_key
from emcsim.sim.result import EpisodeResult
from emcsim.validation import check_callable, check_int, show
from emcsim.world.world import require_scenario

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["PairedCell", "paired_episodes", "paired_json", "paired_table", "run_paired"]


@dataclass(frozen=True)
class PairedCell:
    """One cell: its overrides and the episodes of each controller (seed order)."""

    label: str
    overrides: dict[str, Any]
    results: dict[str, list[EpisodeResult]] = field(default_factory=dict)

    def cost(self, controller: str) -> Interval:
        """Mean cost-to-go of valid episodes with a 95% t-interval."""
        return mean_ci([r.cost_to_go for r in self.results.get(controller, []) if r.valid])

    def pof(self, controller: str) -> Interval:
        """Probability of failure with a 95% Wilson interval."""
        rs = self.results.get(controller, [])
        return wilson(sum(not r.valid for r in rs), len(rs))

    def cars(self) -> int:
        """The most cars an episode of this cell drove (1: the paper's single car)."""
        return max((getattr(r, "fleet_cars", 1) for rs in self.results.values() for r in rs),
                   default=1)

    def fleet_cost(self, controller: str) -> Interval:
        """Mean over episodes of the mean car's cost-to-go (``fleet_cost_mean``, over the
        cars that reached), with a 95% t-interval."""
        return mean_ci([r.fleet_cost_mean for r in self.results.get(controller, [])
                        if not np.isnan(r.fleet_cost_mean)])

    def fleet_pof(self, controller: str) -> Interval:
        """The share of car-trips that failed, with a 95% Wilson interval over car-trips
        (cars of one episode are correlated: docs/model.md, "Traffic")."""
        rs = self.results.get(controller, [])
        return wilson(sum(r.fleet_failed for r in rs), sum(r.fleet_cars for r in rs))

    def paired(self, a: str = "empc", b: str = "mpc") -> Interval:
        """Mean of ``a - b`` cost-to-go over seeds where both are valid (95% t-interval)."""
        pairs = [(x.cost_to_go, y.cost_to_go)
                 for x, y in zip(self.results.get(a, []), self.results.get(b, []), strict=False)
                 if x.valid and y.valid]
        if not pairs:
            return mean_ci([])
        xa, xb = np.array(pairs).T
        return paired_difference(xa, xb)

    def to_frame(self) -> pd.DataFrame:
        """The cell's episodes as a tidy table, one row per episode: ``cell`` (the label),
        one column per override (its dotted key; a list value as a tuple), ``controller``,
        ``seed``, ``cell_hash`` and the record's fields as :func:`emcsim.load_results`
        names them (``path_length_m``, ...). ``pd.concat([c.to_frame() for c in cells])``
        is a whole run."""
        import pandas as pd

        from emcsim.experiments.frame import _proper, record_columns

        rows = []
        for ctrl, results in self.results.items():
            for r in results:
                rec = r.record()
                rows.append({"cell": self.label,
                             **{k: _proper(v) for k, v in self.overrides.items()},
                             "controller": ctrl, "seed": r.seed,
                             "cell_hash": rec["scenario_hash"],
                             **record_columns(rec, skip=self.overrides)})
        return pd.DataFrame(rows)

    def reduction(self) -> float:
        """Paired cost reduction of E-MPC relative to MPC's mean over the same pairs.

        A difference of exactly zero is a reduction of +0.0 (never ``-0.0``, which prints
        as ``-0.0%``).
        """
        d = self.paired()
        pairs = [y.cost_to_go for x, y in zip(self.results.get("empc", []),
                                              self.results.get("mpc", []), strict=False)
                 if x.valid and y.valid]
        return (0.0 - d.estimate) / float(np.mean(pairs)) + 0.0 if pairs else float("nan")


#: The paper's symbols of the swept fields (docs/glossary.md), for cell labels.
SYMBOLS = {"network.capacities": "c", "network.n_servers": "N", "network.availability": "p",
           "network.load_lambda": "λ", "network.load_mu": "μ", "network.agents": "K",
           "prior.beta": "β", "prior.omega": "Ω"}


def _value(v: Any) -> str:
    if isinstance(v, list | tuple):
        return _value(v[0]) if len(v) == 1 else "[" + ", ".join(_value(x) for x in v) + "]"
    return f"{v:g}" if isinstance(v, float) else str(v)


def cell_label(overrides: dict[str, Any]) -> str:
    """A cell's label in the paper's notation: ``c = 10``, ``δ2``, ``map 878``; a field
    without a symbol by its name (``max_ticks = 300``)."""
    parts = []
    for k, v in overrides.items():
        if k == "network.latency":
            parts.append(f"δ{_value(v)}")
        elif k == "network.latency_profile":
            parts.append(f"profile {PurePath(str(v)).name}" if v else "no profile")
        elif k == "world.map_id":
            parts.append(f"map {_value(v)}")
        else:
            parts.append(f"{SYMBOLS.get(k, k.split('.')[-1])} = {_value(v)}")
    return ", ".join(parts) or "base"


def _mpc_key(sc: Scenario, seed: int) -> tuple[str, int]:
    return mpc_equivalence_key(sc), seed


def paired_episodes(scenario: Scenario, seeds: Sequence[int],
                    controllers: tuple[str, ...] = ("mpc", "empc")) -> int:
    """The episodes :func:`run_paired` simulates: standard MPC once per MPC-equivalent
    cells and seed, the other controllers once per cell and seed."""
    cells = [sc for _, sc in scenario.cells()]
    n = len(seeds) * len(cells) * sum(c != "mpc" for c in controllers)
    if "mpc" in controllers:
        n += len(seeds) * len({mpc_equivalence_key(sc) for sc in cells})
    return n


def check_seeds(seeds: Any, name: str = "seeds") -> Sequence[int]:
    """``seeds`` as a sequence of distinct seeds in ``[0, MAX_SEED]`` (a ``range`` stays
    one); TypeError or :class:`~emcsim.config.ConfigError` naming ``name`` otherwise."""
    if isinstance(seeds, str | bytes) or not isinstance(seeds, range | Sequence):
        raise TypeError(f"{name}: {show(seeds)} is not a range or a list of seeds; allowed: "
                        "e.g. range(10) or [0, 1, 2]")
    if len(seeds) == 0:
        raise ConfigError(f"{name}: {show(seeds)} is empty; allowed: at least one seed")
    if len(seeds) > MAX_EPISODES:
        raise ConfigError(f"{name}: {len(seeds)} seeds; allowed: at most {MAX_EPISODES}")
    if isinstance(seeds, range):
        for v in (seeds[0], seeds[-1]):
            check_int(f"{name} ({show(seeds)})", v, 0, MAX_SEED)
        return seeds
    out = [check_int(f"{name}[{i}]", v, 0, MAX_SEED) for i, v in enumerate(seeds)]
    if len(set(out)) != len(out):
        dup = next(v for v in out if out.count(v) > 1)
        raise ConfigError(f"{name}: seed {dup} is given twice; allowed: distinct seeds")
    return out


def check_controllers(controllers: Any, name: str = "controllers") -> tuple[str, ...]:
    """``controllers`` as a tuple of distinct names of :data:`CONTROLLERS`."""
    allowed = ", ".join(repr(c) for c in CONTROLLERS)
    if isinstance(controllers, str):
        raise TypeError(f"{name}: {controllers!r} is a string, not a tuple of controllers; "
                        f"allowed: a tuple of {allowed}, such as ({controllers!r},)")
    if not isinstance(controllers, tuple | list):
        raise TypeError(f"{name}: {show(controllers)} is not a tuple; allowed: a tuple of "
                        f"{allowed}")
    if not controllers:
        raise ConfigError(f"{name}: {show(controllers)} is empty; allowed: one or more of "
                          f"{allowed}")
    for c in controllers:
        if not isinstance(c, str) or c not in CONTROLLERS:
            raise ConfigError(f"{name}: {show(c)} is not a controller; allowed: {allowed}")
    if len(set(controllers)) != len(controllers):
        raise ConfigError(f"{name}: {show(controllers)} names a controller twice; allowed: "
                          "each at most once")
    return tuple(controllers)


def run_paired(scenario: Scenario, seeds: Sequence[int],
               controllers: tuple[str, ...] = ("mpc", "empc"),
               progress: Callable[[int, int], None] | None = None, *,
               workers: int = 0) -> list[PairedCell]:
    """Run every cell of ``scenario`` for every controller on ``seeds``.

    Parameters
    ----------
    scenario : Scenario
    seeds : range or sequence of int
        Distinct replication seeds in ``[0, 2**63 - 1]``, at most
        :data:`~emcsim.experiments.sweep.MAX_EPISODES`.
    controllers : tuple of str
        One or more of ``"mpc"``, ``"empc"``, each at most once.
    progress : callable, optional
        ``progress(done, total)`` is called before the first episode and after each
        simulated one (:func:`paired_episodes` of them; shared standard-MPC episodes count
        once).
    workers : int
        Worker processes that run the episodes (``0``: this process); the cells are the
        same on any number (:func:`emcsim.experiments.episodes.run_episodes`).

    Raises
    ------
    TypeError
        An argument of the wrong type (a scenario that is not a Scenario, ``seeds`` that
        are not a range or a list, ``controllers`` given as one string).
    ConfigError
        A value out of range (no seeds, a seed above 2**63 - 1, more than MAX_EPISODES
        episodes, an unknown controller, too many workers); checked before any episode
        runs.
    """
    from emcsim.experiments.episodes import run_episodes
    from emcsim.experiments.executors import max_workers
    from emcsim.sim.episode import prepare_histories

    require_scenario(scenario)
    seeds = check_seeds(seeds)
    controllers = check_controllers(controllers)
    check_callable("progress", progress)
    check_int("workers", workers, 0, max_workers())
    n = len(scenario.cells()) * len(seeds) * len(controllers)
    if n > MAX_EPISODES:
        raise ConfigError(f"seeds: {len(seeds)} seeds give {n} episodes over the scenario's "
                          f"cells and controllers; allowed: at most {MAX_EPISODES}")
    prepare_histories(scenario)
    cells = scenario.cells()
    jobs: list[tuple[Scenario, int, str]] = []
    index: dict[tuple[Any, ...], int] = {}
    for k, (_, sc) in enumerate(cells):
        for ctrl in controllers:
            for s in seeds:
                key = ("mpc", *_mpc_key(sc, s)) if ctrl == "mpc" else (ctrl, k, s)
                if key not in index:
                    index[key] = len(jobs)
                    jobs.append((sc, s, ctrl))
    done = run_episodes(jobs, workers, progress)
    out = []
    for k, (ov, sc) in enumerate(cells):
        res: dict[str, list[EpisodeResult]] = {}
        for ctrl in controllers:
            rs = []
            for s in seeds:
                key = ("mpc", *_mpc_key(sc, s)) if ctrl == "mpc" else (ctrl, k, s)
                r = done[index[key]]
                if r.scenario_hash != sc.content_hash:  # a shared standard-MPC episode
                    r = dataclasses.replace(r, scenario_hash=sc.content_hash)
                rs.append(r)
            res[ctrl] = rs
        out.append(PairedCell(cell_label(ov), ov, res))
    return out


def paired_table(cells: list[PairedCell]) -> str:
    """A text table (pandas): per cell MPC and E-MPC mean cost-to-go of valid episodes with
    95% t-intervals and the probability of failure, the paired difference E-MPC - MPC with
    its interval and the number of pairs, and the reduction relative to MPC.

    Raises
    ------
    TypeError
        ``cells`` is not a list of :class:`PairedCell` (as :func:`run_paired` returns).
    ConfigError
        ``cells`` is empty.
    """
    import pandas as pd

    if not isinstance(cells, list | tuple) or not all(isinstance(c, PairedCell)
                                                      for c in cells):
        raise TypeError(f"cells: {show(cells)} is not a list of PairedCell; allowed: what "
                        "run_paired returns")
    if not cells:
        raise ConfigError("cells: [] is empty; allowed: the cells run_paired returns")

    def iv(i: Interval, width: int = 7) -> str:
        return f"{i.estimate:.1f} [{i.low:{width}.1f}, {i.high:{width}.1f}]"

    w = max([len(c.label) for c in cells] + [4])
    rows = []
    for c in cells:
        d = c.paired()
        rows.append({"cell": c.label.ljust(w),
                     "MPC cost [95% CI]": iv(c.cost("mpc")),
                     "MPC PoF": f"{c.pof('mpc').estimate:.2f}",
                     "E-MPC cost [95% CI]": iv(c.cost("empc")),
                     "E-MPC PoF": f"{c.pof('empc').estimate:.2f}",
                     "E-MPC - MPC [95% CI]": iv(d, 8),
                     "pairs": d.n,
                     "reduction": f"{c.reduction():.1%}"})
    columns = ["cell", "MPC cost [95% CI]", "MPC PoF", "E-MPC cost [95% CI]", "E-MPC PoF",
               "E-MPC - MPC [95% CI]", "pairs", "reduction"]
    df = pd.DataFrame(rows, columns=columns)
    text = df.rename(columns={"cell": "cell".ljust(w)}).to_string(index=False)
    if max(c.cars() for c in cells) <= 1:
        return text
    fleet = [{"cell": c.label.ljust(w), "cars": c.cars(),
              "MPC mean car [95% CI]": iv(c.fleet_cost("mpc")),
              "MPC car PoF": f"{c.fleet_pof('mpc').estimate:.2f}",
              "E-MPC mean car [95% CI]": iv(c.fleet_cost("empc")),
              "E-MPC car PoF": f"{c.fleet_pof('empc').estimate:.2f}",
              "edge samples/tick car 0 / mean car": _edge(c)} for c in cells]
    ft = pd.DataFrame(fleet).rename(columns={"cell": "cell".ljust(w)}).to_string(index=False)
    return (text + "\n\nThe fleet (every car; the table above is car 0, the tagged car):\n"
            + ft)


def _edge(c: PairedCell) -> str:
    rs = c.results.get("empc", [])
    if not rs:
        return "-"
    car0 = np.mean([r.edge_samples / r.ticks if r.ticks else 0.0 for r in rs])
    mean = np.mean([r.fleet_edge_samples_per_tick for r in rs])
    return f"{car0:.1f} / {mean:.1f}"


def paired_json(scenario: Scenario, cells: list[PairedCell]) -> dict[str, Any]:
    """Cells with their aggregates and every episode record, for ``--json``."""
    out = []
    for c in cells:
        agg: dict[str, Any] = {}
        for ctrl in c.results:
            agg[ctrl] = {"cost_to_go": c.cost(ctrl).as_dict(),
                         "failure_rate": c.pof(ctrl).as_dict(),
                         "fleet_cost_mean": c.fleet_cost(ctrl).as_dict(),
                         "fleet_failure_rate": c.fleet_pof(ctrl).as_dict()}
        if "mpc" in c.results and "empc" in c.results:
            agg["paired_empc_minus_mpc"] = c.paired().as_dict()
            agg["reduction"] = c.reduction()
        out.append({"cell": c.overrides, "aggregate": agg,
                    "episodes": {k: [r.record() for r in v] for k, v in c.results.items()}})
    return {"scenario": scenario.name, "scenario_hash": scenario.content_hash, "cells": out}
