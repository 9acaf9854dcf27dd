"""Quality of the RRT* reference path against the exact visibility-graph optimum.

For each map id: the RRT* length (:func:`emcsim.world.reference.plan_reference`
with the default :class:`~emcsim.config.ReferenceConfig`), the exact shortest
length with the same inflation (:func:`visibility_shortest_path`), their
ratio and the planning time; then the mean and the maximum ratio over the
maps that have a path.

Usage::

    python analysis/reference_quality.py --maps 0-19
    python analysis/reference_quality.py --first 50 --json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from typing import Any

from emcsim.config import ReferenceConfig, WorldConfig
from emcsim.world.maps import generate_map
from emcsim.world.reference import plan_reference, visibility_shortest_path


def parse_ids(text: str) -> list[int]:
    """Parse ``"0-19"``, ``"3,5,8-10"`` into a list of map ids.

    Parameters
    ----------
    text : str
        Comma-separated ids or inclusive ranges ``a-b``.

    Returns
    -------
    list of int
    """
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        if "-" in part:
            a, b = part.split("-", 1)
            lo, hi = int(a), int(b)
            if hi < lo:
                raise argparse.ArgumentTypeError(f"--maps: empty range {part!r}")
            out.extend(range(lo, hi + 1))
        else:
            out.append(int(part))
    if not out:
        raise argparse.ArgumentTypeError(f"--maps: no map ids in {text!r}")
    return out


def evaluate(map_id: int, cfg: ReferenceConfig) -> dict[str, Any]:
    """Plan one map and compare with the optimum.

    Returns
    -------
    dict
        ``map_id``, ``rrt_length``, ``optimum``, ``ratio``, ``plan_s``,
        ``waypoints`` and ``error`` (None, or why there is no path).
    """
    m = generate_map(WorldConfig(map_id=map_id), clearance=cfg.inflation)
    row: dict[str, Any] = {"map_id": map_id, "rrt_length": None, "optimum": None,
                           "ratio": None, "plan_s": None, "waypoints": None, "error": None}
    t0 = time.perf_counter()
    try:
        ref = plan_reference(m, cfg)
    except RuntimeError as exc:
        row["plan_s"] = time.perf_counter() - t0
        row["error"] = str(exc)
        return row
    row["plan_s"] = time.perf_counter() - t0
    _, opt = visibility_shortest_path(m, cfg.inflation)
    row.update(rrt_length=ref.length, optimum=opt, ratio=ref.length / opt,
               waypoints=len(ref.waypoints))
    return row


def _fmt(v: float | None, spec: str) -> str:
    return format(v, spec) if v is not None else "-".rjust(int(spec.split(".")[0]))


def main(argv: Sequence[str] | None = None) -> int:
    """Print the RRT*-versus-optimum table; return the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--maps", type=parse_ids, default=None, help="map ids, e.g. 0-19 or 1,4,7-9")
    g.add_argument("--first", type=int, default=None, help="the map ids 0..N-1")
    ap.add_argument("--inflation", type=float, default=None,
                    help="override reference.inflation (default: the ReferenceConfig default)")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args(argv)
    if args.maps is not None:
        ids = args.maps
    elif args.first is not None:
        ids = list(range(args.first))
    else:
        ids = list(range(20))
    cfg = ReferenceConfig() if args.inflation is None else ReferenceConfig(
        inflation=args.inflation)
    rows = [evaluate(i, cfg) for i in ids]
    ratios = [r["ratio"] for r in rows if r["ratio"] is not None]
    times = [r["plan_s"] for r in rows if r["ratio"] is not None]
    summary = {
        "maps": len(rows),
        "with_path": len(ratios),
        "mean_ratio": sum(ratios) / len(ratios) if ratios else math.nan,
        "max_ratio": max(ratios) if ratios else math.nan,
        "mean_plan_s": sum(times) / len(times) if times else math.nan,
        "config": cfg.to_dict(),
    }
    if args.json:
        json.dump({"rows": rows, "summary": summary}, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(f"{'map':>5} {'rrt*':>8} {'optimum':>8} {'ratio':>7} {'plan s':>7}  note")
    for r in rows:
        note = ""
        if r["error"] is not None:
            note = (f"no path: start and goal not connected at inflation {cfg.inflation}"
                    if "not connected" in r["error"] else r["error"])
        print(f"{r['map_id']:>5} {_fmt(r['rrt_length'], '8.4f')} {_fmt(r['optimum'], '8.4f')} "
              f"{_fmt(r['ratio'], '7.4f')} {_fmt(r['plan_s'], '7.3f')}  {note}")
    print(f"maps with a path: {summary['with_path']}/{summary['maps']}; ratio mean "
          f"{summary['mean_ratio']:.4f}, max {summary['max_ratio']:.4f}; "
          f"mean planning time {summary['mean_plan_s']:.3f} s")
    return 0


if __name__ == "__main__":
    from emcsim.commands import script_main

    raise SystemExit(script_main("reference_quality", main))
