"""SLAs a planner can meet (issue 19 item 4) and a budget before running (issue 20): the
relative-gain form and why it does not depend on the route's length, a PoF-only SLA, SLAs
on fleet metrics (with records from before the fleet fields), the achievability refusal,
``--max-episodes``, and ``--dry-run`` on ``plan`` and ``sweep``."""

from __future__ import annotations

import json
from collections import namedtuple
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from emcsim import Scenario
from emcsim.cli import main
from emcsim.config import ConfigError
from emcsim.planning.metrics import episode_cost, episode_failures
from emcsim.planning.search import (
    INFEASIBLE,
    Unachievable,
    plan_capacity,
    prepare_plan,
)

Ep = namedtuple("Ep", "valid cost_to_go")
NS = [5, 10, 20, 40]
ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class FleetEp:
    """A record with the fleet fields of docs/results-columns.md."""

    valid: bool
    cost_to_go: float
    fleet_cars: int
    fleet_failed: int
    fleet_pof: float
    fleet_cost_mean: float
    fleet_cost_p95: float
    fleet_cost_worst: float


class Three:
    """Standard MPC ``floor + 1400``, the rich reference ``floor + 900`` and E-MPC
    ``floor + 1400 - gain(N) x 500`` on each seed (noise shared by the seed), where
    ``gain(N)`` is 0.2, 0.4, 0.6, 0.8 over ``NS``: E-MPC closes that share of the gap.
    ``floor`` is what every controller pays on a longer route."""

    def __init__(self, floor: float = 0.0, seed: int = 0) -> None:
        self.floor = floor
        self.z = np.random.default_rng(seed).standard_normal(8192)

    def __call__(self, requests):
        out = []
        for rq in requests:
            sc, n = rq.scenario, rq.replications
            noise = 60 * self.z[:n]
            if rq.controller == "mpc":
                base = 900.0 if sc.mpc.c >= 1000 else 1400.0
            else:
                base = 1400.0 - (0.2 * (NS.index(sc.network.n_servers) + 1)) * 500
            out.append([Ep(True, self.floor + base + v) for v in noise])
        return out


def _gain_plan(floor: float, **kw):
    return plan_capacity(Scenario(), max_cost=None, max_pof=None, n_values=NS,
                         loads=[(10, 100)], replications=10, evaluate=Three(floor), **kw)


def test_relative_gain_finds_the_fewest_n_closing_the_gap() -> None:
    res = _gain_plan(0.0, relative_gain=0.5)
    (ld,) = res.loads
    assert ld.answer == 20 and ld.status == "met"  # gains 0.2, 0.4 < 0.5 <= 0.6
    assert {c.n_servers: c.decision for c in ld.cells}[10] == INFEASIBLE
    assert res.rich_episodes > 0 and res.rich_reference[160].estimate == pytest.approx(
        900.0, abs=40)
    assert res.limits()[160] == pytest.approx(0.5 * 1400 + 0.5 * 900, abs=40)


def test_relative_gain_does_not_depend_on_the_route_length_but_relative_cost_does() -> None:
    """A route 10 times longer adds the same floor to every controller's cost: the gain's
    contrast ``E - (1 - G) M - G Ref`` loses it exactly, so every decision is the same;
    ``E <= r M`` turns into an SLA no N can meet (the achievability refusal)."""
    short, long = _gain_plan(0.0, relative_gain=0.5), _gain_plan(14000.0, relative_gain=0.5)
    assert [(c.n_servers, c.decision, c.replications) for c in short.loads[0].cells] == \
        [(c.n_servers, c.decision, c.replications) for c in long.loads[0].cells]
    assert short.loads[0].answer == long.loads[0].answer == 20
    assert _gain_plan(0.0, relative_cost=0.75).loads[0].answer == 40  # 1000 <= 1050
    with pytest.raises(Unachievable, match=r"best achievable: 0\.9[0-9]{2} x MPC at N = 40"):
        _gain_plan(14000.0, relative_cost=0.75)


def test_a_pof_only_sla_needs_no_cost_limit() -> None:
    class Fails:
        def __call__(self, requests):  # PoF 0.5 at N = 5, 0.05 above
            out = []
            for rq in requests:
                p = 0.5 if rq.scenario.network.n_servers == 5 else 0.05
                u = np.random.default_rng(rq.scenario.network.n_servers).random(
                    rq.replications)
                out.append([Ep(bool(x >= p), 1000.0) for x in u])
            return out

    res = plan_capacity(Scenario(), max_cost=None, max_pof=0.3, n_values=NS,
                        loads=[(10, 100)], replications=20, evaluate=Fails())
    (ld,) = res.loads
    assert ld.answer == 10 and ld.answer_low == 10
    assert all(c.verdict.margin is None for c in ld.cells)
    assert "cost" not in res.sla.describe().split(";")[0]


# -- fleet metrics ------------------------------------------------------------------------------
def test_fleet_metrics_read_the_fleet_fields_and_fall_back_to_car_0() -> None:
    rec = FleetEp(True, 700.0, 8, 2, 0.25, 900.0, 1100.0, 1300.0)
    assert [episode_cost(rec, m) for m in ("mean", "p95", "worst", "car0")] == \
        [900.0, 1100.0, 1300.0, 700.0]
    assert episode_failures(rec, "mean") == (2, 8) and episode_failures(rec, "car0") == (0, 1)
    old = Ep(False, 650.0)  # a record from before the fleet fields: one car
    assert np.isnan(episode_cost(old, "mean")) and episode_failures(old, "p95") == (1, 1)
    assert episode_cost({"valid": True, "cost_to_go": 5.0}, "worst") == 5.0


class Fleet:
    """Car 0 at 800 whatever N; the fleet's mean car at 1200 at N = 5, 10 and 900 from 20;
    8 cars, one failing in every fourth episode (a PoF of 1/32 over car-trips)."""

    def __call__(self, requests):
        out = []
        for rq in requests:
            n = rq.scenario.network.n_servers
            z = np.random.default_rng(n).standard_normal(rq.replications)
            mean = 1200.0 if n < 20 else 900.0
            out.append([FleetEp(True, 800 + 30 * v, 8, int(r % 4 == 0), (r % 4 == 0) / 8,
                                mean + 30 * v, mean + 80 + 30 * v, mean + 150 + 30 * v)
                        for r, v in enumerate(z)])
        return out


def test_an_sla_on_fleet_metrics_judges_the_fleet_not_car_0() -> None:
    kw = dict(max_cost=1000.0, max_pof=0.2, n_values=NS, agents=[8], replications=10,
              evaluate=Fleet())
    mean = plan_capacity(Scenario(), **kw)
    assert mean.sla.fleet_metric == "mean"  # the default: more than one car drives
    assert mean.loads[0].answer == 20
    car0 = plan_capacity(Scenario(), fleet_metric="car0", **kw)
    assert car0.loads[0].answer == 5  # car 0 alone under-provisions
    with pytest.raises(Unachievable, match=r"best achievable: cost 10[0-9]{2}\.[0-9] at N = 40"):
        plan_capacity(Scenario(), fleet_metric="worst", **kw)  # the worst car: 1050
    pof = mean.loads[0].cells[-1].verdict.pof
    assert pof.estimate == pytest.approx(1 / 32, abs=0.01)  # over car-trips
    assert mean.loads[0].cells[-1].verdict.design_effect >= 1.0


# -- refusals before and after the first stage -------------------------------------------------
def test_max_episodes_refuses_a_worst_case_beyond_it_and_derives_a_cap() -> None:
    kw = dict(max_cost=1000.0, max_pof=None, n_values=NS, loads=[(10, 100), (50, 300)],
              replications=10)
    with pytest.raises(ConfigError, match="max_episodes: 500 is below the plan's worst case, "
                                          "640 episodes"):
        prepare_plan(Scenario(), max_replications=80, max_episodes=500, **kw)
    spec = prepare_plan(Scenario(), max_episodes=500, **kw)
    assert spec.schedule.cap == 500 // 8 and spec.worst_case <= 500
    with pytest.raises(ConfigError, match="max_episodes: 50 is below the plan's first"):
        prepare_plan(Scenario(), max_episodes=50, **kw)


def test_the_achievability_refusal_gives_the_best_value_reached() -> None:
    class Close:
        """E-MPC at 0.991 of MPC at every N (the limit 0.75 x MPC is out of reach)."""

        def __call__(self, requests):
            z = np.random.default_rng(0).standard_normal(4096)
            return [[Ep(True, (1400.0 if rq.controller == "mpc" else 0.991 * 1400.0)
                        + 20 * v) for v in z[:rq.replications]] for rq in requests]

    with pytest.raises(Unachievable) as err:
        plan_capacity(Scenario(), max_cost=None, max_pof=None, relative_cost=0.75,
                      n_values=[6, 12, 36], loads=[(10, 100), (50, 300)], replications=10,
                      evaluate=Close())
    msg = str(err.value)
    assert "best achievable: 0.99" in msg and "x MPC at N = 36" in msg
    assert len(msg.splitlines()) == 1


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


def test_cli_refusals_exit_2_with_one_line(tmp_path: Path, capsys) -> None:
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY)
    db = tmp_path / "p.db"
    base = ["plan", str(toml), "--store", str(db), "--quiet", "--replications", "4"]
    for extra, needle in (
            (["--relative-cost", "0.9", "--max-replications", "12", "--max-episodes", "10"],
             "--max-episodes: 10 is below the plan's worst case"),
            (["--relative-cost", "0.9", "--tolerance", "x"], "--tolerance: 'x'"),
            (["--relative-gain", "1.5"], "--relative-gain: 1.5"),
            (["--max-pof", "0.4", "--fleet-metric", "best"], "--fleet-metric")):
        assert main(base + extra) == 2
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
        assert not db.exists()
    # an SLA no N can meet: the largest N and the reference run, then exit 2
    assert main(base + ["--relative-cost", "0.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "best achievable: 0." in err and "x MPC at N = 16" \
        in err


# -- the dry run ---------------------------------------------------------------------------------
def test_plan_and_sweep_dry_runs_store_nothing(tmp_path: Path, capsys) -> None:
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY)
    db = tmp_path / "p.db"
    assert main(["plan", str(toml), "--relative-cost", "0.9", "--store", str(db),
                 "--replications", "4", "--max-replications", "12", "--dry-run",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    # 2 loads x 3 N x 12, and standard MPC on 4 x 12 seeds
    assert doc["cells"] == 6 and doc["worst_case_episodes"] == 6 * 12 + 4 * 12
    assert doc["smallest_episodes"] == 2 * 4 + 4 * 4
    assert set(doc["worlds"][0]["episode_s"]) == {"empc", "mpc"}
    assert not db.exists()
    assert main(["plan", str(toml), "--relative-cost", "0.9", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "no worst case before the first stages" in out and "nothing stored" in out
    assert main(["sweep", str(toml), "--store", str(db), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "6 cells, 48 episodes: 0 already stored" in out and "1 distinct world" in out
    assert not db.exists()


def test_the_dry_run_prices_the_episodes_a_full_grid_plan_runs(tmp_path: Path,
                                                              capsys) -> None:
    """A plan whose worst case is what it runs (the full grid, every cell to the cap): the
    dry run counts the episodes the plan then runs, controller by controller, and its
    worst case is those counts times its measured seconds an episode, on one process,
    plus its worlds' (no wall clock is compared: the estimate's inputs are)."""
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY)
    argv = ["plan", str(toml), "--max-cost", "5000", "--replications", "12",
            "--max-replications", "12", "--full-grid", "--quiet", "--workers", "0",
            "-o", str(tmp_path / "f.png")]
    assert main([*argv, "--dry-run", "--json"]) == 0
    dry = json.loads(capsys.readouterr().out)
    assert main([*argv, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    ran = {c: n for c, n in doc["episodes"].items() if n}
    assert ran == {"empc": 6 * 12}
    assert dry["worst_case_episodes"] == sum(ran.values()) and dry["cap"] == 12
    (world,) = dry["worlds"]
    priced = sum(n * world["episode_s"][c] for c, n in ran.items()) + world["world_s"]
    assert dry["worst_case_s"] == pytest.approx(priced, rel=1e-12)
    assert all(t > 0 for t in world["episode_s"].values())


def test_no_valid_reference_is_refused_without_a_cap_and_undecided_with_one() -> None:
    def ev(requests):  # standard MPC never reaches; E-MPC does
        return [[Ep(rq.controller != "mpc", 900.0 + r) for r in range(rq.replications)]
                for rq in requests]

    kw = dict(max_cost=None, max_pof=None, relative_cost=0.75, n_values=[5, 10],
              loads=[(10, 100)], replications=4, evaluate=ev)
    with pytest.raises(ConfigError, match="no valid reference episode among the first 16"):
        plan_capacity(Scenario(), **kw)
    res = plan_capacity(Scenario(), max_replications=8, **kw)
    assert {c.decision for c in res.loads[0].cells} == {"undecided"}
    assert res.loads[0].status == "undecided"
