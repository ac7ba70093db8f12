"""The layout of compare/, read from its source (no import, no solve): imports point one way, and no module
reaches into another's private names.

Every import is counted, at the top of a module or inside a function: an import moved into a function to
dodge a circle is still the circle.
"""
import ast
import functools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("compare", "ocp", "nlp", "scvx")


@functools.lru_cache(maxsize=None)  # parsed once per run: each parametrized test reads the same trees
def _modules(package: str = "compare") -> dict:
    """{dotted name inside the package (sweeps.study; a sub-package's __init__ as its name): its AST}."""
    out = {}
    for p in sorted((ROOT / package).rglob("*.py")):
        parts = list(p.relative_to(ROOT / package).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts) or "__init__"] = ast.parse(p.read_text(), filename=str(p))
    return out


def _is_module(package: str, name: str) -> bool:
    path = ROOT / package / Path(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _compare_imports(tree, name: str = "") -> set:
    """The compare modules (dotted, inside compare) a module imports, relative or absolute, anywhere in
    the file; `name` is the importing module's own dotted name (for its relative imports)."""
    here = name.split(".")[:-1]  # the package a module sits in
    if (ROOT / "compare" / Path(*name.split(".")) / "__init__.py").is_file():
        here = name.split(".")
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:len(here) - (node.level - 1)] + (node.module.split(".") if node.module else [])
            elif node.module == "compare" or (node.module or "").startswith("compare."):
                base = node.module.split(".")[1:]
            else:
                continue
            for a in node.names:
                sub = ".".join(base + [a.name])
                out.add(sub if _is_module("compare", sub) else ".".join(base))
        elif isinstance(node, ast.Import):
            out |= {a.name.split(".", 1)[1] for a in node.names if a.name.startswith("compare.")}
    return {m for m in out if m and _is_module("compare", m)}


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
    graph = {name: _compare_imports(tree, name) - {name} for name, tree in _modules().items()}
    assert _cycle(graph) is None, " -> ".join(_cycle(graph))


def test_compare_sub_packages_depend_one_way():
    """compare's sub-packages (store, judge, sweeps, analyses) and its top-level modules, each taken as one
    node, import each other in one direction only: the store below everything, the judging above it, the
    sweeps above what they judge and store, the analyses above the sweeps' cases, the CLI on top."""
    def part(m):
        return m.split(".")[0]
    graph = {}
    for name, tree in _modules().items():
        graph.setdefault(part(name), set()).update(part(m) for m in _compare_imports(tree, name))
    graph = {k: v - {k} for k, v in graph.items()}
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
    tree = ast.parse("from .study import _write_json\nfrom .store import provenance\nprovenance._parse(p)\n"
                     "from ocp import methods as M\nM._x\nself._y\n")
    assert sorted(u[:2] for u in _private_uses(tree)) == [("methods", "_x"), ("provenance", "_parse"),
                                                           ("study", "_write_json")]


@pytest.mark.parametrize("name", sorted(_modules()))
def test_no_private_name_is_used_across_modules(name):
    tree = _modules()[name]
    uses = _private_uses(tree)
    assert not uses, f"compare/{name.replace('.', '/')}.py uses private names of other modules: {uses}"
