"""Tests of the SLA capacity planner: the galloping search against brute force, the
monotonicity check, relative thresholds, unsatisfiable loads, the heatmap and the CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from emcsim.cli import main
from emcsim.config import ConfigError, Scenario, UnstableQueueWarning, load_scenario
from emcsim.experiments.sla import (
    _gallop,
    plan_capacity,
    plan_heatmap,
    sojourn_ms,
    verify_monotonicity,
)
from emcsim.experiments.store import ResultStore
from emcsim.plots.mapview import save_figure
from emcsim.sim.result import EpisodeResult

ROOT = Path(__file__).resolve().parents[1]
MULTI = load_scenario(ROOT / "scenarios" / "multi_agent.toml")  # 9 N x 9 loads
REPS = 20


def _record(seed: int, controller: str, valid: bool, cost: float) -> EpisodeResult:
    return EpisodeResult(scenario_hash="stub", map_id=160, seed=seed, controller=controller,
                         valid=valid, reason="reached" if valid else "collision", ticks=700,
                         cost_to_go=cost, path_length=1.4, blind_spot_ticks=0,
                         min_clearance=0.02, samples_evaluated=7000, generator_version=1)


def stub(cell: Scenario, reps: int) -> list[EpisodeResult]:
    """Synthetic episodes: mean cost and failure probability fall with N and rise with the
    load's sojourn time; seed r draws the same noise in every cell (common random numbers),
    so the failures are nested in N. MPC: mean 1000, always valid."""
    n, net = cell.network.n_servers, cell.network
    w = min(sojourn_ms((net.load_lambda, net.load_mu)), 60.0)
    out = []
    for r in range(reps):
        seed = cell.seed + r
        eps, u, e_mpc = np.random.default_rng(seed).normal(size=3)
        p_fail = min(0.95, w / (4.0 * n))
        out.append(_record(seed, "empc", bool(stats.norm.cdf(u) >= p_fail),
                           400.0 + 1200.0 * w / n + 15.0 * eps))
        out.append(_record(seed, "mpc", True, 1000.0 + 20.0 * e_mpc))
    return out


class Counting:
    """A stub wrapper that counts the cells it is asked for."""

    def __init__(self, fn=stub) -> None:
        self.fn, self.calls = fn, []

    def __call__(self, cell: Scenario, reps: int) -> list[EpisodeResult]:
        self.calls.append((cell.network.n_servers, cell.network.load_lambda,
                           cell.network.load_mu))
        return self.fn(cell, reps)


def brute_force(evaluate, max_cost=None, max_pof=None, relative=None, conf=0.95):
    """Independent reference: every cell of the grid, the smallest N meeting the SLA."""
    z = stats.norm.ppf(0.5 + conf / 2)
    ns = sorted(dict(MULTI.sweep.axes)["network.n_servers"])
    out = {}
    for lam, mu in dict(MULTI.sweep.axes)["network.load_lambda,network.load_mu"]:
        out[(float(lam), float(mu))] = None
        for n in ns:
            cell = MULTI.cell({"network.n_servers": n, "network.load_lambda": lam,
                               "network.load_mu": mu})
            runs = evaluate(cell, REPS)
            e = [r for r in runs if r.controller == "empc"]
            c = np.array([r.cost_to_go for r in e if r.valid])
            upper = c.mean() + stats.t.ppf(0.5 + conf / 2, c.size - 1) * c.std(ddof=1) \
                / math.sqrt(c.size) if c.size >= 2 else math.inf
            limit = min(x for x in (max_cost, relative and relative * np.mean(
                [r.cost_to_go for r in runs if r.controller == "mpc" and r.valid]))
                if x is not None)
            k, m = sum(not r.valid for r in e), len(e)
            p = k / m
            wil = (p + z * z / (2 * m) + z * math.sqrt(p * (1 - p) / m + z * z / (4 * m * m))) \
                / (1 + z * z / m)
            if upper <= limit and (max_pof is None or max(p, min(1.0, wil)) <= max_pof):
                out[(float(lam), float(mu))] = n
                break
    return out


@pytest.mark.parametrize("k", range(1, 13))
def test_gallop_finds_first_feasible_in_few_probes(k: int) -> None:
    for first in range(k + 1):  # first == k: nothing feasible
        search, probes = _gallop(k), []
        try:
            ask = next(search)
            while True:
                probes += ask
                ask = search.send([i >= first for i in ask])
        except StopIteration as stop:
            assert stop.value == (first if first < k else None)
        assert len(probes) == len(set(probes)) <= 2 * math.ceil(math.log2(k)) + 1 if k > 1 \
            else probes == [0]


def test_gallop_matches_brute_force_with_fewer_evaluations() -> None:
    ev = Counting()
    plan = plan_capacity(MULTI, max_cost=600.0, max_pof=0.4, replications=REPS, evaluate=ev)
    truth = brute_force(stub, max_cost=600.0, max_pof=0.4)
    assert {r.load: r.chosen for r in plan.rows} == truth
    assert any(v is not None for v in truth.values()) and len(set(truth.values())) > 2
    assert plan.grid_size == 81 and plan.evaluations == len(ev.calls) < 81
    assert max(r.evaluations for r in plan.rows) <= 6  # 0, 1, 3, 7, then two bisections
    assert len(set(ev.calls)) == len(ev.calls)  # no cell evaluated twice
    grid = verify_monotonicity(MULTI, max_cost=600.0, max_pof=0.4, replications=REPS,
                               evaluate=stub)
    assert grid.monotone and grid.violations == () and grid.evaluations == 81
    assert [r.chosen for r in grid.rows] == [r.chosen for r in plan.rows]
    # rows sorted by M/M/1 sojourn, the unstable load (80, 100) last
    soj = [r.sojourn_ms for r in plan.rows]
    assert soj == sorted(soj) and plan.rows[-1].load == (80.0, 100.0)
    for r in plan.rows:  # the evidence says why: every probe below the choice fails
        assert r.evaluations == len(r.evidence) and r.grid_size == 9
        for e in r.evidence:
            assert e.cost.n <= e.pof.n == REPS and e.pof.low <= e.pof.estimate <= e.pof.high
            assert e.feasible == (r.chosen is not None and e.n_servers >= r.chosen)
            assert e.feasible or e.why
    assert "chosen N" in plan.table() and plan.as_json()["rows"][0]["evidence"]


def test_unsatisfiable_loads_say_so() -> None:
    plan = plan_capacity(MULTI, max_cost=480.0, max_pof=0.1, replications=REPS, evaluate=stub)
    truth = brute_force(stub, max_cost=480.0, max_pof=0.1)
    assert {r.load: r.chosen for r in plan.rows} == truth
    assert truth[(80.0, 100.0)] is None and plan.rows[-1].chosen is None
    assert "none: not satisfiable with N <= 45" in plan.table()
    with pytest.warns(UnstableQueueWarning):
        unstable = plan_capacity(MULTI, max_cost=480.0, max_pof=0.1, replications=REPS,
                                 loads=[(200, 100), (10, 100), (50, 300)], evaluate=stub)
    assert [r.load for r in unstable.rows] == [(50.0, 300.0), (10.0, 100.0), (200.0, 100.0)]
    assert math.isinf(unstable.rows[-1].sojourn_ms) and unstable.rows[-1].chosen is None


def test_verify_monotonicity_detects_a_planted_violation() -> None:
    def planted(cell: Scenario, reps: int) -> list[EpisodeResult]:
        runs = stub(cell, reps)
        net = cell.network
        if (net.n_servers, net.load_lambda, net.load_mu) == (30, 50, 300):
            runs = [_record(r.seed, r.controller, False, r.cost_to_go) for r in runs]
        return runs

    clean = verify_monotonicity(MULTI, max_cost=600.0, max_pof=0.4, replications=REPS,
                                evaluate=stub)
    first = next(r.chosen for r in clean.rows if r.load == (50.0, 300.0))
    assert first is not None and first < 30
    bad = verify_monotonicity(MULTI, max_cost=600.0, max_pof=0.4, replications=REPS,
                              evaluate=planted)
    assert not bad.monotone and bad.violations == (((50.0, 300.0), first, 30),)
    assert "NOT monotone" in bad.table() and "N=30" in bad.table()


def test_relative_threshold() -> None:
    plan = plan_capacity(MULTI, max_cost=None, max_pof=0.4, relative_cost=0.6,
                         replications=REPS, evaluate=stub)
    truth = brute_force(stub, max_pof=0.4, relative=0.6)
    assert {r.load: r.chosen for r in plan.rows} == truth
    mpc = np.mean([r.cost_to_go for r in stub(MULTI, REPS) if r.controller == "mpc"])
    for e in plan.rows[0].evidence:
        assert e.threshold == pytest.approx(0.6 * mpc) and e.mpc_cost.n == REPS
    both = plan_capacity(MULTI, max_cost=550.0, max_pof=None, relative_cost=0.6,
                         replications=REPS, evaluate=stub)
    assert all(e.threshold == pytest.approx(min(550.0, 0.6 * mpc))
               for r in both.rows for e in r.evidence)
    with pytest.raises(ValueError, match="MPC episodes"):
        plan_capacity(MULTI, max_cost=None, max_pof=0.4, relative_cost=0.6, replications=2,
                      evaluate=lambda c, n: [r for r in stub(c, n) if r.controller == "empc"])


@pytest.mark.parametrize("kwargs", [
    {"max_cost": -1.0, "max_pof": 0.4}, {"max_cost": 500.0, "max_pof": 1.5},
    {"max_cost": None, "max_pof": 0.4}, {"max_cost": math.nan, "max_pof": 0.4},
    {"max_cost": None, "max_pof": 0.4, "relative_cost": -0.5},
    {"max_cost": 500.0, "max_pof": 0.4, "confidence": 1.0},
    {"max_cost": 500.0, "max_pof": 0.4, "strategy": "linear"},
    {"max_cost": 500.0, "max_pof": 0.4, "n_values": []},
    {"max_cost": 500.0, "max_pof": 0.4, "replications": 0},
])
def test_bad_input_raises_config_error(kwargs: dict) -> None:
    calls = Counting()
    with pytest.raises(ConfigError):
        plan_capacity(MULTI, evaluate=calls, **kwargs)
    assert calls.calls == []


def test_other_sweep_axes_are_refused() -> None:
    sc = load_scenario(ROOT / "scenarios" / "latency.toml")
    with pytest.raises(ConfigError, match="cannot be planned over"):
        plan_capacity(sc, max_cost=500.0, max_pof=0.4, n_values=[1, 2], evaluate=stub)


def test_heatmap_renders_with_frontier(tmp_path: Path) -> None:
    for res in (plan_capacity(MULTI, max_cost=480.0, max_pof=0.1, replications=REPS,
                              evaluate=stub),
                verify_monotonicity(MULTI, max_cost=600.0, max_pof=0.4, replications=REPS,
                                    evaluate=stub)):
        fig = plan_heatmap(res)
        axes = [ax for ax in fig.axes if ax.images]
        assert len(axes) == 2
        ns = list(res.n_values)
        for ax in axes:
            (line,) = [ln for ln in ax.lines if ln.get_gid() == "frontier"]
            y = line.get_ydata()[:-1] + 0.5
            assert list(y) == [len(ns) if r.chosen is None else ns.index(r.chosen)
                               for r in res.rows]
        out = save_figure(fig, tmp_path / "frontier.png")
        assert out.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")


def test_cli_plan_end_to_end_with_store(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                        ) -> None:
    toml = tmp_path / "tiny.toml"
    toml.write_text('name = "plan-tiny"\nseed = 0\n[mpc]\nmax_ticks = 40\n[network]\n'
                    'capacities = [10, 40]\nlatency = 1\n[sweep]\nreplications = 2\n'
                    '[sweep.axes]\n"network.n_servers" = [1, 4]\n'
                    '"network.load_lambda,network.load_mu" = [[10, 200]]\n')
    db, png = tmp_path / "plan.db", tmp_path / "frontier.png"
    argv = ["plan", str(toml), "--max-cost", "5000", "--max-pof", "0.5", "--store", str(db),
            "--workers", "0", "--replications", "2", "-o", str(png), "--quiet"]
    assert main([*argv, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)["plan"]
    (row,) = doc["rows"]
    assert row["load"] == [10.0, 200.0] and row["grid_size"] == 2
    assert [e["pof"]["n"] for e in row["evidence"]] == [2] * row["evaluations"]
    assert png.read_bytes().startswith(b"\x89PNG")
    with ResultStore(db, create=False) as st:
        stored = st.count()
    assert stored == 2 * row["evaluations"]
    assert main([*argv, "--full-grid"]) == 0  # reuses the store: nothing new for stored cells
    out = capsys.readouterr().out
    assert "chosen N" in out and "monotone" in out
    with ResultStore(db, create=False) as st:
        assert st.count() == 4
    assert main(["plan", str(toml), "--max-cost", "1", "--max-pof", "2", "--quiet"]) == 2
    assert main(["plan", str(toml), "--max-pof", "0.2", "--quiet"]) == 2
    assert "max_cost" in capsys.readouterr().err
