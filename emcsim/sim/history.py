"""Building the observation histories D'_prior that edge servers sample from (IV-D).

The paper collects its prior data from 3600 earlier runs on the same map (its 18 scenario
options x 200 iterations). emcsim's collection runs are E-MPC episodes of the scenario
itself with the prior switched off, on seeds ``source_seed_offset, +1, ...`` (disjoint from
the evaluation seeds); run ``k`` gives every server the capacity
``source_capacities[k % len]`` (by default scenario 1's options 0, 10, ..., 100, so every
prefix mixes weak and strong edge assistance, as the paper's mix of scenario options
does). The first ``Omega`` runs give the history of that ``Omega``
(:func:`emcsim.control.priors.collect_history`: valid runs, the top and bottom 10 % by
cost-to-go dropped, the executed primitive recorded at the anchor of every tick). The
histories of several ``Omega`` are prefixes of one run sequence, so they are built together
and cached as ``.npz`` files keyed by the collection scenario's hash.

The files live in :func:`history_dir`: ``prior.cache_dir`` is a folder *under the emcsim
cache directory* (:func:`emcsim.caches.cache_root`; ``histories`` by default), created
owner-only. Only code and ``--set`` may name an absolute folder instead; a scenario file
cannot (:func:`emcsim.config.load_scenario`), so scenario files never choose where emcsim
writes.

The collection runs are episodes, and an episode with a history prior needs a history, so
this module does not import the episode layer: every builder takes the episode runner
``run`` (``run(scenario, seed, controller="empc", trace=True)``), and
:mod:`emcsim.sim.episode` passes its own ``run_episode`` (its ``build_histories`` and
``prepare_histories`` are these functions with the runner bound).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

from emcsim._numba_cache import source_hash
from emcsim.caches import cache_root, private_dir
from emcsim.config import PriorConfig, Scenario
from emcsim.control.priors import PriorHistory, collect_history

__all__ = ["build_histories", "history_dir", "history_for", "history_path",
           "prepare_histories", "source_scenario"]


def source_scenario(scenario: Scenario) -> Scenario:
    """The collection scenario: the same world and network with the prior off."""
    p = scenario.prior
    off = PriorConfig(mode="none", decimals=p.decimals, trim=p.trim,
                      source_seed_offset=p.source_seed_offset,
                      source_capacities=p.source_capacities, cache_dir=p.cache_dir)
    return dataclasses.replace(scenario, prior=off, sweep=None, name="prior-source")


def history_dir(scenario: Scenario) -> Path:
    """The folder of a scenario's history files: ``prior.cache_dir`` under the emcsim cache
    directory, or that folder itself when it is absolute (given by code or ``--set``)."""
    d = Path(scenario.prior.cache_dir)
    return d if d.is_absolute() else cache_root() / d


def _make_history_dir(scenario: Scenario) -> Path:
    d = Path(scenario.prior.cache_dir)
    if d.is_absolute():
        return private_dir(d)
    return private_dir(cache_root() / d, cache_root())


def history_path(scenario: Scenario, omega: int) -> Path:
    """Cache file of the history of ``omega`` collection runs.

    Keyed by the collection scenario and by the package source (a code change that alters
    the runs must not reuse histories built before it).
    """
    src = source_scenario(scenario)
    return history_dir(scenario) / f"history-{src.content_hash}-{source_hash()}-{omega}.npz"


#: The episode runner the builders call: ``run(scenario, seed, controller=..., trace=...)``.
Runner = Callable[..., object]


def build_histories(scenario: Scenario, omegas: list[int], run: Runner
                    ) -> dict[int, PriorHistory]:
    """Build (or load) the histories of every ``omega`` from one run sequence of ``run``."""
    src = source_scenario(scenario)
    p = scenario.prior
    want = sorted(set(omegas))
    out: dict[int, PriorHistory] = {}
    missing = []
    for om in want:
        path = history_path(scenario, om)
        if path.exists():
            out[om] = PriorHistory.load(path, K=scenario.library.K,
                                        scenario_hash=f"{src.content_hash}-{om}")
        else:
            missing.append(om)
    if missing:
        caps = p.source_capacities
        variants = [src.with_overrides({"network.capacities": [c]}) for c in caps]
        runs = [run(variants[k % len(caps)], p.source_seed_offset + k,
                            controller="empc", trace=True) for k in range(max(missing))]
        _make_history_dir(scenario)
        for om in missing:
            h = collect_history(runs, scenario.library.K, p.decimals, p.trim, omega=om,
                                scenario_hash=f"{src.content_hash}-{om}")
            h.save(history_path(scenario, om))
            out[om] = h
    return out


@lru_cache(maxsize=32)
def history_for(scenario: Scenario, run: Runner) -> PriorHistory:
    """The history of a scenario's ``prior.omega`` (built on first use, then cached)."""
    return build_histories(scenario, [scenario.prior.omega], run)[scenario.prior.omega]


def prepare_histories(scenario: Scenario, run: Runner) -> int:
    """Build every history the cells of ``scenario`` need, once, in this process.

    Call it in a sweep's driver before dispatching cells, so that workers only load cached
    files. Returns the number of histories available.
    """
    groups: dict[str, tuple[Scenario, set[int]]] = {}
    for _, cell in scenario.cells():
        if cell.prior.mode != "history":
            continue
        key = source_scenario(cell).content_hash
        groups.setdefault(key, (cell, set()))[1].add(cell.prior.omega)
    return sum(len(build_histories(cell, sorted(oms), run)) for cell, oms in groups.values())
