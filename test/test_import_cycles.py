"""No import circles between the project's modules.

Pure parsing, no ROS: each .py under src/<pkg>/<pkg>/ is read with ``ast`` and every import of a project
module is an edge, wherever it is (module level or inside a function: a lazy import still makes the two
modules need each other).  ``from a import b`` is an edge to ``a.b`` if that is a module, else to ``a``.
A strongly connected component of more than one module is a circle; the failure names its modules.
"""
import ast
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

SRC = Path(__file__).resolve().parents[1] / "src"


def project_modules() -> dict:
    """dotted module name -> file, for every module of every src/<pkg>/<pkg>/ package."""
    out = {}
    for pkg in sorted(p for p in SRC.glob("*/*/__init__.py") if p.parent.name == p.parent.parent.name):
        root = pkg.parent.parent
        for f in sorted(pkg.parent.rglob("*.py")):
            parts = list(f.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def imports_of(name: str, path: Path, modules: dict) -> set:
    """Project modules that ``name`` imports anywhere in its file."""
    is_package = path.name == "__init__.py"
    here = name.split(".") if is_package else name.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:len(here) - node.level + 1] if node.level > 1 else here
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            targets = []
            for a in node.names:
                sub = f"{stem}.{a.name}"
                targets.append(sub if sub in modules else stem)
        else:
            continue
        for t in targets:
            while t and t not in modules:       # "import a.b.c" of a name inside a module
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def strongly_connected(graph: dict) -> list:
    """Tarjan's algorithm (iterative): the components, each a set of nodes."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []
    counter = 0
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            v, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[v] = min(low[v], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = set()
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.add(w)
                    if w == v:
                        break
                out.append(comp)
    return out


def import_graph() -> dict:
    modules = project_modules()
    return {m: imports_of(m, f, modules) for m, f in modules.items()}


def test_the_checker_finds_a_circle_and_reads_relative_imports():
    assert strongly_connected({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [{"a", "b", "c"}, {"d"}]
    graph = import_graph()
    assert "planer_tools.surface_stats" in graph["vision_ps.marks"]              # absolute, module level
    assert "vision_ps.secondary_loop" in graph["planer_bringup.cutting"]        # inside a function
    assert "plant_sim.ecat" in graph["plant_sim.surface_recorder"]              # from . import ecat
    assert "plant_sim.cuttermarks" in graph["plant_sim.ecat"]                   # from .cuttermarks import ...


def test_no_module_imports_itself_round_a_circle():
    circles = [c for c in strongly_connected(import_graph()) if len(c) > 1]
    assert not circles, "import circles: " + "; ".join(" <-> ".join(sorted(c)) for c in circles)

