"""The package's import graph points one way: no circles, and the layers keep their order."""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx

PKG = Path(__file__).resolve().parents[1] / "emcsim"


def _module(path: Path) -> str:
    parts = path.relative_to(PKG.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> nx.DiGraph:
    """Every ``emcsim`` module and the ``emcsim`` modules it imports, at any depth of its
    code (function-level imports count too)."""
    g = nx.DiGraph()
    modules = {_module(p): p for p in PKG.rglob("*.py")}
    for name, path in modules.items():
        g.add_node(name)
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for t in targets:
                if t.startswith("emcsim") and t in modules and t != name:
                    g.add_edge(name, t)
    return g


def test_no_import_circles() -> None:
    g = import_graph()
    g.remove_node("emcsim")  # the package's __init__ re-exports the public API
    cycles = list(nx.simple_cycles(g))
    assert cycles == [], cycles


def test_network_never_imports_sim_or_experiments() -> None:
    g = import_graph()
    bad = [(a, b) for a, b in g.edges if a.startswith("emcsim.network")
           and b.startswith(("emcsim.sim", "emcsim.experiments", "emcsim.plots"))]
    assert bad == []


def test_the_graph_sees_known_edges() -> None:
    """The scan must find imports, or the tests above could not fail."""
    g = import_graph()
    assert g.has_edge("emcsim.sim.empc", "emcsim.network.fleet")
    assert g.has_edge("emcsim.sim.episode", "emcsim.sim.history")
