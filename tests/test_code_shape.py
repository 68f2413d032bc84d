"""Two rules of the code's shape, as tests: no function of the package is longer than 80 lines,
and no module imports itself through others (lazy imports inside functions included)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("swarm", "world", "knowledge", "tools", "configs")
MAX_FUNCTION_LINES = 80


def package_files(root: Path) -> dict[str, Path]:
    """{dotted module name: file} of every module of the packages under ``root``."""
    out = {}
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def long_functions(root: Path, limit: int = MAX_FUNCTION_LINES) -> list[str]:
    found = []
    for path in package_files(root).values():
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > limit:
                    found.append(f"{path.relative_to(root)}:{node.lineno} {node.name} is {lines} lines")
    return found


def import_graph(root: Path) -> dict[str, set[str]]:
    """{module: project modules it imports anywhere in its body}; ``from a import b`` counts as a
    dependency on a.b when that is a module, else on a."""
    modules = package_files(root)
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = name.split(".") if is_package else name.split(".")[:-1]
                    anchor = anchor[: len(anchor) - (node.level - 1)]
                    base = ".".join(anchor + ([base] if base else []))
                targets = [
                    f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names
                ]
            else:
                continue
            for target in targets:
                while target and target not in modules:
                    target = target.rpartition(".")[0]
                if target and target != name:
                    deps.add(target)
        graph[name] = deps
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), and self-loops.

    A package's ``__init__`` that re-exports its own modules is not a cycle: the edges from a
    package to its own submodules are left out."""
    edges = {m: {d for d in deps if not d.startswith(m + ".")} for m, deps in graph.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return cycles


def test_no_function_is_longer_than_80_lines():
    assert long_functions(ROOT) == []


def test_no_import_cycle():
    assert import_cycles(import_graph(ROOT)) == []


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for package in PACKAGES:
        (tmp_path / package).mkdir()
        (tmp_path / package / "__init__.py").write_text("")
    for rel, text in files.items():
        (tmp_path / rel).write_text(text)
    return tmp_path


def test_the_length_check_catches_a_long_function(tmp_path):
    body = "def f():\n" + "    x = 1\n" * MAX_FUNCTION_LINES
    root = _tree(tmp_path, {"tools/long.py": body, "tools/short.py": "def g():\n    return 1\n"})
    assert [line.split(" ")[1] for line in long_functions(root)] == ["f"]


@pytest.mark.parametrize(
    "files",
    [
        {"tools/a.py": "from tools.b import x\n", "tools/b.py": "def h():\n    from tools import a\n"},
        {"tools/a.py": "import tools.b\n", "tools/b.py": "import tools.c\n", "tools/c.py": "from . import a\n"},
    ],
)
def test_the_cycle_check_catches_a_cycle_lazy_or_relative(tmp_path, files):
    assert import_cycles(import_graph(_tree(tmp_path, files)))


def test_a_package_reexporting_its_modules_is_no_cycle(tmp_path):
    root = _tree(tmp_path, {"swarm/__init__.py": "from swarm.a import x\n", "swarm/a.py": "import swarm\nx = 1\n"})
    assert import_cycles(import_graph(root)) == []
