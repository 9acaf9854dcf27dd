"""Validation machinery of the scenario sections, and the TOML writer (tomli-w).

Every config field declares its allowed values with :func:`spec`; :class:`_Section`
checks them on construction, so a bad value raises :class:`ConfigError` whose message
names the field (``mpc.c``), the value and what is allowed. A ``dict`` exists only at
the TOML/CLI edge.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import tomllib
import types
import typing
from dataclasses import field
from typing import Any

from emcsim.suggest import did_you_mean

__all__ = ["PATH_KINDS", "ConfigError", "ScenarioNote", "UnstableQueueWarning", "check_bool",
           "check_callable", "check_int", "check_path", "dict_to_toml", "parse_literal",
           "parse_overrides", "show", "spec"]


class ConfigError(ValueError):
    """A scenario value is unknown, of the wrong type or out of range."""


#: The kinds of path-like fields (:func:`spec`'s ``path``): ``"file"``, a file emcsim reads.
PATH_KINDS = ("file",)


class ScenarioNote(UserWarning):
    """Something the scenario says that has no effect (a fixed value a sweep axis replaces):
    allowed, and said once (the command line prints it as ``emcsim: note: ...``)."""


class UnstableQueueWarning(UserWarning):
    """A background load with lambda >= mu: allowed, but the queue grows without bound."""


def spec(
    default: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    choices: tuple[Any, ...] | None = None,
    length: int | None = None,
    doc: str = "",
    dim: str | None = None,
    added: bool = False,
    path: str | None = None,
    max_bytes: int | None = None,
) -> Any:
    """Declare a config field with its default and its allowed values.

    Parameters
    ----------
    default
        Default value (tuples for sequences).
    lo, hi : float, optional
        Inclusive bounds, applied to a scalar or to every element of a tuple.
    choices : tuple, optional
        The allowed values of a string field.
    length : int, optional
        Required length of a tuple field.
    doc : str
        One line with the meaning and unit, shown in error messages.
    dim : {"length", "speed"}, optional
        A length (map units) or a speed (map units per second): a scenario that declares
        ``world.length_unit = "m"`` gives it in metres (or metres per second), converted
        once (:meth:`emcsim.config.Scenario.in_map_units`).
    added : bool
        A field added after scenarios were first stored, whose default keeps the behaviour
        from before it existed: at its default it is left out of
        :attr:`emcsim.config.Scenario.content_hash`, so a scenario that does not use it keeps
        the identity (and its stored results) it had.
    path : {"file"}, optional
        A path-like field: ``"file"`` is a file emcsim reads. Every such field, fixed or
        swept, in a scenario file or through ``--set``, is resolved against the scenario
        file's folder and confined to it, and only a regular file of at most ``max_bytes``
        bytes is read (:mod:`emcsim.paths`; docs/design.md, "Paths"). An empty value is
        "not given".
    max_bytes : int, optional
        With ``path``: the largest file read, bytes (default
        :data:`emcsim.paths.MAX_INPUT_BYTES`).
    """
    if path is not None and path not in PATH_KINDS:
        raise ValueError(f"path: {path!r} is not a path kind; allowed: "
                         + ", ".join(map(repr, PATH_KINDS)))
    if max_bytes is not None and path is None:
        raise ValueError("max_bytes: given without path=")
    meta = {"lo": lo, "hi": hi, "choices": choices, "length": length, "doc": doc, "dim": dim,
            "added": added, "path": path, "max_bytes": max_bytes}
    return field(default=default, metadata=meta)


def show(value: Any, limit: int = 120) -> str:
    """``repr(value)`` for a message: one line, at most about ``limit`` characters.

    Integers too long to print (Python refuses more than 4300 digits) are described by
    their size instead.
    """
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 256:
        return f"<an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits>"
    try:
        text = repr(value)
    except ValueError:  # a nested integer too long to print
        return f"<a {type(value).__name__} too large to show>"
    return text if len(text) <= limit else text[: limit - 20] + " ... " + text[-15:]


def _allowed(meta: dict[str, Any]) -> str:
    if meta["choices"] is not None:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    lo, hi = meta["lo"], meta["hi"]
    if lo is not None and hi is not None:
        return f"a value in [{lo}, {hi}]"
    if lo is not None:
        return f"a value >= {lo}"
    if hi is not None:
        return f"a value <= {hi}"
    return "any value"


def _base_type(tp: Any) -> Any:
    """Return (kind, element type) of a field annotation."""
    origin = typing.get_origin(tp)
    if origin is tuple:
        return tuple, typing.get_args(tp)[0]
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return _base_type(args[0])[0], None
    return tp, None


def _check_scalar(name: str, value: Any, tp: Any, meta: dict[str, Any]) -> Any:
    given = value  # shown as given in a message (only when one is raised)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name}: {show(given)} is not a boolean; allowed: true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name}: {show(given)} is not an integer; allowed: an integer, "
                              f"{_allowed(meta)}")
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{name}: {show(given)} is not a number; allowed: {_allowed(meta)}")
        try:
            value = float(value)
        except OverflowError:
            raise ConfigError(f"{name}: {show(given)} is out of range; allowed: "
                              f"{_allowed(meta)}") from None
        if not math.isfinite(value):
            raise ConfigError(f"{name}: {show(given)} is not finite; allowed: {_allowed(meta)}")
    elif tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name}: {show(given)} is not a string; allowed: {_allowed(meta)}")
    if meta["choices"] is not None and value not in meta["choices"]:
        raise ConfigError(f"{name}: {show(given)} is not allowed; allowed: {_allowed(meta)}")
    if meta["lo"] is not None and value < meta["lo"]:
        raise ConfigError(f"{name}: {show(given)} is out of range; allowed: {_allowed(meta)}")
    if meta["hi"] is not None and value > meta["hi"]:
        raise ConfigError(f"{name}: {show(given)} is out of range; allowed: {_allowed(meta)}")
    return value


#: The longest value of a path-like field, characters.
MAX_PATH_CHARS = 4096


def _check_field(name: str, value: Any, annotation: Any, meta: dict[str, Any]) -> Any:
    if value is None and "None" in str(annotation):
        return None
    if meta.get("path") is not None and isinstance(value, str) and (
            not value.isprintable() or len(value) > MAX_PATH_CHARS):
        raise ConfigError(f"{name}: {show(value)} is not allowed; allowed: a file path of at "
                          f"most {MAX_PATH_CHARS} printable characters")
    kind, elem = _base_type(annotation)
    if kind is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{name}: {show(value)} is not a list; allowed: a list of "
                              f"{meta['length'] or 'any number of'} values, each {_allowed(meta)}")
        if meta["length"] is not None and len(value) != meta["length"]:
            raise ConfigError(f"{name}: {show(list(value))} has {len(value)} values; allowed: "
                              f"exactly {meta['length']}")
        return tuple(_check_scalar(f"{name}[{i}]", v, elem, meta) for i, v in enumerate(value))
    return _check_scalar(name, value, kind, meta)


@functools.cache
def _field_types(cls: type) -> tuple[tuple[str, Any, dict[str, Any]], ...]:
    """A section class's fields: (name, evaluated annotation, metadata) each, worked out once
    a class, as they cannot change (``typing.get_type_hints`` evaluated the postponed
    annotations again at every section built: 0.27 ms a section, most of the 2.3 ms that
    building a cell scenario took)."""
    hints = typing.get_type_hints(cls)
    return tuple((f.name, hints[f.name], dict(f.metadata)) for f in dataclasses.fields(cls))


class _Section:
    """Mixin: validation of every field on construction, dict round trip."""

    _section: typing.ClassVar[str] = ""

    def __post_init__(self) -> None:
        for name, hint, meta in _field_types(type(self)):
            checked = _check_field(f"{self._section}.{name}", getattr(self, name), hint, meta)
            object.__setattr__(self, name, checked)
        self._check()

    def _check(self) -> None:
        """Cross-field checks of a section (override)."""

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> typing.Self:
        """Build a section from a TOML table, refusing unknown keys."""
        if not isinstance(data, dict):
            raise ConfigError(f"{cls._section}: {show(data)} is not a table")
        names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        for key in data:
            if key not in names:
                hint = did_you_mean(f"{cls._section}.{key}" if isinstance(key, str) else "",
                                    [f"{cls._section}.{n}" for n in names])
                raise ConfigError(f"{cls._section}.{key_text(key)}: unknown key{hint or ';'} "
                                  "allowed keys: " + ", ".join(sorted(names)))
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        """Return the section as plain TOML-ready values."""
        out = {}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            if v is not None:
                out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


def key_text(key: Any) -> str:
    """A key as it may appear in a one-line message (``repr`` unless plain printable text)."""
    return key if isinstance(key, str) and key.isprintable() else show(key)


def parse_literal(text: str) -> Any:
    """Parse a TOML literal (``20``, ``0.5``, ``true``, ``[1, 2]``); else the string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except (tomllib.TOMLDecodeError, ValueError, RecursionError):
        return text


def dict_to_toml(d: dict[str, Any]) -> str:
    """Write a nested dict of scalars, lists and tables as TOML, with :mod:`tomli_w`.

    tomli-w escapes what TOML requires (control characters, DEL, quotes), quotes keys that
    are not bare (``"world.map_id"``) and writes each array one element per line; what it
    writes, :mod:`tomllib` reads back equal.
    """
    import tomli_w

    return tomli_w.dumps(d)


def parse_overrides(pairs: list[str] | tuple[str, ...]) -> dict[str, str]:
    """``["mpc.c=20", ...]`` (as from ``--set``) as ``{"mpc.c": "20", ...}``.

    Raises
    ------
    ConfigError
        A pair without ``=`` or without a key, or a key given twice.
    """
    out = {}
    for p in pairs:
        if "=" not in p:
            raise ConfigError(f"--set: {show(p)} has no '='; allowed: --set SECTION.KEY=VALUE "
                              f"(one word: --set {key_text(p.strip())}=VALUE)")
        k, v = p.split("=", 1)
        if not k.strip():
            raise ConfigError(f"--set: {show(p)} has no key before '='; allowed: "
                              "section.key=value, such as mpc.c=20")
        if k.strip() in out:
            raise ConfigError(f"--set: {k.strip()} is given twice ({show(out[k.strip()])} and "
                              f"{show(v.strip())}); allowed: each key once")
        out[k.strip()] = v.strip()
    return out


# -- the arguments of the public functions -----------------------------------------------------
def check_int(name: str, value: Any, lo: int, hi: int) -> int:
    """An integer argument in ``[lo, hi]``: TypeError naming ``name`` for a non-integer (a
    ``bool``, a float, a string), :class:`ConfigError` for a value outside."""
    import numbers

    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name}: {show(value)} is not an integer; allowed: an integer in "
                        f"[{lo}, {hi}]")
    if not lo <= value <= hi:
        raise ConfigError(f"{name}: {show(value)} is out of range; allowed: an integer in "
                          f"[{lo}, {hi}]")
    return int(value)


def check_bool(name: str, value: Any) -> bool:
    """A boolean argument: TypeError naming ``name`` otherwise (``"yes"``, 1)."""
    if not isinstance(value, bool):
        raise TypeError(f"{name}: {show(value)} is not a bool; allowed: True or False")
    return value


def check_path(name: str, value: Any, of: str = "") -> Any:
    """A path argument (a str or an ``os.PathLike``): TypeError naming ``name`` otherwise;
    ``of`` says what it is the path of (``" of a result store"``)."""
    if not isinstance(value, str | os.PathLike):
        raise TypeError(f"{name}: {show(value)} is not a path; allowed: a str or a "
                        f"pathlib.Path{of}")
    return value


def check_callable(name: str, value: Any) -> Any:
    """None or a callable argument."""
    if value is not None and not callable(value):
        raise TypeError(f"{name}: {show(value)} is not callable; allowed: a function or None")
    return value
