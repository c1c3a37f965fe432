"""The package's layering, read from the source: each folder imports only the ones below it, and
no module imports itself round a circle."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("app", "labeling", "models", "sim", "storage", "vocabulary")
# What each package may import of ours (README, "Where things live"): arrows point down.
MAY_IMPORT = {
    "vocabulary": set(),
    "storage": {"vocabulary"},
    "models": {"vocabulary"},
    "labeling": {"storage", "vocabulary"},
    "sim": {"labeling", "storage", "vocabulary"},
    "app": {"labeling", "models", "sim", "storage", "vocabulary"},
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for package in PACKAGES for p in (ROOT / package).rglob("*.py")}


def imports(path: Path, top_level_only: bool) -> set[str]:
    """Our modules `path` imports (`from pkg import submodule` counts the submodule)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    found = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for alias in node.names:
                name = f"{node.module}.{alias.name}"
                found.add(name if name in MODULES else node.module)
    return {name for name in found if name.split(".")[0] in PACKAGES}


def test_each_package_imports_only_what_lies_below_it():
    wrong = []
    for name, path in MODULES.items():
        package = name.split(".")[0]
        for imported in imports(path, top_level_only=False):  # lazy imports count too
            if imported.split(".")[0] not in MAY_IMPORT[package] | {package}:
                wrong.append(f"{name} imports {imported}")
    assert not wrong, wrong


def test_no_module_imports_itself_round_a_circle():
    # Imports made when a module loads (lazy ones inside functions may break a circle on purpose).
    graph = {name: {m for m in imports(path, top_level_only=True) if m in MODULES and m != name}
             for name, path in MODULES.items()}
    state: dict[str, int] = {}
    circles, stack = [], []

    def visit(module: str) -> None:
        state[module] = 1
        stack.append(module)
        for imported in graph[module]:
            if state.get(imported) == 1:
                circles.append(" -> ".join(stack[stack.index(imported):] + [imported]))
            elif imported not in state:
                visit(imported)
        stack.pop()
        state[module] = 2

    for module in graph:
        if module not in state:
            visit(module)
    assert not circles, circles
