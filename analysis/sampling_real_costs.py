"""Best of M uniform samples on the real primitive costs of a map (paper IV-A).

The paper's order-statistics argument assumes a cost table that is uniform (or a
corridor step) and concludes that "every doubling of samples approximately halves the
distance to the minimum cost". Here the table is the real one: the engine
(:func:`emcsim.control.mpc.plan_tick` on all ``K`` indices, over
:func:`emcsim.control.engine.engine_arrays`) predicts the cost of every library
primitive at a set of poses, the start pose and optionally ``--poses N`` poses spaced
along the reference path (heading along it). For a sorted table
``c_(1) <= ... <= c_(K)`` and ``M`` samples drawn uniformly with replacement,
``P(min >= c_(k)) = ((K - k + 1) / K)^M``, so the gap to the minimum is exactly::

    g(M) = E[min of M] - c_(1)
         = sum_k (c_(k) - c_(1)) [((K - k + 1) / K)^M - ((K - k) / K)^M]

For each pose the script reports ``g(M)`` and the ratio ``g(2M) / g(M)`` on two
ladders, ``M = 1, 2, 4, ..., --max-m`` and the agent's budget ``M = c, 2c, ...,
--budget-max``, beside the uniform theory (continuum ``(M + 1) / (2M + 1)``, which tends
to 1/2, and the exact value for a ``K``-point uniform grid). A Monte Carlo check draws
the indices with the engine's sampler
(:func:`emcsim.control.sampling.uniform_indices`) from the agent's named stream
``("agent", 0)`` (the same draws for every pose) and looks the costs up in the table;
its z-scores use the exact standard error ``sqrt(Var[min of M] / reps)``, since the
sample one misses the rare draws in which every sample collides.

The tail exponent ``a`` is a least-squares fit of ``F(c_min + t) - F(c_min) ~ t^a`` to
the lowest ``K / c`` costs (the ranks the budget ladder reaches); a uniform table has ``a = 1``
and halves its gap per doubling, a table with ``F ~ t^a`` shrinks by about
``2^(-1/a)``.

Usage::

    python analysis/sampling_real_costs.py --poses 8 -o out/sampling_real_costs.png
    python -m analysis.sampling_real_costs --poses 4 --reps 2000 --json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from emcsim.atomic import atomic_path
from emcsim.config import ConfigError, Scenario, load_scenario
from emcsim.control.engine import engine_arrays
from emcsim.control.mpc import EngineArrays, make_scratch, plan_tick
from emcsim.control.sampling import uniform_indices
from emcsim.paths import working_dir_overrides
from emcsim.rng import stream
from emcsim.world.world import HEADING_LOOKAHEAD, World, world_for


def path_poses(world: World, n: int) -> list[tuple[str, float, np.ndarray]]:
    """The start pose and ``n`` poses evenly spaced in arc length along the reference.

    Pose ``i`` (1..n) sits on the reference point nearest arc length
    ``i / (n + 1)`` of the path, heading at the point ``HEADING_LOOKAHEAD`` further on
    (as :attr:`World.start_pose`).

    Returns
    -------
    list of (label, arc_length, pose)
        ``pose`` has shape (3,); the start comes first, labelled ``"start"``.
    """
    ref = world.reference
    out = [("start", 0.0, np.asarray(world.start_pose, dtype=float))]
    last = len(ref.points) - 1
    for i in range(1, n + 1):
        s = ref.length * i / (n + 1)
        j = min(int(np.searchsorted(ref.cumlen, s)), last - 1)
        ahead = min(max(int(np.searchsorted(ref.cumlen, ref.cumlen[j] + HEADING_LOOKAHEAD)),
                        j + 1), last)
        d = ref.points[ahead] - ref.points[j]
        pose = np.array([ref.points[j, 0], ref.points[j, 1], math.atan2(d[1], d[0])])
        out.append((f"s={ref.cumlen[j]:.2f}", float(ref.cumlen[j]), pose))
    return out


def cost_table(arrays: EngineArrays, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Predicted cost and collision flag of every library primitive at ``pose``.

    One :func:`plan_tick` over the indices ``0..K-1`` (the engine's own evaluation).

    Returns
    -------
    costs : ndarray, shape (K,)
    collides : ndarray of bool, shape (K,)
    """
    k, h = arrays.bx.shape
    sc = make_scratch(h, k)
    x, y, th = (float(v) for v in pose)
    plan_tick(arrays, x, y, th, np.arange(k, dtype=np.int64), sc)
    return sc.costs[:k].copy(), sc.collides[:k].copy()


def _min_rank_weights(K: int, M: Sequence[int] | np.ndarray) -> np.ndarray:  # noqa: N803
    """``P(min of M samples has rank k)`` for ``k = 1..K``, shape (n, K)."""
    r = np.arange(1, K + 1, dtype=float)
    m = np.asarray(M, dtype=float)[:, None]
    return ((K - r + 1) / K)[None, :] ** m - ((K - r) / K)[None, :] ** m


def expected_min_gap(table: np.ndarray, M: Sequence[int] | np.ndarray) -> np.ndarray:  # noqa: N803
    """Exact ``E[min of M uniform samples with replacement] - min(table)``.

    Parameters
    ----------
    table : ndarray, shape (K,)
    M : sequence of int, shape (n,)

    Returns
    -------
    ndarray, shape (n,)
        ``sum_k (c_(k) - c_(1)) [((K-k+1)/K)^M - ((K-k)/K)^M]`` over the sorted table.
    """
    s = np.sort(np.asarray(table, dtype=float))
    return _min_rank_weights(len(s), M) @ (s - s[0])


def variance_min(table: np.ndarray, M: Sequence[int] | np.ndarray) -> np.ndarray:  # noqa: N803
    """Exact ``Var[min of M uniform samples with replacement]``, shape (n,)."""
    s = np.sort(np.asarray(table, dtype=float))
    d = s - s[0]
    w = _min_rank_weights(len(s), M)
    g = w @ d
    return np.maximum(w @ (d * d) - g * g, 0.0)


def expected_min(table: np.ndarray, M: Sequence[int] | np.ndarray) -> np.ndarray:  # noqa: N803
    """Exact ``E[min of M uniform samples with replacement]``, shape (n,)."""
    return float(np.min(table)) + expected_min_gap(table, M)


def doubling_ratios(gap: np.ndarray) -> list[float | None]:
    """``gap[i + 1] / gap[i]`` for a ladder of doublings; None where ``gap[i] == 0``."""
    return [float(b / a) if a > 0 else None for a, b in zip(gap[:-1], gap[1:], strict=True)]


def tail_exponent(table: np.ndarray, max_rank: int) -> float | None:
    """Least-squares ``a`` in ``log((k - 1) / K) = a log(c_(k) - c_(1)) + b``, k = 2..max_rank.

    ``(k - 1) / K`` is the fraction of the table in ``(c_(1), c_(k)]``, so an evenly
    spaced table gives ``a = 1`` exactly. Only ranks whose cost lies strictly above the
    minimum enter; None with fewer than 3.
    """
    s = np.sort(np.asarray(table, dtype=float))
    above = np.arange(1, len(s))[:max_rank - 1]  # k - 1
    d = s[1:max_rank] - s[0]
    keep = d > 0
    if keep.sum() < 3:
        return None
    slope, _ = np.polyfit(np.log(d[keep]), np.log(above[keep] / len(s)), 1)
    return float(slope)


def monte_carlo_min(tables: Sequence[np.ndarray], M: Sequence[int], reps: int,  # noqa: N803
                    seed: int, chunk: int = 2048) -> list[tuple[np.ndarray, np.ndarray]]:
    """Mean and standard error of the minimum of the first ``M`` sampled costs.

    The indices come from :func:`uniform_indices` on uniforms of the stream
    ``stream(seed, "agent", 0)``; every table sees the same indices and every ``M`` the
    first ``M`` of the same ``max(M)`` draws (common random numbers).

    Returns
    -------
    list of (mean, se), one per table, each ndarray of shape (len(M),)
    """
    k = len(tables[0])
    cols = np.asarray(M, dtype=np.int64) - 1
    max_m = int(cols.max()) + 1
    rng = stream(seed, "agent", 0)
    s1 = [np.zeros(len(cols)) for _ in tables]
    s2 = [np.zeros(len(cols)) for _ in tables]
    done = 0
    while done < reps:
        n = min(chunk, reps - done)
        idx = uniform_indices(rng.random((n, max_m)), k)
        for t, table in enumerate(tables):
            run = np.minimum.accumulate(table[idx], axis=1)[:, cols]
            s1[t] += run.sum(axis=0)
            s2[t] += (run * run).sum(axis=0)
        done += n
    out = []
    for a, b in zip(s1, s2, strict=True):
        mean = a / reps
        var = np.maximum(b / reps - mean * mean, 0.0) * reps / max(reps - 1, 1)
        out.append((mean, np.sqrt(var / reps)))
    return out


def _ladder(start: int, stop: int) -> list[int]:
    out = [start]
    while out[-1] * 2 <= stop:
        out.append(out[-1] * 2)
    return out


def _mean(xs: Sequence[float | None]) -> float | None:
    v = [x for x in xs if x is not None]
    return float(np.mean(v)) if v else None


def _geomean(xs: Sequence[float | None]) -> float | None:
    v = [x for x in xs if x is not None]
    return float(np.exp(np.mean(np.log(v)))) if v and min(v) > 0 else None


def compute(scenario: Scenario, n_poses: int = 0, max_m: int = 512,
            budget_max: int | None = None, reps: int = 4000, seed: int = 0) -> dict[str, Any]:
    """Cost tables, exact gaps, ratios, tail exponents and the Monte Carlo check (JSON-ready).

    Parameters
    ----------
    scenario : Scenario
    n_poses : int
        Poses along the reference path besides the start pose.
    max_m : int
        Last ``M`` of the ladder ``1, 2, 4, ...`` (rounded down to a power of two).
    budget_max : int, optional
        Last ``M`` of the ladder ``c, 2c, ...``; default ``64 c``.
    reps : int
        Monte Carlo replications (0: none).
    seed : int
        Root seed of the ``("agent", 0)`` stream.
    """
    world = world_for(scenario)
    arrays = engine_arrays(world, scenario)
    k, h = arrays.bx.shape
    c = scenario.mpc.c
    budget_max = 64 * c if budget_max is None else budget_max
    m_pow = _ladder(1, max_m)
    m_bud = _ladder(c, budget_max)
    m_all = sorted(set(m_pow) | set(m_bud))
    grid = np.arange(k, dtype=float) / max(k - 1, 1)

    def theory(ms: list[int]) -> dict[str, Any]:
        arr = np.asarray(ms, dtype=float)
        gg = expected_min_gap(grid, ms)
        return {"M": ms, "gap": (1.0 / (arr + 1.0)).tolist(), "grid_gap": gg.tolist(),
                "ratio": ((arr[:-1] + 1.0) / (2.0 * arr[:-1] + 1.0)).tolist(),
                "grid_ratio": doubling_ratios(gg)}

    poses = path_poses(world, n_poses)
    tables = [cost_table(arrays, p) for _, _, p in poses]
    mc = (monte_carlo_min([t for t, _ in tables], m_all, reps, seed) if reps > 0
          else [(None, None)] * len(tables))
    rows = []
    for (label, arc, pose), (table, coll), (mc_mean, mc_se) in zip(poses, tables, mc,
                                                                  strict=True):
        g_pow = expected_min_gap(table, m_pow)
        g_bud = expected_min_gap(table, m_bud)
        r_bud = doubling_ratios(g_bud)
        a = tail_exponent(table, max(3, math.ceil(k / c)))
        row: dict[str, Any] = {
            "label": label, "arc_length": arc, "pose": pose.tolist(),
            "min_cost": float(table.min()), "median_cost": float(np.median(table)),
            "max_cost": float(table.max()), "n_at_min": int((table == table.min()).sum()),
            "collide_fraction": float(coll.mean()),
            "gap": g_pow.tolist(), "ratio": doubling_ratios(g_pow),
            "budget_gap": g_bud.tolist(), "budget_ratio": r_bud,
            "budget_mean_ratio": _mean(r_bud), "budget_geomean_ratio": _geomean(r_bud),
            "tail_exponent": a, "tail_ratio": 2.0 ** (-1.0 / a) if a else None,
            "mc": None,
        }
        if mc_mean is not None:
            exact = expected_min(table, m_all)
            # z against the exact standard error: the sample SE misses the rare all-colliding
            # draws (a heavy upper tail), which made sample-SE z-scores far too large
            se_exact = np.sqrt(variance_min(table, m_all) / reps)
            z = [float((mm - e) / s) if s > 0 else None
                 for mm, e, s in zip(mc_mean, exact, se_exact, strict=True)]
            row["mc"] = {"M": m_all, "mean": mc_mean.tolist(), "se": mc_se.tolist(),
                         "exact": exact.tolist(), "exact_se": se_exact.tolist(), "z": z}
        rows.append(row)
    along = rows[1:]
    th_bud = theory(m_bud)
    return {
        "scenario": {"name": scenario.name, "hash": scenario.content_hash,
                     "map_id": scenario.world.map_id, "K": k, "H": h, "c": c},
        "reps": reps, "seed": seed, "M": m_pow, "budget_M": m_bud,
        "uniform": {"pow": theory(m_pow), "budget": th_bud,
                    "budget_mean_ratio": _mean(th_bud["ratio"]),
                    "budget_mean_grid_ratio": _mean(th_bud["grid_ratio"])},
        "poses": rows,
        "summary": {
            "start_budget_mean_ratio": rows[0]["budget_mean_ratio"],
            "start_budget_geomean_ratio": rows[0]["budget_geomean_ratio"],
            "along_budget_mean_ratio": _mean([r["budget_mean_ratio"] for r in along]),
            "along_budget_ratio_range": ([min(r["budget_mean_ratio"] for r in along),
                                          max(r["budget_mean_ratio"] for r in along)]
                                         if along else None),
            "mc_max_abs_z": max((abs(z) for r in rows if r["mc"] for z in r["mc"]["z"]
                                 if z is not None), default=None),
        },
    }


def figure(res: dict[str, Any]) -> Figure:
    """Gap normalised at ``M = c`` (log-log) and the doubling ratio, real poses and theory."""
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    sc = res["scenario"]
    c = sc["c"]
    m = np.array(res["M"], dtype=float)
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    for i, row in enumerate(res["poses"]):
        g = np.array(row["gap"])
        ref = row["budget_gap"][0] or 1.0  # g(c); the budget ladder starts at c
        style = {"color": "C0", "lw": 2.0, "zorder": 3} if i == 0 else {
            "color": f"C{1 + (i - 1) % 9}", "lw": 0.9, "alpha": 0.8}
        label = "start pose" if i == 0 else row["label"]
        ax1.plot(m, g / ref, "o-", ms=3, label=label, **style)
        ratios = [np.nan if r is None else r for r in row["ratio"]]
        ax2.plot(m[:-1], ratios, "o-", ms=3, label=label, **style)
        if i == 0 and row["mc"] is not None:
            mc = row["mc"]
            mm = np.array(mc["M"], dtype=float)
            gap = np.array(mc["mean"]) - row["min_cost"]
            ax1.errorbar(mm, gap / ref, yerr=2 * np.array(mc["se"]) / ref, fmt="none",
                         ecolor="k", elinewidth=0.8, capsize=2, zorder=4,
                         label=f"start, Monte Carlo +/- 2 SE ({res['reps']} reps)")
    uni = res["uniform"]["pow"]
    ax1.plot(m, (c + 1.0) / (m + 1.0), "k--", lw=1.2,
             label=r"uniform theory $(c+1)/(M+1)$")
    g_grid = np.array(uni["grid_gap"])
    g_grid_c = float(np.interp(np.log(c), np.log(m), np.log(g_grid)))
    ax1.plot(m, g_grid / math.exp(g_grid_c), ":", color="0.4", lw=1.2,
             label=f"uniform {sc['K']}-point grid (exact)")
    ax1.set_xscale("log")
    ax1.set_yscale("log")
    ax1.set_xlabel("M (uniform samples with replacement)")
    ax1.set_ylabel(f"gap g(M) / g(c = {c}),  g = E[min of M] - min")
    ax1.set_title("Distance to the minimum cost", fontsize=10)
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend(fontsize=6.5, ncol=2, loc="lower left")
    (t1,) = ax2.plot(m[:-1], uni["ratio"], "k--", lw=1.2,
                     label=r"uniform theory $(M+1)/(2M+1)$")
    (t2,) = ax2.plot(m[:-1], [np.nan if r is None else r for r in uni["grid_ratio"]], ":",
             color="0.4", lw=1.2, label=f"uniform {sc['K']}-point grid (exact)")
    ax2.axhline(0.5, color="0.6", lw=0.8)
    ax2.axvline(c, color="0.6", lw=0.8, ls="-.")
    ax2.set_xscale("log")
    ax2.set_ylim(0.0, 1.0)
    ax2.set_xlabel("M (the doubling M -> 2M; dash-dot: M = c)")
    ax2.set_ylabel("g(2M) / g(M)")
    ax2.set_title("Shrinkage per doubling (1/2 = the paper's halving)", fontsize=10)
    ax2.grid(True, which="both", alpha=0.3)
    ax2.legend(handles=[t1, t2], fontsize=7, loc="upper left")
    fig.suptitle(f"Best of M uniform samples on the real primitive costs: map {sc['map_id']}, "
                 f"K = {sc['K']}, H = {sc['H']}")
    return fig


def save_png(fig: Figure, path: str | Path) -> None:
    """Write a figure as PNG atomically (temp file in the same folder + os.replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)


def _f(v: float | None, spec: str = "6.3f") -> str:
    return format(v, spec) if v is not None else "-".rjust(int(spec.split(".")[0]))


def _ratio_table(labels: list[str], ms: list[int], cols: list[list[float | None]]) -> list[str]:
    head = f"{'M->2M':>10} " + " ".join(f"{x:>7}" for x in labels)
    lines = [head]
    for i in range(len(ms) - 1):
        lines.append(f"{f'{ms[i]}->{ms[i + 1]}':>10} "
                     + " ".join(_f(col[i], "7.3f") for col in cols))
    return lines


def format_report(res: dict[str, Any]) -> str:
    """The text tables of :func:`main`."""
    sc = res["scenario"]
    rows = res["poses"]
    uni = res["uniform"]
    labels = [r["label"] for r in rows] + ["uniform", "K-grid"]
    out = [f"map {sc['map_id']}, K = {sc['K']}, H = {sc['H']}, c = {sc['c']} "
           f"(scenario {sc['name']!r}, hash {sc['hash']}); exact order statistics of the "
           "engine's cost table", "",
           "pose          x       y   theta   min cost  median    max  collide  at-min"
           "  tail a  2^(-1/a)"]
    for r in rows:
        x, y, th = r["pose"]
        out.append(f"{r['label']:<8} {x:7.4f} {y:7.4f} {th:7.3f} {r['min_cost']:9.4f} "
                   f"{r['median_cost']:7.3f} {r['max_cost']:6.2f} {r['collide_fraction']:8.3f} "
                   f"{r['n_at_min']:7d} {_f(r['tail_exponent'], '7.2f')} "
                   f"{_f(r['tail_ratio'], '9.3f')}")
    out += ["", "gap ratio g(2M)/g(M), g(M) = E[min of M] - min; uniform = (M+1)/(2M+1), "
            f"K-grid = exact for a {sc['K']}-point uniform table"]
    out += _ratio_table(labels, res["M"], [r["ratio"] for r in rows]
                        + [uni["pow"]["ratio"], uni["pow"]["grid_ratio"]])
    out += ["", f"from the agent's budget c = {sc['c']}:"]
    out += _ratio_table(labels, res["budget_M"], [r["budget_ratio"] for r in rows]
                        + [uni["budget"]["ratio"], uni["budget"]["grid_ratio"]])
    out.append(f"{'mean':>10} " + " ".join(_f(v, "7.3f") for v in
                                         [r["budget_mean_ratio"] for r in rows]
                                         + [uni["budget_mean_ratio"],
                                            uni["budget_mean_grid_ratio"]]))
    out.append(f"{'geo mean':>10} " + " ".join(_f(r["budget_geomean_ratio"], "7.3f")
                                             for r in rows))
    s = res["summary"]
    if s["along_budget_mean_ratio"] is not None:
        lo, hi = s["along_budget_ratio_range"]
        out.append(f"along the path: mean ratio {s['along_budget_mean_ratio']:.3f} "
                   f"(per pose {lo:.3f}..{hi:.3f}); start {s['start_budget_mean_ratio']:.3f}")
    if s["mc_max_abs_z"] is not None:
        out.append(f"Monte Carlo check ({res['reps']} reps, engine sampler, stream "
                   f"({res['seed']}, 'agent', 0)): max |z| = {s['mc_max_abs_z']:.2f} "
                   f"(exact SE) over {len(rows)} poses x {len(rows[0]['mc']['M'])} values of M")
    return "\n".join(out)


def _positive(text: str) -> int:
    v = int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive integer")
    return v


def _non_negative(text: str) -> int:
    v = int(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a non-negative integer")
    return v


def main(argv: Sequence[str] | None = None) -> int:
    """Compute the tables, print them (or JSON), optionally write the PNG."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default=None, help="PNG file to write")
    ap.add_argument("--scenario", default=None, help="scenario TOML (default: Scenario())")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="override a scenario key, e.g. world.map_id=878")
    ap.add_argument("--poses", type=_non_negative, default=0,
                    help="poses along the reference path besides the start pose")
    ap.add_argument("--max-m", type=_positive, default=512, help="last M of 1, 2, 4, ...")
    ap.add_argument("--budget-max", type=_positive, default=None,
                    help="last M of c, 2c, 4c, ... (default 64 c)")
    ap.add_argument("--reps", type=_non_negative, default=4000,
                    help="Monte Carlo replications (0: no check)")
    ap.add_argument("--seed", type=_non_negative, default=0, help="root seed")
    ap.add_argument("--json", action="store_true", help="print JSON instead of tables")
    args = ap.parse_args(argv)
    try:
        sc = load_scenario(args.scenario) if args.scenario else Scenario()
        if args.set:
            sc = sc.with_overrides(working_dir_overrides(args.set))
    except ConfigError as exc:
        ap.error(str(exc))
    if args.max_m < 2:
        ap.error("--max-m: must be at least 2 (one doubling)")
    if args.budget_max is not None and args.budget_max < 2 * sc.mpc.c:
        ap.error(f"--budget-max: must be at least 2 c = {2 * sc.mpc.c}")
    res = compute(sc, args.poses, args.max_m, args.budget_max, args.reps, args.seed)
    if args.output is not None:
        save_png(figure(res), args.output)
    if args.json:
        json.dump(res, sys.stdout)
        sys.stdout.write("\n")
        return 0
    print(format_report(res))
    if args.output is not None:
        print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    from emcsim.commands import script_main

    raise SystemExit(script_main("sampling_real_costs", main))
