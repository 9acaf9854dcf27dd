"""Fig. 7 under each request model: does the server load order the heat map?

Runs scenario 5 (``scenarios/multi_agent.toml``: map 160, N = 5 ... 45 servers under
delta1, the paper's nine M/M/1 loads) once per request model (``mm1``, the paper's
semantics; ``mm1_virtual``; ``anytime``) into one result store, and reports for each model

- the Fig. 7 heat maps (cost-to-go and PoF), written as ``fig7_<model>.png``;
- at each N, Spearman's rank correlation between a load's mean sojourn ``1/(mu - lambda)``
  and E-MPC's mean cost-to-go (does the cost rise with the paper's sojourn ordering?), and
  the paired difference of the cost between the heaviest and the lightest stable load;
- the cells where E-MPC's PoF is not zero;
- the SLA answer of the paper's form (E-MPC cost upper 95 % bound at most ``--relative-cost``
  times standard MPC's mean on the same seeds, PoF Wilson upper bound at most
  ``--max-pof``): per load, the smallest N from which every larger N meets it, and the
  cells that contradict monotonicity.

Usage::

    python analysis/fig7_models.py --store out/fig7.db --replications 30 --workers 2 \\
        --out docs/figures --table docs/results/fig7_models.txt
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from emcsim.atomic import atomic_path
from emcsim.config import ConfigError, Scenario, load_scenario
from emcsim.experiments.results import load_results
from emcsim.experiments.stats import mean_ci, paired_difference, wilson
from emcsim.experiments.sweep import run_sweep
from emcsim.plots.paper_heatmaps import fig7_heatmaps, sojourn_time, sort_loads

ROOT = Path(__file__).resolve().parents[1]
MODELS = ("mm1", "mm1_virtual", "anytime")
N, LAM, MU = "network.n_servers", "network.load_lambda", "network.load_mu"


#: The values of ``--late`` (``network.late_requests``).
LATE = ("keep", "drop")


def model_scenario(base: Scenario, model: str, late: str | None = None) -> Scenario:
    """Scenario 5 under ``model`` (its own name, hence its own sweep in the store), and
    with late work ``late`` (``network.late_requests``; default the scenario's)."""
    over: dict[str, Any] = {"network.request_model": model}
    if late is not None:
        over["network.late_requests"] = late
    sc = base.with_overrides(over)
    return dataclasses.replace(sc, name=f"{base.name}-{model}" + (f"-{late}" if late else ""))


def cells(df) -> dict[tuple[int, float, float], dict[str, Any]]:
    """Per (N, lambda, mu): E-MPC's costs by seed (valid episodes), its failures, and
    standard MPC's costs by seed."""
    out: dict[tuple[int, float, float], dict[str, Any]] = {}
    for (n, lam, mu, ctrl), g in df.groupby([N, LAM, MU, "controller"]):
        c = out.setdefault((int(n), float(lam), float(mu)), {})
        valid = g[g["valid"].astype(bool)]
        c[ctrl] = {"cost": dict(zip(valid["seed"].astype(int), valid["cost_to_go"],
                                    strict=True)),
                   "failures": int((~g["valid"].astype(bool)).sum()), "episodes": len(g)}
    return out


def _mean(values) -> float:
    v = list(values)
    return float(np.mean(v)) if v else math.nan


def analyse(df, *, relative_cost: float, max_pof: float, confidence: float = 0.95
            ) -> dict[str, Any]:
    """The ordering, PoF and SLA figures of one model's sweep (see the module docstring)."""
    cs = cells(df)
    ns = sorted({k[0] for k in cs})
    loads = sort_loads({(k[1], k[2]) for k in cs})
    stable = [ld for ld in loads if not math.isinf(sojourn_time(*ld))]
    grid: dict[str, Any] = {}
    order = []
    for n in ns:
        means = [_mean(cs[(n, *ld)]["empc"]["cost"].values()) for ld in stable]
        soj = [sojourn_time(*ld) for ld in stable]
        rho = stats.spearmanr(soj, means)
        heavy, light = cs[(n, *stable[-1])]["empc"]["cost"], cs[(n, *stable[0])]["empc"]["cost"]
        seeds = sorted(set(heavy) & set(light))
        diff = paired_difference([heavy[s] for s in seeds], [light[s] for s in seeds],
                                 confidence)
        order.append({"n_servers": n, "spearman": float(rho.statistic),
                      "p_value": float(rho.pvalue),
                      "heaviest_minus_lightest": diff.as_dict()})
    pof_cells, sla_rows = [], []
    for ld in loads:
        feas = {}
        for n in ns:
            c = cs[(n, *ld)]
            e, m = c["empc"], c.get("mpc")
            cost = mean_ci(list(e["cost"].values()), confidence)
            pof = wilson(e["failures"], e["episodes"], confidence)
            mpc_mean = _mean(m["cost"].values()) if m else math.nan
            limit = relative_cost * mpc_mean
            ok = bool(cost.high <= limit and pof.high <= max_pof)
            feas[n] = ok
            grid[f"{n}|{ld[0]:g}|{ld[1]:g}"] = {"cost": cost.as_dict(), "pof": pof.as_dict(),
                                                "limit": limit, "feasible": ok}
            if e["failures"]:
                pof_cells.append({"n_servers": n, "load": list(ld),
                                  "pof": pof.as_dict()})
        answer = None
        for n in ns:  # smallest N from which every larger evaluated N is feasible
            if all(feas[m] for m in ns if m >= n):
                answer = n
                break
        # feasible cells below the answer contradict monotonicity in N
        bad = [n for n in ns if feas[n] and (answer is None or n < answer)]
        sla_rows.append({"load": list(ld), "sojourn_ms": 1000 * sojourn_time(*ld),
                         "answer": answer, "feasible_below_answer": bad})
    return {"n_servers": ns, "loads": [list(ld) for ld in loads], "ordering": order,
            "pof_nonzero": pof_cells, "sla": sla_rows, "cells": grid,
            "relative_cost": relative_cost, "max_pof": max_pof, "confidence": confidence}


def table(model: str, res: dict[str, Any], replications: int, late: str | None = None
          ) -> str:
    """One model's figures as text (under late-work rule ``late``, when given)."""
    rule = "" if late is None else f", late_requests = {late!r}"
    lines = [f"## request_model = {model!r}{rule}: {replications} replications per cell "
             f"(seeds 0..{replications - 1})", "",
             "Cost ordering at fixed N (stable loads, Spearman rank correlation of mean "
             "sojourn and E-MPC mean cost; heaviest - lightest stable load, paired, 95 %):",
             f"{'N':>3} {'Spearman':>9} {'p':>7}  {'heaviest - lightest':>28}"]
    for o in res["ordering"]:
        d = o["heaviest_minus_lightest"]
        lines.append(f"{o['n_servers']:>3} {o['spearman']:9.2f} {o['p_value']:7.3f}  "
                     f"{d['estimate']:8.1f} [{d['low']:7.1f}, {d['high']:7.1f}] (n={d['n']})")
    lines += ["", "E-MPC mean cost-to-go (valid episodes) by N (rows) and load (columns, "
              "by mean sojourn):"]
    head = "".join(f"{f'({ld[0]:g},{ld[1]:g})':>11}" for ld in res["loads"])
    lines.append(f"{'N':>3}" + head)
    for n in res["n_servers"]:
        row = "".join(f"{res['cells'][f'{n}|{ld[0]:g}|{ld[1]:g}']['cost']['estimate']:11.0f}"
                      for ld in res["loads"])
        lines.append(f"{n:>3}" + row)
    lines += ["", f"Cells with E-MPC PoF > 0: {len(res['pof_nonzero'])}"]
    for c in res["pof_nonzero"]:
        p = c["pof"]
        lines.append(f"  N = {c['n_servers']}, load ({c['load'][0]:g}, {c['load'][1]:g}): "
                     f"PoF {p['estimate']:.2f} [{p['low']:.2f}, {p['high']:.2f}]")
    lines += ["", f"SLA: E-MPC cost upper 95 % bound <= {res['relative_cost']:g} x MPC mean "
              f"(same seeds), PoF Wilson upper bound <= {res['max_pof']:g}; answer = the "
              "smallest N from which every larger N meets it",
              f"{'load':>11} {'sojourn':>9} {'answer':>7}  feasible below the answer"]
    for r in res["sla"]:
        ans = "none" if r["answer"] is None else str(r["answer"])
        load = "({:g},{:g})".format(*r["load"])
        lines.append(f"{load:>11} {r['sojourn_ms']:7.2f}ms {ans:>7}  "
                     f"{r['feasible_below_answer'] or '-'}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the three sweeps, write the figures and print the tables."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenario", nargs="?", type=Path,
                   default=ROOT / "scenarios" / "multi_agent.toml")
    p.add_argument("--models", default=",".join(MODELS))
    p.add_argument("--late", default=None,
                   help="network.late_requests rules to run each model under, comma "
                        "separated (keep, drop; default: the scenario's own)")
    p.add_argument("--replications", type=int, default=30)
    p.add_argument("--store", type=Path, required=True)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--relative-cost", type=float, default=0.75)
    p.add_argument("--max-pof", type=float, default=0.4)
    p.add_argument("--out", type=Path, default=None, help="folder for fig7_<model>.png")
    p.add_argument("--table", type=Path, default=None)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    try:
        base = load_scenario(args.scenario)
        models = [m.strip() for m in args.models.split(",")]
        for m in models:
            if m not in MODELS:
                raise ConfigError(f"--models: {m!r} is not allowed; allowed: "
                                  + ", ".join(MODELS))
        lates: list[str | None] = [None] if args.late is None else \
            [x.strip() for x in args.late.split(",")]
        for x in lates:
            if x is not None and x not in LATE:
                raise ConfigError(f"--late: {x!r} is not allowed; allowed: "
                                  + ", ".join(LATE))
        if args.replications < 2:
            raise ConfigError(f"--replications: {args.replications} is not allowed; "
                              "allowed: >= 2")
    except ConfigError as exc:
        print(f"fig7_models: {exc}", file=sys.stderr)
        return 2
    texts, report = [], {}
    for m, late in [(m, late) for m in models for late in lates]:
        sc = model_scenario(base, m, late)
        key = m if late is None else f"{m}_{late}"
        run_sweep(sc, args.store, workers=args.workers, replications=args.replications)
        df = load_results(args.store, sc.content_hash)
        res = analyse(df, relative_cost=args.relative_cost, max_pof=args.max_pof)
        report[key] = res
        rule = sc.network.late_requests
        texts.append(table(m, res, args.replications, rule))
        if args.out:
            from matplotlib.backends.backend_agg import FigureCanvasAgg

            fig = fig7_heatmaps(df, title=f"Fig. 7, map {base.world.map_id}: request model "
                                          f"{m}, late work {rule}, {args.replications} "
                                          "replications")
            FigureCanvasAgg(fig)
            with atomic_path(Path(args.out) / f"fig7_{key}.png") as tmp:
                fig.savefig(tmp, format="png", dpi=120)
    text = "\n\n".join(texts)
    print(text)
    if args.table:
        with atomic_path(args.table) as tmp:
            tmp.write_text(text + "\n")
    if args.json:
        with atomic_path(args.json) as tmp:
            tmp.write_text(json.dumps(report, allow_nan=True))
    return 0


if __name__ == "__main__":
    from emcsim.commands import script_main

    raise SystemExit(script_main("fig7_models", main))
