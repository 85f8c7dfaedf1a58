"""The layout's rules (docs/architecture.md), read from the sources' import statements.

- ``safefilter.core`` is the general projection: it imports only itself, the shared names
  and the compile helpers, never a problem (cruise, ...), the ROS side or the tools.
- The subpackages form no cycle: a problem never imports the ROS side or the tools, the
  tools may read bags of the ROS side, and the ROS side never imports the tools.
- No module reaches into another package's private names (``safefilter.x._y``), except the
  compile helpers ``safefilter._numba`` that every kernel module shares.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "safefilter"


def _module(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """Every ``safefilter...`` module a file imports (``from safefilter import x`` counts as ``safefilter.x``)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "safefilter":
            if node.module == "safefilter":
                found.update(f"safefilter.{alias.name}" for alias in node.names)
            else:
                found.add(node.module)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names if alias.name.split(".")[0] == "safefilter")
    return found


def _package(module: str) -> str:
    """The top-level subpackage (or module) of ``safefilter`` that ``module`` belongs to."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "safefilter"


GRAPH = {_module(path): _imports(path) for path in ROOT.rglob("*.py")}


def test_the_graph_was_read():
    # the rules below are vacuous if the sources were not found or parsed
    assert "safefilter.core.kernels" in GRAPH and "safefilter.cruise.tick" in GRAPH
    assert "safefilter.core.kernels" in GRAPH["safefilter.core"]


def test_core_imports_nothing_above_it():
    allowed = {"core", "names", "_numba"}
    offenders = {module: sorted(target for target in targets if _package(target) not in allowed)
                 for module, targets in GRAPH.items() if _package(module) == "core"}
    assert not {m: t for m, t in offenders.items() if t}


def test_compile_helpers_import_nothing_of_the_package():
    for module, targets in GRAPH.items():
        if _package(module) == "_numba":
            assert {_package(t) for t in targets} <= {"_numba"}, module


def _package_edges() -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {}
    for module, targets in GRAPH.items():
        source = _package(module)
        if source in ("safefilter", "cli", "__main__", "ros_node"):
            continue  # the public face and the entry points sit above everything
        edges.setdefault(source, set()).update(_package(t) for t in targets if _package(t) != source)
    return edges


def test_no_package_cycles():
    edges = _package_edges()

    def reaches(start, goal, seen=()):
        return any(nxt == goal or (nxt not in seen and reaches(nxt, goal, (*seen, nxt))) for nxt in edges.get(start, ()))

    cycles = sorted(package for package in edges if reaches(package, package))
    assert not cycles, {p: sorted(edges[p]) for p in cycles}


@pytest.mark.parametrize("problem", ["cruise", "obstacle"])
def test_a_problem_imports_neither_the_ros_side_nor_the_tools(problem):
    assert not _package_edges()[problem] & {"ros", "tools", "cli"}


def _private_names(path: Path) -> set[tuple[str, str]]:
    """``(module, name)`` of every private name a file imports from a module (``from m import _x``)."""
    return {(node.module, alias.name) for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "safefilter"
            for alias in node.names if alias.name.startswith("_") and alias.name != "_numba"}


def test_no_private_names_across_packages():
    crossing = []
    for path in ROOT.rglob("*.py"):
        module = _module(path)
        for target in GRAPH[module]:
            private = [part for part in target.split(".")[1:] if part.startswith("_") and part != "_numba"]
            if private and _package(target) != _package(module):
                crossing.append((module, target))
        crossing += [(module, f"{source}.{name}") for source, name in _private_names(path)
                     if _package(source) != _package(module)]
    assert not crossing
