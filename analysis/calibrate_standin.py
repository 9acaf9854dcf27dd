"""How good is the M/M/1 stand-in for other cars? Calibrate it against real traffic.

The paper (IV-E, V-B5) loads every edge server with M/M/1 background jobs (lambda, mu) as a
stand-in for the other cars. This script measures, on the scenario's map and servers,

1. **the fleet**: the scenario's own sweep over ``traffic.flow_per_min`` (cars entering a
   minute during ``traffic.duration_s``, default ``scenarios/multi_agent_explicit.toml``:
   random origin-destination pairs on map 160, 20 servers under delta1, requests that are
   M/M/1 customers at mu = 500/s) or over ``network.agents`` (K cars on one route),
   recording **every car**: the mean car's edge samples per tick
   (``fleet.edge_samples_per_tick``) and cost-to-go (``fleet.cost_mean``), the share of
   car-trips that failed, car 0's edge samples beside them, and how many cars were on the
   road at once (car-seconds driven over the time from the first entry to the last exit);
2. **the stand-in**: one car of the same kind (its own random pair, or the route) alone with
   background load lambda at the same mu, over a grid of lambda;
3. for each flow, the **equivalent lambda**: where the stand-in's edge samples per tick equal
   the mean car's (linear interpolation on the stand-in's means, made non-increasing), with
   an interval (every lambda at which the stand-in's 95 % band meets the flow's interval),
   and paired seed by seed; and whether the stand-in **represents** the flow there: its
   cost-to-go at that lambda (interpolated) lies within the flow's mean car's 95 % interval
   widened by the stand-in's, and the equivalent lambda is below mu (not saturated).

Both sweeps run on the same seeds (common random numbers: car 0's local samples and pair,
the placement and capacities are the same in every cell) and go to one result store, so a
killed run resumes.

Usage::

    python analysis/calibrate_standin.py --store out/calib.db --workers 2 \\
        -o docs/figures/calibration.png --table docs/results/calibration.txt
    python analysis/calibrate_standin.py --replications 5 --json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from emcsim.atomic import atomic_path
from emcsim.config import ConfigError, Scenario, SweepConfig, load_scenario
from emcsim.experiments.results import load_results
from emcsim.experiments.stats import Interval, mean_ci, wilson
from emcsim.experiments.sweep import run_sweep
from emcsim.paths import working_dir_overrides

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SCENARIO = ROOT / "scenarios" / "multi_agent_explicit.toml"
#: background arrival rates of the stand-in, as fractions of mu
DEFAULT_FRACTIONS = (0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95)
#: The replan period of the calibrated scenarios, s (entries and ticks to seconds).
PERIOD_S = 0.01


#: The fleet axes the script calibrates against, first found first used.
FLEET_AXES = ("traffic.flow_per_min", "network.agents")


def fleet_axis(base: Scenario) -> str:
    """The scenario's fleet axis (:data:`FLEET_AXES`)."""
    axes = dict(base.sweep.axes) if base.sweep is not None else {}
    for k in FLEET_AXES:
        if k in axes:
            return k
    raise ConfigError("sweep.axes: the scenario needs a 'traffic.flow_per_min' or a "
                      "'network.agents' axis")


def sweeps(base: Scenario, lambdas: Sequence[float], replications: int,
           standin_replications: int | None = None) -> tuple[Scenario, Scenario]:
    """The fleet sweep (the scenario's own fleet axis) and the stand-in sweep (one car of
    the same kind, ``network.load_lambda`` over ``lambdas``, on ``standin_replications``
    seeds, default ``replications``; the first ``replications`` are the fleet's), E-MPC
    only (:func:`mpc_twin` gives each its standard-MPC twin, the reference of a car's
    cost)."""
    axis = fleet_axis(base)
    values = dict(base.sweep.axes)[axis]
    explicit = dataclasses.replace(base, name=f"{base.name}-explicit", sweep=SweepConfig(
        axes=((axis, tuple(values)),), replications=replications, controllers=("empc",)))
    if axis == "network.agents":
        one = dataclasses.replace(base, sweep=None).with_overrides({"network.agents": 1})
    else:  # one car of the flow's kind: its first pair, alone
        one = dataclasses.replace(base, sweep=None).with_overrides({
            "traffic.flow_per_min": 0.0, "traffic.duration_s": 0.0, "traffic.cars": 1})
    standin = dataclasses.replace(one, name=f"{base.name}-standin", sweep=SweepConfig(
        axes=(("network.load_lambda", tuple(float(x) for x in lambdas)),),
        replications=standin_replications or replications, controllers=("empc",)))
    return explicit, standin


def per_tick(df, column: str) -> np.ndarray:
    """``column`` divided by the episode's ticks, per episode."""
    return (df[column] / df["ticks"]).to_numpy(dtype=float)


def summarise(df, cars=None) -> dict[str, Interval]:
    """Over every car of every episode: the mean car's edge samples and in-time replies per
    tick (``fleet.edge_samples_per_tick``, per episode), its cost-to-go
    (``fleet.cost_mean``, episodes with a car that reached) and the share of car-trips that
    failed (Wilson over car-trips); car 0's edge samples per tick beside them; with the
    episodes' car rows ``cars``, the cars on the road at once (per episode: car-seconds
    driven over the time from the first entry to the last exit)."""
    fleet = df["fleet.cost_mean"].to_numpy(dtype=float)
    out = {"samples_per_tick": mean_ci(df["fleet.edge_samples_per_tick"].to_numpy(float)),
           "car0_samples_per_tick": mean_ci(per_tick(df, "edge_samples")),
           "cost_to_go": mean_ci(fleet[~np.isnan(fleet)]),
           "pof": wilson(int(df["fleet.failed"].sum()), int(df["fleet.cars"].sum())),
           "cars": mean_ci(df["fleet.cars"].to_numpy(dtype=float))}
    if cars is not None and len(cars):
        c = cars.assign(exit=cars["entry_s"] + cars["ticks"] * PERIOD_S,
                        driven=cars["ticks"] * PERIOD_S)
        g = c.groupby(["cell", "replication"])
        on_road = (g["driven"].sum() / (g["exit"].max() - g["entry_s"].min())).to_numpy()
        out["on_road"] = mean_ci(on_road)
        rep = cars.groupby(["cell", "replication"])["replies_in_time"].sum() / \
            cars.groupby(["cell", "replication"])["ticks"].sum()
        out["replies_per_tick"] = mean_ci(rep.to_numpy(dtype=float))
    return out


def equivalent_lambda(lam: np.ndarray, mean: np.ndarray, low: np.ndarray, high: np.ndarray,
                      target: Interval) -> dict[str, Any]:
    """The background rate whose stand-in delivers ``target`` edge samples per tick.

    Parameters
    ----------
    lam : ndarray, shape (n,)
        Increasing background arrival rates of the stand-in, 1/s.
    mean, low, high : ndarray, shape (n,)
        The stand-in's mean samples per tick at each rate and its 95 % band.
    target : Interval
        The explicit cars' mean samples per tick with its interval.

    Returns
    -------
    dict
        ``estimate`` (where the non-increasing envelope of ``mean`` crosses the target's
        estimate), ``low`` and ``high`` (the range of rates at which the band meets the
        target's interval; ``low <= estimate <= high``), and ``censored``: ``"below"``
        when the target is above the stand-in at ``lam[0]`` (the estimate is ``lam[0]``),
        ``"above"`` when it is below the stand-in at ``lam[-1]`` (the estimate is
        ``inf``), else ``None``.
    """
    m = np.minimum.accumulate(mean)  # the stand-in's samples cannot grow with its load
    lo_b = np.minimum.accumulate(low)
    hi_b = np.minimum.accumulate(high)
    y = target.estimate
    censored = None
    if y >= m[0]:
        est, censored = float(lam[0]), "below"
    elif y < m[-1]:
        est, censored = math.inf, "above"
    else:
        est = _crossing(lam, m, y)
    # the band meets the target's interval where lo_b <= target.high and hi_b >= target.low;
    # both edges are non-increasing, so that is one range of rates
    lo = float(lam[0]) if lo_b[0] <= target.high else _crossing(lam, lo_b, target.high)
    hi = math.inf if hi_b[-1] >= target.low else _crossing(lam, hi_b, target.low)
    return {"estimate": est, "low": lo, "high": hi, "censored": censored}


def paired_lambda(lam: np.ndarray, curves: np.ndarray, targets: np.ndarray) -> dict[str, Any]:
    """The equivalent background rate seed by seed (common random numbers), then its mean.

    Parameters
    ----------
    lam : ndarray, shape (n,)
        Increasing stand-in rates, 1/s.
    curves : ndarray, shape (R, n)
        Per seed, the stand-in's samples per tick at each rate.
    targets : ndarray, shape (R,)
        Per seed, the explicit cars' samples per tick.

    Returns
    -------
    dict
        ``per_seed`` rates (where seed r's non-increasing stand-in envelope reaches its
        target; ``lam[0]`` when the target is at or above it everywhere, ``lam[-1]`` when it
        is below it everywhere, counted as ``censored_high``), and their mean with a 95 %
        t-interval clipped to ``[lam[0], lam[-1]]`` (``estimate``, ``low``, ``high``).
    """
    rates, high = [], 0
    for curve, y in zip(curves, targets, strict=True):
        env = np.minimum.accumulate(curve)
        if y >= env[0]:
            rates.append(float(lam[0]))
        elif y < env[-1]:
            rates.append(float(lam[-1]))
            high += 1
        else:
            rates.append(_crossing(lam, env, float(y)))
    iv = mean_ci(rates)  # a rate lies on the grid: the t-interval is clipped to it
    return {"estimate": iv.estimate, "low": max(iv.low, float(lam[0])),
            "high": min(iv.high, float(lam[-1])), "per_seed": rates,
            "censored_high": high}


def _crossing(x: np.ndarray, f: np.ndarray, y: float) -> float:
    """Smallest ``x`` at which the non-increasing piecewise-linear ``f`` reaches ``y``
    (``f[0] >= y >= f[-1]``)."""
    for k in range(len(x) - 1):
        if f[k] >= y >= f[k + 1]:
            if f[k] == f[k + 1]:
                return float(x[k])
            return float(x[k] + (f[k] - y) / (f[k] - f[k + 1]) * (x[k + 1] - x[k]))
    return float(x[-1])


def mpc_twin(sweep: Scenario) -> Scenario:
    """The same sweep under standard MPC (each car alone), as a sweep of its own."""
    return dataclasses.replace(sweep, name=f"{sweep.name}-mpc", sweep=dataclasses.replace(
        sweep.sweep, controllers=("mpc",)))


def cost_ratios(cars, key: str):
    """Per episode (``key``, replication, seed): the mean over its cars of E-MPC's
    cost-to-go over standard MPC's for the same car (same seed and index: the same route or
    pair and the same local samples), over the cars that reached under both; a ratio is
    what the edge saves that car whatever the length of its route."""
    import pandas as pd

    if not len(cars):
        return pd.DataFrame(columns=[key, "replication", "seed", "ratio"])
    wide = cars.pivot_table(index=[key, "replication", "seed", "car"], columns="controller",
                            values=["cost_to_go", "valid"], aggfunc="first")
    ok = wide["valid"]["empc"].astype(bool) & wide["valid"]["mpc"].astype(bool)
    r = (wide["cost_to_go"]["empc"] / wide["cost_to_go"]["mpc"])[ok]
    return r.groupby(level=[key, "replication", "seed"]).mean().rename("ratio").reset_index()


def calibrate(base: Scenario, store: Path, *, replications: int, lambdas: Sequence[float],
              workers: int, progress: bool = True,
              standin_replications: int | None = None) -> dict[str, Any]:
    """Run (or resume) both sweeps into ``store`` and compute the calibration.

    The stand-in's curve and cost ratios use all its ``standin_replications`` seeds (a
    single car's ratio is spread by its pair: more seeds narrow the band cheaply); the
    paired rates use the seeds both sweeps share, the fleet's ``replications``."""
    s_reps = standin_replications or replications
    explicit, standin = sweeps(base, lambdas, replications, s_reps)
    axis, lam_key = fleet_axis(base), "network.load_lambda"
    for sw in (explicit, standin, mpc_twin(explicit), mpc_twin(standin)):
        run_sweep(sw, store, workers=workers, progress=progress)

    def cars_of(sw: Scenario):
        import pandas as pd

        return pd.concat([load_results(store, x.content_hash, level="car")
                          for x in (sw, mpc_twin(sw))], ignore_index=True)

    ex = load_results(store, explicit.content_hash)
    st = load_results(store, standin.content_hash)
    ex_cars, st_cars = cars_of(explicit), cars_of(standin)
    ex_ratio, st_ratio = cost_ratios(ex_cars, axis), cost_ratios(st_cars, lam_key)
    lam = np.array(sorted(float(x) for x in lambdas))
    curve = [summarise(st[st[lam_key].astype(float) == x]) for x in lam]
    for c, x in zip(curve, lam, strict=True):
        c["cost_ratio"] = mean_ci(st_ratio[st_ratio[lam_key].astype(float) == x]["ratio"]
                                  .to_numpy(dtype=float))
    s_mean = np.array([c["samples_per_tick"].estimate for c in curve])
    s_low = np.array([c["samples_per_tick"].low for c in curve])
    s_high = np.array([c["samples_per_tick"].high for c in curve])
    r_mean = np.array([c["cost_ratio"].estimate for c in curve])
    r_half = np.array([(c["cost_ratio"].high - c["cost_ratio"].low) / 2 for c in curve])
    seeds = sorted(set(int(v) for v in st["seed"].unique())
                   & set(int(v) for v in ex["seed"].unique()))  # common random numbers

    def by_seed(df) -> np.ndarray:
        d = df.set_index("seed")["fleet.edge_samples_per_tick"]
        return np.array([float(d.loc[s]) for s in seeds])

    curves = np.stack([by_seed(st[st[lam_key].astype(float) == x]) for x in lam], axis=1)
    rows = []
    mu = base.network.load_mu
    for v in sorted(float(x) for x in ex[axis].unique()):
        g = ex[ex[axis].astype(float) == v]
        cg = ex_cars[(ex_cars[axis].astype(float) == v) & (ex_cars["controller"] == "empc")]
        s = summarise(g, cg)
        s["cost_ratio"] = mean_ci(ex_ratio[ex_ratio[axis].astype(float) == v]["ratio"]
                                  .to_numpy(dtype=float))
        eq = equivalent_lambda(lam, s_mean, s_low, s_high, s["samples_per_tick"])
        rows.append({"value": v, **{n: x.as_dict() for n, x in s.items()},
                     "lambda_equivalent": eq,
                     "lambda_paired": paired_lambda(lam, curves, by_seed(g)),
                     "represents": _represents(eq, lam, r_mean, r_half, s["cost_ratio"],
                                               mu)})
    net = base.network
    return {"scenario": base.name, "place": base.world.place(), "axis": axis,
            "n_servers": net.n_servers, "latency": net.latency,
            "request_model": net.request_model, "late_requests": net.late_requests,
            "mu": mu, "agent_stagger_s": net.agent_stagger_s, "agent_phase": net.agent_phase,
            "od": base.traffic.od, "duration_s": base.traffic.duration_s,
            "replications": replications, "seeds": [base.seed, base.seed + replications - 1],
            "standin_replications": s_reps,
            "standin": [{"lambda": float(x), **{n: v.as_dict() for n, v in c.items()}}
                        for x, c in zip(lam, curve, strict=True)],
            "explicit": rows}


def _represents(eq: dict[str, Any], lam: np.ndarray, r_mean: np.ndarray, r_half: np.ndarray,
                ratio: Interval, mu: float) -> dict[str, Any]:
    """Whether the stand-in at the equivalent rate represents the flow: not saturated
    (the rate is finite and below mu) and its cost ratio to standard MPC there
    (interpolated, with its 95 % half-width) overlaps the flow's mean car's 95 % interval:
    the same edge help buys the same saving."""
    x = eq["estimate"]
    if eq["censored"] == "above" or not math.isfinite(x) or x >= mu:
        return {"ok": False, "why": "saturated: no background rate below mu starves the "
                                    "stand-in as much", "standin_ratio": math.nan}
    ok_r = ~np.isnan(r_mean)
    if ok_r.sum() < 2 or math.isnan(ratio.estimate):
        return {"ok": False, "why": "no cost ratio to compare", "standin_ratio": math.nan}
    at = float(np.interp(x, lam[ok_r], r_mean[ok_r]))
    half = float(np.interp(x, lam[ok_r], np.nan_to_num(r_half[ok_r])))
    ok = at - half <= ratio.high and at + half >= ratio.low
    why = "" if ok else (f"the stand-in saves {1 - at:.1%} +/- {half:.1%} there, the mean "
                         f"car [{1 - ratio.high:.1%}, {1 - ratio.low:.1%}]")
    return {"ok": bool(ok), "why": why, "standin_ratio": at}


def _fmt(x: float) -> str:
    return "inf" if math.isinf(x) else f"{x:.0f}"


def _label(res: dict[str, Any], v: float) -> str:
    return f"{v:g}/min" if res["axis"] == "traffic.flow_per_min" else f"K={v:g}"


def table(res: dict[str, Any]) -> str:
    """The calibration as a fixed-width text table."""
    flows = res["axis"] == "traffic.flow_per_min"
    what = (f"flows of cars (od = {res['od']}, entering during {res['duration_s']:g} s)"
            if flows else f"K cars {res['agent_stagger_s']} s apart")
    head = (f"{what} on {res['n_servers']} servers ({res['place']}, delta{res['latency']}, "
            f"request model {res['request_model']}, late work {res['late_requests']}, "
            f"mu = {res['mu']:.0f}/s, {res['agent_phase']} phases), {res['replications']} "
            f"replications, seeds {res['seeds'][0]}-{res['seeds'][1]}; 95 % intervals; every "
            "car counts")
    lines = [head, "",
             f"{'flow':>9} {'cars':>5} {'on road':>8} {'mean car samples/tick':>22} "
             f"{'car 0':>6} {'mean car E-MPC/MPC':>20} {'car PoF':>7}  {'lambda, paired':>18}"
             f"  {'lambda, bands':>18}  stand-in represents it?"]
    for r in res["explicit"]:
        sp, c, eq, pr = (r["samples_per_tick"], r["cost_ratio"], r["lambda_equivalent"],
                         r["lambda_paired"])
        note = {"below": " (at or above lambda = 0)",
                "above": " (beyond the grid: saturated)"}.get(eq["censored"] or "", "")
        if pr["censored_high"]:
            note += f" ({pr['censored_high']} seeds beyond the grid)"
        paired = (f"{pr['estimate']:5.0f} [{pr['low']:4.0f}, {pr['high']:4.0f}]"
                  if pr["low"] == pr["low"] else f"{pr['estimate']:5.0f} [   -,    -]")
        road = r.get("on_road", {}).get("estimate", math.nan)
        rep = r["represents"]
        verdict = "yes" if rep["ok"] else f"no: {rep['why']}"
        lines.append(
            f"{_label(res, r['value']):>9} {r['cars']['estimate']:5.1f} {road:8.1f} "
            f"{sp['estimate']:7.1f} [{sp['low']:6.1f}, {sp['high']:6.1f}] "
            f"{r['car0_samples_per_tick']['estimate']:6.1f} "
            f"{c['estimate']:6.3f} [{c['low']:5.3f}, {c['high']:5.3f}] "
            f"{r['pof']['estimate']:7.2f}  {paired:>18}  {_fmt(eq['estimate']):>5} "
            f"[{_fmt(eq['low'])}, {_fmt(eq['high'])}]{note}  {verdict}")
    lines += ["", "cars: cars an episode; on road: cars driving at once (car-seconds over "
              "the time from the first entry to the last exit); lambda, paired: the "
              "equivalent rate seed by seed (same seeds in both sweeps), mean and 95 % "
              "t-interval; lambda, bands: where the stand-in's mean curve meets the mean "
              "car's, and every rate at which its 95 % band meets the mean car's interval; "
              "E-MPC/MPC: a car's cost-to-go under E-MPC over its cost alone under standard "
              "MPC (same route, same local samples), the mean over the cars that reached under "
              "both; represents: the stand-in is not saturated there and its ratio there "
              "overlaps the mean car's"]
    lines += ["", "stand-in: one car of the same kind alone with background (lambda, mu), "
              f"{res.get('standin_replications', res['replications'])} replications",
              f"{'lambda':>7} {'rho':>5} {'edge samples/tick':>22} {'E-MPC/MPC':>22}"]
    for s in res["standin"]:
        sp, c = s["samples_per_tick"], s["cost_ratio"]
        lines.append(f"{s['lambda']:7.0f} {s['lambda'] / res['mu']:5.2f} "
                     f"{sp['estimate']:7.1f} [{sp['low']:6.1f}, {sp['high']:6.1f}] "
                     f"{c['estimate']:8.3f} [{c['low']:5.3f}, {c['high']:5.3f}]")
    return "\n".join(lines)


def figure(res: dict[str, Any]):
    """(a) The stand-in's samples per tick against lambda with each K's level; (b) the
    equivalent lambda against K."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.5, 4.2), layout="constrained")
    ax, bx = fig.subplots(1, 2)
    lam = np.array([s["lambda"] for s in res["standin"]])
    sp = [s["samples_per_tick"] for s in res["standin"]]
    ax.fill_between(lam, [s["low"] for s in sp], [s["high"] for s in sp], alpha=0.25,
                    color="C0", label="stand-in, 95 % band")
    ax.plot(lam, [s["estimate"] for s in sp], "o-", color="C0", label="stand-in mean")
    levels = [(r["samples_per_tick"]["estimate"], _label(res, r["value"]))
              for r in res["explicit"]]
    for j, (y, _) in enumerate(levels):
        ax.axhline(y, color=f"C{1 + j % 9}", lw=0.9, ls="--")
    # levels closer than a label's height share one label ("30/min, 60/min")
    span = max(1e-9, float(np.nanmax([s["high"] for s in sp] + [y for y, _ in levels])))
    groups: list[list[tuple[float, str]]] = []
    for y, text in sorted(levels, key=lambda t: t[0]):
        if groups and abs(y - groups[-1][-1][0]) < 0.04 * span:
            groups[-1].append((y, text))
        else:
            groups.append([(y, text)])
    for g in groups:
        ax.annotate(", ".join(t for _, t in g), (lam[-1], max(y for y, _ in g)),
                    fontsize=8, ha="right", va="bottom")
    ax.set_xlabel(f"background arrival rate lambda per server (1/s), mu = {res['mu']:.0f}/s")
    ax.set_ylabel("mean car: edge samples per tick")
    ax.set_title("(a) stand-in against the fleet")
    ax.legend(fontsize=8)
    ks = np.array([r["value"] for r in res["explicit"]])
    top = res["mu"]
    for key, label, shift, fmt in (("lambda_paired", "paired by seed (95 % t)", 1.0, "o-"),
                                   ("lambda_equivalent", "from the bands (95 %)", 1.08,
                                    "s--")):
        eq = [r[key] for r in res["explicit"]]
        est = np.array([min(e["estimate"], top) for e in eq])
        lo = np.array([min(e["low"], top) if e["low"] == e["low"] else e["estimate"]
                       for e in eq])
        hi = np.array([min(e["high"], top) if e["high"] == e["high"] else e["estimate"]
                       for e in eq])
        bx.errorbar(ks * shift, est, yerr=[est - lo, hi - est], fmt=fmt, capsize=3,
                    label=label, ms=4)
    bx.axhline(top, color="grey", lw=0.8, ls=":", label="mu (saturation)")
    bx.set_xscale("log", base=2 if res["axis"] == "network.agents" else 10)
    bx.set_xlabel("cars entering per minute" if res["axis"] == "traffic.flow_per_min"
                  else "explicit cars K")
    bx.set_ylabel("equivalent lambda per server (1/s)")
    bx.set_title(f"(b) the fleet on {res['n_servers']} servers behaves like lambda = ...")
    bx.legend(fontsize=8)
    fig.suptitle(f"M/M/1 stand-in calibrated against real traffic: {res['place']}, "
                 f"delta{res['latency']}, {res['replications']} replications (stand-in "
                 f"{res.get('standin_replications', res['replications'])})", fontsize=10)
    return fig


def main(argv: Sequence[str] | None = None) -> int:
    """Run the calibration and print its table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenario", nargs="?", type=Path, default=DEFAULT_SCENARIO)
    p.add_argument("--replications", type=int, default=None,
                   help="episodes per cell (default: the scenario's sweep.replications)")
    p.add_argument("--standin-replications", type=int, default=None, metavar="R",
                   help="episodes per stand-in rate (default: --replications; the first "
                        "--replications seeds are shared with the fleet for the paired "
                        "rate)")
    p.add_argument("--lambdas", default=None,
                   help="comma-separated stand-in rates, 1/s (default: fractions "
                        + ", ".join(f"{f:g}" for f in DEFAULT_FRACTIONS) + " of mu)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. network.request_model=anytime")
    p.add_argument("--store", type=Path, default=None,
                   help="result store (default: a temporary file, removed at the end)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--table", type=Path, default=None, help="also write the table here")
    p.add_argument("-o", "--output", type=Path, default=None, help="write the figure here")
    args = p.parse_args(argv)
    try:
        base = load_scenario(args.scenario)
        if args.set:
            base = base.with_overrides(working_dir_overrides(args.set))
        reps = args.replications or (base.sweep.replications if base.sweep else 10)
        if reps < 2:
            raise ConfigError(f"--replications: {reps} is not allowed; allowed: >= 2")
        s_reps = args.standin_replications or reps
        if s_reps < reps:
            raise ConfigError(f"--standin-replications: {s_reps} is not allowed; allowed: "
                              f"at least --replications ({reps})")
        mu = base.network.load_mu
        lambdas = ([float(x) for x in args.lambdas.split(",")] if args.lambdas
                   else [f * mu for f in DEFAULT_FRACTIONS])
        if any(not (0.0 <= x < 1e6) for x in lambdas) or len(lambdas) < 2:
            raise ConfigError(f"--lambdas: {args.lambdas!r} is not allowed; allowed: at "
                              "least two rates in [0, 1e6)")
        with tempfile.TemporaryDirectory() as tmp:
            store = args.store or Path(tmp) / "calibration.db"
            res = calibrate(base, store, replications=reps, lambdas=lambdas,
                            workers=args.workers, progress=not args.json,
                            standin_replications=s_reps)
    except ConfigError as exc:
        print(f"calibrate_standin: {exc}", file=sys.stderr)
        return 2
    text = table(res)
    if args.json:
        print(json.dumps(res, allow_nan=True))
    else:
        print(text)
    if args.table:
        with atomic_path(args.table) as tmp_path:
            tmp_path.write_text(text + "\n")
    if args.output:
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        fig = figure(res)
        FigureCanvasAgg(fig)
        with atomic_path(args.output) as tmp_path:
            fig.savefig(tmp_path, format="png", dpi=130)
        if not args.json:
            print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    from emcsim.commands import script_main

    raise SystemExit(script_main("calibrate_standin", main))
