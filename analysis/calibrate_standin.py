"""How good is the M/M/1 stand-in for other cars? Calibrate it against explicit agents.

The paper (IV-E, V-B5) loads every edge server with M/M/1 background jobs (lambda, mu) as a
stand-in for the other agents. This script measures, on the scenario's map and servers,

1. **explicit cars**: K agents driving at once (the scenario's ``network.agents`` axis,
   default ``scenarios/multi_agent_explicit.toml``: K = 1 ... 64 on 20 servers under delta1,
   requests that are M/M/1 customers at mu = 500/s), recording for the tagged car 0 the
   in-time replies and edge samples per tick and its cost-to-go, with 95 % intervals;
2. **the stand-in**: car 0 alone with background load lambda at the same mu, over a grid of
   lambda;
3. for each K, the **equivalent lambda**: where the stand-in's edge samples per tick equal
   the K cars' (linear interpolation on the stand-in's means, made non-increasing), with an
   interval: every lambda at which the stand-in's 95 % band meets the K cars' 95 % interval.

Both sweeps run on the same seeds (common random numbers: car 0's local samples, the
placement and capacities are the same in every cell) and go to one result store, so a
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
from emcsim.validation import parse_overrides

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SCENARIO = ROOT / "scenarios" / "multi_agent_explicit.toml"
#: background arrival rates of the stand-in, as fractions of mu
DEFAULT_FRACTIONS = (0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95)


def sweeps(base: Scenario, lambdas: Sequence[float], replications: int
           ) -> tuple[Scenario, Scenario]:
    """The explicit-agent sweep (the scenario's own ``network.agents`` axis) and the
    stand-in sweep (one agent, ``network.load_lambda`` over ``lambdas``), E-MPC only."""
    if base.sweep is None or not any(k == "network.agents" for k, _ in base.sweep.axes):
        raise ConfigError("sweep.axes: the scenario needs a 'network.agents' axis")
    agents = dict(base.sweep.axes)["network.agents"]
    explicit = dataclasses.replace(base, name=f"{base.name}-explicit", sweep=SweepConfig(
        axes=(("network.agents", tuple(agents)),), replications=replications,
        controllers=("empc",)))
    one = dataclasses.replace(base, sweep=None).with_overrides({"network.agents": 1})
    standin = dataclasses.replace(one, name=f"{base.name}-standin", sweep=SweepConfig(
        axes=(("network.load_lambda", tuple(float(x) for x in lambdas)),),
        replications=replications, controllers=("empc",)))
    return explicit, standin


def per_tick(df, column: str) -> np.ndarray:
    """``column`` divided by the episode's ticks, per episode."""
    return (df[column] / df["ticks"]).to_numpy(dtype=float)


def summarise(df) -> dict[str, Interval]:
    """Car 0's edge samples and in-time replies per tick (every episode), cost-to-go
    (valid episodes) and probability of failure."""
    valid = df[df["valid"].astype(bool)]
    return {"samples_per_tick": mean_ci(per_tick(df, "edge_samples")),
            "replies_per_tick": mean_ci(per_tick(df, "replies_in_time")),
            "cost_to_go": mean_ci(valid["cost_to_go"].to_numpy(dtype=float)),
            "pof": wilson(int((~df["valid"].astype(bool)).sum()), len(df))}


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
        t-interval (``estimate``, ``low``, ``high``).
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
    iv = mean_ci(rates)
    return {"estimate": iv.estimate, "low": iv.low, "high": iv.high, "per_seed": rates,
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


def calibrate(base: Scenario, store: Path, *, replications: int, lambdas: Sequence[float],
              workers: int, progress: bool = True) -> dict[str, Any]:
    """Run (or resume) both sweeps into ``store`` and compute the calibration."""
    explicit, standin = sweeps(base, lambdas, replications)
    run_sweep(explicit, store, workers=workers, progress=progress)
    run_sweep(standin, store, workers=workers, progress=progress)
    ex = load_results(store, explicit.content_hash)
    st = load_results(store, standin.content_hash)
    lam = np.array(sorted(float(x) for x in lambdas))
    curve = [summarise(st[st["network.load_lambda"].astype(float) == x]) for x in lam]
    s_mean = np.array([c["samples_per_tick"].estimate for c in curve])
    s_low = np.array([c["samples_per_tick"].low for c in curve])
    s_high = np.array([c["samples_per_tick"].high for c in curve])
    seeds = sorted(int(v) for v in st["seed"].unique())

    def by_seed(df) -> np.ndarray:
        d = df.assign(spt=per_tick(df, "edge_samples")).set_index("seed")["spt"]
        return np.array([float(d.loc[s]) for s in seeds])

    curves = np.stack([by_seed(st[st["network.load_lambda"].astype(float) == x])
                       for x in lam], axis=1)
    rows = []
    for k in sorted(int(v) for v in ex["network.agents"].unique()):
        g = ex[ex["network.agents"].astype(int) == k]
        s = summarise(g)
        rows.append({"agents": k, **{n: v.as_dict() for n, v in s.items()},
                     "lambda_equivalent": equivalent_lambda(lam, s_mean, s_low, s_high,
                                                            s["samples_per_tick"]),
                     "lambda_paired": paired_lambda(lam, curves, by_seed(g))})
    net = base.network
    return {"scenario": base.name, "map_id": base.world.map_id, "n_servers": net.n_servers,
            "latency": net.latency, "request_model": net.request_model, "mu": net.load_mu,
            "agent_stagger_s": net.agent_stagger_s, "agent_phase": net.agent_phase,
            "replications": replications, "seeds": [base.seed, base.seed + replications - 1],
            "standin": [{"lambda": float(x), **{n: v.as_dict() for n, v in c.items()}}
                        for x, c in zip(lam, curve, strict=True)],
            "explicit": rows}


def _fmt(x: float) -> str:
    return "inf" if math.isinf(x) else f"{x:.0f}"


def table(res: dict[str, Any]) -> str:
    """The calibration as a fixed-width text table."""
    head = (f"K cars on {res['n_servers']} servers (map {res['map_id']}, delta{res['latency']},"
            f" request model {res['request_model']}, mu = {res['mu']:.0f}/s, cars "
            f"{res['agent_stagger_s']} s apart, {res['agent_phase']} phases), "
            f"{res['replications']} replications, seeds {res['seeds'][0]}-{res['seeds'][1]};"
            " 95 % intervals")
    lines = [head, "",
             f"{'K':>3} {'replies/tick':>20} {'edge samples/tick':>22} {'cost-to-go':>24} "
             f"{'PoF':>6}  {'lambda, paired':>18}  {'lambda, bands':>18}"]
    for r in res["explicit"]:
        rp, sp, c, eq, pr = (r["replies_per_tick"], r["samples_per_tick"], r["cost_to_go"],
                             r["lambda_equivalent"], r["lambda_paired"])
        note = {"below": " (at or above lambda = 0)",
                "above": " (beyond the grid: saturated)"}.get(eq["censored"] or "", "")
        if pr["censored_high"]:
            note += f" ({pr['censored_high']} seeds beyond the grid)"
        paired = (f"{pr['estimate']:5.0f} [{pr['low']:4.0f}, {pr['high']:4.0f}]"
                  if pr["low"] == pr["low"] else f"{pr['estimate']:5.0f} [   -,    -]")
        lines.append(
            f"{r['agents']:>3} {rp['estimate']:6.2f} [{rp['low']:5.2f}, {rp['high']:5.2f}] "
            f"{sp['estimate']:7.1f} [{sp['low']:6.1f}, {sp['high']:6.1f}] "
            f"{c['estimate']:7.0f} [{c['low']:6.0f}, {c['high']:6.0f}] "
            f"{r['pof']['estimate']:6.2f}  {paired:>18}  {_fmt(eq['estimate']):>5} "
            f"[{_fmt(eq['low'])}, {_fmt(eq['high'])}]{note}")
    lines += ["", "lambda, paired: the equivalent rate seed by seed (same seeds in both "
              "sweeps), mean and 95 % t-interval; lambda, bands: where the stand-in's mean "
              "curve meets the cars' mean, and every rate at which its 95 % band meets the "
              "cars' interval"]
    lines += ["", "stand-in: car 0 alone with background (lambda, mu)",
              f"{'lambda':>7} {'rho':>5} {'edge samples/tick':>22} {'cost-to-go':>24}"]
    for s in res["standin"]:
        sp, c = s["samples_per_tick"], s["cost_to_go"]
        lines.append(f"{s['lambda']:7.0f} {s['lambda'] / res['mu']:5.2f} "
                     f"{sp['estimate']:7.1f} [{sp['low']:6.1f}, {sp['high']:6.1f}] "
                     f"{c['estimate']:7.0f} [{c['low']:6.0f}, {c['high']:6.0f}]")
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
    for j, r in enumerate(res["explicit"]):
        y = r["samples_per_tick"]["estimate"]
        ax.axhline(y, color=f"C{1 + j % 9}", lw=0.9, ls="--")
        ax.annotate(f"K={r['agents']}", (lam[-1], y), fontsize=7, ha="right", va="bottom")
    ax.set_xlabel(f"background arrival rate lambda per server (1/s), mu = {res['mu']:.0f}/s")
    ax.set_ylabel("car 0: edge samples per tick")
    ax.set_title("(a) stand-in against K explicit cars")
    ax.legend(fontsize=8)
    ks = np.array([r["agents"] for r in res["explicit"]])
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
    bx.set_xscale("log", base=2)
    bx.set_xlabel("explicit cars K")
    bx.set_ylabel("equivalent lambda per server (1/s)")
    bx.set_title(f"(b) K cars on {res['n_servers']} servers behave like lambda = ...")
    bx.legend(fontsize=8)
    fig.suptitle(f"M/M/1 stand-in calibrated against explicit cars: map {res['map_id']}, "
                 f"delta{res['latency']}, {res['replications']} replications", fontsize=10)
    return fig


def main(argv: Sequence[str] | None = None) -> int:
    """Run the calibration and print its table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenario", nargs="?", type=Path, default=DEFAULT_SCENARIO)
    p.add_argument("--replications", type=int, default=None,
                   help="episodes per cell (default: the scenario's sweep.replications)")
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
            base = base.with_overrides(parse_overrides(args.set))
        reps = args.replications or (base.sweep.replications if base.sweep else 10)
        if reps < 2:
            raise ConfigError(f"--replications: {reps} is not allowed; allowed: >= 2")
        mu = base.network.load_mu
        lambdas = ([float(x) for x in args.lambdas.split(",")] if args.lambdas
                   else [f * mu for f in DEFAULT_FRACTIONS])
        if any(not (0.0 <= x < 1e6) for x in lambdas) or len(lambdas) < 2:
            raise ConfigError(f"--lambdas: {args.lambdas!r} is not allowed; allowed: at "
                              "least two rates in [0, 1e6)")
        with tempfile.TemporaryDirectory() as tmp:
            store = args.store or Path(tmp) / "calibration.db"
            res = calibrate(base, store, replications=reps, lambdas=lambdas,
                            workers=args.workers, progress=not args.json)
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
    raise SystemExit(main())
