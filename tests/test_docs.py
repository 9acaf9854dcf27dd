"""The Python snippets of docs/*.md and README.md run, and the output they show is theirs.

Every ```python block of a page runs, in order, in one namespace, in a temporary folder
(SimPy-style docs that execute). A ```python block followed by an ```output block shows what
it prints: the test captures the block's stdout and compares it with the shown text, line by
line; numbers are compared with the relative tolerance of an ``<!-- rtol: X -->`` comment
just before the output block (default 1e-9, i.e. as printed). Illustrative code that needs
outside resources (a Dask scheduler) is fenced as ```py.
"""

from __future__ import annotations

import contextlib
import io
import math
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
FENCE = re.compile(r"```(\w*)\n(.*?)```", re.S)
RTOL = re.compile(r"<!--\s*rtol:\s*([0-9.eE+-]+)\s*-->\s*$")
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def blocks(text: str) -> list[tuple[str, str | None, float]]:
    """The page's python blocks, each with the output block that follows it (or None) and
    that output's relative tolerance."""
    out: list[tuple[str, str | None, float]] = []
    found = list(FENCE.finditer(text))
    for k, m in enumerate(found):
        if m.group(1) != "python":
            continue
        shown, rtol = None, 1e-9
        if k + 1 < len(found) and found[k + 1].group(1) == "output":
            between = text[m.end():found[k + 1].start()]
            if not between.strip() or RTOL.search(between.strip()):
                shown = found[k + 1].group(2)
                if t := RTOL.search(between.strip()):
                    rtol = float(t.group(1))
        out.append((m.group(2), shown, rtol))
    return out


def same_output(got: str, shown: str, rtol: float) -> bool:
    """Line by line, the text equal with every number within ``rtol``."""
    a = [ln.rstrip() for ln in got.strip("\n").splitlines()]
    b = [ln.rstrip() for ln in shown.strip("\n").splitlines()]
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        if NUMBER.sub("#", x) != NUMBER.sub("#", y):
            return False
        for u, v in zip(NUMBER.findall(x), NUMBER.findall(y), strict=True):
            fu, fv = float(u), float(v)
            if not math.isclose(fu, fv, rel_tol=rtol, abs_tol=0.0) and u != v:
                return False
    return True


def _pages() -> list[Path]:
    pages = sorted(p for p in DOCS.glob("*.md") if "```python" in p.read_text())
    return pages + [ROOT / "README.md"]


@pytest.mark.parametrize("page", _pages(), ids=lambda p: p.name)
def test_doc_snippets_run_and_print_what_they_show(page: Path, tmp_path: Path,
                                                   monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "__main__"}
    for k, (code, shown, rtol) in enumerate(blocks(page.read_text())):
        buf = io.StringIO()
        try:
            with contextlib.redirect_stdout(buf):
                exec(compile(code, f"{page.name}[{k}]", "exec"), namespace)  # noqa: S102
        except Exception as exc:  # pragma: no cover - the message is the point
            raise AssertionError(f"{page.name} block {k} failed: {exc!r}\n{code}") from exc
        if shown is not None:
            assert same_output(buf.getvalue(), shown, rtol), (
                f"{page.name} block {k} prints\n{buf.getvalue()}\nbut the page shows\n{shown}")


def test_the_comparison_can_fail() -> None:
    assert same_output("a 1.0 b\n", "a 1.0 b", 1e-9)
    assert same_output("x 100.4", "x 100.0", 0.01)
    assert not same_output("x 100.4", "x 100.0", 1e-9)
    assert not same_output("a 1 b", "a 1 c", 1.0)
    assert not same_output("one\ntwo", "one", 1.0)
    page = "```python\nprint(1)\n```\n\n<!-- rtol: 0.5 -->\n```output\n1\n```\n"
    assert blocks(page) == [("print(1)\n", "1\n", 0.5)]
