"""Deprecated: moved to :mod:`emcsim.planning.search` (issue 20); this path goes in 0.2."""

from emcsim.experiments._moved import moved

__getattr__ = moved(__name__, ("emcsim.planning.search", "emcsim.planning.verdict",
                                "emcsim.planning.result", "emcsim.planning.grid",
                                "emcsim.planning.frontier"))
