"""A sweep collects its observation histories on every worker (emcsim.experiments.prepare)
and writes the files the serial collection writes, byte for byte: the same runs, in the
same order, into :func:`emcsim.control.priors.collect_history`."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from emcsim.config import Scenario, SweepConfig
from emcsim.control.priors import PriorHistory, collect_history
from emcsim.experiments.prepare import MAX_CHUNK, chunk_size
from emcsim.experiments.sweep import run_sweep
from emcsim.sim.collection import collection_run
from emcsim.sim.episode import build_histories, run_episode
from emcsim.sim.history import history_path, source_scenario

OMEGAS = (5, 12)


def scenario(cache: Path) -> Scenario:
    """A history sweep over two Omega (12 collection runs), one E-MPC episode a cell."""
    base = Scenario().with_overrides({
        "network.n_servers": 1, "network.capacities": [10], "network.latency": 0,
        "prior.mode": "history", "prior.beta": 0.5, "prior.omega": OMEGAS[0],
        "prior.cache_dir": str(cache), "prior.source_capacities": [10, 40]})
    return dataclasses.replace(base, name="hist-par", sweep=SweepConfig(
        axes=(("prior.omega", OMEGAS),), replications=1, controllers=("empc",)))


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[int, bytes]:
    """The history files as the collection wrote them before it was parallel: whole episode
    results, run k on capacity source_capacities[k % 2] and seed offset + k."""
    tmp = tmp_path_factory.mktemp("reference")
    sc = scenario(tmp).cell({})
    src, p = source_scenario(sc), sc.prior
    runs = [run_episode(src.with_overrides({"network.capacities": [p.source_capacities[k % 2]]}),
                        p.source_seed_offset + k, controller="empc", trace=True)
            for k in range(max(OMEGAS))]
    assert sum(r.valid for r in runs) >= 8
    out = {}
    for om in OMEGAS:
        h = collect_history(runs, sc.library.K, p.decimals, p.trim, omega=om,
                            scenario_hash=f"{src.content_hash}-{om}")
        h.save(tmp / f"{om}.npz")
        out[om] = (tmp / f"{om}.npz").read_bytes()
    return out


def _files(cache: Path) -> dict[int, bytes]:
    sc = scenario(cache).cell({})
    return {om: history_path(sc, om).read_bytes() for om in OMEGAS}


def test_the_file_names_do_not_depend_on_the_cache_folder(tmp_path: Path) -> None:
    a, b = scenario(tmp_path / "a").cell({}), scenario(tmp_path / "b").cell({})
    assert history_path(a, 12).name == history_path(b, 12).name


@pytest.mark.timeout(240)
def test_a_two_worker_sweep_writes_the_serial_files(tmp_path: Path, reference: dict) -> None:
    assert chunk_size(max(OMEGAS), 2) == 1  # 12 chunks: every worker collects
    summary = run_sweep(scenario(tmp_path / "w2"), tmp_path / "w2.db", workers=2,
                        progress=False)
    assert summary.ran == 2
    assert _files(tmp_path / "w2") == reference
    got = PriorHistory.load(history_path(scenario(tmp_path / "w2").cell({}), 12))
    assert got.total > 0 and got.info["runs"] == 12


def test_the_serial_builder_and_an_in_process_sweep_write_them_too(tmp_path: Path,
                                                                   reference: dict) -> None:
    build_histories(scenario(tmp_path / "serial").cell({}), list(OMEGAS))
    assert _files(tmp_path / "serial") == reference
    run_sweep(scenario(tmp_path / "w0"), tmp_path / "w0.db", workers=0, progress=False)
    assert _files(tmp_path / "w0") == reference


@pytest.mark.timeout(240)
def test_a_chunk_whose_worker_died_is_collected_again(tmp_path: Path, reference: dict,
                                                      monkeypatch: pytest.MonkeyPatch
                                                      ) -> None:
    # the first chunk of collection runs kills its worker: the pool is replaced and the
    # chunk resubmitted; the files are those of an undisturbed collection
    monkeypatch.setenv("EMCSIM_TEST_CRASH_ONCE", str(tmp_path / "crashed"))
    summary = run_sweep(scenario(tmp_path / "c"), tmp_path / "c.db", workers=2,
                        progress=False)
    assert (tmp_path / "crashed").exists() and summary.restarts >= 1
    assert _files(tmp_path / "c") == reference


def test_a_collection_run_is_what_collect_history_reads(tmp_path: Path) -> None:
    sc = source_scenario(scenario(tmp_path).cell({}))
    r = run_episode(sc, sc.prior.source_seed_offset, controller="empc", trace=True)
    slim = collection_run(r)
    assert (slim.valid, slim.cost_to_go, slim.map_id, slim.generator_version,
            slim.scenario_hash, slim.seed) == (r.valid, r.cost_to_go, r.map_id,
                                               r.generator_version, r.scenario_hash, r.seed)
    np.testing.assert_array_equal(slim.trace.poses, r.trace.poses)
    np.testing.assert_array_equal(slim.trace.chosen, r.trace.chosen)
    assert chunk_size(3600, 2) == MAX_CHUNK and chunk_size(1, 16) == 1


_DRIVER = """
import dataclasses, sys
from emcsim.config import Scenario, SweepConfig
from emcsim.experiments.sweep import run_sweep
base = Scenario().with_overrides({{"network.n_servers": 1, "prior.mode": "history",
                                  "prior.omega": 4, "prior.cache_dir": {cache!r}}})
sc = dataclasses.replace(base, name="driver", sweep=SweepConfig(
    axes=(("prior.beta", (0.0, 0.5)),), replications=1, controllers=("empc",)))
if __name__ == "__main__":
    run_sweep(sc, {store!r}, workers=2, progress=False)
    print(" ".join(m for m in ("numba", "emcsim.control.priors", "emcsim.sim.episode")
                   if m in sys.modules))
"""


@pytest.mark.timeout(240)
def test_the_driver_of_a_history_sweep_loads_no_kernels(tmp_path: Path) -> None:
    import subprocess
    import sys

    script = tmp_path / "driver.py"
    script.write_text(_DRIVER.format(cache=str(tmp_path / "h"), store=str(tmp_path / "d.db")))
    out = subprocess.run([sys.executable, str(script)], check=True, capture_output=True,
                         text=True).stdout
    assert out.strip() == ""
    assert len(list((tmp_path / "h").glob("history-*-4.npz"))) == 1
