"""``emcsim bench``: traffic flows (issue 19): agent-ticks per second and their cost in bare
SimPy events for flows giving 1, 16, 64 and 200 cars.

Full: the example district (``scenarios/district.toml``: 220 m x 168 m, its two routes
round robin, its servers, delta1), cars entering periodically at 230 cars a minute (the two
routes carry at most 237 at 8 m/s with 4.05 m cars), ``traffic.cars`` of them; the world is
built (and the kernels warmed) before the clock starts. Quick: map 160's one route, flows of
1 and 16 cars at 200 cars a minute. Each figure is one episode (seed 0) of E-MPC; a car's
ticks all count. Each figure is given against the run's floor and against the mean of a
floor run on each side of its episode (``_paired``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["bench_traffic"]

_DISTRICT = Path(__file__).resolve().parents[1] / "scenarios" / "district.toml"


def _base(quick: bool):
    from emcsim.config import Scenario, load_scenario

    if quick or not _DISTRICT.exists():
        sc = Scenario().with_overrides({"network.n_servers": 20,
                                        "network.capacities": [5, 10, 20, 40],
                                        "network.latency": 1, "mpc.max_ticks": 400})
        return sc, 200.0, "map 160, its one route, N = 20, delta1"
    sc = load_scenario(_DISTRICT).with_overrides({"network.agents": 1})
    return sc, 230.0, (f"{_DISTRICT.name}: routes round robin, N = {sc.network.n_servers}, "
                       f"delta{sc.network.latency}")


def bench_traffic(quick: bool, floor: float) -> dict[str, Any]:
    """The flows' figures; ``floor`` is the SimPy floor (bare timeouts per second) measured
    in the same run."""
    from emcsim.bench_floor import between_floors
    from emcsim.sim.episode import run_episode

    base, flow, where = _base(quick)
    run_episode(base, 0, controller="empc")  # the world and the kernels, off the clock
    sizes = (1, 16) if quick else (1, 16, 64, 200)
    od = "shared" if base.world.kind == "random" else "routes"
    flows = {}
    for n in sizes:
        sc = base.with_overrides({"traffic.cars": n, "traffic.flow_per_min": flow,
                                  "traffic.od": od})
        got = between_floors(lambda sc=sc: run_episode(sc, 0, controller="empc"))
        r, wall, beside = got.value, got.seconds, got.floor
        ticks = sum(c.ticks for c in r.cars)
        rate = ticks / wall
        flows[n] = {"cars": r.fleet_cars, "agent_ticks": ticks, "wall_s": wall,
                    "agent_ticks_per_s": rate, "event_equivalents_per_agent_tick": floor / rate,
                    "paired_floor_timeouts_per_s": beside,
                    "event_equivalents_per_agent_tick_paired": beside / rate,
                    "fleet_pof": r.fleet_pof, "fleet_edge_samples_per_tick":
                        r.fleet_edge_samples_per_tick}
    top = max(sizes)
    ratio = flows[top]["event_equivalents_per_agent_tick"] / \
        flows[16]["event_equivalents_per_agent_tick"]
    ratio_paired = flows[top]["event_equivalents_per_agent_tick_paired"] / \
        flows[16]["event_equivalents_per_agent_tick_paired"]
    line = (f"traffic flows ({where}, {flow:g} cars/min): "
            + ", ".join(f"{n} cars {v['agent_ticks_per_s']:,.0f} agent-ticks/s "
                        f"({v['event_equivalents_per_agent_tick']:.1f} ev, "
                        f"{v['event_equivalents_per_agent_tick_paired']:.1f} paired)"
                        for n, v in flows.items())
            + f"; {top} cars cost {ratio:.2f}x an agent-tick at 16 ({ratio_paired:.2f}x "
              f"paired; 'paired': against the mean of a floor run on each side of the "
              f"episode)")
    return {"where": where, "flow_per_min": flow, "flows": flows,
            f"cost_{top}_over_16": ratio, f"cost_{top}_over_16_paired": ratio_paired,
            "_line": line}
