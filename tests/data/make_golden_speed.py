"""Write ``golden_speed.json``: records of the code before the speed work (issue 12).

The speed work (merged events, per-cell coverage, fused kernels, the lane-batched
engine) must leave every record bit-identical. ``golden_anytime.json`` covers the anytime
model of the scenario files; this set adds what it does not reach: standard MPC, the mm1
and mm1_virtual request models, processor sharing and priority under both models, sample
budgets, random phases with several agents, the Laplace and history priors, localized
sensing with edge servers, the ideal channel, availability below 1 and a fleet without
servers. Written once by this script at commit 95fc927 (before the speed work);
``tests/test_speed_equivalence.py`` checks the records and trace digests. Run it again only
to extend the set of cases, from that commit (``git worktree add /tmp/base 95fc927``, then
``PYTHONPATH=/tmp/base python tests/data/make_golden_speed.py``).

Issue 19 made a stagger shorter than one car length (0.05 map units) at the car's speed
impossible: the ten cases of several agents that had one (0, 0.05 or 0.1 s) were recomputed
with 0.25 s (0.3 s for the phase-locked case) at commit 1f91bde, whose records equal
95fc927's on every other case.
"""

from __future__ import annotations

import hashlib
import json
import math
import tempfile
from pathlib import Path

import numpy as np

from emcsim import Scenario, run_episode

#: The bench's W1: map 160, 20 uniformly placed servers, c_i in {5, 10, 20, 40}, delta1.
W1 = {"network.n_servers": 20, "network.capacities": [5, 10, 20, 40], "network.latency": 1,
      "network.placement": "uniform"}
LOAD = {"network.load_lambda": 50.0, "network.load_mu": 300.0}
MULTI = {**W1, "network.agents": 3, "network.agent_stagger_s": 0.25, "mpc.max_ticks": 300}

#: (name, controller, overrides, seeds)
CASES = [
    ("mpc default", "mpc", {}, [0, 1, 2]),
    ("mpc map 878 icy", "mpc", {"world.map_id": 878, "sensing.kind": "icy"}, [0]),
    ("mpc c=40", "mpc", {"mpc.c": 40}, [0]),
    ("W1 anytime", "empc", {**W1, "network.request_model": "anytime"}, [0, 1, 2]),
    ("W1 anytime budget 8", "empc", {**W1, "network.request_model": "anytime",
                                     "network.request_samples": 8}, [0]),
    ("W2 mm1", "empc", {**W1, **LOAD, "network.request_model": "mm1"}, [0, 1]),
    ("W2 mm1 budget 8", "empc", {**W1, **LOAD, "network.request_model": "mm1",
                                 "network.request_samples": 8}, [0]),
    ("W2 mm1_virtual", "empc", {**W1, **LOAD, "network.request_model": "mm1_virtual"}, [0]),
    ("W2 anytime loaded", "empc", {**W1, **LOAD, "network.request_model": "anytime"}, [0]),
    ("W2 anytime loaded budget 8", "empc", {**W1, **LOAD, "network.request_model": "anytime",
                                            "network.request_samples": 8}, [0]),
    ("W2 mm1 ps", "empc", {**W1, **LOAD, "network.request_model": "mm1",
                           "network.discipline": "ps", "mpc.max_ticks": 300}, [0]),
    ("W2 mm1 priority", "empc", {**W1, **LOAD, "network.request_model": "mm1",
                                 "network.discipline": "priority", "mpc.max_ticks": 300}, [0]),
    ("W2 anytime ps budget 8", "empc", {**W1, **LOAD, "network.request_model": "anytime",
                                        "network.discipline": "ps",
                                        "network.request_samples": 8,
                                        "mpc.max_ticks": 300}, [0]),
    ("W2 anytime priority", "empc", {**W1, **LOAD, "network.request_model": "anytime",
                                     "network.discipline": "priority",
                                     "mpc.max_ticks": 300}, [0]),
    ("3 agents anytime random phases", "empc", {**MULTI, "network.request_model": "anytime",
                                                "network.agent_phase": "random"}, [0, 1]),
    ("3 agents anytime budget 8 random", "empc", {**MULTI, "network.request_model": "anytime",
                                                  "network.request_samples": 8,
                                                  "network.agent_phase": "random"}, [0]),
    ("3 agents mm1 random phases", "empc", {**MULTI, "network.request_model": "mm1",
                                            "network.load_mu": 500.0,
                                            "network.agent_phase": "random"}, [0]),
    ("3 agents mm1 loaded ps", "empc", {**MULTI, **LOAD, "network.request_model": "mm1",
                                        "network.discipline": "ps",
                                        "network.agent_phase": "random"}, [0]),
    ("3 agents anytime locked stagger 0.3", "empc", {**MULTI, "network.request_model": "anytime",
                                                   "network.agent_stagger_s": 0.3,
                                                   "network.agent_phase": "locked"}, [0]),
    ("W1 laplace", "empc", {**W1, "network.request_model": "anytime",
                            "prior.mode": "laplace"}, [0]),
    ("3 agents laplace mm1", "empc", {**MULTI, "network.request_model": "mm1",
                                      "network.load_mu": 500.0, "prior.mode": "laplace"}, [0]),
    ("history prior", "empc", {**W1, "network.request_model": "anytime", "prior.mode": "history",
                               "prior.beta": 0.5, "prior.omega": 6,
                               "prior.source_capacities": [10, 40]}, [0]),
    ("icy, 4 servers", "empc", {"sensing.kind": "icy", "network.n_servers": 4,
                                "network.capacities": [10, 40], "network.latency": 1,
                                "network.request_model": "anytime"}, [0]),
    ("mud map 878, 4 servers mm1", "empc", {"world.map_id": 878, "sensing.kind": "mud",
                                            "network.n_servers": 4, **LOAD,
                                            "network.capacities": [10, 40],
                                            "network.latency": 2,
                                            "network.request_model": "mm1"}, [0]),
    ("icy delta0", "empc", {"sensing.kind": "icy", "network.n_servers": 2,
                            "network.capacities": [20], "network.latency": 0,
                            "network.request_model": "anytime"}, [0]),
    ("delta0 5 servers", "empc", {"network.n_servers": 5, "network.capacities": [10, 20],
                                  "network.latency": 0, "network.request_model": "anytime"},
     [0]),
    ("delta2 p 0.5", "empc", {**W1, "network.latency": 2, "network.availability": 0.5,
                              "network.request_model": "anytime"}, [0]),
    ("delta4 voronoi p 0.8 mm1", "empc", {**W1, **LOAD, "network.latency": 4,
                                          "network.placement": "voronoi",
                                          "network.availability": 0.8,
                                          "network.request_model": "mm1"}, [0]),
    ("no servers", "empc", {"network.n_servers": 0, "network.request_model": "anytime"}, [0]),
]


#: (name, overrides, seed): every agent's outcome of a multi-agent episode (run_empc)
AGENT_CASES = [
    ("8 agents anytime random", {**W1, "network.agents": 8, "network.agent_stagger_s": 0.25,
                                 "network.request_model": "anytime", "mpc.max_ticks": 200,
                                 "network.agent_phase": "random"}, 0),
    ("8 agents mm1 random", {**W1, "network.agents": 8, "network.agent_stagger_s": 0.25,
                             "network.request_model": "mm1", "network.load_mu": 500.0,
                             "mpc.max_ticks": 200, "network.agent_phase": "random"}, 0),
    ("8 agents anytime locked", {**W1, "network.agents": 8, "network.agent_stagger_s": 0.5,
                                 "network.request_model": "anytime", "mpc.max_ticks": 200,
                                 "network.agent_phase": "locked"}, 1),
    ("8 agents mm1 ps loaded", {**W1, **LOAD, "network.agents": 8,
                                "network.agent_stagger_s": 0.25, "network.discipline": "ps",
                                "network.request_model": "mm1", "mpc.max_ticks": 150}, 0),
]


def outcomes_digest(sc: Scenario, seed: int) -> str:
    """SHA-256 of every agent's outcome of an E-MPC episode (counters, costs, RTTs)."""
    from emcsim.sim.empc import run_empc
    from emcsim.sim.episode import engine_arrays, local_samples
    from emcsim.world.world import world_for

    world = world_for(sc)
    local = [local_samples(sc, seed, world.library.K, agent=k)
             for k in range(sc.network.agents)]
    outs, _ = run_empc(sc, engine_arrays(world, sc), world, seed, local)
    h = hashlib.sha256()
    for o in outs:
        net = o.net
        h.update(repr((o.ticks, o.reason, o.cost_to_go, o.path_length, o.blind_ticks,
                       o.min_clearance, o.samples, list(o.region_ticks), net.requests,
                       net.replies, net.uplink_lost, net.uplink_late, net.queue_wait,
                       net.no_window, net.downlink_lost, net.downlink_late, net.unavailable,
                       net.ticks_with_reply, net.edge_samples)).encode())
        h.update(np.asarray(net.rtts, dtype=np.float64).tobytes())
        h.update(np.asarray(o.server_requests).tobytes())
        h.update(np.asarray(o.server_replies).tobytes())
    return h.hexdigest()


def digest(tr) -> str:
    """SHA-256 of a trace's arrays (poses, choices, step costs, replies per tick)."""
    h = hashlib.sha256()
    for a in (tr.poses, tr.chosen, tr.step_cost):
        h.update(np.ascontiguousarray(a).tobytes())
    if tr.replies_per_tick is not None:
        h.update(np.ascontiguousarray(tr.replies_per_tick).tobytes())
    return h.hexdigest()


def case_scenario(overrides: dict, cache_dir: str) -> Scenario:
    """The scenario of a case (history caches go to ``cache_dir``)."""
    sc = Scenario().with_overrides(overrides)
    if sc.prior.mode == "history":
        sc = sc.with_overrides({"prior.cache_dir": cache_dir})
    return sc


def record(sc: Scenario, seed: int, controller: str) -> tuple[dict, str]:
    """An episode's record (without its scenario hash) and its trace digest."""
    r = run_episode(sc, seed=seed, controller=controller, trace=True)
    rec = r.record()
    rec.pop("scenario_hash")
    return json.loads(json.dumps(rec)), digest(r.trace)


def same_record(a: dict, b: dict) -> bool:
    """Two records field for field, NaN equal to NaN (the tests' comparison). A record
    written before fleets has no fleet fields (``fleet_*``, issue 19): the other record's
    are then not compared (the fleet tests check them)."""
    extra = a.keys() ^ b.keys()
    if any(not k.startswith("fleet_") for k in extra):
        return False
    for k, v in a.items():
        if k in extra:
            continue
        w = b[k]
        if isinstance(v, float) and isinstance(w, float) and math.isnan(v) and math.isnan(w):
            continue
        if v != w:
            return False
    return True


def main() -> None:
    out = []
    with tempfile.TemporaryDirectory() as d:
        for name, controller, over, seeds in CASES:
            sc = case_scenario(over, d)
            for seed in seeds:
                rec, dig = record(sc, seed, controller)
                out.append({"name": name, "controller": controller, "overrides": over,
                            "scenario": sc.to_dict(), "seed": seed, "record": rec,
                            "trace": dig})
        for name, over, seed in AGENT_CASES:
            sc = Scenario().with_overrides(over)
            out.append({"name": name, "controller": "empc-agents", "overrides": over,
                        "scenario": sc.to_dict(), "seed": seed,
                        "outcomes": outcomes_digest(sc, seed)})
    text = json.dumps(out, indent=1, sort_keys=True, allow_nan=True)
    (Path(__file__).parent / "golden_speed.json").write_text(text + "\n")
    print(len(out), "records")


if __name__ == "__main__":
    main()
