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

A sweep collects in parallel (:mod:`emcsim.experiments.prepare`): its workers run chunks of
the run sequence (:func:`collection_runs`, ``start .. stop``) and return each run as a
:class:`~emcsim.sim.collection.CollectionRun`, the fields that
:func:`~emcsim.control.priors.collect_history` reads (a few kilobytes a run instead of the
whole trace), and one worker assembles and saves the histories of a group from all of
them, in order (:func:`save_histories`). The serial :func:`build_histories` takes the same
path in one process, so both write the same files.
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
from emcsim.sim.collection import CollectionRun, CollectionTrace, collection_run

__all__ = ["CollectionRun", "CollectionTrace", "build_histories", "collection_run",
           "collection_runs", "history_dir", "history_for", "history_groups", "history_path",
           "prepare_histories", "runs_needed", "save_histories", "source_scenario"]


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


def collection_runs(scenario: Scenario, start: int, stop: int, run: Runner
                    ) -> list[CollectionRun]:
    """Runs ``start .. stop - 1`` of a scenario's collection sequence, with ``run``.

    Run ``k`` is the E-MPC episode of the collection scenario (:func:`source_scenario`)
    with every server at capacity ``prior.source_capacities[k % len]``, on seed
    ``prior.source_seed_offset + k``, traced.
    """
    src = source_scenario(scenario)
    p = scenario.prior
    caps = p.source_capacities
    variants = [src.with_overrides({"network.capacities": [c]}) for c in caps]
    return [collection_run(run(variants[k % len(caps)], p.source_seed_offset + k,
                               controller="empc", trace=True)) for k in range(start, stop)]


def _missing(scenario: Scenario, omegas: list[int]) -> list[int]:
    return [om for om in sorted(set(omegas)) if not history_path(scenario, om).exists()]


def runs_needed(scenario: Scenario, omegas: list[int]) -> int:
    """The collection runs the histories of ``omegas`` not yet cached need (0: all are)."""
    return max(_missing(scenario, omegas), default=0)


def save_histories(scenario: Scenario, omegas: list[int], runs: list[CollectionRun]
                   ) -> dict[int, PriorHistory]:
    """Build and save the histories of ``omegas`` not yet cached from the first runs of the
    collection sequence (``runs``, in order: at least the largest such ``omega``)."""
    src = source_scenario(scenario)
    p = scenario.prior
    out: dict[int, PriorHistory] = {}
    missing = _missing(scenario, omegas)
    if missing:
        _make_history_dir(scenario)
    for om in missing:
        h = collect_history(runs, scenario.library.K, p.decimals, p.trim, omega=om,
                            scenario_hash=f"{src.content_hash}-{om}")
        h.save(history_path(scenario, om))
        out[om] = h
    return out


def build_histories(scenario: Scenario, omegas: list[int], run: Runner
                    ) -> dict[int, PriorHistory]:
    """Build (or load) the histories of every ``omega`` from one run sequence of ``run``."""
    src = source_scenario(scenario)
    out: dict[int, PriorHistory] = {}
    missing = _missing(scenario, omegas)
    for om in sorted(set(omegas) - set(missing)):
        out[om] = PriorHistory.load(history_path(scenario, om), K=scenario.library.K,
                                    scenario_hash=f"{src.content_hash}-{om}")
    if missing:
        runs = collection_runs(scenario, 0, max(missing), run)
        out.update(save_histories(scenario, missing, runs))
    return dict(sorted(out.items()))


@lru_cache(maxsize=32)
def history_for(scenario: Scenario, run: Runner) -> PriorHistory:
    """The history of a scenario's ``prior.omega`` (built on first use, then cached)."""
    return build_histories(scenario, [scenario.prior.omega], run)[scenario.prior.omega]


def history_groups(scenario: Scenario) -> list[tuple[Scenario, list[int]]]:
    """The histories the cells of ``scenario`` need: per collection scenario (in the order
    of the cells) its first history cell and the ``prior.omega`` values of its cells."""
    groups: dict[str, tuple[Scenario, set[int]]] = {}
    for _, cell in scenario.cells():
        if cell.prior.mode != "history":
            continue
        key = source_scenario(cell).content_hash
        groups.setdefault(key, (cell, set()))[1].add(cell.prior.omega)
    return [(cell, sorted(oms)) for cell, oms in groups.values()]


def prepare_histories(scenario: Scenario, run: Runner) -> int:
    """Build every history the cells of ``scenario`` need, once, in this process.

    Call it in a sweep's driver before dispatching cells, so that workers only load cached
    files. Returns the number of histories available.
    """
    return sum(len(build_histories(cell, oms, run)) for cell, oms in history_groups(scenario))
