"""Overrides win (issue 11): ``--set`` on a swept key replaces that axis by the one value and
prints one note; ``map`` and ``animate`` take ``--set`` and ``--cell`` and say in their
titles which map, latency setting, N and cell they show."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import emcsim.plots.animate as animate_module
import emcsim.plots.mapview as mapview_module
from emcsim.cli import main
from emcsim.config import ConfigError, Scenario, SweepConfig, load_scenario
from emcsim.overrides import apply_overrides, pinned_note

ROOT = Path(__file__).resolve().parents[1]
CAPACITY = ROOT / "scenarios" / "compute_capacity.toml"
LATENCY = ROOT / "scenarios" / "latency.toml"


# -- apply_overrides -------------------------------------------------------------------------
def _sweep(*axes, mode: str = "product") -> Scenario:
    return Scenario(sweep=SweepConfig(axes=tuple(axes), mode=mode))


def test_a_swept_key_is_replaced_by_the_single_value() -> None:
    sc = _sweep(("world.map_id", (160, 878)), ("network.capacities", ((0,), (10,), (20,))))
    got, pinned = apply_overrides(sc, {"world.map_id": "42", "network.capacities": "[100]"})
    assert [o for o, _ in got.cells()] == [{"world.map_id": 42, "network.capacities": [100]}]
    assert got.world.map_id == 42 and got.network.capacities == (100,)
    assert [(p.field, p.axis, p.before) for p in pinned] == [
        ("world.map_id", "world.map_id", (160, 878)),
        ("network.capacities", "network.capacities", ((0,), (10,), (20,)))]
    assert pinned_note(pinned) == (
        "--set: world.map_id = 42 replaces the sweep axis world.map_id = [160, 878]; "
        "network.capacities = [100] replaces the sweep axis network.capacities = "
        "[[0], [10], [20]]")


def test_an_unswept_key_changes_the_base_and_keeps_the_axes() -> None:
    sc = _sweep(("network.latency", (1, 2)))
    got, pinned = apply_overrides(sc, {"mpc.max_ticks": 30})
    assert pinned == [] and pinned_note(pinned) is None
    assert [(o, c.mpc.max_ticks) for o, c in got.cells()] == [
        ({"network.latency": 1}, 30), ({"network.latency": 2}, 30)]


def test_one_field_of_a_joint_axis_is_replaced_inside_every_entry() -> None:
    sc = _sweep(("network.load_lambda,network.load_mu", ((10.0, 200.0), (50.0, 400.0),
                                                         (10.0, 400.0))))
    got, pinned = apply_overrides(sc, {"network.load_mu": 400.0})
    cells = [(c.network.load_lambda, c.network.load_mu) for _, c in got.cells()]
    assert cells == [(10.0, 400.0), (50.0, 400.0)]  # (10, 200) became (10, 400): merged
    assert [p.axis for p in pinned] == ["network.load_lambda,network.load_mu"]


def test_zip_rows_that_become_equal_are_merged() -> None:
    sc = _sweep(("world.map_id", (1, 2, 3)), ("network.latency", (1, 1, 2)), mode="zip")
    got, _ = apply_overrides(sc, {"world.map_id": 7})
    assert [(c.world.map_id, c.network.latency) for _, c in got.cells()] == [(7, 1), (7, 2)]


def test_a_bad_override_is_refused_naming_the_field() -> None:
    sc = _sweep(("network.latency", (1, 2)))
    with pytest.raises(ConfigError, match=r"network\.latency"):
        apply_overrides(sc, {"network.latency": 9})
    with pytest.raises(ConfigError, match="nosuch"):
        apply_overrides(sc, {"network.nosuch": 1})


# -- the issue's example ------------------------------------------------------------------------
def test_the_issue_example_runs_only_map_42_and_capacity_100(capsys) -> None:
    argv = ["run", str(CAPACITY), "--set", "world.map_id=42", "--set",
            "network.capacities=[100]", "--episodes", "2"]
    assert main([*argv, "--json"]) == 0
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert [c["cell"] for c in doc["cells"]] == [{"world.map_id": 42,
                                                   "network.capacities": [100]}]
    want = load_scenario(CAPACITY).cell({"world.map_id": 42, "network.capacities": [100]})
    for ctrl in ("mpc", "empc"):
        eps = doc["cells"][0]["episodes"][ctrl]
        assert [(e["map_id"], e["seed"]) for e in eps] == [(42, 0), (42, 1)]
        assert {e["scenario_hash"] for e in eps} == {want.content_hash}
    notes = [ln for ln in err.splitlines() if ln.startswith("emcsim: note:")]
    assert notes == [
        "emcsim: note: --set: world.map_id = 42 replaces the sweep axis world.map_id = "
        "[160, 878]; network.capacities = [100] replaces the sweep axis network.capacities "
        "= [[0], [10], [20], [40], [80], [100]]"]
    assert all(ln.startswith(("emcsim: note:", "run compute_capacity:"))
               for ln in err.splitlines()), err
    # the table: one row
    assert main(argv) == 0
    rows = capsys.readouterr().out.splitlines()
    assert len(rows) == 2 and rows[1].startswith("map 42, c = 100 ")


def test_a_sweep_with_a_pinned_axis_stores_one_cell(tmp_path: Path, capsys) -> None:
    toml = tmp_path / "s.toml"
    toml.write_text('name = "pin"\n[mpc]\nmax_ticks = 15\n[network]\nn_servers = 1\n'
                    'latency = 0\n[sweep]\nreplications = 1\n[sweep.axes]\n'
                    '"network.capacities" = [[10], [20], [40]]\n')
    assert main(["sweep", str(toml), "--store", str(tmp_path / "s.db"), "--workers", "0",
                 "--set", "network.capacities=[20]", "--json", "-q"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["cells"] == 1
    assert err.splitlines() == ["emcsim: note: --set: network.capacities = [20] replaces the "
                                "sweep axis network.capacities = [[10], [20], [40]]"]
    from emcsim import load_results

    df = load_results(tmp_path / "s.db")
    assert set(df["network.capacities"]) == {(20,)}


# -- map and animate: --cell, --set and the title -------------------------------------------------
@pytest.fixture
def drawn(monkeypatch) -> dict:
    """The map figure and the animation that the commands save."""
    got: dict = {}
    real_fig, real_anim = mapview_module.save_figure, animate_module.save_animation

    def save_figure(fig, path, *a, **k):
        got["figure"] = fig
        return real_fig(fig, path, *a, **k)

    def save_animation(anim, path, *a, **k):
        out = real_anim(anim, path, *a, **k)
        got["animation"] = anim._fig
        return out

    monkeypatch.setattr(mapview_module, "save_figure", save_figure)
    monkeypatch.setattr(animate_module, "save_animation", save_animation)
    return got


def _gids(fig) -> set[str]:
    ax = fig.axes[0]
    return {a.get_gid() for a in (*ax.collections, *ax.patches, *ax.lines) if a.get_gid()}


def test_map_draws_the_chosen_cell_and_says_which(tmp_path: Path, capsys, drawn) -> None:
    argv = ["map", "--scenario", str(LATENCY), "--set", "mpc.max_ticks=20", "-o",
            str(tmp_path / "m.png"), "--json"]
    assert main([*argv, "--cell", "1"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["overrides"] == {"world.map_id": 160, "network.latency": 2}
    title = drawn["figure"].axes[0].get_title()
    # delta2 is HARQ profile B with coverage 0.2 (paper, V-B2a); 20 servers
    # the cell's values are in the first line already: the second does not repeat them
    assert " ".join(title.split()) == ("map 160, δ2 (HARQ B, coverage 0.2), N = 20 servers "
                                       "sweep cell 1 of 8")
    assert "coverage" in _gids(drawn["figure"]) and "servers" in _gids(drawn["figure"])
    assert "note" not in err
    # --set on the swept latency: 2 cells left (the maps); cell 1 is map 878
    assert main([*argv, "--cell", "1", "--set", "network.latency=3", "--set",
                 "network.n_servers=4"]) == 0
    _, err = capsys.readouterr()
    title = drawn["figure"].axes[0].get_title()
    assert " ".join(title.split()) == ("map 878, δ3 (HARQ A, coverage 0.2), N = 4 servers "
                                       "sweep cell 1 of 2")
    assert [ln for ln in err.splitlines() if "note" in ln] == [
        "emcsim: note: --set: network.latency = 3 replaces the sweep axis network.latency = "
        "[1, 2, 3, 4]"]
    assert main([*argv, "--cell", "8"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("emcsim: error: --cell: 8 is out of range; allowed: 0 to 7 "
                           "(0: map 160, δ1; 1: map 160, δ2")


def test_map_without_a_scenario_refuses_cell(tmp_path: Path, capsys) -> None:
    assert main(["map", "160", "--cell", "1", "-o", str(tmp_path / "m.png")]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "--cell" in line and "--scenario" in line


def test_animate_draws_the_chosen_cell_and_says_which(tmp_path: Path, capsys,
                                                      drawn) -> None:
    assert main(["animate", str(LATENCY), "--cell", "4", "--set", "mpc.max_ticks=10",
                 "--set", "network.n_servers=3", "--every", "10", "-o",
                 str(tmp_path / "a.gif"), "-q"]) == 0
    assert (tmp_path / "a.gif").read_bytes()[:3] == b"GIF"
    text = " ".join(drawn["animation"].axes[0].get_title().split())
    assert text.startswith("map 878, δ1 (HARQ A, coverage 0.4), N = 3 servers sweep cell 4 "
                           "of 8, E-MPC, seed 0 tick 10/10"), text
