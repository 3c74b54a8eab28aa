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


def module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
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


def import_graph(root: Path = PACKAGE_ROOT) -> dict[str, set[str]]:
    """Module -> the modules of the package at `root` it imports (module docstring)."""
    modules = {module_name(p, root): p for p in sorted(root.rglob("*.py"))}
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


def test_the_graph_sees_every_kind_of_import_and_finds_circles(tmp_path):
    root = tmp_path / "pkg"
    (root / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "",
        "a.py": "from pkg.sub import leaf\nimport pkg.b\n",
        "b.py": "def later():\n    from pkg import a\n",  # deferred: still a circle with a
        "c.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg import a\n",
        "d.py": "from .sub import leaf\nfrom pkg.sub import NAME\n",
        "sub/__init__.py": "NAME = 1\n",
        "sub/leaf.py": "import os\n",
    }
    for name, text in files.items():
        (root / name).write_text(text)
    graph = import_graph(root)
    assert graph["pkg.a"] == {"pkg.sub.leaf", "pkg.b"} and graph["pkg.b"] == {"pkg.a"}
    assert graph["pkg.c"] == set() and graph["pkg.d"] == {"pkg.sub.leaf", "pkg.sub"}
    assert graph["pkg.sub.leaf"] == set()  # outside the package: not an edge
    assert find_cycle(graph) == ["pkg.a", "pkg.b", "pkg.a"]
    (root / "b.py").write_text("import pkg.sub.leaf\n")
    assert find_cycle(import_graph(root)) is None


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
