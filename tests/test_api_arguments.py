"""The Python API as strict as the command line (issue 21, group 8), as a table.

Every public function of :mod:`emcsim` (``emcsim.__all__``) checks its arguments before it
does any work: a bad one raises TypeError or ValueError (ConfigError is a ValueError) whose
one-line message starts with the argument's name, and nothing runs first (no episode: a
progress callback is never called; no store, no file is created).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import emcsim
from emcsim import (
    MpcEngine,
    PairedCell,
    Scenario,
    frechet_distance,
    load_results,
    load_scenario,
    make_world,
    paired_table,
    plan_capacity,
    run_episode,
    run_paired,
    run_sweep,
)
from emcsim.config import ConfigError

SC = Scenario().with_overrides({"mpc.max_ticks": 5})
CALLS: list[int] = []


def _count(done: int, total: int) -> None:
    CALLS.append(done)


def _world():
    return make_world(160, SC)


#: name -> (call, exception type, the start of the message)
CASES = {
    # run_paired
    "run_paired(None, ...)": (lambda: run_paired(None, range(2)), TypeError, "scenario:"),
    "run_paired a dict": (lambda: run_paired({}, range(2)), TypeError, "scenario:"),
    "run_paired(sc, 3)": (lambda: run_paired(SC, 3), TypeError, "seeds:"),
    "run_paired seeds a generator": (lambda: run_paired(SC, (s for s in range(2))), TypeError,
                                     "seeds:"),
    "run_paired seeds a string": (lambda: run_paired(SC, "012"), TypeError, "seeds:"),
    "run_paired range(10**12)": (lambda: run_paired(SC, range(10**12), progress=_count),
                                 ConfigError, "seeds:"),
    "run_paired range(0)": (lambda: run_paired(SC, range(0)), ConfigError, "seeds:"),
    "run_paired seed 2**63": (lambda: run_paired(SC, [2**63]), ConfigError, "seeds[0]:"),
    "run_paired range up to 2**63": (lambda: run_paired(SC, range(2**63 - 1, 2**63 + 1)),
                                     ConfigError, "seeds"),
    "run_paired negative seed": (lambda: run_paired(SC, [0, -1]), ConfigError, "seeds[1]:"),
    "run_paired float seed": (lambda: run_paired(SC, [0.5]), TypeError, "seeds[0]:"),
    "run_paired bool seed": (lambda: run_paired(SC, [True]), TypeError, "seeds[0]:"),
    "run_paired duplicate seeds": (lambda: run_paired(SC, [1, 1]), ConfigError, "seeds:"),
    "run_paired controllers='mpc'": (lambda: run_paired(SC, range(2), "mpc"), TypeError,
                                     "controllers:"),
    "run_paired controllers=()": (lambda: run_paired(SC, range(2), ()), ConfigError,
                                  "controllers:"),
    "run_paired controllers=None": (lambda: run_paired(SC, range(2), None), TypeError,
                                    "controllers:"),
    "run_paired unknown controller": (lambda: run_paired(SC, range(2), ("mpc", "rl")),
                                      ConfigError, "controllers:"),
    "run_paired controller twice": (lambda: run_paired(SC, range(2), ("mpc", "mpc")),
                                    ConfigError, "controllers:"),
    "run_paired progress=5": (lambda: run_paired(SC, range(2), progress=5), TypeError,
                              "progress:"),
    "run_paired workers -1": (lambda: run_paired(SC, range(2), workers=-1), ConfigError,
                              "workers:"),
    # run_episode
    "run_episode(None)": (lambda: run_episode(None), TypeError, "scenario:"),
    "run_episode a path": (lambda: run_episode("scenarios/standard_mpc.toml"), TypeError,
                           "scenario:"),
    "run_episode seed 2**63": (lambda: run_episode(SC, 2**63), ConfigError, "seed:"),
    "run_episode seed -1": (lambda: run_episode(SC, -1), ConfigError, "seed:"),
    "run_episode seed 1.5": (lambda: run_episode(SC, 1.5), TypeError, "seed:"),
    "run_episode seed '1'": (lambda: run_episode(SC, "1"), TypeError, "seed:"),
    "run_episode seed True": (lambda: run_episode(SC, True), TypeError, "seed:"),
    "run_episode controller 'MPC'": (lambda: run_episode(SC, controller="MPC"), ConfigError,
                                     "controller:"),
    "run_episode controller a list": (lambda: run_episode(SC, controller=["mpc"]),
                                      ConfigError, "controller:"),
    "run_episode trace 'yes'": (lambda: run_episode(SC, trace="yes"), TypeError, "trace:"),
    # make_world
    "make_world('160')": (lambda: make_world("160"), TypeError, "map_id:"),
    "make_world(-1)": (lambda: make_world(-1), ConfigError, "map_id:"),
    "make_world(2**31)": (lambda: make_world(2**31), ConfigError, "map_id:"),
    "make_world(160.0)": (lambda: make_world(160.0), TypeError, "map_id:"),
    "make_world(160, {})": (lambda: make_world(160, {}), TypeError, "scenario:"),
    # load_scenario
    "load_scenario(None)": (lambda: load_scenario(None), TypeError, "path:"),
    "load_scenario(3)": (lambda: load_scenario(3), TypeError, "path:"),
    "load_scenario('/dev/zero')": (lambda: load_scenario("/dev/zero"), ConfigError,
                                   "/dev/zero:"),
    # Scenario
    "Scenario(seed=2**63)": (lambda: Scenario(seed=2**63), ConfigError, "seed:"),
    "Scenario(world={})": (lambda: Scenario(world={}), ConfigError, "world:"),
    "with_overrides a list": (lambda: SC.with_overrides([("mpc.c", 5)]), TypeError,
                              "overrides:"),
    # load_results
    "load_results(None)": (lambda: load_results(None), TypeError, "path:"),
    "load_results(path, 5)": (lambda: load_results("x.db", 5), TypeError, "scenario_hash:"),
    "load_results('/dev/null')": (lambda: load_results("/dev/null"), ValueError, "/dev/null:"),
    # paired_table
    "paired_table(None)": (lambda: paired_table(None), TypeError, "cells:"),
    "paired_table([])": (lambda: paired_table([]), ConfigError, "cells:"),
    "paired_table of dicts": (lambda: paired_table([{}]), TypeError, "cells:"),
    # frechet_distance
    "frechet_distance NaN": (lambda: frechet_distance([[np.nan, 0.0]], [[0.0, 0.0]]),
                             ValueError, "P:"),
    "frechet_distance a string": (lambda: frechet_distance([[0.0, 0.0]], "ab"), TypeError,
                                  "Q:"),
    "frechet_distance shape (3,)": (lambda: frechet_distance([0.0, 1.0, 2.0], [[0.0, 0.0]]),
                                    ValueError, "P:"),
    "frechet_distance empty": (lambda: frechet_distance(np.empty((0, 2)), [[0.0, 0.0]]),
                               ValueError, "P:"),
    # run_sweep
    "run_sweep(None, ...)": (lambda: run_sweep(None, "s.db"), TypeError, "scenario:"),
    "run_sweep a store 5": (lambda: run_sweep(SC, 5), TypeError, "store_path:"),
    "run_sweep workers -1": (lambda: run_sweep(SC, "s.db", workers=-1), ConfigError,
                             "workers:"),
    "run_sweep progress 'y'": (lambda: run_sweep(SC, "s.db", progress="y"), TypeError,
                               "progress:"),
    "run_sweep replications True": (lambda: run_sweep(SC, "s.db", replications=True),
                                    ConfigError, "replications:"),
    "run_sweep executor 5": (lambda: run_sweep(SC, "s.db", executor=5), TypeError,
                             "executor:"),
    "run_sweep only 5": (lambda: run_sweep(SC, "s.db", only=5), TypeError, "only:"),
    "run_sweep scheduler 5": (lambda: run_sweep(SC, "s.db", scheduler=5), ConfigError,
                              "scheduler:"),
    "run_sweep first_worker_s 0": (lambda: run_sweep(SC, "s.db", scheduler="tcp://h:1",
                                                     first_worker_s=0), ConfigError,
                                   "first_worker_s:"),
    "run_sweep store /dev/null": (lambda: run_sweep(SC, "/dev/null"), ValueError,
                                  "/dev/null:"),
    # plan_capacity
    "plan_capacity(None, ...)": (lambda: plan_capacity(None, max_cost=1.0, max_pof=None,
                                                       n_values=[1]), TypeError, "scenario:"),
    "plan_capacity maps 5": (lambda: plan_capacity(SC, max_cost=1.0, max_pof=None,
                                                   n_values=[1], maps=5), TypeError, "maps:"),
    "plan_capacity n_values '12'": (lambda: plan_capacity(SC, max_cost=1.0, max_pof=None,
                                                          n_values="12"), TypeError,
                                    "n_values:"),
    "plan_capacity evaluate 5": (lambda: plan_capacity(SC, max_cost=1.0, max_pof=None,
                                                       n_values=[1], evaluate=5), TypeError,
                                 "evaluate:"),
    "plan_capacity on_round 5": (lambda: plan_capacity(SC, max_cost=1.0, max_pof=None,
                                                       n_values=[1], on_round=5), TypeError,
                                 "on_round:"),
    "plan_capacity replications 1.5": (lambda: plan_capacity(SC, max_cost=1.0, max_pof=None,
                                                             n_values=[1], replications=1.5),
                                       ConfigError, "replications:"),
    # MpcEngine
    "MpcEngine(None, sc)": (lambda: MpcEngine(None, SC), TypeError, "world:"),
    "MpcEngine(world, None)": (lambda: MpcEngine(_world(), None), TypeError, "scenario:"),
    "MpcEngine.plan a NaN pose": (lambda: MpcEngine(_world(), SC).plan([np.nan, 0, 0],
                                                                      np.arange(3)),
                                  ValueError, "pose:"),
    "MpcEngine.plan count 0": (lambda: MpcEngine(_world(), SC).plan(
        [0.1, 0.1, 0.0], count=0, rng=np.random.default_rng(0)), ConfigError, "count:"),
    "MpcEngine.plan rng a seed": (lambda: MpcEngine(_world(), SC).plan(
        [0.1, 0.1, 0.0], count=3, rng=7), TypeError, "rng:"),
    "MpcEngine.plan indices out of range": (lambda: MpcEngine(_world(), SC).plan(
        [0.1, 0.1, 0.0], np.array([10**6])), ValueError, "indices:"),
    "MpcEngine.plan indices strings": (lambda: MpcEngine(_world(), SC).plan(
        [0.1, 0.1, 0.0], ["a"]), TypeError, "indices:"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_bad_argument_is_named_before_any_work(case: str, tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    call, kind, start = CASES[case]
    monkeypatch.chdir(tmp_path)
    CALLS.clear()
    with pytest.raises(kind) as info:
        call()
    msg = str(info.value)
    assert msg.startswith(start), (case, msg)
    assert len(msg.splitlines()) == 1, msg
    assert not isinstance(info.value, AttributeError | KeyError | IndexError)
    assert CALLS == []  # no episode ran
    assert os.listdir(tmp_path) == []  # no store, no file


def test_every_public_function_has_cases() -> None:
    """Each function of ``emcsim.__all__`` is called by at least one case above."""
    functions = [n for n in emcsim.__all__ if callable(getattr(emcsim, n))
                 and not isinstance(getattr(emcsim, n), type)]
    classes_with_checks = ["Scenario", "MpcEngine"]
    text = " ".join(CASES)
    for name in functions + classes_with_checks:
        assert name in text, name
    assert len(CASES) >= 50


def test_good_arguments_still_run() -> None:
    """The checks refuse only what is wrong: lists and numpy seeds, tuples and lists of
    controllers are fine."""
    cells = run_paired(SC, [np.int64(3)], ["mpc"], progress=_count)
    assert len(cells) == 1 and len(cells[0].results["mpc"]) == 1
    assert isinstance(cells[0], PairedCell)
    assert "cell" in paired_table(cells)
    assert run_episode(SC, np.int64(0)).seed == 0
