""""Did you mean": the closest of a set of known names to a mistyped one (difflib).

One rule for every message that refuses a name (a command, a scenario key, a figure, a
sweep, a cell label): :func:`did_you_mean` gives ``"; did you mean 'sweep'?"`` (or ``""``
when nothing is close), to be put right after the part of the message that names what was
typed. Closeness is difflib's Ratcliff/Obershelp ratio (at least :data:`CUTOFF`, as
:func:`difflib.get_close_matches`), compared case-insensitively; a best match that ties
with another is no suggestion; a name that is a known name's last dotted part
(``max_ticks`` for ``mpc.max_ticks``) is suggested even when the ratio is lower.

Examples
--------
>>> did_you_mean("swep", ["run", "sweep", "study"])
"; did you mean 'sweep'?"
>>> did_you_mean("mpc.max_tick", ["mpc.c", "mpc.max_ticks", "network.agents"])
"; did you mean 'mpc.max_ticks'?"
>>> did_you_mean("max_ticks", ["mpc.c", "mpc.max_ticks"])
"; did you mean 'mpc.max_ticks'?"
>>> did_you_mean("zzz", ["run", "sweep"])
''
>>> did_you_mean("5g", ["5a", "5b"])  # a tie: no guess
''
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable

__all__ = ["CUTOFF", "closest", "did_you_mean"]

#: The least similarity ratio of a suggestion (difflib's default).
CUTOFF = 0.6


def closest(word: str, known: Iterable[str], n: int = 1) -> list[str]:
    """The up to ``n`` known names closest to ``word``, best first: none when nothing is
    close enough, or when the best ties with another (a guess between equals misleads)."""
    names = list(dict.fromkeys(str(k) for k in known))
    if not isinstance(word, str) or not names:
        return []
    w = word.strip().lower()
    tail = [k for k in names if "." in k and k.lower().rsplit(".", 1)[1] == w]
    if tail:
        return tail[:n]
    scored = []
    for k in names:
        m = difflib.SequenceMatcher(None, w, k.lower())
        if m.real_quick_ratio() >= CUTOFF and m.quick_ratio() >= CUTOFF:
            r = m.ratio()
            if r >= CUTOFF and k != word:
                scored.append((r, k))
    scored.sort(key=lambda t: -t[0])
    if len(scored) > 1 and scored[0][0] == scored[1][0] and n == 1:
        return []
    return [k for _, k in scored[:n]]


def did_you_mean(word: str, known: Iterable[str]) -> str:
    """``"; did you mean 'X'?"`` for the known name closest to ``word``, else ``""``."""
    best = closest(word, known)
    return f"; did you mean {best[0]!r}?" if best else ""
