"""flightuq's modules import each other without a circle.

The graph is read from the source with `ast`, not by importing, so it sees every module (also those that
need torch or Ray) and costs no start-up. An edge A -> B is any import of B written in A:
- at module level, in any block, and inside functions too: an import deferred to a call (to keep start-up
  free of torch or matplotlib) hides a circle from Python's loader, but the two modules still need each
  other, so neither can be understood, tested or moved alone;
- except under `if TYPE_CHECKING:`, which never runs: naming a type for an annotation is not a use;
- `from package import name` is an edge to `package.name` where that is a module, else to `package`;
- importing `a.b.c` also loads the packages `a` and `a.b`, but those are not edges: a package's `__init__`
  is in `sys.modules` before any submodule of it loads. Modules named in strings (`importlib`,
  Gymnasium's entry points) are not seen.
"""

from __future__ import annotations

import ast
from pathlib import Path

import flightuq

PACKAGE_ROOT = Path(flightuq.__file__).parent


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE_ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def is_type_checking_guard(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports_in(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement of `tree`, in functions too, but none under `if TYPE_CHECKING:` (its `else`
    runs, so it counts)."""
    found: list[ast.Import | ast.ImportFrom] = []
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.append(node)
        elif isinstance(node, ast.If) and is_type_checking_guard(node):
            for other in node.orelse:
                found += imports_in(ast.Module(body=[other], type_ignores=[]))
        else:
            found += imports_in(node)
    return found


def absolute_base(node: ast.ImportFrom, importer: str, is_package: bool) -> str:
    if node.level == 0:
        return node.module or ""
    parts = importer.split(".")
    anchor = parts if is_package else parts[:-1]
    anchor = anchor[: len(anchor) - (node.level - 1)]
    return ".".join(anchor + ([node.module] if node.module else []))


def import_graph() -> dict[str, set[str]]:
    paths = sorted(PACKAGE_ROOT.rglob("*.py"))
    modules = {module_name(p): p for p in paths}
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in imports_in(tree):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                base = absolute_base(node, name, path.name == "__init__.py")
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
            graph[name] |= {t for t in targets if t in modules and t != name}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One circle of `graph` as [a, b, ..., a], or None (depth-first search, white/grey/black)."""
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start)):
            return cycle
    return None


def test_flightuq_has_no_import_circle() -> None:
    graph = import_graph()
    cycle = find_cycle(graph)
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_the_graph_sees_imports_and_finds_circles() -> None:
    graph = import_graph()
    # Plain, relative-free `from` and module imports are all seen (a sample known to stay).
    assert "flightuq.registration" in graph["flightuq"]
    assert "flightuq.errors" in graph["flightuq.registration"]
    # The search itself finds a circle, and none where there is none.
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_imports_in_functions_count_and_type_checking_ones_do_not() -> None:
    source = """
from typing import TYPE_CHECKING
import os
if TYPE_CHECKING:
    import never_at_runtime
else:
    import otherwise
try:
    import maybe
except ImportError:
    import fallback
def later():
    import deferred
class Holder:
    def method(self):
        from package import inside_method
"""
    names = [alias.name for node in imports_in(ast.parse(source)) for alias in node.names]
    assert names == ["TYPE_CHECKING", "os", "otherwise", "maybe", "fallback", "deferred", "inside_method"]
