"""Layers point down only: benchmarks -> ghost_cli -> flows -> ghost_tasks -> storage.

Every import in a package's source is checked, the lazy ones inside functions included; and no
two modules of one package import each other, however indirectly (a cycle hides which is lower).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("benchmarks", "ghost_cli", "flows", "ghost_tasks", "storage")  # top to bottom
SHARED_BENCHMARK_MODULE = "common"  # the one benchmark module the others may import


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> list[tuple[str, list[str]]]:
    """(module, imported names) of every import statement, lazy ones included."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found.extend((alias.name, []) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.module, [alias.name for alias in node.names]))
    return found


def imported_modules(path: Path) -> set[str]:
    return {module for module, _ in imports_of(path)}


def sources(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def upward_imports(package: str) -> list[str]:
    above = LAYERS[: LAYERS.index(package)]
    found = []
    for path in sources(package):
        name = path.relative_to(ROOT).as_posix()
        for module in sorted(imported_modules(path)):
            if module.split(".")[0] in above:
                found.append(f"{name} imports {module}")
    return found


def private_imports(package: str) -> list[str]:
    """Names with a leading underscore taken from another package: a private API is not one."""
    found = []
    for path in sources(package):
        for module, names in imports_of(path):
            top = module.split(".")[0]
            if top in LAYERS and top != package:
                found += [
                    f"{path.relative_to(ROOT).as_posix()} imports {module}.{name}"
                    for name in names
                    if name.startswith("_") and not name.startswith("__")
                ]
    return found


def benchmark_cross_imports() -> list[str]:
    """A benchmark imports `common`, never another benchmark (shared code belongs in common)."""
    benchmarks = {path.stem for path in sources("benchmarks")}
    found = []
    for path in sources("benchmarks"):
        for module in imported_modules(path):
            name = module.removeprefix("benchmarks.")
            if name in benchmarks and name not in (SHARED_BENCHMARK_MODULE, path.stem):
                found.append(f"{path.relative_to(ROOT).as_posix()} imports benchmark {name}")
    return found


def import_graph(package: str) -> dict[str, set[str]]:
    """Module -> the modules of the same package it imports (`from pkg import sub` is `pkg.sub`)."""
    modules = {module_name(path, ROOT): path for path in sources(package)}
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        for module, names in imports_of(path):
            targets = [f"{module}.{item}" for item in names if f"{module}.{item}" in modules] or [module]
            graph[name].update(target for target in targets if target in modules and target != name)
    return graph


def cycles(package: str) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    graph, index, low, stack, on_stack, found = import_graph(package), {}, {}, [], set(), []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(graph[node]):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


@pytest.mark.parametrize("package", LAYERS[1:])
def test_no_package_imports_a_layer_above_it(package):
    assert upward_imports(package) == []


@pytest.mark.parametrize("package", LAYERS)
def test_no_package_takes_another_packages_private_names(package):
    assert private_imports(package) == []


@pytest.mark.parametrize("package", LAYERS)
def test_no_import_cycle_inside_a_package(package):
    assert cycles(package) == []


def test_benchmarks_share_code_through_common_only():
    assert benchmark_cross_imports() == []


def test_the_checks_see_an_upward_import_a_private_name_and_a_cycle(tmp_path, monkeypatch):
    (tmp_path / "storage").mkdir()
    (tmp_path / "storage" / "bad.py").write_text("def f():\n    from ghost_tasks.errors import GhostError\n")
    (tmp_path / "storage" / "a.py").write_text("from storage import b\n")
    (tmp_path / "storage" / "b.py").write_text("def f():\n    from storage.a import thing\n")
    (tmp_path / "benchmarks").mkdir()
    (tmp_path / "benchmarks" / "one.py").write_text("from ghost_tasks.sfm.colmap import _secret\n")
    (tmp_path / "benchmarks" / "two.py").write_text("import one\nfrom common import ROOT\n")
    (tmp_path / "benchmarks" / "common.py").write_text("ROOT = 1\n")
    monkeypatch.setitem(globals(), "ROOT", tmp_path)
    assert upward_imports("storage") == ["storage/bad.py imports ghost_tasks.errors"]
    assert cycles("storage") == [["storage.a", "storage.b"]]
    assert private_imports("benchmarks") == ["benchmarks/one.py imports ghost_tasks.sfm.colmap._secret"]
    assert benchmark_cross_imports() == ["benchmarks/two.py imports benchmark one"]
