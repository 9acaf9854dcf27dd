# %% [markdown]
# # From a scenario to a DataFrame, a plot and a capacity plan
#
# A script in notebook form: the `# %%` cells open as a notebook in VS Code, Spyder or
# Jupytext (`jupytext --to notebook first_plan.py`), and it runs as a script too:
#
#     python examples/first_plan.py --out results/example
#
# It sweeps the number of edge servers N on map 160 under two background loads, reads the
# episodes as a pandas DataFrame and as an xarray Dataset, draws E-MPC's cost-to-go against
# N, and plans the fewest servers that keep E-MPC's mean cost below 0.9 x standard MPC's.
# The defaults are small (a minute or two on a laptop); raise `--replications` for real
# answers. The test suite runs it with `--quick`.

# %%
from __future__ import annotations

import argparse
from pathlib import Path

from emcsim import Scenario, load_results, plan_capacity, run_sweep
from emcsim.plots.mapview import save_figure
from emcsim.plots.metric import metric_plot

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--out", type=Path, default=Path("results/example"),
                    help="folder for the store and the figures")
parser.add_argument("--replications", type=int, default=6, help="episodes per cell")
parser.add_argument("--quick", action="store_true",
                    help="the test suite's size: two values of N, two replications")
args, _ = parser.parse_known_args()
out = args.out
out.mkdir(parents=True, exist_ok=True)
reps = 2 if args.quick else args.replications

# %% [markdown]
# ## 1. A scenario with a sweep
#
# The same dotted keys as a TOML file (`emcsim config show` prints any scenario this way).

# %%
scenario = Scenario.from_dict({
    "name": "example_servers",
    "mpc": {"max_ticks": 1000},
    "network": {"capacities": [10, 20]},
    "sweep": {"replications": reps, "axes": {
        "network.n_servers": [1, 8] if args.quick else [1, 4, 8, 16],
        "network.load_lambda,network.load_mu": [[0, 1], [50, 300]],
    }},
})
print(len(scenario.cells()), "cells x", reps, "replications x 2 controllers")

# %% [markdown]
# ## 2. Run it into a result store, read it back

# %%
if __name__ == "__main__":  # workers are spawned processes
    summary = run_sweep(scenario, out / "example.db", workers=0, progress=False)
    df = summary.to_frame()                  # pandas: one row per episode
    ds = load_results(out / "example.db", summary.scenario_hash, as_="xarray")
    print(df.shape, dict(ds.sizes))
    print(df.groupby(["network.n_servers", "controller"])["cost_to_go"].mean().round(1))

# %% [markdown]
# ## 3. A plot: cost-to-go against N, one line per load

# %%
if __name__ == "__main__":
    fig = metric_plot(df, "network.n_servers", "cost_to_go",
                      hue="network.load_lambda,network.load_mu")
    save_figure(fig, out / "cost_vs_servers.png")
    print("wrote", out / "cost_vs_servers.png")

# %% [markdown]
# ## 4. A capacity plan
#
# Per load, the fewest N at which E-MPC's mean cost-to-go is at most 0.9 x standard MPC's
# (decided with 95 % confidence, adding replications where a cell is close; a cell still
# undecided at the cap says so).

# %%
if __name__ == "__main__":
    plan = plan_capacity(scenario, max_cost=None, max_pof=None, relative_cost=0.9,
                         replications=reps, max_replications=(2 if args.quick else 8) * reps)
    print(plan.table())
    cells = plan.to_frame()
    print(cells[["label", "n_servers", "decision", "cost", "limit"]].to_string(index=False))
