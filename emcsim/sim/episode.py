"""Build, run and record one episode.

``run_episode(scenario, seed=...)`` is the entry point. The standard-MPC
controller runs as one numba kernel (:func:`emcsim.control.mpc.run_mpc_episode`);
its local samples come from the named stream ``("agent", 0)`` of the seed, so
any controller run with the same seed sees the same local samples (common
random numbers).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from emcsim.config import MAX_SEED, ConfigError, Scenario
from emcsim.control.engine import engine_arrays
from emcsim.control.mpc import EngineArrays, make_scratch, run_mpc_episode
from emcsim.control.sampling import uniform_indices
from emcsim.rng import stream
from emcsim.seed_words import indexed_stream
from emcsim.sim import history as _history
from emcsim.sim.controllers import CONTROLLERS, mpc_equivalence_key
from emcsim.sim.result import REASONS, CarResult, EpisodeResult, EpisodeTrace, fleet_summary
from emcsim.sim.traffic import CarSetup, car_setups
from emcsim.validation import check_bool, check_int, show
from emcsim.world.world import World, require_scenario, world_for

__all__ = ["CONTROLLERS", "agent_setups", "build_histories", "engine_arrays", "local_samples",
           "mpc_equivalence_key", "prepare_histories", "run_episode"]

def local_samples(scenario: Scenario, seed: int, K: int, agent: int = 0, *,  # noqa: N803
                  compiled: bool = True) -> np.ndarray:
    """The agent's uniform local samples for every tick, shape (T_max, c).

    Drawn as uniforms ``u`` from the stream ``("agent", agent)`` and mapped to
    ``floor(u K)``: the multinomial M(c, 1/K, ..., 1/K) of paper II-B1. ``compiled``: the
    stream seeded by :func:`emcsim.seed_words.indexed_stream` (2 us; an E-MPC episode
    compiles its kernel anyway, for the servers' streams) or, False, by numpy's
    :func:`emcsim.rng.stream` (11 us), the same generator, so that a standard-MPC episode
    does not compile the seeding kernel (0.65 CPU s of a cold cache's first episode).
    """
    make = indexed_stream if compiled else stream
    u = make(seed, "agent", agent).random((scenario.mpc.max_ticks, scenario.mpc.c))
    return uniform_indices(u, K)


def run_episode(scenario: Scenario, seed: int = 0, *, controller: str = "mpc",
                trace: bool = False) -> EpisodeResult:
    """Run one episode and return its record.

    Parameters
    ----------
    scenario : Scenario
    seed : int
        Replication seed (the root of every random stream of the episode).
    controller : {"mpc", "empc"}
        ``"mpc"``: standard MPC, the car alone with its ``mpc.c`` samples per period;
        ``"empc"``: edge-assisted MPC, the car and the scenario's edge servers (their
        samples arrive through the simulated network, on the same seed's local samples).
    trace : bool
        Keep the per-tick trace.

    Returns
    -------
    EpisodeResult
        The flat record (``record()``), with ``trace`` when asked for.

    Raises
    ------
    TypeError
        An argument of the wrong type (a scenario that is not a Scenario, a seed that is
        not an integer, ``trace`` not a bool).
    ConfigError
        A seed outside ``[0, 2**63 - 1]`` or an unknown controller (a ValueError); checked
        before anything is built.
    """
    require_scenario(scenario)
    check_int("seed", seed, 0, MAX_SEED)
    if not isinstance(controller, str) or controller not in CONTROLLERS:
        raise ConfigError(f"controller: {show(controller)} is not allowed; allowed: "
                          + ", ".join(repr(c) for c in CONTROLLERS))
    check_bool("trace", trace)
    declared = scenario
    scenario = scenario.in_map_units()  # the boundary: map units from here on
    world = world_for(scenario)
    arrays = _arrays_of(world, scenario)
    setups = car_setups(scenario, world, seed, _arrays_of)
    idx = local_samples(scenario, seed, world.library.K, compiled=controller == "empc")
    if controller == "empc":
        return _run_empc(scenario, world, arrays, seed, idx, trace, declared.content_hash,
                         setups)
    t_max = scenario.mpc.max_ticks
    n = t_max if trace else 0
    tp, tj, tc = np.empty((n + 1 if trace else 0, 3)), np.empty(n, np.int64), np.empty(n)
    sc = make_scratch(world.library.H, scenario.mpc.c)
    region_ticks = np.zeros(3, dtype=np.int64)
    car0 = setups[0]  # the tagged car drives its own route (a pair or a line of its own
    ticks, reason, ctg, path, blind, clear = run_mpc_episode(  # too), as under E-MPC
        car0.arrays, car0.pose, idx, sc, tp, tj, tc, region_ticks)
    s = car0.arrays.scale
    if s != 1.0:  # the engine frame's lengths back to map units (emcsim.world.frame)
        path, clear = path / s, clear / s
        tp[:, :2] /= s
    tr = EpisodeTrace(tp[: ticks + 1].copy(), tj[:ticks].copy(), tc[:ticks].copy()) if trace \
        else None
    cars = [_car(setups[0], reason, ticks, ctg, path, blind, clear)]
    for st in setups[1:]:  # standard MPC cars share nothing: each drives alone
        cars.append(_mpc_car(scenario, st, seed))
    scenario = declared
    return EpisodeResult(
        scenario_hash=scenario.content_hash, map_id=scenario.world.map_id, seed=seed,
        controller=controller, valid=reason == 0, reason=REASONS[reason], ticks=int(ticks),
        cost_to_go=float(ctg), path_length=float(path), blind_spot_ticks=int(blind),
        min_clearance=float(clear), samples_evaluated=int(ticks * scenario.mpc.c),
        generator_version=world.generator_version, ticks_icy=int(region_ticks[1]),
        ticks_mud=int(region_ticks[2]), trace=tr, **fleet_summary(cars), cars=tuple(cars))


def _car(setup: CarSetup, reason: int, ticks: int, cost: float, path: float, blind: int,
         clear: float, replies: int = 0, edge: int = 0) -> CarResult:
    """A car's result; lengths in map units."""
    (ox, oy), (dx, dy) = setup.origin, setup.destination
    e = setup.entry
    return CarResult(e.car, e.route, ox, oy, dx, dy, float(e.entry_s), reason == 0,
                     REASONS[reason], int(ticks), float(cost), float(path), int(blind),
                     float(clear), int(replies), int(edge))


def _mpc_car(scenario: Scenario, st: CarSetup, seed: int) -> CarResult:
    """Car ``st`` alone under standard MPC, on its own local samples."""
    a = st.arrays
    idx = local_samples(scenario, seed, st.world.library.K, agent=st.entry.car, compiled=False)
    empty = np.empty((0, 3)), np.empty(0, np.int64), np.empty(0)
    ticks, reason, ctg, path, blind, clear = run_mpc_episode(
        a, st.pose, idx, make_scratch(st.world.library.H, scenario.mpc.c), *empty,
        np.zeros(3, dtype=np.int64))
    s = a.scale
    return _car(st, reason, ticks, ctg, path / s, blind, clear / s)


def _arrays_of(world: World, scenario: Scenario) -> EngineArrays:
    """:func:`_engine_arrays` of a scenario in map units."""
    return _engine_arrays(world, scenario.world, scenario.reference, scenario.library,
                          scenario.vehicle, scenario.cost, scenario.sensing, scenario.mpc)


def agent_setups(scenario: Scenario, world: World) -> list[tuple[EngineArrays, np.ndarray]] \
        | None:
    """Each route's engine arrays and start pose (engine frame) for the agents of a
    district with several routes, in the order agents take them: agent ``k`` drives route
    ``(r0 + k) mod R``, ``r0`` the scenario's route (``world.route``, default the first),
    so agent 0 keeps the scenario's own route. None for one route (every agent on it)."""
    d = world.district
    if d is None or len(d.routes) < 2 or scenario.network.agents < 2:
        return None
    names = [r.name for r in d.routes]
    r0 = names.index(scenario.world.route) if scenario.world.route else 0
    out = []
    for k in range(len(names)):
        name = names[(r0 + k) % len(names)]
        w = world if k == 0 else world_for(scenario.with_overrides({"world.route": name}))
        out.append((_arrays_of(w, scenario), w.framed.start_pose))
    return out


@lru_cache(maxsize=4)
def _engine_arrays(world: World, *sections) -> EngineArrays:
    """:func:`engine_arrays` of the scenario whose world (the cached object of
    :func:`~emcsim.world.world.world_for`) and sections (frozen, hashable) these are: they
    are all it reads, and the kernels never write the arrays, so the episodes of a cell
    share them (a sweep runs a cell's episodes one after another; a few entries, about
    0.4 MB each, are enough)."""
    w, ref, lib, vehicle, cost, sensing, mpc = sections
    return engine_arrays(world, Scenario(world=w, reference=ref, library=lib, vehicle=vehicle,
                                         cost=cost, sensing=sensing, mpc=mpc))


def edge_prior(scenario: Scenario):
    """The edge's shared history sampler for ``prior.mode = "history"`` (None otherwise):
    the history of ``prior.omega`` collection runs, built on first use and cached."""
    if scenario.prior.mode != "history":
        return None
    from emcsim.control.priors import PriorSampler

    return PriorSampler(_history.history_for(scenario, run_episode), scenario.prior.beta)


def build_histories(scenario: Scenario, omegas: list[int]) -> dict:
    """:func:`emcsim.sim.history.build_histories` with this module's episode runner."""
    return _history.build_histories(scenario, omegas, run_episode)


def prepare_histories(scenario: Scenario) -> int:
    """:func:`emcsim.sim.history.prepare_histories` with this module's episode runner:
    build every history the cells of ``scenario`` need, once, in this process."""
    return _history.prepare_histories(scenario, run_episode)


def _run_empc(scenario: Scenario, world: World, arrays: EngineArrays, seed: int,
              idx: np.ndarray, trace: bool, scenario_hash: str,
              setups: list[CarSetup]) -> EpisodeResult:
    from emcsim.sim.empc import agent_phases, run_empc

    local = [idx] + [local_samples(scenario, seed, st.world.library.K, agent=st.entry.car)
                     for st in setups[1:]]
    starts = np.array([st.entry.entry_s for st in setups]) + agent_phases(scenario, seed,
                                                                        len(setups))
    outs, tr = run_empc(scenario, arrays, world, seed, local, trace,
                        prior=edge_prior(scenario),
                        routes=[(st.arrays, st.pose) for st in setups], starts=starts)
    cars = []
    for st, o in zip(setups, outs, strict=True):
        s = st.arrays.scale
        cars.append(_car(st, o.reason, o.ticks, o.cost_to_go, o.path_length / s,
                         o.blind_ticks, o.min_clearance / s, o.net.replies, o.net.edge_samples))
    out = outs[0]  # the tagged agent: the episode's own fields
    s = arrays.scale
    path, clear = float(out.path_length), float(out.min_clearance)
    if s != 1.0:  # the engine frame's lengths back to map units (emcsim.world.frame)
        path, clear = path / s, clear / s
        if tr is not None:
            tr.poses[:, :2] /= s
    return EpisodeResult(
        scenario_hash=scenario_hash, map_id=scenario.world.map_id, seed=seed,
        controller="empc", valid=out.reason == 0, reason=REASONS[out.reason],
        ticks=out.ticks, cost_to_go=float(out.cost_to_go), path_length=path,
        blind_spot_ticks=out.blind_ticks, min_clearance=clear,
        samples_evaluated=out.samples, generator_version=world.generator_version,
        ticks_icy=int(out.region_ticks[1]), ticks_mud=int(out.region_ticks[2]),
        trace=tr, **out.net.fields(), **fleet_summary(cars), cars=tuple(cars))
