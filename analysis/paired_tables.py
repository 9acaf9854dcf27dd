"""Paired MPC / E-MPC tables for scenario files (cells in parallel processes).

    python analysis/paired_tables.py scenarios/compute_capacity.toml --episodes 50 --workers 2

Prints one table per scenario and writes ``--json`` with every cell's aggregate.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from emcsim.config import load_scenario
from emcsim.experiments.paired import PairedCell, paired_json, paired_table, run_paired


def _cell(args: tuple[str, int, int, int]) -> PairedCell:
    path, index, seed, episodes = args
    sc = load_scenario(path)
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
    args = p.parse_args(argv)
    report: dict[str, Any] = {}
    for path in args.scenarios:
        sc = load_scenario(path)
        n = args.episodes or (sc.sweep.replications if sc.sweep else 1)
        jobs = [(str(path), i, args.seed, n) for i in range(len(sc.cells()))]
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
        fd, tmp = tempfile.mkstemp(dir=args.json.parent or ".", suffix=".json")
        with os.fdopen(fd, "w") as f:
            json.dump(report, f)
        os.replace(tmp, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
