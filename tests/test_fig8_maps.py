"""Tests of Fig. 8's map rule (emcsim.plots.paper.fig8_map_ids) and where it is stated.

The rule is checked twice: on a stub runner with a known validity table (exact ids, skip
reasons, the seeds each map is screened on), and on real standard-MPC episodes with a
short ``mpc.max_ticks``, re-deriving every chosen and skipped id independently.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis import reproduce_paper
from emcsim.config import Scenario
from emcsim.plots.paper import (
    SKIP_UNSOLVABLE,
    MapSelection,
    build_figure,
    fig8_map_ids,
    fig8_random_maps,
    mpc_never_valid,
    random_maps_scenario,
    screen_map_id,
    select_map_ids,
    solvable_map_ids,
)
from emcsim.sim.episode import mpc_equivalence_key, run_episode
from emcsim.world.maps import generate_map


def _solvable(sc: Scenario, i: int) -> bool:
    clearance = max(sc.vehicle.radius, sc.reference.inflation)
    return generate_map(sc.with_overrides({"world.map_id": i}).world,
                        clearance=clearance).solvable


def test_rule_on_a_validity_table() -> None:
    base = Scenario().with_overrides({"seed": 5})
    solvable = solvable_map_ids(8, base)
    valid = {(solvable[0], 7), (solvable[2], 5), (solvable[2], 6), (solvable[5], 6),
             (solvable[6], 8), (solvable[7], 5)}  # seed 8 is replication 3: out of range
    calls: list[tuple[int, int, str]] = []

    def mpc_valid(sc: Scenario, seed: int) -> bool:
        calls.append((sc.world.map_id, seed, mpc_equivalence_key(sc)))
        return (sc.world.map_id, seed) in valid

    sel = fig8_map_ids(3, base, replications=3, mpc_valid=mpc_valid)
    want = [solvable[0], solvable[2], solvable[5]]
    assert sel.ids == tuple(want) and sel.replications == 3 and sel.seed == 5
    never = mpc_never_valid(3)
    assert never == "MPC never valid in 3 replications"
    unsolvable = [i for i in range(want[-1]) if i not in solvable]
    assert unsolvable, "the default world has unsolvable ids below the sixth solvable one"
    assert sel.skipped == tuple(sorted(
        [(i, SKIP_UNSOLVABLE) for i in unsolvable]
        + [(solvable[k], never) for k in (1, 3, 4)]))
    assert sel.counts() == {SKIP_UNSOLVABLE: len(unsolvable), never: 3}
    # screened on seeds 5, 6, 7 (seed + r), stopping at the first valid episode
    seeds: dict[int, list[int]] = {}
    for m, s, _ in calls:
        seeds.setdefault(m, []).append(s)
    assert seeds == {solvable[0]: [5, 6, 7], solvable[1]: [5, 6, 7], solvable[2]: [5],
                     solvable[3]: [5, 6, 7], solvable[4]: [5, 6, 7], solvable[5]: [5, 6]}
    # the screened MPC episodes are those of the Fig. 8 sweep's cells (any option)
    cells = random_maps_scenario(list(sel.ids), base).cells()
    keys = {(c.world.map_id, mpc_equivalence_key(c)) for _, c in cells}
    assert {(m, k) for m, _, k in calls if m in sel.ids} == keys
    assert len(keys) == len(sel.ids)
    # stops at the first n; start; too few qualifying ids
    assert fig8_map_ids(1, base, 3, mpc_valid=mpc_valid).ids == (solvable[0],)
    assert fig8_map_ids(2, base, 3, start=solvable[0] + 1, mpc_valid=mpc_valid).ids == \
        (solvable[2], solvable[5])
    assert fig8_map_ids(2, base, 4, start=solvable[5] + 1, mpc_valid=mpc_valid).ids == \
        (solvable[6], solvable[7])  # with R = 4, seed 8 counts
    with pytest.raises(ValueError, match="fewer than 4 maps qualify"):
        fig8_map_ids(4, base, 3, mpc_valid=mpc_valid, max_ids=solvable[6] + 1)
    with pytest.raises(ValueError, match="replications"):
        fig8_map_ids(3, base, 0, mpc_valid=mpc_valid)


def test_rule_on_real_mpc_episodes() -> None:
    # 700 ticks: long maps time out, and with 2 replications MPC fails on some maps
    base = Scenario().with_overrides({"mpc.max_ticks": 700})
    reps = 2
    sel = fig8_map_ids(4, base, reps)
    assert list(sel.ids) == sorted(sel.ids) and len(sel.ids) == 4
    assert sel.ids[0] >= 0
    never = mpc_never_valid(reps)
    reasons = dict(sel.skipped)
    assert set(reasons.values()) == {SKIP_UNSOLVABLE, never}, \
        "the case should skip ids for both reasons; retune max_ticks"
    # chosen + skipped cover 0 .. last chosen id exactly: the ids are the first qualifying
    assert sorted([*sel.ids, *reasons]) == list(range(sel.ids[-1] + 1))
    for i in range(sel.ids[-1] + 1):
        cell = base.with_overrides({"world.map_id": i})
        if not _solvable(base, i):
            assert reasons[i] == SKIP_UNSOLVABLE
            continue
        results = [run_episode(cell, base.seed + r, controller="mpc") for r in range(reps)]
        ok = [r.valid and r.reason == "reached" for r in results]
        assert (i in sel.ids) == any(ok), (i, [r.reason for r in results])
        if i not in sel.ids:
            assert reasons[i] == never


@pytest.mark.timeout(240)
def test_screening_on_workers_chooses_what_the_sequential_rule_chooses() -> None:
    # the case of the test above (both skip reasons occur), its ids screened on two
    # workers and taken in id order
    base = Scenario().with_overrides({"mpc.max_ticks": 700})
    sel = fig8_map_ids(4, base, 2)
    assert reproduce_paper.fig8_selection(4, base, 2, workers=2) == sel
    assert reproduce_paper.fig8_selection(4, base, 2, workers=0) == sel
    assert len(set(dict(sel.skipped).values())) == 2


def test_select_map_ids_takes_screenings_in_id_order() -> None:
    never = mpc_never_valid(3)
    reasons = [SKIP_UNSOLVABLE, None, never, None, None, "unused"]
    sel = select_map_ids(2, iter(reasons), Scenario(), 3, start=10)
    assert sel.ids == (11, 13) and sel.skipped == ((10, SKIP_UNSOLVABLE), (12, never))
    with pytest.raises(ValueError, match=r"^fewer than 4 maps qualify among ids 10\.\.14 "
                                         r"\(3 did"):
        select_map_ids(4, iter(reasons[:5]), Scenario(), 3, start=10)
    with pytest.raises(ValueError, match=r"among ids 0\.\.1 \(0 did"):
        select_map_ids(1, iter([never] * 9), Scenario(), 3, max_ids=2)
    solvable = solvable_map_ids(1)[0]
    assert screen_map_id(Scenario(), solvable, 3, lambda sc, seed: seed == 2) is None
    assert screen_map_id(Scenario(), solvable, 3, lambda sc, seed: seed == 3) == never


def _frame(maps: list[int]) -> pd.DataFrame:
    rows = [{"sweep_hash": "h", "cell": k, "replication": r, "controller": c, "seed": r,
             "world.map_id": m, "map_id": m, "valid": True,
             "cost_to_go": 500.0 + m + (0 if c == "mpc" else -100) + r}
            for k, m in enumerate(maps) for r in range(3) for c in ("mpc", "empc")]
    return pd.DataFrame(rows)


def test_fig8_states_the_selection() -> None:
    sel = MapSelection(ids=(2, 3, 7), skipped=((0, mpc_never_valid(10)),
                                               (1, mpc_never_valid(10)),
                                               (5, SKIP_UNSOLVABLE), (6, SKIP_UNSOLVABLE)),
                       replications=10, seed=0)
    df = _frame([7, 2, 3])
    title = " ".join(fig8_random_maps(df, selection=sel).axes[0].get_title().split())
    assert "first 3 solvable map ids from 0 on which standard MPC completes >= 1 of 10 " \
           "episodes (seeds 0..9); 4 ids skipped (2 unsolvable, 2 MPC never valid)" in title
    plain = fig8_random_maps(df).axes[0].get_title()
    assert "solvable" not in plain and plain.startswith("Random maps")
    assert "skipped" in build_figure("8", df, sel).axes[0].get_title()
    with pytest.raises(ValueError, match="Fig. 8 only"):
        build_figure("5e", df, sel)
    with pytest.raises(ValueError, match="not the selection's ids"):
        fig8_random_maps(_frame([2, 3]), selection=sel)
    d = sel.to_dict()
    assert d["ids"] == [2, 3, 7] and d["skipped_counts"] == {mpc_never_valid(10): 2,
                                                            SKIP_UNSOLVABLE: 2}
    assert json.loads(json.dumps(d))["skipped"][2] == {"map_id": 5, "reason": "unsolvable"}
    heights = sorted(p.get_height() for p in fig8_random_maps(df).axes[0].patches
                     if p.get_gid() == "mpc")
    np.testing.assert_allclose(heights, [503.0, 504.0, 508.0])


def test_reproduce_plan_only_prints_fig8_selection(capsys: pytest.CaptureFixture[str],
                                                   tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    assert reproduce_paper.main(["--plan-only", "--figures", "8", "--maps-random", "2",
                                 "--replications", "2", "--store",
                                 str(tmp_path / "none.db")]) == 0
    out = capsys.readouterr().out
    sel = fig8_map_ids(2, Scenario(), 2)
    assert f"fig 8 maps: {sel.ids[0]}, {sel.ids[1]}: {sel.summary()}" in out
    assert "fig 8: random_maps: 20 cells x 2 replications x 2 controllers = 80 rows" in out
    # too few qualifying maps is a usage error of the script
    def none_qualify(n: int, base: Scenario, reps: int, workers: int) -> MapSelection:
        raise ValueError(f"fewer than {n} maps qualify among ids 0..99")

    monkeypatch.setattr(reproduce_paper, "fig8_selection", none_qualify)
    assert reproduce_paper.main(["--plan-only", "--figures", "8", "--maps-random", "3"]) == 2
    assert "--maps-random: fewer than 3 maps qualify" in capsys.readouterr().err


def test_reproduce_fig8_writes_figure_and_manifest(tmp_path: Path) -> None:
    rc = reproduce_paper.main(["--figures", "8", "--maps-random", "1", "--replications", "1",
                               "--workers", "0", "--quiet", "--store", str(tmp_path / "p.db"),
                               "--out", str(tmp_path / "figs")])
    assert rc == 0
    sel = fig8_map_ids(1, Scenario(), 1)
    manifest = json.loads((tmp_path / "figs" / "fig8_maps.json").read_text())
    assert manifest["ids"] == list(sel.ids) and manifest["replications"] == 1
    assert manifest["skipped"] == [{"map_id": m, "reason": r} for m, r in sel.skipped]
    assert (tmp_path / "figs" / "fig8.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from emcsim import load_results

    df = load_results(tmp_path / "p.db", manifest["sweep"])
    mpc = df[df.controller == "mpc"]
    assert set(df["world.map_id"]) == set(sel.ids) and mpc.valid.all()  # the screened episode
