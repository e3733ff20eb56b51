"""spindle_control's modules import each other one way only (no circle), read from the source's AST.

Every import of a sibling module counts: at module level, inside a function and under
``if TYPE_CHECKING``.  A circle is named module by module, so that the message says what to move.
"""
import ast
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

PACKAGE = "spindle_control"
SOURCE = Path(__file__).resolve().parents[1] / PACKAGE
MAX_LINES = 450


def sibling_imports(path: Path, siblings: set) -> set:
    """Which of ``siblings`` (module names of the package) ``path`` imports anywhere in its body."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1 and node.module:
                found.add(node.module.split(".")[0])
            elif node.level == 1:
                found.update(a.name for a in node.names)
            elif node.level == 0 and node.module and node.module.startswith(PACKAGE + "."):
                found.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            found.update(a.name.split(".")[1] for a in node.names if a.name.startswith(PACKAGE + "."))
    return (found & siblings) - {path.stem}


def import_graph() -> dict:
    siblings = {p.stem for p in SOURCE.glob("*.py")}
    return {p.stem: sibling_imports(p, siblings) for p in sorted(SOURCE.glob("*.py"))}


def circles(graph: dict) -> list:
    """Every import circle once, as the list of modules along it (depth-first search)."""
    found, done = [], set()

    def visit(name, path):
        if name in path:
            circle = path[path.index(name):]
            start = circle.index(min(circle))
            key = tuple(circle[start:] + circle[:start])
            if key not in found:
                found.append(key)
            return
        if name in done:
            return
        for dep in sorted(graph.get(name, ())):
            visit(dep, path + [name])
        done.add(name)

    for name in graph:
        visit(name, [])
    return found


def test_the_graph_reader_sees_a_circle_through_a_function_level_import(tmp_path):
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [("a", "b", "c")]
    module = tmp_path / "late.py"
    module.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .design import X\n"
                      "def f():\n    from . import lqg\n    import spindle_control.sweep\n")
    siblings = {"late", "design", "lqg", "sweep", "reference"}
    assert sibling_imports(module, siblings) == {"design", "lqg", "sweep"}


def test_no_import_circle_inside_the_package():
    graph = import_graph()
    assert "controller" in graph and "lqg_controller_node" in graph, sorted(graph)
    assert graph["controller"], "the reader found no sibling import of controller.py"
    found = circles(graph)
    assert not found, "import circles in spindle_control: " + "; ".join(" -> ".join(c + c[:1]) for c in found)


def test_no_module_is_longer_than_the_limit():
    long = {p.name: n for p in SOURCE.glob("*.py") if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines in spindle_control: {long}"
