"""The planner's old import paths, kept for one release (until 0.2) with a warning.

The planner moved from :mod:`emcsim.experiments` to :mod:`emcsim.planning` (issue 20).
Each old module is a few lines that call :func:`moved`: any name read from it (``from
emcsim.experiments.sla import plan_capacity``, ``sla.plan_capacity``) is the new module's
object, with a :class:`DeprecationWarning` that names the new path. The new modules are
imported by name (:func:`importlib.import_module`), so the import graph keeps its one
direction: :mod:`emcsim.experiments` never imports :mod:`emcsim.planning`.
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable
from typing import Any

__all__ = ["moved"]


def moved(old: str, new: tuple[str, ...]) -> Callable[[str], Any]:
    """A module's ``__getattr__`` forwarding ``old`` to the modules ``new`` (searched in
    order). ``dir()`` of the old module does not list the forwarded names: tools that read
    every listed name (pytest's doctest collection) would warn for each."""
    def __getattr__(name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        for target in new:
            mod = importlib.import_module(target)
            if hasattr(mod, name):
                warnings.warn(f"{old} is deprecated and goes in emcsim 0.2; import {name} "
                              f"from {target}", DeprecationWarning, stacklevel=2)
                return getattr(mod, name)
        raise AttributeError(f"module {old!r} has no attribute {name!r}")

    return __getattr__
