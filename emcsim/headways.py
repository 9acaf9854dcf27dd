"""Physical limits of a fleet: the least gap between two cars, the largest flow an entry
carries (issue 19; docs/model.md, "Traffic").

Two cars that enter at one point (the same route, or entry points closer than the gap)
are at least ``g`` apart, ``g = traffic.min_gap_m`` or one car length (``vehicle.length``):
at the car's speed ``v`` they enter at least ``h = g / v`` s apart, so one entry carries at
most ``60 / h`` cars a minute. Everything here is arithmetic on the scenario (no world), in
metres and seconds whatever the scenario's unit; :mod:`emcsim.sim.traffic` applies it to the
routes of a world.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from emcsim.config_sections import METRES_PER_MAP_UNIT
from emcsim.validation import ConfigError

__all__ = ["car_length_m", "check_flow", "check_gap", "check_stagger", "min_gap_m",
           "min_headway_s", "speed_mps"]

#: Relative slack of the comparisons (a stagger of exactly one car length is allowed).
_EPS = 1e-9


def _metres(scenario: Any) -> float:
    """Metres per length unit of the scenario as declared."""
    return METRES_PER_MAP_UNIT if scenario.world.length_unit == "map" else 1.0


def car_length_m(scenario: Any) -> float:
    """The car's length (``vehicle.length``, or derived from the wheelbase), m."""
    return scenario.vehicle.car_length * _metres(scenario)


def speed_mps(scenario: Any) -> float:
    """``vehicle.speed``, m/s."""
    return scenario.vehicle.speed * _metres(scenario)


def min_gap_m(scenario: Any) -> float:
    """The least distance between two cars entering at one point, m."""
    g = scenario.traffic.min_gap_m
    return g if g > 0.0 else car_length_m(scenario)


def min_headway_s(scenario: Any) -> float:
    """The least time between two entries at one point, s."""
    return min_gap_m(scenario) / speed_mps(scenario)


def _gap_text(scenario: Any) -> str:
    g = scenario.traffic.min_gap_m
    return (f"traffic.min_gap_m = {g:g} m" if g > 0.0 else
            f"one car length, {car_length_m(scenario):.3g} m")


def check_gap(scenario: Any) -> None:
    """A gap shorter than one car length would put two cars on top of each other."""
    g, length = scenario.traffic.min_gap_m, car_length_m(scenario)
    if 0.0 < g < length * (1 - _EPS):
        raise ConfigError(f"traffic.min_gap_m: {g:g} m is shorter than one car length "
                          f"({length:.3g} m, vehicle.length): the cars would overlap; "
                          f"allowed: 0 (one car length) or at least {length:.3g}")


def check_stagger(scenario: Any, routes: int, where: str = "") -> None:
    """``network.agents`` cars ``agent_stagger_s`` apart, taking ``routes`` routes round
    robin: two cars of one route are ``routes * agent_stagger_s`` s apart."""
    net = scenario.network
    h = net.agent_stagger_s * routes
    need = min_headway_s(scenario)
    if h < need * (1 - _EPS):
        v = speed_mps(scenario)
        least = need / routes
        on = f" on each of {routes} routes{where}" if routes > 1 else where
        raise ConfigError(f"network.agent_stagger_s: {net.agent_stagger_s:g} s puts "
                          f"{net.agents} cars {h * v:.3g} m apart at {v:g} m/s{on} "
                          f"({_gap_text(scenario)}); allowed: at least {least:.4g} s")


def check_flow(scenario: Any, shares: Sequence[float],
               periodic_headways: Sequence[int] | None = None, where: str = "") -> None:
    """A flow its entries carry.

    Parameters
    ----------
    shares : sequence of float
        The share of the flow that enters at each entry point (a route, or routes whose
        starts are closer than the gap).
    periodic_headways : sequence of int, optional
        For a periodic flow whose cars are assigned to entries deterministically: at each
        entry, the fewest flow periods between two of its cars. Such a flow is refused when
        they are closer than the least headway; any flow is refused when an entry's mean
        rate exceeds ``1 / h``.
    """
    tr = scenario.traffic
    f = tr.flow_per_min
    if f <= 0.0:
        return
    need = min_headway_s(scenario)
    v = speed_mps(scenario)
    period = 60.0 / f
    if tr.arrival == "periodic" and periodic_headways:
        m = min(periodic_headways)
        if period * m < need * (1 - _EPS):
            on = "one route" if len(shares) == 1 else "one entry"
            raise ConfigError(f"traffic.flow_per_min: {f:g} cars/min puts cars "
                              f"{period * m * v:.3g} m apart at {v:g} m/s on {on}{where} "
                              f"({_gap_text(scenario)}); allowed: at most "
                              f"{60.0 * m / need:.4g} cars/min")
    top = max(shares)
    if f / 60.0 * top > (1.0 + _EPS) / need:
        part = "all of it enters at one point" if top >= 1.0 - _EPS else \
            f"{top:.3g} of it enters at one point"
        raise ConfigError(f"traffic.flow_per_min: {f:g} cars/min is more than an entry "
                          f"carries{where}: {part}, where cars at {v:g} m/s with "
                          f"{_gap_text(scenario)} between them enter at most "
                          f"{60.0 / need:.4g} a minute; allowed: at most "
                          f"{60.0 / (need * top):.4g} cars/min")
