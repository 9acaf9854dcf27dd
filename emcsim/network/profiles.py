"""Latency profiles as data: the E2E latency settings ``delta`` and the profile files.

A :class:`LatencySetting` is what the network reads of the radio: each direction's one-way
delay model (:mod:`emcsim.network.delays`, or ``None`` for an ideal link), the servers'
reach and, optionally, the reply's guard. The paper's five settings ``delta0``-``delta4``
(V-B, Table I) are shipped files in the package (``emcsim/network/latency_profiles/``),
read once into :data:`LATENCY_SETTINGS`; an operator writes their own file and names it in
``network.latency_profile`` (docs/howto-real-place.md, "The latency profile").

A profile file is TOML::

    format = 1                  # optional; the only format so far
    name = "my_cells"           # optional; default: the file's stem
    delay_unit = "ms"           # "s", "ms" or "us": every delay of the file
    length_unit = "m"           # "m" (default) or "map" (10 m): coverage_range, up_to
    coverage_range = 40.0       # optional: the servers' reach (absent: the whole map,
                                # no line-of-sight test)
    guard = 2.0                 # optional: the reply is sent this long before the
                                # deadline (absent: network.downlink_guard_s)

    [link]                      # both directions; or [uplink] and [downlink]
    kind = "harq"               # "ideal", "harq", "histogram" or "samples"
    delays = [2, 6, 9, 11]      # harq: the first transmission and each retransmission
    probs = [0.99, 0.009, 0.0009, 0.00009]
    loss = 0.00001              # sum(probs) + loss = 1

A ``histogram`` has ``edges`` (bin edges) and ``counts`` (any non-negative weights with a
positive sum) or ``probs`` (which with ``loss`` sum to 1), and an optional ``loss``. A
``samples`` direction has ``csv`` (a CSV file of measured one-way delays, relative to the
profile's folder and inside it) with ``column`` (its header; default the only column), or
inline ``values``, and an optional ``loss``. Instead of ``kind``, a direction may have
distance bands (position-dependent latency): ``[[uplink.bands]]`` tables, nearest first,
each with ``up_to`` (the band's farthest distance to the server; left out in the last band:
every distance beyond) and its own ``kind`` and keys.

Every problem is a :class:`~emcsim.validation.ConfigError` of one line naming the file,
the key, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import io
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from emcsim.config_sections import MAX_PROFILE_BYTES, METRES_PER_MAP_UNIT
from emcsim.network.delays import BandedDelay, HarqProfile, HistogramDelay, SampleDelay
from emcsim.paths import InputTooLarge, read_input
from emcsim.validation import ConfigError, show

__all__ = ["DELAY_UNITS", "LATENCY_SETTINGS", "LENGTH_UNITS", "MAX_PROFILE_BYTES",
           "MAX_SAMPLES_BYTES", "PROFILE_A", "PROFILE_B", "LatencySetting", "load_profile",
           "network_setting", "parse_profile", "profile_digest", "shipped_profile"]

#: Seconds per delay unit of a profile file.
DELAY_UNITS = {"s": 1, "ms": 1000, "us": 1000000}
#: Map units per length unit of a profile file (as divisors: metres / 10).
LENGTH_UNITS = {"m": METRES_PER_MAP_UNIT, "map": 1.0}
#: The largest profile file read: :data:`emcsim.config_sections.MAX_PROFILE_BYTES` (the
#: bound that ``network.latency_profile``'s spec states).
#: The largest CSV of samples read.
MAX_SAMPLES_BYTES = 64 << 20

_KINDS = ("ideal", "harq", "histogram", "samples")
_TOP = {"format", "name", "description", "delay_unit", "length_unit", "coverage_range",
        "guard", "link", "uplink", "downlink"}
_KEYS = {"ideal": {"kind"},
         "harq": {"kind", "name", "delays", "probs", "loss"},
         "histogram": {"kind", "name", "edges", "counts", "probs", "loss"},
         "samples": {"kind", "name", "csv", "column", "values", "loss"}}


@dataclass(frozen=True)
class LatencySetting:
    """An E2E latency setting ``delta``: the links' delays, the reach and the guard.

    Attributes
    ----------
    name : str
        Label, e.g. ``"delta1"``.
    uplink, downlink
        Each direction's delay model (:mod:`emcsim.network.delays`, possibly a
        :class:`~emcsim.network.delays.BandedDelay`), or ``None``: zero delay, no loss.
    coverage_range : float or None
        Server reach in map units; ``None`` covers the whole map with no
        line-of-sight test.
    guard_s : float or None
        The reply is sent this long before the agent's deadline, s; ``None``: the
        scenario's ``network.downlink_guard_s`` (0 on an ideal channel).
    source : str
        The profile file it was read from.
    """

    name: str
    uplink: Any
    downlink: Any
    coverage_range: float | None
    guard_s: float | None = None
    source: str = ""

    def __post_init__(self) -> None:
        r = self.coverage_range
        if r is not None and (not math.isfinite(r) or r <= 0.0):
            raise ValueError(
                f"coverage_range: {r!r} is not a positive finite number; "
                "allowed: a value > 0, or None for whole-map coverage"
            )

    @property
    def profile(self):
        """The uplink's delay model (the paper's settings use one HARQ ladder both ways)."""
        return self.uplink

    @property
    def ideal(self) -> bool:
        """True when both directions have zero latency and no loss."""
        return self.uplink is None and self.downlink is None

    @property
    def banded(self) -> bool:
        """True when a direction's delay depends on the distance to the server."""
        return isinstance(self.uplink, BandedDelay) or isinstance(self.downlink, BandedDelay)

    def guard(self, default_s: float) -> float:
        """The guard, s: 0 on an ideal channel, else :attr:`guard_s` or ``default_s``."""
        if self.ideal:
            return 0.0
        return default_s if self.guard_s is None else self.guard_s

    def scaled(self, s: float) -> LatencySetting:
        """The setting with its lengths (reach, band bounds) times ``s`` (the engine
        frame)."""
        def sc(d):
            return d.scaled(s) if isinstance(d, BandedDelay) else d

        return dataclasses.replace(
            self, uplink=sc(self.uplink), downlink=sc(self.downlink),
            coverage_range=None if self.coverage_range is None else self.coverage_range * s)

    def sample(self, rng: np.random.Generator, size: int | tuple[int, ...] | None = None
               ) -> float | np.ndarray:
        """Draw uplink latencies (s) with the uplink's model (not banded).

        The ideal link returns zeros and still consumes one uniform per
        message, so that a stream advances identically under every setting.
        """
        if self.uplink is None:
            rng.random(size)
            return 0.0 if size is None else np.zeros(size)
        return self.uplink.sample(rng, size)

    def describe(self) -> str:
        """The links in a few words: ``HARQ A`` or ``up HARQ A, down histogram x``."""
        def one(d) -> str:
            return "ideal link" if d is None else d.describe()

        if self.uplink == self.downlink:
            return one(self.uplink)
        return f"up {one(self.uplink)}, down {one(self.downlink)}"


def _err(where: str, key: str, value: Any, allowed: str) -> ConfigError:
    return ConfigError(f"{where}: {key}: {show(value)} is not allowed; allowed: {allowed}")


def _number(where: str, key: str, v: Any, lo: float = 0.0, strict: bool = False) -> float:
    ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) \
        and (v > lo if strict else v >= lo)
    if not ok:
        raise _err(where, key, v, f"a finite number {'>' if strict else '>='} {lo:g}")
    return float(v)


def _numbers(where: str, key: str, v: Any, delay: bool = False) -> list[float]:
    if not isinstance(v, list) or not v:
        raise _err(where, key, v, "a non-empty list of numbers")
    out = []
    for i, x in enumerate(v):
        if not (isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)):
            raise _err(where, f"{key}[{i}]", x, "a finite number")
        if x < 0:
            what = "a delay >= 0 (no message arrives before it is sent)" if delay \
                else "a value >= 0"
            raise _err(where, f"{key}[{i}]", x, what)
        out.append(float(x))
    return out


def _samples_csv(where: str, key: str, csv: Any, column: Any, folder: Path) -> list[float]:
    """The delays of a CSV column (in the file's delay unit)."""
    import pandas as pd

    if not isinstance(csv, str) or not csv:
        raise _err(where, key + ".csv", csv, "the path of a CSV file, relative to the "
                   "profile's folder")
    target = (folder / csv).resolve()
    if Path(csv).is_absolute() or not target.is_relative_to(folder.resolve()):
        raise _err(where, key + ".csv", csv, f"a path inside {folder.resolve()} (a profile "
                   "may not point outside its own folder)")
    try:  # a regular file only, read non-blocking and bounded (emcsim.paths)
        raw = read_input(f"{where}: {key}.csv", target, MAX_SAMPLES_BYTES, "CSV file")
    except InputTooLarge:
        raise _err(where, key + ".csv", csv, f"a CSV file up to {MAX_SAMPLES_BYTES >> 20} MiB") \
            from None
    try:
        frame = pd.read_csv(io.BytesIO(raw))
    except (ValueError, OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{where}: {key}.csv: {csv!r} is not a CSV file "
                          f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") \
            from None
    cols = [str(c) for c in frame.columns]
    if column is None:
        if len(cols) != 1:
            raise _err(where, key + ".column", column, "the header of one of " + ", ".join(
                repr(c) for c in cols[:8]) + f" (the CSV {csv!r} has {len(cols)} columns)")
        column = cols[0]
    if not isinstance(column, str) or column not in cols:
        raise _err(where, key + ".column", column, "one of " + ", ".join(repr(c)
                                                                      for c in cols[:8]))
    values = pd.to_numeric(frame[column], errors="coerce").to_numpy(dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(values) | (values < 0))
    if len(bad):
        row = int(bad[0])
        raise ConfigError(f"{where}: {key}.csv: {csv!r} row {row + 2}, column {column!r}: "
                          f"{show(str(frame[column].iloc[row]))} is not allowed; allowed: "
                          "a finite "
                          "delay >= 0")
    return values.tolist()


def _delay(t: Any, where: str, key: str, per_s: int, folder: Path):
    """One direction's (or band's) delay model from its table, or None (ideal)."""
    if not isinstance(t, dict):
        raise _err(where, key, t, "a table with kind = " + " | ".join(map(repr, _KINDS)))
    kind = t.get("kind")
    if kind not in _KINDS:
        raise _err(where, key + ".kind", kind, "one of " + ", ".join(map(repr, _KINDS)))
    for k in t:
        if k not in _KEYS[kind]:
            raise ConfigError(f"{where}: {key}.{k}: unknown key for kind {kind!r}; allowed "
                              "keys: " + ", ".join(sorted(_KEYS[kind])))
    if kind == "ideal":
        return None
    name = t.get("name", key)
    if not isinstance(name, str) or not name.isprintable() or len(name) > 200:
        raise _err(where, key + ".name", name, "a printable name")
    loss = t.get("loss", 0.0)
    try:
        if kind == "harq":
            delays = _numbers(where, key + ".delays", t.get("delays"), delay=True)
            probs = _numbers(where, key + ".probs", t.get("probs"))
            loss = _number(where, key + ".loss", loss)
            return HarqProfile(name, tuple(d / per_s for d in delays), tuple(probs), loss)
        if kind == "histogram":
            edges = _numbers(where, key + ".edges", t.get("edges"), delay=True)
            if ("counts" in t) == ("probs" in t):
                raise ConfigError(f"{where}: {key}: a histogram needs exactly one of counts "
                                  "and probs")
            loss = _number(where, key + ".loss", loss)
            if "probs" in t:
                weights = _numbers(where, key + ".probs", t["probs"])
                total = math.fsum(weights) + loss
                if abs(total - 1.0) > 1e-9:
                    raise ConfigError(f"{where}: {key}.probs: sum(probs) + loss = {total!r}; "
                                      "allowed: 1 within 1e-9 (or give counts)")
            else:
                weights = _numbers(where, key + ".counts", t["counts"])
            return HistogramDelay(name, tuple(e / per_s for e in edges), tuple(weights), loss)
        loss = _number(where, key + ".loss", loss)
        if ("csv" in t) == ("values" in t):
            raise ConfigError(f"{where}: {key}: samples need exactly one of csv and values")
        if "values" in t:
            values = _numbers(where, key + ".values", t["values"], delay=True)
        else:
            values = _samples_csv(where, key, t["csv"], t.get("column"), folder)
        return SampleDelay(name, tuple(v / per_s for v in values), loss)
    except ValueError as exc:  # the models' own checks name their field: the file's key
        if isinstance(exc, ConfigError):
            raise
        msg = str(exc)
        for field, file_key in (("latencies_s", "delays"), ("samples", "values"),
                                ("weights", "counts" if "counts" in t else "probs")):
            if msg.startswith(field + ":"):
                msg = file_key + msg[len(field):]
        raise ConfigError(f"{where}: {key}.{msg}") from None


def _direction(t: Any, where: str, key: str, per_s: int, per_map: float, folder: Path):
    """A direction's delay model: one table, or distance bands."""
    if isinstance(t, dict) and "bands" in t:
        extra = [k for k in t if k != "bands"]
        if extra:
            raise ConfigError(f"{where}: {key}.{extra[0]}: unknown key beside bands; allowed: "
                              "bands only (each band has its kind)")
        bands = t["bands"]
        if not isinstance(bands, list) or not bands or not all(isinstance(b, dict)
                                                               for b in bands):
            raise _err(where, key + ".bands", bands, "a list of tables ([[" + key
                       + ".bands]]), nearest first")
        upper, models = [], []
        for i, b in enumerate(bands):
            bk = f"{key}.bands[{i}]"
            if "up_to" in b:
                upper.append(_number(where, bk + ".up_to", b["up_to"], strict=True) / per_map)
            elif i == len(bands) - 1:
                upper.append(math.inf)
            else:
                raise ConfigError(f"{where}: {bk}.up_to: missing; allowed: a distance > 0 "
                                  "(only the last band may leave it out: every distance "
                                  "beyond)")
            models.append(_delay({k: v for k, v in b.items() if k != "up_to"}, where, bk,
                                 per_s, folder))
        try:
            return BandedDelay(tuple(upper), tuple(models))
        except ValueError as exc:
            raise ConfigError(f"{where}: {key}.{exc}") from None
    return _delay(t, where, key, per_s, folder)


def parse_profile(doc: Any, where: str = "profile", folder: str | Path = ".") -> LatencySetting:
    """A latency setting from a parsed profile file (module docstring).

    Parameters
    ----------
    doc : dict
        The parsed TOML document.
    where : str
        The file's name, for messages.
    folder : str or Path
        The folder that a ``samples`` CSV is relative to (and confined to).

    Raises
    ------
    ConfigError
        One line naming the file, the key, the value and what is allowed.
    """
    if not isinstance(doc, dict):
        raise ConfigError(f"{where}: not a table")
    for k in doc:
        if k not in _TOP:
            raise ConfigError(f"{where}: {k}: unknown key; allowed keys: "
                              + ", ".join(sorted(_TOP)))
    if doc.get("format", 1) != 1 or isinstance(doc.get("format"), bool):
        raise _err(where, "format", doc.get("format"), "1")
    name = doc.get("name", Path(where).stem)
    if not isinstance(name, str) or not name.isprintable() or not name or len(name) > 200:
        raise _err(where, "name", name, "a printable name of at most 200 characters")
    if not isinstance(doc.get("description", ""), str):
        raise _err(where, "description", doc.get("description"), "a string")
    unit = doc.get("delay_unit")
    if unit not in DELAY_UNITS:
        raise _err(where, "delay_unit", unit, "one of " + ", ".join(map(repr, DELAY_UNITS))
                   + " (the unit of every delay in the file)")
    lunit = doc.get("length_unit", "m")
    if lunit not in LENGTH_UNITS:
        raise _err(where, "length_unit", lunit, "one of " + ", ".join(map(repr, LENGTH_UNITS)))
    per_s, per_map = DELAY_UNITS[unit], LENGTH_UNITS[lunit]
    reach = None
    if "coverage_range" in doc:
        reach = _number(where, "coverage_range", doc["coverage_range"], strict=True) / per_map
    guard = None if "guard" not in doc else _number(where, "guard", doc["guard"]) / per_s
    folder = Path(folder)
    if "link" in doc:
        if "uplink" in doc or "downlink" in doc:
            raise ConfigError(f"{where}: link is given with uplink or downlink; allowed: "
                              "[link] for both directions, or [uplink] and [downlink]")
        up = down = _direction(doc["link"], where, "link", per_s, per_map, folder)
    else:
        missing = [k for k in ("uplink", "downlink") if k not in doc]
        if missing:
            raise ConfigError(f"{where}: {missing[0]}: missing; allowed: [link] for both "
                              "directions, or [uplink] and [downlink]")
        up = _direction(doc["uplink"], where, "uplink", per_s, per_map, folder)
        down = _direction(doc["downlink"], where, "downlink", per_s, per_map, folder)
    for key, d in (("uplink", up), ("downlink", down)):
        if isinstance(d, BandedDelay):
            _check_reach(where, key if "link" not in doc else "link", d, reach, lunit)
    return LatencySetting(name, up, down, reach, guard, str(where))


def _check_reach(where: str, key: str, d: BandedDelay, reach: float | None,
                 lunit: str) -> None:
    """Distance bands must reach every distance a server covers."""
    if math.isinf(d.reach) or (reach is not None and d.reach >= reach):
        return
    f = LENGTH_UNITS[lunit]
    have = f"the bands end at {d.reach * f:g} {lunit}"
    if reach is None:
        raise ConfigError(f"{where}: {key}.bands: {have} but coverage_range is not given "
                          "(the whole map is covered); allowed: a last band without up_to, "
                          "or a coverage_range within the bands")
    raise ConfigError(f"{where}: {key}.bands: {have}, short of coverage_range = "
                      f"{reach * f:g} {lunit}; allowed: bands that reach the coverage range "
                      "(or a last band without up_to)")


@functools.lru_cache(maxsize=64)
def _load(path: str, mtime_ns: int, size: int) -> tuple[LatencySetting, str]:
    p = Path(path)
    try:  # a regular file only, read non-blocking and bounded (emcsim.paths)
        raw = read_input("", p, MAX_PROFILE_BYTES, "latency profile")
    except InputTooLarge:
        raise ConfigError(f"{p}: the latency profile is larger than {MAX_PROFILE_BYTES} "
                          "bytes; allowed: a TOML file up to 1 MiB") from None
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: the latency profile is not UTF-8 text (offset "
                          f"{exc.start})") from None
    except (tomllib.TOMLDecodeError, ValueError, RecursionError) as exc:
        raise ConfigError(f"{p}: malformed TOML ({str(exc).splitlines()[0][:200]})") from None
    setting = parse_profile(doc, str(p), p.parent)
    h = hashlib.sha256(raw)
    for d in (setting.uplink, setting.downlink):  # a CSV's values count by their content
        for m in (d.delays if isinstance(d, BandedDelay) else (d,)):
            if isinstance(m, SampleDelay):
                h.update(np.asarray(m.values_s).tobytes())
    return setting, h.hexdigest()


def _stat(path: str | Path) -> tuple[str, int, int]:
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the latency profile ({exc.strerror})") from None
    return str(p.resolve()), st.st_mtime_ns, st.st_size


def load_profile(path: str | Path) -> LatencySetting:
    """Read and validate a latency profile file (kept per path, modification time and
    size).

    Raises
    ------
    ConfigError
        An unreadable or malformed file, or any problem of :func:`parse_profile`.
    """
    setting, _ = _load(*_stat(path))
    return dataclasses.replace(setting, source=str(path)) if setting.source != str(path) \
        else setting


def profile_digest(path: str | Path) -> str:
    """SHA-256 of a profile file's bytes and of the delays of its CSV files (part of the
    scenario's content hash); ``"missing:<path>"`` when it cannot be read."""
    try:
        return _load(*_stat(path))[1]
    except ConfigError:
        return f"missing:{path}"


def network_setting(net) -> LatencySetting:
    """The latency setting of a scenario's ``[network]`` (in map units): the profile file
    ``network.latency_profile``, else the paper's ``network.latency``; with
    ``network.coverage_range`` as its reach when that is above 0.

    Raises
    ------
    ConfigError
        A bad profile file; a profile that sets its own guard while
        ``network.downlink_guard_s`` is changed too; a reach beyond a profile's distance
        bands.
    """
    if not net.latency_profile:
        setting = LATENCY_SETTINGS[net.latency]
    else:
        setting = load_profile(net.latency_profile)
        default = next(f.default for f in dataclasses.fields(net)
                       if f.name == "downlink_guard_s")
        if setting.guard_s is not None and net.downlink_guard_s != default:
            raise ConfigError(f"network.downlink_guard_s: {net.downlink_guard_s} is given with "
                              f"the latency profile {Path(setting.source).name}, which sets "
                              f"its own guard ({setting.guard_s * 1000:g} ms); allowed: the "
                              "guard in one place (leave downlink_guard_s at its default, or "
                              "remove guard from the profile)")
    if net.coverage_range > 0.0:
        for key, d in (("uplink", setting.uplink), ("downlink", setting.downlink)):
            if isinstance(d, BandedDelay) and d.reach < net.coverage_range:
                raise ConfigError(f"network.coverage_range: {net.coverage_range:g} map units "
                                  f"reaches beyond the {key} bands of the latency profile "
                                  f"{Path(setting.source).name} (they end at {d.reach:g} map "
                                  "units); allowed: a reach within the bands")
        setting = dataclasses.replace(setting, coverage_range=float(net.coverage_range))
    return setting


def shipped_profile(k: int) -> Path:
    """The path of the shipped profile file of the paper's setting ``delta<k>``."""
    return Path(str(resources.files("emcsim.network") / "latency_profiles" / f"delta{k}.toml"))


LATENCY_SETTINGS: dict[int, LatencySetting] = {k: load_profile(shipped_profile(k))
                                               for k in range(5)}
"""The E2E latency settings ``delta`` of paper V-B (Table I: values 0-4), read from the
shipped files ``emcsim/network/latency_profiles/delta<k>.toml``.

``delta0`` is the perfect network of scenario 1 (ideal channel, whole map covered).
``delta1`` (profile A, range 0.4, the default) and ``delta2`` (profile B, range 0.2,
"higher re-transmission probability and shorter coverage") follow the paper's text;
``delta3`` (A, 0.2) and ``delta4`` (B, 0.4) complete the 2x2 combination, which the paper
does not spell out.
"""

PROFILE_A: HarqProfile = LATENCY_SETTINGS[1].uplink
"""5G NR mid-band (paper IV-B): 1 % first-attempt block error, 10x fewer per step."""

PROFILE_B: HarqProfile = LATENCY_SETTINGS[2].uplink
"""Worse channel: 10 % first-attempt block error, 10x fewer per step."""
