"""``emcsim import ...``: real places and real traffic as emcsim's own files.

``import osm`` cuts a district from an OpenStreetMap extract (:mod:`emcsim.world.osm`);
``import sumo-demand`` writes a SUMO route file of a flow on a district's roads
(:mod:`emcsim.world.sumo_demand`).
Each command checks its arguments, does its work, writes its file atomically (missing
folders created) and prints what it wrote: a short summary, or one JSON document with
``--json``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

from emcsim.commands import _json
from emcsim.config import ConfigError

__all__ = ["cmd_import_osm", "cmd_import_sumo_demand", "parse_floats"]


def parse_floats(name: str, text: str, n: int) -> tuple[float, ...]:
    """``"a,b,c,d"`` as ``n`` finite floats, or a ConfigError naming the argument."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        vals = ()
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ConfigError(f"{name}: {text!r} is not allowed; allowed: {n} numbers separated "
                          "by commas")
    return vals


def _write(args: argparse.Namespace, text: str) -> None:
    from emcsim.atomic import atomic_path

    args.output.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.output) as tmp:
        tmp.write_text(text)


def cmd_import_osm(args: argparse.Namespace) -> int:
    """``emcsim import osm EXTRACT --bbox W,S,E,N -o district.geojson``."""
    from emcsim.world.osm import OsmOptions, import_osm

    opts = OsmOptions(
        bbox=parse_floats("--bbox", args.bbox, 4),
        routes=args.routes,
        od=tuple(parse_floats("--od", v, 4) for v in args.od),
        seed=0 if args.seed is None else args.seed,
        min_route_m=args.min_route, lane_offset_m=args.lane_offset,
        clearance_m=args.clearance, sites=args.sites, site_count=args.site_count,
        site_spacing_m=args.site_spacing, capacity=args.capacity)
    if opts.seed < 0:
        raise ConfigError(f"--seed: {opts.seed} is negative; allowed: an integer >= 0")
    t0 = time.perf_counter()
    doc, summary = import_osm(args.extract, opts)
    _write(args, json.dumps(doc, separators=(",", ":")) + "\n")
    summary = {**summary, "output": str(args.output), "seconds": time.perf_counter() - t0}
    if args.json:
        print(_json(summary))
    else:
        w, h = summary["extent_m"]
        print(f"{summary['footprints']} building footprints -> {summary['buildings']} "
              f"obstacles ({summary['holes']} courtyards), {w:.0f} m x {h:.0f} m, "
              f"EPSG:{summary['epsg']}")
        for r in summary["routes"]:
            via = ", ".join(r["streets"][:4]) + (", ..." if len(r["streets"]) > 4 else "")
            print(f"route {r['name']}: {r['length_m']:.0f} m" + (f" ({via})" if via else ""))
        print(f"{summary['sites']} sites ({opts.sites}); OpenStreetMap data (c) "
              "OpenStreetMap contributors, ODbL 1.0")
    print(f"wrote {args.output}", file=sys.stderr)
    return 0


def cmd_import_sumo_demand(args: argparse.Namespace) -> int:
    """``emcsim import sumo-demand DISTRICT -o demand.rou.xml``."""
    from emcsim.world.sumo_demand import make_demand

    t0 = time.perf_counter()
    text, summary = make_demand(args.district, flow_per_min=args.flow_per_min,
                                duration_s=args.duration,
                                seed=0 if args.seed is None else args.seed,
                                min_distance_m=args.min_distance)
    _write(args, text)
    summary = {**summary, "output": str(args.output), "seconds": time.perf_counter() - t0}
    if args.json:
        print(_json(summary))
    else:
        print(f"{summary['vehicles']} vehicles, one every {summary['period_s']:g} s "
              f"({summary['trips']} trips drawn by randomTrips, {summary['dropped']} dropped: "
              f"lane line not clear), on {summary['roads']} roads")
    print(f"wrote {args.output}", file=sys.stderr)
    return 0
