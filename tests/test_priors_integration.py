"""Observation-history priors inside E-MPC episodes (paper II-B3, IV-D)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from emcsim import Scenario, run_episode
from emcsim.control.priors import PriorHistory
from emcsim.sim.episode import build_histories
from emcsim.sim.history import history_path, source_scenario


def _base(tmp_path: Path) -> Scenario:
    return Scenario().with_overrides({
        "network.n_servers": 1, "network.capacities": [10], "network.latency": 0,
        "prior.omega": 12, "prior.cache_dir": str(tmp_path),
        "prior.source_capacities": [10, 40]})


def _same(a, b) -> bool:
    ra, rb = a.record(), b.record()
    ra.pop("scenario_hash")
    rb.pop("scenario_hash")
    return all(ra[k] == rb[k] or (ra[k] != ra[k] and rb[k] != rb[k]) for k in ra)


def test_beta_zero_reproduces_uniform_sampling_exactly(tmp_path: Path) -> None:
    base = _base(tmp_path)
    prior0 = base.with_overrides({"prior.mode": "history", "prior.beta": 0.0})
    for seed in range(3):
        assert _same(run_episode(base, seed, controller="empc"),
                     run_episode(prior0, seed, controller="empc"))


def test_history_is_built_once_from_the_collection_runs_and_cached(tmp_path: Path) -> None:
    sc = _base(tmp_path).with_overrides({"prior.mode": "history", "prior.beta": 0.5})
    hs = build_histories(sc, [6, 12])
    p12 = history_path(sc, 12)
    assert p12.exists() and history_path(sc, 6).exists()
    # the collection runs, recomputed independently: seeds offset + k, capacities cycled
    src = source_scenario(sc)
    runs = [run_episode(src.with_overrides({"network.capacities": [[10, 40][k % 2]]}),
                        sc.prior.source_seed_offset + k, controller="empc", trace=True)
            for k in range(12)]
    valid = [r for r in runs if r.valid]
    drop = int(np.floor(0.1 * len(valid) + 1e-9))
    kept = sorted(valid, key=lambda r: r.cost_to_go)[drop:len(valid) - drop]
    assert len(kept) >= 8
    assert hs[12].total == sum(r.ticks for r in kept) > 0
    # a second build loads the files instead of running episodes
    again = build_histories(sc, [12])[12]
    np.testing.assert_array_equal(again.counts, hs[12].counts)
    assert isinstance(PriorHistory.load(p12, K=sc.library.K), PriorHistory)


def test_history_prior_changes_edge_samples_and_laplace_runs(tmp_path: Path) -> None:
    base = _base(tmp_path)
    uni = run_episode(base, 0, controller="empc", trace=True)
    pri = run_episode(base.with_overrides({"prior.mode": "history", "prior.beta": 1.0}), 0,
                      controller="empc", trace=True)
    lap = run_episode(base.with_overrides({"prior.mode": "laplace"}), 0, controller="empc",
                      trace=True)
    assert not np.array_equal(uni.trace.chosen, pri.trace.chosen[: len(uni.trace.chosen)])
    assert lap.ticks > 0 and lap.replies_in_time == lap.ticks


def test_a_sweep_builds_its_histories_in_a_worker_not_in_the_driver(tmp_path: Path,
                                                                    monkeypatch) -> None:
    """The driver loads no kernels (issue 12's memory): the first pending cell's world and
    the histories are built by the workers (:mod:`emcsim.experiments.prepare`),
    then loaded from the cache by every worker; the records are those of an in-process
    sweep over the same cache."""
    import dataclasses

    import emcsim.sim.history as history
    from emcsim.config import SweepConfig
    from emcsim.experiments.store import ResultStore
    from emcsim.experiments.sweep import run_sweep

    def not_here(*args, **kwargs):
        raise AssertionError("the driver built a history")

    base = _base(tmp_path).with_overrides({"prior.mode": "history", "prior.beta": 0.5,
                                           "prior.omega": 4, "mpc.max_ticks": 60})
    sc = dataclasses.replace(base, name="hist", sweep=SweepConfig(
        axes=(("prior.beta", (0.0, 0.5)),), replications=2, controllers=("empc",)))
    monkeypatch.setattr(history, "build_histories", not_here)  # the driver's module only
    run_sweep(sc, tmp_path / "w2.db", workers=2, progress=False)
    assert history_path(sc, 4).exists()
    monkeypatch.undo()
    run_sweep(sc, tmp_path / "w0.db", workers=0, progress=False)

    def rows(p):
        with ResultStore(p, create=False) as s:
            return sorted((r["cell"], r["replication"], repr(r["record"])) for r in s.records())
    assert len(rows(tmp_path / "w2.db")) == 4
    assert rows(tmp_path / "w2.db") == rows(tmp_path / "w0.db")
