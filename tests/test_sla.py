"""The capacity planner: decisions, adaptive replications, the monotone frontier and the
answer's interval, map sets, K cars, thresholds refused before running, stores that resume,
analyse and plot, the figure and the report."""

from __future__ import annotations

import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
from collections import namedtuple
from pathlib import Path

import numpy as np
import pytest

from emcsim import load_results
from emcsim.cli import main
from emcsim.config import ConfigError, Scenario
from emcsim.experiments.stats import wilson
from emcsim.planning.search import (
    FEASIBLE,
    INFEASIBLE,
    TOLERANCE,
    UNDECIDED,
    Schedule,
    answer_of,
    judge,
    plan_capacity,
    required_replications,
)
from emcsim.plots.plan import answer_spans, frontier_levels, plan_heatmap

ROOT = Path(__file__).resolve().parents[1]
Ep = namedtuple("Ep", "valid cost_to_go")

# -- decisions --------------------------------------------------------------------------


def test_judge_decides_only_when_both_intervals_are_on_one_side() -> None:
    rng = np.random.default_rng(1)
    low = list(900 + 10 * rng.standard_normal(30))
    assert judge(low, 30, 0, 1000, 0.4, 0.95).decision == FEASIBLE
    assert judge(low, 30, 0, 1000, None, 0.95).decision == FEASIBLE
    high = [c + 200 for c in low]
    d = judge(high, 30, 0, 1000, 0.4, 0.95)
    assert d.decision == INFEASIBLE and "cost" in d.why
    near = [c + 100 for c in low]  # mean 1000: straddles
    assert judge(near, 30, 0, 1000, 0.4, 0.95).decision == UNDECIDED
    # cost fine but PoF decidedly too high: infeasible; PoF straddling: undecided
    assert judge(low[:10], 30, 20, 1000, 0.4, 0.95).decision == INFEASIBLE
    assert judge(low[:20], 30, 10, 1000, 0.4, 0.95).decision == UNDECIDED
    # fewer than two valid episodes or no cost limit: never feasible
    assert judge([900.0], 30, 29, 1000, None, 0.95).decision == UNDECIDED
    assert judge(low, 30, 0, math.nan, None, 0.95).decision == UNDECIDED


def test_schedule_points_and_indices() -> None:
    s = Schedule(10, 10, 45)
    assert s.points(1000) == [10, 20, 30, 40, 45] and s.points(25) == [10, 20, 25]
    assert s.index(30) == 2
    d = Schedule(10, 0)
    assert d.points(300) == [10, 20, 40, 80, 160, 300] and d.index(80) == 3
    assert d.points(10) == [10]
    for bad in ((1, 1, None), (5, -1, None), (10, 10, 5)):
        with pytest.raises(ConfigError):
            Schedule(*bad)


def test_required_replications_is_the_smallest_sufficient_size() -> None:
    s = Schedule(10, 10, 30)
    need = required_replications(0.05, s, 0.99)
    assert need is not None and need > 10
    for n, ok in ((need, True), (need - 1, False)):
        assert (wilson(0, n, 0.99).high <= 0.05) is ok
    assert required_replications(0.5, s, 0.95) is None


@pytest.mark.parametrize("decisions, estimates, within, expect", [
    ({0: INFEASIBLE, 1: FEASIBLE, 2: FEASIBLE}, {}, "fails", (20, 20, 20, "met", ())),
    ({0: FEASIBLE}, {}, "fails", (10, 10, 10, "met", ())),
    ({0: UNDECIDED, 1: FEASIBLE}, {}, "fails", (20, 10, 20, "met", ())),
    ({0: INFEASIBLE, 2: INFEASIBLE}, {}, "fails", (None, None, None, "none", ())),
    ({0: INFEASIBLE, 2: UNDECIDED}, {}, "fails", (None, 20, None, UNDECIDED, ())),
    ({0: FEASIBLE, 1: INFEASIBLE, 2: FEASIBLE}, {}, "fails", (30, 30, 30, "met", ((10, 20),))),
    # within tolerance: an interval, and N* moves down only when the user counts it
    ({0: INFEASIBLE, 1: TOLERANCE, 2: FEASIBLE}, {1: True}, "fails", (30, 20, 30, "met", ())),
    ({0: INFEASIBLE, 1: TOLERANCE, 2: FEASIBLE}, {1: True}, "meets", (20, 20, 30, "met", ())),
    ({0: INFEASIBLE, 1: TOLERANCE, 2: FEASIBLE}, {1: False}, "meets", (30, 20, 30, "met", ())),
    ({0: INFEASIBLE, 2: TOLERANCE}, {2: True}, "meets", (30, 20, None, "met", ())),
])
def test_answer_interval_status_and_contradictions(decisions, estimates, within,
                                                   expect) -> None:
    assert tuple(answer_of(decisions, [10, 20, 30], estimates, within)) == expect


# -- a synthetic cell function with a known monotone frontier ---------------------------
NS = [5, 10, 15, 20, 25, 30, 35, 40, 45]
LOADS = [(10, 100), (50, 300), (80, 400), (20, 200), (80, 100), (30, 300)]
TRUE = {(10, 100): 6, (50, 300): 3, (80, 400): 0, (20, 200): 8, (80, 100): None,
        (30, 300): 4}
#: the load whose true mean at its answer is exactly the limit (it meets, theta = 0)
EXACT = (30, 300)
LIMIT, SIGMA, GAP = 1000.0, 100.0, 60.0


def true_mean(load: tuple[float, float], n: int) -> float:
    """GAP below the limit from the true answer's index on, GAP above it before; 30 per
    candidate further away (monotone in N). At ``EXACT`` the answer's mean is the limit
    itself and its neighbours are 30 away."""
    a, i = TRUE[load], NS.index(n)
    a = len(NS) if a is None else a
    if load == EXACT:
        return LIMIT - 30.0 * (i - a)
    return LIMIT - GAP - 30.0 * (i - a) if i >= a else LIMIT + GAP + 30.0 * (a - 1 - i)


MAX_R = 4096


class Synthetic:
    """Episodes with normal costs around :func:`true_mean`: replication r shares half of
    its noise across cells (common random numbers), the rest per cell; never fails."""

    def __init__(self, trial: int) -> None:
        self.trial = trial
        self.shared = np.random.default_rng([trial]).standard_normal(MAX_R)
        self._own: dict[int, np.ndarray] = {}
        self._eps: dict[tuple[int, int], list] = {}

    def costs(self, load: tuple[float, float], n: int, reps: int) -> np.ndarray:
        cid = NS.index(n) * 16 + LOADS.index(load)
        if cid not in self._own:
            self._own[cid] = np.random.default_rng([self.trial, cid]).standard_normal(MAX_R)
        noise = (self.shared[:reps] + self._own[cid][:reps]) / 2**0.5
        return true_mean(load, n) + SIGMA * noise

    def __call__(self, requests):
        out = []
        for rq in requests:
            net = rq.scenario.network
            load = (net.load_lambda, net.load_mu)
            key = (NS.index(net.n_servers), LOADS.index(load))
            have = self._eps.setdefault(key, [])
            if len(have) < rq.replications:
                c = self.costs(load, net.n_servers, rq.replications)
                have.extend(Ep(True, float(v)) for v in c[len(have):])
            out.append(have[:rq.replications])
        return out


def _plan(trial: int, **kw):
    ev = Synthetic(trial)
    args = dict(replications=20, evaluate=ev) | kw
    res = plan_capacity(Scenario(), max_cost=LIMIT, max_pof=None, n_values=NS, loads=LOADS,
                        **args)
    return res, res.episodes


def _truth() -> dict:
    return {(float(a), float(b)): (None if i is None else NS[i]) for (a, b), i in TRUE.items()}


def _covers(ld, truth: int | None) -> bool:
    """The load's interval holds the fewest N meeting the SLA (``None``: none does)."""
    if truth is None:
        return ld.status == "none" or ld.answer_high is None
    if ld.status == "none" or ld.answer_low is None:
        return False
    return ld.answer_low <= truth and (ld.answer_high is None or truth <= ld.answer_high)


def test_the_answer_interval_holds_the_true_frontier_with_the_stated_confidence() -> None:
    """200 seeded trials, confidence 0.95, tolerance 1 % of the limit (10, a tenth of the
    episode spread), one load whose true mean at its answer is exactly the limit: each
    load's interval holds the true fewest N in at least 95 % of the trials (the union
    bound over its candidates and looks makes it more), every cell ends decided, and no
    cell runs past the bound its first stage fixed. Against the fixed design that decides
    the same cells (every cell of the grid at the most replications a cell used), the
    plan spends a small part."""
    truth = _truth()
    hits = {ld: 0 for ld in truth}
    spent, fixed = [], []
    for trial in range(200):
        res, episodes = _plan(trial)
        for ld in res.loads:
            key = (ld.load.lam, ld.load.mu)
            hits[key] += _covers(ld, truth[key])
            for c in ld.cells:
                assert c.decision != UNDECIDED, (trial, key, c.n_servers)
                assert c.verdict.bound is not None and c.replications <= c.verdict.bound
        spent.append(episodes)
        fixed.append(res.grid_size * max(c.replications for ld in res.loads
                                         for c in ld.cells))
    for key, h in hits.items():
        assert h / 200 >= 0.95, (key, h)
    assert np.mean(spent) < 0.5 * np.mean(fixed), (np.mean(spent), np.mean(fixed))


def test_the_exact_limit_ends_within_tolerance_and_widens_the_interval() -> None:
    res, _ = _plan(7)
    ld = next(x for x in res.loads if (x.load.lam, x.load.mu) == (30.0, 300.0))
    at = next(c for c in ld.cells if c.n_servers == NS[TRUE[EXACT]])
    assert at.decision == TOLERANCE and at.replications == at.verdict.bound
    assert at.verdict.margin.low <= 0 <= at.verdict.margin.high
    assert at.verdict.margin.half_width <= at.verdict.tolerance + 1e-9
    assert ld.answer_low <= NS[TRUE[EXACT]] <= ld.answer_high
    # counted as meeting (its estimate permitting), N* may move down, never below low
    met = plan_capacity(Scenario(), max_cost=LIMIT, max_pof=None, n_values=NS,
                        loads=[EXACT], replications=20, within_tolerance="meets",
                        evaluate=Synthetic(7))
    (m,) = met.loads
    assert m.answer_low <= m.answer <= ld.answer


def test_full_grid_strategy_evaluates_everything_and_agrees() -> None:
    res, _ = _plan(3, strategy="grid")
    assert res.evaluations == res.grid_size and res.monotone
    truth = _truth()
    for ld in res.loads:
        assert _covers(ld, truth[(ld.load.lam, ld.load.mu)])


def test_undecided_cells_at_the_cap_are_reported_with_their_intervals() -> None:
    """A cell exactly at the limit cannot be decided: it reaches the cap undecided, and
    its load's answer says so."""
    class AtLimit(Synthetic):
        def __call__(self, requests):
            return [[Ep(True, LIMIT + SIGMA * np.random.default_rng([r, 7]).standard_normal())
                     for r in range(rq.replications)] for rq in requests]

    res = plan_capacity(Scenario(), max_cost=LIMIT, max_pof=None, n_values=[5, 10],
                        loads=[(10, 100)], replications=5, max_replications=20,
                        evaluate=AtLimit(0))
    (ld,) = res.loads
    assert ld.status == UNDECIDED and ld.answer is None
    assert all(c.decision == UNDECIDED and c.replications == 20 for c in ld.cells)
    assert all(c.verdict.cost.low < LIMIT < c.verdict.cost.high for c in ld.cells)


# -- maps and cars ----------------------------------------------------------------------
class PerMap(Synthetic):
    """Map 2 needs two more candidates than map 1 (its answer index is shifted)."""

    def __call__(self, requests):
        out = []
        for rq in requests:
            sc = rq.scenario
            shift = 2 if sc.world.map_id == 2 else 0
            i = min(NS.index(sc.network.n_servers) - shift, len(NS) - 1)
            m = true_mean((50, 300), NS[max(i, 0)]) + (60.0 if i < 0 else 0.0)
            out.append([Ep(True, m + SIGMA * np.random.default_rng(
                [r, sc.world.map_id, i + 10]).standard_normal())
                for r in range(rq.replications)])
        return out


def test_worst_case_over_a_map_set_takes_the_hardest_map_with_evidence_per_map() -> None:
    res = plan_capacity(Scenario(), max_cost=LIMIT, max_pof=None, n_values=NS,
                        loads=[(50, 300)], maps=[1, 2], replications=10, max_replications=80,
                        evaluate=PerMap(0))
    (ld,) = res.loads
    assert ld.answer == NS[3 + 2] and ld.status == "met"
    cell = next(c for c in ld.cells if c.n_servers == ld.answer)
    assert [m.map_id for m in cell.maps] == [1, 2]
    assert all(m.verdict.decision == FEASIBLE for m in cell.maps)
    below = next(c for c in ld.cells if c.n_servers == NS[4])
    assert {m.map_id: m.verdict.decision for m in below.maps}[2] == INFEASIBLE
    pooled = plan_capacity(Scenario(), max_cost=LIMIT, max_pof=None, n_values=NS,
                           loads=[(50, 300)], maps=[1, 2], map_rule="pooled",
                           replications=10, max_replications=80, evaluate=PerMap(0))
    assert pooled.loads[0].answer <= ld.answer  # the pooled mean is never harder


def test_cars_are_a_load_axis() -> None:
    seen = []

    class Cars(Synthetic):
        def __call__(self, requests):
            out = []
            for rq in requests:
                k, n = rq.scenario.network.agents, rq.scenario.network.n_servers
                seen.append(k)
                # 4 cars need 20 servers, 16 cars 40
                m = 800.0 if n >= {4: 20, 16: 40}[k] else 1200.0
                out.append([Ep(True, m + np.random.default_rng([r, n, k]).standard_normal())
                            for r in range(rq.replications)])
            return out

    res = plan_capacity(Scenario(), max_cost=LIMIT, max_pof=None, n_values=[10, 20, 40],
                        agents=[16, 4], replications=5, evaluate=Cars(0))
    assert [(ld.load.agents, ld.answer) for ld in res.loads] == [(4, 20), (16, 40)]
    assert set(seen) == {4, 16}
    assert res.as_json()["loads"][0]["label"] == "K=4"


# -- the real thing, through the CLI and a store ----------------------------------------
TINY = """name = "multi_agent"
seed = 0
[mpc]
max_ticks = 700
[network]
request_model = "mm1"
capacities = [10, 40]
latency = 1
[sweep]
replications = 4
[sweep.axes]
"network.n_servers" = [1, 4, 16]
"network.load_lambda,network.load_mu" = [[10, 200], [50, 400]]
"""


def _argv(toml: Path, db: Path, *extra: str) -> list[str]:
    return ["plan", str(toml), "--relative-cost", "0.9", "--max-pof", "0.6",
            "--replications", "4", "--max-replications", "12", "--store", str(db),
            "--workers", "0", "--quiet", *extra]


def test_cli_plan_json_figure_report_store_and_plot(tmp_path: Path, capsys) -> None:
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY)
    db, png, md = tmp_path / "plan.db", tmp_path / "plan.png", tmp_path / "plan.md"
    assert main([*_argv(toml, db), "--json", "-o", str(png), "--report", str(md)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [ld["load"]["lambda"] for ld in doc["loads"]] == [50.0, 10.0]  # by sojourn
    for ld in doc["loads"]:
        assert ld["status"] in ("met", "none", "undecided")
        assert set(ld) >= {"load", "answer", "status", "cells"}
        for c in ld["cells"]:
            assert set(c) >= {"n_servers", "replications", "decision", "cost", "pof"}
            assert set(c["cost"]) >= {"estimate", "low", "high"}
            assert c["decision"] in (FEASIBLE, INFEASIBLE, TOLERANCE, UNDECIDED)
            assert 4 <= c["replications"] <= 12
            assert c["bound"] >= 4 and set(c["margin"]) >= {"estimate", "low", "high"}
        assert {"answer", "answer_low", "answer_high", "confidence"} <= set(ld)
        assert ld["confidence"] == 0.95
    # 3 candidates x 2 constraints share 5 %; half of a test's share at its bound
    alpha = 0.05 / (3 * 2)
    assert doc["replications"] == {
        "start": 4, "batch": "doubling", "max": 12,
        "final_look_confidence": pytest.approx(1 - alpha / 2),
        "first_look_confidence": pytest.approx(1 - alpha / 4),
        "alpha_per_test": pytest.approx(alpha)}
    # the store analyses like a sweep: one row per episode, N, the load and the map
    df = load_results(db)
    e = df[df["controller"] == "empc"]
    assert len(e) == doc["episodes"]["empc"]
    assert {"network.n_servers", "network.load_lambda", "network.load_mu",
            "world.map_id"} <= set(df.columns)
    for ld in doc["loads"]:
        for c in ld["cells"]:
            rows = e[(e["network.n_servers"] == c["n_servers"])
                     & (e["network.load_lambda"] == ld["load"]["lambda"])]
            assert len(rows) == c["replications"]
    text = md.read_text()
    assert "## Answers" in text and "plan.png" in text and "emcsim plan" in text
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # emcsim plot draws Fig. 7 from the plan store
    fig7 = tmp_path / "fig7.png"
    assert main(["plot", str(db), "--figure", "7", "-o", str(fig7)]) == 0
    assert fig7.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "figure 7" in capsys.readouterr().out
    # planning again reuses every stored episode
    n = len(df)
    assert main([*_argv(toml, db), "--json", "-o", str(png)]) == 0
    assert json.loads(capsys.readouterr().out)["loads"] == doc["loads"]
    assert len(load_results(db)) == n


def test_figure_frontier_is_the_printed_answer() -> None:
    res, _ = _plan(5)
    fig = plan_heatmap(res)
    axes = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    assert len(axes) == 2
    for ax in axes:
        (line,) = [ln for ln in ax.lines if ln.get_gid() == "frontier"]
        y = list(line.get_ydata()[:-1] + 0.5)
        assert y == frontier_levels(res)
        assert y == [len(NS) if ld.answer is None else NS.index(ld.answer)
                     for ld in res.loads]
        faces = [p for p in ax.patches if p.get_gid() == "cell-face"]
        assert len(faces) == res.evaluations  # one coloured cell per evaluated cell
        not_run = [p for p in ax.patches if p.get_gid() == "not-run"]
        assert len(not_run) == res.grid_size - res.evaluations > 0  # told apart
        answers = [p for p in ax.patches if p.get_gid() == "answer"]
        assert len(answers) == sum(ld.answer is not None for ld in res.loads)
        ticks = [t.get_text() for t in ax.get_xticklabels()]
        assert all(f"N* = {ld.answer}" in t if ld.answer is not None else
                   t.endswith(("none", "undecided")) for t, ld in zip(ticks, res.loads,
                                                                      strict=True))
        # the answer's interval: one bar per load with one, from low to high
        bars = [ln for ln in ax.lines if ln.get_gid() == "answer_interval"]
        spans = [s for s in answer_spans(res) if s is not None]
        assert len(bars) == len(spans) and spans
        for bar, (lo, hi) in zip(bars, spans, strict=True):
            y0, y1 = bar.get_ydata()
            assert y0 == pytest.approx(lo - 0.45)
            assert y1 == pytest.approx(min(hi, len(NS) - 1) + 0.45)
    assert any(ld.answer_low != ld.answer_high for ld in res.loads)  # one spans cells
    assert "cost limit map 160: 1000" in " ".join(fig._suptitle.get_text().split())


def test_killed_plan_resumes_with_identical_answers(tmp_path: Path, capsys) -> None:
    """A plan killed by SIGKILL (its own process) and run again on its store gives the
    answers of an uninterrupted plan (the reference and the resumption in this process)."""
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY)
    ref_db, db = tmp_path / "ref.db", tmp_path / "killed.db"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "emcsim"]
    assert main([*_argv(toml, ref_db), "--json", "-o", str(tmp_path / "a.png")]) == 0
    ref = capsys.readouterr().out
    proc = subprocess.Popen([*cmd, *_argv(toml, db), "--json", "-o", str(tmp_path / "b.png")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
        if db.exists():
            try:
                with sqlite3.connect(db) as c:
                    if c.execute("SELECT count(*) FROM episodes").fetchone()[0] >= 8:
                        break
            except sqlite3.Error:
                pass
    killed = proc.poll() is None
    if killed:
        proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert main([*_argv(toml, db), "--json", "-o", str(tmp_path / "c.png")]) == 0
    a, b = json.loads(ref), json.loads(capsys.readouterr().out)
    assert a["loads"] == b["loads"]
    assert killed, "the plan finished before it could be killed"


@pytest.mark.parametrize("extra, names", [
    (["--max-replications", "0"], ["--max-replications", "0"]),
    (["--max-replications", "-3"], ["--max-replications", "-3"]),
    (["--replications", "0"], ["replications", "0"]),
    (["--maps", ""], ["--maps"]),
    (["--maps", "1,x"], ["--maps", "1,x"]),
    (["--max-pof", "0.01"], ["--max-pof", "0.01", "--max-replications >="]),
    (["--set", "sweep.axes.nope=1"], []),
])
def test_bad_plans_exit_2_before_running(tmp_path: Path, capsys, extra, names) -> None:
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY)
    db = tmp_path / "p.db"
    argv = ["plan", str(toml), "--relative-cost", "0.9", "--store", str(db), "--quiet",
            "--replications", "4", "--max-replications", "12", *extra]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    for n in names:
        assert n in err, (n, err)
    assert not db.exists()


def test_unknown_load_axis_and_empty_maps_are_refused(tmp_path: Path, capsys) -> None:
    toml = tmp_path / "axis.toml"
    toml.write_text(TINY.replace('"network.n_servers" = [1, 4, 16]',
                                 '"network.n_servers" = [1, 4, 16]\n"network.latency" = [1, 2]'))
    assert main(["plan", str(toml), "--max-cost", "900", "--quiet"]) == 2
    assert "network.latency" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="maps"):
        plan_capacity(Scenario(), max_cost=1.0, max_pof=None, n_values=[1], maps=[])
    with pytest.raises(ConfigError, match="map_rule"):
        plan_capacity(Scenario(), max_cost=1.0, max_pof=None, n_values=[1], map_rule="best")


def test_the_howto_shows_the_refusal_the_cli_prints(capsys) -> None:
    """docs/howto-plan.md shows the message for an unreachable PoF limit: it is the CLI's."""
    import re

    text = (ROOT / "docs" / "howto-plan.md").read_text()
    block = re.search(r"```text\n(emcsim: error: --max-pof.*?)```", text, re.S).group(1)
    shown = " ".join(block.split())
    argv = ["plan", str(ROOT / "scenarios" / "multi_agent.toml"), "--relative-cost", "0.75",
            "--max-pof", "0.05", "--replications", "10", "--max-replications", "80",
            "--quiet"]
    assert main(argv) == 2
    assert capsys.readouterr().err.strip() == shown


def test_servers_and_agents_options_set_the_axes(tmp_path: Path, capsys) -> None:
    argv = ["plan", str(ROOT / "scenarios" / "standard_mpc.toml"), "--max-cost", "900",
            "--set", "network.agent_stagger_s=0.5", "--set", "network.request_model=mm1",
            "--max-replications", "4", "--replications", "2", "--servers", "2,6",
            "--agents", "2", "--set", "mpc.max_ticks=40", "--quiet", "--json",
            "-o", str(tmp_path / "f.png")]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["n_values"] == [2, 6]
    assert [ld["load"]["agents"] for ld in doc["loads"]] == [2]
    assert doc["loads"][0]["label"] == "K=2"
    assert main([*argv[:-2], "--servers", "a"]) == 2
    assert "--servers" in capsys.readouterr().err


def test_a_plan_on_a_district_names_the_district_not_a_map_id(tmp_path) -> None:
    """A district (``world.kind = "file"``) has no map id: the plan's header, figure
    title, report and JSON name its file and route (``map 160`` was the default id)."""
    from emcsim.planning.report import plan_report
    from emcsim.plots.plan import plan_heatmap

    src = Path(__file__).resolve().parents[1] / "scenarios" / "district_example.geojson"
    sc = Scenario().with_overrides({"world.kind": "file", "world.source": str(src),
                                    "world.route": "east"})
    res = plan_capacity(sc, max_cost=LIMIT, max_pof=None, n_values=NS[3:6], loads=LOADS[1:2],
                        replications=10, max_replications=20, evaluate=Synthetic(0))
    name = "district_example.geojson, route 'east'"
    assert res.where() == name and res.place(160) == name
    assert f"cost limit {name}: " in res.header() and "map 160" not in res.header()
    report = plan_report(res, figure=None, command="emcsim plan ...")
    assert f"**World** {name}." in report and "map 160" not in report
    assert res.as_json()["places"] == {"160": name}
    fig = plan_heatmap(res)
    assert name in fig._suptitle.get_text() and "map 160" not in fig._suptitle.get_text()
    seeded = plan_capacity(Scenario(), max_cost=LIMIT, max_pof=None, n_values=NS[3:6],
                           loads=LOADS[1:2], replications=10, max_replications=20,
                           evaluate=Synthetic(0))
    assert seeded.where() == "maps [160] (worst)" and "cost limit map 160: " in seeded.header()
