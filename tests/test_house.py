"""The house rules of docs/architecture.md: no import cycle, no private name across modules,
small modules and functions."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "aigtool"
MAX_MODULE_LINES = 520
MAX_FUNCTION_LINES = 90
# A compiled kernel may be longer when its length is a speed choice; its decorator is then
# preceded by a comment containing this marker that says why.
KERNEL_MARK = "a speed choice"


def module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    name = ".".join(rel.parts)
    return name.removesuffix(".__init__")


MODULES = {module_name(p): p for p in sorted(PKG.rglob("*.py")) if "__pycache__" not in p.parts}


def imported(path: Path) -> list[tuple[int, str, list[str]]]:
    """Return (line, module, names) of every import in the file, wherever it stands.

    Imports inside functions and under ``if TYPE_CHECKING:`` count: a module that names
    another, even only in its type hints, depends on it.
    """
    name = module_name(path)
    is_pkg = path.name == "__init__.py"
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = name.split(".") if is_pkg else name.split(".")[:-1]
                parts = parts[:len(parts) - (node.level - 1)]
                base = ".".join(parts + ([node.module] if node.module else []))
            out.append((node.lineno, base, [a.name for a in node.names]))
    return out


def dependency_graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for name, path in MODULES.items():
        deps: set[str] = set()
        for _, mod, names in imported(path):
            for target in [mod, *(f"{mod}.{n}" for n in names)]:
                # A module importing its own package's __init__ is no cycle of concern.
                if target in MODULES and target != name and not name.startswith(target + "."):
                    deps.add(target)
        graph[name] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Return the strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_cycles_finds_a_cycle_it_is_shown() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_inside_the_package() -> None:
    assert cycles(dependency_graph()) == []


@pytest.mark.parametrize("name", sorted(MODULES), ids=str)
def test_no_private_name_is_imported_from_another_module(name: str) -> None:
    for line, mod, names in imported(MODULES[name]):
        if not mod.startswith("aigtool"):
            continue
        private = [n for n in names if n.startswith("_") and not n.startswith("__")]
        assert not private, (f"{MODULES[name].relative_to(PKG.parent)}:{line} imports "
                             f"{', '.join(private)} from {mod}: make it public or move it")
        # A private module is its package's own: its siblings may import it, nobody else.
        parts = mod.split(".")
        for i, part in enumerate(parts):
            if part.startswith("_") and not part.startswith("__"):
                package = ".".join(parts[:i])
                assert name.startswith(package + "."), f"{name}:{line} imports private {mod}"


@pytest.mark.parametrize("name", sorted(MODULES), ids=str)
def test_modules_and_functions_stay_small(name: str) -> None:
    path = MODULES[name]
    lines = path.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= MAX_MODULE_LINES, f"{path.relative_to(PKG.parent)}: {len(lines)} lines"
    for node in ast.walk(ast.parse("\n".join(lines))):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            length = (node.end_lineno or node.lineno) - node.lineno + 1
            first = min([node.lineno, *(d.lineno for d in node.decorator_list)])
            before = "\n".join(lines[max(0, first - 6):first - 1])
            assert length <= MAX_FUNCTION_LINES or KERNEL_MARK in before, \
                f"{path.relative_to(PKG.parent)}:{node.lineno} {node.name}: {length} lines"
