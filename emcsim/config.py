"""Scenario configuration: frozen, keyword-only, validated dataclasses.

A :class:`Scenario` is built once at the boundary (from TOML, the CLI or
Python) and validated there; everything downstream sees only validated,
immutable values. A plain ``dict`` exists only at the TOML/CLI edge.

Every field declares its allowed values with :func:`spec`; a bad value raises
:class:`ConfigError` whose message names the field (``mpc.c``), the value and
what is allowed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
import typing
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from emcsim.network.requests import REQUEST_MODELS
from emcsim.validation import (
    ConfigError,
    UnstableQueueWarning,
    _check_scalar,
    _Section,
    dict_to_toml,
    parse_literal,
    spec,
)

__all__ = [
    "ConfigError",
    "CostConfig",
    "LibraryConfig",
    "MpcConfig",
    "NetworkConfig",
    "PriorConfig",
    "ReferenceConfig",
    "SensingConfig",
    "SweepConfig",
    "UnstableQueueWarning",
    "Scenario",
    "VehicleConfig",
    "WorldConfig",
    "load_scenario",
    "spec",
]


#: The values of ``network.agent_phase``.
AGENT_PHASES = ("random", "locked")


@dataclass(frozen=True, kw_only=True)
class WorldConfig(_Section):
    """The static 1x1 world (paper III-A2). Lengths in map units."""

    _section: typing.ClassVar[str] = "world"
    map_id: int = spec(160, lo=0, hi=2**31 - 1, doc="map seed")
    n_obstacles: int = spec(50, lo=0, hi=400, doc="number of rectangular obstacles")
    obstacle_min_size: float = spec(0.03, lo=0.001, hi=0.5, doc="smallest side, map units")
    obstacle_max_size: float = spec(0.10, lo=0.001, hi=0.5, doc="largest side, map units")
    clear_radius: float = spec(0.07, lo=0.0, hi=0.3, doc="obstacle-free disc at start/goal")
    sdf_resolution: int = spec(512, lo=32, hi=4096, doc="signed-distance raster cells per unit")

    def _check(self) -> None:
        if self.obstacle_min_size > self.obstacle_max_size:
            raise ConfigError(f"world.obstacle_min_size: {self.obstacle_min_size} is above "
                              f"world.obstacle_max_size = {self.obstacle_max_size}; allowed: "
                              "a value <= obstacle_max_size")


@dataclass(frozen=True, kw_only=True)
class ReferenceConfig(_Section):
    """RRT* global planner of the reference path (paper III-A2)."""

    _section: typing.ClassVar[str] = "reference"
    iterations: int = spec(4000, lo=10, hi=200000, doc="RRT* samples")
    step: float = spec(0.05, lo=0.001, hi=1.0, doc="steer distance, map units")
    rewire_radius: float = spec(0.12, lo=0.001, hi=1.0, doc="RRT* neighbourhood radius")
    goal_bias: float = spec(0.05, lo=0.0, hi=1.0, doc="probability of sampling the goal")
    inflation: float = spec(0.025, lo=0.0, hi=0.2, doc="obstacle inflation for planning")
    spacing: float = spec(0.005, lo=0.0005, hi=0.1, doc="resampling step of the path")


@dataclass(frozen=True, kw_only=True)
class VehicleConfig(_Section):
    """MuSHR kinematic car scaled to map units (1 unit = 10 m; docs/model.md)."""

    _section: typing.ClassVar[str] = "vehicle"
    wheelbase: float = spec(0.033, lo=1e-4, hi=0.5, doc="L, map units")
    speed: float = spec(0.2, lo=1e-3, hi=5.0, doc="v, map units per second")
    max_steer: float = spec(0.34, lo=0.01, hi=1.2, doc="steering limit, rad")
    radius: float = spec(0.01, lo=0.0, hi=0.2, doc="collision radius, map units")


@dataclass(frozen=True, kw_only=True)
class LibraryConfig(_Section):
    """The motion-primitive library D_alpha (paper III-A1, V-A)."""

    _section: typing.ClassVar[str] = "library"
    K: int = spec(1000, lo=1, hi=100000, doc="number of primitives")
    H: int = spec(10, lo=2, hi=64, doc="actions (and predicted poses) per primitive")
    horizon_s: float = spec(1.0, lo=0.05, hi=10.0, doc="look-ahead time, s")
    segments: int = spec(3, lo=1, hi=8, doc="piecewise-constant steering pieces")
    branches: int = spec(11, lo=1, hi=64, doc="steering choices per segment")
    steer_range: float = spec(0.34, lo=0.0, hi=1.2, doc="steering range +/-, rad")
    selection: str = spec("dispersion", choices=("dispersion", "first"),
                          doc="rule that keeps K of branches**segments candidates")

    def _check(self) -> None:
        n = self.branches**self.segments
        if n < self.K:
            raise ConfigError(f"library.K: {self.K} exceeds branches**segments = {n} "
                              f"candidates; allowed: a value <= {n}")
        if self.segments > self.H:
            raise ConfigError(f"library.segments: {self.segments} exceeds library.H = "
                              f"{self.H}; allowed: a value <= H")


@dataclass(frozen=True, kw_only=True)
class CostConfig(_Section):
    """C(s,a) = w^T f(s,a) with the six features of paper III-A3 (docs/model.md).

    Feature order: (Frechet distance, steering magnitude, distance from destination,
    obstacle clearance, collision probability, extra penalty).
    """

    _section: typing.ClassVar[str] = "cost"
    weights_far: tuple[float, ...] = spec(
        (20.0, 0.5, 1.0, 4.0, 60.0, 20.0), lo=0.0, length=6,
        doc="w when the destination is not in clear sight")
    weights_near: tuple[float, ...] = spec(
        (4.0, 0.5, 8.0, 4.0, 60.0, 20.0), lo=0.0, length=6,
        doc="w when the destination is in clear sight")
    sight_range: float = spec(0.3, lo=0.0, hi=2.0, doc="clear-sight range, map units")
    clearance_margin: float = spec(0.03, lo=1e-4, hi=0.5, doc="d_safe of the clearance feature")


@dataclass(frozen=True, kw_only=True)
class MpcConfig(_Section):
    """The agent's sampling-based MPC loop (paper II-A, III-A3, V-A)."""

    _section: typing.ClassVar[str] = "mpc"
    c: int = spec(10, lo=1, hi=100000, doc="agent samples per replan period")
    replan_period_s: float = spec(0.01, lo=1e-4, hi=1.0, doc="T, s")
    max_ticks: int = spec(1000, lo=1, hi=10**7, doc="episode limit in replan periods")
    goal_tolerance: float = spec(0.03, lo=1e-4, hi=0.5, doc="arrival distance, map units")


@dataclass(frozen=True, kw_only=True)
class NetworkConfig(_Section):
    """Edge servers, radio and load (paper II-B1, IV-B, IV-E, V-B)."""

    _section: typing.ClassVar[str] = "network"
    n_servers: int = spec(1, lo=0, hi=1000, doc="N, number of edge servers")
    capacities: tuple[int, ...] = spec((10,), lo=0, hi=100000,
                                       doc="c_i values; each server draws one uniformly")
    latency: int = spec(0, lo=0, hi=4, doc="E2E latency setting delta (0 = ideal)")
    placement: str = spec("uniform", choices=("uniform", "voronoi"), doc="server placement")
    availability: float = spec(1.0, lo=0.0, hi=1.0, doc="p, Bernoulli availability per move")
    load_lambda: float = spec(0.0, lo=0.0, hi=1e6, doc="background arrival rate, 1/s")
    load_mu: float = spec(1.0, lo=1e-9, hi=1e6, doc="background service rate, 1/s")
    discipline: str = spec("fifo", choices=("fifo", "ps", "priority"),
                           doc="processor discipline")
    downlink_guard_s: float = spec(0.002, lo=0.0, hi=1.0,
                                   doc="reply sent this long before the deadline")
    coverage_resolution: int = spec(128, lo=8, hi=2048, doc="coverage raster cells per unit")
    agents: int = spec(1, lo=1, hi=1000, doc="agents on the map sharing the servers")
    agent_stagger_s: float = spec(0.5, lo=0.0, hi=1e4, doc="start time of agent a is a times this")
    agent_phase: str = spec("random", choices=AGENT_PHASES,
                            doc="replan clocks: random phase in [0, T) per agent, or locked")
    request_model: str = spec("auto", choices=REQUEST_MODELS,
                              doc="what a request asks of a server (auto: mm1 with "
                                  "background load, anytime without)")
    request_samples: int = spec(0, lo=0, hi=10**6,
                                doc="samples a request asks for at most (0 = unbounded)")

    def _check(self) -> None:
        if self.request_model == "mm1_virtual" and self.discipline != "fifo":
            raise ConfigError(f"network.request_model: 'mm1_virtual' is not defined with "
                              f"network.discipline = {self.discipline!r}; allowed: "
                              "discipline 'fifo', or request_model 'mm1' / 'anytime'")
        if len(self.capacities) == 0:
            raise ConfigError("network.capacities: [] is empty; allowed: at least one value")
        if self.load_lambda > 0 and self.load_lambda >= self.load_mu:
            warnings.warn(f"network.load_lambda: {self.load_lambda} >= network.load_mu = "
                          f"{self.load_mu}: the M/M/1 queue is unstable (it grows without "
                          "bound over the episode)", UnstableQueueWarning, stacklevel=2)


@dataclass(frozen=True, kw_only=True)
class SensingConfig(_Section):
    """Localized sensing: icy roads and mud (paper II-B2, IV-C, V-B3).

    With ``kind`` other than ``"none"`` the agent assumes the whole map is a region of that
    kind (pessimistic); edge servers know the true regions inside their coverage.
    """

    _section: typing.ClassVar[str] = "sensing"
    kind: str = spec("none", choices=("none", "icy", "mud"), doc="high-cost region kind")
    icy_speed_factor: float = spec(1.2, lo=0.05, hi=10.0, doc="speed inside icy regions / v")
    mud_speed_factor: float = spec(0.5, lo=0.05, hi=10.0, doc="speed inside mud / v")
    icy_penalty: float = spec(0.25, lo=0.0, hi=1e6, doc="extra-penalty feature per step, icy")
    mud_penalty: float = spec(0.25, lo=0.0, hi=1e6, doc="extra-penalty feature per step, mud")
    region_size: float = spec(0.12, lo=0.0, hi=1.0, doc="side of the default regions")
    fractions: tuple[float, ...] = spec((1 / 3, 2 / 3), lo=0.0, hi=1.0,
                                        doc="arc fractions of the default regions' centres")
    boxes: tuple[float, ...] = spec((), lo=0.0, hi=1.0,
                                    doc="custom regions, flat [xmin, ymin, xmax, ymax, ...]")

    def _check(self) -> None:
        if len(self.boxes) % 4:
            raise ConfigError(f"sensing.boxes: {list(self.boxes)!r} has {len(self.boxes)} "
                              "values; allowed: a multiple of 4 (xmin, ymin, xmax, ymax)")


@dataclass(frozen=True, kw_only=True)
class PriorConfig(_Section):
    """Localized observation histories at the edge (paper II-B3, IV-D, V-B4)."""

    _section: typing.ClassVar[str] = "prior"
    mode: str = spec("none", choices=("none", "history", "laplace"),
                     doc="edge sampling prior: none (uniform), history (P_optimal), laplace")
    beta: float = spec(0.0, lo=0.0, hi=1.0, doc="weight of the empirical distribution")
    decimals: int = spec(2, lo=0, hi=6, doc="anchor precision of f_mapping")
    omega: int = spec(3600, lo=1, hi=10**6, doc="Omega: prior runs collected")
    trim: float = spec(0.10, lo=0.0, hi=0.49, doc="fraction dropped at each cost end")
    source_seed_offset: int = spec(1_000_000, lo=0, hi=2**31 - 1,
                                   doc="seeds of the collection runs start here")
    source_capacities: tuple[int, ...] = spec((0, 10, 20, 40, 80, 100), lo=0, hi=100000,
                                              doc="edge capacities the collection runs cycle "
                                                  "through (scenario 1's options)")
    cache_dir: str = spec(".emcsim-cache", doc="where built histories are kept")


_SECTIONS: dict[str, type[_Section]] = {
    "world": WorldConfig,
    "reference": ReferenceConfig,
    "vehicle": VehicleConfig,
    "library": LibraryConfig,
    "cost": CostConfig,
    "mpc": MpcConfig,
    "network": NetworkConfig,
    "sensing": SensingConfig,
    "prior": PriorConfig,
}


@dataclass(frozen=True, kw_only=True)
class SweepConfig:
    """A grid of cells over a base scenario (the ``[sweep]`` table).

    ``axes`` maps an axis key to its values. A key is a dotted scenario field
    (``"network.n_servers"``) or several joined by commas
    (``"network.load_lambda,network.load_mu"``), whose values are then lists with
    one entry per field (set together). Axes combine as a ``product`` or are
    ``zip``-ped (equal lengths). ``replications`` episodes run per cell and
    controller, on common seeds.
    """

    axes: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    mode: str = "product"
    replications: int = 20
    controllers: tuple[str, ...] = ("mpc", "empc")

    def __post_init__(self) -> None:
        meta = {"lo": None, "hi": None, "choices": ("product", "zip"), "length": None}
        _check_scalar("sweep.mode", self.mode, str, meta)
        _check_scalar("sweep.replications", self.replications, int,
                      {"lo": 1, "hi": 10**7, "choices": None, "length": None})
        if not self.controllers or any(c not in ("mpc", "empc") for c in self.controllers):
            raise ConfigError(f"sweep.controllers: {list(self.controllers)!r} is not allowed; "
                              "allowed: a non-empty list of 'mpc', 'empc'")
        lengths = set()
        for key, values in self.axes:
            if len(values) == 0:
                raise ConfigError(f"sweep.axes.{key}: [] is empty; allowed: at least one value")
            n_fields = len(key.split(","))
            if n_fields > 1:
                for k, v in enumerate(values):
                    if not isinstance(v, list | tuple) or len(v) != n_fields:
                        raise ConfigError(f"sweep.axes.{key}[{k}]: {v!r} is not allowed; "
                                          f"allowed: a list of {n_fields} values")
            lengths.add(len(values))
        if self.mode == "zip" and len(lengths) > 1:
            raise ConfigError(f"sweep.axes: lengths {sorted(lengths)} differ; allowed: equal "
                              "lengths with mode = 'zip'")

    def overrides(self) -> list[dict[str, Any]]:
        """The dotted-key overrides of every cell, in grid order."""
        import itertools

        per_axis = []
        for key, values in self.axes:
            fields = [k.strip() for k in key.split(",")]
            per_axis.append([dict(zip(fields, v if len(fields) > 1 else [v], strict=True))
                             for v in values])
        combos = (itertools.product(*per_axis) if self.mode == "product"
                  else zip(*per_axis, strict=True))
        return [{k: v for part in combo for k, v in part.items()} for combo in combos]

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SweepConfig:
        """Build from the ``[sweep]`` TOML table."""
        if not isinstance(data, dict):
            raise ConfigError(f"sweep: {data!r} is not a table")
        allowed = {"axes", "mode", "replications", "controllers"}
        for key in data:
            if key not in allowed:
                raise ConfigError(f"sweep.{key}: unknown key; allowed keys: "
                                  + ", ".join(sorted(allowed)))
        axes = data.get("axes", {})
        if not isinstance(axes, dict):
            raise ConfigError(f"sweep.axes: {axes!r} is not a table")
        for key, values in axes.items():
            if not isinstance(values, list):
                raise ConfigError(f"sweep.axes.{key}: {values!r} is not a list of values")
        return cls(axes=tuple((k, tuple(v)) for k, v in axes.items()),
                   mode=data.get("mode", "product"),
                   replications=data.get("replications", 20),
                   controllers=tuple(data.get("controllers", ("mpc", "empc"))))

    def to_dict(self) -> dict[str, Any]:
        """The ``[sweep]`` table."""
        return {"mode": self.mode, "replications": self.replications,
                "controllers": list(self.controllers),
                "axes": {k: list(v) for k, v in self.axes}}


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A complete, validated, immutable study description.

    Build one in Python with keyword arguments, or from TOML with
    :func:`load_scenario`. ``version`` is bumped whenever the meaning of a
    scenario changes so that stored results stay comparable.
    """

    name: str = "default"
    version: int = 1
    seed: int = 0
    world: WorldConfig = field(default_factory=WorldConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    library: LibraryConfig = field(default_factory=LibraryConfig)
    cost: CostConfig = field(default_factory=CostConfig)
    mpc: MpcConfig = field(default_factory=MpcConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    prior: PriorConfig = field(default_factory=PriorConfig)
    sweep: SweepConfig | None = None

    def __post_init__(self) -> None:
        _check_scalar("name", self.name, str, spec("").metadata)  # type: ignore[attr-defined]
        for key in ("version", "seed"):
            _check_scalar(key, getattr(self, key), int,
                          {"lo": 0, "hi": None, "choices": None, "length": None})
        for key, cls in _SECTIONS.items():
            if not isinstance(getattr(self, key), cls):
                raise ConfigError(f"{key}: expected a {cls.__name__}")
        if self.library.steer_range > self.vehicle.max_steer:
            raise ConfigError(f"library.steer_range: {self.library.steer_range} exceeds "
                              f"vehicle.max_steer = {self.vehicle.max_steer}; allowed: "
                              "a value <= max_steer")
        if self.sweep is not None:
            for key, values in self.sweep.axes:
                fields = [k.strip() for k in key.split(",")]
                for k, v in enumerate(values):
                    vals = v if len(fields) > 1 else [v]
                    try:
                        self.cell(dict(zip(fields, vals, strict=True)))
                    except ConfigError as exc:
                        raise ConfigError(f"sweep.axes.{key}[{k}]: {exc}") from None

    def cell(self, overrides: dict[str, Any]) -> Scenario:
        """The cell scenario: overrides applied, without the sweep."""
        return dataclasses.replace(self, sweep=None).with_overrides(overrides)

    def cells(self) -> list[tuple[dict[str, Any], Scenario]]:
        """Every cell of the sweep (just the base when there is none)."""
        if self.sweep is None:
            return [({}, self)]
        return [(o, self.cell(o)) for o in self.sweep.overrides()]

    # -- dict / TOML edge -------------------------------------------------
    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scenario:
        """Build a scenario from a parsed TOML document."""
        top = {"name", "version", "seed", "sweep", *_SECTIONS}
        for key in data:
            if key not in top:
                raise ConfigError(f"{key}: unknown key; allowed keys: " + ", ".join(sorted(top)))
        kwargs: dict[str, Any] = {k: data[k] for k in ("name", "version", "seed") if k in data}
        for key, sec in _SECTIONS.items():
            if key in data:
                kwargs[key] = sec.from_dict(data[key])
        if "sweep" in data:
            kwargs["sweep"] = SweepConfig.from_dict(data["sweep"])
        return cls(**kwargs)

    def to_dict(self) -> dict[str, Any]:
        """Return the scenario as a plain nested dict (TOML-ready)."""
        out: dict[str, Any] = {"name": self.name, "version": self.version, "seed": self.seed}
        for key in _SECTIONS:
            out[key] = getattr(self, key).to_dict()
        if self.sweep is not None:
            out["sweep"] = self.sweep.to_dict()
        return out

    def to_toml(self) -> str:
        """Serialize to TOML text that :func:`load_scenario` reads back."""
        return dict_to_toml(self.to_dict())

    @property
    def content_hash(self) -> str:
        """A 16-hex-digit SHA-256 of the canonical content (name excluded)."""
        d = self.to_dict()
        d.pop("name")
        d["prior"].pop("cache_dir")  # where results are cached does not change them
        text = json.dumps(d, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def with_overrides(self, overrides: dict[str, Any]) -> Scenario:
        """Return a copy with dotted-key overrides applied (``{"mpc.c": 20}``).

        Values may be TOML literals given as strings (as from ``--set``).
        """
        d = self.to_dict()
        for dotted, raw in overrides.items():
            value = parse_literal(raw) if isinstance(raw, str) else raw
            parts = dotted.split(".")
            node = d
            for p in parts[:-1]:
                if p not in node or not isinstance(node[p], dict):
                    raise ConfigError(f"{dotted}: unknown key; allowed sections: "
                                      + ", ".join(sorted(_SECTIONS)))
                node = node[p]
            node[parts[-1]] = value
        return Scenario.from_dict(d)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file.

    Raises
    ------
    ConfigError
        On malformed TOML, unknown keys, wrong types or out-of-range values.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the scenario file ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: malformed TOML ({exc})") from None
    return Scenario.from_dict(data)
