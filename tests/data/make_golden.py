"""Write ``golden_anytime.json``: E-MPC records of the existing scenarios before request models.

Each case stores the cell's whole scenario (the scenario files have changed since). The
file was written once by this script at commit d241285 (the last commit before
``network.request_model``, ``network.request_samples`` and ``network.agent_phase`` existed).
``tests/test_request_models.py`` checks that ``request_model = "anytime"`` with an
unbounded budget (and ``agent_phase = "locked"`` for several agents) still gives these
records bit for bit. Run it again only to extend the set of cases, from that commit.

Issue 19 made a stagger shorter than one car length at the car's speed impossible: the one
case that had one (0.0533 s, 0.107 m apart) was recomputed with 0.2533 s at commit 1f91bde
(whose records equal d241285's on every other case).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from emcsim import load_scenario, run_episode

ROOT = Path(__file__).resolve().parents[2]

#: (scenario file, cell indices, extra overrides, seeds)
CASES = [
    ("compute_capacity.toml", [1, 5, 11], {}, [0, 1]),
    ("latency.toml", [0, 1, 2, 3, 6], {}, [0, 1]),
    ("density.toml", [3, 15], {}, [0]),
    ("availability.toml", [2, 9], {}, [0]),
    ("multi_agent.toml", [0, 22, 40, 71, 80], {}, [0, 1]),
    ("multi_agent.toml", [3, 40], {"network.discipline": "ps"}, [0]),
    ("multi_agent.toml", [3, 40], {"network.discipline": "priority"}, [0]),
    ("multi_agent_explicit.toml", [1, 2, 3], {"mpc.max_ticks": 400}, [0]),
    ("multi_agent_explicit.toml", [2], {"mpc.max_ticks": 300, "network.discipline": "ps"}, [0]),
    ("multi_agent_explicit.toml", [2], {"mpc.max_ticks": 300, "network.agent_stagger_s": 0.2533},
     [0]),
    ("sensing_icy.toml", [0], {}, [0]),
    ("sensing_mud.toml", [1], {}, [0]),
    ("latency.toml", [0], {"prior.mode": "laplace"}, [0]),
    ("multi_agent_explicit.toml", [1], {"prior.mode": "laplace", "mpc.max_ticks": 300}, [0]),
]


def _digest(tr) -> str:
    h = hashlib.sha256()
    for a in (tr.poses, tr.chosen, tr.step_cost, tr.replies_per_tick):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def main() -> None:
    out = []
    for name, cells, extra, seeds in CASES:
        sc = load_scenario(ROOT / "scenarios" / name)
        grid = sc.cells()
        for ci in cells:
            over, _ = grid[ci]
            cell = sc.cell({**over, **extra})
            for seed in seeds:
                r = run_episode(cell, seed=sc.seed + seed, controller="empc", trace=True)
                rec = r.record()
                rec.pop("scenario_hash")
                out.append({"file": name, "cell": ci, "overrides": {**over, **extra},
                            "scenario": cell.to_dict(), "seed": sc.seed + seed, "record": rec,
                            "trace": _digest(r.trace)})
    text = json.dumps(out, indent=1, sort_keys=True, allow_nan=True)
    (Path(__file__).parent / "golden_anytime.json").write_text(text + "\n")
    print(len(out), "records")


if __name__ == "__main__":
    main()
