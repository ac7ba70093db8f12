"""The layout of compare/, read from its source (no import, no solve): imports point one way, and no module
reaches into another's private names.

Every import is counted, at the top of a module or inside a function: an import moved into a function to
dodge a circle is still the circle.
"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("compare", "ocp", "nlp", "scvx")


def _modules(package: str = "compare") -> dict:
    return {p.stem: ast.parse(p.read_text(), filename=str(p)) for p in sorted((ROOT / package).glob("*.py"))}


def _is_module(package: str, name: str) -> bool:
    return (ROOT / package / f"{name}.py").is_file() or (ROOT / package / name / "__init__.py").is_file()


def _compare_imports(tree) -> set:
    """The compare modules a module imports (relative or absolute, anywhere in the file)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1 and node.module:
                out.add(node.module.split(".")[0])
            elif node.level == 1 or node.module == "compare":
                out |= {a.name for a in node.names}
            elif node.module and node.module.startswith("compare."):
                out.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            out |= {a.name.split(".")[1] for a in node.names if a.name.startswith("compare.")}
    return {m for m in out if _is_module("compare", m)}


def _cycle(graph: dict) -> list | None:
    """One import circle of `graph` (module -> imported modules), or None."""
    state, stack = {}, []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for n in sorted(graph.get(m, ())):
            if state.get(n) == "open":
                return stack[stack.index(n):] + [n]
            if n not in state and (found := visit(n)):
                return found
        stack.pop()
        state[m] = "done"
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_cycle_finder_finds_a_circle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_compare_imports_are_acyclic():
    graph = {name: _compare_imports(tree) - {name} for name, tree in _modules().items()}
    assert _cycle(graph) is None, " -> ".join(_cycle(graph))


def _package_dir(node: ast.ImportFrom) -> Path | None:
    """The folder `from X import ...` imports from, when X is in a project package (else None)."""
    parts = (["compare"] if node.level else []) + (node.module.split(".") if node.module else [])
    return ROOT.joinpath(*parts) if parts and parts[0] in PACKAGES else None


def _private_uses(tree) -> list:
    """(module, private name, line) for every `from x import _y` and every `x._y` on an imported project
    module `x` in one module's source."""
    found, modules = [], {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module != "__future__":
            folder = _package_dir(node)
            for a in node.names:
                if a.name.startswith("_") and not a.name.startswith("__"):
                    found.append((node.module or "", a.name, node.lineno))
                elif folder is not None and ((folder / f"{a.name}.py").is_file()
                                             or (folder / a.name / "__init__.py").is_file()):
                    modules[a.asname or a.name] = a.name  # from . import provenance; from ocp import methods as M
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] in PACKAGES:
                    modules[a.asname or a.name.split(".")[0]] = a.name.split(".")[-1]
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in modules
                and node.attr.startswith("_") and not node.attr.startswith("__")):
            found.append((modules[node.value.id], node.attr, node.lineno))
    return found


def test_private_use_finder_sees_both_forms():
    tree = ast.parse("from .study import _write_json\nfrom . import provenance\nprovenance._parse(p)\n"
                     "from ocp import methods as M\nM._x\nself._y\n")
    assert sorted(u[:2] for u in _private_uses(tree)) == [("methods", "_x"), ("provenance", "_parse"),
                                                           ("study", "_write_json")]


@pytest.mark.parametrize("name", sorted(_modules()))
def test_no_private_name_is_used_across_modules(name):
    tree = _modules()[name]
    uses = _private_uses(tree)
    assert not uses, f"compare/{name}.py uses private names of other modules: {uses}"
