"""docs/cli.md is the parser's reference page (issue 11): generated, current and complete."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from emcsim.cli import build_parser, commands
from emcsim.cli_options import _Refused
from emcsim.cli_reference import cli_reference

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "cli.md"


def _sections(text: str) -> dict[str, str]:
    """``## emcsim NAME`` sections of the page, by command name."""
    parts = re.split(r"^## emcsim (\S+(?: \S+)?)\n", text, flags=re.M)
    return dict(zip(parts[1::2], parts[2::2], strict=True))


def _choices(p: argparse.ArgumentParser, prefix: str = ""):
    """Each level's one-line helps by full command name."""
    subs = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    yield {prefix + c.dest: c.help for c in subs._choices_actions}
    for name, sp in subs.choices.items():
        if any(isinstance(a, argparse._SubParsersAction) for a in sp._actions):
            yield from _choices(sp, prefix + name + " ")


def test_the_page_is_the_generators_output() -> None:
    assert PAGE.read_text() == cli_reference(), (
        "docs/cli.md is stale: run  python -m emcsim.cli_reference > docs/cli.md")


def test_the_page_lists_every_command_and_option_with_its_help() -> None:
    """Walk the parser itself (not the generator) and find each name on the page."""
    text = PAGE.read_text()
    parser = build_parser()
    leaves = commands(parser)  # nested commands by their full name ("import osm")
    sections = _sections(text)
    assert list(sections) == list(leaves)
    assert "`--version`" in text.split("## emcsim")[0]
    helps = {}
    for top in _choices(parser):
        helps.update(top)
    for name, sp in leaves.items():
        body = sections[name]
        assert helps[name].split(";")[0].split("(")[0].strip()[1:] in body, name
        for a in sp._actions:
            if isinstance(a, argparse._HelpAction):
                continue
            if isinstance(a, _Refused):  # a common option it refuses: named with its reason
                assert a.option_strings[0] in body and a.reason in " ".join(body.split())
                continue
            names = a.option_strings or [a.metavar or a.dest]
            for s in names:
                bullet = re.search(rf"^- .*`{re.escape(s)}[ `].*$", body, re.M)
                assert bullet, (name, s)
                # the bullet carries the help text's first words
                first = " ".join(a.help.split()[:3]).replace("%%", "%")
                assert first[1:] in bullet.group(0), (name, s, first)
            if a.choices is not None:
                for c in a.choices:
                    assert str(c) in body, (name, a.dest, c)


def test_the_check_can_fail() -> None:
    """A parser with one more option gives another page."""
    p = build_parser()
    subs = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    subs.choices["run"].add_argument("--extra", help="not on the page")
    assert cli_reference(p) != PAGE.read_text()
    assert "`--extra EXTRA`: Not on the page." in cli_reference(p)
