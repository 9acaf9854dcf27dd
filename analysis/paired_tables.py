"""Paired MPC / E-MPC tables for scenario files (cells in parallel processes).

    python analysis/paired_tables.py scenarios/compute_capacity.toml --episodes 50 --workers 2

Prints one table per scenario and writes ``--json`` with every cell's aggregate.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
import tomllib
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from emcsim.atomic import atomic_path
from emcsim.config import Scenario, load_scenario, parse_literal
from emcsim.experiments.paired import PairedCell, paired_json, paired_table, run_paired
from emcsim.paths import working_dir_overrides
from emcsim.sim.episode import prepare_histories


def _customised(sc: Scenario, sets: list[str], axes: list[str]) -> Scenario:
    if sets:
        sc = sc.with_overrides(working_dir_overrides(sets))
    if axes and sc.sweep is not None:
        new = dict(sc.sweep.axes)
        for a in axes:
            k, v = a.split("=", 1)
            new[k.strip()] = tuple(parse_literal(v.strip()))
        sweep = dataclasses.replace(sc.sweep, axes=tuple(new.items()))
        sc = dataclasses.replace(sc, sweep=sweep)
    return sc


def _cell(args: tuple[str, int, int, int]) -> PairedCell:
    text, index, seed, episodes = args
    sc = Scenario.from_dict(tomllib.loads(text))
    ov, cell = sc.cells()[index]
    [res] = run_paired(cell, range(seed, seed + episodes))
    return PairedCell(res.label if not ov else ", ".join(f"{k.split('.')[-1]}={v}"
                                                        for k, v in ov.items()), ov,
                      res.results)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the scenarios and print their paired tables."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenarios", nargs="+", type=Path)
    p.add_argument("--episodes", type=int, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a base or sweep value, e.g. 'sweep.axes=...' is not "
                        "supported; use keys like prior.decimals=3")
    p.add_argument("--axis", action="append", default=[], metavar="KEY=[v1, v2]",
                   help="replace a sweep axis's values (TOML list)")
    args = p.parse_args(argv)
    report: dict[str, Any] = {}
    for path in args.scenarios:
        sc = _customised(load_scenario(path), args.set, args.axis)
        n = args.episodes or (sc.sweep.replications if sc.sweep else 1)
        prepare_histories(sc)  # once, here, not in every worker
        text = sc.to_toml()
        jobs = [(text, i, args.seed, n) for i in range(len(sc.cells()))]
        t = time.perf_counter()
        if args.workers > 1:
            with ProcessPoolExecutor(args.workers) as ex:
                cells = list(ex.map(_cell, jobs))
        else:
            cells = [_cell(j) for j in jobs]
        print(f"\n## {sc.name} ({path}), {n} paired episodes per cell, "
              f"{time.perf_counter() - t:.0f} s")
        print(paired_table(cells))
        report[sc.name] = paired_json(sc, cells)
    if args.json:
        with atomic_path(args.json) as tmp:
            tmp.write_text(json.dumps(report))
    return 0


if __name__ == "__main__":
    from emcsim.commands import script_main

    raise SystemExit(script_main("paired_tables", main))
