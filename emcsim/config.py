"""Scenario configuration: frozen, keyword-only, validated dataclasses.

A :class:`Scenario` is built once at the boundary (from TOML, the CLI or
Python) and validated there; everything downstream sees only validated,
immutable values. A plain ``dict`` exists only at the TOML/CLI edge.

Every field declares its allowed values with :func:`spec`; a bad value raises
:class:`ConfigError` whose message names the field (``mpc.c``), the value and
what is allowed. The sections (one dataclass per TOML table) are in
:mod:`emcsim.config_sections`; this module holds the sweep, the scenario and the loading of
scenario files, and names the sections too.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
import stat
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from emcsim.config_sections import (
    CACHE_ALLOWED,
    MAX_DISTRICT_BYTES,
    MAX_DISTRICT_VERTICES,
    MAX_LOCAL_SAMPLES,
    METRES_PER_MAP_UNIT,
    SECTIONS,
    CostConfig,
    LibraryConfig,
    MpcConfig,
    NetworkConfig,
    PriorConfig,
    ReferenceConfig,
    SensingConfig,
    TrafficConfig,
    VehicleConfig,
    WorldConfig,
    in_metres,
)
from emcsim.paths import MAX_INPUT_BYTES, InputTooLarge, confine_document, path_fields, read_input
from emcsim.rng import MAX_SEED
from emcsim.suggest import did_you_mean
from emcsim.validation import (
    ConfigError,
    ScenarioNote,
    UnstableQueueWarning,
    _check_scalar,
    check_path,
    dict_to_toml,
    key_text,
    parse_literal,
    show,
    spec,
)

__all__ = [
    "METRES_PER_MAP_UNIT",
    "MAX_CELLS",
    "MAX_DISTRICT_BYTES",
    "MAX_DISTRICT_VERTICES",
    "MAX_NAME",
    "MAX_SCENARIO_BYTES",
    "MAX_SEED",
    "MAX_SWEEP_REPLICATIONS",
    "ConfigError",
    "CostConfig",
    "LibraryConfig",
    "MpcConfig",
    "NetworkConfig",
    "PriorConfig",
    "ReferenceConfig",
    "SensingConfig",
    "SweepConfig",
    "TrafficConfig",
    "UnstableQueueWarning",
    "Scenario",
    "VehicleConfig",
    "WorldConfig",
    "load_scenario",
    "scenario_keys",
    "spec",
]


#: The most characters of a scenario name (printable ones only).
MAX_NAME = 200
#: The most cells of a sweep grid (checked before the grid is built).
MAX_CELLS = 100_000
#: The most replications of a sweep (``sweep.replications``).
MAX_SWEEP_REPLICATIONS = 10**6
#: The largest scenario file ``load_scenario`` reads.
MAX_SCENARIO_BYTES = 1 << 20


def scenario_keys() -> list[str]:
    """Every key a scenario file or ``--set`` may name: ``name``, ``version``, ``seed`` and
    every ``section.key`` of :data:`~emcsim.config_sections.SECTIONS` (the names that "did
    you mean" chooses from)."""
    return ["name", "version", "seed",
            *(f"{s}.{f.name}" for s, cls in SECTIONS.items() for f in dataclasses.fields(cls))]


#: Fields an axis may not sweep: they do not tell cells apart (``prior.cache_dir`` is outside
#: the content hash; seeds come from the replications).
_NOT_AXES = {"prior.cache_dir"}


def _check_axis_field(label: str, dotted: str) -> None:
    """An axis field must be ``section.key`` of a scenario section (not the name, the seed,
    the version, a whole section or the sweep itself), and not :data:`_NOT_AXES`."""
    parts = dotted.split(".")
    section = SECTIONS.get(parts[0]) if len(parts) == 2 else None
    names = {f.name for f in dataclasses.fields(section)} if section is not None else set()
    if section is None or parts[1] not in names:
        hint = did_you_mean(dotted, scenario_keys()[3:])
        raise ConfigError(f"{label}: {key_text(dotted)} is not allowed{hint}; allowed: a dotted "
                          "scenario field section.key (sections "
                          + ", ".join(sorted(SECTIONS)) + ")")
    if dotted in _NOT_AXES:
        raise ConfigError(f"{label}: {dotted} does not tell cells apart (it is outside the "
                          "content hash); allowed: any other section.key")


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
                      {"lo": 1, "hi": MAX_SWEEP_REPLICATIONS, "choices": None, "length": None})
        ctrls = self.controllers
        if not isinstance(ctrls, tuple | list) or not ctrls \
                or any(not isinstance(c, str) or c not in ("mpc", "empc") for c in ctrls) \
                or len(set(ctrls)) != len(ctrls):
            raise ConfigError(f"sweep.controllers: {show(ctrls)} is not allowed; allowed: a "
                              "non-empty list of 'mpc', 'empc', each at most once")
        if not isinstance(self.axes, tuple | list):
            raise ConfigError(f"sweep.axes: {show(self.axes)} is not a table")
        lengths = []
        seen: dict[str, str] = {}  # field -> the axis key that sets it
        for entry in self.axes:
            if not isinstance(entry, tuple | list) or len(entry) != 2:
                raise ConfigError(f"sweep.axes: {show(entry)} is not allowed; allowed: "
                                  "(key, values) pairs")
            key, values = entry
            if not isinstance(key, str):
                raise ConfigError(f"sweep.axes: key {show(key)} is not a string; allowed: a "
                                  "dotted scenario field such as 'network.n_servers'")
            label = f"sweep.axes.{key_text(key)}"
            if not isinstance(values, tuple | list):
                raise ConfigError(f"{label}: {show(values)} is not a list of values")
            if len(values) == 0:
                raise ConfigError(f"{label}: [] is empty; allowed: at least one value")
            fields = [k.strip() for k in key.split(",")]
            for f in fields:
                _check_axis_field(label, f)
                if f in seen:
                    where = "twice in this key" if seen[f] == key else \
                        f"also by sweep.axes.{key_text(seen[f])}"
                    raise ConfigError(f"{label}: {f} is set {where}; allowed: each field on "
                                      "one axis only")
                seen[f] = key
            if len(fields) > 1:
                for k, v in enumerate(values):
                    if not isinstance(v, list | tuple) or len(v) != len(fields):
                        raise ConfigError(f"{label}[{k}]: {show(v)} is not allowed; "
                                          f"allowed: a list of {len(fields)} values")
            lengths.append(len(values))
        if self.mode == "zip" and len(set(lengths)) > 1:
            raise ConfigError(f"sweep.axes: lengths {sorted(set(lengths))} differ; allowed: "
                              "equal lengths with mode = 'zip'")
        n = (math.prod(lengths) if self.mode == "product" else max(lengths, default=1)) \
            if lengths else 1
        if n > MAX_CELLS:
            raise ConfigError(f"sweep.axes: {n} cells ({' x '.join(map(str, lengths))}); "
                              f"allowed: at most {MAX_CELLS} cells per sweep")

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
            raise ConfigError(f"sweep: {show(data)} is not a table")
        allowed = {"axes", "mode", "replications", "controllers"}
        for key in data:
            if key not in allowed:
                hint = did_you_mean(str(key), sorted(allowed))
                raise ConfigError(f"sweep.{key_text(key)}: unknown key{hint or ';'} allowed "
                                  "keys: " + ", ".join(sorted(allowed)))
        axes = data.get("axes", {})
        if not isinstance(axes, dict):
            raise ConfigError(f"sweep.axes: {show(axes)} is not a table")
        for key, values in axes.items():
            if not isinstance(values, list):
                raise ConfigError(f"sweep.axes.{key_text(key)}: {show(values)} is not a list "
                                  "of values")
        controllers = data.get("controllers", ("mpc", "empc"))
        if not isinstance(controllers, list | tuple):
            raise ConfigError(f"sweep.controllers: {show(controllers)} is not a list; "
                              "allowed: a non-empty list of 'mpc', 'empc'")
        return cls(axes=tuple((k, tuple(v)) for k, v in axes.items()),
                   mode=data.get("mode", "product"),
                   replications=data.get("replications", 20),
                   controllers=tuple(controllers))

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
    traffic: TrafficConfig = field(default_factory=TrafficConfig)
    sweep: SweepConfig | None = None

    def __post_init__(self) -> None:
        _check_scalar("name", self.name, str, spec("").metadata)  # type: ignore[attr-defined]
        if not self.name.isprintable() or len(self.name) > MAX_NAME:
            raise ConfigError(f"name: {show(self.name)} is not allowed; allowed: at most "
                              f"{MAX_NAME} printable characters (no control or format "
                              "characters, no escape sequences)")
        for key, hi in (("version", 2**31 - 1), ("seed", MAX_SEED)):
            _check_scalar(key, getattr(self, key), int,
                          {"lo": 0, "hi": hi, "choices": None, "length": None})
        for key, cls in SECTIONS.items():
            if not isinstance(getattr(self, key), cls):
                raise ConfigError(f"{key}: expected a {cls.__name__}")
        if self.network.placement == "sites" and self.world.kind == "random":
            raise ConfigError("network.placement: 'sites' needs a district's sites; allowed: "
                              "with world.kind = 'file' or 'grid' (or placement 'uniform', "
                              "'voronoi')")
        if self.sensing.kind != "none" and self.world.kind != "random":
            raise ConfigError(f"sensing.kind: {self.sensing.kind!r} is not supported with "
                              f"world.kind = {self.world.kind!r} yet; allowed: 'none' on a "
                              "district (icy and mud regions on the seeded maps)")
        cars, which = self._cars()
        samples = cars * self.mpc.max_ticks * self.mpc.c
        if samples > MAX_LOCAL_SAMPLES:
            raise ConfigError(f"mpc.max_ticks: {self.mpc.max_ticks} ticks x mpc.c = "
                              f"{self.mpc.c} x {which} = {cars} cars is {samples:.3g} local "
                              "samples drawn before the episode; allowed: at most "
                              f"{MAX_LOCAL_SAMPLES:.0e} (fewer ticks, samples or cars)")
        if self.library.steer_range > self.vehicle.max_steer:
            raise ConfigError(f"library.steer_range: {self.library.steer_range} exceeds "
                              f"vehicle.max_steer = {self.vehicle.max_steer}; allowed: "
                              "a value <= max_steer")
        self._check_fleet()
        if self.sweep is not None and not isinstance(self.sweep, SweepConfig):
            raise ConfigError(f"sweep: {show(self.sweep)} is not a SweepConfig")
        if self.sweep is not None:
            self._check_axes()

    def _check_fleet(self) -> None:
        """The cars a scenario describes can exist: one way to give them, and (where the
        road is known without the world: a seeded map's one route) no two cars of one
        route closer than one car length (:mod:`emcsim.sim.traffic` checks districts)."""
        tr, net = self.traffic, self.network
        if tr.active and net.agents > 1:
            raise ConfigError(f"network.agents: {net.agents} is given with the [traffic] "
                              "section; allowed: one of them (traffic.cars or "
                              "traffic.flow_per_min for a flow, or network.agents with "
                              "network.agent_stagger_s)")
        from emcsim.headways import check_gap, check_stagger

        check_gap(self)
        if net.agents > 1 and self.world.kind == "random":
            check_stagger(self, routes=1)
        if tr.source and self.world.kind != "file":
            raise ConfigError(f"traffic.source: {tr.source!r} is given with world.kind = "
                              f"{self.world.kind!r}; allowed: a district file with its road "
                              "network (world.kind = 'file', from emcsim import osm)")
        if tr.active and self.world.kind == "random":
            if tr.od == "routes":
                raise ConfigError("traffic.od: 'routes' needs a district's routes; allowed: "
                                  "'shared' or 'random' on a seeded map (world.kind = "
                                  "'random')")
            if tr.od == "shared":
                from emcsim.headways import check_flow

                check_flow(self, shares=[1.0], periodic_headways=[1])

    def _cars(self) -> tuple[int, str]:
        """The cars an episode may drive (at most) and the field that says so."""
        t = self.traffic
        if t.cars > 0:
            return t.cars, "traffic.cars"
        if t.flow_per_min > 0.0:
            return max(1, math.ceil(t.flow_per_min * t.duration_s / 60.0)), \
                "traffic.flow_per_min x duration_s"
        return self.network.agents, "network.agents"

    @property
    def max_cars(self) -> int:
        """The most cars an episode can drive: ``traffic.cars``, a flow's
        ``ceil(flow_per_min x duration_s / 60)``, or ``network.agents``."""
        return self._cars()[0]

    def _check_axes(self) -> None:
        """Every axis value gives a valid cell, and no two cells are the same cell."""
        assert self.sweep is not None
        per_axis = []
        for key, values in self.sweep.axes:
            fields = [k.strip() for k in key.split(",")]
            hashes: dict[str, int] = {}
            for k, v in enumerate(values):
                vals = v if len(fields) > 1 else [v]
                try:
                    h = self.cell(dict(zip(fields, vals, strict=True))).content_hash
                except ConfigError as exc:
                    raise ConfigError(f"sweep.axes.{key_text(key)}[{k}]: {exc}") from None
                if h in hashes and self.sweep.mode == "product":
                    raise ConfigError(f"sweep.axes.{key_text(key)}[{k}]: {show(v)} gives the "
                                      f"same cell as [{hashes[h]}]; allowed: distinct values")
                hashes.setdefault(h, k)
            per_axis.append(fields)
        if self.sweep.mode == "zip":
            seen: dict[str, int] = {}
            for k, (_, cell) in enumerate(self.cells()):
                j = seen.setdefault(cell.content_hash, k)
                if j != k:
                    raise ConfigError(f"sweep.axes: cell {k} is the same cell as cell {j}; "
                                      "allowed: zipped axes whose combinations differ")

    def in_map_units(self) -> Scenario:
        """The scenario with every length and speed in map units (itself when it is).

        With ``world.length_unit = "m"`` the scenario's lengths (fields declared with
        ``dim="length"``) are metres and its speeds metres per second; they are divided by
        :data:`METRES_PER_MAP_UNIT` here, once, and everything downstream (worlds, the
        engine, the network) works in map units. The scenario's identity
        (:attr:`content_hash`) stays the declared one.
        """
        if self.world.length_unit == "map":
            return self
        k = METRES_PER_MAP_UNIT
        kwargs: dict[str, Any] = {}
        for key in SECTIONS:
            sec = getattr(self, key)
            changes: dict[str, Any] = {}
            for fl in dataclasses.fields(sec):
                if fl.metadata.get("dim") in ("length", "speed"):
                    v = getattr(sec, fl.name)
                    changes[fl.name] = tuple(x / k for x in v) if isinstance(v, tuple) \
                        else v / k
            if key == "world":
                changes["length_unit"] = "map"
            if changes:
                kwargs[key] = dataclasses.replace(sec, **changes)
        return dataclasses.replace(self, **kwargs)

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
        """Build a scenario from a parsed TOML document.

        A base that is valid only with its axes' values (a ``[traffic]`` window whose flow
        is only swept) takes the first cell's values for the swept fields it leaves out; a
        document valid as written is read exactly as it is (its content hash unchanged).
        """
        try:
            return cls._from_dict(data)
        except ConfigError:
            filled = _with_first_cell(data) if isinstance(data, dict) else data
            if filled is data:
                raise
            # the first cell's error (a flow its route cannot carry), not "no flow given"
            return cls._from_dict(filled)

    @classmethod
    def _from_dict(cls, data: dict[str, Any]) -> Scenario:
        top = {"name", "version", "seed", "sweep", *SECTIONS}
        for key in data:
            if key not in top:
                hint = did_you_mean(str(key), [*sorted(top), *scenario_keys()[3:]])
                raise ConfigError(f"{key_text(key)}: unknown key{hint or ';'} allowed keys: "
                                  + ", ".join(sorted(top)))
        kwargs: dict[str, Any] = {k: data[k] for k in ("name", "version", "seed") if k in data}
        metres = isinstance(data.get("world"), dict) and data["world"].get("length_unit") == "m"
        for key, sec in SECTIONS.items():
            given = data.get(key, {}) if isinstance(data.get(key, {}), dict) else data[key]
            if metres and isinstance(given, dict):  # a length left out is its default, in m
                given = {**{f.name: in_metres(f.default) for f in dataclasses.fields(sec)
                            if f.metadata.get("dim") in ("length", "speed")
                            and f.name not in given}, **given}
            if key in data or (metres and given):
                kwargs[key] = sec.from_dict(given)
        if "sweep" in data:
            kwargs["sweep"] = SweepConfig.from_dict(data["sweep"])
        return cls(**kwargs)

    def to_dict(self) -> dict[str, Any]:
        """Return the scenario as a plain nested dict (TOML-ready)."""
        out: dict[str, Any] = {"name": self.name, "version": self.version, "seed": self.seed}
        for key in SECTIONS:
            out[key] = getattr(self, key).to_dict()
        if self.sweep is not None:
            out["sweep"] = self.sweep.to_dict()
        return out

    def to_toml(self) -> str:
        """Serialize to TOML text that :func:`load_scenario` reads back."""
        return dict_to_toml(self.to_dict())

    @property
    def content_hash(self) -> str:
        """A 16-hex-digit SHA-256 of the canonical content (name excluded).

        A file the scenario names counts by its bytes, read at each call; a scenario that
        names none keeps its hash after the first call (it is frozen: a sweep's episodes
        ask for it once each)."""
        known = self.__dict__.get("_content_hash")
        if known is not None:
            return known
        d = self.to_dict()
        d.pop("name")
        d["prior"].pop("cache_dir")  # where results are cached does not change them
        files = False
        for dotted in path_fields():  # a file counts by its bytes, not by its path
            sec, name = dotted.split(".")
            value = d[sec].get(name)
            files = files or bool(value)
            if value and dotted == "network.latency_profile":  # its CSV files' delays too
                from emcsim.network.profiles import profile_digest

                d[sec][name] = profile_digest(value)
            elif value:
                d[sec][name] = source_digest(value, path_fields()[dotted].get("max_bytes")
                                             or MAX_INPUT_BYTES)
            elif dotted != "world.source":  # an empty field keeps the hashes of before it
                del d[sec][name]
        for key, sec in SECTIONS.items():  # so does one that leaves a newer field at its
            for fl in dataclasses.fields(sec):  # default (spec(added=True))
                if fl.metadata.get("added") and getattr(getattr(self, key), fl.name) == \
                        fl.default:
                    d[key].pop(fl.name, None)
            if not d[key] and getattr(sec, "_added", False):  # a newer section unused
                del d[key]
        text = json.dumps(d, sort_keys=True, separators=(",", ":"))
        digest = hashlib.sha256(text.encode()).hexdigest()[:16]
        if not files:
            object.__setattr__(self, "_content_hash", digest)  # not a field: eq, repr and
        return digest                                          # fields are unchanged

    def with_overrides(self, overrides: dict[str, Any]) -> Scenario:
        """Return a copy with dotted-key overrides applied (``{"mpc.c": 20}``).

        Values may be TOML literals given as strings (as from ``--set``).

        Raises
        ------
        TypeError
            ``overrides`` is not a mapping of dotted-key strings.
        ConfigError
            An unknown key or a bad value.
        """
        if not isinstance(overrides, Mapping):
            raise TypeError(f"overrides: {show(overrides)} is not a mapping; allowed: a dict "
                            "of dotted keys, such as {'mpc.c': 20}")
        for dotted in overrides:
            if not isinstance(dotted, str):
                raise TypeError(f"overrides: key {show(dotted)} is not a string; allowed: "
                                "dotted keys such as 'mpc.c'")
        d = self.to_dict()
        unit = overrides.get("world.length_unit")
        unit = parse_literal(unit) if isinstance(unit, str) and unit not in ("m", "map") \
            else unit
        if unit in ("m", "map") and unit != self.world.length_unit:
            # switching the declared unit keeps the quantities: rescale every length
            f = METRES_PER_MAP_UNIT if unit == "m" else 1.0 / METRES_PER_MAP_UNIT
            for key, sec in SECTIONS.items():
                for fl in dataclasses.fields(sec):
                    if fl.metadata.get("dim") in ("length", "speed"):
                        v = d[key][fl.name]
                        d[key][fl.name] = [x * f for x in v] if isinstance(v, list | tuple) \
                            else v * f
        for dotted, raw in overrides.items():
            value = parse_literal(raw) if isinstance(raw, str) else raw
            parts = dotted.split(".")
            node = d
            for p in parts[:-1]:
                if p not in node or not isinstance(node[p], dict):
                    hint = did_you_mean(dotted, scenario_keys())
                    raise ConfigError(f"{key_text(dotted)}: unknown key{hint or ';'} allowed "
                                      "sections: " + ", ".join(sorted(SECTIONS)))
                node = node[p]
            node[parts[-1]] = value
        return Scenario.from_dict(d)


@functools.lru_cache(maxsize=64)
def _digest(path: str, mtime_ns: int, size: int, max_bytes: int) -> str:
    try:
        return hashlib.sha256(read_input("path", path, max_bytes)).hexdigest()
    except ConfigError:  # replaced by something else since the stat
        return f"unreadable:{path}"


def source_digest(source: str, max_bytes: int = MAX_INPUT_BYTES) -> str:
    """SHA-256 of a file's bytes (a district file's, any path-like field's); never blocks
    and never reads more than ``max_bytes``: ``"missing:<path>"`` when there is no file,
    ``"unreadable:<path>"`` when it is not a regular file of at most that size (reading it
    is refused with a message then, :func:`emcsim.paths.read_input`)."""
    try:
        st = os.stat(source)
    except (OSError, ValueError):
        return f"missing:{source}"
    if not stat.S_ISREG(st.st_mode) or st.st_size > max_bytes:
        return f"unreadable:{source}"
    return _digest(str(Path(source).resolve()), st.st_mtime_ns, st.st_size, max_bytes)


def _with_first_cell(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` with every swept field it does not fix set to the axis's first value (the
    first cell's), or ``data`` itself when there is none."""
    axes = data.get("sweep", {}).get("axes", {}) if isinstance(data.get("sweep"), dict) \
        else {}
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    changed = False
    for key, values in axes.items() if isinstance(axes, dict) else ():
        if not isinstance(values, list) or not values:
            continue
        fields = [k.strip() for k in str(key).split(",")]
        first = values[0]
        parts = [first] if len(fields) == 1 else (list(first) if isinstance(first, list)
                                                  else [])
        if len(parts) != len(fields):
            continue
        for f, v in zip(fields, parts, strict=True):
            sec, _, name = f.partition(".")
            if sec not in SECTIONS or not name:
                continue
            table = out.setdefault(sec, {})
            if isinstance(table, dict) and name not in table:
                table[name] = v
                changed = True
    return out if changed else data


def _note_fixed_and_swept(data: dict[str, Any], p: Path) -> None:
    """One :class:`ScenarioNote` for the fields a file fixes (to another value than the
    default) and also sweeps: the axis sets them in every cell, so the fixed value is not
    used."""
    import warnings

    axes = data.get("sweep", {}).get("axes", {})
    both = []
    for key, values in axes.items():
        for f in (k.strip() for k in key.split(",")):
            sec, _, name = f.partition(".")
            default = getattr(SECTIONS[sec](), name) if sec in SECTIONS else None
            fixed = data.get(sec, {}).get(name) if isinstance(data.get(sec), dict) else None
            if isinstance(fixed, list):
                fixed = tuple(fixed)
            if fixed is not None and fixed != default:  # a default written out says nothing
                both.append(f"{f} = {show(data[sec][name], 40)} (the axis {key_text(key)} "
                            f"sets {show(values, 60)})")
    if both:
        warnings.warn(ScenarioNote(f"{p}: fixed and also swept, the fixed value is not used: "
                                   + "; ".join(both)), stacklevel=3)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file.

    A scenario file is data: it may not choose where emcsim writes, so an absolute
    ``prior.cache_dir`` is refused here (code and ``--set`` may give one); and every
    path-like field, fixed or swept, is resolved against the file's folder and confined to
    it, and must name a regular file within its size limit (:mod:`emcsim.paths`).

    Raises
    ------
    ConfigError
        On a file that cannot be read, is larger than :data:`MAX_SCENARIO_BYTES`, is not
        UTF-8 or starts with a byte-order mark; malformed TOML; a path that leaves the
        file's folder or names no regular file; unknown keys, wrong types or out-of-range
        values. The message names the file or the field.
    """
    check_path("path", path, " of a scenario TOML file")
    p = Path(path)
    try:
        raw = read_input("", p, MAX_SCENARIO_BYTES, "TOML scenario file")
    except InputTooLarge:
        raise ConfigError(f"{p}: the scenario file is larger than {MAX_SCENARIO_BYTES} "
                          "bytes; allowed: a TOML scenario file up to 1 MiB") from None
    if len(raw) > MAX_SCENARIO_BYTES:
        raise ConfigError(f"{p}: the scenario file is larger than {MAX_SCENARIO_BYTES} bytes; "
                          "allowed: a TOML scenario file up to 1 MiB")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: the scenario file is not UTF-8 text (byte "
                          f"0x{raw[exc.start]:02x} at offset {exc.start}); allowed: a UTF-8 "
                          "TOML file") from None
    if text.startswith("\ufeff"):
        raise ConfigError(f"{p}: the scenario file starts with a byte-order mark (BOM, "
                          "U+FEFF); allowed: UTF-8 TOML without a BOM (save it as UTF-8, "
                          "not UTF-8 with BOM)")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: malformed TOML ({exc})") from None
    except (ValueError, RecursionError) as exc:  # a 5000-digit integer, nesting too deep
        reason = "nested too deeply" if isinstance(exc, RecursionError) else \
            str(exc).split(";")[0].split(":")[0]
        raise ConfigError(f"{p}: malformed TOML ({reason})") from None
    sc = Scenario.from_dict(confine_document(data, p.resolve().parent,
                                             f"the folder of the scenario file {p}"))
    _note_fixed_and_swept(data, p)
    from emcsim.network.profiles import network_setting

    for _, cell in sc.cells():  # a bad profile is refused here, once
        if cell.network.latency_profile:
            network_setting(cell.in_map_units().network)
    if Path(sc.prior.cache_dir).is_absolute():
        raise ConfigError(f"prior.cache_dir: {show(sc.prior.cache_dir)} is an absolute path "
                          f"in the scenario file {p}; a scenario file may not choose where "
                          f"emcsim writes; allowed: {CACHE_ALLOWED}")
    return sc
