"""Layers point down only: ghost_cli -> flows -> ghost_tasks -> storage.

Every import in a package's source is checked, the lazy ones inside functions included.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("ghost_cli", "flows", "ghost_tasks", "storage")  # top to bottom


def imported_modules(path: Path) -> set[str]:
    modules = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            modules.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            modules.add(node.module)
    return modules


def upward_imports(package: str) -> list[str]:
    above = LAYERS[: LAYERS.index(package)]
    found = []
    for path in sorted((ROOT / package).rglob("*.py")):
        name = path.relative_to(ROOT).as_posix()
        for module in sorted(imported_modules(path)):
            if module.split(".")[0] in above:
                found.append(f"{name} imports {module}")
    return found


@pytest.mark.parametrize("package", LAYERS[1:])
def test_no_package_imports_a_layer_above_it(package):
    assert upward_imports(package) == []


def test_the_check_sees_an_upward_import(tmp_path, monkeypatch):
    (tmp_path / "storage").mkdir()
    (tmp_path / "storage" / "bad.py").write_text("def f():\n    from ghost_tasks.errors import GhostError\n")
    monkeypatch.setitem(globals(), "ROOT", tmp_path)
    assert upward_imports("storage") == ["storage/bad.py imports ghost_tasks.errors"]
