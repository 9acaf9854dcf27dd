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


def test_experiments_never_import_the_planner() -> None:
    """Sweeps, stores and statistics sit below the planner (emcsim.planning reads them)."""
    g = import_graph()
    bad = [(a, b) for a, b in g.edges if a.startswith("emcsim.experiments")
           and b.startswith("emcsim.planning")]
    assert bad == []
    assert g.has_edge("emcsim.planning.search", "emcsim.experiments.stats")


OLD_PATHS = {  # the planner's modules before issue 20 -> a name and its new module
    "emcsim.experiments.sla": ("plan_capacity", "emcsim.planning.search"),
    "emcsim.experiments.verdict": ("judge", "emcsim.planning.verdict"),
    "emcsim.experiments.plan_result": ("PlanResult", "emcsim.planning.result"),
    "emcsim.experiments.plan_eval": ("StoreEvaluator", "emcsim.planning.evaluators"),
    "emcsim.experiments.plan_report": ("plan_report", "emcsim.planning.report"),
}


def test_old_planner_paths_work_with_a_deprecation_warning() -> None:
    import importlib
    import warnings

    import pytest

    for old, (name, new) in OLD_PATHS.items():
        mod = importlib.import_module(old)
        with pytest.warns(DeprecationWarning, match=f"import {name} from {new}"):
            got = getattr(mod, name)
        assert got is getattr(importlib.import_module(new), name)
        with pytest.raises(AttributeError):
            mod.no_such_name  # noqa: B018
    # the names the old sla module re-exported from the verdicts and the result
    sla = importlib.import_module("emcsim.experiments.sla")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        from emcsim.experiments.sla import SLA, PlanResult  # noqa: F401
    assert [w.category for w in caught] == [DeprecationWarning, DeprecationWarning]
    with pytest.warns(DeprecationWarning):
        assert sla.FEASIBLE == "feasible"
    from emcsim.planning import SLA as NEW_SLA

    assert SLA is NEW_SLA
