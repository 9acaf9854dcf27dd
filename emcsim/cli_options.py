"""The pieces of ``emcsim``'s one grammar (:mod:`emcsim.cli` builds the parser from them):
the parser class whose errors are one line with a "did you mean", the options every
command speaks (:data:`COMMON`) and the refusals a command declares for the ones it cannot
give a meaning to, and the helpers that add each option with its one wording.
"""

from __future__ import annotations

import argparse
import os
import sys
import typing
from collections.abc import Sequence
from pathlib import Path

from emcsim.commands import one_line
from emcsim.suggest import did_you_mean
from emcsim.validation import show

__all__ = ["COMMON", "FIGURE_NAMES", "refused"]

#: The figure names of ``emcsim plot --figure`` (:data:`emcsim.plots.paper.FIGURES`).
FIGURE_NAMES = ("5a", "5b", "5c", "5d", "5e", "5f", "6", "7", "8")


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors on one line that points to the command's own ``--help``,
    a "did you mean" for a mistyped choice (a command, a figure, a controller) or option,
    and the ``--set KEY=VALUE`` hint for a pair written without ``=``."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")

    def _check_value(self, action: argparse.Action, value: typing.Any) -> None:
        if action.choices is not None and value not in action.choices:
            shown = ", ".join(map(repr, action.choices))
            what = "command" if isinstance(action, argparse._SubParsersAction) else "choice"
            raise argparse.ArgumentError(
                action, f"invalid {what}: {value!r}{did_you_mean(str(value), action.choices)}"
                        f" (choose from {shown})")

    def parse_args(self, args: Sequence[str] | None = None,  # type: ignore[override]
                   namespace: argparse.Namespace | None = None) -> argparse.Namespace:
        argv = list(sys.argv[1:] if args is None else args)
        ns, extras = self.parse_known_args(argv, namespace)
        target = _subparsers(self).get(getattr(ns, "command", None) or "", self)
        _check_set_pairs(target, getattr(ns, "set", None) or [], argv)
        if extras:
            options = [s for a in target._actions for s in a.option_strings]
            flags = [e.split("=", 1)[0] for e in extras if e.startswith("-")]
            hint = did_you_mean(flags[0], options) if flags else ""
            target.error("unrecognized arguments: " + " ".join(extras) + hint)
        return ns


def _subparsers(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """The sub-command parsers of ``p`` by name (none for a sub-command's own parser)."""
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    return {}


def _check_set_pairs(parser: argparse.ArgumentParser, pairs: Sequence[str],
                     argv: Sequence[str]) -> None:
    """A ``--set`` value without ``=`` is refused at once, with the pair it was meant to be
    when the next word looks like its value (``--set mpc.c 20``: ``--set mpc.c=20``)."""
    for pair in pairs:
        if "=" in pair:
            continue
        after = None
        for i, tok in enumerate(argv[:-1]):
            if tok == "--set" and argv[i + 1] == pair:
                nxt = argv[i + 2] if i + 2 < len(argv) else None
                after = nxt if nxt is not None and not nxt.startswith("-") else None
                break
        key = pair.strip() or "SECTION.KEY"
        meant = f"; did you mean --set {key}={after}?" if after is not None else \
            f"; write it as --set {key}=VALUE"
        parser.error(f"--set: {show(pair)} has no '='{meant} (allowed: --set SECTION.KEY=VALUE)")


def _figure_name(text: str) -> str:
    """A figure as a reader may write it: ``5c``, ``5C``, ``fig5c``, ``Fig. 5c``."""
    t = text.strip().lower().replace(" ", "")
    for prefix in ("figure", "fig.", "fig"):
        if t.startswith(prefix) and t[len(prefix):] in FIGURE_NAMES:
            return t[len(prefix):]
    return t if t in FIGURE_NAMES else text


class _Typed(argparse.Action):
    """Store the value and remember which of the option's names was typed, so that a
    message names ``--episodes`` to whoever wrote ``--episodes``."""

    def __init__(self, option_strings, dest, nargs=None, **kwargs) -> None:
        super().__init__(option_strings, dest, nargs=nargs, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, values)
        typed = dict(getattr(namespace, "typed_flags", None) or {})
        typed[self.dest] = option_string
        namespace.typed_flags = typed


# -- the common options ----------------------------------------------------------------------
#: The options of the one grammar (README): every command takes each of them, or refuses it
#: with a reason it declares (:func:`_refuse`); ``tests/test_cli_grammar.py`` walks the
#: parser to check that none is missing without one.
COMMON = ("--quiet", "--json", "--set", "--seed", "--workers", "--map")


class _Refused(argparse.Action):
    """A common option a command cannot give a meaning to: refused with one line and the
    command's reason (listed in its ``--help``, so the grammar is the same everywhere)."""

    def __init__(self, option_strings, dest, reason: str = "", **kwargs) -> None:
        kwargs.update(nargs="?", default=argparse.SUPPRESS)
        super().__init__(option_strings, dest, **kwargs)
        self.reason = reason

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        parser.error(f"{option_string}: not taken by {parser.prog}: {self.reason}")


def _refuse(p: argparse.ArgumentParser, option: str, reason: str) -> None:
    """Declare that ``p`` refuses the common ``option``, and why."""
    assert option in COMMON, option
    p.add_argument(option, action=_Refused, reason=reason, dest=f"refused_{option[2:]}",
                   help=argparse.SUPPRESS)


def refused(p: argparse.ArgumentParser) -> dict[str, str]:
    """The common options ``p`` refuses, with their reasons (its ``--help`` lists them)."""
    return {a.option_strings[0]: a.reason for a in p._actions if isinstance(a, _Refused)}


def _scenario_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", type=Path, metavar="SCENARIO",
                   help="a scenario TOML file (docs/howto-scenarios.md)")


def _set(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="change a scenario field, e.g. --set mpc.max_ticks=300 (repeatable); "
                        "on a field the scenario's sweep varies, the value replaces that axis "
                        "and a note on stderr says so")


def _map(p: argparse.ArgumentParser, help_text: str | None = None) -> None:
    p.add_argument("--map", type=int, default=None, metavar="ID",
                   help=help_text or "the map (world.map_id; replaces a world.map_id axis, "
                                     "like --set world.map_id=ID)")


def _seed(p: argparse.ArgumentParser, what: str = "") -> None:
    p.add_argument("--seed", type=int, default=None, metavar="S",
                   help="the first replication seed: replication r runs on seed S + r "
                        f"(default: the scenario's seed){what}")


def _replications(p: argparse.ArgumentParser, default: int | None, help_text: str) -> None:
    p.add_argument("--replications", "--episodes", dest="replications", type=int,
                   default=default, metavar="R", action=_Typed, help=help_text)


def _quiet(p: argparse.ArgumentParser) -> None:
    p.add_argument("-q", "--quiet", action="store_true",
                   help="no progress on stderr (by default: a bar with rate and ETA on a "
                        "terminal, a plain line every few seconds otherwise)")


def _json_flag(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--json", action="store_true",
                   help=f"print {what} as one JSON document on stdout (NaN as null; "
                        "'wrote' lines go to stderr)")


def _output(p: argparse.ArgumentParser, default: Path | None, what: str) -> None:
    p.add_argument("-o", "--output", type=Path, default=default, required=default is None,
                   metavar="PATH",
                   help=f"{what} (its missing folders are created)"
                        + (" (default: %(default)s)" if default is not None else ""))


def _width(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument("--width", type=float, default=None, metavar="IN",
                   help=f"figure width, inches: 3.5 for a paper's column, 7 for its page "
                        f"(default: {default}); text stays 8 pt or larger")


def _workers(p: argparse.ArgumentParser, what: str, default: int | None = None,
             why: str = "") -> None:
    p.add_argument("--workers", type=int, default=(os.cpu_count() or 1) if default is None
                   else default, metavar="N",
                   help=f"{what}, 0 to 4 per CPU (0: in this process; default: "
                        + ("one per CPU" if default is None else "%(default)s") + f"{why})")


def _store_in(p: argparse.ArgumentParser) -> None:
    p.add_argument("store_pos", nargs="?", type=Path, default=None, metavar="STORE",
                   help="the result store to read (or give it as --store)")
    p.add_argument("--store", type=Path, default=None, metavar="STORE", action=_Typed,
                   help="the result store to read (the same as the positional STORE)")


def _stored_only(p: argparse.ArgumentParser, what: str) -> None:
    """export and plot read stored episodes: nothing is simulated, so nothing is set."""
    why = f"{what} stored episodes, picked with --sweep; nothing is simulated"
    for opt in ("--set", "--seed", "--map", "--workers"):
        _refuse(p, opt, why)


def _sweep_pick(p: argparse.ArgumentParser, what: str, *aliases: str) -> None:
    p.add_argument("--sweep", *aliases, dest="sweep", default=None,
                   metavar="NAME|HASH", action=_Typed,
                   help=f"the sweep to {what}: a scenario name (its latest sweep), a sweep "
                        "hash or a unique start of one (default: %s)")
