"""analysis/fig7_models.py on a small scenario: figures, ordering statistics, SLA answers."""

from __future__ import annotations

import json
from pathlib import Path

from analysis import fig7_models

SMALL = """
name = "small5"
seed = 0
[world]
map_id = 160
[mpc]
max_ticks = 60
[network]
request_model = "mm1"
capacities = [10]
latency = 1
[sweep]
replications = 3
[sweep.axes]
"network.n_servers" = [2, 4]
"network.load_lambda,network.load_mu" = [[10, 100], [50, 300], [20, 300]]
"""


def test_small_run_writes_figures_and_answers(tmp_path: Path, capsys) -> None:
    sc = tmp_path / "small.toml"
    sc.write_text(SMALL)
    rc = fig7_models.main([str(sc), "--models", "mm1,anytime", "--replications", "3",
                           "--store", str(tmp_path / "f.db"), "--out", str(tmp_path),
                           "--json", str(tmp_path / "r.json"), "--relative-cost", "5"])
    assert rc == 0
    assert "request_model = 'mm1'" in capsys.readouterr().out
    for m in ("mm1", "anytime"):
        assert (tmp_path / f"fig7_{m}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    res = json.loads((tmp_path / "r.json").read_text())
    mm1 = res["mm1"]
    assert mm1["n_servers"] == [2, 4]
    # loads by mean sojourn: (50, 300) 4 ms, (20, 300) 3.6 ms, (10, 100) 11.1 ms
    assert mm1["loads"] == [[20.0, 300.0], [50.0, 300.0], [10.0, 100.0]]
    assert [o["n_servers"] for o in mm1["ordering"]] == [2, 4]
    # every episode times out at 60 ticks: no valid cost, PoF 1 everywhere, no answer
    assert all(r["answer"] is None for r in mm1["sla"])
    assert len(mm1["pof_nonzero"]) == 6


def test_unknown_model_exits_2(tmp_path: Path, capsys) -> None:
    assert fig7_models.main(["--models", "mm3", "--store", str(tmp_path / "x.db")]) == 2
    assert "--models" in capsys.readouterr().err
    assert not (tmp_path / "x.db").exists()


def test_both_late_work_rules_side_by_side(tmp_path: Path, capsys) -> None:
    """``--late keep,drop`` runs each model under both rules, as sweeps of their own; at
    (10, 100) dropping late work gives more in-time replies than keeping it."""
    sc = tmp_path / "small.toml"
    sc.write_text(SMALL.replace("max_ticks = 60", "max_ticks = 120"))
    store = tmp_path / "f.db"
    rc = fig7_models.main([str(sc), "--models", "mm1", "--late", "keep,drop",
                           "--replications", "2", "--store", str(store), "--out", str(tmp_path),
                           "--json", str(tmp_path / "r.json")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "late_requests = 'keep'" in out and "late_requests = 'drop'" in out
    res = json.loads((tmp_path / "r.json").read_text())
    assert set(res) == {"mm1_keep", "mm1_drop"}
    for k in res:
        assert (tmp_path / f"fig7_{k}.png").exists()
    from emcsim import load_results, load_scenario

    replies = {}
    for rule in ("keep", "drop"):
        h = fig7_models.model_scenario(load_scenario(sc), "mm1", rule).content_hash
        df = load_results(store, h)
        heavy = df[(df["network.load_mu"] == 100) & (df["controller"] == "empc")]
        assert len(heavy) == 2 * 2  # N x replications
        replies[rule] = heavy["replies_in_time"].sum()
    assert replies["drop"] > 2 * replies["keep"]
    assert fig7_models.main([str(sc), "--late", "maybe", "--store", str(tmp_path / "y.db")]) \
        == 2
