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
