"""Empirical E[min of M samples] against the order-statistics formulas of paper IV-A.

Two cost tables over a library of ``K`` primitives, sampled with the engine's
uniform sampler (:func:`emcsim.control.sampling.uniform_indices`) fed with the
agent's named stream ``("agent", 0)``:

* uniform: ``c_j = c_min + (c_max - c_min) j / (K - 1)``; theory
  ``(c_max - c_min) / (M + 1) + c_min`` (the K-point grid adds a bias of at
  most ``(c_max - c_min) / (K - 1)``);
* corridor: a fraction ``gamma`` of the entries cost ``c_min``, the rest
  ``c_max``; theory ``(1 - gamma)^M c_max + (1 - (1 - gamma)^M) c_min``.

For each replication the same ``max_m`` draws give the minimum of the first
``M`` for every ``M`` (common random numbers along the curve).

Usage::

    python -m analysis.theory_sampling -o out/theory_sampling.png
    python -m analysis.theory_sampling --reps 2000 --json
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from emcsim.atomic import atomic_path
from emcsim.control.sampling import uniform_indices
from emcsim.rng import stream

C_MIN = 1.0
C_MAX = 2.0
TABLE_M = (1, 2, 5, 10, 20, 50, 100, 200)


def uniform_table(K: int, c_min: float = C_MIN, c_max: float = C_MAX) -> np.ndarray:  # noqa: N803
    """Costs spread evenly over ``[c_min, c_max]``, shape (K,)."""
    return c_min + (c_max - c_min) * np.arange(K) / (K - 1)


def corridor_table(K: int, gamma: float, c_min: float = C_MIN,  # noqa: N803
                   c_max: float = C_MAX) -> np.ndarray:
    """``round(gamma K)`` entries at ``c_min`` (the first ones), the rest at ``c_max``."""
    table = np.full(K, c_max)
    table[: round(gamma * K)] = c_min
    return table


def theory_uniform(M: np.ndarray, c_min: float = C_MIN,  # noqa: N803
                   c_max: float = C_MAX) -> np.ndarray:
    """Paper eq. (1): ``(c_max - c_min) / (M + 1) + c_min``."""
    return (c_max - c_min) / (np.asarray(M, dtype=float) + 1.0) + c_min


def exact_uniform_grid(M: np.ndarray, K: int, c_min: float = C_MIN,  # noqa: N803
                       c_max: float = C_MAX) -> np.ndarray:
    """Exact E[min of M] for the K-point uniform table (no continuum approximation).

    ``c_min + (c_max - c_min) / (K - 1) * sum_{j=1}^{K-1} ((K - j) / K)^M``.
    """
    j = np.arange(1, K, dtype=float)
    tail = (((K - j) / K)[None, :] ** np.asarray(M, dtype=float)[:, None]).sum(axis=1)
    return c_min + (c_max - c_min) / (K - 1) * tail


def theory_corridor(M: np.ndarray, gamma: float, c_min: float = C_MIN,  # noqa: N803
                    c_max: float = C_MAX) -> np.ndarray:
    """Paper IV-A corridor case: ``(1-gamma)^M c_max + (1 - (1-gamma)^M) c_min``."""
    p = (1.0 - gamma) ** np.asarray(M, dtype=float)
    return p * c_max + (1.0 - p) * c_min


def empirical_min_curves(tables: Sequence[np.ndarray], max_m: int, reps: int, seed: int,
                         chunk: int = 4096) -> list[tuple[np.ndarray, np.ndarray]]:
    """Mean and standard error of the running minimum, for M = 1..max_m.

    Parameters
    ----------
    tables : sequence of ndarray, each shape (K,)
        Cost tables of one library size; all see the same sampled indices.
    max_m : int
        Largest number of samples.
    reps : int
        Replications.
    seed : int
        Root seed of the ``("agent", 0)`` stream.
    chunk : int
        Replications per block (bounds memory).

    Returns
    -------
    list of (mean, se), each ndarray of shape (max_m,)
    """
    k = len(tables[0])
    rng = stream(seed, "agent", 0)
    s1 = [np.zeros(max_m) for _ in tables]
    s2 = [np.zeros(max_m) for _ in tables]
    done = 0
    while done < reps:
        n = min(chunk, reps - done)
        idx = uniform_indices(rng.random((n, max_m)), k)
        for t, table in enumerate(tables):
            run = np.minimum.accumulate(table[idx], axis=1)
            s1[t] += run.sum(axis=0)
            s2[t] += (run * run).sum(axis=0)
        done += n
    out = []
    for a, b in zip(s1, s2, strict=True):
        mean = a / reps
        var = np.maximum(b / reps - mean * mean, 0.0) * reps / max(reps - 1, 1)
        out.append((mean, np.sqrt(var / reps)))
    return out


def compute(reps: int, K: int = 1000, gamma: float = 0.1, max_m: int = 200,  # noqa: N803
            seed: int = 0) -> dict[str, Any]:
    """Both curves and both theories, as plain lists (JSON-ready)."""
    m = np.arange(1, max_m + 1)
    (u_mean, u_se), (c_mean, c_se) = empirical_min_curves(
        [uniform_table(K), corridor_table(K, gamma)], max_m, reps, seed)
    return {
        "K": K, "gamma": gamma, "reps": reps, "seed": seed, "c_min": C_MIN, "c_max": C_MAX,
        "discretisation_bias_bound": (C_MAX - C_MIN) / (K - 1),
        "M": m.tolist(),
        "uniform": {"mean": u_mean.tolist(), "se": u_se.tolist(),
                    "theory": theory_uniform(m).tolist(),
                    "grid": exact_uniform_grid(m, K).tolist()},
        "corridor": {"mean": c_mean.tolist(), "se": c_se.tolist(),
                     "theory": theory_corridor(m, gamma).tolist()},
    }


def figure(res: dict[str, Any]) -> Figure:
    """Two panels: uniform and corridor, empirical (with 2 SE band) and theory."""
    fig = Figure(figsize=(10, 4), layout="constrained")
    FigureCanvasAgg(fig)
    m = np.array(res["M"])
    panels = (("uniform", "uniform costs\n"
                          r"$(c_{max}-c_{min})/(M+1)+c_{min}$"),
              ("corridor", f"corridor, $\\gamma$ = {res['gamma']}\n"
                           r"$(1-\gamma)^M c_{max}+(1-(1-\gamma)^M)\,c_{min}$"))
    for i, (key, title) in enumerate(panels):
        ax = fig.add_subplot(1, 2, i + 1)
        mean, se = np.array(res[key]["mean"]), np.array(res[key]["se"])
        ax.fill_between(m, mean - 2 * se, mean + 2 * se, color="C0", alpha=0.25, lw=0,
                        label="empirical +/- 2 SE")
        ax.plot(m, mean, "o", ms=2.5, color="C0", label=f"empirical ({res['reps']} reps)")
        ax.plot(m, res[key]["theory"], "-", color="C3", lw=1.2, label="theory (paper IV-A)")
        ax.set_xscale("log")
        ax.set_xlabel("M (samples)")
        ax.set_ylabel("E[min cost]")
        ax.set_title(title, fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"Expected best of M uniform samples, K = {res['K']}")
    return fig


def save_png(fig: Figure, path: str | Path) -> None:
    """Write a figure as PNG atomically (temp file in the same folder + os.replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)


def _z(mean: float, ref: float, se: float) -> str:
    """The z-score as text; ``-`` when every replication gave the same minimum."""
    return f"{(mean - ref) / se:6.2f}" if se > 0 else f"{'-':>6}"


def _positive(text: str) -> int:
    v = int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive integer")
    return v


def main(argv: Sequence[str] | None = None) -> int:
    """Compute the curves, print a table (or JSON), optionally write the PNG."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default=None, help="PNG file to write")
    ap.add_argument("--reps", type=_positive, default=20_000, help="replications per M")
    ap.add_argument("--K", type=_positive, default=1000, help="library size (>= 2)")
    ap.add_argument("--gamma", type=float, default=0.1, help="corridor fraction in (0, 1)")
    ap.add_argument("--max-m", type=_positive, default=200, help="largest M")
    ap.add_argument("--seed", type=int, default=0, help="root seed (>= 0)")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args(argv)
    if args.K < 2:
        ap.error("--K: must be at least 2")
    if not 0.0 < args.gamma < 1.0:
        ap.error("--gamma: must lie in (0, 1)")
    if args.seed < 0:
        ap.error("--seed: must be >= 0")
    res = compute(args.reps, args.K, args.gamma, args.max_m, args.seed)
    if args.output is not None:
        save_png(figure(res), args.output)
    if args.json:
        json.dump(res, sys.stdout)
        sys.stdout.write("\n")
        return 0
    print(f"K = {res['K']}, gamma = {res['gamma']}, reps = {res['reps']}, "
          f"c in [{C_MIN}, {C_MAX}]; K-grid bias of the uniform theory <= "
          f"{res['discretisation_bias_bound']:.2e}")
    print("z = (empirical - reference) / SE; the uniform reference is the exact K-grid value")
    print(f"{'M':>4} {'uniform':>9} {'theory':>9} {'K-grid':>9} {'z':>6}   "
          f"{'corridor':>9} {'theory':>9} {'z':>6}")
    for mm in (x for x in TABLE_M if x <= args.max_m):
        i = mm - 1
        u, c = res["uniform"], res["corridor"]
        zu = _z(u["mean"][i], u["grid"][i], u["se"][i])
        zc = _z(c["mean"][i], c["theory"][i], c["se"][i])
        print(f"{mm:>4} {u['mean'][i]:9.5f} {u['theory'][i]:9.5f} {u['grid'][i]:9.5f} {zu}"
              f"   {c['mean'][i]:9.5f} {c['theory'][i]:9.5f} {zc}")
    if args.output is not None:
        print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    from emcsim.commands import script_main

    raise SystemExit(script_main("theory_sampling", main))
