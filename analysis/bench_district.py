"""A district of 500 polygon buildings beside map 160: world build time and standard-MPC
ticks per second (:func:`emcsim.bench_district.bench_district`).

Usage::

    python -m analysis.bench_district              # the summary line
    python -m analysis.bench_district --json       # every figure as JSON
    python -m analysis.bench_district --columns 5 --rows 4 --episodes 1   # a quick one
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

from emcsim.bench_district import bench_district


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print its line (or JSON)."""
    p = argparse.ArgumentParser(prog="python -m analysis.bench_district",
                                description=__doc__.splitlines()[0])
    p.add_argument("--columns", type=int, default=25, help="lots along x (default 25)")
    p.add_argument("--rows", type=int, default=20, help="lots along y (default 20)")
    p.add_argument("--vertices", type=int, default=10, help="corners per building")
    p.add_argument("--episodes", type=int, default=3, help="timed MPC episodes per world")
    p.add_argument("--seed", type=int, default=0, help="the district's seed")
    p.add_argument("--json", action="store_true", help="print every figure as JSON")
    a = p.parse_args(argv)
    for name in ("columns", "rows", "episodes"):
        if getattr(a, name) < 1:
            p.error(f"--{name}: {getattr(a, name)} is not allowed; allowed: an integer >= 1")
    if a.vertices < 3:
        p.error(f"--vertices: {a.vertices} is not allowed; allowed: an integer >= 3")
    out, line = bench_district(columns=a.columns, rows=a.rows, vertices=a.vertices,
                               seed=a.seed, episodes=a.episodes)
    print(json.dumps(out, indent=2) if a.json else line)
    return 0


if __name__ == "__main__":
    from emcsim.commands import script_main

    raise SystemExit(script_main("bench_district", main))
