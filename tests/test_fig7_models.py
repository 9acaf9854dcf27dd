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


def test_a_store_in_use_is_one_line_and_exit_2_in_every_script(tmp_path: Path, capsys) -> None:
    """The analysis scripts end like the command line: a store another sweep holds is one
    line naming it, exit 2, no traceback (seen: two reproduce_paper runs on one store)."""
    from analysis import calibrate_standin, reproduce_paper
    from emcsim.commands import script_main
    from emcsim.experiments.store import ResultStore

    store = tmp_path / "busy.db"
    sc = tmp_path / "s.toml"
    sc.write_text(SMALL)
    with ResultStore(store) as held:
        held.lock()
        for name, mod, args in (
                ("fig7_models", fig7_models, [str(sc), "--models", "mm1", "--replications",
                                              "2", "--workers", "0"]),
                ("calibrate_standin", calibrate_standin, ["--replications", "2"]),
                ("reproduce_paper", reproduce_paper, ["--figures", "5e", "--replications",
                                                      "2", "--workers", "0", "--out",
                                                      str(tmp_path / "f"), "-q"])):
            assert script_main(name, mod.main, [*args, "--store", str(store)]) == 2
            err = capsys.readouterr().err.strip().splitlines()
            assert err[-1].startswith(f"{name}: error: ") and "in use by another" in err[-1]
            assert "Traceback" not in "\n".join(err)


def test_every_analysis_script_ends_through_script_main() -> None:
    root = Path(__file__).resolve().parents[1] / "analysis"
    scripts = [p for p in sorted(root.glob("*.py")) if '__name__ == "__main__"' in p.read_text()]
    assert len(scripts) >= 8
    for p in scripts:
        tail = p.read_text().split('__name__ == "__main__"', 1)[1]
        assert f'script_main("{p.stem}", main)' in tail, p.name
