"""The command-line reference page, generated from the parser (``docs/cli.md``).

``python -m emcsim.cli_reference > docs/cli.md`` writes it; ``tests/test_cli_reference.py``
checks that the page is what the parser says, so every sub-command and option is listed with
its help text. Help texts are expanded as ``--help`` shows them (``%(default)s`` filled in,
``%%`` as ``%``) and start with a capital letter.
"""

from __future__ import annotations

import argparse

__all__ = ["cli_reference"]


def _names(action: argparse.Action) -> str:
    """``-o PATH``, ``--output PATH`` or ``SCENARIO``, as Markdown code."""
    if not action.option_strings:
        return f"`{action.metavar or action.dest}`"
    if action.nargs == 0:
        return ", ".join(f"`{s}`" for s in action.option_strings)
    meta = action.metavar or (action.dest.upper() if action.choices is None else
                              "{" + ",".join(map(str, action.choices)) + "}")
    return ", ".join(f"`{s} {meta}`" for s in action.option_strings)


def _sentence(text: str) -> str:
    """A help text as a sentence: a capital first letter and a final full stop."""
    text = " ".join(text.split())
    if not text:
        return ""
    text = text[0].upper() + text[1:]
    return text if text.endswith((".", "!", "?")) else text + "."


def _help(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """The help of an option as ``--help`` prints it, with its choices."""
    text = parser._get_formatter()._expand_help(action) if action.help else ""
    out = _sentence(text)
    if action.choices is not None and action.option_strings and "{" not in _names(action):
        out += " One of " + ", ".join(f"`{c}`" for c in action.choices) + "."
    if action.required and action.option_strings:
        out += " Required."
    return out.strip()


def _usage(parser: argparse.ArgumentParser) -> str:
    text = parser.format_usage().strip().removeprefix("usage: ")
    return " ".join(text.split())


def _options(parser: argparse.ArgumentParser, skip: tuple[type, ...]) -> list[str]:
    return [f"- {_names(a)}: {_help(parser, a)}" for a in parser._actions
            if not isinstance(a, skip) and a.help != argparse.SUPPRESS]


def _leaves(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """Every command's parser by its name, nested ones as ``"import osm"``."""
    subs = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    out: dict[str, argparse.ArgumentParser] = {}
    for name, sp in subs.choices.items():
        if any(isinstance(a, argparse._SubParsersAction) for a in sp._actions):
            out.update({f"{name} {k}": v for k, v in _leaves(sp).items()})
        else:
            out[name] = sp
    return out


def _helps(p: argparse.ArgumentParser, prefix: str = "") -> dict[str, str]:
    """Each command's one-line help, nested ones by their full name."""
    subs = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    out = {}
    for c in subs._choices_actions:
        out[prefix + c.dest] = c.help
        sp = subs.choices[c.dest]
        if any(isinstance(a, argparse._SubParsersAction) for a in sp._actions):
            out.update(_helps(sp, prefix + c.dest + " "))
    return out


def cli_reference(parser: argparse.ArgumentParser | None = None) -> str:
    """The Markdown reference of ``emcsim``'s parser."""
    if parser is None:
        from emcsim.cli import build_parser

        parser = build_parser()
    helps = _helps(parser)
    out = ["# emcsim command-line reference", "",
           "Generated from the parser by `python -m emcsim.cli_reference` (the tests check "
           "that this page is its output); `emcsim COMMAND --help` prints the same text.", "",
           "```text", _usage(parser), "```", ""]
    if parser.description:
        out += [_sentence(parser.description), ""]
    if parser.epilog:
        out += [_sentence(parser.epilog), ""]
    out += ["Options of `emcsim` itself:", "",
            *_options(parser, (argparse._HelpAction, argparse._SubParsersAction)), "",
            "Commands: " + ", ".join(f"[`{n}`](#emcsim-{n.replace(' ', '-')})"
                                     for n in _leaves(parser)) + ".", ""]
    for name, sp in _leaves(parser).items():
        out += [f"## emcsim {name}", "", _sentence(helps.get(name) or ""), ""]
        if sp.description:
            out += [_sentence(sp.description), ""]
        out += ["```text", _usage(sp), "```", "",
                *_options(sp, (argparse._HelpAction,)), ""]
        if sp.epilog:  # the common options it refuses, and why
            out += [_sentence(sp.epilog), ""]
    return "\n".join(out).rstrip() + "\n"


if __name__ == "__main__":
    print(cli_reference(), end="")
