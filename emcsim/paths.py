"""Path-like scenario fields: one rule for all of them (docs/design.md, "Paths").

A field is path-like when its :func:`~emcsim.validation.spec` says so
(``spec("", path="file", max_bytes=...)``); :func:`path_fields` finds them all, so a field
declared that way later is covered without another line here. For every such field, fixed
or swept (a sweep axis, alone or inside a multi-field axis), in a scenario file or through
``--set``:

1. a relative value is resolved against the scenario file's folder (the *root*; the
   working directory for a command without a scenario file), symlinks followed;
2. the resolved path must lie inside the root (an absolute value is allowed when it does);
3. it must be a regular file (not a directory, FIFO, device or socket) of at most the
   field's ``max_bytes`` (default :data:`MAX_INPUT_BYTES`), and it is read through
   :func:`read_input`, which opens it without blocking and reads at most that many bytes.

An empty value means "not given". Code that builds a :class:`~emcsim.config.Scenario`
itself is trusted as the code is: its paths are taken as given (relative ones against the
working directory), and rule 3 still holds when the file is read.
"""

from __future__ import annotations

import dataclasses
import errno
import functools
import os
import stat
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from emcsim.config_sections import SECTIONS
from emcsim.validation import ConfigError, key_text, parse_literal, parse_overrides, show

__all__ = ["MAX_INPUT_BYTES", "InputTooLarge", "check_input", "confine", "confine_overrides",
           "confine_document", "file_kind", "path_fields", "read_input",
           "working_dir_overrides"]

#: The largest file a path-like field may name unless its spec says otherwise, bytes.
MAX_INPUT_BYTES = 16 << 20


def path_fields() -> dict[str, dict[str, Any]]:
    """Every path-like field of the scenario's sections: ``{"world.source": metadata}``."""
    return {k: dict(v) for k, v in _path_fields()}


@functools.lru_cache(maxsize=1)
def _path_fields() -> tuple[tuple[str, Mapping[str, Any]], ...]:
    return tuple((f"{key}.{f.name}", f.metadata) for key, sec in SECTIONS.items()
                 for f in dataclasses.fields(sec)  # type: ignore[arg-type]
                 if f.metadata.get("path") is not None)


def _limit(meta: Mapping[str, Any]) -> int:
    return int(meta.get("max_bytes") or MAX_INPUT_BYTES)


def file_kind(mode: int) -> str:
    """What a file of this ``st_mode`` is, for a message (``"a FIFO"``)."""
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISREG, "a regular file")):
        if test(mode):
            return name
    return "not a regular file"


def confine(label: str, value: Any, root: str | os.PathLike[str], origin: str) -> Any:
    """``value`` resolved against ``root`` and confined to it (rules 1 and 2).

    Parameters
    ----------
    label : str
        How the message names the value (``world.source``, ``--set world.source``,
        ``sweep.axes.world.source[1]``).
    value
        The value; anything but a non-empty string is returned as it is (the section's
        validation then names a wrong type).
    root : path
        The folder the value may not leave.
    origin : str
        What the root is, for the message (``the folder of the scenario file a/b.toml``).

    Raises
    ------
    ConfigError
        The resolved path leaves ``root``, or the value cannot be a path (a NUL byte).
    """
    if not isinstance(value, str) or value == "":
        return value
    base = Path(root).resolve()
    if "\x00" in value:
        raise ConfigError(f"{label}: {show(value)} is not allowed; allowed: a file path "
                          "without NUL characters")
    try:
        target = (base / value).resolve()
    except (OSError, RuntimeError) as exc:  # a symlink loop
        raise ConfigError(f"{label}: {show(value)} cannot be resolved ({exc}); allowed: a "
                          f"file inside {base}") from None
    if not target.is_relative_to(base):
        raise ConfigError(f"{label}: {show(value)} leaves {origin} (it resolves to "
                          f"{target}); allowed: a file inside {base}")
    return str(target)


class InputTooLarge(ConfigError):
    """A file larger than the limit of what reads it."""


def _head(label: str, path: str | os.PathLike[str], what: str) -> str:
    """The start of a message: ``label: cannot read 'path'`` (``path: cannot read the
    <what>`` without a label)."""
    return f"{label}: cannot read {show(str(path))}" if label else \
        f"{path}: cannot read the {what}"


def check_input(label: str, path: str | os.PathLike[str], max_bytes: int = MAX_INPUT_BYTES,
                what: str = "file") -> os.stat_result:
    """Rule 3 without opening anything: ``path`` is a regular file of at most ``max_bytes``.

    Raises
    ------
    ConfigError
        Missing, unreadable, not a regular file, or too large (:class:`InputTooLarge`); the
        message names ``label`` (else starts with the path), the path and the limit.
    """
    try:
        st = os.stat(path)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{_head(label, path, what)} ({getattr(exc, 'strerror', None) or exc}); "
                          f"allowed: an existing {what}") from None
    _check_stat(label, path, st, max_bytes, what)
    return st


def _regular(what: str) -> str:
    return "a regular file" if what == "file" else f"a regular file (a {what})"


def _check_stat(label: str, path: str | os.PathLike[str], st: os.stat_result,
                max_bytes: int, what: str) -> None:
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"{_head(label, path, what)}: it is {file_kind(st.st_mode)}; allowed: "
                          f"{_regular(what)}")
    if st.st_size > max_bytes:
        raise InputTooLarge(f"{_head(label, path, what)}: it has {st.st_size} bytes; allowed: a "
                            f"{what} of at most {max_bytes} bytes ({_size(max_bytes)})")


def _size(n: int) -> str:
    return f"{n / (1 << 20):g} MiB" if n >= 1 << 20 else f"{n / 1024:g} KiB"


def read_input(label: str, path: str | os.PathLike[str], max_bytes: int = MAX_INPUT_BYTES,
               what: str = "file") -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (rule 3), read safely.

    The file is opened non-blocking (a FIFO does not block the open) and checked on the
    open descriptor (``fstat``): whatever the path names by then, only a regular file is
    read, and never more than ``max_bytes + 1`` bytes.

    Raises
    ------
    ConfigError
        As :func:`check_input`.
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except (OSError, ValueError) as exc:
        if getattr(exc, "errno", None) == errno.EISDIR:
            raise ConfigError(f"{_head(label, path, what)}: it is a directory; allowed: "
                              f"{_regular(what)}") from None
        raise ConfigError(f"{_head(label, path, what)} ({getattr(exc, 'strerror', None) or exc}); "
                          f"allowed: an existing {what}") from None
    try:
        _check_stat(label, path, os.fstat(fd), max_bytes, what)
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        chunks, left = [], max_bytes + 1
        while left > 0:
            chunk = os.read(fd, min(left, 1 << 20))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
    except OSError as exc:
        raise ConfigError(f"{_head(label, path, what)} ({exc.strerror or exc}); allowed: a "
                          f"readable {what}") from None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) > max_bytes:  # it grew since the check
        raise InputTooLarge(f"{_head(label, path, what)}: it has more than {max_bytes} bytes; "
                            f"allowed: a {what} of at most {max_bytes} bytes")
    return data


def _confined_checked(label: str, value: Any, root: str | os.PathLike[str], origin: str,
                      meta: Mapping[str, Any]) -> Any:
    out = confine(label, value, root, origin)
    if isinstance(out, str) and out and meta.get("path") == "file":
        check_input(label, out, _limit(meta))
    return out


def confine_overrides(overrides: Mapping[str, Any], root: str | os.PathLike[str],
                      origin: str, label: str = "--set") -> dict[str, Any]:
    """``overrides`` (as from ``--set``) with every path-like value confined to ``root``
    and checked (rules 1-3); other values unchanged. Values may be TOML literals."""
    fields = path_fields()
    out = dict(overrides)
    for key, raw in overrides.items():
        k = key.strip() if isinstance(key, str) else key
        if k in fields:
            value = parse_literal(raw) if isinstance(raw, str) else raw
            out[key] = _confined_checked(f"{label} {key_text(k)}", value, root, origin,
                                         fields[k])
    return out


def working_dir_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``--set section.key=value`` items of a script (no scenario file to confine them to):
    parsed (:func:`~emcsim.validation.parse_overrides`) and every path-like value confined
    to the working directory (:func:`confine_overrides`)."""
    return confine_overrides(parse_overrides(items), Path.cwd(), "the working directory")


def confine_document(data: Any, root: str | os.PathLike[str], origin: str) -> Any:
    """A parsed scenario file (the TOML document) with every path-like value, fixed or on
    a sweep axis (alone or inside a multi-field axis), confined to ``root`` and checked
    (rules 1-3). Anything malformed is left for :meth:`~emcsim.config.Scenario.from_dict`
    to refuse.

    Raises
    ------
    ConfigError
        Naming the field (``world.source``) or the axis entry
        (``sweep.axes.world.source[1]``).
    """
    if not isinstance(data, dict):
        return data
    fields = path_fields()
    out = dict(data)
    for dotted, meta in fields.items():
        sec, name = dotted.split(".")
        table = out.get(sec)
        if isinstance(table, dict) and name in table:
            out[sec] = {**table, name: _confined_checked(dotted, table[name], root, origin,
                                                         meta)}
    sweep = out.get("sweep")
    axes = sweep.get("axes") if isinstance(sweep, dict) else None
    if not isinstance(axes, dict):
        return out
    new_axes = {}
    for key, values in axes.items():
        names = [k.strip() for k in key.split(",")] if isinstance(key, str) else []
        hit = [i for i, n in enumerate(names) if n in fields]
        if not hit or not isinstance(values, list):
            new_axes[key] = values
            continue
        entries = []
        for j, v in enumerate(values):
            if len(names) > 1 and not (isinstance(v, list) and len(v) == len(names)):
                entries.append(v)  # refused by the sweep's own check
                continue
            parts = list(v) if len(names) > 1 else [v]
            for i in hit:
                parts[i] = _confined_checked(f"sweep.axes.{key_text(key)}[{j}]", parts[i],
                                             root, origin, fields[names[i]])
            entries.append(parts if len(names) > 1 else parts[0])
        new_axes[key] = entries
    out["sweep"] = {**sweep, "axes": new_axes}
    return out
